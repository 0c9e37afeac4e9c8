"""Encoder logs in the "sgcmg-log/1" format: a validating loader and an exact writer.

A log is ``NAME.csv`` (a header row of unit-carrying column names, then numeric rows) plus a JSON
sidecar ``NAME.json`` next to it.  The format and every check made here are documented in
``docs/log_format.md``.  Only NumPy and the standard library are used for reading; writing goes
through ``sgcmg_jax.atomic_write_text`` so that a log file is either absent or complete.

Every problem with a log is reported as a :class:`LogError` whose message starts with the file's
path, then ``line N`` / ``column NAME`` where that applies, then what is wrong, then ``Fix: ...``.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import hashlib
import io
import json
import math
import os
import re
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "LOG_FORMAT",
    "COLUMNS",
    "CONSTANT_INPUTS",
    "SIDECAR_KEYS",
    "LogError",
    "LogWarning",
    "GimbalLog",
    "load_log",
    "load_logs",
    "write_log",
    "file_sha256",
]

LOG_FORMAT = "sgcmg-log/1"

# Allowed CSV columns, in the order write_log writes them: name -> what it is (for messages).
_COLUMN_INFO: dict[str, str] = {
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
COLUMNS: tuple[str, ...] = tuple(_COLUMN_INFO)
# Inputs that may be given once in the sidecar's ``constant_inputs`` instead of as a column.
CONSTANT_INPUTS: tuple[str, ...] = (
    "flywheel_speed_rpm",
    "drive_frequency_Hz",
    "drive_voltage_V",
    "drive_phase_rad",
)
_DRIVE = ("drive_frequency_Hz", "drive_voltage_V", "drive_phase_rad")
SIDECAR_KEYS: tuple[str, ...] = (
    "format",
    "sample_period_s",
    "encoder_counts_per_rev",
    "label",
    "experiment",
    "notes",
    "constant_inputs",
    "synthetic",
    "true_params",
    "speed_loop",
)

# Plausibility limits (documented in docs/log_format.md).
FLYWHEEL_MAX_RPM = 30000.0
DRIVE_FREQUENCY_MIN_HZ = 1000.0
DRIVE_FREQUENCY_MAX_HZ = 1.0e6
DRIVE_VOLTAGE_MAX_V = 2000.0
GAP_FACTOR = 1.5  # a step longer than this times the median period is a gap
SHORT_STEP_FACTOR = 0.5  # a step shorter than this times the median period is irregular sampling
PERIOD_RTOL = 0.01  # median period vs the sidecar's sample_period_s

_NUMBER = re.compile(r"\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*")
_NAN_TEXT = {"nan", "+nan", "-nan", "na", "n/a", "null", "none"}
_INF_TEXT = {"inf", "+inf", "-inf", "infinity", "+infinity", "-infinity"}


# --------------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------------


class LogError(ValueError):
    """A log file is malformed.  ``str(err)`` is ``PATH[, line N][, column NAME]: problem\\n  Fix: ...``.

    Attributes: ``path`` (str), ``line`` (1-based line in the file, header = 1, or None), ``column``
    (column name; for a sidecar JSON syntax error the character column; or None), ``problem``, ``fix``.
    """

    def __init__(self, path, problem: str, fix: str, *, line: int | None = None, column=None):
        self.path = os.fspath(path)
        self.line = line
        self.column = column
        self.problem = problem
        self.fix = fix
        where = [self.path]
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column}")
        super().__init__(f"{', '.join(where)}: {problem}\n  Fix: {fix}")

    def __reduce__(self):  # picklable (multiprocessing) despite the keyword-only fields
        return (_rebuild_log_error, (self.path, self.problem, self.fix, self.line, self.column))


def _rebuild_log_error(path, problem, fix, line, column):
    return LogError(path, problem, fix, line=line, column=column)


class LogWarning(UserWarning):
    """A log is loadable but something in it looks suspicious (for instance rad/s labelled rpm)."""


# --------------------------------------------------------------------------------------------------
# The log
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class GimbalLog:
    """One loaded encoder log.  Arrays are float64, one value per sample, and read-only.

    ``theta`` is in rad (converted from counts where counts were logged; then ``theta_counts`` holds
    the integer counts).  Inputs given once in the sidecar's ``constant_inputs`` are expanded to
    arrays.  ``metadata`` is the whole sidecar; ``columns`` the CSV header as written.
    """

    path: Path
    label: str
    experiment: str | None
    t: np.ndarray
    theta: np.ndarray
    flywheel_speed_rpm: np.ndarray
    drive_frequency_Hz: np.ndarray
    drive_voltage_V: np.ndarray
    drive_phase_rad: np.ndarray
    gimbal_rate: np.ndarray | None
    reference_rate: np.ndarray | None
    sample_period_s: float
    encoder_counts_per_rev: int | None
    encoder_resolution_rad: float | None
    metadata: dict
    sha256: str
    sidecar_sha256: str
    theta_counts: np.ndarray | None = None
    columns: tuple[str, ...] = ()
    sidecar_path: Path | None = None

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, s."""
        return float(self.t[-1] - self.t[0]) if self.t.size else 0.0

    @property
    def n_samples(self) -> int:
        return int(self.t.size)

    def __len__(self) -> int:
        return int(self.t.size)

    def __repr__(self) -> str:
        return (
            f"GimbalLog(label={self.label!r}, experiment={self.experiment!r}, n_samples={self.n_samples}, "
            f"duration={self.duration:.6g} s, sample_period_s={self.sample_period_s!r}, path={str(self.path)!r})"
        )


