"""Experiment descriptions' conversion to ``sgcmg_jax.Inputs`` (the descriptions themselves: ``_description``).

An experiment description says what was driven (flywheel speed, USM drive, optional PI speed loop),
for how long, from which initial state, and how it was measured (encoder resolution, noise, flywheel
speed ripple, flexible mount).  The format is documented in ``docs/experiments.md``; the synthetic
logs of ``data/`` are made from the files in ``data/experiments/``.

Two directions:

* ``experiment_inputs(desc)``: description -> model inputs (what the synthesizer simulates);
* ``experiment_from_log(log)``: a loaded ``GimbalLog`` -> model inputs (what a fit simulates), rebuilt
  from the log's columns, its ``constant_inputs`` and its ``speed_loop`` only, so it works on real
  logs as well as on synthetic ones.

Only ``sgcmg_jax``'s public API, NumPy and the standard library are used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from scipy.integrate import cumulative_trapezoid

import sgcmg_jax as sj

from .._schema import Key, is_finite_number
from ._description import (
    DEFAULT_DRIVE,
    DEFAULT_INITIAL,
    DEFAULT_MEASUREMENT,
    DEFAULT_SAMPLE_PERIOD_S,
    EXPERIMENT_KINDS,
    ExperimentError,
    as_description,
    experiment_style,
    load_experiment,
    parse_experiment,
    signal_spec,
)

__all__ = [
    "EXPERIMENT_KINDS",
    "DEFAULT_DRIVE",
    "DEFAULT_INITIAL",
    "DEFAULT_MEASUREMENT",
    "DEFAULT_SAMPLE_PERIOD_S",
    "ExperimentError",
    "parse_experiment",
    "load_experiment",
    "experiment_times",
    "experiment_initial_state",
    "experiment_inputs",
    "experiment_from_log",
    "initial_state_from_log",
    "true_flywheel_speed",
]

# White noise on the flywheel speed, as a fraction of the ripple amplitude (see true_flywheel_speed).
SPEED_NOISE_OF_RIPPLE = 0.25
# A drive column counts as piecewise constant (-> Signal.steps) when its value changes in at most
# this fraction of the sample intervals (mean run of at least 20 samples).
STEPS_MAX_CHANGE_FRACTION = 0.05
_INPUT_NAMES = ("flywheel_speed_rpm", "drive_frequency_Hz", "drive_voltage_V", "drive_phase_rad")
_as_desc = as_description  # a dict (validated again) or a file (loaded)


# --------------------------------------------------------------------------------------------------
# Description -> inputs
# --------------------------------------------------------------------------------------------------


def experiment_times(desc) -> np.ndarray:
    """The sample times t_k = k * sample_period_s, k = 0..N, rounded to 1 ns (so that 0.5 is 0.5).

    N = round(duration_s / sample_period_s).

    Args:
        desc: a description dict or a file path.

    Returns:
        The times (s), float64, shape (N + 1,).

    Raises:
        ExperimentError: a bad description.
    """
    d = _as_desc(desc)
    n = int(round(d["duration_s"] / d["sample_period_s"]))
    return np.round(np.arange(n + 1) * d["sample_period_s"], 9)


def experiment_initial_state(desc):
    """The initial state vector (``sgcmg_jax.initial_state``) of the description's ``initial`` block.

    Args:
        desc: a description dict or a file path.

    Returns:
        The state, shape (9,), in the order of ``sgcmg_jax.STATE_NAMES`` (SI units).

    Raises:
        ExperimentError: a bad description.
    """
    d = _as_desc(desc)
    i = d["initial"]
    return sj.initial_state(gimbal_rate=i["gimbal_rate_rad_s"], xi=i["xi_rad"], spin_angle=i["spin_angle_rad"])


def _spec_signal(spec) -> sj.Signal:
    if is_finite_number(spec):
        return sj.Signal.constant(float(spec))
    steps = spec["steps"]
    if len(steps) == 1:
        return sj.Signal.constant(float(steps[0][1]))
    return sj.Signal.steps(np.array([s[0] for s in steps], np.float64), np.array([s[1] for s in steps], np.float64))


def _spec_at(spec, t: np.ndarray) -> np.ndarray:
    """The spec's value at each time (zero-order hold, as ``Signal.steps``), NumPy."""
    if is_finite_number(spec):
        return np.full(t.shape, float(spec))
    ts = np.array([s[0] for s in spec["steps"]], np.float64)
    vs = np.array([s[1] for s in spec["steps"]], np.float64)
    i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 1)
    return vs[i]


