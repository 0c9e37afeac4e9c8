"""The rules of the "sgcmg-log/1" gimbal-log format: its columns, its sidecar schema and its checks.

Columns (CSV header names carry the unit): ``time_s`` (s), ``gimbal_angle_rad`` (rad) or
``gimbal_angle_counts`` (integer encoder counts), the inputs ``flywheel_speed_rpm`` (rpm),
``drive_frequency_Hz`` (Hz), ``drive_voltage_V`` (V), ``drive_phase_rad`` (rad) (each a column or a
number in the sidecar's ``constant_inputs``), and the optional ``gimbal_rate_rad_s`` and
``reference_rate_rad_s`` (rad/s).  The sidecar schema is the table ``SIDECAR_SCHEMA``, checked by
``identification.logs._logio.check_sidecar``.  The checks of a header (allowed and required columns,
with unit hints for a known quantity in another unit), of the time stamps (strictly increasing,
uniform, matching ``sample_period_s``) are here, those of physical plausibility (the angle's rate,
the inputs' ranges) in ``_gimbal_units``; all are documented, in the order they run, in
docs/log_format.md.  Each raises
``LogError`` naming the file, the line and column where they apply, and a ``Fix:``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .._schema import Key
from ._logio import LogError, first, fmt, nearest
from ._sidecar import format_key

LOG_FORMAT = "sgcmg-log/1"
HEADER_EXAMPLE = "time_s,gimbal_angle_rad,flywheel_speed_rpm"
SIDECAR_TEMPLATE = '{"format": "sgcmg-log/1", "sample_period_s": 0.001}'

# Allowed CSV columns, in the order write_log writes them: name -> what it is (for messages).
COLUMN_INFO: dict[str, str] = {
    "time_s": "time in s",
    "gimbal_angle_rad": "gimbal (encoder) angle in rad",
    "gimbal_angle_counts": "gimbal (encoder) angle in integer encoder counts",
    "flywheel_speed_rpm": "flywheel speed in rpm",
    "drive_frequency_Hz": "USM drive frequency in Hz",
    "drive_voltage_V": "USM drive voltage amplitude in V",
    "drive_phase_rad": "USM drive phase difference in rad",
    "gimbal_rate_rad_s": "logged gimbal rate in rad/s",
    "reference_rate_rad_s": "speed-loop reference rate in rad/s",
}
COLUMNS: tuple[str, ...] = tuple(COLUMN_INFO)
# Inputs that may be given once in the sidecar's ``constant_inputs`` instead of as a column.
CONSTANT_INPUTS: tuple[str, ...] = (
    "flywheel_speed_rpm",
    "drive_frequency_Hz",
    "drive_voltage_V",
    "drive_phase_rad",
)

# Plausibility limits (documented in docs/log_format.md).
FLYWHEEL_MAX_RPM = 30000.0
DRIVE_FREQUENCY_MIN_HZ = 1000.0
DRIVE_FREQUENCY_MAX_HZ = 1.0e6
DRIVE_VOLTAGE_MAX_V = 2000.0
GAP_FACTOR = 1.5  # a step longer than this times the median period is a gap
SHORT_STEP_FACTOR = 0.5  # a step shorter than this times the median period is irregular sampling
PERIOD_RTOL = 0.01  # median period vs the sidecar's sample_period_s
# An angle in rad beyond this is no gimbal angle: 1.6e8 turns, 115 days at 100 rad/s; and up to it
# float64 still holds the angle to 1e-7 rad, 1/100 of a 19-bit encoder step (1.2e-5 rad).
ANGLE_MAX_RAD = 1.0e9
# A one-step jump this close to a whole number of turns (1..WRAP_MAX_TURNS) is diagnosed as an
# encoder wrap; a larger multiple is a corrupt value or a unit error, not a wrap.
WRAP_TOLERANCE_TURNS = 0.1
WRAP_MAX_TURNS = 10


# --------------------------------------------------------------------------------------------------
# Unit hints
# --------------------------------------------------------------------------------------------------

# Unit hints for unknown columns: quantity prefix -> (the format's column, unit kind).
_QUANTITY_PREFIXES: dict[str, tuple[str, str]] = {
    "time": ("time_s", "time"),
    "t": ("time_s", "time"),
    "timestamp": ("time_s", "time"),
    "gimbal_angle": ("gimbal_angle_rad", "angle"),
    "gimbal_position": ("gimbal_angle_rad", "angle"),
    "angle": ("gimbal_angle_rad", "angle"),
    "theta": ("gimbal_angle_rad", "angle"),
    "encoder": ("gimbal_angle_rad", "angle"),
    "flywheel_speed": ("flywheel_speed_rpm", "speed"),
    "flywheel": ("flywheel_speed_rpm", "speed"),
    "drive_frequency": ("drive_frequency_Hz", "frequency"),
    "drive_freq": ("drive_frequency_Hz", "frequency"),
    "drive_voltage": ("drive_voltage_V", "voltage"),
    "drive_phase": ("drive_phase_rad", "angle"),
    "gimbal_rate": ("gimbal_rate_rad_s", "rate"),
    "omega": ("gimbal_rate_rad_s", "rate"),
    "reference_rate": ("reference_rate_rad_s", "rate"),
}
_PI = math.pi
# unit kind -> {unit spelling: (unit as printed, factor to the format's unit)}
_UNIT_FACTORS: dict[str, dict[str, tuple[str, float]]] = {
    "time": {
        "s": ("s", 1.0),
        "sec": ("s", 1.0),
        "ms": ("ms", 1e-3),
        "us": ("us", 1e-6),
        "ns": ("ns", 1e-9),
        "min": ("min", 60.0),
        "h": ("h", 3600.0),
    },
    "angle": {
        "rad": ("rad", 1.0),
        "deg": ("deg", _PI / 180),
        "degree": ("deg", _PI / 180),
        "degrees": ("deg", _PI / 180),
        "mrad": ("mrad", 1e-3),
        "urad": ("urad", 1e-6),
        "arcsec": ("arcsec", _PI / 648000),
        "arcmin": ("arcmin", _PI / 10800),
        "rev": ("rev", 2 * _PI),
        "counts": ("counts", float("nan")),
        "count": ("counts", float("nan")),
        "cnt": ("counts", float("nan")),
        "ticks": ("counts", float("nan")),
    },
    "rate": {
        "rad_s": ("rad/s", 1.0),
        "rad_per_s": ("rad/s", 1.0),
        "rads": ("rad/s", 1.0),
        "deg_s": ("deg/s", _PI / 180),
        "deg_per_s": ("deg/s", _PI / 180),
        "dps": ("deg/s", _PI / 180),
        "mrad_s": ("mrad/s", 1e-3),
        "rpm": ("rpm", 2 * _PI / 60),
        "hz": ("rev/s", 2 * _PI),
    },
    "speed": {
        "rpm": ("rpm", 1.0),
        "rad_s": ("rad/s", 60 / (2 * _PI)),
        "rad_per_s": ("rad/s", 60 / (2 * _PI)),
        "hz": ("rev/s", 60.0),
        "rps": ("rev/s", 60.0),
        "krpm": ("krpm", 1000.0),
    },
    "frequency": {
        "Hz": ("Hz", 1.0),
        "kHz": ("kHz", 1e3),
        "MHz": ("MHz", 1e6),
        "mHz": ("mHz", 1e-3),
        "hz": ("Hz", 1.0),
        "khz": ("kHz", 1e3),
    },
    "voltage": {
        "V": ("V", 1.0),
        "mV": ("mV", 1e-3),
        "kV": ("kV", 1e3),
        "v": ("V", 1.0),
        "mv": ("mV", 1e-3),
        "kv": ("kV", 1e3),
        "vpp": ("V", 1.0),
    },
}


def unit_hint(name: str) -> tuple[str, str] | None:
    """(problem sentence, fix) for a column name that is a known quantity in another unit."""
    lname = name.lower()
    for prefix in sorted(_QUANTITY_PREFIXES, key=len, reverse=True):
        target, kind = _QUANTITY_PREFIXES[prefix]
        if lname == prefix:
            return (
                f"the column name carries no unit; the format wants {target} ({COLUMN_INFO[target]})",
                f"convert the values to that unit if needed and rename the column to {target}",
            )
        if not lname.startswith(prefix + "_"):
            continue
        unit = name[len(prefix) + 1 :]
        table = _UNIT_FACTORS[kind]
        found = table.get(unit) or table.get(unit.lower())
        if found is None:
            return None  # not a unit we know: the nearest allowed name (difflib) is the better hint
        printed, factor = found
        if kind == "angle" and printed == "counts" and target == "gimbal_angle_rad":
            return (
                "integer encoder counts go in the column gimbal_angle_counts",
                "rename the column to gimbal_angle_counts and give encoder_counts_per_rev in the sidecar",
            )
        if factor == 1.0:
            return (
                f"the format spells this column {target} (names are case-sensitive)",
                f"rename the column to {target}",
            )
        inverse = 1.0 / factor
        if factor >= 1 or inverse != round(inverse):
            how = f"multiply by {int(factor) if factor == round(factor) else factor!r}"
        else:
            how = f"divide by {round(inverse)!r}"
        extra = " (numpy.deg2rad)" if printed == "deg" and kind == "angle" else ""
        extra = " (numpy.deg2rad)" if printed == "deg/s" else extra
        return (
            f"the format wants {target}, {COLUMN_INFO[target]}, not {printed}",
            f"convert {printed} to the format's unit: {how}{extra}, and rename the column to {target}",
        )
    return None


def _constant_input_hint(key: str) -> tuple[str, str] | None:
    """An unknown ``constant_inputs`` key that is a known input in another unit (drive_frequency_kHz)."""
    hint = unit_hint(key)
    return (f"; {hint[0]}", hint[1].replace("the column", "the key")) if hint else None


# --------------------------------------------------------------------------------------------------
# The sidecar schema (docs/log_format.md, "Sidecar keys"); null means the same as an absent key
# --------------------------------------------------------------------------------------------------

SIDECAR_SCHEMA: dict[str, Key] = {
    "format": format_key(
        LOG_FORMAT,
        f'set "format": "{LOG_FORMAT}" if the file follows this format '
        "(docs/log_format.md), or convert the log (load_logs reads either "
        "format)",
    ),
    "sample_period_s": Key(
        "number",
        'write the encoder sample period in seconds, e.g. "sample_period_s": 0.001 for 1 kHz',
        required=True,
        positive=True,
        unit="s",
    ),
    # up to 2**40 counts per revolution: 2 pi / counts stays a normal float64
    "encoder_counts_per_rev": Key(
        "integer",
        'write the encoder counts per revolution as an integer, e.g. "encoder_counts_per_rev": 4096',
        positive=True,
        most=2.0**40,
    ),
    "label": Key("string", 'write it in double quotes: "label": "..."'),
    "experiment": Key("string", 'write it in double quotes: "experiment": "..."'),
    "notes": Key("string", 'write it in double quotes: "notes": "..."'),
    "constant_inputs": Key(
        "object",
        'write it as {"drive_frequency_Hz": 45000, ...}',
        keys={
            name: Key("number", f"write the value as a plain JSON number in the unit of {name}")
            for name in CONSTANT_INPUTS
        },
        unknown=_constant_input_hint,
    ),
    "synthetic": Key("bool", 'write "synthetic": true or false'),
    "true_params": Key("object", 'write it as {"name": value, ...} or leave it out'),
    "speed_loop": Key(
        "object",
        'write the PI settings, e.g. "speed_loop": {"kp": 0.5, "ki": 2.0, '
        '"actuator": "phase"}, or null when the speed loop was off',
    ),
}
SIDECAR_KEYS: tuple[str, ...] = tuple(SIDECAR_SCHEMA)


# --------------------------------------------------------------------------------------------------
# Header: allowed and required columns
# --------------------------------------------------------------------------------------------------


def check_header(cpath: Path, names: list[str], doc: dict) -> None:
    """The format's header rules, after the generic ones of ``_logio.read_table``."""
    for n in names:
        if n not in COLUMN_INFO:
            _unknown_column(cpath, n)
    header_fix = f"the first line must be the header, e.g. {HEADER_EXAMPLE}"
    ci = doc.get("constant_inputs") or {}
    if "time_s" not in names:
        raise LogError(cpath, "required column time_s is missing", f"add the column time_s ({header_fix})", line=1)
    has_rad, has_counts = "gimbal_angle_rad" in names, "gimbal_angle_counts" in names
    if has_rad and has_counts:
        raise LogError(
            cpath,
            "both gimbal_angle_rad and gimbal_angle_counts are given; the format takes exactly one",
            "keep one of them (the raw counts, if you have them)",
            line=1,
            column="gimbal_angle_counts",
        )
    if not (has_rad or has_counts):
        raise LogError(
            cpath,
            "required gimbal angle column is missing (gimbal_angle_rad or gimbal_angle_counts)",
            "add the encoder angle as gimbal_angle_rad (rad) or gimbal_angle_counts (integer counts)",
            line=1,
        )
    for name in CONSTANT_INPUTS:
        if name in names and name in ci:
            raise LogError(
                cpath,
                f"{name} is given twice: as a column and in the sidecar's constant_inputs",
                f"remove either the column or constant_inputs.{name}",
                line=1,
                column=name,
            )
        if name not in names and name not in ci:
            raise LogError(
                cpath,
                f"required input {name} ({COLUMN_INFO[name]}) is neither a column nor in the sidecar's constant_inputs",
                f'add a column {name}, or, if it was constant, "constant_inputs": {{"{name}": <value>}} to the sidecar',
                line=1,
            )
    if has_counts and doc.get("encoder_counts_per_rev") is None:
        raise LogError(
            cpath,
            "the angle is logged in counts (gimbal_angle_counts) but the sidecar has no encoder_counts_per_rev",
            'add "encoder_counts_per_rev": <counts per revolution> to the sidecar',
            line=1,
            column="gimbal_angle_counts",
        )


