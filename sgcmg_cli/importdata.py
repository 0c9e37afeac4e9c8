"""``sgcmg import``: convert measured data into the project's log formats.

``emps`` and ``hsm150`` convert two public data sets (``.mat``) into axis logs; ``csv`` imports a
DAQ's CSV export into gimbal logs (``identification.csv_to_log``) through a column and unit mapping
given as options and/or a ``--map`` JSON file (options override the file).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from ._common import UsageError

# option dest -> (mapping key, the option as the user spells it); for the csv dataset only
_CSV_OPTIONS = {
    "time": ("time", "--time"),
    "angle": ("angle", "--angle"),
    "counts_per_rev": ("counts_per_rev", "--counts-per-rev"),
    "counter_bits": ("counter_bits", "--counter-bits"),
    "wrap_turn": ("wrap_turn", "--wrap-turn"),
    "zero_angle": ("zero_angle", "--zero-angle"),
    "speed": ("speed", "--speed"),
    "speed_const": ("speed", "--speed-const"),
    "frequency": ("frequency", "--frequency"),
    "voltage": ("voltage", "--voltage"),
    "phase": ("phase", "--phase"),
    "gimbal_rate": ("gimbal_rate", "--gimbal-rate"),
    "reference_rate": ("reference_rate", "--reference-rate"),
    "delimiter": ("delimiter", "--delimiter"),
    "decimal": ("decimal", "--decimal"),
    "skip_rows": ("skip_rows", "--skip-rows"),
    "sample_period": ("sample_period", "--sample-period"),
    "split_gaps": ("split_gaps", "--split-gaps"),
    "trust_units": ("trust_units", "--trust-units"),
}
_SIDECAR_OPTIONS = ("label", "experiment", "notes")
_DRIVE_KEYS = ("frequency", "voltage", "phase")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``import`` sub-command on an ``argparse`` sub-parsers object; returns it."""
    p = subparsers.add_parser(
        "import",
        help="convert EMPS/HSM150 .mat files into axis logs, or DAQ CSV exports into gimbal logs (then: sgcmg fit DIR)",
        description="Convert measured data into the project's log formats (docs/log_format.md). emps: DATA_EMPS*.mat, "
        "a linear axis in a position loop; hsm150: idf_*.mat, a rotary servo driven by torque steps (both into "
        "axis-log/1). csv: a DAQ's CSV export into sgcmg-log/1 gimbal logs, through the column and unit mapping "
        "below and/or --map FILE.json (the options override the file; docs/fit_your_logs.md, 'From your DAQ's "
        "CSV'); each FILE gives OUT/<stem>.csv + .json and OUT/<stem>.import.json, the report of every assumption. "
        "Inputs are only read; logs are written atomically, and an existing log is never replaced without "
        "--overwrite.",
    )
    p.add_argument("dataset", choices=["emps", "hsm150", "csv"])
    p.add_argument("files", nargs="+", metavar="FILE", help=".mat files of the data set, or the DAQ's CSV exports")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true", help="replace existing logs of the same name")
    g = p.add_argument_group(
        "csv: the mapping",
        "a column is NAME:UNIT (split at the last ':'), a constant a number with its unit (4500rpm, 45kHz)",
    )
    g.add_argument("--map", metavar="FILE.json", help="a mapping file with the keys below (time, angle, ...)")
    g.add_argument("--time", metavar="COL:UNIT", help="time column; s, ms, us, ns, min (required)")
    g.add_argument("--angle", metavar="COL:UNIT", help="gimbal angle column; counts, deg, rad, mrad, rev (required)")
    g.add_argument("--counts-per-rev", type=int, metavar="N", help="encoder counts per revolution (after quadrature)")
    g.add_argument(
        "--counter-bits", type=int, metavar="N", help="the counts come from an N-bit counter that wraps: unwrap"
    )
    g.add_argument(
        "--wrap-turn",
        action="store_true",
        default=None,
        help="the angle is single-turn (wraps every revolution): unwrap",
    )
    g.add_argument("--zero-angle", action="store_true", default=None, help="subtract the first angle sample")
    g.add_argument("--speed", metavar="COL:UNIT", help="flywheel speed column; rpm, krpm, Hz (rev/s), rad/s")
    g.add_argument("--speed-const", metavar="VALUE", help="a constant flywheel speed, e.g. 4500rpm")
    g.add_argument("--frequency", metavar="COL:UNIT", help="drive frequency column; Hz, kHz, MHz")
    g.add_argument("--voltage", metavar="COL:UNIT", help="drive voltage amplitude column; V, mV, kV")
    g.add_argument("--phase", metavar="COL:UNIT", help="drive phase column; rad, deg")
    g.add_argument(
        "--drive-const",
        metavar="K=V,...",
        help="constant drive inputs, e.g. frequency=45kHz,voltage=400V,phase=90deg",
    )
    g.add_argument(
        "--gimbal-rate", metavar="COL:UNIT", help="a logged gimbal rate column; rad/s, deg/s, rpm (optional)"
    )
    g.add_argument("--reference-rate", metavar="COL:UNIT", help="the speed loop's reference rate column (optional)")
    g.add_argument("--delimiter", help="',', ';', 'tab', '|' (or 'pipe') or 'space' (default: detected)")
    g.add_argument("--decimal", choices=[".", ","], help="decimal mark (default '.')")
    g.add_argument(
        "--skip-rows", type=int, metavar="N", help="lines before the header (default: found by the column names)"
    )
    g.add_argument("--sample-period", metavar="T", help="the sample period, e.g. 1ms (default: the median time step)")
    g.add_argument(
        "--split-gaps",
        action="store_true",
        default=None,
        help="write each stretch between dropped samples as its own log",
    )
    g.add_argument(
        "--trust-units",
        action="store_true",
        default=None,
        help="do not refuse a speed or sample period that looks like a unit mistake",
    )
    g.add_argument("--label", help="the sidecar's label")
    g.add_argument("--experiment", help="the sidecar's experiment (constant_rate, speed_step, reversal, ...)")
    g.add_argument("--notes", help="the sidecar's notes")
    p.set_defaults(func=cmd_import)
    return p