def true_flywheel_speed(desc, rng: np.random.Generator | None = None) -> np.ndarray | None:
    """The flywheel speed (rpm) at the sample times, with the BLDC speed ripple; None without ripple.

    Omega_k = Omega0(t_k) (1 + r sin(phi_k + phi0)) + Omega0(t_k) r / 4 n_k, where Omega0 is the
    nominal speed (a number or steps), r = speed_ripple_fraction, phi_k = 2 pi int_0^t_k Omega0/60 dt
    (the rotation angle: the ripple is once per revolution), phi0 ~ U(0, 2 pi) and n_k ~ N(0, 1).

    Args:
        desc: a description dict or a file path.
        rng: the random generator; default ``numpy.random.default_rng(seed)`` with the description's
            ``measurement.seed``; the synthesizer passes its own generator (these are its first draws).

    Returns:
        The speed (rpm) at ``experiment_times(desc)``, shape (N + 1,); None when the description's
        speed ripple is 0.
    """
    d = _as_desc(desc)
    r = d["measurement"]["speed_ripple_fraction"]
    if r == 0.0:
        return None
    if rng is None:
        rng = np.random.default_rng(d["measurement"]["seed"])
    t = experiment_times(d)
    base = _spec_at(d["flywheel_speed_rpm"], t)
    rev_per_s = base / 60.0
    angle = cumulative_trapezoid(rev_per_s, t, initial=0.0) * (2 * math.pi)
    phi0 = rng.uniform(0.0, 2 * math.pi)
    noise = rng.standard_normal(t.size)
    return base * (1.0 + r * np.sin(angle + phi0)) + base * (r * SPEED_NOISE_OF_RIPPLE) * noise


def _inputs(d: dict, speed: np.ndarray | None) -> sj.Inputs:
    if speed is None:
        fly = _spec_signal(d["flywheel_speed_rpm"])
    else:
        fly = sj.Signal.linear(experiment_times(d), speed)
    loop = None
    if d["speed_loop"] is not None:
        sl = d["speed_loop"]
        loop = sj.SpeedLoop(_spec_signal(sl["reference_rad_s"]), sl["kp"], sl["ki"], sl["actuator"])
    dr = d["drive"]
    return sj.Inputs(
        fly, _spec_signal(dr["frequency_Hz"]), _spec_signal(dr["voltage_V"]), _spec_signal(dr["phase_rad"]), loop
    )


def experiment_inputs(desc) -> sj.Inputs:
    """The model inputs of an experiment.

    Numbers -> ``Signal.constant``, steps -> ``Signal.steps``; with speed ripple > 0 the flywheel speed
    is the rippled ``true_flywheel_speed`` as a ``Signal.linear`` at the sample times (seeded by the
    description's ``measurement.seed``: the same series the synthesizer simulates).

    Args:
        desc: a description dict or a file path.

    Returns:
        ``sgcmg_jax.Inputs`` (SI units).

    Raises:
        ExperimentError: a bad description.
    """
    d = _as_desc(desc)
    return _inputs(d, true_flywheel_speed(d))


# --------------------------------------------------------------------------------------------------
# Log -> inputs
# --------------------------------------------------------------------------------------------------


def _column_signal(t: np.ndarray, v: np.ndarray) -> sj.Signal:
    """A logged input column as a Signal: constant, piecewise constant (steps) or linear."""
    v = np.asarray(v, np.float64)
    change = np.flatnonzero(v[1:] != v[:-1]) + 1
    if change.size == 0:
        return sj.Signal.constant(float(v[0]))
    if change.size <= STEPS_MAX_CHANGE_FRACTION * (v.size - 1):
        idx = np.concatenate([[0], change])
        return sj.Signal.steps(np.asarray(t, np.float64)[idx], v[idx])
    return sj.Signal.linear(np.asarray(t, np.float64), v)


def _log_error(log, key, problem, fix):
    return ExperimentError(getattr(log, "sidecar_path", None) or getattr(log, "path", "<log>"), key, problem, fix)


