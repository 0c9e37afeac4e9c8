"""Import a data-acquisition (DAQ) CSV export as an "sgcmg-log/1" gimbal log, with a report of what was assumed.

A DAQ writes whatever its user configured: its own column names, time in ms, the encoder as raw
(possibly wrapping) counter values or in degrees, a tachometer in rpm or Hz, a few lines of junk
before the header.  :func:`csv_to_log` reads such a file through a :class:`CsvMapping` (which
column holds which quantity, in which unit; inputs that were constant given as numbers with a
unit), checks it, converts it to the format's units and writes ``STEM.csv`` + ``STEM.json`` with
``write_log`` (atomic, never replacing a file unless ``overwrite=True``), plus ``STEM.import.json``,
the report of every assumption (units and factors, offsets, unwrapped counter wraps, skipped lines,
the sample period, its jitter).

What is handled and what is refused (docs/fit_your_logs.md, "From your DAQ's CSV"):

* handled, and reported: lines before the header (found as the first line holding every mapped
  column name), a units row after it, comment, blank and repeated-header lines, a footer; the
  delimiter (detected); a time offset (the log starts at 0); sample-period jitter within the
  format's limits (steps of 0.5 to 1.5 periods: the fitter simulates at the logged times, so the
  stamps are kept as they are); counter wraps with ``counter_bits`` or ``wrap_turn``; gaps with
  ``split_gaps`` (each gap-free stretch becomes its own log);
* refused with the line, the column and the fix: a missing or ambiguous column; a cell that is
  not a number, empty or NaN; time that repeats or runs backwards; a step under half a period;
  a gap (dropped samples) without ``split_gaps``; a jump that looks like a counter wrap without
  ``counter_bits``/``wrap_turn``; a unit that cannot be right (a flywheel speed that lands in the
  paper's 3000-6000 rpm only in another unit; a sample period beyond 1 us..0.1 s), unless
  ``trust_units``; and everything ``write_log``'s checks refuse, named by the source line and column.

Every problem raises ``LogError`` (``PATH[, line N][, column NAME]: problem`` then ``Fix: ...``).
NumPy and the standard library only; writing imports ``sgcmg_jax.atomic_write_text`` lazily.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ._gimbal_rules import GAP_FACTOR, PERIOD_RTOL, SHORT_STEP_FACTOR, SIDECAR_KEYS
from ._gimballog import GimbalLog, write_log
from ._logio import (
    _INF_TEXT,
    _NAN_TEXT,
    NUMBER,
    LogError,
    fmt,
    nearest,
    read_bytes,
    refuse_overwrite,
    resolve,
    sha256_hex,
)

__all__ = ["CsvMapping", "CsvImport", "csv_to_log", "load_csv_mapping"]

_PI = math.pi

# --------------------------------------------------------------------------------------------------
# Units: spelling -> (unit as printed, multiplier, divisor) to the format's unit.  A sub-multiple is a
# divisor so that an exact decimal stays exact (3 ms / 1000 is the float nearest 0.003, as is the
# text "0.003"; 3 * 1e-3 is not).
# --------------------------------------------------------------------------------------------------

_Unit = tuple[str, float, float]
_TIME: dict[str, _Unit] = {
    "s": ("s", 1.0, 1.0),
    "ms": ("ms", 1.0, 1e3),
    "us": ("us", 1.0, 1e6),
    "ns": ("ns", 1.0, 1e9),
    "min": ("min", 60.0, 1.0),
}
_ANGLE: dict[str, _Unit] = {
    "rad": ("rad", 1.0, 1.0),
    "mrad": ("mrad", 1.0, 1e3),
    "deg": ("deg", _PI / 180, 1.0),
    "rev": ("rev", 2 * _PI, 1.0),
    "counts": ("counts", math.nan, 1.0),  # needs counts_per_rev; written as gimbal_angle_counts
}
_SPEED: dict[str, _Unit] = {  # flywheel speed -> rpm
    "rpm": ("rpm", 1.0, 1.0),
    "krpm": ("krpm", 1e3, 1.0),
    "hz": ("Hz (rev/s)", 60.0, 1.0),
    "rad/s": ("rad/s", 60.0, 2 * _PI),
}
_FREQUENCY: dict[str, _Unit] = {"hz": ("Hz", 1.0, 1.0), "khz": ("kHz", 1e3, 1.0), "mhz": ("MHz", 1e6, 1.0)}
_VOLTAGE: dict[str, _Unit] = {"v": ("V", 1.0, 1.0), "mv": ("mV", 1.0, 1e3), "kv": ("kV", 1e3, 1.0)}
_PHASE: dict[str, _Unit] = {"rad": ("rad", 1.0, 1.0), "deg": ("deg", _PI / 180, 1.0)}
_RATE: dict[str, _Unit] = {  # gimbal rates -> rad/s
    "rad/s": ("rad/s", 1.0, 1.0),
    "mrad/s": ("mrad/s", 1.0, 1e3),
    "deg/s": ("deg/s", _PI / 180, 1.0),
    "rpm": ("rpm", 2 * _PI, 60.0),
}
_ALIASES = {
    "sec": "s",
    "second": "s",
    "seconds": "s",
    "msec": "ms",
    "µs": "us",
    "μs": "us",
    "usec": "us",
    "degree": "deg",
    "degrees": "deg",
    "°": "deg",
    "radian": "rad",
    "radians": "rad",
    "turn": "rev",
    "turns": "rev",
    "count": "counts",
    "cnt": "counts",
    "ticks": "counts",
    "rps": "hz",
    "rev/s": "hz",
    "1/s": "hz",
    "rad/sec": "rad/s",
    "dps": "deg/s",
    "°/s": "deg/s",
    "deg/sec": "deg/s",
    "vpp": "v",
    "volt": "v",
    "volts": "v",
}

# signal -> (the format's column, its unit table, the unit the format wants, what it is)
_SIGNALS: dict[str, tuple[str, dict[str, _Unit], str, str]] = {
    "time": ("time_s", _TIME, "s", "time"),
    "angle": ("gimbal_angle_rad", _ANGLE, "rad", "gimbal (encoder) angle"),
    "speed": ("flywheel_speed_rpm", _SPEED, "rpm", "flywheel speed"),
    "frequency": ("drive_frequency_Hz", _FREQUENCY, "Hz", "USM drive frequency"),
    "voltage": ("drive_voltage_V", _VOLTAGE, "V", "USM drive voltage amplitude"),
    "phase": ("drive_phase_rad", _PHASE, "rad", "USM drive phase difference"),
    "gimbal_rate": ("gimbal_rate_rad_s", _RATE, "rad/s", "logged gimbal rate"),
    "reference_rate": ("reference_rate_rad_s", _RATE, "rad/s", "speed-loop reference rate"),
}
_INPUTS = ("speed", "frequency", "voltage", "phase")  # a column or a constant
_COLUMN_ONLY = ("time", "angle", "gimbal_rate", "reference_rate")
_EXAMPLE = {
    "time": "'Time [ms]:ms'",
    "angle": "Encoder:counts",
    "speed": "Tacho:rpm",
    "frequency": "F_drive:kHz",
    "voltage": "U_drive:V",
    "phase": "Phase:deg",
    "gimbal_rate": "Rate:deg/s",
    "reference_rate": "Ref:deg/s",
}
_CONST_EXAMPLE = {"speed": "4500rpm", "frequency": "45kHz", "voltage": "400V", "phase": "90deg"}

# The mapping's keys besides the signals.
_OPTIONS = (
    "counts_per_rev",
    "counter_bits",
    "wrap_turn",
    "zero_angle",
    "delimiter",
    "decimal",
    "skip_rows",
    "sample_period",
    "split_gaps",
    "trust_units",
    "sidecar",
)
# Sidecar keys the import sets itself (from counts_per_rev, the constants and the time column).
_SIDECAR_OWN = ("format", "sample_period_s", "encoder_counts_per_rev", "constant_inputs")

# The paper's flywheel operating points span 3000-6000 rpm; a median speed more than a factor 2
# outside them that lands inside them in another unit is a unit mistake, not an experiment.
PAPER_RPM = (3000.0, 6000.0)
SAMPLE_PERIOD_RANGE_S = (1e-6, 0.1)  # 1 MHz .. 10 Hz: outside, the time unit is wrong
HEADER_SEARCH_LINES = 200  # how far the header is looked for
COUNTER_BITS = (8, 10, 12, 14, 16, 20, 24, 31, 32)  # counter widths a wrap is recognised for
_DELIMITERS = {",": ",", ";": ";", "tab": "\t", "\\t": "\t", "\t": "\t", "|": "|", "pipe": "|", "space": " ", " ": " "}
_COMMENT = ("#", "%", "//", "!")


def _norm_unit(u: str) -> str:
    s = u.strip().lower().replace(" ", "").replace("_per_", "/").replace("_", "/")
    return _ALIASES.get(s, s)


def _unit(table: dict[str, _Unit], u: str) -> _Unit | None:
    return table.get(_norm_unit(u))


def _units_of(table: dict[str, _Unit]) -> str:
    return ", ".join(v[0] for v in table.values())


@dataclasses.dataclass(frozen=True)
class _Column:
    column: str
    unit: str  # as printed
    mul: float
    div: float

    def convert(self, x):
        if self.mul != 1.0:
            x = x * self.mul
        if self.div != 1.0:
            x = x / self.div
        return x

    def how(self) -> str:
        if self.mul == 1.0 and self.div == 1.0:
            return "as is"
        parts = []
        if self.mul != 1.0:
            parts.append({_PI / 180: "pi/180", 2 * _PI: "2 pi"}.get(self.mul, f"{self.mul:g}"))
        if self.div != 1.0:
            parts.append("/ " + {2 * _PI: "2 pi"}.get(self.div, f"{self.div:g}"))
        return "x " + " ".join(parts) if self.mul != 1.0 else parts[0].replace("/ ", "divided by ")


@dataclasses.dataclass(frozen=True)
class _Constant:
    text: str  # as given
    value: float  # in the format's unit


_CONST = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(.*?)\s*")


# --------------------------------------------------------------------------------------------------
# The mapping
# --------------------------------------------------------------------------------------------------


class _Where:
    """Names a mapping key in messages: an option (``--speed``) when it came from the command line."""

    def __init__(self, source: str, options: Mapping[str, str]):
        self.source = source
        self.options = dict(options)

    def error(self, key: str, problem: str, fix: str) -> LogError:
        if key in self.options:
            return LogError("command line", f"{self.options[key]}: {problem}", fix)
        if self.source == "command line":
            return LogError(self.source, f"{_spec_option(key)}: {problem}", fix)
        return LogError(self.source, f"key {key!r}: {problem}", fix)


def _spec_option(key: str) -> str:
    return "--" + key.replace("_", "-")


@dataclasses.dataclass(frozen=True, eq=False)
class CsvMapping:
    """How to read a DAQ's CSV export: which column holds which quantity, in which unit.

    Built with :meth:`CsvMapping.from_dict` from a mapping document (the JSON of
    :func:`load_csv_mapping`, or the ``sgcmg import csv`` options); :func:`csv_to_log` also takes
    the document itself.  Keys of the document (docs/fit_your_logs.md, "From your DAQ's CSV"):

    * ``time``, ``angle`` (required), ``gimbal_rate``, ``reference_rate``: a column, ``"NAME:UNIT"``
      (split at the last ``:``) or ``{"column": NAME, "unit": UNIT}``;
    * ``speed``, ``frequency``, ``voltage``, ``phase`` (required): a column as above, or a constant
      ``"4500rpm"`` / ``{"value": 4500, "unit": "rpm"}`` (written to the sidecar's ``constant_inputs``);
    * units: time s, ms, us, ns, min; angle rad, mrad, deg, rev, counts (needs ``counts_per_rev``);
      speed rpm, krpm, Hz (rev/s), rad/s; frequency Hz, kHz, MHz; voltage V, mV, kV; phase rad,
      deg; rates rad/s, mrad/s, deg/s, rpm;
    * ``counts_per_rev`` (integer), ``counter_bits`` (the counter wraps modulo 2**N: unwrapped),
      ``wrap_turn`` (a single-turn angle that wraps every revolution: unwrapped), ``zero_angle``
      (subtract the first angle), ``delimiter`` ("," ";" "tab" "|" "space"; default: detected),
      ``decimal`` ("." or ","), ``skip_rows`` (lines before the header; default: detected),
      ``sample_period`` ("1ms", or a number in s; default: the median step), ``split_gaps``,
      ``trust_units`` (skip the unit plausibility refusals), ``sidecar`` (further sidecar keys:
      label, experiment, notes, synthetic, true_params, speed_loop, ``x_...``).

    Attributes:
        columns: signal -> (column name, unit as printed, multiplier, divisor) for mapped columns.
        constants: input signal -> (text as given, value in the format's unit).
        counts_per_rev: encoder counts per revolution, or None.
        counter_bits: width of a wrapping counter, or None.
        wrap_turn: unwrap a single-turn angle.
        zero_angle: subtract the first angle sample.
        delimiter: the delimiter, or None (detected).
        decimal: the decimal mark, "." or ",".
        skip_rows: lines before the header, or None (detected).
        sample_period_s: the sample period in s, or None (the median step).
        split_gaps: split the log at gaps instead of refusing it.
        trust_units: do not refuse implausible units.
        sidecar: further sidecar entries.
        source: where the mapping came from (for messages).
    """

    columns: dict[str, tuple[str, str, float, float]]
    constants: dict[str, tuple[str, float]]
    counts_per_rev: int | None = None
    counter_bits: int | None = None
    wrap_turn: bool = False
    zero_angle: bool = False
    delimiter: str | None = None
    decimal: str = "."
    skip_rows: int | None = None
    sample_period_s: float | None = None
    split_gaps: bool = False
    trust_units: bool = False
    sidecar: dict = dataclasses.field(default_factory=dict)
    source: str = "mapping"

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], *, source: str = "mapping", options: Mapping[str, str] | None = None):
        """Check a mapping document and build the mapping.

        Args:
            doc: the mapping document (keys as in the class docstring).
            source: where it came from (a mapping file's path), named in errors.
            options: key -> command-line option for keys that came from the command line (errors then
                name the option).

        Returns:
            The ``CsvMapping``.

        Raises:
            LogError: an unknown key, a missing or malformed column or constant, an unknown unit,
                counts without counts_per_rev (naming the key or option and the fix).
        """
        w = _Where(source, options or {})
        if not isinstance(doc, Mapping):
            raise LogError(source, "the mapping must be a JSON object", 'write {"time": "t:ms", ...}')
        allowed = (*_SIGNALS, *_OPTIONS)
        for k in doc:
            if k not in allowed:
                near = nearest(k, allowed)
                raise w.error(
                    k,
                    "unknown mapping key" + (f" (did you mean {near!r}?)" if near else ""),
                    f"use one of {', '.join(allowed)}",
                )
        columns: dict[str, tuple[str, str, float, float]] = {}
        constants: dict[str, tuple[str, float]] = {}
        for sig in _SIGNALS:
            v = doc.get(sig)
            if v is None:
                if sig in ("time", "angle", *_INPUTS):
                    const = f" or {_spec_option(sig)}-const {_CONST_EXAMPLE[sig]}" if sig in _INPUTS else ""
                    if sig in ("frequency", "voltage", "phase"):
                        const = " or --drive-const frequency=45kHz,voltage=400V,phase=90deg"
                    raise w.error(
                        sig,
                        f"no mapping for the {_SIGNALS[sig][3]} (required)",
                        f"name its column and unit: {_spec_option(sig)} {_EXAMPLE[sig]}{const}",
                    )
                continue
            kind, parsed = _signal(w, sig, v)
            if kind == "column":
                columns[sig] = parsed
            else:
                constants[sig] = parsed
        cpr = _int_key(w, doc, "counts_per_rev", lo=1)
        bits = _int_key(w, doc, "counter_bits", lo=2, hi=63)
        if columns["angle"][1] == "counts" and cpr is None:
            raise w.error(
                "angle",
                "the angle is in counts but counts_per_rev is not given",
                "give the encoder's counts per revolution (after quadrature): --counts-per-rev 524288",
            )
        if bits is not None and columns["angle"][1] != "counts":
            raise w.error(
                "counter_bits", "a counter width is given but the angle is not in counts", "map --angle COL:counts"
            )
        flags = {k: _bool_key(w, doc, k) for k in ("wrap_turn", "zero_angle", "split_gaps", "trust_units")}
        delim = doc.get("delimiter")
        if delim is not None:
            if not isinstance(delim, str) or delim.lower() not in _DELIMITERS:
                raise w.error("delimiter", f"{delim!r} is not a delimiter", "use one of ',', ';', 'tab', '|', 'space'")
            delim = _DELIMITERS[delim.lower()]
        dec = doc.get("decimal", ".")
        if dec not in (".", ","):
            raise w.error("decimal", f"{dec!r} is not a decimal mark", "use '.' or ','")
        if dec == "," and delim == ",":
            raise w.error("decimal", "a decimal comma with ',' as the delimiter is ambiguous", "give --delimiter ';'")
        skip = _int_key(w, doc, "skip_rows", lo=0)
        sp = doc.get("sample_period")
        if sp is not None:
            sp = _period(w, sp)
        sidecar = doc.get("sidecar") or {}
        if not isinstance(sidecar, Mapping):
            raise w.error("sidecar", "must be a JSON object", 'write "sidecar": {"label": "...", "experiment": "..."}')
        for k in sidecar:
            if k in _SIDECAR_OWN:
                raise w.error(
                    "sidecar",
                    f"{k!r} is set by the import (from the columns, counts_per_rev and the constants)",
                    "remove it; give counts_per_rev, sample_period or the constant inputs instead",
                )
            if k not in SIDECAR_KEYS and not k.startswith("x_"):
                near = nearest(k, SIDECAR_KEYS)
                raise w.error(
                    "sidecar",
                    f"unknown sidecar key {k!r}" + (f" (did you mean {near!r}?)" if near else ""),
                    f"use {', '.join(x for x in SIDECAR_KEYS if x not in _SIDECAR_OWN)} or an x_... key",
                )
        return cls(
            columns=columns,
            constants=constants,
            counts_per_rev=cpr,
            counter_bits=bits,
            delimiter=delim,
            decimal=dec,
            skip_rows=skip,
            sample_period_s=sp,
            sidecar=dict(sidecar),
            source=source,
            **flags,
        )


def _signal(w: _Where, sig: str, v) -> tuple[str, Any]:
    target, table, want, what = _SIGNALS[sig]
    fix_col = f"write NAME:UNIT, e.g. {_spec_option(sig)} {_EXAMPLE[sig]} (units: {_units_of(table)})"
    column = unit = None
    if isinstance(v, Mapping) and "column" in v:
        column, unit = v.get("column"), v.get("unit")
    elif isinstance(v, Mapping) and "value" in v:
        value, unit = v.get("value"), v.get("unit")
        if sig not in _INPUTS:
            raise w.error(sig, f"the {what} must be a column, not a constant", fix_col)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise w.error(sig, f"the constant must be a finite number, not {value!r}", f"e.g. {_CONST_EXAMPLE[sig]}")
        return "constant", _constant(w, sig, f"{value}{unit or ''}", float(value), unit)
    elif isinstance(v, str) and ":" in v:
        column, unit = v.rsplit(":", 1)
    elif isinstance(v, str):
        if sig not in _INPUTS:
            raise w.error(sig, f"{v!r} gives no unit", fix_col)
        m = _CONST.fullmatch(v)
        if not m:
            raise w.error(
                sig,
                f"{v!r} is neither a column NAME:UNIT nor a constant number with a unit",
                f"{fix_col}; or a constant, e.g. {_CONST_EXAMPLE[sig]}",
            )
        return "constant", _constant(w, sig, v, float(m.group(1)), m.group(2))
    else:
        raise w.error(sig, f"cannot read {v!r} as a column or a constant", fix_col)
    if not isinstance(column, str) or not column.strip():
        raise w.error(sig, "the column name is empty", fix_col)
    if not isinstance(unit, str) or not unit.strip():
        raise w.error(sig, f"column {column!r} has no unit", fix_col)
    u = _unit(table, unit)
    if u is None:
        raise w.error(sig, f"unknown unit {unit!r} for the {what}", f"use one of {_units_of(table)}")
    return "column", (column.strip(), *u)


def _constant(w: _Where, sig: str, text: str, value: float, unit) -> tuple[str, float]:
    target, table, want, what = _SIGNALS[sig]
    if not unit:
        raise w.error(sig, f"the constant {text!r} has no unit", f"write it with its unit, e.g. {_CONST_EXAMPLE[sig]}")
    u = _unit(table, unit)
    if u is None:
        raise w.error(sig, f"unknown unit {unit!r} for the {what}", f"use one of {_units_of(table)}")
    c = _Column("", *u)
    return text.strip(), float(c.convert(np.float64(value)))


def _int_key(w: _Where, doc, key: str, *, lo: int, hi: int | None = None) -> int | None:
    v = doc.get(key)
    if v is None:
        return None
    if isinstance(v, str) and re.fullmatch(r"\s*\d+\s*", v):
        v = int(v)
    if not isinstance(v, int) or isinstance(v, bool) or v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise w.error(key, f"must be an integer {rng}, not {v!r}", f"give a whole number {rng}")
    return v


def _bool_key(w: _Where, doc, key: str) -> bool:
    v = doc.get(key, False)
    if v is None:
        return False
    if not isinstance(v, bool):
        raise w.error(key, f"must be true or false, not {v!r}", f'write "{key}": true')
    return v


def _period(w: _Where, v) -> float:
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0:
        return float(v)
    m = _CONST.fullmatch(v) if isinstance(v, str) else None
    u = _unit(_TIME, m.group(2) or "s") if m else None
    if m is None or u is None or float(m.group(1)) <= 0:
        raise w.error(
            "sample_period", f"cannot read {v!r} as a sample period", "write it with a unit, e.g. 1ms or 0.001s"
        )
    return float(_Column("", *u).convert(np.float64(float(m.group(1)))))


def load_csv_mapping(path) -> dict:
    """Read a mapping file (strict JSON: no repeated key, no NaN) for :func:`csv_to_log`.

    Args:
        path: the ``.json`` mapping file.

    Returns:
        The mapping document (checked when a ``CsvMapping`` is built from it).

    Raises:
        LogError: the file is missing, unreadable or not a JSON object.
    """
    from ._sidecar import parse_sidecar

    p = Path(os.fspath(path))
    data = read_bytes(p, "mapping file", "check the path of the --map file")
    return parse_sidecar(p, data, '{"time": "t:ms", "angle": "enc:counts", "counts_per_rev": 524288, ...}')


# --------------------------------------------------------------------------------------------------
# Reading the export
# --------------------------------------------------------------------------------------------------


def _decode(path: Path, data: bytes) -> tuple[str, str]:
    """(text, encoding): UTF-8 (BOM dropped), UTF-16 with its BOM, else Latin-1 (reported)."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        return data.decode("utf-16"), "UTF-16"
    if b"\x00" in data:
        raise LogError(
            path,
            "the file contains NUL bytes (binary data, or UTF-16 without a byte-order mark?)",
            "export the data as text CSV (UTF-8)",
            line=data.count(b"\n", 0, data.index(b"\x00")) + 1,
        )
    try:
        return data.decode("utf-8-sig"), "UTF-8"
    except UnicodeDecodeError:
        return data.decode("latin-1"), "Latin-1 (not UTF-8)"


def _split(line: str, delim: str) -> list[str]:
    if delim == " ":
        return line.split()
    try:
        return [c.strip() for c in next(csv.reader([line], delimiter=delim))]
    except (csv.Error, StopIteration):
        return [c.strip() for c in line.split(delim)]


def _find_header(path: Path, lines: list[str], m: CsvMapping) -> tuple[int, str, list[str]]:
    """(0-based header line, delimiter, header cells): the first line holding every mapped column name."""
    wanted = [c[0] for c in m.columns.values()]
    delims = [m.delimiter] if m.delimiter else [",", ";", "\t", "|", " "]
    rows = (
        range(m.skip_rows, m.skip_rows + 1) if m.skip_rows is not None else range(min(len(lines), HEADER_SEARCH_LINES))
    )
    best = (-1, 0, ",", [])  # (matches, line, delimiter, cells)
    for i in rows:
        if i >= len(lines):
            break
        for d in delims:
            cells = _split(lines[i], d)
            hits = sum(1 for n in wanted if n in cells)
            if hits == len(wanted):
                return i, d, cells
            if hits > best[0] or (hits == best[0] and len(cells) > len(best[3])):
                best = (hits, i, d, cells)
    hits, i, d, cells = best
    missing = [n for n in wanted if n not in cells]
    shown = [
        f"{n!r}" + (f" (nearest in the line: {nearest(n, cells)!r})" if nearest(n, cells) else "") for n in missing
    ]
    where = (
        f"line {m.skip_rows + 1} (after --skip-rows {m.skip_rows})"
        if m.skip_rows is not None
        else f"the first {min(len(lines), HEADER_SEARCH_LINES)} lines"
    )
    if not lines:
        raise LogError(path, "the file is empty", "export the data again")
    raise LogError(
        path,
        f"no header row holding every mapped column was found in {where}; missing: "
        + ", ".join(shown)
        + (f"; the best candidate, line {i + 1}, holds {', '.join(repr(c) for c in cells[:12])}" if cells else ""),
        "map the columns by their exact header names (case-sensitive, e.g. --time 'Time [ms]:ms'), "
        "give --delimiter if it is unusual, or --skip-rows N when the header is line N+1",
        line=i + 1 if cells else None,
    )


@dataclasses.dataclass
class _Rows:
    values: dict[str, np.ndarray]  # signal -> raw float64 values (source unit)
    cells: dict[str, list[str]]
    lines: np.ndarray  # 1-based file line of each data row
    skipped: dict[str, list[int]]  # kind -> file lines


def _is_number(s: str, dec: str) -> bool:
    return NUMBER.fullmatch(s.replace(",", ".") if dec == "," else s) is not None


def _cell_error(path: Path, line: int, column: str, cell: str, dec: str) -> LogError:
    s = cell.strip().lower()
    if s in _NAN_TEXT or not s:
        what = "empty cell" if not s else f"missing value (NaN): the cell reads {cell!r}"
        return LogError(
            path,
            what,
            "fill the value in; or delete the row and import with --split-gaps (the rows on either side "
            "become separate logs: the format needs a uniform sample period)",
            line=line,
            column=column,
        )
    if s in _INF_TEXT:
        return LogError(
            path,
            f"infinite value: the cell reads {cell!r}",
            "fix the value (a sensor overflow?)",
            line=line,
            column=column,
        )
    if dec == "." and re.fullmatch(r"\s*[+-]?\d+,\d+\s*", cell):
        return LogError(
            path,
            f"not a number: the cell reads {cell!r}, a decimal comma?",
            "pass --decimal , (and --delimiter ';' or the one the file uses)",
            line=line,
            column=column,
        )
    return LogError(
        path,
        f"not a number: the cell reads {cell!r}",
        "clean the cell (plain decimal numbers, no units or thousands separators), or check that the "
        "mapping names the right column",
        line=line,
        column=column,
    )


def _read_rows(path: Path, lines: list[str], h: int, delim: str, header: list[str], m: CsvMapping) -> _Rows:
    """The data rows after the header; skips (and records) units rows, comments, blanks, repeated headers, a footer."""
    idx: dict[str, int] = {}
    for sig, (col, *_rest) in m.columns.items():
        where = [k for k, c in enumerate(header) if c == col]
        if len(where) > 1:
            raise LogError(
                path,
                f"the header has {len(where)} columns named {col!r} (cells {', '.join(str(k + 1) for k in where)})",
                "rename the columns in the export so that each is unique, then map the one you mean",
                line=h + 1,
                column=col,
            )
        idx[sig] = where[0]
    need = max(idx.values()) + 1
    dec = m.decimal
    skipped: dict[str, list[int]] = {"units-row": [], "comment": [], "blank": [], "repeated-header": [], "footer": []}
    rows: list[tuple[int, list[str]]] = []
    pending_text: list[tuple[int, str]] = []  # text rows not yet classified (units row, footer)
    for j in range(h + 1, len(lines)):
        line_no = j + 1
        raw = lines[j]
        s = raw.strip()
        if not s or all(not c for c in _split(raw, delim)):
            skipped["blank"].append(line_no)
            continue
        if s.startswith(_COMMENT) and not _is_number(_split(raw, delim)[0], dec):
            skipped["comment"].append(line_no)
            continue
        cells = _split(raw, delim)
        if cells == header:
            skipped["repeated-header"].append(line_no)
            continue
        mapped = [cells[k] for k in idx.values() if k < len(cells)]
        text_row = not any(_is_number(c, dec) for c in cells) and any(c and c.lower() not in _NAN_TEXT for c in cells)
        if text_row:  # a units row, a footer, or (refused below) text between data rows
            pending_text.append((line_no, raw))
            continue
        if len(cells) < need or (len(cells) > len(header) and any(cells[len(header) :])):
            raise LogError(
                path,
                f"the row has {len(cells)} cells but the header (line {h + 1}) has {len(header)}",
                f"give every row one value per header column, separated by {delim!r}",
                line=line_no,
            )
        missing = [c.lower() in _NAN_TEXT or not c for c in mapped]
        if not any(_is_number(c, dec) for c in mapped) and not all(missing):  # text in the mapped columns
            pending_text.append((line_no, raw))
            continue
        if pending_text:
            if rows:  # text rows between data rows: refuse on the first of them
                ln, text = pending_text[0]
                raise LogError(
                    path,
                    f"a line of text between data rows: {text.strip()[:80]!r}",
                    "delete the line, or mark it as a comment by starting it with '#' (it is then skipped)",
                    line=ln,
                )
            skipped["units-row"].extend(ln for ln, _ in pending_text)
            pending_text = []
        rows.append((line_no, cells))
    skipped["footer"].extend(ln for ln, _ in pending_text)
    if not rows:
        raise LogError(path, "no data rows below the header", "export the samples too", line=h + 2)
    values: dict[str, np.ndarray] = {}
    cells_out: dict[str, list[str]] = {}
    line_arr = np.asarray([ln for ln, _ in rows], dtype=np.int64)
    for sig, k in idx.items():
        col = [cs[k] for _, cs in rows]
        for i, c in enumerate(col):
            if not _is_number(c, dec):
                raise _cell_error(path, int(line_arr[i]), m.columns[sig][0], c, dec)
        text = [c.replace(",", ".") for c in col] if dec == "," else col
        arr = np.array(text, dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            raise LogError(
                path,
                f"the number {col[i]!r} overflows to infinity",
                "write a finite value",
                line=int(line_arr[i]),
                column=m.columns[sig][0],
            )
        values[sig], cells_out[sig] = arr, col
    return _Rows(values, cells_out, line_arr, {k: v for k, v in skipped.items() if v})


# --------------------------------------------------------------------------------------------------
# Checks and conversions
# --------------------------------------------------------------------------------------------------


def _segments(
    path: Path, t_src: np.ndarray, rows: _Rows, m: CsvMapping, col: _Column
) -> tuple[list[slice], float, dict]:
    """(gap-free stretches, period in s, timing report); refuses repeated/backward time, short steps, gaps."""
    lines = rows.lines
    name = col.column
    dt = np.diff(t_src)
    k = np.flatnonzero(dt <= 0)
    if k.size:
        i = int(k[0])
        a, b = int(lines[i]), int(lines[i + 1])
        if dt[i] == 0:
            same = all(rows.cells[s][i] == rows.cells[s][i + 1] for s in rows.cells)
            raise LogError(
                path,
                f"duplicate time stamp: {rows.cells['time'][i + 1]!r} here and on line {a}"
                + (" (the whole row is repeated)" if same else ""),
                "remove the repeated row (a DAQ that wrote a sample twice?), or check that the mapping "
                "names the time column",
                line=b,
                column=name,
            )
        raise LogError(
            path,
            f"time runs backwards: {rows.cells['time'][i + 1]!r} here after {rows.cells['time'][i]!r} on line {a}",
            "sort the rows by time, or cut the export where the DAQ's clock was reset and import the parts separately",
            line=b,
            column=name,
        )
    if dt.size == 0:
        raise LogError(path, "the export holds a single sample", "export the whole recording")
    med_src = float(np.median(dt))
    med = float(col.convert(np.float64(float(f"{med_src:.12g}"))))  # the median, 12 digits (float noise off)
    period = m.sample_period_s if m.sample_period_s is not None else med
    lo, hi = SAMPLE_PERIOD_RANGE_S
    if not m.trust_units and not lo <= med <= hi:
        alt = [u for u, (p, mu, dv) in _TIME.items() if lo <= med_src * mu / dv <= hi]
        raise LogError(
            path,
            f"the median time step is {fmt(med_src)} {col.unit}"
            + (f" = {fmt(med)} s" if col.unit != "s" else "")
            + f", outside "
            f"{lo:g}..{hi:g} s: is the time really in {col.unit}?",
            (f"map the time in its unit, e.g. --time '{name}:{alt[0]}'" if alt else "check the time column")
            + " (or pass --trust-units if the sampling really was that)",
            column=name,
        )
    if abs(med / period - 1) > PERIOD_RTOL:
        raise LogError(
            path,
            f"the median time step {fmt(med)} s differs from the given sample period {fmt(period)} s by more than "
            f"{PERIOD_RTOL:.0%}",
            "correct --sample-period or the time unit, or leave --sample-period out (the median step is used)",
            column=name,
        )
    dts = col.convert(dt)
    short = np.flatnonzero(dts < SHORT_STEP_FACTOR * period)
    if short.size:
        i = int(short[0])
        raise LogError(
            path,
            f"irregular sampling: a step of {fmt(float(dts[i]))} s from line {int(lines[i])}, less than half "
            f"the sample period {fmt(period)} s (an extra sample?)",
            "remove the extra row, or resample the recording onto a uniform grid before importing",
            line=int(lines[i + 1]),
            column=name,
        )
    gaps = np.flatnonzero(dts > GAP_FACTOR * period)
    gap_info = [
        dict(
            after_line=int(lines[i]),
            before_line=int(lines[i + 1]),
            step_s=float(dts[i]),
            missing_samples=int(round(float(dts[i]) / period - 1)),
        )
        for i in gaps
    ]
    if gaps.size and not m.split_gaps:
        g = gap_info[0]
        raise LogError(
            path,
            f"dropped samples: a step of {fmt(g['step_s'])} s from line {g['after_line']}, {g['step_s'] / period:.3g} "
            f"sample periods (about {g['missing_samples']} missing sample{'s' if g['missing_samples'] != 1 else ''}); "
            f"{gaps.size} gap{'s' if gaps.size > 1 else ''} in all",
            "the format needs a uniform sample period: pass --split-gaps to write each gap-free stretch as its "
            "own log (STEM_1, STEM_2, ...), or re-record",
            line=int(g["before_line"]),
            column=name,
        )
    edges = [0, *(int(i) + 1 for i in gaps), t_src.size]
    segs = [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]
    ok = np.ones(dts.size, bool)
    ok[gaps] = False
    dev = (dts[ok] - period) / period if ok.any() else np.zeros(1)
    timing = dict(
        sample_period_s=period,
        sample_period_from="given" if m.sample_period_s is not None else "the median time step, to 12 digits",
        jitter_max_fraction=float(np.max(np.abs(dev))),
        jitter_rms_fraction=float(np.sqrt(np.mean(dev**2))),
        jitter_max_s=float(np.max(np.abs(dev))) * period,
        gaps=gap_info,
    )
    return segs, period, timing


def _unwrap_int(c: np.ndarray, modulus: int) -> tuple[np.ndarray, int]:
    """Counts unwrapped modulo ``modulus`` (a step of more than half of it is a wrap); (counts, wraps)."""
    d = np.diff(c)
    half = modulus // 2
    u = np.mod(d + half, modulus) - half
    out = np.concatenate([c[:1], c[0] + np.cumsum(u)])
    return out, int(np.count_nonzero(u != d))


def _angle(path: Path, rows: _Rows, m: CsvMapping, report: dict) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(theta in rad or None, integer counts or None), unwrapped and zeroed as mapped."""
    col = _Column(*m.columns["angle"])
    x = rows.values["angle"]
    lines = rows.lines
    info: dict[str, Any] = {"column": col.column, "unit": col.unit}
    counts = col.unit == "counts"
    if counts:
        bad = np.flatnonzero(x != np.round(x))
        if bad.size:
            i = int(bad[0])
            raise LogError(
                path,
                f"encoder counts must be whole numbers; the cell reads {rows.cells['angle'][i]!r}",
                "map the column with its real unit (--angle COL:deg or :rad), or export the raw counts",
                line=int(lines[i]),
                column=col.column,
            )
        if np.any(np.abs(x) > 2.0**53):
            raise LogError(
                path, "encoder counts beyond 2**53", "export the counts relative to the start", column=col.column
            )
        c = x.astype(np.int64)
        if m.counter_bits is not None:
            mod = 1 << m.counter_bits
            bad = np.flatnonzero((c < -(mod // 2)) | (c >= mod))
            if bad.size:
                i = int(bad[0])
                raise LogError(
                    path,
                    f"the count {int(c[i])} does not fit a {m.counter_bits}-bit counter",
                    "check --counter-bits (the counter's width in bits), or leave it out if the counts do not wrap",
                    line=int(lines[i]),
                    column=col.column,
                )
            c, n = _unwrap_int(c, mod)
            info.update(counter_bits=m.counter_bits, wraps_unwrapped=n)
        elif m.wrap_turn:
            assert m.counts_per_rev is not None
            c, n = _unwrap_int(c, m.counts_per_rev)
            info.update(wrap="one turn", wraps_unwrapped=n)
        else:
            _refuse_wrap(path, c.astype(np.float64), lines, col, m)
        if m.zero_angle:
            info["offset_subtracted"] = int(c[0])
            c = c - c[0]
        info["counts_per_rev"] = m.counts_per_rev
        report["angle"] = info
        return None, c
    turn = {"rad": 2 * _PI, "mrad": 2000 * _PI, "deg": 360.0, "rev": 1.0}[col.unit]
    if m.wrap_turn:
        d = np.diff(x)
        u = d - turn * np.round(d / turn)
        n = int(np.count_nonzero(np.abs(u - d) > turn / 2))
        x = np.concatenate([x[:1], x[0] + np.cumsum(u)])
        info.update(wrap="one turn", wraps_unwrapped=n)
    else:
        _refuse_wrap(path, x, lines, col, m, turn=turn)
    if m.zero_angle:
        info["offset_subtracted"] = float(x[0])
        x = x - x[0]
    info["conversion"] = col.how()
    report["angle"] = info
    return col.convert(x), None


def _refuse_wrap(path: Path, x: np.ndarray, lines, col: _Column, m: CsvMapping, *, turn: float | None = None) -> None:
    """A one-step jump of nearly a counter's range (2**N counts) or of nearly a turn is a wrap: refuse it."""
    d = np.abs(np.diff(x))
    if d.size == 0:
        return
    typical = float(np.median(d)) if d.size else 0.0
    if col.unit == "counts":
        for bits in COUNTER_BITS:
            mod = float(1 << bits)
            hit = np.flatnonzero((d > 0.9 * mod) & (d < 1.1 * mod))
            in_range = bool(np.all((x >= -mod / 2) & (x < mod)))
            if hit.size and in_range and typical < 0.1 * mod:
                i = int(hit[0])
                raise LogError(
                    path,
                    f"the count jumps from {x[i]:.0f} to {x[i + 1]:.0f} (by {d[i]:.0f}, about 2**{bits}) in one step: "
                    f"a {bits}-bit counter wrapping?",
                    f"pass --counter-bits {bits} to unwrap it"
                    + (
                        " (or --wrap-turn: a single-turn encoder of as many counts)"
                        if m.counts_per_rev == 1 << bits
                        else ""
                    ),
                    line=int(lines[i + 1]),
                    column=col.column,
                )
        turn = float(m.counts_per_rev) if m.counts_per_rev else None
    if turn is None:
        return
    hit = np.flatnonzero((d > 0.9 * turn) & (d < 1.1 * turn))
    if hit.size and typical < 0.1 * turn:
        i = int(hit[0])
        raise LogError(
            path,
            f"the angle jumps from {x[i]:.6g} to {x[i + 1]:.6g} {col.unit} (about one turn) in one step: "
            "a single-turn encoder wrapping?",
            "pass --wrap-turn to unwrap it into a continuous angle",
            line=int(lines[i + 1]),
            column=col.column,
        )


def _speed_check(path: Path, rpm: np.ndarray, m: CsvMapping, sig_unit: str, column: str | None) -> None:
    """Refuse a flywheel speed that reaches the paper's 3000-6000 rpm only when read in another unit."""
    if m.trust_units:
        return
    med = float(np.median(rpm))
    lo, hi = PAPER_RPM
    if med <= 0 or lo / 2 <= med <= 2 * hi:
        return
    u_now = next(v for v in _SPEED.values() if v[0] == sig_unit)
    raw = med / u_now[1] * u_now[2]
    alts = [(k, v) for k, v in _SPEED.items() if v[0] != sig_unit and lo <= raw * v[1] / v[2] <= hi]
    if not alts:
        return
    k, v = alts[0]
    what = f"column {column!r}" if column else "the constant flywheel speed"
    opt = f"--speed {column}:{k}" if column else f"--speed-const {raw:g}{k}"
    raise LogError(
        path,
        f"{what} read as {sig_unit} gives a median flywheel speed of {med:.6g} rpm, far from the paper's "
        f"operating range {lo:g}-{hi:g} rpm; read as {v[0]} it would be {raw * v[1] / v[2]:.6g} rpm",
        f"map the speed in its unit: {opt} (or pass --trust-units if {med:.6g} rpm is right)",
        column=column,
    )


# --------------------------------------------------------------------------------------------------
# The import
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class CsvImport:
    """What :func:`csv_to_log` wrote.

    Attributes:
        logs: the written logs (one, or one per gap-free stretch with ``split_gaps``).
        report: the import report (as written to ``report_path``): every assumption made.
        report_path: ``STEM.import.json``.
        assumptions: the report's human-readable sentences (what was assumed or done), in order.
    """

    logs: tuple[GimbalLog, ...]
    report: dict
    report_path: Path
    assumptions: tuple[str, ...]


def _map_write_error(e: LogError, cpath: Path, jpath: Path, src: Path, lines: np.ndarray, m: CsvMapping) -> LogError:
    """A ``write_log`` check that failed, named by the source file's line and column (and the mapping)."""
    reverse = {_SIGNALS[s][0]: (s, c) for s, c in m.columns.items()}
    if m.columns["angle"][1] == "counts":
        reverse["gimbal_angle_counts"] = ("angle", m.columns["angle"])
    if Path(e.path) == cpath:
        line = int(lines[e.line - 2]) if e.line is not None and 2 <= e.line < lines.size + 2 else None
        column = e.column
        fix = e.fix
        if column in reverse:
            sig, c = reverse[column]
            column = c[0]
            fix += (
                f" (imported from column {c[0]!r} read as {c[1]}: if that unit is wrong, "
                f"map it as {_spec_option(sig)} '{c[0]}:UNIT')"
            )
        return LogError(src, e.problem, fix, line=line, column=column)
    if Path(e.path) == jpath:
        return LogError(
            m.source, f"as imported from {src}: {e.problem}", e.fix + " (in the mapping's constants or sidecar)"
        )
    return e


def csv_to_log(
    csv_path, out_stem, mapping: CsvMapping | Mapping[str, Any], *, overwrite: bool = False, min_samples: int = 200
) -> CsvImport:
    """Import a DAQ's CSV export as an "sgcmg-log/1" log ``out_stem.csv`` + ``.json``, with a report.

    The export is read through ``mapping`` (columns and units, constants; see :class:`CsvMapping`),
    converted to the format's units (time s from 0, angle rad or integer counts, speed rpm,
    frequency Hz, voltage V, phase rad, rates rad/s), checked, and written with ``write_log``
    (atomically; every file checked before any is written).  ``out_stem.import.json`` records every
    assumption (units and factors, offsets, unwrapped wraps, skipped lines, the sample period and
    its jitter, gaps), and the sidecar's ``x_import`` names the source and its SHA-256.  The source
    file is only read.

    Args:
        csv_path: the DAQ's export.
        out_stem: the path stem of the log to write (with ``split_gaps``: ``out_stem_1``, ``_2``, ...).
        mapping: a ``CsvMapping`` or a mapping document (``CsvMapping.from_dict``).
        overwrite: replace existing output files (default False).
        min_samples: fewest samples a written log may have (default 200, as ``load_log`` wants for a
            fit); with ``split_gaps`` shorter stretches are left out and reported.

    Returns:
        The ``CsvImport``: the written logs, the report and its path.

    Raises:
        LogError: the mapping or the export is malformed, or a unit cannot be right (the message names
            the file, line and column and the fix).
        FileExistsError: an output file exists and ``overwrite`` is False (nothing is written).
    """
    m = mapping if isinstance(mapping, CsvMapping) else CsvMapping.from_dict(mapping)
    src = Path(os.fspath(csv_path))
    data = read_bytes(src, "CSV export", "check the path of the DAQ's CSV file")
    text, encoding = _decode(src, data)
    lines = text.splitlines()
    h, delim, header = _find_header(src, lines, m)
    rows = _read_rows(src, lines, h, delim, header, m)
    said: list[str] = []
    report: dict[str, Any] = dict(
        source=str(src),
        source_sha256=sha256_hex(data),
        encoding=encoding,
        delimiter=delim,
        delimiter_detected=m.delimiter is None,
        decimal=m.decimal,
        header_line=h + 1,
        lines_before_header=h,
    )
    if encoding != "UTF-8":
        said.append(f"read the file as {encoding}")
    if h:
        junk = [ln for ln in lines[:h] if ln.strip()]
        report["skipped_before_header"] = junk[:10]
        said.append(f"skipped {h} line{'s' if h > 1 else ''} before the header (line {h + 1})")
    said.append(
        f"delimiter {delim!r}" + (" (detected)" if m.delimiter is None else "") + f", decimal mark {m.decimal!r}"
    )
    if rows.skipped:
        report["skipped_lines"] = rows.skipped
        for kind, ls in rows.skipped.items():
            said.append(f"skipped {len(ls)} {kind} line{'s' if len(ls) > 1 else ''} (the first: line {ls[0]})")
    used = {c[0] for c in m.columns.values()}
    ignored = [c for c in header if c and c not in used]
    if ignored:
        report["ignored_columns"] = ignored
        said.append(f"ignored the columns {', '.join(repr(c) for c in ignored)}")

    # time: from 0, in s
    tcol = _Column(*m.columns["time"])
    t_raw = rows.values["time"]
    t_src = t_raw - t_raw[0]
    segs, period, timing = _segments(src, t_src, rows, m, tcol)
    t = tcol.convert(t_src)
    report["time"] = dict(column=tcol.column, unit=tcol.unit, conversion=tcol.how(), offset_subtracted=float(t_raw[0]))
    report.update(timing)
    shift = f"shifted by {-float(t_raw[0]):g} {tcol.unit} to start at 0" if t_raw[0] else "starts at 0"
    said.append(f"time from column {tcol.column!r} in {tcol.unit} ({tcol.how()}), {shift}")
    said.append(
        f"sample period {period:.12g} s ({timing['sample_period_from']}); jitter max "
        f"{timing['jitter_max_fraction']:.3%}, rms {timing['jitter_rms_fraction']:.3%} of it "
        "(irregular stamps are kept: the fit simulates at the logged times)"
    )

    theta, counts = _angle(src, rows, m, report)
    ai = report["angle"]
    said.append(
        f"angle from column {ai['column']!r} in {ai['unit']}"
        + (f" ({m.counts_per_rev} counts per revolution)" if counts is not None else f" ({ai['conversion']})")
        + (
            f", {ai['wraps_unwrapped']} wrap(s) unwrapped ({ai.get('counter_bits', 'one turn')}"
            + (" bits)" if "counter_bits" in ai else ")")
            if "wraps_unwrapped" in ai
            else ""
        )
        + (f", the first value {ai['offset_subtracted']} subtracted" if "offset_subtracted" in ai else "")
    )

    inputs: dict[str, Any] = {}
    report["inputs"] = {}
    for sig in (*_INPUTS, "gimbal_rate", "reference_rate"):
        target = _SIGNALS[sig][0]
        if sig in m.columns:
            c = _Column(*m.columns[sig])
            inputs[sig] = c.convert(rows.values[sig])
            report["inputs"][target] = dict(column=c.column, unit=c.unit, conversion=c.how())
            said.append(f"{target} from column {c.column!r} in {c.unit} ({c.how()})")
            if sig == "speed":
                _speed_check(src, inputs[sig], m, c.unit, c.column)
        elif sig in m.constants:
            text_, value = m.constants[sig]
            inputs[sig] = value
            report["inputs"][target] = dict(constant=text_, value=value)
            said.append(f"{target} constant {value!r} (given as {text_})")
            if sig == "speed":
                u = _unit(_SPEED, _CONST.fullmatch(text_).group(2))  # type: ignore[union-attr]
                _speed_check(src, np.array([value]), m, u[0] if u else "rpm", None)

    # which stretches to write
    keep = [s for s in segs if s.stop - s.start >= min_samples]
    short = [s for s in segs if s.stop - s.start < min_samples]
    if not keep:
        longest = max(s.stop - s.start for s in segs)
        raise LogError(
            src,
            f"the {'longest gap-free stretch' if len(segs) > 1 else 'export'} has only {longest} samples; "
            f"a fit needs at least {min_samples}",
            "export a longer recording" + (" or one without dropped samples" if len(segs) > 1 else ""),
        )
    if short:
        report["left_out"] = [
            dict(first_line=int(rows.lines[s.start]), last_line=int(rows.lines[s.stop - 1]), samples=s.stop - s.start)
            for s in short
        ]
        said.append(f"left out {len(short)} stretch(es) between gaps shorter than {min_samples} samples")
    if len(segs) > 1:
        said.append(f"split at {len(segs) - 1} gap(s) into {len(keep)} log(s)")

    stem = Path(os.fspath(out_stem))
    if stem.suffix.lower() in (".csv", ".json"):
        stem = stem.with_suffix("")
    stems = [stem] if len(segs) == 1 else [Path(f"{stem}_{k + 1}") for k in range(len(keep))]
    report_path = Path(f"{stem}.import.json")
    outs = [p for s in stems for p in resolve(s)]
    for p in outs:
        if p.exists() and src.exists() and os.path.samefile(p, src):
            raise LogError(src, "the output would replace the source file", "write into another folder (--out DIR)")
    refuse_overwrite([*outs, report_path], overwrite, "csv_to_log")

    side = dict(m.sidecar)
    extra = {k: v for k, v in side.items() if k.startswith("x_")}
    meta = {k: side.get(k) for k in ("label", "experiment", "notes", "synthetic", "true_params", "speed_loop")}
    logs = []
    report["outputs"] = []
    for k, (s, out) in enumerate(zip(keep, stems)):
        cpath, jpath = resolve(out)
        label = meta["label"]
        if label is not None and len(keep) > 1:
            label = f"{label} (part {k + 1} of {len(keep)})"
        seg_t = t[s] - t[s][0] if k else t[s]
        arr = {sig: (v[s] if isinstance(v, np.ndarray) else v) for sig, v in inputs.items()}
        x_import: dict[str, Any] = dict(source=src.name, source_sha256=report["source_sha256"], report=report_path.name)
        if len(keep) > 1:
            x_import.update(first_line=int(rows.lines[s.start]), last_line=int(rows.lines[s.stop - 1]))
        try:
            lg = write_log(
                out,
                t=seg_t,
                theta=None if theta is None else theta[s],
                theta_counts=None if counts is None else counts[s],
                encoder_counts_per_rev=m.counts_per_rev,
                flywheel_speed_rpm=arr["speed"],
                drive=dict(frequency_Hz=arr["frequency"], voltage_V=arr["voltage"], phase_rad=arr["phase"]),
                gimbal_rate=arr.get("gimbal_rate"),
                reference_rate=arr.get("reference_rate"),
                sample_period_s=period,
                label=label,
                experiment=meta["experiment"],
                notes=meta["notes"],
                synthetic=meta["synthetic"],
                true_params=meta["true_params"],
                speed_loop=meta["speed_loop"],
                extra={**extra, "x_import": x_import},
                overwrite=overwrite,
            )
        except LogError as e:
            raise _map_write_error(e, cpath, jpath, src, rows.lines[s], m) from None
        except (TypeError, ValueError) as e:  # a malformed sidecar value in the mapping
            raise LogError(m.source, f"key 'sidecar': {e}", "correct the sidecar entries of the mapping") from None
        logs.append(lg)
        report["outputs"].append(
            dict(
                csv=str(lg.path),
                sidecar=str(lg.sidecar_path),
                first_line=int(rows.lines[s.start]),
                last_line=int(rows.lines[s.stop - 1]),
                samples=lg.n_samples,
                time_offset_s=float(t[s][0]) if k else 0.0,
            )
        )
    report["assumptions"] = said
    from sgcmg_jax import atomic_write_text  # lazy: reading needs only NumPy

    atomic_write_text(report_path, json.dumps(report, indent=2, allow_nan=False) + "\n")
    return CsvImport(tuple(logs), report, report_path, tuple(said))