def _unknown_column(cpath: Path, n: str) -> None:
    hint = unit_hint(n)
    near = nearest(n, COLUMNS)
    problem = f"unknown column {n!r}. Allowed columns: {', '.join(COLUMNS)}"
    if near:
        problem += f". Nearest allowed name: {near!r}"
    if hint:
        problem += f"; {hint[0]}"
        fix = hint[1]
    elif near:
        fix = f"rename the column to {near!r} if that is what it holds (mind the unit), otherwise remove it"
    else:
        fix = "rename the column to one of the allowed names (mind the unit) or remove it"
    raise LogError(cpath, problem, fix, line=1, column=n)


# --------------------------------------------------------------------------------------------------
# Time stamps
# --------------------------------------------------------------------------------------------------


def check_time(cpath: Path, t: np.ndarray, lines: np.ndarray, sp: float, jpath: Path) -> None:
    """Strictly increasing, uniform (no gap, no short step), median step = ``sample_period_s`` (s)."""
    if t.size < 2:
        return
    with np.errstate(over="ignore", invalid="ignore"):  # huge stamps: inf steps are reported below
        dt = np.diff(t)
    k = first(dt <= 0)
    if k is not None:
        a, b = int(lines[k]), int(lines[k + 1])
        if dt[k] == 0:
            raise LogError(
                cpath,
                f"duplicate time stamp: t = {float(t[k + 1])!r} s here and on line {a}",
                "remove the repeated sample (each time stamp once; a logger that writes a sample twice?)",
                line=b,
                column="time_s",
            )
        raise LogError(
            cpath,
            f"time is not strictly increasing: t = {float(t[k + 1])!r} s here after t = {float(t[k])!r} s on line {a}",
            "sort the rows by time, or split the log where the clock was reset",
            line=b,
            column="time_s",
        )
    k = first(~np.isfinite(dt))
    if k is not None:
        raise LogError(
            cpath,
            f"the step from t = {float(t[k])!r} s (line {int(lines[k])}) to "
            f"t = {float(t[k + 1])!r} s overflows float64: not plausible time stamps",
            "write time_s in seconds from the start of the log",
            line=int(lines[k + 1]),
            column="time_s",
        )
    med = float(np.median(dt))
    k = first((dt > GAP_FACTOR * med) | (dt < SHORT_STEP_FACTOR * med))  # the first non-uniform step
    if k is not None:
        step = float(dt[k])
        ratio = step / med  # Python floats: a huge ratio is inf, not a NumPy warning
        if step > GAP_FACTOR * med:
            missing = f"about {round(ratio - 1)}" if math.isfinite(ratio) else "countless"
            plural = "s" if not math.isfinite(ratio) or round(ratio - 1) != 1 else ""
            raise LogError(
                cpath,
                f"gap in the time stamps: {fmt(step)} s between line {int(lines[k])} and "
                f"this line, {ratio:.3g} times the median sample period {fmt(med)} s "
                f"({missing} missing sample{plural})",
                "the format needs a uniform sample period: split the log at the gap into two logs, or re-record",
                line=int(lines[k + 1]),
                column="time_s",
            )
        raise LogError(
            cpath,
            f"irregular sampling: a step of {fmt(step)} s from line {int(lines[k])}, less "
            f"than half the median sample period {fmt(med)} s",
            "the format needs a uniform sample period: resample the log onto a uniform time grid "
            "or remove the extra sample",
            line=int(lines[k + 1]),
            column="time_s",
        )
    _check_period(cpath, med, sp, jpath)


