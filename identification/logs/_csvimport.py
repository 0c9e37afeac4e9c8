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

Where things are: this module is the front (``csv_to_log``: read, convert, choose the stretches,
write the logs and the report; ``CsvImport``).  ``_csvunits``: the signals and their units
(``_Column``, the unit tables); ``_csvmapping``: ``CsvMapping``, its checks, ``load_csv_mapping``;
``_csvread``: decoding, header and delimiter detection, the data rows, the report of what was read
and skipped; ``_csvconvert``: time, angle and inputs in the format's units, with the checks that
refuse repeated or backward time, gaps, wraps and implausible units.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ._csvconvert import _angle, _angle_sentence, _inputs, _time
from ._csvmapping import CsvMapping, _spec_option, load_csv_mapping
from ._csvread import _decode, _find_header, _read_rows, _reading_report, _Rows
from ._csvunits import _SIGNALS
from ._gimballog import GimbalLog, write_log
from ._logio import LogError, read_bytes, refuse_overwrite, resolve

__all__ = ["CsvMapping", "CsvImport", "csv_to_log", "load_csv_mapping"]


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
    report = _reading_report(src, data, encoding, lines, h, delim, header, rows, m, said)
    t, segs, period = _time(src, rows, m, report, said)
    theta, counts = _angle(src, rows, m, report)
    said.append(_angle_sentence(report["angle"], m.counts_per_rev if counts is not None else None))
    inputs = _inputs(src, rows, m, report, said)
    keep = _stretches(src, segs, rows, min_samples, report, said)
    stems, report_path = _output_paths(src, out_stem, len(segs), len(keep), overwrite)
    signals = dict(t=t, theta=theta, counts=counts, period=period, inputs=inputs)
    logs = _write_logs(src, m, rows, keep, stems, signals, report, report_path, overwrite)
    report["assumptions"] = said
    from sgcmg_jax import atomic_write_text  # lazy: reading needs only NumPy

    atomic_write_text(report_path, json.dumps(report, indent=2, allow_nan=False) + "\n")
    return CsvImport(tuple(logs), report, report_path, tuple(said))


def _stretches(src: Path, segs: list[slice], rows: _Rows, min_samples: int, report: dict, said: list[str]):
    """The gap-free stretches of at least ``min_samples`` samples (the logs to write); the shorter
    ones are reported as left out.  Raises LogError when none is long enough."""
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
    return keep


def _output_paths(src: Path, out_stem, n_segments: int, n_logs: int, overwrite: bool) -> tuple[list[Path], Path]:
    """``(stems, report_path)``: one stem (``out_stem`` without a .csv/.json suffix), or
    ``STEM_1``, ``STEM_2``, ... when the export was split at gaps, and ``STEM.import.json``.
    Raises LogError when an output is the source file, FileExistsError when one exists and
    ``overwrite`` is False."""
    stem = Path(os.fspath(out_stem))
    if stem.suffix.lower() in (".csv", ".json"):
        stem = stem.with_suffix("")
    stems = [stem] if n_segments == 1 else [Path(f"{stem}_{k + 1}") for k in range(n_logs)]
    report_path = Path(f"{stem}.import.json")
    outs = [p for s in stems for p in resolve(s)]
    for p in outs:
        if p.exists() and src.exists() and os.path.samefile(p, src):
            raise LogError(src, "the output would replace the source file", "write into another folder (--out DIR)")
    refuse_overwrite([*outs, report_path], overwrite, "csv_to_log")
    return stems, report_path


def _write_logs(
    src: Path,
    m: CsvMapping,
    rows: _Rows,
    keep: list[slice],
    stems: list[Path],
    signals: dict[str, Any],
    report: dict,
    report_path: Path,
    overwrite: bool,
) -> list[GimbalLog]:
    """Write one log per kept stretch with ``write_log`` (its time from 0 after the first; the
    label marked "part k of n"), recording each in ``report["outputs"]``.

    ``signals``: ``t`` (s), ``theta`` (rad) or ``counts``, ``period`` (s) and ``inputs`` (signal
    -> array or constant) of the whole export.  A ``write_log`` check that fails is re-raised
    naming the source line and column (``_map_write_error``); a malformed sidecar value names the
    mapping.
    """
    t, theta, counts, period, inputs = (signals[k] for k in ("t", "theta", "counts", "period", "inputs"))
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
    return logs
