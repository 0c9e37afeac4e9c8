"""The columns of a CSV export converted to the format's units, with the checks that refuse what
cannot be right.

``_time`` (time from 0 in s; ``_segments``: repeated or backward stamps, short steps, gaps, the
sample period and its jitter), ``_angle`` (rad or integer counts; counter and single-turn wraps
unwrapped when mapped, refused otherwise by ``_refuse_wrap``), ``_inputs`` (the drive, the speed and
the rates, columns or constants; ``_speed_check`` refuses a speed in the wrong unit).  Each adds its
entry to the import report and its sentences to the assumptions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ._csvmapping import CsvMapping
from ._csvread import _Rows
from ._csvunits import _CONST, _INPUTS, _PI, _SIGNALS, _SPEED, _TIME, _Column, _unit
from ._gimbal_rules import GAP_FACTOR, PERIOD_RTOL, SHORT_STEP_FACTOR
from ._logio import LogError, fmt

# The paper's flywheel operating points span 3000-6000 rpm; a median speed more than a factor 2
# outside them that lands inside them in another unit is a unit mistake, not an experiment.
PAPER_RPM = (3000.0, 6000.0)
SAMPLE_PERIOD_RANGE_S = (1e-6, 0.1)  # 1 MHz .. 10 Hz: outside, the time unit is wrong
COUNTER_BITS = (8, 10, 12, 14, 16, 20, 24, 31, 32)  # counter widths a wrap is recognised for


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


def _time(path: Path, rows: _Rows, m: CsvMapping, report: dict, said: list[str]):
    """``(t, segments, period)``: the time in s from 0, its gap-free stretches and the sample period
    (s), checked by ``_segments``; ``report["time"]`` and the timing entries, two sentences."""
    tcol = _Column(*m.columns["time"])
    t_raw = rows.values["time"]
    t_src = t_raw - t_raw[0]
    segs, period, timing = _segments(path, t_src, rows, m, tcol)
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
    return t, segs, period


def _angle_sentence(ai: dict[str, Any], counts_per_rev: int | None) -> str:
    """The assumption sentence of the angle from its report entry ``ai`` (``_angle``'s);
    ``counts_per_rev`` where the angle was written as counts, else None."""
    return (
        f"angle from column {ai['column']!r} in {ai['unit']}"
        + (f" ({counts_per_rev} counts per revolution)" if counts_per_rev is not None else f" ({ai['conversion']})")
        + (
            f", {ai['wraps_unwrapped']} wrap(s) unwrapped ({ai.get('counter_bits', 'one turn')}"
            + (" bits)" if "counter_bits" in ai else ")")
            if "wraps_unwrapped" in ai
            else ""
        )
        + (f", the first value {ai['offset_subtracted']} subtracted" if "offset_subtracted" in ai else "")
    )


def _inputs(path: Path, rows: _Rows, m: CsvMapping, report: dict, said: list[str]) -> dict[str, Any]:
    """The inputs and rates in the format's units: signal -> array (a column) or float (a
    constant), for those mapped; ``report["inputs"]`` and a sentence each.  The flywheel speed is
    checked for its unit (``_speed_check``)."""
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
                _speed_check(path, inputs[sig], m, c.unit, c.column)
        elif sig in m.constants:
            text_, value = m.constants[sig]
            inputs[sig] = value
            report["inputs"][target] = dict(constant=text_, value=value)
            said.append(f"{target} constant {value!r} (given as {text_})")
            if sig == "speed":
                u = _unit(_SPEED, _CONST.fullmatch(text_).group(2))  # type: ignore[union-attr]
                _speed_check(path, np.array([value]), m, u[0] if u else "rpm", None)
    return inputs
