"""Issue 17: fits of logs measured through the stand's 66 Hz mount, with and without the mount model.

Logs: ``benchmarks/mount_logs/`` (made by ``sgcmg synthesize`` from the ``*_exp.json`` beside them
and ``data/params_true.json``: 0.8 s each, 4000 rpm with phase steps +90 -> -90 -> +45 deg and
5000 rpm with a reversal +90 -> -90 deg, 45 kHz drive; mount 66 Hz, damping 0.05, gain 0.1).  Five friction
parameters free (sigma0, sigma1, F_S, F_C, omega_s), started at the paper's values (10-25 % from
the truth), preload fixed at its true value; with the mount model its frequency, damping and gain
are free too, started at 63 Hz, 0.1, 0.05.  Case "clean": two bundled clean logs (no mount), the
same five parameters, to see the diagnostics stay silent after a real fit.

    nice -n 10 python benchmarks/mount_fit.py [--cases no_mount,mount,clean] [--record NAME]

Writes ``benchmarks/results/NAME.json`` (default mount_fit) atomically after each case and skips
cases already there (delete the file, or a case's entry, to redo it).  Cases run in parallel
processes need a record each.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import time

import numpy as np

import sgcmg_jax as sj
from identification import FitOptions, SGCMGFitModel, fit, load_logs, result_document

REPO = pathlib.Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
MOUNT_LOGS = [REPO / "benchmarks" / "mount_logs" / f"{n}.csv" for n in ("steps_4000_mount66", "reversal_5000_mount66")]
CLEAN_LOGS = [REPO / "data" / "logs" / f"{n}.csv" for n in ("reversal_4500", "speed_step_4500")]
FREE = ["friction.sigma0", "friction.sigma1", "friction.F_S", "friction.F_C", "friction.omega_s"]
MOUNT_TRUTH = {"mount.resonance_Hz": 66.0, "mount.damping_ratio": 0.05, "mount.gain": 0.1}
MOUNT_START = {"resonance_Hz": 63.0, "damping_ratio": 0.1, "gain": 0.05}


def _case(name: str) -> dict:
    truth = sj.load_params(REPO / "data" / "params_true.json", sj.paper_params())
    start = sj.paper_params()
    base = sj.set_params(start, {"bearing.preload": float(sj.get_param(truth, "bearing.preload"))})
    mount = name == "mount"
    model = SGCMGFitModel(mount=mount, mount_start=MOUNT_START if mount else None)
    free = FREE + (list(MOUNT_TRUTH) if mount else [])
    logs = load_logs([str(p) for p in (CLEAN_LOGS if name == "clean" else MOUNT_LOGS)])
    t0 = time.perf_counter()
    res = fit(logs, free, base=base, model=model, options=FitOptions(progress=False))
    wall = time.perf_counter() - t0
    doc = result_document(res)
    true_vals = {n: float(sj.get_param(truth, n)) for n in FREE}
    if mount:
        true_vals.update(MOUNT_TRUTH)
    rows = {}
    for i, n in enumerate(res.names):
        lo, hi = (float(v) for v in res.ci95[i])
        t = true_vals[n]
        rows[n] = dict(
            truth=t,
            start=float(res.start[n]),
            value=float(res.values[i]),
            stderr=float(res.stderr[i]),
            ci95=[lo, hi],
            rel_error=float(res.values[i] / t - 1.0),
            covers=bool(lo <= t <= hi),
        )
    friction = [rows[n] for n in FREE]
    diag = doc["diagnostics"]
    return dict(
        logs=[str(p.relative_to(REPO)) for p in (CLEAN_LOGS if name == "clean" else MOUNT_LOGS)],
        parameters=rows,
        worst_friction_rel_error=max(abs(r["rel_error"]) for r in friction),
        friction_intervals_covering=sum(r["covers"] for r in friction),
        iterations=res.iterations,
        status=doc["status"],
        status_detail=doc["status_detail"],
        verdict=diag["verdict"],
        findings=[f["message"] + " -> " + f["fix"] for f in diag["findings"]],
        per_log=[
            {k: e[k] for k in ("log", "residual_std", "noise_floor", "std_over_floor", "autocorrelation_time", "white")}
            | dict(
                ljung_box_p=e["ljung_box"]["p_value"],
                peaks=[
                    {k: p[k] for k in ("frequency_Hz", "power_ratio", "variance_share", "relevant")} for p in e["peaks"]
                ],
            )
            for e in diag["logs"]
        ],
        intervals=diag["intervals"],
        error_bar_inflation=doc["identifiability"]["error_bar_inflation"],
        wall_time_s=wall,
        table=res.table(),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="no_mount,mount,clean")
    ap.add_argument("--record", default="mount_fit")
    a = ap.parse_args()
    OUT = RESULTS / f"{a.record}.json"
    record = json.loads(OUT.read_text()) if OUT.exists() else {}
    record["machine"] = dict(platform=platform.platform(), python=platform.python_version(), sgcmg_jax=sj.__version__)
    for name in a.cases.split(","):
        if name in record.get("cases", {}):
            print(f"{name}: in the record, skipped")
            continue
        print(f"{name}: fitting ...", flush=True)
        out = _case(name)
        record.setdefault("cases", {})[name] = out
        OUT.parent.mkdir(parents=True, exist_ok=True)
        sj.atomic_write_text(OUT, json.dumps(record, indent=2, default=_num) + "\n")
        print(out["table"], flush=True)
        print(f"{name}: {out['wall_time_s']:.0f} s", flush=True)


def _num(o):
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(type(o))


if __name__ == "__main__":
    main()
