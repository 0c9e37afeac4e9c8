"""The flexible mount of the test stand as a measurement model: one implementation (JAX) for the
synthesizer and the fit.

The paper's stand (Sec. V, Fig. 23) has a resonance near 66 Hz: the CMG sits on three force
sensors, the base reacts to the gimbal's torque, and the encoder (fixed to the base) reads the
gimbal relative to it.  Modelled as a second-order filter driven by the gimbal acceleration,

    m'' + 2 zeta w m' + w^2 m = theta''(t),   w = 2 pi f_m,   m(0) = m'(0) = 0,
    reading = theta + g m,

(f_m in Hz, zeta and g dimensionless; m in rad).  ``mount_response`` computes m exactly for a
cubic-Hermite theta between the samples (see its docstring); it is pure JAX, so the fit
differentiates it (forward and reverse mode) with respect to f_m, zeta, theta and omega, and
``identification.experiments._synthesize`` calls the same function on NumPy arrays.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["MOUNT_OVERSAMPLE", "MountParams", "check_uniform", "mount_reading", "mount_response", "oversampled_times"]

# The mount filter is driven by the trajectory on a grid this many times finer than the samples
# (the synthesizer's and the fit's default: the same grid gives the same discrete response).
MOUNT_OVERSAMPLE = 10
# Scaling and squaring of the 6x6 step matrix with a fixed number of squarings (a traced
# parameter cannot choose it): ||A h|| <= 2**24 * 0.25 covers w^2 h up to ~4e6 (any resonance
# below Nyquist at any sampling rate a log can have); the Taylor series of the scaled matrix
# then converges to double precision in 12 terms.
_SQUARINGS = 24
_TAYLOR_TERMS = 12


class MountParams(NamedTuple):
    """The mount: resonance f_m (Hz), damping ratio zeta (1), gain g (1: how much of the mount's
    motion the encoder reads; g = J_g / J_m for a base of inertia J_m)."""

    resonance_Hz: float | jax.Array = 66.0
    damping_ratio: float | jax.Array = 0.05
    gain: float | jax.Array = 0.1


# stays rather than jax.scipy.linalg.expm: on this matrix ours matches scipy.linalg.expm to 1e-15,
# jax's to 1e-12..7e-11 (66 and 440 Hz), and its reverse-mode program compiles ~4x slower
def _expm(a: jax.Array) -> jax.Array:
    """exp(a) of a small matrix by a fixed scaling and squaring of its Taylor series, squaring
    E = exp(x) - I as (I + E)^2 - I = 2E + E^2 so that the small entries keep their precision."""
    eye = jnp.eye(a.shape[0], dtype=a.dtype)
    x = a / 2.0**_SQUARINGS

    # loops with fixed trip counts (a scan each): short programs that compile fast, and reverse-
    # mode differentiable
    def taylor(k, te):
        term, e = te
        term = term @ x / k
        return term, e + term

    _, e = jax.lax.fori_loop(2, _TAYLOR_TERMS + 1, taylor, (x, x))
    e = jax.lax.fori_loop(0, _SQUARINGS, lambda _, e: 2.0 * e + e @ e, e)
    return eye + e


@jax.jit
def mount_response(t, theta, omega, resonance_Hz, damping_ratio) -> jax.Array:
    """Response m(t_k) (rad) of the mount to the gimbal motion, exact for a cubic-Hermite theta.

    t, theta, omega: shape (n,), uniformly spaced times (s), the gimbal angle (rad) and rate
    (rad/s) there.  Between two samples theta is the cubic Hermite interpolant of (theta_k,
    omega_k) and (theta_k+1, omega_k+1), so theta'' is linear there; the 2nd-order system with that
    polynomial input is a 6x6 linear system (state m, m', theta, theta', theta'', theta'''),
    integrated exactly over each step by its matrix exponential, then the 2x2 recurrence is scanned.
    Returns shape (n,), m(t_0) = 0.  Traceable (jit, vmap, jvp, grad).
    """
    t = jnp.asarray(t, jnp.float64)
    theta = jnp.asarray(theta, jnp.float64)
    omega = jnp.asarray(omega, jnp.float64)
    n = t.shape[0]
    if n < 2:
        return jnp.zeros(n)
    h = (t[-1] - t[0]) / (n - 1)
    w = 2 * math.pi * jnp.asarray(resonance_Hz, jnp.float64)
    z = jnp.asarray(damping_ratio, jnp.float64)
    one = jnp.ones(())
    a = jnp.zeros((6, 6))
    a = a.at[0, 1].set(one).at[1, 0].set(-w * w).at[1, 1].set(-2.0 * z * w).at[1, 4].set(one)
    a = a.at[2, 3].set(one).at[3, 4].set(one).at[4, 5].set(one)
    phi = _expm(a * h)
    d = theta[1:] - theta[:-1] - omega[:-1] * h
    e = omega[1:] - omega[:-1]
    q3 = (6.0 * e * h - 12.0 * d) / h**3
    q2 = e / h - 0.5 * q3 * h
    forcing = jnp.stack([theta[:-1], omega[:-1], q2, q3], axis=1) @ phi[:2, 2:].T
    step = phi[:2, :2]

    def advance(x, f):
        x = step @ x + f
        return x, x[0]

    _, m = jax.lax.scan(advance, jnp.zeros(2), forcing)
    return jnp.concatenate([jnp.zeros(1), m])


def oversampled_times(t, k: int):
    """The grid k times finer than the uniform sample times t (shape (n,) -> ((n - 1) k + 1,)),
    containing every t_i at index i k.  NumPy in, NumPy out; traced in, traced out."""
    xp = np if isinstance(t, np.ndarray) else jnp
    frac = xp.arange(k) / k
    inner = (t[:-1, None] + (t[1:] - t[:-1])[:, None] * frac[None, :]).reshape(-1)
    return xp.concatenate([inner, t[-1:]])


def mount_reading(t_fine, theta_fine, omega_fine, mount: MountParams, k: int) -> jax.Array:
    """What the encoder reads at the samples, theta + g m (rad), from the gimbal motion on the
    k-times finer grid ``oversampled_times(t, k)``: shape ((n - 1) k + 1,) -> (n,).

    Args:
        t_fine: the fine, uniformly spaced times (s), ``oversampled_times(t, k)``, shape
            ((n - 1) k + 1,).
        theta_fine: the gimbal angle theta (rad) at ``t_fine``, same shape.
        omega_fine: the gimbal rate theta' (rad/s) at ``t_fine``, same shape.
        mount: ``MountParams``: resonance f_m (Hz), damping ratio zeta (1) and gain g (1).
        k: the oversampling factor of ``t_fine`` over the sample times (``MOUNT_OVERSAMPLE`` by
            default in the synthesizer and the fit).

    Returns:
        The encoder reading theta + g m (rad) at the sample times t_i = ``t_fine[i k]``, shape (n,);
        m from ``mount_response`` (m(t_0) = 0).  Pure JAX, traceable.
    """
    m = mount_response(t_fine, theta_fine, omega_fine, mount.resonance_Hz, mount.damping_ratio)
    return jnp.asarray(theta_fine)[::k] + mount.gain * m[::k]


def check_uniform(t, what: str) -> None:
    """Raise ValueError naming ``what`` unless t (NumPy) is uniformly spaced (the mount's exact
    step needs one step size)."""
    t = np.asarray(t, np.float64)
    if t.size < 2:
        return
    h = float(t[-1] - t[0]) / (t.size - 1)
    if not np.all(np.abs(np.diff(t) - h) <= 1e-9 * h + 1e-15):
        raise ValueError(
            f"{what}: the mount model needs uniformly spaced time stamps. "
            "Fix: resample the log, or fit without the mount"
        )