# --------------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------------


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _resolve(path) -> tuple[Path, Path]:
    """(csv, json) paths for a .csv path, a .json path or a stem."""
    p = Path(os.fspath(path))
    suffix = p.suffix.lower()
    if suffix == ".csv":
        return p, p.with_suffix(".json")
    if suffix == ".json":
        return p.with_suffix(".csv"), p
    return Path(str(p) + ".csv"), Path(str(p) + ".json")


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def _line_of_offset(data: bytes, offset: int) -> int:
    return data.count(b"\n", 0, offset) + 1


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _nearest(name: str, choices: Iterable[str]) -> str | None:
    m = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.5)
    if not m:
        m = difflib.get_close_matches(name.lower(), [c.lower() for c in choices], n=1, cutoff=0.5)
        if m:
            m = [c for c in choices if c.lower() == m[0]]
    return m[0] if m else None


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
    "time": {"s": ("s", 1.0), "sec": ("s", 1.0), "ms": ("ms", 1e-3), "us": ("us", 1e-6),
             "ns": ("ns", 1e-9), "min": ("min", 60.0), "h": ("h", 3600.0)},
    "angle": {"rad": ("rad", 1.0), "deg": ("deg", _PI / 180), "degree": ("deg", _PI / 180),
              "degrees": ("deg", _PI / 180), "mrad": ("mrad", 1e-3), "urad": ("urad", 1e-6),
              "arcsec": ("arcsec", _PI / 648000), "arcmin": ("arcmin", _PI / 10800),
              "rev": ("rev", 2 * _PI), "counts": ("counts", float("nan")), "count": ("counts", float("nan")),
              "cnt": ("counts", float("nan")), "ticks": ("counts", float("nan"))},
    "rate": {"rad_s": ("rad/s", 1.0), "rad_per_s": ("rad/s", 1.0), "rads": ("rad/s", 1.0),
             "deg_s": ("deg/s", _PI / 180), "deg_per_s": ("deg/s", _PI / 180), "dps": ("deg/s", _PI / 180),
             "mrad_s": ("mrad/s", 1e-3), "rpm": ("rpm", 2 * _PI / 60), "hz": ("rev/s", 2 * _PI)},
    "speed": {"rpm": ("rpm", 1.0), "rad_s": ("rad/s", 60 / (2 * _PI)), "rad_per_s": ("rad/s", 60 / (2 * _PI)),
              "hz": ("rev/s", 60.0), "rps": ("rev/s", 60.0), "krpm": ("krpm", 1000.0)},
    "frequency": {"Hz": ("Hz", 1.0), "kHz": ("kHz", 1e3), "MHz": ("MHz", 1e6), "mHz": ("mHz", 1e-3),
                  "hz": ("Hz", 1.0), "khz": ("kHz", 1e3)},
    "voltage": {"V": ("V", 1.0), "mV": ("mV", 1e-3), "kV": ("kV", 1e3), "v": ("V", 1.0),
                "mv": ("mV", 1e-3), "kv": ("kV", 1e3), "vpp": ("V", 1.0)},
}


def _unit_hint(name: str) -> tuple[str, str] | None:
    """(problem sentence, fix) for a column name that is a known quantity in another unit."""
    lname = name.lower()
    for prefix in sorted(_QUANTITY_PREFIXES, key=len, reverse=True):
        target, kind = _QUANTITY_PREFIXES[prefix]
        if lname == prefix:
            return (
                f"the column name carries no unit; the format wants {target} ({_COLUMN_INFO[target]})",
                f"convert the values to that unit if needed and rename the column to {target}",
            )
        if not lname.startswith(prefix + "_"):
            continue
        unit = name[len(prefix) + 1:]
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
            f"the format wants {target}, {_COLUMN_INFO[target]}, not {printed}",
            f"convert {printed} to the format's unit: {how}{extra}, and rename the column to {target}",
        )
    return None


# --------------------------------------------------------------------------------------------------
# Sidecar
# --------------------------------------------------------------------------------------------------


class _DuplicateKey(Exception):
    pass


def _no_duplicates(pairs):
    seen = {}
    for k, v in pairs:
        if k in seen:
            raise _DuplicateKey(k)
        seen[k] = v
    return seen


def _reject_constant(name):
    raise ValueError(f"{name} is not valid JSON (non-finite numbers are not allowed)")


_SIDECAR_TEMPLATE = '{"format": "sgcmg-log/1", "sample_period_s": 0.001}'


