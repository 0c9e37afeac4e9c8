"""The physical plausibility checks of a gimbal log ("sgcmg-log/1"): the angle's rate (and an encoder
counter's wrap), the flywheel speed, the drive and the logged rates, each against the format's limits
(``_gimbal_rules``).  Each raises ``LogError`` naming the file, the line and column, and a ``Fix:``;
a speed that looks like rad/s labelled rpm is a ``LogWarning``.  Their order is documented in
docs/log_format.md.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from ._gimbal_rules import (
    DRIVE_FREQUENCY_MAX_HZ,
    DRIVE_FREQUENCY_MIN_HZ,
    DRIVE_VOLTAGE_MAX_V,
    FLYWHEEL_MAX_RPM,
    WRAP_MAX_TURNS,
    WRAP_TOLERANCE_TURNS,
)
from ._logio import LogError, LogWarning, first

__all__ = ["check_units", "wrap_turns"]


def wrap_turns(jump_rad: float) -> int | None:
    """The whole number of turns k of a one-step angle jump that looks like an encoder wrap, else None.

    A wrap: within ``WRAP_TOLERANCE_TURNS`` of k turns with 1 <= |k| <= ``WRAP_MAX_TURNS``.  A jump
    of a million turns is no wrap (a corrupt value or a unit error), and an infinite one no number.
    """
    turns = jump_rad / (2 * math.pi)
    if not math.isfinite(turns) or not 1 - WRAP_TOLERANCE_TURNS <= abs(turns) < WRAP_MAX_TURNS + 0.5:
        return None
    k = round(turns)
    return k if abs(turns - k) < WRAP_TOLERANCE_TURNS and 1 <= abs(k) <= WRAP_MAX_TURNS else None


def _check_angle_rate(cpath, lines, t, theta, counts_used, cpr, max_rate) -> None:
    """No step of the angle faster than ``max_rate`` rad/s; the message guesses the cause."""
    if t.size < 2:
        return
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # a non-finite rate is too fast too
        dt = np.diff(t)
        dth = np.diff(theta)
        rate = np.abs(dth) / dt
    k = first(~(rate <= max_rate))
    if k is None:
        return
    jump, step, speed = float(dth[k]), float(dt[k]), float(rate[k])
    angle_col = "gimbal_angle_counts" if counts_used else "gimbal_angle_rad"
    turns = wrap_turns(jump)
    if turns is not None:
        single = abs(turns) == 1
        why = (
            f"the angle jumps by {jump:.6g} rad (about {turns} turn{'' if single else 's'}) in one step: "
            f"a wrap of {'a single-turn encoder' if single else 'the encoder (or its turn counter)'}?"
        )
        fix = "log the continuous (unwrapped, multi-turn) angle, e.g. numpy.unwrap(theta), or unwrap the counts"
    elif counts_used:
        why = (
            f"the angle moves {jump:.6g} rad in one step of {step:.6g} s = {speed:.6g} rad/s "
            f"({math.degrees(speed):.6g} deg/s), more than max_rate_rad_s = {max_rate:g}: "
            f"is encoder_counts_per_rev = {cpr} right?"
        )
        fix = (
            "correct encoder_counts_per_rev in the sidecar (counts per full revolution, after any "
            "quadrature multiplication), or pass max_rate_rad_s=... if the gimbal really moved that fast"
        )
    else:
        why = (
            f"the angle moves {jump:.6g} rad in one step of {step:.6g} s = {speed:.6g} rad/s "
            f"({math.degrees(speed):.6g} deg/s), more than max_rate_rad_s = {max_rate:g} rad/s: "
            "is the angle in degrees or counts but labelled rad?"
        )
        fix = (
            "convert degrees with numpy.deg2rad, or write raw counts as gimbal_angle_counts with "
            "encoder_counts_per_rev in the sidecar; pass max_rate_rad_s=... only if the gimbal "
            "really moved that fast"
        )
    raise LogError(cpath, why, fix, line=int(lines[k + 1]), column=angle_col)


def _check_range(
    values: np.ndarray,
    lines: np.ndarray,
    bad: np.ndarray,
    cpath: Path,
    jpath: Path,
    name: str,
    is_column: bool,
    problem,
    fix: str,
) -> None:
    """Raise for the first bad sample of an input; ``problem(value)`` builds the sentence."""
    k = first(bad)
    if k is None:
        return
    v = float(values[k])
    if is_column:
        raise LogError(cpath, problem(v), fix, line=int(lines[k]), column=name)
    raise LogError(jpath, f"constant_inputs.{name}: {problem(v)}", fix)


def check_units(cpath, jpath, lines, t, theta, counts_used, cpr, arrays, is_col, max_rate) -> None:
    """Physical plausibility: the angle's rate, the flywheel speed, the drive, the logged rates."""
    _check_angle_rate(cpath, lines, t, theta, counts_used, cpr, max_rate)
    _check_flywheel(cpath, jpath, lines, arrays, is_col)
    # called from here, not from _check_flywheel: its warning's stacklevel counts the frames to the user
    _warn_rad_s(cpath if is_col["flywheel_speed_rpm"] else jpath, arrays["flywheel_speed_rpm"])
    _check_drive(cpath, jpath, lines, arrays, is_col)
    _check_rates(cpath, jpath, lines, arrays, max_rate)


