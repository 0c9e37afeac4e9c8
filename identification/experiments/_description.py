"""Experiment descriptions (JSON, docs/experiments.md): their schema, validation and loading.

A description says what was driven (flywheel speed, USM drive, optional PI speed loop), for how
long, from which initial state, and how it was measured.  Its keys are declared below as tables of
:class:`~identification._schema.Key` and checked by the one schema walker
(``_schema.check_keys``); :class:`_ExperimentStyle` words every problem as an
:class:`ExperimentError`: ``SOURCE: key 'drive.phase_rad': problem`` then ``Fix: ...``.  The
checks that relate keys (whole samples, step times within the duration, motor off means no
voltage, the mount below Nyquist) are the keys' ``after`` hooks, run in key order.

Only the standard library is used (the conversion to model inputs is ``_experiment``).
"""

from __future__ import annotations

import copy
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .._schema import Context, DuplicateKey, Key, Style, check_keys, is_finite_number, nearest, strict_loads

__all__ = [
    "EXPERIMENT_KINDS",
    "ExperimentError",
    "parse_experiment",
    "load_experiment",
    "signal_spec",
    "spec_values",
    "as_description",
    "experiment_style",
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
# "did you mean" needs a closer match here than for log columns (0.5): the keys are short words
_HINT_CUTOFF = 0.6
MAX_SAMPLES = 10_000_000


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


class _ExperimentStyle(Style):
    """An experiment's voice: ``SOURCE: key K: problem`` then ``Fix: ...``; null is a value, not absence."""

    null = "error"

    def __init__(self, source):
        self.source = source

    def error(self, key, problem, fix):
        return ExperimentError(self.source, key, problem, fix)

    def unknown(self, where, names, allowed, key):
        k = names[0]
        near = nearest(k, allowed, cutoff=_HINT_CUTOFF)
        hint = f"did you mean {near!r}? " if near else ""
        more = " (or an x_-prefixed extension key)" if not where else ""
        return self.error(
            f"{where}.{k}" if where else k,
            f"unknown key; allowed here: {', '.join(allowed)}{more}",
            f"{hint}rename or remove it",
        )

    def wrong(self, dotted, key, value, why):
        if key.problem is not None:
            return self.error(dotted, key.problem.format(value=value), key.fix)
        if why == "type":
            unit = f" in {key.unit}" if key.unit else ""
            return self.error(
                dotted,
                f"must be a finite number{unit}, not {value!r}",
                f'write a plain JSON number, e.g. "{dotted.split(".")[-1]}": 1.0',
            )
        unit = f" {key.unit}" if key.unit else ""
        limit = f"{'>' if key.least_open else '>='} {key.least!r}" if why == "least" else f"<= {key.most!r}"
        return self.error(
            dotted, f"{float(value)!r} is out of range: must be {limit}{unit}", key.fix or "correct the value"
        )


def experiment_style(source) -> Style:
    """The schema :class:`Style` whose errors are :class:`ExperimentError` naming ``source``."""
    return _ExperimentStyle(source)


# --------------------------------------------------------------------------------------------------
# Signals: a number or {"steps": [[t, value], ...]}
# --------------------------------------------------------------------------------------------------


def _float_of(key: Key, v, dotted: str, style: Style) -> float:
    why = key.problem_of(v)
    if why is not None:
        raise style.wrong(dotted, key, v, why)
    return float(v)


_STEP_TIME = Key("number", unit="s")


def signal_spec(v, dotted: str, value: Key, duration: float, style: Style) -> float | dict:
    """A number or ``{"steps": [[t, value], ...]}`` checked and normalised (floats); each value against ``value``.

    Steps start at t = 0, their times increase strictly and stay before ``duration`` (s).

    Raises:
        the ``style``'s error, naming the key (``dotted``, e.g. ``drive.voltage_V.steps[1]``).
    """
    if is_finite_number(v):
        return _float_of(value, v, dotted, style)
    if not isinstance(v, Mapping):
        raise style.error(
            dotted,
            f'must be a number or {{"steps": [[t, value], ...]}}, not {v!r}',
            'give a constant as a number, or steps as {"steps": [[0.0, a], [0.5, b]]}',
        )
    unknown = [k for k in v if k != "steps"]
    if unknown:
        raise style.unknown(dotted, unknown, ("steps",), None)
    steps = v.get("steps")
    example = f'"{dotted.split(".")[-1]}": {{"steps": [[0.0, a], [0.5, b]]}}'
    if not isinstance(steps, list) or not steps:
        raise style.error(
            f"{dotted}.steps", "must be a non-empty list of [time_s, value] pairs", f"write e.g. {example}"
        )
    out = []
    for i, pair in enumerate(steps):
        k = f"{dotted}.steps[{i}]"
        if not (isinstance(pair, list) and len(pair) == 2):
            raise style.error(k, f"must be a pair [time_s, value], not {pair!r}", f"write e.g. {example}")
        out.append([_float_of(_STEP_TIME, pair[0], k + "[0]", style), _float_of(value, pair[1], k + "[1]", style)])
    _check_step_times(out, dotted, duration, style)
    return {"steps": out}


def _check_step_times(out: list[list[float]], dotted: str, duration: float, style: Style) -> None:
    if out[0][0] != 0.0:
        raise style.error(
            f"{dotted}.steps[0]",
            f"the first step starts at {out[0][0]!r} s, not at 0",
            "start the steps at t = 0 (the first value holds from the start)",
        )
    for i in range(1, len(out)):
        if not out[i][0] > out[i - 1][0]:
            raise style.error(
                f"{dotted}.steps[{i}]",
                f"step times must be strictly increasing; {out[i][0]!r} s follows {out[i - 1][0]!r} s",
                "sort the steps by time and drop duplicates",
            )
        if out[i][0] >= duration:
            raise style.error(
                f"{dotted}.steps[{i}]",
                f"step at {out[i][0]!r} s is not before the end of the experiment (duration_s = {duration!r})",
                "drop it or lengthen duration_s",
            )


def spec_values(spec) -> list[float]:
    """The values a signal spec takes (one for a number, one per step)."""
    return [spec] if is_finite_number(spec) else [v for _, v in spec["steps"]]


def _signal(value: Key, **kw) -> Key:
    """A key holding a signal (a number or steps) whose values obey the number key ``value``."""

    def parse(v, dotted: str, ctx: Context):
        return signal_spec(v, dotted, value, ctx.out["duration_s"], ctx.style)

    return Key("any", value.fix, parse=parse, **kw)


# --------------------------------------------------------------------------------------------------
# The schema: keys in the order of the normalised description (and of their checks)
# --------------------------------------------------------------------------------------------------


def _kind(v, dotted: str, ctx: Context) -> str:
    if v not in EXPERIMENT_KINDS:
        near = nearest(str(v), EXPERIMENT_KINDS, cutoff=_HINT_CUTOFF)
        raise ctx.style.error(
            dotted,
            f"{v!r} is not a known experiment kind",
            (f"did you mean {near!r}? " if near else "")
            + f"use one of {', '.join(EXPERIMENT_KINDS)} (custom: anything else)",
        )
    return v


def _period(dt: float, dotted: str, ctx: Context) -> None:
    if dt > 0.1:
        raise ctx.style.error(
            dotted, f"{dt!r} s is implausibly long: is it in ms?", "give the period in s (1 kHz sampling: 0.001)"
        )
    duration = ctx.out["duration_s"]
    n = duration / dt
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise ctx.style.error(
            "duration_s",
            f"{duration!r} s is not a whole number of sample periods ({dt!r} s)",
            f"use a multiple of sample_period_s, e.g. {round(n) * dt:.12g}",
        )
    if round(n) > MAX_SAMPLES:
        raise ctx.style.error("duration_s", f"{round(n)} samples is too many", "shorten the experiment")


def _motor_off(drive: dict, dotted: str, ctx: Context) -> None:
    if ctx.out["experiment"] == "motor_off" and any(v != 0.0 for v in spec_values(drive["voltage_V"])):
        raise ctx.style.error(
            "drive.voltage_V",
            "a motor_off experiment needs the drive voltage 0",
            'set "drive": {"voltage_V": 0}, or use "experiment": "custom"',
        )


def _below_nyquist(mount: float | None, dotted: str, ctx: Context) -> None:
    nyquist = 0.5 / ctx.out["sample_period_s"]
    if mount is not None and mount >= nyquist:
        raise ctx.style.error(
            dotted,
            f"{mount!r} Hz is not below the Nyquist frequency {nyquist!r} Hz",
            "use a lower resonance or a shorter sample_period_s",
        )


def _block(fix: str, keys: dict[str, Key], **kw) -> Key:
    return Key("object", fix, problem="must be an object, not {value!r}", keys=keys, **kw)


_GAIN = "the gain must be >= 0 (the sign is built in)"
_LOOP_MISSING = 'give reference_rad_s (rad/s), kp and ki, e.g. {"reference_rad_s": 0.1047, "kp": 5, "ki": 200}'
_MEASUREMENT = {
    "encoder_counts_per_rev": Key(
        "integer",
        "write e.g. 524288 (2**19, a 19-bit absolute encoder)",
        positive=True,
        most=2**40,
        default=2**19,
        problem="must be a positive integer (counts per revolution), not {value!r}",
    ),
    "angle_noise_rad": Key(
        "number",
        "give the white-noise standard deviation in rad (default 2e-6)",
        least=0.0,
        most=0.1,
        unit="rad",
        default=2e-6,
    ),
    "speed_ripple_fraction": Key("number", "a fraction, not percent: 0.1 % is 1e-3", least=0.0, most=0.1, default=1e-3),
    "mount_resonance_Hz": Key(
        "number",
        "give the mount resonance in Hz (the paper's flexible mounting: 66), or null for none",
        least=0.0,
        least_open=True,
        unit="Hz",
        null="keep",
        default=None,
        after=_below_nyquist,
    ),
    "mount_damping_ratio": Key(
        "number", "a damping ratio in (0, 1], e.g. 0.05", least=0.0, least_open=True, most=1.0, default=0.05
    ),
    "mount_gain": Key(
        "number",
        "a dimensionless ratio >= 0 (gimbal inertia / mount inertia), e.g. 0.1",
        least=0.0,
        most=10.0,
        default=0.1,
    ),
    "seed": Key(
        "integer", 'write e.g. "seed": 1', least=0, default=0, problem="must be an integer >= 0, not {value!r}"
    ),
}
SCHEMA: dict[str, Key] = {
    "label": Key(
        "string",
        'write e.g. "label": "reversal at 4500 rpm"',
        positive=True,
        problem="must be a non-empty string, not {value!r}",
    ),
    "experiment": Key(
        "any",
        required=True,
        missing=f'add "experiment": one of {", ".join(EXPERIMENT_KINDS)}',
        null="absent",
        parse=_kind,
    ),
    "duration_s": Key(
        "number",
        "give the experiment length in s (> 0)",
        required=True,
        missing='add the experiment length in s, e.g. "duration_s": 1.0',
        least=0.0,
        least_open=True,
        unit="s",
    ),
    "sample_period_s": Key(
        "number",
        "give the sample period in s, e.g. 0.001 (1 kHz, the paper's DSP)",
        least=0.0,
        least_open=True,
        unit="s",
        default=DEFAULT_SAMPLE_PERIOD_S,
        after=_period,
    ),
    "flywheel_speed_rpm": _signal(
        Key(
            "number",
            "give the flywheel speed in rpm (rad/s * 60 / (2 pi)), 0..30000",
            least=0.0,
            most=30000.0,
            unit="rpm",
        ),
        required=True,
        missing='add the flywheel speed, e.g. "flywheel_speed_rpm": 4000',
    ),
    "drive": _block(
        'write e.g. "drive": {"frequency_Hz": 45000, "voltage_V": 400, "phase_rad": 1.5708}',
        {
            "frequency_Hz": _signal(
                Key(
                    "number",
                    "give the drive frequency in Hz (Table 2: 45000); is it in kHz? multiply by 1000",
                    least=1000.0,
                    most=1e6,
                    unit="Hz",
                ),
                default=DEFAULT_DRIVE["frequency_Hz"],
            ),
            "voltage_V": _signal(
                Key(
                    "number",
                    "give the drive voltage amplitude in V, >= 0 (reverse with the phase, not the sign)",
                    least=0.0,
                    most=2000.0,
                    unit="V",
                ),
                default=DEFAULT_DRIVE["voltage_V"],
            ),
            "phase_rad": _signal(
                Key(
                    "number",
                    "give the phase in rad within [-pi, pi]; is it in degrees? multiply by pi/180",
                    least=-math.pi,
                    most=math.pi,
                    unit="rad",
                ),
                default=DEFAULT_DRIVE["phase_rad"],
            ),
        },
        null="absent",
        default={},
        after=_motor_off,
    ),
    "speed_loop": Key(
        "object",
        'write e.g. "speed_loop": {"reference_rad_s": 0.1047, "kp": 5, "ki": 200}',
        problem="must be an object or null, not {value!r}",
        null="keep",
        default=None,
        required_first=True,
        check_first=("actuator",),
        keys={
            "reference_rad_s": _signal(
                Key(
                    "number",
                    "give the reference gimbal rate in rad/s (6 deg/s = 0.10472 rad/s)",
                    least=-100.0,
                    most=100.0,
                    unit="rad/s",
                ),
                required=True,
                missing=_LOOP_MISSING,
            ),
            "kp": Key("number", _GAIN, required=True, missing=_LOOP_MISSING, least=0.0),
            "ki": Key("number", _GAIN, required=True, missing=_LOOP_MISSING, least=0.0),
            "actuator": Key(
                "choice",
                'use "phase" or "frequency"',
                choices=("phase", "frequency"),
                default="phase",
                problem="{value!r} is not an actuator",
            ),
        },
    ),
    "initial": _block(
        'write e.g. "initial": {"gimbal_rate_rad_s": 0.0}',
        {k: Key("number", default=d) for k, d in DEFAULT_INITIAL.items()},
        null="absent",
        default={},
    ),
    "measurement": _block(
        'write e.g. "measurement": {"seed": 1}',
        _MEASUREMENT,
        null="absent",
        default={},
        check_first=("encoder_counts_per_rev", "seed", "mount_resonance_Hz"),
    ),
    "notes": Key("string", "write free text in quotes", problem="must be a string, not {value!r}"),
}


# --------------------------------------------------------------------------------------------------
# Parsing and loading
# --------------------------------------------------------------------------------------------------


def _value_of(doc: Mapping[str, Any], name: str, style: Style):
    return check_keys({name: doc.get(name)}, {name: SCHEMA[name]}, style)[name]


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
    if not isinstance(doc, Mapping):
        raise ExperimentError(
            source,
            None,
            f"an experiment description must be a JSON object, not {type(doc).__name__}",
            'write {"experiment": "constant_rate", "duration_s": 1.0, "flywheel_speed_rpm": 4000}',
        )
    if "seed" in doc:
        raise ExperimentError(
            source, "seed", "the seed belongs in the measurement block", 'move it: "measurement": {"seed": N}'
        )
    style = _ExperimentStyle(source)
    unknown = [k for k in doc if k not in SCHEMA and not (isinstance(k, str) and k.startswith("x_"))]
    if unknown:
        raise style.unknown("", unknown, tuple(SCHEMA), None)
    # the kind before the label: the label defaults to the file's stem, else to the kind
    kind = _value_of(doc, "experiment", style)
    if "label" not in doc:
        named = isinstance(source, (str, os.PathLike)) and source != "<experiment>"
        doc = {**doc, "label": Path(source).stem if named else kind}
    out = check_keys(doc, SCHEMA, style)
    for k in out:
        if k not in SCHEMA:
            out[k] = copy.deepcopy(out[k])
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
        doc = strict_loads(text, constants=True)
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


def as_description(desc) -> dict:
    """A description dict from a dict (validated again) or a file path (loaded)."""
    if isinstance(desc, (str, os.PathLike)):
        return load_experiment(desc)
    return parse_experiment(desc)