def _parse_sidecar(jpath: Path, data: bytes) -> dict:
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise LogError(jpath, f"the sidecar is not UTF-8 text (undecodable byte at offset {e.start})",
                       "save the sidecar as UTF-8 JSON", line=_line_of_offset(data, e.start)) from None
    if not text.strip():
        raise LogError(jpath, "the sidecar file is empty",
                       f"write a JSON object into it, at least {_SIDECAR_TEMPLATE}")
    try:
        doc = json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_reject_constant)
    except _DuplicateKey as e:
        raise LogError(jpath, f"the sidecar gives the key {e.args[0]!r} twice",
                       "keep one of the two entries") from None
    except json.JSONDecodeError as e:
        raise LogError(jpath, f"the sidecar is not valid JSON: {e.msg}",
                       "correct the JSON syntax there (keys and strings in double quotes, no trailing "
                       "commas, no comments)", line=e.lineno, column=e.colno) from None
    except ValueError as e:  # NaN / Infinity constants
        raise LogError(jpath, f"the sidecar is not valid JSON: {e}",
                       "write finite numbers only (or strings for notes)") from None
    if not isinstance(doc, dict):
        raise LogError(jpath, f"the sidecar must be a JSON object, not a {type(doc).__name__}",
                       f"wrap the settings in {{...}}, at least {_SIDECAR_TEMPLATE}")

    unknown = [k for k in doc if k not in SIDECAR_KEYS and not k.startswith("x_")]
    if unknown:
        hints = []
        for k in unknown:
            near = _nearest(k, SIDECAR_KEYS)
            hints.append(f"{k!r}" + (f" (did you mean {near!r}?)" if near else ""))
        raise LogError(jpath, f"unknown sidecar key{'s' if len(unknown) > 1 else ''} {', '.join(hints)}; "
                       f"allowed keys: {', '.join(SIDECAR_KEYS)}, and any key starting with 'x_'",
                       "rename the key to an allowed one, or prefix your own keys with 'x_' "
                       "(for example 'x_operator')")

    if "format" not in doc:
        raise LogError(jpath, "the sidecar has no 'format' key",
                       f'add "format": "{LOG_FORMAT}" to the sidecar')
    if doc["format"] != LOG_FORMAT:
        raise LogError(jpath, f"the sidecar's format is {doc['format']!r}; this loader reads {LOG_FORMAT!r} only",
                       f'set "format": "{LOG_FORMAT}" if the file follows this format '
                       "(docs/log_format.md), or convert the log")

    if "sample_period_s" not in doc:
        raise LogError(jpath, "the sidecar has no 'sample_period_s' key (required)",
                       'add "sample_period_s": <the encoder sample period in s, e.g. 0.001 for 1 kHz>')
    sp = doc["sample_period_s"]
    if not _is_number(sp) or not math.isfinite(sp) or sp <= 0:
        raise LogError(jpath, f"sample_period_s must be a number > 0 (s), not {sp!r}",
                       'write the sample period in seconds, e.g. "sample_period_s": 0.001')

    cpr = doc.get("encoder_counts_per_rev")
    if cpr is not None and (not isinstance(cpr, int) or isinstance(cpr, bool) or cpr <= 0):
        raise LogError(jpath, f"encoder_counts_per_rev must be an integer > 0, not {cpr!r}",
                       'write the encoder counts per revolution as an integer, e.g. "encoder_counts_per_rev": 4096')

    for key in ("label", "experiment", "notes"):
        v = doc.get(key)
        if v is not None and not isinstance(v, str):
            raise LogError(jpath, f"{key} must be a string, not {v!r}",
                           f'write it in double quotes: "{key}": "..."')
    v = doc.get("synthetic")
    if v is not None and not isinstance(v, bool):
        raise LogError(jpath, f"synthetic must be true or false, not {v!r}", 'write "synthetic": true or false')
    v = doc.get("true_params")
    if v is not None and not isinstance(v, dict):
        raise LogError(jpath, f"true_params must be a JSON object, not {type(v).__name__}",
                       'write it as {"name": value, ...} or leave it out')
    v = doc.get("speed_loop")
    if v is not None and not isinstance(v, dict):
        raise LogError(jpath, f"speed_loop must be a JSON object or null, not {type(v).__name__}",
                       'write the PI settings, e.g. "speed_loop": {"kp": 0.5, "ki": 2.0, "actuator": "phase"}, '
                       "or null when the speed loop was off")

    ci = doc.get("constant_inputs")
    if ci is not None:
        if not isinstance(ci, dict):
            raise LogError(jpath, f"constant_inputs must be a JSON object, not {type(ci).__name__}",
                           'write it as {"drive_frequency_Hz": 45000, ...}')
        for k, val in ci.items():
            if k not in CONSTANT_INPUTS:
                hint = _unit_hint(k)
                near = _nearest(k, CONSTANT_INPUTS)
                text = f"constant_inputs has an unknown key {k!r}; allowed: {', '.join(CONSTANT_INPUTS)}"
                if hint:
                    text += f"; {hint[0]}"
                elif near:
                    text += f" (did you mean {near!r}?)"
                raise LogError(jpath, text, hint[1].replace("the column", "the key") if hint else
                               (f"rename it to {near!r}" if near else "remove it or use one of the allowed names"))
            if not _is_number(val) or not math.isfinite(val):
                raise LogError(jpath, f"constant_inputs.{k} must be a finite number, not {val!r}",
                               f"write the value as a plain JSON number in the unit of {k}")
    return doc


# --------------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------------


def _bad_cell(cpath: Path, line: int, column: str, cell: str) -> LogError:
    s = cell.strip().lower()
    if s in _NAN_TEXT:
        return LogError(cpath, f"missing value (NaN): the cell reads {cell!r}",
                        "every cell must hold a finite number: drop the row (the time step must stay "
                        "uniform, so re-record or cut the log there) or fill the value in",
                        line=line, column=column)
    if s in _INF_TEXT:
        return LogError(cpath, f"infinite value: the cell reads {cell!r}",
                        "every cell must hold a finite number: fix the value (a sensor overflow?)",
                        line=line, column=column)
    if not s:
        return LogError(cpath, "empty cell", "every cell must hold a number: fill it in or remove the row",
                        line=line, column=column)
    extra = ""
    if "," in cell or ";" in cell:
        extra = " (decimal comma or wrong delimiter?)"
    return LogError(cpath, f"not a number: the cell reads {cell!r}{extra}",
                    "write plain decimal numbers with a '.' decimal point (e.g. 0.0125 or 1.25e-2), "
                    "no units, quotes or thousands separators", line=line, column=column)


