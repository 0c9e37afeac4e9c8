"""Levenberg-Marquardt (optimistix) vs Adam (optax) on the same fit, side by side in one run.

Problem: three synthetic, noise-free logs of 0.3 s (4000 rpm, 6000 rpm, a phase reversal at 41 kHz
and 5000 rpm), six free parameters (sigma0, sigma1, F_S, F_C, omega_s, preload) started +-50 % from
the truth.  Usage: python benchmarks/fit_methods.py [--adam-steps 600]; writes
benchmarks/results/fit_methods.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import jax  # noqa: E402
from test_fit import TRUTH, _make_logs, _start  # noqa: E402  (the test's scenario, not a copy)

import identification as idn  # noqa: E402
import sgcmg_jax as sj  # noqa: E402


def run(method, logs, iterations, lr):
    t0 = time.perf_counter()
    res = idn.fit(
        logs,
        list(TRUTH),
        start=_start(),
        options=idn.FitOptions(
            method=method,
            max_iterations=iterations,
            progress=False,
            adam_learning_rate=lr,
            checkpoint_every=5 if method == "lm" else 50,
        ),
    )
    wall = time.perf_counter() - t0
    errs = {n: float(v / TRUTH[n.split(".")[1]] - 1) for n, v in zip(res.names, res.values)}
    return dict(
        method=method,
        iterations=res.iterations,
        wall_s=wall,
        final_cost=res.cost,
        converged=res.converged,
        max_rel_error=max(abs(e) for e in errs.values()),
        rel_errors=errs,
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--adam-steps", type=int, default=600)
    ap.add_argument("--lr", type=float, default=0.05)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        logs = _make_logs(pathlib.Path(d), 0.3)
        rows = [run("lm", logs, 40, a.lr), run("adam", logs, a.adam_steps, a.lr)]
    for r in rows:
        print(
            f"{r['method']:>5}: {r['iterations']:4d} iterations, {r['wall_s']:7.1f} s, cost {r['final_cost']:.3g}, "
            f"max relative parameter error {r['max_rel_error']:.2e}"
        )
    doc = dict(
        date=datetime.datetime.now().isoformat(timespec="seconds"),
        machine=platform.platform(),
        cpus=os.cpu_count(),
        jax=jax.__version__,
        rows=rows,
    )
    out = HERE / "results" / "fit_methods.json"
    sj.atomic_write_text(out, json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
