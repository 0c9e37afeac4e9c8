"""Which solver should ``sj.sweep`` use by default: Tsit5 1e-8 against Dopri8 (issue 28.2)?

    python benchmarks/sweep_solver.py [--points 64] [--duration 0.5] [--repeats 5]
        [--dopri8-rtols 5e-9,7e-9,1e-8] [--subset 8]

``sj.sweep`` over ``--points`` flywheel speeds 1000..6000 rpm (``benchmarks/run.py``'s sweep range)
from the steady orbit, ``--duration`` s at 1 kHz outputs, ``t_stable`` half way, under the CPU
default layout (point after point, chunks of 64, ``engine="lean"``).  Rows: Tsit5 at rtol = atol
= 1e-8 and Dopri8 at ``--dopri8-rtols`` (atol = rtol), each given explicitly (``solver=``,
``rtol=``, ``atol=``, ``engine="lean"``) so that the measurement does not depend on today's
default.  Each row compiled first, then ``--repeats`` rounds that time every row once in turn
(interleaved: a load change on the shared machine hits all alike); median CPU (process) and wall
seconds.

Accuracy, against a tight reference (Dopri8, rtol = atol = 1e-12, ``engine="diffrax"``):

- every figure of the table (``FIGURE_COLUMNS``) at every point: the absolute error relative to
  the column's scale (max |reference| over the points), median and max over the points;
- the gimbal rate and rocking angles on ``--subset`` points spread over the range:
  ``sj.simulate`` with each row's settings against the reference's (``convergence.errors``:
  max over the output grid, relative to the signal's max), median and max over the subset.

Lean against diffrax: every row once more with ``engine="diffrax"`` (same solver, tolerances
and layout): step counts, the largest figure difference (relative to the column's scale) and the
diffrax rows' own errors against the reference (the lean loop is correct where its errors match).

Passing: the Dopri8 rows whose median *and* max errors of every figure and of the rate and
rocking are no worse than Tsit5 1e-8's (within 10% where both are at rounding level, below 1e-12
of the scale); the loosest of them with its CPU speed-up.  Last, ``sj.sweep`` with no solver
option (its default): its ``info`` and which row's table it equals bitwise.  Writes ``benchmarks/results/sweep_solver.json``
atomically and prints the tables.  The machine is recorded; on the shared 2-core machine the CPU
times are the steadier figure.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import _common as C  # noqa: E402
import convergence  # noqa: E402
import diffrax  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402

import sgcmg_jax as sj  # noqa: E402

FIGURE_COLUMNS = sj.SweepResult.figure_columns  # the table's figure columns

RESULT = C.RESULTS / "sweep_solver.json"
TSIT5_RTOL = 1e-8
REF_RTOL = 1e-12
ROUNDING = 1e-12  # errors below this fraction of the scale count as equal (rounding level)


def settings(solver: str, rtol: float, engine: str = "lean") -> dict:
    return dict(solver=getattr(diffrax, solver)(), rtol=rtol, atol=rtol, engine=engine)


def run_sweep(speeds, ts, duration, kw):
    return sj.sweep(sj.paper_params(), None, speeds, ts=ts, t_stable=duration / 2, progress=False, **kw)


def simulate_subset(speeds, ts, kw):
    p = sj.paper_params()

    @jax.jit
    def one(rpm):
        inp = sj.Inputs.constant(rpm)
        return sj.simulate(p, inp, ts, y0=sj.steady_initial_state(p, inp), throw=False, **kw).ys

    return np.stack([np.asarray(one(float(r))) for r in speeds])


def figure_errors(table, ref) -> dict:
    out = {}
    for col in FIGURE_COLUMNS:
        scale = float(np.max(np.abs(ref[col])))
        e = np.abs(np.asarray(table[col]) - np.asarray(ref[col])) / max(scale, 1e-300)
        out[col] = dict(median=float(np.median(e)), max=float(np.max(e)), scale=scale)
    return out


def no_worse(a: float, b: float) -> bool:
    """a no worse than b (errors relative to a scale)."""
    return a <= b * 1.1 if max(a, b) < ROUNDING else a <= b


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--points", type=int, default=64)
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--dopri8-rtols", default="5e-9,7e-9,1e-8")
    ap.add_argument("--subset", type=int, default=8)
    a = ap.parse_args(argv)
    speeds = np.linspace(1000.0, 6000.0, a.points)
    ts = C.ts_grid(a.duration)
    rtols = [float(r) for r in a.dopri8_rtols.split(",")]
    rows = {f"Tsit5 {TSIT5_RTOL:g}": settings("Tsit5", TSIT5_RTOL)}
    rows.update({f"Dopri8 {r:g}": settings("Dopri8", r) for r in rtols})
    base = f"Tsit5 {TSIT5_RTOL:g}"

    print(f"reference: Dopri8 {REF_RTOL:g}, engine diffrax, {a.points} points", flush=True)
    ref_kw = settings("Dopri8", REF_RTOL, "diffrax")
    ref = run_sweep(speeds, ts, a.duration, ref_kw)
    assert bool(ref.ok.all()), ref.describe_failures()
    sub = np.unique(np.round(np.linspace(0, a.points - 1, a.subset)).astype(int))
    ref_ys = simulate_subset(speeds[sub], ts, ref_kw)

    rec: dict = dict(
        machine=C.machine_info(),
        settings=dict(vars(a), rpm=[float(speeds[0]), float(speeds[-1])], t_stable=a.duration / 2),
        reference=dict(solver="Dopri8", rtol=REF_RTOL, atol=REF_RTOL, engine="diffrax"),
        subset_rpm=speeds[sub].tolist(),
        rows={},
    )
    results = {}
    for label, kw in rows.items():
        t0 = time.perf_counter()
        res = run_sweep(speeds, ts, a.duration, kw)
        results[label] = res
        first = time.perf_counter() - t0
        ys = simulate_subset(speeds[sub], ts, kw)
        errs = [convergence.errors(y, r) for y, r in zip(ys, ref_ys)]
        rec["rows"][label] = dict(
            solver=type(kw["solver"]).__name__,
            rtol=kw["rtol"],
            atol=kw["atol"],
            engine=kw["engine"],
            info_engine=res.info["engine"],
            vectorise=res.info["vectorise"],
            devices=res.info["devices"],
            ok=bool(res.ok.all()),
            first_call_s=first,
            steps=int(res.table["num_steps"].sum()),
            rejected=int(res.table["num_rejected_steps"].sum()),
            figures=figure_errors(res.table, ref.table),
            gimbal_rate_err_rel=dict(
                median=float(np.median([e["gimbal_rate_err_rel"] for e in errs])),
                max=float(np.max([e["gimbal_rate_err_rel"] for e in errs])),
            ),
            rocking_err_rel=dict(
                median=float(np.median([e["rocking_err_rel"] for e in errs])),
                max=float(np.max([e["rocking_err_rel"] for e in errs])),
            ),
            cpu_s=[],
            wall_s=[],
        )
        print(f"  {label}: compiled and ran in {first:.1f} s", flush=True)
    for _ in range(a.repeats):
        for label, kw in rows.items():
            c0, w0 = time.process_time(), time.perf_counter()
            run_sweep(speeds, ts, a.duration, kw)
            rec["rows"][label]["cpu_s"].append(time.process_time() - c0)
            rec["rows"][label]["wall_s"].append(time.perf_counter() - w0)
    for row in rec["rows"].values():
        row["cpu_median_s"] = float(np.median(row["cpu_s"]))
        row["wall_median_s"] = float(np.median(row["wall_s"]))
    b = rec["rows"][base]
    for label, row in rec["rows"].items():
        row["cpu_speedup_vs_tsit5"] = b["cpu_median_s"] / row["cpu_median_s"]
        row["wall_speedup_vs_tsit5"] = b["wall_median_s"] / row["wall_median_s"]
        checks = {
            f"{col} {q}": no_worse(row["figures"][col][q], b["figures"][col][q])
            for col in FIGURE_COLUMNS
            for q in ("median", "max")
        }
        for sig in ("gimbal_rate_err_rel", "rocking_err_rel"):
            for q in ("median", "max"):
                checks[f"{sig} {q}"] = no_worse(row[sig][q], b[sig][q])
        row["worse_than_tsit5"] = [k for k, v in checks.items() if not v]

    # lean against diffrax at the same settings (Tsit5 as the control: the lean loop's sums round
    # differently from diffrax's tensordot, so a step near the acceptance threshold can go either way)
    rec["lean_vs_diffrax"] = {}
    for label, kw in rows.items():
        dkw = dict(kw, engine="diffrax")
        d = run_sweep(speeds, ts, a.duration, dkw)
        lean = results[label]
        derrs = [convergence.errors(y, r) for y, r in zip(simulate_subset(speeds[sub], ts, dkw), ref_ys)]
        rec["lean_vs_diffrax"][label] = dict(
            diffrax_info_engine=d.info["engine"],
            points=a.points,
            steps_equal_points=int(np.sum(d.table["num_steps"] == lean.table["num_steps"])),
            steps_max_abs_diff=int(np.max(np.abs(d.table["num_steps"] - lean.table["num_steps"]))),
            steps_lean=int(lean.table["num_steps"].sum()),
            steps_diffrax=int(d.table["num_steps"].sum()),
            max_figure_diff_rel_scale={
                col: float(
                    np.max(np.abs(np.asarray(d.table[col]) - np.asarray(lean.table[col])))
                    / max(float(np.max(np.abs(ref.table[col]))), 1e-300)
                )
                for col in FIGURE_COLUMNS
            },
            diffrax_figures=figure_errors(d.table, ref.table),
            diffrax_gimbal_rate_err_rel=dict(
                median=float(np.median([e["gimbal_rate_err_rel"] for e in derrs])),
                max=float(np.max([e["gimbal_rate_err_rel"] for e in derrs])),
            ),
        )

    # what sweep runs where the user chooses nothing (its default): the same table as which row?
    default = run_sweep(speeds, ts, a.duration, {})
    rec["default"] = dict(
        info={k: default.info[k] for k in ("solver", "rtol", "atol", "engine", "vectorise", "devices")},
        equals_row=[
            label
            for label, res in results.items()
            if all(np.array_equal(default.table[k], res.table[k], equal_nan=True) for k in default.table)
        ],
    )

    passing = [
        (row["rtol"], label)
        for label, row in rec["rows"].items()
        if row["solver"] == "Dopri8" and not row["worse_than_tsit5"]
    ]
    rec["passing"] = [label for _, label in sorted(passing)]
    pick = max(passing)[1] if passing else None
    rec["loosest_passing"] = (
        None if pick is None else dict(label=pick, cpu_speedup=rec["rows"][pick]["cpu_speedup_vs_tsit5"])
    )
    sj.atomic_write_json(RESULT, rec)

    cols = FIGURE_COLUMNS
    print(
        f"\n{'row':14s} {'cpu s':>7s} {'x cpu':>6s} {'wall s':>7s} {'steps':>8s} {'rate med':>9s} {'rate max':>9s} {'rock med':>9s}"
    )
    for label, row in rec["rows"].items():
        print(
            f"{label:14s} {row['cpu_median_s']:7.3f} {row['cpu_speedup_vs_tsit5']:6.2f} {row['wall_median_s']:7.3f} "
            f"{row['steps']:8d} {row['gimbal_rate_err_rel']['median']:9.2e} {row['gimbal_rate_err_rel']['max']:9.2e} "
            f"{row['rocking_err_rel']['median']:9.2e}"
        )
    print("\nfigure errors / column scale, median (max) over the points")
    print(f"{'figure':32s} " + " ".join(f"{lab:>22s}" for lab in rec["rows"]))
    for col in cols:
        print(
            f"{col:32s} "
            + " ".join(
                f"{row['figures'][col]['median']:10.2e} ({row['figures'][col]['max']:8.2e})"
                for row in rec["rows"].values()
            )
        )
    for label, row in rec["rows"].items():
        print(f"{label}: worse than Tsit5 in {row['worse_than_tsit5'] or 'nothing'}")
    for label, lv in rec["lean_vs_diffrax"].items():
        worst = max(lv["max_figure_diff_rel_scale"].values())
        print(
            f"lean vs diffrax, {label}: equal steps at {lv['steps_equal_points']}/{lv['points']} points "
            f"(at most {lv['steps_max_abs_diff']} apart; total {lv['steps_lean']} vs {lv['steps_diffrax']}), "
            f"largest figure difference {worst:.1e} of its scale; diffrax's rate error median "
            f"{lv['diffrax_gimbal_rate_err_rel']['median']:.2e} (lean "
            f"{rec['rows'][label]['gimbal_rate_err_rel']['median']:.2e})"
        )
        for col in FIGURE_COLUMNS:
            e_d, e_l = lv["diffrax_figures"][col], rec["rows"][label]["figures"][col]
            print(
                f"    {col:32s} diffrax {e_d['median']:.2e} ({e_d['max']:.2e})  lean {e_l['median']:.2e} ({e_l['max']:.2e})"
            )
    print(f"passing: {rec['passing']}; loosest: {rec['loosest_passing']}")
    print(f"sweep's default: {rec['default']['info']}, the table of {rec['default']['equals_row'] or 'no row'}")
    print(f"wrote {RESULT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
