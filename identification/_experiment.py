"""Experiment descriptions (JSON) and their conversion to ``sgcmg_jax.Inputs``.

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

import copy
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import cumulative_trapezoid

import sgcmg_jax as sj

from ._schema import DuplicateKey, is_finite_number, nearest, no_duplicates

__all__ = [
    "EXPERIMENT_KINDS",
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

EXPERIMENT_KINDS = ("motor_off", "constant_rate", "speed_step", "reversal", "custom")

# Defaults: Table 2 drive, 1 kHz sampling (Section V), a 19-bit encoder, a BLDC speed ripple < 0.1 %.
DEFAULT_SAMPLE_PERIOD_S = 0.001
DEFAULT_DRIVE = {"frequency_Hz": 45e3, "voltage_V": 400.0, "phase_rad": math.pi / 2}
DEFAULT_INITIAL = {"gimbal_rate_rad_s": 0.0, "xi_rad": 0.0, "spin_angle_rad": 0.0}
DEFAULT_MEASUREMENT = {
    "encoder_counts_per_rev": 2**19,
    "angle_noise_rad": 2e-6,
    "speed_ripple_fraction": 1e-3,
    "mount_resonance_Hz": None,
    "mount_damping_ratio": 0.05,
    "mount_gain": 0.1,
    "seed": 0,
}
# White noise on the flywheel speed, as a fraction of the ripple amplitude (see true_flywheel_speed).
SPEED_NOISE_OF_RIPPLE = 0.25
# A drive column counts as piecewise constant (-> Signal.steps) when its value changes in at most
# this fraction of the sample intervals (mean run of at least 20 samples).
STEPS_MAX_CHANGE_FRACTION = 0.05

_TOP_KEYS = (
    "label",
    "experiment",
    "duration_s",
    "sample_period_s",
    "flywheel_speed_rpm",
    "drive",
    "speed_loop",
    "initial",
    "measurement",
    "notes",
)
_DRIVE_TO_INPUT = {"frequency_Hz": "drive_frequency_Hz", "voltage_V": "drive_voltage_V", "phase_rad": "drive_phase_rad"}
_INPUT_NAMES = ("flywheel_speed_rpm", "drive_frequency_Hz", "drive_voltage_V", "drive_phase_rad")
# "did you mean" needs a closer match here than for log columns (0.5): the keys are short words
_HINT_CUTOFF = 0.6


class ExperimentError(ValueError):
    """An experiment description is malformed.  ``str(err)`` is ``SOURCE: key K: problem\\n  Fix: ...``.

    Args:
        source: the file or ``"<experiment>"`` (stored as str).
        key: dotted key, e.g. ``drive.phase_rad``, or None.
        problem: what is wrong.
        fix: what to do about it.

    Attributes:
        source: the file or ``"<experiment>"``.
        key: dotted key, e.g. ``drive.phase_rad``, or None.
        problem: what is wrong.
        fix: what to do about it.
    """

    def __init__(self, source, key: str | None, problem: str, fix: str):
        self.source = os.fspath(source)
        self.key = key
        self.problem = problem
        self.fix = fix
        where = self.source + (f": key {key!r}" if key else "")
        super().__init__(f"{where}: {problem}\n  Fix: {fix}")

    def __reduce__(self):
        return (ExperimentError, (self.source, self.key, self.problem, self.fix))


# --------------------------------------------------------------------------------------------------
# Parsing and validation
# --------------------------------------------------------------------------------------------------


def _unknown_keys(src, where: str, doc: Mapping, allowed, extensions: bool) -> None:
    for k in doc:
        if k in allowed or (extensions and isinstance(k, str) and k.startswith("x_")):
            continue
        near = nearest(k, allowed, cutoff=_HINT_CUTOFF)
        key = f"{where}.{k}" if where else k
        hint = f"did you mean {near!r}? " if near else ""
        more = " (or an x_-prefixed extension key)" if extensions else ""
        raise ExperimentError(
            src, key, f"unknown key; allowed here: {', '.join(allowed)}{more}", f"{hint}rename or remove it"
        )


def _number(src, key: str, v, *, lo=None, hi=None, lo_open=False, unit: str = "", hint: str = "") -> float:
    if not is_finite_number(v):
        raise ExperimentError(
            src,
            key,
            f"must be a finite number{f' in {unit}' if unit else ''}, not {v!r}",
            f'write a plain JSON number, e.g. "{key.split(".")[-1]}": 1.0',
        )
    v = float(v)
    if lo is not None and (v <= lo if lo_open else v < lo):
        rel = ">" if lo_open else ">="
        raise ExperimentError(
            src,
            key,
            f"{v!r} is out of range: must be {rel} {lo!r}{f' {unit}' if unit else ''}",
            hint or "correct the value",
        )
    if hi is not None and v > hi:
        raise ExperimentError(
            src,
            key,
            f"{v!r} is out of range: must be <= {hi!r}{f' {unit}' if unit else ''}",
            hint or "correct the value",
        )
    return v


def _signal_spec(src, key: str, v, duration: float, check) -> float | dict:
    """A number or {"steps": [[t, value], ...]}; ``check(key, value)`` validates each value."""
    if is_finite_number(v):
        return check(key, v)
    if isinstance(v, Mapping):
        _unknown_keys(src, key, v, ("steps",), extensions=False)
        steps = v.get("steps")
        example = f'"{key.split(".")[-1]}": {{"steps": [[0.0, a], [0.5, b]]}}'
        if not isinstance(steps, list) or not steps:
            raise ExperimentError(
                src, f"{key}.steps", "must be a non-empty list of [time_s, value] pairs", f"write e.g. {example}"
            )
        out = []
        for i, pair in enumerate(steps):
            k = f"{key}.steps[{i}]"
            if not (isinstance(pair, list) and len(pair) == 2):
                raise ExperimentError(src, k, f"must be a pair [time_s, value], not {pair!r}", f"write e.g. {example}")
            t = _number(src, k + "[0]", pair[0], unit="s")
            out.append([t, check(k + "[1]", pair[1])])
        if out[0][0] != 0.0:
            raise ExperimentError(
                src,
                f"{key}.steps[0]",
                f"the first step starts at {out[0][0]!r} s, not at 0",
                "start the steps at t = 0 (the first value holds from the start)",
            )
        for i in range(1, len(out)):
            if not out[i][0] > out[i - 1][0]:
                raise ExperimentError(
                    src,
                    f"{key}.steps[{i}]",
                    f"step times must be strictly increasing; {out[i][0]!r} s follows {out[i - 1][0]!r} s",
                    "sort the steps by time and drop duplicates",
                )
            if out[i][0] >= duration:
                raise ExperimentError(
                    src,
                    f"{key}.steps[{i}]",
                    f"step at {out[i][0]!r} s is not before the end of the experiment (duration_s = {duration!r})",
                    "drop it or lengthen duration_s",
                )
        return {"steps": out}
    raise ExperimentError(
        src,
        key,
        f'must be a number or {{"steps": [[t, value], ...]}}, not {v!r}',
        'give a constant as a number, or steps as {"steps": [[0.0, a], [0.5, b]]}',
    )


def _spec_values(spec) -> list[float]:
    return [spec] if is_finite_number(spec) else [v for _, v in spec["steps"]]


def parse_experiment(doc: Mapping[str, Any], *, source="<experiment>") -> dict:
    """Validate an experiment description and return it normalized (all defaults filled in).

    Numbers become floats (counts and seed stay integers); the result is plain JSON and parsing it
    again gives the same dict.

    Args:
        doc: the description, as parsed from JSON (docs/experiments.md).
        source: the name errors give for it (default ``"<experiment>"``; ``load_experiment`` passes the
            file).

    Returns:
        The normalized description dict.

    Raises:
        ExperimentError: naming the key and the fix.
    """
    src = source
    if not isinstance(doc, Mapping):
        raise ExperimentError(
            src,
            None,
            f"an experiment description must be a JSON object, not {type(doc).__name__}",
            'write {"experiment": "constant_rate", "duration_s": 1.0, "flywheel_speed_rpm": 4000}',
        )
    if "seed" in doc:
        raise ExperimentError(
            src, "seed", "the seed belongs in the measurement block", 'move it: "measurement": {"seed": N}'
        )
    _unknown_keys(src, "", doc, _TOP_KEYS, extensions=True)
    out: dict[str, Any] = {}

    kind = doc.get("experiment")
    if kind is None:
        raise ExperimentError(
            src, "experiment", "is missing", f'add "experiment": one of {", ".join(EXPERIMENT_KINDS)}'
        )
    if kind not in EXPERIMENT_KINDS:
        near = nearest(str(kind), EXPERIMENT_KINDS, cutoff=_HINT_CUTOFF)
        raise ExperimentError(
            src,
            "experiment",
            f"{kind!r} is not a known experiment kind",
            (f"did you mean {near!r}? " if near else "")
            + f"use one of {', '.join(EXPERIMENT_KINDS)} (custom: anything else)",
        )
    label = doc.get(
        "label", kind if not isinstance(source, (str, os.PathLike)) or source == "<experiment>" else Path(source).stem
    )
    if not isinstance(label, str) or not label:
        raise ExperimentError(
            src, "label", f"must be a non-empty string, not {label!r}", 'write e.g. "label": "reversal at 4500 rpm"'
        )
    out["label"] = label
    out["experiment"] = kind

    if "duration_s" not in doc:
        raise ExperimentError(src, "duration_s", "is missing", 'add the experiment length in s, e.g. "duration_s": 1.0')
    duration = _number(
        src,
        "duration_s",
        doc["duration_s"],
        lo=0.0,
        lo_open=True,
        unit="s",
        hint="give the experiment length in s (> 0)",
    )
    dt = _number(
        src,
        "sample_period_s",
        doc.get("sample_period_s", DEFAULT_SAMPLE_PERIOD_S),
        lo=0.0,
        lo_open=True,
        unit="s",
        hint="give the sample period in s, e.g. 0.001 (1 kHz, the paper's DSP)",
    )
    if dt > 0.1:
        raise ExperimentError(
            src,
            "sample_period_s",
            f"{dt!r} s is implausibly long: is it in ms?",
            "give the period in s (1 kHz sampling: 0.001)",
        )
    n = duration / dt
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise ExperimentError(
            src,
            "duration_s",
            f"{duration!r} s is not a whole number of sample periods ({dt!r} s)",
            f"use a multiple of sample_period_s, e.g. {round(n) * dt:.12g}",
        )
    if round(n) > 10_000_000:
        raise ExperimentError(src, "duration_s", f"{round(n)} samples is too many", "shorten the experiment")
    out["duration_s"] = duration
    out["sample_period_s"] = dt

    def rpm(key, v):
        return _number(
            src,
            key,
            v,
            lo=0.0,
            hi=30000.0,
            unit="rpm",
            hint="give the flywheel speed in rpm (rad/s * 60 / (2 pi)), 0..30000",
        )

    if "flywheel_speed_rpm" not in doc:
        raise ExperimentError(
            src, "flywheel_speed_rpm", "is missing", 'add the flywheel speed, e.g. "flywheel_speed_rpm": 4000'
        )
    out["flywheel_speed_rpm"] = _signal_spec(src, "flywheel_speed_rpm", doc["flywheel_speed_rpm"], duration, rpm)

    drive = doc.get("drive", {}) or {}
    if not isinstance(drive, Mapping):
        raise ExperimentError(
            src,
            "drive",
            f"must be an object, not {drive!r}",
            'write e.g. "drive": {"frequency_Hz": 45000, "voltage_V": 400, "phase_rad": 1.5708}',
        )
    _unknown_keys(src, "drive", drive, tuple(DEFAULT_DRIVE), extensions=False)

    def freq(key, v):
        v = _number(
            src,
            key,
            v,
            lo=1000.0,
            hi=1e6,
            unit="Hz",
            hint="give the drive frequency in Hz (Table 2: 45000); is it in kHz? multiply by 1000",
        )
        return v

    def volt(key, v):
        return _number(
            src,
            key,
            v,
            lo=0.0,
            hi=2000.0,
            unit="V",
            hint="give the drive voltage amplitude in V, >= 0 (reverse with the phase, not the sign)",
        )

    def phase(key, v):
        return _number(
            src,
            key,
            v,
            lo=-math.pi,
            hi=math.pi,
            unit="rad",
            hint="give the phase in rad within [-pi, pi]; is it in degrees? multiply by pi/180",
        )

    checks = {"frequency_Hz": freq, "voltage_V": volt, "phase_rad": phase}
    out["drive"] = {
        k: _signal_spec(src, f"drive.{k}", drive.get(k, DEFAULT_DRIVE[k]), duration, checks[k]) for k in DEFAULT_DRIVE
    }
    if kind == "motor_off" and any(v != 0.0 for v in _spec_values(out["drive"]["voltage_V"])):
        raise ExperimentError(
            src,
            "drive.voltage_V",
            "a motor_off experiment needs the drive voltage 0",
            'set "drive": {"voltage_V": 0}, or use "experiment": "custom"',
        )

    loop = doc.get("speed_loop")
    if loop is None:
        out["speed_loop"] = None
    else:
        if not isinstance(loop, Mapping):
            raise ExperimentError(
                src,
                "speed_loop",
                f"must be an object or null, not {loop!r}",
                'write e.g. "speed_loop": {"reference_rad_s": 0.1047, "kp": 5, "ki": 200}',
            )
        _unknown_keys(src, "speed_loop", loop, ("reference_rad_s", "kp", "ki", "actuator"), extensions=False)
        for k in ("reference_rad_s", "kp", "ki"):
            if k not in loop:
                raise ExperimentError(
                    src,
                    f"speed_loop.{k}",
                    "is missing",
                    'give reference_rad_s (rad/s), kp and ki, e.g. {"reference_rad_s": 0.1047, "kp": 5, "ki": 200}',
                )

        def ref(key, v):
            return _number(
                src,
                key,
                v,
                lo=-100.0,
                hi=100.0,
                unit="rad/s",
                hint="give the reference gimbal rate in rad/s (6 deg/s = 0.10472 rad/s)",
            )

        actuator = loop.get("actuator", "phase")
        if actuator not in ("phase", "frequency"):
            raise ExperimentError(
                src, "speed_loop.actuator", f"{actuator!r} is not an actuator", 'use "phase" or "frequency"'
            )
        out["speed_loop"] = {
            "reference_rad_s": _signal_spec(src, "speed_loop.reference_rad_s", loop["reference_rad_s"], duration, ref),
            "kp": _number(
                src, "speed_loop.kp", loop["kp"], lo=0.0, hint="the gain must be >= 0 (the sign is built in)"
            ),
            "ki": _number(
                src, "speed_loop.ki", loop["ki"], lo=0.0, hint="the gain must be >= 0 (the sign is built in)"
            ),
            "actuator": actuator,
        }

    init = doc.get("initial", {}) or {}
    if not isinstance(init, Mapping):
        raise ExperimentError(
            src, "initial", f"must be an object, not {init!r}", 'write e.g. "initial": {"gimbal_rate_rad_s": 0.0}'
        )
    _unknown_keys(src, "initial", init, tuple(DEFAULT_INITIAL), extensions=False)
    out["initial"] = {k: _number(src, f"initial.{k}", init.get(k, d)) for k, d in DEFAULT_INITIAL.items()}

    meas = doc.get("measurement", {}) or {}
    if not isinstance(meas, Mapping):
        raise ExperimentError(
            src, "measurement", f"must be an object, not {meas!r}", 'write e.g. "measurement": {"seed": 1}'
        )
    _unknown_keys(src, "measurement", meas, tuple(DEFAULT_MEASUREMENT), extensions=False)
    m = {**DEFAULT_MEASUREMENT, **meas}
    cpr = m["encoder_counts_per_rev"]
    if not (isinstance(cpr, int) and not isinstance(cpr, bool)) or cpr <= 0 or cpr > 2**40:
        raise ExperimentError(
            src,
            "measurement.encoder_counts_per_rev",
            f"must be a positive integer (counts per revolution), not {cpr!r}",
            "write e.g. 524288 (2**19, a 19-bit absolute encoder)",
        )
    seed = m["seed"]
    if not (isinstance(seed, int) and not isinstance(seed, bool)) or seed < 0:
        raise ExperimentError(src, "measurement.seed", f"must be an integer >= 0, not {seed!r}", 'write e.g. "seed": 1')
    mount = m["mount_resonance_Hz"]
    if mount is not None:
        mount = _number(
            src,
            "measurement.mount_resonance_Hz",
            mount,
            lo=0.0,
            lo_open=True,
            unit="Hz",
            hint="give the mount resonance in Hz (the paper's flexible mounting: 66), or null for none",
        )
        if mount >= 0.5 / dt:
            raise ExperimentError(
                src,
                "measurement.mount_resonance_Hz",
                f"{mount!r} Hz is not below the Nyquist frequency {0.5 / dt!r} Hz",
                "use a lower resonance or a shorter sample_period_s",
            )
    out["measurement"] = {
        "encoder_counts_per_rev": cpr,
        "angle_noise_rad": _number(
            src,
            "measurement.angle_noise_rad",
            m["angle_noise_rad"],
            lo=0.0,
            hi=0.1,
            unit="rad",
            hint="give the white-noise standard deviation in rad (default 2e-6)",
        ),
        "speed_ripple_fraction": _number(
            src,
            "measurement.speed_ripple_fraction",
            m["speed_ripple_fraction"],
            lo=0.0,
            hi=0.1,
            hint="a fraction, not percent: 0.1 % is 1e-3",
        ),
        "mount_resonance_Hz": mount,
        "mount_damping_ratio": _number(
            src,
            "measurement.mount_damping_ratio",
            m["mount_damping_ratio"],
            lo=0.0,
            lo_open=True,
            hi=1.0,
            hint="a damping ratio in (0, 1], e.g. 0.05",
        ),
        "mount_gain": _number(
            src,
            "measurement.mount_gain",
            m["mount_gain"],
            lo=0.0,
            hi=10.0,
            hint="a dimensionless ratio >= 0 (gimbal inertia / mount inertia), e.g. 0.1",
        ),
        "seed": seed,
    }
    if "notes" in doc:
        if not isinstance(doc["notes"], str):
            raise ExperimentError(src, "notes", f"must be a string, not {doc['notes']!r}", "write free text in quotes")
        out["notes"] = doc["notes"]
    for k, v in doc.items():
        if isinstance(k, str) and k.startswith("x_"):
            out[k] = copy.deepcopy(v)
    return out


def load_experiment(path) -> dict:
    """Read and validate an experiment description file (docs/experiments.md).

    The label defaults to the file stem.

    Args:
        path: the ``.json`` experiment file.

    Returns:
        The normalized description dict, as ``parse_experiment`` returns it.

    Raises:
        ExperimentError: every problem (missing file, a folder, not UTF-8 JSON, a key given twice, or
            any problem ``parse_experiment`` finds), naming the key and the fix.
    """
    p = Path(os.fspath(path))
    if p.is_dir():
        raise ExperimentError(p, None, "this is a folder, not an experiment file", "pass the .json file")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ExperimentError(p, None, "experiment file not found", "check the path (see data/experiments/)") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ExperimentError(p, None, f"cannot read the file: {e}", "save it as UTF-8 JSON") from None
    try:
        doc = json.loads(text, object_pairs_hook=no_duplicates)
    except DuplicateKey as e:
        raise ExperimentError(p, e.args[0], "is given twice", "keep one of the two entries") from None
    except json.JSONDecodeError as e:
        raise ExperimentError(
            p,
            None,
            f"not valid JSON (line {e.lineno}, column {e.colno}): {e.msg}",
            "correct the JSON syntax (double quotes, no trailing commas, no comments)",
        ) from None
    return parse_experiment(doc, source=str(p))


def _as_desc(desc) -> dict:
    if isinstance(desc, (str, os.PathLike)):
        return load_experiment(desc)
    return parse_experiment(desc)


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
            src = getattr(log, "sidecar_path", None) or "<log>"
            spec = _signal_spec(
                src,
                "speed_loop.reference_rad_s",
                sl["reference_rad_s"],
                float(t[-1]) + float(log.sample_period_s),
                lambda k, v: _number(src, k, v, unit="rad/s"),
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
