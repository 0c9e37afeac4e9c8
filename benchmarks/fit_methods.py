"""Levenberg-Marquardt (optimistix), L-BFGS and Adam (optax) on the same fit, side by side.

Problem (the scenario of ``tests/test_fit.py``, imported, not copied): three synthetic, noise-free
gimbal logs (4000 rpm, 6000 rpm, a phase reversal at 41 kHz and 5000 rpm), six free parameters
(sigma0, sigma1, F_S, F_C, omega_s, preload) started +-50 % from the truth; every method gets the
same logs, start, stages and residuals.  Per method: iterations, Jacobian (LM) or value-and-gradient
(L-BFGS, Adam) evaluations, wall time, final cost, worst parameter error.  At LM's solution the
condition numbers of the Gauss-Newton Hessian J^T J in the fitted variables u, plain and with its
diagonal scaled out (the best a diagonal preconditioner such as Adam's can do), explain Adam.

Usage::

    python benchmarks/fit_methods.py            # the issue's size: 0.3 s logs; ~1 h on 2 cores
    python benchmarks/fit_methods.py --quick    # a smoke run: 0.2 s logs, a few iterations
    python benchmarks/fit_methods.py --devices 2   # the logs dealt over 2 CPU devices (both cores)

Writes ``benchmarks/results/fit_methods.json`` (``fit_methods_quick.json`` with ``--quick``)
atomically after each method; a rerun with the same settings keeps the rows already there
(``--fresh`` discards them), so a killed run resumes at the next method, and methods may be run
one at a time (``--methods lbfgs``); each row records its commit.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import signal
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import jax  # noqa: E402
from _devices import cpu_devices_from_argv  # noqa: E402

cpu_devices_from_argv()  # before jax's first use

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from test_fit import TRUTH, _make_logs, _start  # noqa: E402  (the test's scenario, not a copy)

import identification as idn  # noqa: E402
import sgcmg_jax as sj  # noqa: E402

SIZES = {
    # duration of each log (s), iteration budgets, chunk sizes (LM's default chunk: 5)
    "full": dict(duration=0.3, lm=40, lbfgs=120, adam=150, lbfgs_chunk=5, adam_chunk=25),
    "quick": dict(duration=0.2, lm=4, lbfgs=6, adam=4, lbfgs_chunk=3, adam_chunk=2),
}
ADAM_LR = (0.05, 5e-4)  # Adam's step size, decayed exponentially from the first to the second


def _options(method, size):
    kw = dict(method=method, max_iterations=size[method], progress=False)
    if method == "lbfgs":
        kw["checkpoint_every"] = size["lbfgs_chunk"]
    if method == "adam":
        kw.update(
            checkpoint_every=size["adam_chunk"], adam_learning_rate=ADAM_LR[0], adam_final_learning_rate=ADAM_LR[1]
        )
    return idn.FitOptions(**kw)


def _conditioning(res) -> dict:
    """Condition numbers of J^T J at the solution, J the Jacobian of the residuals in u (the
    fitted, transformed variables, nuisances included)."""
    jac = np.asarray(jax.jacfwd(res.rebuild_problem().residuals_u)(jnp.asarray(res.u)))
    h = jac.T @ jac
    d = 1.0 / np.sqrt(np.diag(h))
    return dict(cond_JTJ=float(np.linalg.cond(h)), cond_JTJ_diagonal_scaled=float(np.linalg.cond(h * np.outer(d, d))))


class _Deadline(Exception):
    pass


def _alarm(signum, frame):
    raise _Deadline


def run(method, logs, size, deadline=None) -> dict | None:
    """One fit.  ``deadline`` (a Unix time): a fit still running then is stopped, and its row is
    made from its last checkpoint (written after every chunk), marked ``stopped_at_deadline``."""
    load0 = os.getloadavg()[0]
    options = _options(method, size)
    ckpt = pathlib.Path(tempfile.mkdtemp()) / "checkpoint.json"
    stopped = False
    t0, c0 = time.perf_counter(), time.process_time()
    if deadline is not None:
        signal.signal(signal.SIGALRM, _alarm)
        signal.alarm(max(1, int(deadline - time.time())))
    try:
        res = idn.fit(logs, list(TRUTH), start=_start(), options=options, checkpoint=ckpt)
    except _Deadline:
        stopped = True
    finally:
        signal.alarm(0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if stopped and not ckpt.exists():
        print(f"{method}: stopped at the deadline before its first checkpoint; nothing recorded")
        return None
    if stopped:
        # no iterations left: the resumed fit only makes the result at the checkpointed point
        done = json.loads(ckpt.read_text(encoding="utf-8"))["iterations"]
        options = options.replace(max_iterations=done)
        res = idn.fit(logs, list(TRUTH), start=_start(), options=options, checkpoint=ckpt, resume=True)
    errs = {n: float(v / TRUTH[n.split(".")[1]] - 1) for n, v in zip(res.names, res.values)}
    row = dict(
        method=method,
        iterations=res.iterations,
        evaluations=res.evaluations,
        evaluation_kind="Jacobian (forward mode)" if method == "lm" else "value and gradient (reverse mode)",
        wall_s=wall,
        cpu_s=cpu,  # process time, all threads: the shared machine's load moves wall time, less this
        stopped_at_deadline=stopped,
        setup_s=res.compile_time_s,
        final_cost=res.cost,
        start_cost=res.history[0],
        converged=res.converged,
        max_rel_error=max(abs(e) for e in errs.values()),
        rel_errors=errs,
        cost_history=res.history,
        load_average_before_after=[load0, os.getloadavg()[0]],
    )
    if method == "lm":
        row.update(_conditioning(res))
    return row


def _commit():
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=HERE, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def _print(rows):
    print("| method | iterations | evaluations | wall (s) | final cost | worst parameter error | converged |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['method']} | {r['iterations']} | {r['evaluations']} {r['evaluation_kind']} | {r['wall_s']:.0f} | "
            f"{r['final_cost']:.3g} | {r['max_rel_error']:.2e} | {r['converged']} |"
        )


def _row_options(method, size) -> dict:
    out = dict(max_iterations=size[method])
    if method != "lm":
        out["checkpoint_every"] = size[f"{method}_chunk"]
    if method == "adam":
        out["adam_learning_rate"] = list(ADAM_LR)
    return out


def _recorded(out, problem, size) -> dict | None:
    """The record in ``out`` if it is of this problem, with only the rows run at today's settings."""
    if not out.exists():
        return None
    doc = json.loads(out.read_text(encoding="utf-8"))
    settings = doc.get("settings") or {}
    if {k: settings.get(k) for k in problem} != problem:
        return None
    doc["rows"] = [r for r in doc["rows"] if r.get("options") == _row_options(r["method"], size)]
    return doc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="a smoke run (0.2 s logs, a few iterations)")
    ap.add_argument("--methods", default="lm,lbfgs,adam", help="comma-separated, in this order")
    ap.add_argument("--fresh", action="store_true", help="discard rows already recorded")
    ap.add_argument("--devices", type=int, default=1, help="CPU devices each fit's logs are dealt over (default 1)")
    ap.add_argument(
        "--deadline", help="UTC time HH:MM: a fit still running then stops and is recorded from its checkpoint"
    )
    a = ap.parse_args(argv)
    name = "quick" if a.quick else "full"
    size = SIZES[name]
    out = HERE / "results" / ("fit_methods_quick.json" if a.quick else "fit_methods.json")
    problem = dict(duration=size["duration"], free=list(TRUTH), start="test_fit._start")
    doc = None if a.fresh else _recorded(out, problem, size)
    if doc is None:
        doc = dict(rows=[])
        if out.exists() and not a.quick:  # the record from before L-BFGS: LM and Adam, 2026-12-12
            prev = json.loads(out.read_text(encoding="utf-8"))
            doc["previous_record"] = prev.get("previous_record") if "settings" in prev else prev
    # the settings the rows were run at (a record kept from an older run may carry older budgets)
    doc["settings"] = dict(problem, size=name, **{k: v for k, v in size.items() if k != "duration"})
    doc["settings"]["adam_learning_rate"] = list(ADAM_LR)
    doc.update(
        command="python benchmarks/fit_methods.py" + (" --quick" if a.quick else "") + f" --devices {a.devices}",
        devices=len(jax.devices()),
        machine=platform.platform(),
        cpus=os.cpu_count(),
        jax=jax.__version__,
    )
    commit = _commit()
    deadline = None
    if a.deadline:
        hh, mm = map(int, a.deadline.split(":"))
        now = datetime.datetime.now(datetime.UTC)
        deadline = now.replace(hour=hh, minute=mm, second=0, microsecond=0).timestamp()
    done = {r["method"] for r in doc["rows"]}
    with tempfile.TemporaryDirectory() as d:
        logs = _make_logs(pathlib.Path(d), size["duration"])
        for method in a.methods.split(","):
            if method in done:
                print(f"{method}: recorded already (--fresh to rerun)")
                continue
            row = run(method, logs, size, deadline)
            if row is None:
                continue
            row.update(
                date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                commit=commit,  # rows may come from separate runs (--methods)
                options=_row_options(method, size),
            )
            # another run (--methods) may have written rows meanwhile: keep them
            now = (None if a.fresh else _recorded(out, problem, size)) or doc
            doc["rows"] = [r for r in now["rows"] if r["method"] != method] + [row]
            sj.atomic_write_text(out, json.dumps(doc, indent=2) + "\n")
            print(f"{method}: done, wrote {out}", flush=True)
    _print(doc["rows"])


if __name__ == "__main__":
    main()
