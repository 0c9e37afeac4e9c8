"""Hertz point-contact stiffness of the flywheel's deep-groove ball bearings (paper Sec. III.C).

Chain of the paper's equations, as implemented here::

    gyroscopic radial load    F_r = |omega| I_p |Omega| / l                      (Eq. 10)
    bearing coefficient       gamma = d cos(alpha0) / D_m                        (Eq. 17)
    curvature sums            sum_rho_i, sum_rho_o                               (Eqs. 15, 16)
    curvature differences     F(rho)_i, F(rho)_o       (Harris & Kotzalas; not printed in the paper)
    contact ellipse           kappa = a/b from F(rho), exact K(m), E(m), m = 1 - 1/kappa^2  (Eq. 13)
    equivalent modulus        2/E_eq = (1 - nu_r^2)/E_r + (1 - nu_R^2)/E_R       (Eq. 14)
    ball deflection           delta = c Q^(2/3),
                              c = (4.5 K^3 sum_rho / (pi^2 E_eq^2 kappa^2 E))^(1/3)   (Eqs. 11, 12)
    most loaded ball          Q_d = 4.37 F_r / Z  (Stribeck)                     (Eq. 18)
    total deflection          delta = (A + B) F_r^(2/3),  A = c_i (4.37/Z)^(2/3),
                              B = c_o (4.37/Z)^(2/3)                             (Eqs. 19-21)
    radial stiffness          k = (3/2) (A + B)^-1 (F_r + preload)^(1/3)         (Eq. 22 + preload)
    rocking stiffness         k_phi = k l^2 / 2                                  (Eq. 24)

Deviations from the printed text (see also MODEL_NOTES.md):

* Eq. 10 is printed as omega I_p Omega / l; a load is a magnitude, so |omega| |Omega| is used, with
  |omega| smoothed (``smooth_magnitude``) because the gimbal rate crosses zero.
* Eq. 13 defines the ellipse through its eccentricity only; kappa itself is solved exactly from the
  curvature difference (``solve_ellipticity``), not from the Hamrock-Brewe fits (1-3 % off here).
* Eq. 20 is labelled delta_i but is delta_o (outer raceway).
* Eq. 22 gets a bearing preload added to the load, so that k is finite and smooth at F_r = 0 (gimbal
  at rest); ``preload = 0`` recovers the printed form.
* Eq. 18 ignores the contact angle that Eq. 17 uses; kept as printed.

All functions are pure JAX, elementwise in the loads, and differentiable with respect to every
field of ``BearingParams`` and to the loads (``jit``, ``vmap``, ``grad``, ``jacfwd``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._cbrt import nonnegative_cbrt
from ._elliptic import ellipke_complementary
from ._params import BearingParams

__all__ = [
    "HertzContact",
    "NEWTON_STEPS",
    "STRIBECK_FACTOR",
    "bearing_gamma",
    "contact_constants",
    "curvature_differences",
    "curvature_sums",
    "deflection_coefficient",
    "ellipticity_residual",
    "equivalent_modulus",
    "gyroscopic_radial_load",
    "radial_stiffness",
    "rotational_stiffness",
    "smooth_magnitude",
    "solve_ellipticity",
]

Scalar = Float[Array, ""]

# Stribeck's load share of the most heavily loaded ball, Q_d = 4.37 F_r / Z (Eq. 18).
STRIBECK_FACTOR: float = 4.37

# Newton steps of the ellipticity solve.  The Hamrock-Brewe start is within ~3.5 % for F <= 0.95
# (Table 1: F = 0.891, 0.955), 10 % off at F = 0.99 and ~60 % at F = 0.9999; from there Newton reaches
# machine precision in 6 steps for 0.001 <= F <= 0.99999 (checked against brentq); 8 leaves margin.
# Read when ``_newton_solve`` is first traced.
NEWTON_STEPS: int = 8


# --------------------------------------------------------------------------------------------
# Geometry (Eqs. 15-17 and Harris' curvature difference).


def bearing_gamma(b: BearingParams) -> Scalar:
    """Bearing coefficient gamma = d cos(alpha0) / D_m (Eq. 17), dimensionless.

    Args:
        b: ``BearingParams`` (ball diameter d, pitch diameter D_m in m; contact angle alpha0 in rad).

    Returns:
        gamma, dimensionless.
    """
    return b.d * jnp.cos(b.alpha0) / b.D_m


def curvature_sums(b: BearingParams) -> tuple[Scalar, Scalar]:
    """Curvature sums (sum_rho_inner, sum_rho_outer) of the ball/raceway contacts, 1/m (Eqs. 15, 16).

    sum_rho_i = (4 + 2 gamma/(1 - gamma) - 1/f_i) / d,   sum_rho_o = (4 - 2 gamma/(1 + gamma) - 1/f_o) / d.
    (The paper's sentence after Eq. 14 swaps "outer" and "inner"; the formulas are the standard ones.)

    Args:
        b: ``BearingParams``.

    Returns:
        (sum_rho_inner, sum_rho_outer), 1/m.
    """
    g = bearing_gamma(b)
    inner = (4.0 + 2.0 * g / (1.0 - g) - 1.0 / b.f_i) / b.d
    outer = (4.0 - 2.0 * g / (1.0 + g) - 1.0 / b.f_o) / b.d
    return inner, outer


def curvature_differences(b: BearingParams) -> tuple[Scalar, Scalar]:
    """Curvature differences (F_rho_inner, F_rho_outer), dimensionless, 0 < F < 1.

    Not printed in the paper (it is what fixes the ellipse of Eq. 13).  Harris & Kotzalas,
    F(rho) = [(rho_I1 - rho_I2) + (rho_II1 - rho_II2)] / sum_rho with ball curvatures
    rho_I1 = rho_I2 = 2/d, so for a deep-groove ball bearing::

        F_i = (1/f_i + 2 gamma/(1 - gamma)) / (4 - 1/f_i + 2 gamma/(1 - gamma))
        F_o = (1/f_o - 2 gamma/(1 + gamma)) / (4 - 1/f_o - 2 gamma/(1 + gamma))

    Args:
        b: ``BearingParams``.

    Returns:
        (F_rho_inner, F_rho_outer), dimensionless.
    """
    g = bearing_gamma(b)
    ti = 2.0 * g / (1.0 - g)
    to = 2.0 * g / (1.0 + g)
    inner = (1.0 / b.f_i + ti) / (4.0 - 1.0 / b.f_i + ti)
    outer = (1.0 / b.f_o - to) / (4.0 - 1.0 / b.f_o - to)
    return inner, outer


def equivalent_modulus(b: BearingParams) -> Scalar:
    """Equivalent elastic modulus E_eq of the ball/raceway pair, Pa (Eq. 14):
    2/E_eq = (1 - nu_r^2)/E_r + (1 - nu_R^2)/E_R.  (Harris' E'; the paper calls it E.)"""
    return 2.0 / ((1.0 - b.nu_r**2) / b.E_r + (1.0 - b.nu_R**2) / b.E_R)


# --------------------------------------------------------------------------------------------
# Contact ellipse: kappa from F(rho), exactly.


def ellipticity_residual(kappa: ArrayLike, F_rho: ArrayLike) -> Float[Array, ...]:
    """F(kappa) - F_rho with F(kappa) = ((kappa^2 + 1) E(m) - 2 K(m)) / ((kappa^2 - 1) E(m)).

    m = 1 - 1/kappa^2 (scipy's parameter convention, Eq. 13 with e^2 = m); K, E are evaluated from
    the complementary parameter 1/kappa^2 so that elongated ellipses (m near 1) stay accurate.
    Valid for kappa > 1 (at kappa = 1 the quotient is 0/0).
    """
    kappa = jnp.asarray(kappa, dtype=jnp.result_type(float))
    k2 = kappa * kappa
    K, E = ellipke_complementary(1.0 / k2)
    return ((k2 + 1.0) * E - 2.0 * K) / ((k2 - 1.0) * E) - F_rho


def _hamrock_brewe_kappa(F_rho: Array) -> Array:
    # Only the Newton start: kappa ~ 1.0339 (R_y/R_x)^0.636 with R_y/R_x = (1 + F)/(1 - F).
    return 1.0339 * ((1.0 + F_rho) / (1.0 - F_rho)) ** 0.636


def _dresidual_dkappa(kappa: Array, F_rho: Array) -> Array:
    # Elementwise function of kappa, so a JVP with a ones tangent is its derivative, any shape.
    return jax.jvp(lambda k: ellipticity_residual(k, F_rho), (kappa,), (jnp.ones_like(kappa),))[1]


def _newton_step(_, carry):
    kappa, F_rho = carry
    step = ellipticity_residual(kappa, F_rho) / _dresidual_dkappa(kappa, F_rho)
    # Keep iterates in kappa > 1 (the residual is 0/0 at kappa = 1): never move more than half way
    # towards 1.  Inactive near the root, so it does not change the converged value.
    return jnp.maximum(kappa - step, 0.5 * (1.0 + kappa)), F_rho


# stays rather than optimistix.Newton: elementwise, so a step is one JVP and a division (optimistix
# solves a linear system over the whole array) with a fixed trip count (no data-dependent stop)
@jax.jit
def _newton_solve(F_rho: Array) -> Array:
    # fori_loop with a static trip count rather than unrolling: an 8-fold copy of the residual and
    # its JVP made every jit of the stiffness seconds slower to compile.  Module-level jit so that
    # eager calls reuse one compiled loop instead of re-tracing it.
    return jax.lax.fori_loop(0, NEWTON_STEPS, _newton_step, (_hamrock_brewe_kappa(F_rho), F_rho))[0]


@jax.custom_jvp
def solve_ellipticity(F_rho: ArrayLike) -> Float[Array, ...]:
    """Ellipticity kappa = a/b >= 1 of the Hertz contact ellipse from the curvature difference F(rho).

    Solves F_rho = ((kappa^2 + 1) E(m) - 2 K(m)) / ((kappa^2 - 1) E(m)), m = 1 - 1/kappa^2, exactly
    (the relation behind Eq. 13; Harris & Kotzalas), elementwise for 0 < F_rho < 1.  Start: the
    Hamrock-Brewe fit kappa0 = 1.0339 ((1+F)/(1-F))^0.636; then ``NEWTON_STEPS`` fixed Newton steps
    (no data-dependent loop, so it works under jit and vmap).

    Derivatives are not taken through the iterations: a ``jax.custom_jvp`` applies the implicit
    function theorem, dkappa/dF_rho = 1 / (dF/dkappa) at the solution (forward and reverse mode,
    and higher orders, since the rule is itself differentiable).

    Args:
        F_rho: curvature difference(s), 0 < F_rho < 1, any shape.

    Returns:
        kappa, same shape.
    """
    return _newton_solve(jnp.asarray(F_rho, dtype=jnp.result_type(float)))


@solve_ellipticity.defjvp
def _solve_ellipticity_jvp(primals, tangents):
    (F_rho,), (dF,) = primals, tangents
    F_rho = jnp.asarray(F_rho, dtype=jnp.result_type(float))
    kappa = solve_ellipticity(F_rho)
    # residual(kappa(F), F) = 0 and d residual / dF_rho = -1  =>  dkappa = dF / (d residual / dkappa).
    return kappa, dF / _dresidual_dkappa(kappa, F_rho)


# --------------------------------------------------------------------------------------------
# Contact constants (Eqs. 11-14) and the bearing deflection coefficient (Eqs. 18-21).


class HertzContact(NamedTuple):
    """Hertz constants of one ball/raceway contact (all float64 arrays).

    sum_rho: curvature sum, 1/m (Eqs. 15/16).  F_rho: curvature difference, 1.  kappa: ellipticity
    a/b, 1.  K, E: complete elliptic integrals at m = 1 - 1/kappa^2, 1.  deflection_constant: c of
    delta = c Q^(2/3) (Eqs. 11/12), m/N^(2/3).
    """

    sum_rho: Array
    F_rho: Array
    kappa: Array
    K: Array
    E: Array
    deflection_constant: Array


def _contact(sum_rho: Array, F_rho: Array, E_eq: Array) -> HertzContact:
    kappa = solve_ellipticity(F_rho)
    K, E = ellipke_complementary(1.0 / kappa**2)
    c = jnp.cbrt(4.5 * K**3 * sum_rho / (jnp.pi**2 * E_eq**2 * kappa**2 * E))
    return HertzContact(sum_rho=sum_rho, F_rho=F_rho, kappa=kappa, K=K, E=E, deflection_constant=c)


def contact_constants(b: BearingParams) -> tuple[HertzContact, HertzContact]:
    """Hertz constants (inner, outer) of the ball/raceway contacts (Eqs. 11-17).

    deflection_constant c, m/N^(2/3): delta = c Q^(2/3), c = (4.5 K^3 sum_rho / (pi^2 E_eq^2 kappa^2 E))^(1/3)
    (Eqs. 11, 12; identical to Harris' delta = (2K/pi) (pi/(2 kappa^2 E))^(1/3) (3Q/(E' sum_rho))^(2/3)
    sum_rho/2).  For Table 1: inner kappa 11.077, K 3.7969, E 1.01344, c 1.50385e-7; outer kappa
    6.357, K 3.2499, E 1.03410, c 1.62699e-7.

    Args:
        b: ``BearingParams``.

    Returns:
        (inner, outer) ``HertzContact``: curvature sum ``sum_rho`` (1/m) and difference ``F_rho``,
        ellipticity ``kappa``, elliptic integrals ``K`` and ``E``, ``deflection_constant`` c
        (m/N^(2/3)).
    """
    s_i, s_o = curvature_sums(b)
    F_i, F_o = curvature_differences(b)
    E_eq = equivalent_modulus(b)
    return _contact(s_i, F_i, E_eq), _contact(s_o, F_o, E_eq)


def deflection_coefficient(b: BearingParams) -> Scalar:
    """A + B of Eq. 21, m/N^(2/3): delta_i + delta_o = (A + B) F_r^(2/3).

    A = c_i (4.37/Z)^(2/3), B = c_o (4.37/Z)^(2/3) with the Stribeck load Q_d = 4.37 F_r / Z (Eq. 18)
    of the most loaded ball.  The paper's 2.0573 (Eqs. 19, 20) is 4.37^(2/3) (4.5/pi^2)^(1/3) =
    2.05727; computing from c keeps the full precision.  Default bearing: 2.0921e-7 m/N^(2/3).
    This solves the two ellipses; compute it once per parameter set and pass it as ``coefficient``.

    Args:
        b: ``BearingParams``.

    Returns:
        A + B, m/N^(2/3).
    """
    inner, outer = contact_constants(b)
    return (inner.deflection_constant + outer.deflection_constant) * (STRIBECK_FACTOR / b.Z) ** (2.0 / 3.0)


# --------------------------------------------------------------------------------------------
# Loads and stiffnesses (Eqs. 10, 22, 24).


def smooth_magnitude(x: ArrayLike, eps: ArrayLike) -> Float[Array, ...]:
    """Smooth |x|: x^2 / sqrt(x^2 + eps^2).

    Exactly 0 at x = 0 with zero slope (so a resting gimbal puts no load on the bearing), C-infinity,
    never above |x|, and |x| - smooth_magnitude(x) ~ eps^2 / (2|x|) for |x| >> eps (relative eps^2/(2x^2):
    ~1e-7 at 120 deg/s with eps = 1e-3 rad/s).  Chosen over sqrt(x^2 + eps^2) (not 0 at 0) and
    sqrt(x^2 + eps^2) - eps (0 at 0, but off by eps everywhere: relative 5e-4 at 120 deg/s).
    """
    x = jnp.asarray(x, dtype=jnp.result_type(float))
    return x * x / jnp.sqrt(x * x + eps * eps)


def gyroscopic_radial_load(
    b: BearingParams, I_p: ArrayLike, gimbal_rate: ArrayLike, spin_rate: ArrayLike
) -> Float[Array, ...]:
    """Gyroscopic radial bearing load F_r = |omega| I_p |Omega| / l, N (Eq. 10 with magnitudes).

    I_p: polar inertia, kg m^2.  gimbal_rate omega, spin_rate Omega: rad/s.  l = ``b.l``, m.
    Deviation: Eq. 10 prints omega I_p Omega / l, which goes negative for negative gimbal rate; the
    load is its magnitude (MODEL_NOTES).  |omega| is ``smooth_magnitude(omega, b.eps_rate)``, because the
    gimbal rate passes through zero in operation.  |Omega| is the exact ``jnp.abs``: the spin is held
    at a constant, non-zero speed by the BLDC loop (either direction allowed); its kink at Omega = 0
    only matters for a flywheel at rest, where the load vanishes anyway (JAX's derivative there is 0).

    Args:
        b: ``BearingParams`` (spacing ``l``, m; smoothing width ``eps_rate``, rad/s).
        I_p: polar inertia of the flywheel, kg m^2.
        gimbal_rate: omega, rad/s, any shape (broadcast).
        spin_rate: Omega, rad/s.

    Returns:
        F_r, N, the broadcast shape.
    """
    spin = jnp.asarray(spin_rate, dtype=jnp.result_type(float))
    return smooth_magnitude(gimbal_rate, b.eps_rate) * (I_p / b.l) * jnp.abs(spin)


def radial_stiffness(b: BearingParams, F_r: ArrayLike, coefficient: ArrayLike | None = None) -> Float[Array, ...]:
    """Radial bearing stiffness k = dF_r/d delta = (3/2) (A + B)^-1 (F_r + preload)^(1/3), N/m (Eq. 22).

    F_r: radial load, N (>= 0, e.g. ``gyroscopic_radial_load``).  ``coefficient``: a precomputed
    ``deflection_coefficient(b)`` (A + B, m/N^(2/3)), so that a vector field evaluated every step does
    not re-solve the contact ellipses; by default it is computed from ``b``.
    Deviation: ``b.preload`` (N) is added to the load; as printed (preload 0) k = 0 and dk/dF_r is
    infinite at F_r = 0 (gimbal at rest).  preload = 0 recovers Eq. 22: ~2.71e7 N/m at F_r = 54 N.

    Args:
        b: ``BearingParams`` (``preload``, N).
        F_r: radial load, N, any shape.
        coefficient: A + B (``deflection_coefficient(b)``), m/N^(2/3); default computed from ``b``.

    Returns:
        k, N/m, the shape of ``F_r``.
    """
    if coefficient is None:
        coefficient = deflection_coefficient(b)
    return 1.5 / jnp.asarray(coefficient) * nonnegative_cbrt(jnp.asarray(F_r, dtype=jnp.result_type(float)) + b.preload)


def rotational_stiffness(b: BearingParams, F_r: ArrayLike, coefficient: ArrayLike | None = None) -> Float[Array, ...]:
    """Rocking (tilt) stiffness of the bearing pair k_phi = k l^2 / 2, N m/rad (Eq. 24).

    k = ``radial_stiffness(b, F_r, coefficient)`` (N/m, with the preload), l = ``b.l`` (m), the
    bearing spacing.  ~1.35e5 N m/rad at F_r = 54 N with preload 0.

    Args:
        b: ``BearingParams``.
        F_r: radial load, N, any shape.
        coefficient: A + B, m/N^(2/3); default computed from ``b``.

    Returns:
        k_phi, N m/rad, the shape of ``F_r``.
    """
    return 0.5 * radial_stiffness(b, F_r, coefficient) * b.l**2
