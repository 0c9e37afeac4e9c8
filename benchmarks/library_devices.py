"""A notebook's sweep and fit on one CPU device vs one per core (``import sgcmg_jax``'s default).

    python benchmarks/library_devices.py [--rounds 3] [--points 16] [--duration 0.3]

What a notebook user runs, as library calls in a fresh process per case (the device count is fixed
when JAX starts): notebook 03's speed sweep (``sj.sweep`` of ``--points`` flywheel speeds
1000..6000 rpm x ``--duration`` s, 2 kHz output, one chunk) and notebook 02's small fit
(``identification.fit`` of ``constant_rate_4000`` and ``reversal_4500`` cut to 0.6 s, the six default
free parameters, 3 iterations).  Each is called twice in the process: the first call includes
compiling, the second reuses the compiled programs where the call allows it (the figure "warm").
Two ways: ``SGCMG_DEVICES=1`` (JAX's single device: what a library user got before the import arranged
the devices) and the default (one device per core).  The ways alternate within each round (the
machine may be shared: interleaving keeps drifting load out of the comparison); the summary takes
the best of the rounds; each call's process CPU seconds (all threads) are kept beside its wall
time (CPU above wall: more than one core worked).  No persistent compilation cache (the library does not turn it on).

Writes ``benchmarks/results/library_devices.json`` (every run, the load average before each, and the
best per way).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
OUT = HERE / "results" / "library_devices.json"
WAYS = {"one_device": {"SGCMG_DEVICES": "1"}, "one_per_core": {}}

CHILD = r"""
import dataclasses, json, pathlib, sys, time
t_import = time.perf_counter()
import numpy as np
import sgcmg_jax as sj
import identification as idn
import jax
t_import = time.perf_counter() - t_import
points, duration = int(sys.argv[1]), float(sys.argv[2])
out = dict(devices=jax.device_count(), settings=str(sj.runtime_settings()), import_s=round(t_import, 3))

# notebook 03's sweep (its first cell's settings, sized by the arguments)
P = sj.paper_params()
ts = np.round(np.arange(0.0, duration + 5e-4 / 2, 5e-4), 10)
speeds = np.linspace(1000.0, 6000.0, points)
for key in ("sweep_first", "sweep_warm"):
    t0, c0 = time.perf_counter(), time.process_time()
    res = sj.sweep(P, lambda rpm: sj.Inputs.constant(rpm), speeds, ts=ts, t_stable=duration / 2,
                   chunk_size=points, progress=False)
    out[key + "_s"] = round(time.perf_counter() - t0, 3)
    out[key + "_cpu_s"] = round(time.process_time() - c0, 3)
out["sweep_ok"] = int(np.asarray(res.table["ok"]).sum())
out["sweep_devices"] = res.info["devices"]

# notebook 02's small fit (SGCMG_NOTEBOOK_SMALL=1)
def head(log, t_end):
    keep = np.asarray(log.t) <= log.t[0] + t_end + 1e-9
    fields = ("t", "theta", "flywheel_speed_rpm", "drive_frequency_Hz", "drive_voltage_V", "drive_phase_rad",
              "gimbal_rate", "reference_rate", "theta_counts")
    return dataclasses.replace(log, **{f: getattr(log, f)[keep] for f in fields if getattr(log, f) is not None})

logs = idn.load_logs([pathlib.Path("data/logs") / f"{n}.csv" for n in ("constant_rate_4000", "reversal_4500")])
logs = [head(lg, 0.6) for lg in logs]
free = ["sigma0", "sigma1", "F_S", "F_C", "omega_s", "preload"]
for key in ("fit_first", "fit_warm"):
    t0, c0 = time.perf_counter(), time.process_time()
    fit = idn.fit(logs, free, options=idn.FitOptions(max_iterations=3, progress=False))
    out[key + "_s"] = round(time.perf_counter() - t0, 3)
    out[key + "_cpu_s"] = round(time.process_time() - c0, 3)
out["fit_cost"] = float(fit.cost)
print("RESULT " + json.dumps(out))
"""


def _run(way: str, points: int, duration: float) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES", "SGCMG_DEVICES")}
    env.update(JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO), **WAYS[way])
    load = os.getloadavg()[0]  # the 1-minute load average: how busy the machine was
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(points), str(duration)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=3600,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{way}: the child failed:\n{proc.stderr[-3000:]}")
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return dict(
        way=way,
        load_1min_before=round(load, 2),
        load_1min_after=round(os.getloadavg()[0], 2),
        **json.loads(line[len("RESULT ") :]),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description="A notebook's sweep and fit on one CPU device vs one per core.")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--duration", type=float, default=0.3)
    ap.add_argument(
        "--record", default="", help="where to write the record (default benchmarks/results/library_devices.json)"
    )
    a = ap.parse_args()
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    runs = []
    for r in range(a.rounds):
        for way in WAYS:
            got = _run(way, a.points, a.duration)
            got["round"] = r
            runs.append(got)
            print(json.dumps(got), flush=True)
    keys = ("sweep_first_s", "sweep_warm_s", "fit_first_s", "fit_warm_s")
    best = {w: {k: min(x[k] for x in runs if x["way"] == w) for k in keys} for w in WAYS}
    record = dict(
        commit=commit,
        cores=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        points=a.points,
        duration_s=a.duration,
        rounds=a.rounds,
        best=best,
        runs=runs,
        measured=time.strftime("%Y-%m-%d %H:%M:%S"),
    )
    out = pathlib.Path(a.record) if a.record else OUT
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(best, indent=2))


if __name__ == "__main__":
    main()
