#!/usr/bin/env python
"""Convergence study behind the default solver and tolerance of ``sgcmg_jax.simulate``.

Case: the coupled model (default parameters, ``Inputs.constant(4500.0)`` rpm, start at rest),
1.0 s (0.3 s with ``--quick``), outputs at 1 kHz.

1. Reference.  scipy ``solve_ivp`` DOP853 (rtol 1e-12, atol 1e-15) on the independent NumPy vector
   field of ``tests/reference.py``, and ``sj.simulate`` with Dopri8 at rtol = atol = 1e-12 (scaled
   state).  The two share no code; their difference is the floor below which an error figure is
   not resolved.  Errors of the diffrax runs are measured against the diffrax reference (same
   vector field, so only the integration error is seen), errors of the NumPy runs against the
   scipy reference; the JSON has every run against both.
2. Adaptive diffrax solvers Tsit5, Dopri5, Dopri8 at rtol = atol = 1e-6 ... 1e-10: accepted and
   rejected steps, right-hand-side evaluations, wall time per simulated second (after compile,
   median of 3 runs, ``jax.block_until_ready``), compile time (first call minus the median run),
   gimbal-rate and rocking-angle errors.
3. Fixed-step classical RK4 (the paper's integrator) at dt = 1e-4 s (the paper's step) and 1e-5 s:
   through ``sj.simulate(adaptive=False)`` with an RK4 Butcher tableau (diffrax ships no RK4
   class), and as a plain NumPy RK4 loop on the reference vector field (the two must agree: same
   discrete map, different code).

Writes ``benchmarks/results/convergence.json`` (machine info and every figure) and
``benchmarks/results/convergence.md`` (the table for the docs), both atomically, and prints a
recommendation: the cheapest (solver, tolerance) whose gimbal-rate error is below 1e-6 of the
rate's maximum, and whether the current default meets that.

Run: ``python benchmarks/convergence.py [--quick]``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import pathlib
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import ClassVar

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
RESULTS = HERE / "results"
sys.path.insert(0, str(REPO / "tests"))  # tests/reference.py: the independent NumPy model

import diffrax  # noqa: E402
import jax  # noqa: E402
import scipy  # noqa: E402
from reference import bearing_coefficient, coupled_rhs, default_reference_params  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import sgcmg_jax as sj  # noqa: E402  (enables float64)

RPM = 4500.0
DRIVE = (45e3, 400.0, math.pi / 2)  # Inputs.constant defaults: Table 2 (f, V0, alpha)
OUT_DT = 1e-3
TARGET_REL = 1e-6  # gimbal-rate error criterion, relative to the rate's maximum
SOLVERS = {"Tsit5": diffrax.Tsit5, "Dopri5": diffrax.Dopri5, "Dopri8": diffrax.Dopri8}
TOLERANCES = (1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
RK4_STEPS = (1e-4, 1e-5)
REPEATS = 3


class RK4(diffrax.AbstractERK):
    """Classical 4th-order Runge-Kutta (fixed steps only: no embedded error estimate)."""

    tableau: ClassVar[diffrax.ButcherTableau] = diffrax.ButcherTableau(
        c=np.array([0.5, 0.5, 1.0]),
        b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
        b_error=np.zeros(4),
        a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
    )
    interpolation_cls: ClassVar[Callable] = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        del terms
        return 4


def rhs_per_step(solver) -> tuple[int, int]:
    """(evaluations per accepted/rejected step, one-off evaluations) of an explicit RK tableau."""
    tab = solver.tableau
    stages = len(tab.c) + 1
    return (stages - 1, 1) if tab.fsal else (stages, 0)


# ------------------------------------------------------------------------------------------------
# Error measures


def errors(ys: np.ndarray, ref: np.ndarray) -> dict:
    """Gimbal rate: max abs error (rad/s) and relative to max |rate|; rocking (phi, psi): max abs
    error relative to the rocking amplitude max |phi|, |psi|; and when (output index x 1 ms) the
    worst error occurs."""
    dw = np.abs(ys[:, 5] - ref[:, 5])
    dr = np.max(np.abs(ys[:, 0:2] - ref[:, 0:2]), axis=1)
    w_err, r_err = float(dw.max()), float(dr.max())
    w_scale = float(np.max(np.abs(ref[:, 5])))
    r_scale = float(np.max(np.abs(ref[:, 0:2])))
    return dict(
        gimbal_rate_err_rad_s=w_err,
        gimbal_rate_err_rel=w_err / w_scale,
        gimbal_rate_err_at_s=float(np.argmax(dw) * OUT_DT),
        rocking_err_rad=r_err,
        rocking_err_rel=r_err / r_scale,
        rocking_err_at_s=float(np.argmax(dr) * OUT_DT),
        gimbal_angle_err_rad=float(np.max(np.abs(ys[:, 4] - ref[:, 4]))),
    )


# ------------------------------------------------------------------------------------------------
# Runs


def scipy_reference(ts: np.ndarray) -> tuple[np.ndarray, dict]:
    p = default_reference_params()
    rhs = coupled_rhs(p, bearing_coefficient(p), RPM, *DRIVE)
    t = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, float(ts[-1])), np.zeros(9), method="DOP853", t_eval=ts, rtol=1e-12, atol=1e-15)
    wall = time.perf_counter() - t
    if not sol.success:
        raise RuntimeError(f"scipy reference failed: {sol.message}")
    return sol.y.T, dict(method="scipy DOP853", rtol=1e-12, atol=1e-15, nfev=int(sol.nfev), wall_s=wall)


def timed_simulate(ts, solver, *, rtol=sj.DEFAULT_RTOL, atol=sj.DEFAULT_ATOL, repeats=REPEATS, **kw):
    """Call ``sj.simulate`` once (compile + run) and ``repeats`` more times (run)."""
    params, inputs = sj.paper_params(), sj.Inputs.constant(RPM)

    def once():
        t, c = time.perf_counter(), time.process_time()
        tr = sj.simulate(params, inputs, ts, solver=solver, rtol=rtol, atol=atol, throw=False, **kw)
        jax.block_until_ready(tr.ys)
        return tr, time.perf_counter() - t, time.process_time() - c

    tr, first, _ = once()
    timings = [once()[1:] for _ in range(repeats)]
    runs = [w for w, _ in timings]
    med = statistics.median(runs)
    cpu_med = statistics.median(c for _, c in timings)
    sim_s = float(ts[-1] - ts[0])
    info = dict(
        ok=bool(np.asarray(tr.ok)),
        accepted_steps=int(tr.num_steps),
        rejected_steps=int(tr.num_rejected_steps),
        first_call_s=first,
        compile_s=max(first - med, 0.0),
        run_s=runs,
        run_s_median=med,
        wall_s_per_simulated_s=med / sim_s,
        cpu_s_per_simulated_s=cpu_med / sim_s,
    )
    per, once_ = rhs_per_step(solver)
    info["rhs_evaluations"] = per * (info["accepted_steps"] + info["rejected_steps"]) + once_
    if not info["ok"]:
        info["failure"] = sj.describe_failure(tr, kw.get("max_steps", sj.DEFAULT_MAX_STEPS))
    return np.asarray(tr.ys), info


def numpy_rk4(ts: np.ndarray, dt: float) -> tuple[np.ndarray, dict]:
    """Classical RK4 at constant dt on the reference vector field, sampled at ts (multiples of dt)."""
    p = default_reference_params()
    rhs = coupled_rhs(p, bearing_coefficient(p), RPM, *DRIVE)

    def f(t, y):
        return np.asarray(rhs(t, y))

    stride = int(round(OUT_DT / dt))
    n_steps = stride * (len(ts) - 1)
    assert abs(stride * dt - OUT_DT) < 1e-15 and abs(n_steps * dt - ts[-1]) < 1e-12
    y = np.zeros(9)
    out = np.empty((len(ts), 9))
    out[0] = y
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(n_steps):
        t = k * dt
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if (k + 1) % stride == 0:
            out[(k + 1) // stride] = y
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ok = bool(np.all(np.isfinite(out)))
    return out, dict(
        ok=ok,
        steps=n_steps,
        rhs_evaluations=4 * n_steps,
        wall_s=wall,
        wall_s_per_simulated_s=wall / float(ts[-1]),
        cpu_s_per_simulated_s=cpu / float(ts[-1]),
    )


# ------------------------------------------------------------------------------------------------
# Output


def machine_info() -> dict:
    dev = jax.devices()[0]
    return dict(
        date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        platform=platform.platform(),
        processor=platform.processor() or platform.machine(),
        cpu_count=os.cpu_count(),
        python=platform.python_version(),
        jax=jax.__version__,
        jaxlib=getattr(__import__("jaxlib"), "__version__", "?"),
        diffrax=diffrax.__version__,
        numpy=np.__version__,
        scipy=scipy.__version__,
        sgcmg_jax=sj.__version__,
        jax_backend=jax.default_backend(),
        jax_device=str(dev),
        x64=bool(jax.config.jax_enable_x64),
    )


def fmt(x, spec=".2e"):
    return "-" if x is None else format(x, spec)


def table_rows(results: dict) -> list[list[str]]:
    rows = []
    for r in results["adaptive"]:
        e = r["error"]
        rows.append(
            [
                r["solver"],
                f"{r['rtol']:.0e}",
                str(r["accepted_steps"]),
                str(r["rejected_steps"]),
                str(r["rhs_evaluations"]),
                fmt(r["wall_s_per_simulated_s"] * 1e3, ".1f"),
                fmt(r["cpu_s_per_simulated_s"] * 1e3, ".1f"),
                fmt(r["compile_s"], ".2f"),
                fmt(e["gimbal_rate_err_rad_s"]),
                fmt(e["gimbal_rate_err_rel"]),
                fmt(e["rocking_err_rel"]),
                "yes" if r["ok"] and e["gimbal_rate_err_rel"] < TARGET_REL else "no",
            ]
        )
    for r in results["fixed_step"]:
        e = r["error"]
        rows.append(
            [
                r["label"],
                f"dt {r['dt']:.0e}",
                str(r["steps"]),
                "0",
                str(r["rhs_evaluations"]),
                fmt(r["wall_s_per_simulated_s"] * 1e3, ".1f"),
                fmt(r["cpu_s_per_simulated_s"] * 1e3, ".1f"),
                fmt(r.get("compile_s"), ".2f"),
                fmt(e["gimbal_rate_err_rad_s"]),
                fmt(e["gimbal_rate_err_rel"]),
                fmt(e["rocking_err_rel"]),
                "yes" if r["ok"] and e["gimbal_rate_err_rel"] < TARGET_REL else "no",
            ]
        )
    return rows


HEADER = [
    "solver",
    "tol",
    "accepted",
    "rejected",
    "f evals",
    "wall ms / sim s",
    "cpu ms / sim s",
    "compile s",
    "rate err (rad/s)",
    "rate err (rel)",
    "rocking err (rel)",
    f"< {TARGET_REL:.0e}",
]


def markdown(results: dict) -> str:
    m, ref = results["machine"], results["reference"]
    lines = [
        f"Convergence of `sgcmg_jax.simulate` (coupled model, default parameters, {RPM:g} rpm, start at rest, "
        f"{results['case']['duration_s']:g} s, outputs at 1 kHz). Tolerances are rtol = atol on the scaled state. "
        "Errors are maxima over the output grid: gimbal rate absolute and relative to its maximum "
        f"({ref['gimbal_rate_max_rad_s']:.4g} rad/s), rocking angles relative to their amplitude "
        f"({ref['rocking_amplitude_rad']:.3g} rad). Reference: Dopri8 at 1e-12 for the diffrax rows, scipy "
        "DOP853 (rtol 1e-12, atol 1e-15) on the independent NumPy model for the NumPy rows; the two references "
        f"differ by {ref['agreement']['gimbal_rate_err_rel']:.1e} (rate, rel) and "
        f"{ref['agreement']['rocking_err_rel']:.1e} (rocking, rel). Wall time: median of {REPEATS} runs after "
        f"compile, per simulated second, on {m['cpu_count']} CPU(s) ({m['processor']}, {m['jax_backend']}), "
        f"jax {m['jax']}, diffrax {m['diffrax']}, {m['date'][:10]} (cpu: process CPU time, less sensitive to other "
        "load on the machine). f evals: right-hand-side evaluations. RK4 rows: classical RK4 at constant dt (the paper's "
        "integrator at 1e-4 s); NumPy rows are a plain Python loop, timed for reference only.",
        "",
        "| " + " | ".join(HEADER) + " |",
        "|" + "|".join("---" for _ in HEADER) + "|",
    ]
    lines += ["| " + " | ".join(r) + " |" for r in table_rows(results)]
    lines += ["", results["recommendation"]["text"], ""]
    return "\n".join(lines)


def print_table(results: dict) -> None:
    rows = [HEADER] + table_rows(results)
    widths = [max(len(r[i]) for r in rows) for i in range(len(HEADER))]
    for j, r in enumerate(rows):
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)))
        if j == 0:
            print("  ".join("-" * w for w in widths))


def recommend(results: dict) -> dict:
    good = [r for r in results["adaptive"] if r["ok"] and r["error"]["gimbal_rate_err_rel"] < TARGET_REL]
    name, rtol, atol = results["default"]["solver"], results["default"]["rtol"], results["default"]["atol"]
    default = next(r for r in results["adaptive"] if r["solver"] == name and r["rtol"] == rtol and r["atol"] == atol)
    d_err = default["error"]["gimbal_rate_err_rel"]
    meets = bool(default["ok"] and d_err < TARGET_REL)
    out = dict(target_rel=TARGET_REL, default_meets_target=meets, default_gimbal_rate_err_rel=d_err)
    if not good:
        out.update(cheapest=None, text=f"No adaptive run reached a gimbal-rate error below {TARGET_REL:.0e} relative.")
        return out
    by_time = min(good, key=lambda r: r["wall_s_per_simulated_s"])
    by_evals = min(good, key=lambda r: r["rhs_evaluations"])
    by_cpu = min(good, key=lambda r: r["cpu_s_per_simulated_s"])
    out["cheapest"] = dict(
        solver=by_time["solver"],
        rtol=by_time["rtol"],
        wall_s_per_simulated_s=by_time["wall_s_per_simulated_s"],
        rhs_evaluations=by_time["rhs_evaluations"],
        gimbal_rate_err_rel=by_time["error"]["gimbal_rate_err_rel"],
        rocking_err_rel=by_time["error"]["rocking_err_rel"],
    )
    out["fewest_rhs_evaluations"] = dict(
        solver=by_evals["solver"], rtol=by_evals["rtol"], rhs_evaluations=by_evals["rhs_evaluations"]
    )
    text = (
        f"Recommendation: {by_time['solver']} at rtol = atol = {by_time['rtol']:.0e} is the cheapest setting with a "
        f"gimbal-rate error below {TARGET_REL:.0e} relative ({by_time['error']['gimbal_rate_err_rel']:.1e}, a margin of "
        f"{TARGET_REL / by_time['error']['gimbal_rate_err_rel']:.1f}x; rocking "
        f"{by_time['error']['rocking_err_rel']:.1e}; {by_time['wall_s_per_simulated_s'] * 1e3:.1f} ms per simulated "
        f"second, {by_time['rhs_evaluations']} f evals)."
    )
    out["cheapest_by_cpu_time"] = dict(
        solver=by_cpu["solver"], rtol=by_cpu["rtol"], cpu_s_per_simulated_s=by_cpu["cpu_s_per_simulated_s"]
    )
    if by_cpu is not by_time:
        text += (
            f" By CPU time the cheapest is {by_cpu['solver']} at {by_cpu['rtol']:.0e} "
            f"({by_cpu['cpu_s_per_simulated_s'] * 1e3:.1f} ms per simulated second): the two rankings "
            "disagree, so the timings do not resolve the difference between them."
        )
    if by_evals is not by_time:
        ratio = by_evals["wall_s_per_simulated_s"] / by_time["wall_s_per_simulated_s"]
        text += (
            f" Fewest f evals: {by_evals['solver']} at {by_evals['rtol']:.0e} ({by_evals['rhs_evaluations']}), "
            f"but {ratio:.2f}x the wall time (more work per step outside the f evals)."
        )
    text += (
        f" The current default ({name}, rtol = {rtol:.0e}, atol = {atol:.0e}) "
        + ("meets" if meets else "DOES NOT meet")
        + f" the criterion (gimbal-rate error {d_err:.1e} relative, rocking {default['error']['rocking_err_rel']:.1e}"
        f", {default['wall_s_per_simulated_s'] * 1e3:.1f} ms per simulated second)."
    )
    out["text"] = text
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="0.3 s instead of 1.0 s")
    ap.add_argument("--out-dir", default=str(RESULTS), help="where convergence.json/.md go")
    a = ap.parse_args(argv)

    duration = 0.3 if a.quick else 1.0
    ts = np.linspace(0.0, duration, int(round(duration / OUT_DT)) + 1)
    default_solver = type(sj.default_solver()).__name__
    results: dict = dict(
        machine=machine_info(),
        case=dict(
            rpm=RPM,
            drive_frequency_Hz=DRIVE[0],
            drive_voltage_V=DRIVE[1],
            drive_phase_rad=DRIVE[2],
            duration_s=duration,
            output_dt_s=OUT_DT,
            n_outputs=len(ts),
            model="coupled, reaction, lugre",
            y0="rest",
            quick=a.quick,
            tolerance_note="rtol = atol on the scaled state (sgcmg_jax STATE_SCALE)",
        ),
        default=dict(solver=default_solver, rtol=sj.DEFAULT_RTOL, atol=sj.DEFAULT_ATOL),
        target_rel=TARGET_REL,
    )

    print(f"reference: scipy DOP853 rtol 1e-12 atol 1e-15 on tests/reference.py, {duration:g} s ...", flush=True)
    ref_np, ref_np_info = scipy_reference(ts)
    print(f"  {ref_np_info['nfev']} f evals, {ref_np_info['wall_s']:.1f} s")
    print("reference: sj.simulate Dopri8 rtol = atol = 1e-12 ...", flush=True)
    ref_sj, ref_sj_info = timed_simulate(ts, diffrax.Dopri8(), rtol=1e-12, atol=1e-12, repeats=1)
    if not ref_sj_info["ok"]:
        raise RuntimeError(f"diffrax reference failed: {ref_sj_info.get('failure')}")
    agreement = errors(ref_sj, ref_np)
    results["reference"] = dict(
        scipy=ref_np_info,
        diffrax=dict(method="sj.simulate Dopri8", rtol=1e-12, atol=1e-12, **ref_sj_info),
        agreement=agreement,
        gimbal_rate_max_rad_s=float(np.max(np.abs(ref_np[:, 5]))),
        gimbal_rate_final_rad_s=float(ref_np[-1, 5]),
        rocking_amplitude_rad=float(np.max(np.abs(ref_np[:, 0:2]))),
    )
    print(
        f"  {ref_sj_info['accepted_steps']} steps; references differ by "
        f"{agreement['gimbal_rate_err_rad_s']:.2e} rad/s ({agreement['gimbal_rate_err_rel']:.2e} rel) in the gimbal "
        f"rate, {agreement['rocking_err_rel']:.2e} rel in the rocking angles",
        flush=True,
    )

    grid = [(n, tol, tol) for n in SOLVERS for tol in TOLERANCES]
    if (default_solver, sj.DEFAULT_RTOL, sj.DEFAULT_ATOL) not in grid and default_solver in SOLVERS:
        grid.append((default_solver, sj.DEFAULT_RTOL, sj.DEFAULT_ATOL))
    results["adaptive"] = []
    for name, rtol, atol in grid:
        ys, info = timed_simulate(ts, SOLVERS[name](), rtol=rtol, atol=atol)
        row = dict(
            solver=name, rtol=rtol, atol=atol, **info, error=errors(ys, ref_sj), error_vs_scipy=errors(ys, ref_np)
        )
        results["adaptive"].append(row)
        print(
            f"  {name:6s} tol {rtol:.0e}: {info['accepted_steps']:6d} acc {info['rejected_steps']:5d} rej, "
            f"{info['wall_s_per_simulated_s'] * 1e3:7.1f} ms/sim-s, compile {info['compile_s']:.2f} s, "
            f"rate err {row['error']['gimbal_rate_err_rel']:.2e} rel",
            flush=True,
        )

    results["fixed_step"] = []
    for dt in RK4_STEPS:
        ys, info = timed_simulate(ts, RK4(), adaptive=False, dt0=dt, max_steps=int(round(duration / dt)) + 10)
        info["steps"] = info.pop("accepted_steps")
        row = dict(label="RK4 (diffrax)", dt=dt, **info, error=errors(ys, ref_sj), error_vs_scipy=errors(ys, ref_np))
        results["fixed_step"].append(row)
        print(
            f"  RK4 diffrax dt {dt:.0e}: rate err {row['error']['gimbal_rate_err_rel']:.2e} rel, rocking "
            f"{row['error']['rocking_err_rel']:.2e} rel",
            flush=True,
        )
        ys_np, info_np = numpy_rk4(ts, dt)
        row_np = dict(
            label="RK4 (NumPy)",
            dt=dt,
            **info_np,
            error=errors(ys_np, ref_np),
            error_vs_diffrax_reference=errors(ys_np, ref_sj),
            same_map_as_diffrax_rk4=errors(ys_np, ys),
        )
        results["fixed_step"].append(row_np)
        print(
            f"  RK4 NumPy   dt {dt:.0e}: rate err {row_np['error']['gimbal_rate_err_rel']:.2e} rel, rocking "
            f"{row_np['error']['rocking_err_rel']:.2e} rel; vs diffrax RK4 "
            f"{row_np['same_map_as_diffrax_rk4']['gimbal_rate_err_rel']:.1e} rel ({info_np['wall_s']:.1f} s)",
            flush=True,
        )

    results["recommendation"] = recommend(results)

    print()
    print_table(results)
    print()
    print(results["recommendation"]["text"])

    out_dir = pathlib.Path(a.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    suffix = "_quick" if a.quick else ""
    sj.atomic_write_text(out_dir / f"convergence{suffix}.json", json.dumps(results, indent=2, allow_nan=False) + "\n")
    sj.atomic_write_text(out_dir / f"convergence{suffix}.md", markdown(results))
    print(f"wrote {out_dir / f'convergence{suffix}.json'} and {out_dir / f'convergence{suffix}.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