def _check_period(cpath: Path, med: float, sp: float, jpath: Path) -> None:
    ratio = med / sp
    if abs(ratio - 1) <= PERIOD_RTOL:
        return
    hint = ""
    fix = (
        "make time_s seconds and sample_period_s the true sample period in seconds; if the logger's "
        "period really drifted, resample onto a uniform grid"
    )
    for factor, what in ((1e3, "ms"), (1e6, "us")):
        if abs(ratio / factor - 1) < 0.05:
            hint = f" The ratio is ~{factor:g}: a unit mistake? Is time_s in {what} but labelled s?"
            fix = f"convert time_s to seconds (divide {what} by {factor:g})"
        elif abs(ratio * factor - 1) < 0.05:
            hint = f" The ratio is ~1/{factor:g}: a unit mistake? Is sample_period_s given in {what} instead of s?"
            fix = f"give sample_period_s in seconds (divide {what} by {factor:g}): {med:.6g}"
    raise LogError(
        cpath,
        f"the median sample period of time_s is {fmt(med)} s but the sidecar {jpath.name} "
        f"says sample_period_s = {sp!r} s (ratio {ratio:.6g}, more than {PERIOD_RTOL:.0%} "
        f"off).{hint}",
        fix,
        column="time_s",
    )


# --------------------------------------------------------------------------------------------------
# Physical plausibility
# --------------------------------------------------------------------------------------------------
