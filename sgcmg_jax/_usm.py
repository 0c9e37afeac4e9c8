"""Travelling-wave speed of the ultrasonic-motor stator (Eq. 29, corrected).

The stator's wave speed omega_st is the velocity that the LuGre contact (Eq. 27, ``_friction``)
sees on the stator side: the slip is omega_st - omega.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._params import USMParams

__all__ = ["stator_wave_speed", "stator_wave_speed_printed"]


def stator_wave_speed(
    usm: USMParams, f_drive: Float[ArrayLike, "*s"], V0: Float[ArrayLike, "*s"], alpha: Float[ArrayLike, "*s"]
) -> Float[Array, "*s"]:
    """Maximum tangential speed of the stator's travelling wave, rad/s (Eq. 29, corrected).

        omega_st = c V0 2 pi f / sqrt((1 - f^2/f_n^2)^2 + (2 zeta f/f_n)^2) * sin(alpha)

    i.e. c V0 times the stator velocity response of a damped single-mode oscillator.  The paper prints
    the first radicand term without its square, (1 - f^2/f_n^2); at the Table 2 drive (f = 45 kHz
    above f_n = 40 kHz) that radicand is negative (-0.265 + 0.0005) and omega_st would be imaginary.
    The square is what the oscillator response gives, and it is used here (docs/model.md lists the
    deviation; ``stator_wave_speed_printed`` keeps the printed form).

    Which amplitude enters: V0 is the number printed in Table 2, 400 V, which the paper labels
    "peak to peak".  No conversion to a zero-to-peak (200 V) or RMS (141 V) value is applied: the
    paper gives c (Table 1, 1.74e-9, no unit) without saying which amplitude it was fitted with, so
    the printed number is taken literally.  With V0 = 400 this gives omega_st = 0.738 rad/s
    (42.3 deg/s) at the Table 2 drive (f = 45 kHz, alpha = pi/2), the value MODEL_NOTES quotes.
    Passing the zero-to-peak 200 V would halve it; the choice is absorbed by c in identification.

    Args:
        usm: motor parameters; uses ``c_mech`` (1/V, i.e. (rad/s) per (V rad/s)), ``f_n`` (Hz) and
            ``zeta`` (1).
        f_drive: drive frequency f, Hz.
        V0: drive voltage amplitude, V, as printed in Table 2 (400 V, peak to peak).
        alpha: phase difference between the two drive voltages, rad; sin(alpha) sets direction and
            magnitude (pi/2 forward, -pi/2 reverse).

    Returns:
        omega_st in rad/s, smooth in all arguments (the radicand is > 0 for zeta > 0).
    """
    r = jnp.asarray(f_drive) / usm.f_n
    radicand = (1.0 - r * r) ** 2 + (2.0 * usm.zeta * r) ** 2
    return usm.c_mech * V0 * 2.0 * jnp.pi * f_drive / jnp.sqrt(radicand) * jnp.sin(alpha)


def stator_wave_speed_printed(
    usm: USMParams, f_drive: Float[ArrayLike, "*s"], V0: Float[ArrayLike, "*s"], alpha: Float[ArrayLike, "*s"]
) -> Float[Array, "*s"]:
    """Eq. 29 exactly as printed, sqrt((1 - f^2/f_n^2) + (2 zeta f/f_n)^2): for documentation only.

    Returns NaN wherever the printed radicand is negative, which includes the paper's own operating
    point f = 45 kHz > f_n = 40 kHz.  Arguments and units as ``stator_wave_speed``.
    """
    r = jnp.asarray(f_drive) / usm.f_n
    radicand = (1.0 - r * r) + (2.0 * usm.zeta * r) ** 2
    ok = radicand >= 0
    # Guard the sqrt so that the NaN is an explicit choice here and its gradient is not a NaN leak.
    root = jnp.sqrt(jnp.where(ok, radicand, 1.0))
    value = usm.c_mech * V0 * 2.0 * jnp.pi * f_drive / root * jnp.sin(alpha)
    return jnp.where(ok, value, jnp.nan)
