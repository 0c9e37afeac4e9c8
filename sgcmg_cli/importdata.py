"""``sgcmg import``: convert a public measured data set (EMPS, HSM150) into axis logs."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "import",
        help="convert EMPS or HSM150 .mat files into axis-log/1 logs (then: sgcmg fit DIR)",
        description="Convert measured data sets into the project's axis log format (docs/log_format.md, "
        "'Axis logs'): EMPS (DATA_EMPS*.mat: a linear axis in a position loop) and HSM150 (idf_*.mat: a rotary "
        "servo driven by torque steps). The .mat files are only read; logs are written atomically as "
        "OUT/<file stem>.csv + .json, and an existing log is never replaced without --overwrite.",
    )
    p.add_argument("dataset", choices=["emps", "hsm150"])
    p.add_argument("files", nargs="+", metavar="MAT", help=".mat files of the data set")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true", help="replace existing logs of the same name")
    p.set_defaults(func=cmd_import)
    return p


def cmd_import(a: argparse.Namespace) -> int:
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