def _check_flywheel(cpath, jpath, lines, arrays, is_col) -> None:
    """The flywheel speed: a magnitude in rpm, at most FLYWHEEL_MAX_RPM."""
    w = arrays["flywheel_speed_rpm"]
    col = is_col["flywheel_speed_rpm"]
    _check_range(
        w,
        lines,
        w < 0,
        cpath,
        jpath,
        "flywheel_speed_rpm",
        col,
        lambda v: f"negative flywheel speed {v:.6g} rpm: the format wants the speed magnitude in rpm (0..30000)",
        "log the speed magnitude in rpm (abs of a signed hall reading); a reversed spin direction belongs in the notes",
    )
    _check_range(
        w,
        lines,
        w > FLYWHEEL_MAX_RPM,
        cpath,
        jpath,
        "flywheel_speed_rpm",
        col,
        lambda v: f"flywheel speed {v:.6g} rpm is above {FLYWHEEL_MAX_RPM:g} rpm: not a plausible speed in rpm",
        "check the unit (hall pulses per second? rpm x 10?) and convert to rpm",
    )


def _check_drive(cpath, jpath, lines, arrays, is_col) -> None:
    """The drive: frequency in Hz (tens of kHz; 0 only with the drive off), voltage amplitude in V,
    phase in rad within [-pi, pi]."""
    f = arrays["drive_frequency_Hz"]
    v_drive = arrays["drive_voltage_V"]
    col = is_col["drive_frequency_Hz"]
    _check_range(
        f,
        lines,
        f < 0,
        cpath,
        jpath,
        "drive_frequency_Hz",
        col,
        lambda v: f"negative drive frequency {v:.6g} Hz",
        "log the drive frequency in Hz as a positive number (tens of kHz for this USM)",
    )
    off = (f == 0) & (v_drive == 0)
    _check_range(
        f,
        lines,
        (f < DRIVE_FREQUENCY_MIN_HZ) & ~off,
        cpath,
        jpath,
        "drive_frequency_Hz",
        col,
        lambda v: (
            f"drive frequency {v:.6g} Hz is below {DRIVE_FREQUENCY_MIN_HZ:g} Hz; an "
            "ultrasonic motor is driven at tens of kHz: is it in kHz but labelled Hz?"
        ),
        "multiply kHz by 1000 (45 kHz is 45000 Hz); 0 Hz is accepted only with drive_voltage_V = 0 (drive off)",
    )
    _check_range(
        f,
        lines,
        f > DRIVE_FREQUENCY_MAX_HZ,
        cpath,
        jpath,
        "drive_frequency_Hz",
        col,
        lambda v: (
            f"drive frequency {v:.6g} Hz is above {DRIVE_FREQUENCY_MAX_HZ:g} Hz: not a "
            "plausible ultrasonic-motor drive frequency"
        ),
        "check the unit and write the drive frequency in Hz",
    )

    col = is_col["drive_voltage_V"]
    _check_range(
        v_drive,
        lines,
        v_drive < 0,
        cpath,
        jpath,
        "drive_voltage_V",
        col,
        lambda v: f"negative drive voltage {v:.6g} V: the format wants the voltage amplitude (>= 0)",
        "log the drive voltage amplitude in V; the direction of motion is set by drive_phase_rad",
    )
    _check_range(
        v_drive,
        lines,
        v_drive > DRIVE_VOLTAGE_MAX_V,
        cpath,
        jpath,
        "drive_voltage_V",
        col,
        lambda v: f"drive voltage {v:.6g} V is above {DRIVE_VOLTAGE_MAX_V:g} V: is it in mV but labelled V?",
        "divide mV by 1000",
    )

    ph = arrays["drive_phase_rad"]
    col = is_col["drive_phase_rad"]
    lim = math.pi * (1 + 1e-12)
    _check_range(
        ph,
        lines,
        np.abs(ph) > lim,
        cpath,
        jpath,
        "drive_phase_rad",
        col,
        lambda v: (
            f"drive phase {v:.6g} rad is outside [-pi, pi]"
            + (": is it in degrees but labelled rad?" if abs(v) > 2 * math.pi else "")
        ),
        "convert degrees with numpy.deg2rad; wrap a phase in rad into [-pi, pi] with "
        "numpy.angle(numpy.exp(1j * phase))",
    )


def _check_rates(cpath, jpath, lines, arrays, max_rate) -> None:
    """The logged gimbal and reference rates: in rad/s, at most ``max_rate``."""
    for name in ("gimbal_rate_rad_s", "reference_rate_rad_s"):
        if name in arrays:
            r = arrays[name]
            _check_range(
                r,
                lines,
                np.abs(r) > max_rate,
                cpath,
                jpath,
                name,
                True,
                lambda v: (
                    f"rate {v:.6g} rad/s exceeds max_rate_rad_s = {max_rate:g} rad/s: is it "
                    "in deg/s but labelled rad/s?"
                ),
                "convert deg/s with numpy.deg2rad (or rpm with * 2*pi/60); pass max_rate_rad_s=... "
                "only if the gimbal really moved that fast",
            )


def _warn_rad_s(path: Path, w: np.ndarray) -> None:
    """Warn when a flywheel speed in "rpm" is exactly a round rpm set point converted to rad/s."""
    m = float(np.median(w))
    if not (0 < m and float(np.max(w)) <= FLYWHEEL_MAX_RPM * 2 * math.pi / 60):
        return
    as_rpm = m * 60 / (2 * math.pi)
    target = round(as_rpm / 100) * 100
    if target > 0 and abs(as_rpm - target) <= 1e-3 * target and abs(m - 10 * round(m / 10)) > 0.5:
        # stacklevel 5: the caller of load_log (_warn_rad_s <- check_units <- _parse <- load_log <- caller)
        warnings.warn(
            f"{path}: flywheel_speed_rpm has a median of {m:.6g}, which is {target} rpm in rad/s; "
            "is the speed in rad/s but labelled rpm? (multiply rad/s by 60/(2*pi))",
            LogWarning,
            stacklevel=5,
        )
