"""LuGre friction element as pure JAX functions of plain arrays (Eqs. 26-28, 30-33).

The same element serves the stator/rotor contact of the ultrasonic motor (Section III.E of Pan et
al., IEEE Access 2020) and a generic one-degree-of-freedom axis (Canudas de Wit, Olsson, Astrom and
Lischinsky, "A new model for control of systems with friction", IEEE TAC 40(3), 1995).  Nothing here
knows about parameter PyTrees: every argument is an array (or a float), so the functions ``vmap``,
``jit`` and ``grad`` over any of them, and a caller supplies its own units consistently:

=================  =============================  ====================================
quantity           generic linear axis            USM contact of the paper
=================  =============================  ====================================
slip velocity v    m/s                            rad/s, v = omega_st - omega (Eq. 27)
bristle state z    m                              rad (the state xi of Eq. 27)
sigma0             N/m                            N/rad
sigma1             N s/m                          N s/rad
sigma2             N s/m                          N s/rad (0 in the paper)
F_C, F_S           N                              N (Table 1)
v_s                m/s                            rad/s (omega_s, Table 1)
eps                m/s                            rad/s (FrictionParams.eps_slip)
force              N                              N; the torque of Eq. 26 is r0 times it
=================  =============================  ====================================

Smoothing.  The LuGre state equation contains |v|, whose kink at zero slip makes the vector field
non-differentiable exactly where stick-slip lives: adaptive step-size control rejects steps around
every velocity reversal and gradients with respect to parameters pick up a discontinuous term.
``smooth_abs`` replaces |v| by sqrt(v^2 + eps^2).  The width eps is a numerical parameter, not
physics: it must be small compared with every slip velocity that matters for the result (for the
sticking phase, the creep velocity dF/dt / sigma0), so that halving it does not move the results;
tests/test_friction.py checks exactly that for the Canudas de Wit benchmark.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

__all__ = [
    "smooth_abs",
    "smooth_sign",
    "stribeck_curve",
    "lugre_state_rate",
    "lugre_force",
    "quasistatic_force",
    "taylor_force",
    "steady_state_force",
]

Scalarish = Float[ArrayLike, "*shape"]


def smooth_abs(x: Scalarish, eps: Scalarish) -> Float[Array, "*shape"]:
    """Smooth absolute value sqrt(x^2 + eps^2), the |.| of Eq. 27 without its kink at 0.

    Args:
        x: the argument (any unit).
        eps: smoothing width, same unit as ``x``, > 0.  It overestimates |x| by at most eps (at
            x = 0) and by eps^2 / (2 |x|) for |x| >> eps; choose it small enough that halving it
            leaves the results unchanged to the accuracy needed.

    Returns:
        sqrt(x^2 + eps^2), infinitely differentiable, with d/dx = 0 at x = 0.
    """
    x = jnp.asarray(x)
    return jnp.sqrt(x * x + jnp.asarray(eps) ** 2)


def smooth_sign(x: Scalarish, eps: Scalarish) -> Float[Array, "*shape"]:
    """Smooth sign x / sqrt(x^2 + eps^2), the sgn(.) of Eqs. 31-33 with the same width as |.|.

    Using the same eps as ``smooth_abs`` keeps smooth_abs(x) * smooth_sign(x) = x identically, which is
    what makes the quasi-static reduction (Eq. 31) the exact fixed point of the smoothed Eq. 27.

    Args:
        x: the argument (slip velocity), any shape.
        eps: smoothing width, unit of ``x``.

    Returns:
        Values in (-1, 1), the shape of ``x``.
    """
    x = jnp.asarray(x)
    return x / smooth_abs(x, eps)


def stribeck_curve(
    v: Scalarish, F_C: Scalarish, F_S: Scalarish, v_s: Scalarish, exponent: float = 2
) -> Float[Array, "*shape"]:
    """Stribeck curve g(v) = F_C + (F_S - F_C) exp(-|v / v_s|^exponent)  (Eq. 28 is exponent 2).

    Args:
        v: slip velocity (m/s or rad/s).
        F_C: Coulomb friction level, N (g at large |v|).
        F_S: static (Stribeck) friction level, N (g at v = 0); F_C < F_S.
        v_s: Stribeck velocity, same unit as ``v``.
        exponent: shape exponent of the decay (2 in Eq. 28 and in Canudas de Wit et al. 1995).

    Returns:
        g(v) in N, even in v, between F_C and F_S.
    """
    u = jnp.asarray(v) * (1.0 / jnp.asarray(v_s))
    # For the paper's exponent 2, u*u avoids |u|**p, whose derivative with respect to p is 0*log(0)
    # = NaN at u = 0 and whose derivative with respect to u is infinite there for p < 1.
    if isinstance(exponent, (int, float)) and exponent == 2:
        decay = jnp.exp(-(u * u))
    else:
        decay = jnp.exp(-(jnp.abs(u) ** exponent))
    F_C, F_S = jnp.asarray(F_C), jnp.asarray(F_S)
    return F_C + (F_S - F_C) * decay


def lugre_state_rate(
    v: Scalarish,
    z: Scalarish,
    sigma0: Scalarish,
    F_C: Scalarish,
    F_S: Scalarish,
    v_s: Scalarish,
    eps: Scalarish,
) -> Float[Array, "*shape"]:
    """LuGre bristle-state rate dz/dt = v - sigma0 |v| z / g(v)  (Eq. 27; Canudas de Wit 1995 Eq. 3).

    Canudas de Wit et al. write dz/dt = v - |v| z / g_CdW(v) with g_CdW = g / sigma0 in length units;
    here g is the force-valued Stribeck curve of Eq. 28, so sigma0 appears explicitly as in Eq. 27.

    Args:
        v: slip velocity of the contact (m/s, or rad/s at the USM where v = omega_st - omega).
        z: bristle deflection / internal friction state (m, or rad: xi of Eq. 27).
        sigma0: bristle stiffness (N/m, or N/rad).
        F_C: Coulomb friction, N.
        F_S: static friction, N.
        v_s: Stribeck velocity (unit of ``v``).
        eps: smoothing width of |v| (unit of ``v``); see ``smooth_abs``.

    Returns:
        dz/dt in the unit of ``v``.
    """
    v = jnp.asarray(v)
    return v - sigma0 * smooth_abs(v, eps) * jnp.asarray(z) / stribeck_curve(v, F_C, F_S, v_s)


def lugre_force(
    v: Scalarish,
    z: Scalarish,
    zdot: Scalarish,
    sigma0: Scalarish,
    sigma1: Scalarish,
    sigma2: Scalarish = 0.0,
) -> Float[Array, "*shape"]:
    """LuGre friction force F = sigma0 z + sigma1 dz/dt + sigma2 v.

    The first two terms are the bracket of Eq. 26 (the USM contact torque is r0 times it); sigma2 v
    is the viscous term of Canudas de Wit et al. 1995 (Eq. 4 there), absent from the paper (0).

    Args:
        v: slip velocity (m/s or rad/s); only the viscous term uses it.
        z: bristle state (m or rad).
        zdot: its rate, normally ``lugre_state_rate(v, z, ...)`` (unit of ``v``).
        sigma0: bristle stiffness (N/m or N/rad).
        sigma1: bristle (micro-)damping (N s/m or N s/rad).
        sigma2: viscous friction coefficient (N s/m or N s/rad), default 0.

    Returns:
        The force, N, that the contact transmits in the direction of positive slip.
    """
    return (
        jnp.asarray(sigma0) * jnp.asarray(z)
        + jnp.asarray(sigma1) * jnp.asarray(zdot)
        + jnp.asarray(sigma2) * jnp.asarray(v)
    )


def quasistatic_force(
    v: Scalarish, F_C: Scalarish, F_S: Scalarish, v_s: Scalarish, eps: Scalarish
) -> Float[Array, "*shape"]:
    """Quasi-static LuGre force g(v) sgn(v)  (Eqs. 30-32: xi' = 0, xi = g sgn / sigma0).

    Setting dz/dt = 0 in the smoothed Eq. 27 gives z = g(v) smooth_sign(v) / sigma0 exactly, so the
    force sigma0 z + sigma1 * 0 is g(v) smooth_sign(v): the right-hand side of Eq. 32 divided by r0.
    sigma0 and sigma1 drop out, so this reduced model cannot identify them.

    Args:
        v: slip velocity (m/s or rad/s; omega_st - omega at the USM).
        F_C: Coulomb friction, N.
        F_S: static (breakaway) friction, N.
        v_s: Stribeck velocity (unit of ``v``).
        eps: smoothing width of sgn (unit of ``v``).

    Returns:
        Force in N.
    """
    return stribeck_curve(v, F_C, F_S, v_s) * smooth_sign(v, eps)


def taylor_force(
    v: Scalarish, F_C: Scalarish, F_S: Scalarish, v_s: Scalarish, eps: Scalarish
) -> Float[Array, "*shape"]:
    """Paper's Taylor-expanded quasi-static force [F_S - (F_S - F_C) v^2 / v_s^2] sgn(v)  (Eq. 33).

    It is g(v) sgn(v) with exp(-u^2) ~ 1 - u^2, u = v / v_s: it agrees with ``quasistatic_force``
    up to (F_S - F_C) u^4 / 2.  Beyond that range it is not a friction law: the bracket changes sign
    at |v| = v_s sqrt(F_S / (F_S - F_C)) (4.12 rad/s for Table 1) and the force then pushes against
    the slip, growing without bound.  Like Eq. 32, sigma0 (and sigma1) drop out, so it cannot
    identify sigma0.  Kept only as the paper's optional reduced model.

    Args:
        v: slip velocity (m/s or rad/s).
        F_C: Coulomb friction, N.
        F_S: static (breakaway) friction, N.
        v_s: Stribeck velocity (unit of ``v``).
        eps: smoothing width of sgn (unit of ``v``).

    Returns:
        Force in N.
    """
    u = jnp.asarray(v) / v_s
    F_C, F_S = jnp.asarray(F_C), jnp.asarray(F_S)
    return (F_S - (F_S - F_C) * u * u) * smooth_sign(v, eps)


def steady_state_force(
    v: Scalarish, F_C: Scalarish, F_S: Scalarish, v_s: Scalarish, sigma2: Scalarish = 0.0
) -> Float[Array, "*shape"]:
    """LuGre steady-state (constant-velocity) force g(v) sgn(v) + sigma2 v  (CdW 1995 Eq. 5).

    Exact, unsmoothed sign: this is the analytic curve that the dynamic model reaches at constant
    slip, to be used as a reference and for plotting (not inside an ODE: sgn jumps at v = 0).

    Args:
        v: constant slip velocity (m/s or rad/s).
        F_C: Coulomb friction, N.
        F_S: static (breakaway) friction, N.
        v_s: Stribeck velocity (unit of ``v``).
        sigma2: viscous coefficient (N s/m or N s/rad), default 0 as in the paper.

    Returns:
        Force in N.
    """
    v = jnp.asarray(v)
    return stribeck_curve(v, F_C, F_S, v_s) * jnp.sign(v) + sigma2 * v