def experiment_from_log(log) -> sj.Inputs:
    """Rebuild the model inputs from a loaded ``GimbalLog`` (what a fit simulates).

    Each input logged as a column becomes ``Signal.constant`` when it never changes,
    ``Signal.steps`` at the samples where it changes when it is piecewise constant (it changes value
    in at most 5 % of the sample intervals: exact repeats, as a DSP's set points are), else
    ``Signal.linear`` at the log's time stamps.  Inputs in the sidecar's ``constant_inputs`` become
    ``Signal.constant``.  The sidecar's ``speed_loop`` (``kp``, ``ki``, ``actuator``, and
    ``reference_rad_s``: a number or ``{"steps": ...}``, unless a ``reference_rate_rad_s`` column is
    logged, which then wins) becomes ``SpeedLoop``.  A step is placed at the first sample that shows
    the new value: for a synthetic log whose step times lie on the sample grid the rebuilt inputs are
    exactly the simulated ones.

    Args:
        log: a loaded ``GimbalLog``.

    Returns:
        ``sgcmg_jax.Inputs`` (SI units).

    Raises:
        ExperimentError: the sidecar's ``speed_loop`` is malformed or lacks its reference rate (the
            error names the sidecar, the key and the fix).
    """
    meta = log.metadata
    consts = meta.get("constant_inputs") or {}
    cols = set(log.columns)
    t = np.asarray(log.t, np.float64)
    sig = {}
    for name in _INPUT_NAMES:
        if name in cols:
            sig[name] = _column_signal(t, getattr(log, name))
        elif name in consts:
            sig[name] = sj.Signal.constant(float(consts[name]))
        else:  # the loader guarantees one of the two; be robust to hand-built logs
            sig[name] = sj.Signal.constant(float(np.asarray(getattr(log, name))[0]))
    loop = None
    sl = meta.get("speed_loop")
    if sl:
        for k in ("kp", "ki"):
            if not is_finite_number(sl.get(k)):
                raise _log_error(
                    log,
                    f"speed_loop.{k}",
                    f"must be a number, not {sl.get(k)!r}",
                    'write the PI gains, e.g. "speed_loop": {"kp": 5, "ki": 200, "actuator": "phase", '
                    '"reference_rad_s": 0.1047}',
                )
        actuator = sl.get("actuator", "phase")
        if actuator not in ("phase", "frequency"):
            raise _log_error(
                log, "speed_loop.actuator", f"{actuator!r} is not an actuator", 'use "phase" or "frequency"'
            )
        if "reference_rate_rad_s" in cols and log.reference_rate is not None:
            ref = _column_signal(t, log.reference_rate)
        elif "reference_rad_s" in sl:
            spec = signal_spec(
                sl["reference_rad_s"],
                "speed_loop.reference_rad_s",
                Key("number", unit="rad/s"),
                float(t[-1]) + float(log.sample_period_s),
                experiment_style(getattr(log, "sidecar_path", None) or "<log>"),
            )
            ref = _spec_signal(spec)
        else:
            raise _log_error(
                log,
                "speed_loop.reference_rad_s",
                "the speed loop is on but its reference rate is neither in the sidecar nor a column",
                'add "reference_rad_s" to speed_loop, or log the column reference_rate_rad_s',
            )
        loop = sj.SpeedLoop(ref, float(sl["kp"]), float(sl["ki"]), actuator)
    return sj.Inputs(
        sig["flywheel_speed_rpm"], sig["drive_frequency_Hz"], sig["drive_voltage_V"], sig["drive_phase_rad"], loop
    )


def initial_state_from_log(log):
    """The initial state of a synthetic log (its ``x_experiment.initial``); at rest for other logs.

    Real logs do not record the initial LuGre state or gimbal rate; a fit should then estimate the
    initial rate or skip the start.

    Args:
        log: a loaded ``GimbalLog``.

    Returns:
        The state, shape (9,), in the order of ``sgcmg_jax.STATE_NAMES`` (``sgcmg_jax.initial_state``).
    """
    d = log.metadata.get("x_experiment")
    init = (d or {}).get("initial") if isinstance(d, Mapping) else None
    if not init:
        return sj.initial_state()
    return sj.initial_state(
        gimbal_rate=float(init.get("gimbal_rate_rad_s", 0.0)),
        xi=float(init.get("xi_rad", 0.0)),
        spin_angle=float(init.get("spin_angle_rad", 0.0)),
    )
