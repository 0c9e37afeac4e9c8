"""The mapping of a DAQ's CSV export: which column holds which quantity, in which unit.

``CsvMapping.from_dict`` checks a mapping document (a ``--map`` file read by ``load_csv_mapping``,
or the ``sgcmg import csv`` options) key by key; ``_Where`` names the key, or the command-line
option it came from, in every ``LogError``.  The signals and units are those of ``_csvunits``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ._csvunits import _CONST, _CONST_EXAMPLE, _EXAMPLE, _INPUTS, _SIGNALS, _TIME, _Column, _unit, _units_of
from ._gimbal_rules import SIDECAR_KEYS
from ._logio import LogError, nearest, read_bytes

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
_DELIMITERS = {",": ",", ";": ";", "tab": "\t", "\\t": "\t", "\t": "\t", "|": "|", "pipe": "|", "space": " ", " ": " "}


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