def _read_table(cpath: Path, data: bytes, doc: dict):
    """Parse and type-check the CSV; returns (names, {name: float array}, {name: raw cells}, lines)."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise LogError(cpath, f"the file is not UTF-8 text (undecodable byte at offset {e.start})",
                       "save the log as plain UTF-8 (or ASCII) CSV", line=_line_of_offset(data, e.start)) from None
    if not text.strip():
        raise LogError(cpath, "the file is empty",
                       "write a header row (e.g. time_s,gimbal_angle_rad,flywheel_speed_rpm) and the data rows")
    if "\x00" in text:
        raise LogError(cpath, "the file contains NUL bytes (binary data?)", "export the log as plain text CSV",
                       line=text.count("\n", 0, text.index("\x00")) + 1)

    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    prev_line = 0
    try:
        header = next(reader)
        prev_line = reader.line_num
        names = [c.strip() for c in header]
        _check_header(cpath, names, doc)
        ncol = len(names)
        cells: list[list[str]] = [[] for _ in names]
        lines: list[int] = []
        blank_line = None
        for row in reader:
            line = prev_line + 1
            prev_line = reader.line_num
            if not row:
                if blank_line is None:
                    blank_line = line
                continue
            if blank_line is not None:
                raise LogError(cpath, "empty line in the middle of the data",
                               "remove the empty line (only trailing empty lines are allowed)", line=blank_line)
            if len(row) != ncol:
                hint = ""
                if len(row) > ncol and row[-1].strip() == "":
                    hint = " (a trailing comma?)"
                raise LogError(cpath, f"the row has {len(row)} cells but the header has {ncol} columns "
                               f"({', '.join(names)}){hint}",
                               "give every row exactly one value per header column, separated by commas",
                               line=line)
            for j, c in enumerate(row):
                cells[j].append(c)
            lines.append(line)
    except csv.Error as e:
        raise LogError(cpath, f"CSV syntax error: {e}",
                       "check the quoting on that line (plain numbers need no quotes)",
                       line=prev_line + 1) from None

    if not lines:
        raise LogError(cpath, "the file has a header but no data rows", "add the logged samples below the header",
                       line=2)

    # Numbers: strict syntax first (so that '1_0', 'nan', '' are caught with their text), then finite.
    first_bad = None  # (row index, column index)
    for j, col in enumerate(cells):
        match = _NUMBER.fullmatch
        for i, c in enumerate(col):
            if first_bad is not None and i >= first_bad[0]:
                break
            if match(c) is None:
                first_bad = (i, j)
                break
    if first_bad is not None:
        i, j = first_bad
        raise _bad_cell(cpath, lines[i], names[j], cells[j][i])
    values: dict[str, np.ndarray] = {}
    first_inf = None
    for j, name in enumerate(names):
        arr = np.array(cells[j], dtype=np.float64)
        k = _first(~np.isfinite(arr))
        if k is not None and (first_inf is None or k < first_inf[0]):
            first_inf = (k, j)
        values[name] = arr
    if first_inf is not None:
        i, j = first_inf
        raise LogError(cpath, f"the number {cells[j][i].strip()!r} overflows to infinity",
                       "write a finite float64 value (|x| < 1.8e308)", line=lines[i], column=names[j])
    raw = {names[j]: cells[j] for j in range(len(names))}
    return names, values, raw, np.asarray(lines, dtype=np.int64)


def _check_header(cpath: Path, names: list[str], doc: dict) -> None:
    header_fix = "the first line must be the header, e.g. time_s,gimbal_angle_rad,flywheel_speed_rpm"
    if not names:
        raise LogError(cpath, "the first line is empty", f"remove the empty line(s) at the top: {header_fix}", line=1)
    if len(names) == 1 and any(d in names[0] for d in (";", "\t", "|")):
        raise LogError(cpath, f"the header {names[0]!r} is not comma-separated", "use ',' as the delimiter", line=1)
    if names and all(_NUMBER.fullmatch(n) for n in names):
        raise LogError(cpath, "the first line looks like data, not a header row of column names",
                       f"insert a header row: {header_fix}", line=1)
    for k, n in enumerate(names):
        if not n:
            raise LogError(cpath, f"header cell {k + 1} is empty (a column without a name)",
                           "name the column or remove it (and a trailing comma, if any)", line=1)
    seen: dict[str, int] = {}
    for k, n in enumerate(names):
        if n in seen:
            raise LogError(cpath, f"duplicate column name: {n!r} is both header cell {seen[n] + 1} and {k + 1}",
                           "keep one of the two columns (each quantity once)", line=1, column=n)
        seen[n] = k
    for n in names:
        if n in _COLUMN_INFO:
            continue
        allowed = ", ".join(COLUMNS)
        hint = _unit_hint(n)
        near = _nearest(n, COLUMNS)
        problem = f"unknown column {n!r}. Allowed columns: {allowed}"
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

    ci = doc.get("constant_inputs") or {}
    jpath_hint = "the sidecar's constant_inputs"
    if "time_s" not in names:
        raise LogError(cpath, "required column time_s is missing", f"add the column time_s ({header_fix})", line=1)
    has_rad, has_counts = "gimbal_angle_rad" in names, "gimbal_angle_counts" in names
    if has_rad and has_counts:
        raise LogError(cpath, "both gimbal_angle_rad and gimbal_angle_counts are given; the format takes "
                       "exactly one",
                       "keep one of them (the raw counts, if you have them)", line=1, column="gimbal_angle_counts")
    if not (has_rad or has_counts):
        raise LogError(cpath, "required gimbal angle column is missing (gimbal_angle_rad or gimbal_angle_counts)",
                       "add the encoder angle as gimbal_angle_rad (rad) or gimbal_angle_counts (integer counts)",
                       line=1)
    for name in CONSTANT_INPUTS:
        if name in names and name in ci:
            raise LogError(cpath, f"{name} is given twice: as a column and in {jpath_hint}",
                           f"remove either the column or constant_inputs.{name}", line=1, column=name)
        if name not in names and name not in ci:
            raise LogError(cpath, f"required input {name} ({_COLUMN_INFO[name]}) is neither a column nor in "
                           f"{jpath_hint}",
                           f"add a column {name}, or, if it was constant, "
                           f'"constant_inputs": {{"{name}": <value>}} to the sidecar', line=1)
    if has_counts and doc.get("encoder_counts_per_rev") is None:
        raise LogError(cpath, "the angle is logged in counts (gimbal_angle_counts) but the sidecar has no "
                       "encoder_counts_per_rev",
                       'add "encoder_counts_per_rev": <counts per revolution> to the sidecar',
                       line=1, column="gimbal_angle_counts")


# --------------------------------------------------------------------------------------------------
# Physical checks
# --------------------------------------------------------------------------------------------------


def _check_time(cpath: Path, t: np.ndarray, lines: np.ndarray, sp: float, jpath: Path) -> None:
    if t.size < 2:
        return
    dt = np.diff(t)
    k = _first(dt <= 0)
    if k is not None:
        a, b = int(lines[k]), int(lines[k + 1])
        if dt[k] == 0:
            raise LogError(cpath, f"duplicate time stamp: t = {float(t[k + 1])!r} s here and on line {a}",
                           "remove the repeated sample (each time stamp once; a logger that writes a sample "
                           "twice?)", line=b, column="time_s")
        raise LogError(cpath, f"time is not strictly increasing: t = {float(t[k + 1])!r} s here after "
                       f"t = {float(t[k])!r} s on line {a}",
                       "sort the rows by time, or split the log where the clock was reset", line=b, column="time_s")
    med = float(np.median(dt))
    k = _first((dt > GAP_FACTOR * med) | (dt < SHORT_STEP_FACTOR * med))  # the first non-uniform step
    if k is not None and dt[k] > GAP_FACTOR * med:
        missing = round(dt[k] / med - 1)
        raise LogError(cpath, f"gap in the time stamps: {_fmt(dt[k])} s between line {int(lines[k])} and this "
                       f"line, {dt[k] / med:.3g} times the median sample period {_fmt(med)} s "
                       f"(about {missing} missing sample{'s' if missing != 1 else ''})",
                       "the format needs a uniform sample period: split the log at the gap into two logs, "
                       "or re-record", line=int(lines[k + 1]), column="time_s")
    if k is not None:
        raise LogError(cpath, f"irregular sampling: a step of {_fmt(dt[k])} s from line {int(lines[k])}, less than "
                       f"half the median sample period {_fmt(med)} s", "the format needs a uniform sample period: "
                       "resample the log onto a uniform time grid or remove the extra sample",
                       line=int(lines[k + 1]), column="time_s")
    ratio = med / sp
    if abs(ratio - 1) > PERIOD_RTOL:
        hint = ""
        fix = ("make time_s seconds and sample_period_s the true sample period in seconds; if the logger's "
               "period really drifted, resample onto a uniform grid")
        for factor, what in ((1e3, "ms"), (1e6, "us")):
            if abs(ratio / factor - 1) < 0.05:
                hint = f" The ratio is ~{factor:g}: a unit mistake? Is time_s in {what} but labelled s?"
                fix = f"convert time_s to seconds (divide {what} by {factor:g})"
            elif abs(ratio * factor - 1) < 0.05:
                hint = (f" The ratio is ~1/{factor:g}: a unit mistake? Is sample_period_s given in {what} "
                        "instead of s?")
                fix = f"give sample_period_s in seconds (divide {what} by {factor:g}): {med:.6g}"
        raise LogError(cpath, f"the median sample period of time_s is {_fmt(med)} s but the sidecar {jpath.name} "
                       f"says sample_period_s = {sp!r} s (ratio {ratio:.6g}, more than {PERIOD_RTOL:.0%} "
                       f"off).{hint}",
                       fix, column="time_s")


def _check_range(values: np.ndarray, lines: np.ndarray, bad: np.ndarray, cpath: Path, jpath: Path,
                 name: str, is_column: bool, problem, fix: str) -> None:
    """Raise for the first bad sample of an input; ``problem(value)`` builds the sentence."""
    k = _first(bad)
    if k is None:
        return
    v = float(values[k])
    if is_column:
        raise LogError(cpath, problem(v), fix, line=int(lines[k]), column=name)
    raise LogError(jpath, f"constant_inputs.{name}: {problem(v)}", fix)


def _check_units(cpath, jpath, names, lines, t, theta, counts_used, cpr, arrays, is_col, max_rate):
    angle_col = "gimbal_angle_counts" if counts_used else "gimbal_angle_rad"
    if t.size >= 2:
        dt = np.diff(t)
        dth = np.diff(theta)
        rate = np.abs(dth) / dt
        k = _first(rate > max_rate)
        if k is not None:
            jump = float(dth[k])
            turns = jump / (2 * math.pi)
            if abs(turns) >= 0.9 and abs(turns - round(turns)) < 0.1:
                why = (f"the angle jumps by {jump:.6g} rad (about {round(turns)} turn) in one step: "
                       "a wrap of a single-turn encoder?")
                fix = ("log the continuous (unwrapped, multi-turn) angle, e.g. numpy.unwrap(theta), "
                       "or unwrap the counts")
            elif counts_used:
                why = (f"the angle moves {jump:.6g} rad in one step of {dt[k]:.6g} s = {rate[k]:.6g} rad/s "
                       f"({math.degrees(rate[k]):.6g} deg/s), more than max_rate_rad_s = {max_rate:g}: "
                       f"is encoder_counts_per_rev = {cpr} right?")
                fix = ("correct encoder_counts_per_rev in the sidecar (counts per full revolution, after any "
                       "quadrature multiplication), or pass max_rate_rad_s=... if the gimbal really moved "
                       "that fast")
            else:
                why = (f"the angle moves {jump:.6g} rad in one step of {dt[k]:.6g} s = {rate[k]:.6g} rad/s "
                       f"({math.degrees(rate[k]):.6g} deg/s), more than max_rate_rad_s = {max_rate:g} rad/s: "
                       "is the angle in degrees or counts but labelled rad?")
                fix = ("convert degrees with numpy.deg2rad, or write raw counts as gimbal_angle_counts with "
                       "encoder_counts_per_rev in the sidecar; pass max_rate_rad_s=... only if the gimbal "
                       "really moved that fast")
            raise LogError(cpath, why, fix, line=int(lines[k + 1]), column=angle_col)

    w = arrays["flywheel_speed_rpm"]
    col = is_col["flywheel_speed_rpm"]
    _check_range(w, lines, w < 0, cpath, jpath, "flywheel_speed_rpm", col,
                 lambda v: f"negative flywheel speed {v:.6g} rpm: the format wants the speed magnitude in rpm "
                           "(0..30000)",
                 "log the speed magnitude in rpm (abs of a signed hall reading); a reversed spin direction "
                 "belongs in the notes")
    _check_range(w, lines, w > FLYWHEEL_MAX_RPM, cpath, jpath, "flywheel_speed_rpm", col,
                 lambda v: f"flywheel speed {v:.6g} rpm is above {FLYWHEEL_MAX_RPM:g} rpm: not a plausible speed "
                           "in rpm",
                 "check the unit (hall pulses per second? rpm x 10?) and convert to rpm")
    _warn_rad_s(cpath if col else jpath, w)

    f = arrays["drive_frequency_Hz"]
    v_drive = arrays["drive_voltage_V"]
    col = is_col["drive_frequency_Hz"]
    _check_range(f, lines, f < 0, cpath, jpath, "drive_frequency_Hz", col,
                 lambda v: f"negative drive frequency {v:.6g} Hz",
                 "log the drive frequency in Hz as a positive number (tens of kHz for this USM)")
    off = (f == 0) & (v_drive == 0)
    _check_range(f, lines, (f < DRIVE_FREQUENCY_MIN_HZ) & ~off, cpath, jpath, "drive_frequency_Hz", col,
                 lambda v: f"drive frequency {v:.6g} Hz is below {DRIVE_FREQUENCY_MIN_HZ:g} Hz; an ultrasonic "
                           "motor is driven at tens of kHz: is it in kHz but labelled Hz?",
                 "multiply kHz by 1000 (45 kHz is 45000 Hz); 0 Hz is accepted only with drive_voltage_V = 0 "
                 "(drive off)")
    _check_range(f, lines, f > DRIVE_FREQUENCY_MAX_HZ, cpath, jpath, "drive_frequency_Hz", col,
                 lambda v: f"drive frequency {v:.6g} Hz is above {DRIVE_FREQUENCY_MAX_HZ:g} Hz: not a plausible "
                           "ultrasonic-motor drive frequency",
                 "check the unit and write the drive frequency in Hz")

    col = is_col["drive_voltage_V"]
    _check_range(v_drive, lines, v_drive < 0, cpath, jpath, "drive_voltage_V", col,
                 lambda v: f"negative drive voltage {v:.6g} V: the format wants the voltage amplitude (>= 0)",
                 "log the drive voltage amplitude in V; the direction of motion is set by drive_phase_rad")
    _check_range(v_drive, lines, v_drive > DRIVE_VOLTAGE_MAX_V, cpath, jpath, "drive_voltage_V", col,
                 lambda v: f"drive voltage {v:.6g} V is above {DRIVE_VOLTAGE_MAX_V:g} V: is it in mV but "
                           "labelled V?",
                 "divide mV by 1000")

    ph = arrays["drive_phase_rad"]
    col = is_col["drive_phase_rad"]
    lim = math.pi * (1 + 1e-12)
    _check_range(ph, lines, np.abs(ph) > lim, cpath, jpath, "drive_phase_rad", col,
                 lambda v: f"drive phase {v:.6g} rad is outside [-pi, pi]" +
                           (": is it in degrees but labelled rad?" if abs(v) > 2 * math.pi else ""),
                 "convert degrees with numpy.deg2rad; wrap a phase in rad into [-pi, pi] with "
                 "numpy.angle(numpy.exp(1j * phase))")

    for name in ("gimbal_rate_rad_s", "reference_rate_rad_s"):
        if name in arrays:
            r = arrays[name]
            _check_range(r, lines, np.abs(r) > max_rate, cpath, jpath, name, True,
                         lambda v: f"rate {v:.6g} rad/s exceeds max_rate_rad_s = {max_rate:g} rad/s: is it in "
                                   "deg/s but labelled rad/s?",
                         "convert deg/s with numpy.deg2rad (or rpm with * 2*pi/60); pass max_rate_rad_s=... "
                         "only if the gimbal really moved that fast")


def _warn_rad_s(path: Path, w: np.ndarray) -> None:
    """Warn when a flywheel speed in "rpm" is exactly a round rpm set point converted to rad/s."""
    m = float(np.median(w))
    if not (0 < m and float(np.max(w)) <= FLYWHEEL_MAX_RPM * 2 * math.pi / 60):
        return
    as_rpm = m * 60 / (2 * math.pi)
    target = round(as_rpm / 100) * 100
    if target > 0 and abs(as_rpm - target) <= 1e-3 * target and abs(m - 10 * round(m / 10)) > 0.5:
        warnings.warn(f"{path}: flywheel_speed_rpm has a median of {m:.6g}, which is {target} rpm in rad/s; "
                      "is the speed in rad/s but labelled rpm? (multiply rad/s by 60/(2*pi))",
                      LogWarning, stacklevel=5)


# --------------------------------------------------------------------------------------------------
# Parse (shared by load_log and write_log's validation)
# --------------------------------------------------------------------------------------------------


def _readonly(a: np.ndarray | None) -> np.ndarray | None:
    if a is not None:
        a.setflags(write=False)
    return a


def _parse(cpath: Path, cdata: bytes, jpath: Path, jdata: bytes, *, min_samples: int,
           max_rate_rad_s: float) -> GimbalLog:
    doc = _parse_sidecar(jpath, jdata)
    names, values, raw, lines = _read_table(cpath, cdata, doc)
    n = lines.size
    sp = float(doc["sample_period_s"])
    cpr = doc.get("encoder_counts_per_rev")
    ci = doc.get("constant_inputs") or {}

    t = values["time_s"]
    counts = None
    if "gimbal_angle_counts" in values:
        c = values["gimbal_angle_counts"]
        k = _first(c != np.round(c))
        if k is not None:
            raise LogError(cpath, f"encoder counts must be integers; the cell reads "
                           f"{raw['gimbal_angle_counts'][k].strip()!r}",
                           "write whole counts, or, if the angle is already converted, name the column "
                           "gimbal_angle_rad (in rad)", line=int(lines[k]), column="gimbal_angle_counts")
        k = _first(np.abs(c) > 2.0**53)
        if k is not None:
            raise LogError(cpath, "encoder count beyond 2**53 cannot be represented exactly",
                           "subtract the initial count (log counts relative to the start)",
                           line=int(lines[k]), column="gimbal_angle_counts")
        counts = c.astype(np.int64)
        theta = counts * (2 * math.pi / cpr)
    else:
        theta = values["gimbal_angle_rad"]

    arrays: dict[str, np.ndarray] = {}
    is_col: dict[str, bool] = {}
    for name in CONSTANT_INPUTS:
        if name in values:
            arrays[name], is_col[name] = values[name], True
        else:
            arrays[name], is_col[name] = np.full(n, float(ci[name])), False
    for name in ("gimbal_rate_rad_s", "reference_rate_rad_s"):
        if name in values:
            arrays[name] = values[name]

    _check_time(cpath, t, lines, sp, jpath)
    _check_units(cpath, jpath, names, lines, t, theta, counts is not None, cpr, arrays, is_col,
                 float(max_rate_rad_s))
    if n < min_samples:
        raise LogError(cpath, f"the log has only {n} samples ({t[-1] - t[0]:.6g} s); fitting needs at least "
                       f"min_samples = {min_samples}", "record a longer log, or pass a smaller min_samples= "
                       "if you know the fit can cope")

    label = doc.get("label") or cpath.stem
    return GimbalLog(
        path=cpath,
        label=label,
        experiment=doc.get("experiment"),
        t=_readonly(t),
        theta=_readonly(theta),
        flywheel_speed_rpm=_readonly(arrays["flywheel_speed_rpm"]),
        drive_frequency_Hz=_readonly(arrays["drive_frequency_Hz"]),
        drive_voltage_V=_readonly(arrays["drive_voltage_V"]),
        drive_phase_rad=_readonly(arrays["drive_phase_rad"]),
        gimbal_rate=_readonly(arrays.get("gimbal_rate_rad_s")),
        reference_rate=_readonly(arrays.get("reference_rate_rad_s")),
        sample_period_s=sp,
        encoder_counts_per_rev=cpr,
        encoder_resolution_rad=(2 * math.pi / cpr) if cpr else None,
        metadata=doc,
        sha256=hashlib.sha256(cdata).hexdigest(),
        sidecar_sha256=hashlib.sha256(jdata).hexdigest(),
        theta_counts=_readonly(counts),
        columns=tuple(names),
        sidecar_path=jpath,
    )


def _read_bytes(path: Path, what: str, fix: str) -> bytes:
    if path.is_dir():
        raise LogError(path, f"{what} is a folder, not a file",
                       "pass the log's .csv file (or use load_logs(folder))")
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except FileNotFoundError:
        raise LogError(path, f"{what} not found", fix) from None
    except OSError as e:
        raise LogError(path, f"cannot read {what}: {e.strerror or e}",
                       "check the path and the file's permissions") from None


# --------------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------------


def load_log(path, *, min_samples: int = 200, max_rate_rad_s: float = 100.0) -> GimbalLog:
    """Load and validate one log.  ``path``: the ``.csv``, the ``.json`` sidecar or the stem.

    Both files are read once (never written); the first problem found raises :class:`LogError`.
    ``min_samples``: fewest samples accepted; ``max_rate_rad_s``: largest plausible gimbal rate,
    used to catch angles in degrees or counts labelled rad.
    """
    if Path(os.fspath(path)).is_dir():
        raise LogError(path, "this is a folder, not a log",
                       "pass a log's NAME.csv (or NAME.json, or the stem NAME), or load every log in the "
                       "folder with load_logs(folder)")
    cpath, jpath = _resolve(path)
    cdata = _read_bytes(cpath, "log file", "check the path; a log is NAME.csv plus its sidecar NAME.json")
    jdata = _read_bytes(jpath, "sidecar file",
                        f"create the sidecar {jpath.name} next to {cpath.name}, at least {_SIDECAR_TEMPLATE}")
    return _parse(cpath, cdata, jpath, jdata, min_samples=min_samples, max_rate_rad_s=max_rate_rad_s)


def load_logs(paths, **kwargs) -> list:
    """Load several logs (keyword arguments as for :func:`load_log`).

    ``paths``: an iterable of paths, a single path, or a folder (then every ``*.csv`` in it, sorted).
    A log whose sidecar declares "axis-log/1" is loaded with ``load_axis_log`` (an ``AxisLog``).
    """
    if isinstance(paths, (str, os.PathLike)):
        p = Path(os.fspath(paths))
        if p.is_dir():
            found = sorted(p.glob("*.csv"))
            if not found:
                raise LogError(p, "the folder holds no .csv logs",
                               "pass the folder that holds NAME.csv + NAME.json")
            paths = found
        else:
            paths = [p]
    from ._axislog import is_axis_log, load_axis_log

    return [load_axis_log(p) if is_axis_log(p) else load_log(p, **kwargs) for p in paths]


_DRIVE_ALIASES = {
    "frequency_Hz": "drive_frequency_Hz",
    "voltage_V": "drive_voltage_V",
    "phase_rad": "drive_phase_rad",
}


def _json_default(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "__array__"):
        return np.asarray(o).tolist()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _as_number(name: str, v) -> float | int:
    a = np.asarray(v)
    if a.ndim != 0 or not np.issubdtype(a.dtype, np.number):
        raise TypeError(f"{name} must be a number, got {v!r}")
    return int(a) if np.issubdtype(a.dtype, np.integer) else float(a)


def write_log(
    path,
    log: GimbalLog | None = None,
    /,
    *,
    t=None,
    theta=None,
    theta_counts=None,
    flywheel_speed_rpm=None,
    drive: Mapping[str, Any] | None = None,
    constant_inputs: Mapping[str, float] | None = None,
    gimbal_rate=None,
    reference_rate=None,
    sample_period_s: float | None = None,
    encoder_counts_per_rev: int | None = None,
    label: str | None = None,
    experiment: str | None = None,
    notes: str | None = None,
    synthetic: bool | None = None,
    true_params: Mapping[str, Any] | None = None,
    speed_loop: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    max_rate_rad_s: float = 100.0,
) -> GimbalLog:
    """Write ``NAME.csv`` + ``NAME.json`` (``path``: the .csv, the .json or the stem); returns the log.

    Either pass a loaded :class:`GimbalLog` (its columns and sidecar are reproduced; metadata keywords
    override sidecar entries), or the arrays: ``t`` (s), exactly one of ``theta`` (rad) or
    ``theta_counts`` (integers; needs ``encoder_counts_per_rev``), ``flywheel_speed_rpm`` (array ->
    column, number -> constant input), ``drive`` (dict of ``drive_frequency_Hz``/``drive_voltage_V``/
    ``drive_phase_rad``, short names ``frequency_Hz``... accepted; arrays -> columns, numbers ->
    constant inputs), ``constant_inputs`` (numbers), ``gimbal_rate``/``reference_rate`` (rad/s).
    ``sample_period_s`` defaults to the median step of ``t``.  ``extra``: further sidecar keys
    (``x_``-prefixed).  Keywords left as None are omitted from the sidecar.

    Floats are written with ``repr`` (shortest exact round trip), counts as integers.  The content is
    validated with the loader's checks (all but ``min_samples``) before anything is written; an
    existing file is never replaced unless ``overwrite=True`` (else ``FileExistsError``).  Both files
    are written atomically (``sgcmg_jax.atomic_write_text``).
    """
    cpath, jpath = _resolve(path)
    columns: dict[str, np.ndarray] = {}
    meta_over = dict(label=label, experiment=experiment, notes=notes, synthetic=synthetic,
                     true_params=true_params, speed_loop=speed_loop,
                     sample_period_s=sample_period_s, encoder_counts_per_rev=encoder_counts_per_rev)
    if log is not None:
        if not isinstance(log, GimbalLog):
            raise TypeError(f"the second positional argument must be a GimbalLog, got {type(log).__name__}")
        data_args = dict(t=t, theta=theta, theta_counts=theta_counts, flywheel_speed_rpm=flywheel_speed_rpm,
                         drive=drive, constant_inputs=constant_inputs, gimbal_rate=gimbal_rate,
                         reference_rate=reference_rate)
        given = [k for k, v in data_args.items() if v is not None]
        if given:
            raise TypeError(f"write_log got a GimbalLog and data arguments ({', '.join(given)}); "
                            "pass one or the other")
        source = {
            "time_s": log.t, "gimbal_angle_rad": log.theta, "gimbal_angle_counts": log.theta_counts,
            "flywheel_speed_rpm": log.flywheel_speed_rpm, "drive_frequency_Hz": log.drive_frequency_Hz,
            "drive_voltage_V": log.drive_voltage_V, "drive_phase_rad": log.drive_phase_rad,
            "gimbal_rate_rad_s": log.gimbal_rate, "reference_rate_rad_s": log.reference_rate,
        }
        names = log.columns or tuple(n for n in COLUMNS if n not in (log.metadata.get("constant_inputs") or {})
                                     and source[n] is not None
                                     and not (n == "gimbal_angle_rad" and log.theta_counts is not None))
        for name in names:
            columns[name] = np.asarray(source[name])
        sidecar = dict(log.metadata)
        for k, v in meta_over.items():
            if v is not None:
                sidecar[k] = v
        sidecar["format"] = LOG_FORMAT
        if extra:
            sidecar.update(extra)
    else:
        if t is None:
            raise TypeError("write_log needs t (the time stamps in s) or a GimbalLog")
        t = np.asarray(t, dtype=np.float64)
        if t.ndim != 1:
            raise ValueError(f"t must be one-dimensional, got shape {t.shape}")
        n = t.size

        def col(name, a, dtype=np.float64):
            a = np.asarray(a)
            if a.shape != (n,):
                raise ValueError(f"{name} must have the shape of t ({n},), got {a.shape}")
            return a.astype(dtype) if dtype is not None else a

        columns["time_s"] = t
        if (theta is None) == (theta_counts is None):
            raise TypeError("write_log needs exactly one of theta (rad) or theta_counts (integer counts)")
        if theta is not None:
            columns["gimbal_angle_rad"] = col("theta", theta)
        else:
            if encoder_counts_per_rev is None:
                raise TypeError("theta_counts needs encoder_counts_per_rev")
            c = col("theta_counts", theta_counts, dtype=None)
            if not np.issubdtype(c.dtype, np.integer):
                cf = c.astype(np.float64)
                if not np.all(np.isfinite(cf)) or np.any(cf != np.round(cf)):
                    raise ValueError("theta_counts must hold integers")
                c = cf
            columns["gimbal_angle_counts"] = c.astype(np.int64)

        consts: dict[str, float | int] = {}
        for k, v in (constant_inputs or {}).items():
            consts[k] = _as_number(f"constant_inputs[{k!r}]", v)

        def put(name, v):
            if np.ndim(v) == 0:
                if name in consts:
                    raise ValueError(f"{name} is given twice (argument and constant_inputs)")
                consts[name] = _as_number(name, v)
            else:
                columns[name] = col(name, v)

        if flywheel_speed_rpm is not None:
            put("flywheel_speed_rpm", flywheel_speed_rpm)
        for k, v in (drive or {}).items():
            name = _DRIVE_ALIASES.get(k, k)
            if name not in _DRIVE:
                raise ValueError(f"unknown drive input {k!r}; allowed: {', '.join(_DRIVE)} "
                                 f"(or {', '.join(_DRIVE_ALIASES)})")
            if v is not None:
                put(name, v)
        if gimbal_rate is not None:
            columns["gimbal_rate_rad_s"] = col("gimbal_rate", gimbal_rate)
        if reference_rate is not None:
            columns["reference_rate_rad_s"] = col("reference_rate", reference_rate)
        columns = {k: columns[k] for k in COLUMNS if k in columns}

        if sample_period_s is None:
            if n < 2:
                raise TypeError("sample_period_s is needed when t has fewer than two samples")
            meta_over["sample_period_s"] = float(np.median(np.diff(t)))
        sidecar = {"format": LOG_FORMAT}
        for k in ("label", "experiment", "notes", "sample_period_s", "encoder_counts_per_rev"):
            if meta_over[k] is not None:
                sidecar[k] = meta_over[k]
        if consts:
            sidecar["constant_inputs"] = consts
        for k in ("synthetic", "true_params", "speed_loop"):
            if meta_over[k] is not None:
                sidecar[k] = meta_over[k]
        if extra:
            sidecar.update(extra)

    for k in ("sample_period_s",):
        if k in sidecar and sidecar[k] is not None:
            sidecar[k] = _as_number(k, sidecar[k])
    if sidecar.get("encoder_counts_per_rev") is not None:
        sidecar["encoder_counts_per_rev"] = int(sidecar["encoder_counts_per_rev"])

    # Text.
    cells = []
    for name, a in columns.items():
        if name == "gimbal_angle_counts":
            cells.append([str(int(x)) for x in np.asarray(a, dtype=np.int64).tolist()])
        else:
            cells.append([repr(float(x)) for x in np.asarray(a, dtype=np.float64).tolist()])
    body = "".join(",".join(r) + "\n" for r in zip(*cells))
    csv_text = ",".join(columns) + "\n" + body
    try:
        json_text = json.dumps(sidecar, indent=2, allow_nan=False, default=_json_default) + "\n"
    except (TypeError, ValueError) as e:
        raise ValueError(f"the sidecar for {cpath} cannot be written as JSON: {e}") from None

    if not overwrite:
        for p in (cpath, jpath):
            if os.path.lexists(p):
                raise FileExistsError(f"{p} already exists; write_log does not overwrite logs. Fix: choose another "
                                      "name, delete the old files, or pass overwrite=True")
    cbytes, jbytes = csv_text.encode("utf-8"), json_text.encode("utf-8")
    try:
        result = _parse(cpath, cbytes, jpath, jbytes, min_samples=0, max_rate_rad_s=max_rate_rad_s)
    except LogError as e:
        raise LogError(e.path, e.problem,
                       e.fix + " (write_log checks the data before writing; nothing was written)",
                       line=e.line, column=e.column) from None

    from sgcmg_jax import atomic_write_text  # lazy: reading logs needs only NumPy

    atomic_write_text(cpath, csv_text)
    atomic_write_text(jpath, json_text)
    return result