def csv_mapping_document(a: argparse.Namespace) -> tuple[dict, str, dict[str, str]]:
    """(mapping document, its source, key -> option for the keys the options set): the file, options over it."""
    from identification import load_csv_mapping

    doc = dict(load_csv_mapping(a.map)) if a.map else {}
    source = a.map or "command line"
    options: dict[str, str] = {}
    if a.speed is not None and a.speed_const is not None:
        raise UsageError("give --speed COL:UNIT or --speed-const VALUE, not both")
    for dest, (key, opt) in _CSV_OPTIONS.items():
        v = getattr(a, dest)
        if v is not None:
            doc[key], options[key] = v, opt
    if a.drive_const:
        for item in a.drive_const.split(","):
            k, sep, v = item.partition("=")
            k = k.strip()
            if not sep or k not in _DRIVE_KEYS:
                raise UsageError(
                    f"--drive-const: cannot read {item!r}; write KEY=VALUE with KEY one of {', '.join(_DRIVE_KEYS)}, "
                    "e.g. --drive-const frequency=45kHz,voltage=400V,phase=90deg"
                )
            if getattr(a, k) is not None:
                raise UsageError(f"the drive {k} is given as a column (--{k}) and in --drive-const; give one")
            doc[k], options[k] = v.strip(), "--drive-const " + k
    side = dict(doc.get("sidecar") or {})
    for k in _SIDECAR_OPTIONS:
        if getattr(a, k) is not None:
            side[k] = getattr(a, k)
    if side:
        doc["sidecar"] = side
    return doc, source, options


def cmd_import(a: argparse.Namespace) -> int:
    """Run ``sgcmg import`` for parsed arguments; prints what it wrote.  Returns the exit code."""
    if a.dataset == "csv":
        return _import_csv(a)
    used = [opt for dest, (_, opt) in _CSV_OPTIONS.items() if getattr(a, dest) is not None]
    used += [f"--{k.replace('_', '-')}" for k in ("map", "drive_const", *_SIDECAR_OPTIONS) if getattr(a, k) is not None]
    if used:
        verb = "applies" if len(used) == 1 else "apply"
        raise UsageError(f"{', '.join(used)} {verb} to 'sgcmg import csv' only, not to {a.dataset}")
    from identification import emps_to_log, hsm150_to_log

    convert = {"emps": emps_to_log, "hsm150": hsm150_to_log}[a.dataset]
    os.makedirs(a.out, exist_ok=True)
    for f in a.files:
        lg = convert(f, os.path.join(a.out, Path(f).stem), overwrite=a.overwrite)
        kind = "closed loop" if lg.closed_loop else "open loop"
        print(
            f"wrote {lg.path} ({lg.n_samples} samples, {lg.axis} axis, {kind}"
            + (f", disturbance {lg.metadata.get('disturbance')}" if lg.closed_loop else "")
            + ")"
        )
    return 0


def _import_csv(a: argparse.Namespace) -> int:
    from identification import CsvMapping, csv_to_log

    doc, source, options = csv_mapping_document(a)
    mapping = CsvMapping.from_dict(doc, source=source, options=options)
    os.makedirs(a.out, exist_ok=True)
    for f in a.files:
        done = csv_to_log(f, os.path.join(a.out, Path(f).stem), mapping, overwrite=a.overwrite)
        print(f"{f}:")
        for s in done.assumptions:
            print(f"  {s}")
        for lg in done.logs:
            print(f"wrote {lg.path} ({lg.n_samples} samples, {lg.duration:g} s, columns {', '.join(lg.columns)})")
        print(f"wrote {done.report_path} (the import report)")
    return 0
