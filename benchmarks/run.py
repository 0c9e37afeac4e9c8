#!/usr/bin/env python
"""Benchmark suite: sgcmg-jax side by side with what a user would write instead (issue #5).

One command runs every case, measures ours and its baselines in the same run on the same machine,
prints a table and writes ``benchmarks/results/benchmarks.json`` (machine, versions, date, git
commit, load average before/after each case, every figure with min/median/max over its repeats)
and ``benchmarks/results/benchmarks.md`` (the table).

Cases (sizes of the issue; ``--quick`` shrinks them for a smoke run of a few minutes):

- forward: coupled model, 1 s at 4500 rpm from rest, outputs at 1 kHz.  Ours: ``sj.simulate``
  defaults (Tsit5, rtol = atol = 1e-8 on the scaled state).  Baselines: scipy ``solve_ivp`` DOP853
  and Radau on the NumPy vector field of ``tests/reference.py`` with atol = rtol * state scale,
  rtol chosen from a scan so that the gimbal-rate error matches ours (within 2x); NumPy RK4 at
  dt = 1e-4 (the paper's setting).  Reference: scipy DOP853 at rtol 1e-12, atol 1e-15.
- sweep: 1024 flywheel speeds (1000-6000 rpm) x 0.5 s, steady rocking start.  Ours: ``sj.sweep``
  (vmap in chunks of 64, figures included).  Baselines: a scipy DOP853 loop (matched rtol) over an
  evenly spread subset of the points (its size is in the record); batched NumPy RK4 over all
  points at the largest dt whose error matches ours.  Each in its own subprocess (peak RSS).
- gradient: loss 0.5 sum r^2 of the angle misfit over the 3 synthetic logs of the fit case
  (2 s each) wrt sigma0, sigma1, F_S, F_C, omega_s (preload fixed).  Ours: one forward evaluation, ``jax.grad``
  (reverse, RecursiveCheckpointAdjoint), ``jax.jacfwd`` (diffrax ForwardMode).  Baseline: central
  finite differences on the scipy model (10 loss evaluations).  Also peak RSS of a reverse gradient
  through one 10 s log (subprocess).
- fit: 3 logs x 2 s at 1 kHz (tests/test_fit.py scenarios), 5 free parameters started +-50 %.
  Ours: ``identification.fit`` defaults.  Baseline: ``scipy.optimize.least_squares`` (trf,
  2-point finite-difference Jacobian, diff_step 1e-4) on the scipy model, capped at 15 min wall.
- cold: ``sgcmg fit`` in a fresh process on one 0.3 s log: empty persistent cache, warm cache,
  cache disabled.

Compile time is measured apart from run time: jax's monitoring events (tracing, lowering, XLA
compile) are summed per measurement, and the first call is also reported beside the median run.

Run: ``python benchmarks/run.py [--quick] [--cases forward,sweep,gradient,fit,cold]``.  Cases run
alone are merged into an existing JSON record (the other cases are kept, each with its own date,
commit and load).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import math
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import _common as C  # noqa: E402  (puts tests/ on sys.path)
import baselines as B  # noqa: E402

CASES = ("forward", "sweep", "gradient", "fit", "cold", "main")
# the free set of tests/test_fit.py::test_noisy_quantised_logs... (preload fixed at the truth)
FREE = ["sigma0", "sigma1", "F_S", "F_C", "omega_s"]
FIXED = {"preload": 6.0}

# ------------------------------------------------------------------------------------------------
# Compile-time accounting: jax's own duration events


class CompileClock:
    EVENTS = (
        "/jax/core/compile/jaxpr_trace_duration",
        "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "/jax/core/compile/backend_compile_duration",
    )
    _installed = False
    total = 0.0
    by_event: dict = {}

    @classmethod
    def install(cls):
        if cls._installed:
            return
        import jax

        def listen(event, duration, **kw):
            if event in cls.EVENTS:
                cls.total += duration
                cls.by_event[event] = cls.by_event.get(event, 0.0) + duration

        jax.monitoring.register_event_duration_secs_listener(listen)
        cls._installed = True

    @classmethod
    @contextlib.contextmanager
    def measure(cls, rec: dict, key: str = "compile_events_s"):
        cls.install()
        t0 = cls.total
        yield
        rec[key] = cls.total - t0


def jax_ready(x):
    import jax

    return jax.block_until_ready(x)


# ------------------------------------------------------------------------------------------------
# forward


def case_forward(a) -> dict:
    import sgcmg_jax as sj

    duration = 0.3 if a.quick else 1.0
    ts = C.ts_grid(duration)
    reps = 3 if a.quick else 5
    out: dict = dict(duration_s=duration, rpm=C.RPM, repeats=reps)
    print(f"[forward] reference: scipy DOP853 rtol 1e-12 atol 1e-15, {duration:g} s", flush=True)
    ref, _ = C.convergence.scipy_reference(ts)
    out["reference"] = "scipy DOP853 rtol 1e-12 atol 1e-15 on tests/reference.py"
    w_scale = float(np.max(np.abs(ref[:, 5])))

    params, inputs = sj.paper_params(), sj.Inputs.constant(C.RPM)

    def ours():
        tr = sj.simulate(params, inputs, ts, throw=False)
        jax_ready(tr.ys)
        return tr

    rec: dict = {}
    with C_measure(rec):
        tr, t = C.timed(ours, reps)
    rec.update(t)
    err = C.errors(np.asarray(tr.ys), ref)
    rec.update(
        label=f"ours: sj.simulate Tsit5 rtol=atol={sj.DEFAULT_RTOL:g} (scaled)",
        accepted_steps=int(tr.num_steps),
        rejected_steps=int(tr.num_rejected_steps),
        gimbal_rate_err_rad_s=err["gimbal_rate_err_rad_s"],
        gimbal_rate_err_rel=err["gimbal_rate_err_rel"],
        time_per_step_us=rec["run_s"]["median"] / (int(tr.num_steps) + int(tr.num_rejected_steps)) * 1e6,
    )
    out["ours"] = rec
    ours_err = err["gimbal_rate_err_rad_s"]

    # profile: the same solve saving only the end point (what the 1 kHz output grid costs)
    ts2 = np.array([0.0, duration])

    def ours_end():
        tr = sj.simulate(params, inputs, ts2, throw=False)
        jax_ready(tr.ys)
        return tr

    tr_e, t_e = C.timed(ours_end, reps)
    out["profile_end_point_only"] = dict(
        label="ours, same solve, outputs at t0 and t1 only",
        run_s=t_e["run_s"],
        accepted_steps=int(tr_e.num_steps),
        time_per_step_us=t_e["run_s"]["median"] / (int(tr_e.num_steps) + int(tr_e.num_rejected_steps)) * 1e6,
    )
    print(
        f"  ours: {rec['run_s']['median'] * 1e3:.1f} ms run, compile {rec['compile_s']:.2f} s, "
        f"{rec['accepted_steps']} steps, rate err {ours_err:.2e} rad/s",
        flush=True,
    )

    # matched-accuracy scan for the scipy methods
    def scan(method, rtols, time_reps):
        rows = []
        for rtol in rtols:
            ys, r = B.forward(method, rtol, duration)
            e = C.errors(ys, ref)
            rows.append(
                dict(
                    rtol=rtol,
                    atol=f"{rtol:g} * state scale",
                    wall_s=r["wall_s"],
                    nfev=r["nfev"],
                    njev=r["njev"],
                    nlu=r["nlu"],
                    gimbal_rate_err_rad_s=e["gimbal_rate_err_rad_s"],
                    gimbal_rate_err_rel=e["gimbal_rate_err_rel"],
                )
            )
            print(
                f"  {method} rtol {rtol:.0e}: {r['wall_s']:.2f} s, rate err {e['gimbal_rate_err_rad_s']:.2e}",
                flush=True,
            )
            if e["gimbal_rate_err_rad_s"] <= 2 * ours_err:
                break
        ok = [r for r in rows if r["gimbal_rate_err_rad_s"] <= 2 * ours_err]
        pick = ok[0] if ok else rows[-1]  # the loosest tolerance that matches
        _, t = C.timed_plain(lambda: B.forward(method, pick["rtol"], duration), time_reps)
        return dict(
            scan=rows,
            matched=bool(ok),
            rtol=pick["rtol"],
            atol=pick["atol"],
            run_s=t["run_s"],
            cpu_s=t["cpu_s"],
            nfev=pick["nfev"],
            steps_approx=pick["nfev"] // 12 if method == "DOP853" else None,
            gimbal_rate_err_rad_s=pick["gimbal_rate_err_rad_s"],
            gimbal_rate_err_rel=pick["gimbal_rate_err_rel"],
        )

    out["dop853"] = scan("DOP853", [1e-7, 3e-8, 1e-8, 3e-9, 1e-9, 3e-10, 1e-10, 1e-11], reps)
    out["dop853"]["label"] = "scipy solve_ivp DOP853 (NumPy vector field)"
    radau_rtols = [1e-5, 1e-6, 1e-7] if a.quick else [1e-5, 1e-6, 1e-7, 1e-8, 1e-9]
    out["radau"] = scan("Radau", radau_rtols, 1)
    out["radau"]["label"] = "scipy solve_ivp Radau (NumPy vector field, finite-difference Jacobian)"

    # the paper's fixed-step RK4 (plain NumPy loop on the same vector field)
    runs, ys = [], None
    for _ in range(max(1, reps // 2)):
        ys, info = C.convergence.numpy_rk4(ts, 1e-4)
        runs.append(info["wall_s"])
    e = C.errors(ys, ref)
    out["rk4_paper"] = dict(
        label="NumPy RK4 dt=1e-4 (the paper's setting)",
        dt=1e-4,
        steps=info["steps"],
        run_s=C.stats(runs),
        gimbal_rate_err_rad_s=e["gimbal_rate_err_rad_s"],
        gimbal_rate_err_rel=e["gimbal_rate_err_rel"],
    )

    # the same RK4 map compiled (diffrax, ours), for "what limits the fixed-step baseline"
    def rk4_ours():
        tr = sj.simulate(
            params,
            inputs,
            ts,
            solver=C.RK4(),
            adaptive=False,
            dt0=1e-4,
            max_steps=int(duration / 1e-4) + 10,
            throw=False,
        )
        jax_ready(tr.ys)
        return tr

    r2: dict = {}
    with C_measure(r2):
        tr2, t = C.timed(rk4_ours, reps)
    r2.update(t)
    e2 = C.errors(np.asarray(tr2.ys), ref)
    r2.update(
        label="diffrax RK4 dt=1e-4 (same discrete map, compiled)", gimbal_rate_err_rad_s=e2["gimbal_rate_err_rad_s"]
    )
    out["rk4_paper_diffrax"] = r2

    m = rec["run_s"]["median"]
    out["ratios"] = dict(
        speedup_vs_dop853=C.ratio(out["dop853"]["run_s"]["median"], m),
        speedup_vs_radau=C.ratio(out["radau"]["run_s"]["median"], m),
        speedup_vs_rk4_paper=C.ratio(out["rk4_paper"]["run_s"]["median"], m),
        accuracy_gain_vs_rk4_paper=C.ratio(out["rk4_paper"]["gimbal_rate_err_rad_s"], ours_err),
        speedup_vs_rk4_paper_incl_compile=C.ratio(out["rk4_paper"]["run_s"]["median"], rec["first_call_s"]),
    )
    out["targets"] = dict(
        dop853_50x=dict(
            target=">= 50x faster than DOP853 at matched accuracy",
            value=out["ratios"]["speedup_vs_dop853"],
            met=bool((out["ratios"]["speedup_vs_dop853"] or 0) >= 50),
        ),
        rk4_faster_and_100x_accurate=dict(
            target="faster than the paper's RK4 while >= 100x more accurate",
            value=[out["ratios"]["speedup_vs_rk4_paper"], out["ratios"]["accuracy_gain_vs_rk4_paper"]],
            met=bool(
                (out["ratios"]["speedup_vs_rk4_paper"] or 0) > 1
                and (out["ratios"]["accuracy_gain_vs_rk4_paper"] or 0) >= 100
            ),
        ),
    )
    return out


def C_measure(rec):
    return CompileClock.measure(rec)


# ------------------------------------------------------------------------------------------------
# sweep (each side in a subprocess: peak RSS per method)


def sweep_speeds(n):
    return np.linspace(1000.0, 6000.0, n)


def worker(name: str, cfg: dict) -> dict:
    """Runs in a fresh process; returns a JSON-able record."""
    rss0 = C.current_rss_mib()
    if name == "sweep_ours":
        import jax

        import sgcmg_jax as sj

        speeds = sweep_speeds(cfg["n"])
        ts = C.ts_grid(cfg["duration"])
        rec: dict = dict(rss_after_imports_MiB=C.current_rss_mib())

        def run():
            return sj.sweep(
                sj.paper_params(),
                None,
                speeds,
                ts=ts,
                t_stable=cfg["duration"] / 2,
                chunk_size=cfg["chunk"],
                vectorise=cfg.get("vectorise"),
                progress=False,
            )

        with C_measure(rec):
            res, t = C.timed(run, cfg["repeats"])
        rec.update(t)
        rec.update(
            points=len(res),
            failed=int(res.failed.size),
            chunk_size=cfg["chunk"],
            steps_total=int(np.sum(res.table["num_steps"])),
            steps_max=int(np.max(res.table["num_steps"])),
            steps_min=int(np.min(res.table["num_steps"])),
        )
        # lockstep cost in vmap: each chunk runs as many steps as its slowest point; solved point
        # after point (a CPU's default) nothing waits, and the figure does not apply
        rec["vectorised"] = bool(res.info.get("vectorise"))
        rec["lockstep_efficiency"] = None
        if rec["vectorised"]:
            ch = cfg["chunk"]
            steps = res.table["num_steps"] + res.table["num_rejected_steps"]
            lock = sum(int(np.max(steps[i : i + ch])) * min(ch, steps.size - i) for i in range(0, steps.size, ch))
            rec["lockstep_efficiency"] = float(np.sum(steps) / lock)
        # accuracy on the check subset: the same per-point solve (sj.simulate, vmap) with the
        # solver settings the sweep ran with (its info: sweep's default solver is not simulate's)
        sub = np.asarray(cfg["subset"])
        import diffrax

        solve_kw = dict(
            solver=getattr(diffrax, res.info["solver"])(),
            rtol=res.info["rtol"],
            atol=res.info["atol"],
            engine=res.info["engine"],
        )
        rec["solver"] = {k: res.info[k] for k in ("solver", "rtol", "atol", "engine")}

        def one(rpm):
            inp = sj.Inputs.constant(rpm)
            y0 = sj.steady_initial_state(sj.paper_params(), inp)
            return sj.simulate(sj.paper_params(), inp, ts, y0=y0, throw=False, **solve_kw).ys

        ys = np.asarray(jax.vmap(one)(jax.numpy.asarray(speeds[sub])))
        np.save(cfg["ys_path"], ys)
    elif name == "sweep_rk4":
        speeds = sweep_speeds(cfg["n"])
        p = B.params()
        coef = B.bearing_coefficient(p)
        y0 = np.stack([B.steady_state(p, coef, r) for r in speeds])
        rhs = B.coupled_rhs_batched(p, coef, speeds, *C.DRIVE)
        rec = dict(rss_after_imports_MiB=C.current_rss_mib(), dt=cfg["dt"])
        ys, t = C.timed_plain(lambda: B.rk4_batched(rhs, y0, cfg["duration"], cfg["dt"]), cfg["repeats"])
        rec.update(t)
        rec.update(points=int(speeds.size), steps=int(round(cfg["duration"] / cfg["dt"])))
        np.save(cfg["ys_path"], np.transpose(ys[:, np.asarray(cfg["subset"])], (1, 0, 2)))
    elif name == "grad10":
        import jax
        import jax.numpy as jnp
        from test_fit import TRUTH

        import identification as idn
        import sgcmg_jax as sj

        logs = [idn.load_log(cfg["log"])]  # synthesised by the parent: this process's peak is the loss's
        rec0 = dict(peak_rss_after_load_MiB=C.peak_rss_mib())
        base = sj.set_params(sj.paper_params(), FIXED)
        pr = idn.Problem(
            logs, FREE, base, options=idn.FitOptions(progress=False, max_steps=1_000_000), kind="levels", forward=False
        )
        x = jnp.asarray([TRUTH[k] * 1.1 for k in FREE] + [0.3])
        loss = jax.jit(lambda v: 0.5 * jnp.sum(pr._residuals_x(jnp.concatenate([v, x[5:]])) ** 2))
        g = jax.jit(jax.grad(lambda v: 0.5 * jnp.sum(pr._residuals_x(jnp.concatenate([v, x[5:]])) ** 2)))
        rec = dict(rec0, rss_after_setup_MiB=C.current_rss_mib())
        # the log loader's transient peak would hide the solve's: reset the peak (VmHWM) here
        rec["peak_reset"] = C.reset_peak_rss()
        _, tl = C.timed(lambda: jax_ready(loss(x[:5])), 1)
        rec["peak_rss_after_forward_MiB"] = C.peak_rss_mib()
        rec["hwm_forward_MiB"] = C.hwm_mib()
        rec["peak_reset_before_grad"] = C.reset_peak_rss()
        with C_measure(rec):
            gv, t = C.timed(lambda: jax_ready(g(x[:5])), 1)
        rec["hwm_grad_MiB"] = C.hwm_mib()
        rec.update(forward=tl, grad=t, grad_finite=bool(np.all(np.isfinite(np.asarray(gv)))))
    else:
        raise SystemExit(f"unknown worker {name}")
    rec["peak_rss_MiB"] = C.peak_rss_mib()
    rec["rss_at_start_MiB"] = rss0
    return rec


def run_worker(name: str, cfg: dict, timeout: float | None = None) -> dict:
    with tempfile.NamedTemporaryFile("r", suffix=".json", delete=False) as fh:
        path = fh.name
    try:
        cmd = [
            sys.executable,
            str(pathlib.Path(__file__).resolve()),
            "--worker",
            name,
            "--worker-cfg",
            json.dumps(cfg),
            "--worker-out",
            path,
        ]
        subprocess.run(cmd, check=True, timeout=timeout)
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    finally:
        os.unlink(path)


def case_sweep(a) -> dict:
    n = 64 if a.quick else 1024
    duration = 0.2 if a.quick else 0.5
    n_sub = 4 if a.quick else 12
    sub = np.unique(np.round(np.linspace(0, n - 1, n_sub)).astype(int)).tolist()
    speeds = sweep_speeds(n)
    ts = C.ts_grid(duration)
    out: dict = dict(
        points=n,
        duration_s=duration,
        rpm_range=[1000.0, 6000.0],
        y0="steady rocking orbit",
        check_subset=sub,
        check_subset_rpm=speeds[sub].tolist(),
    )
    tmp = tempfile.mkdtemp(prefix="sgcmg-bench-")
    # reference on the check subset: scipy DOP853 rtol 1e-12 (atol 1e-15 * state scale... absolute 1e-15)
    p = B.params()
    coef = B.bearing_coefficient(p)
    refs = []
    from scipy.integrate import solve_ivp

    print(f"[sweep] reference on {len(sub)} points (DOP853 1e-12)", flush=True)
    for r in speeds[sub]:
        rhs = B.coupled_rhs(p, coef, float(r), *C.DRIVE)
        sol = solve_ivp(
            rhs, (0.0, duration), B.steady_state(p, coef, float(r)), method="DOP853", t_eval=ts, rtol=1e-12, atol=1e-15
        )
        refs.append(sol.y.T)
    refs = np.stack(refs)

    def max_err(ys):
        return float(np.max([C.errors(y, rf)["gimbal_rate_err_rad_s"] for y, rf in zip(ys, refs)]))

    print(f"[sweep] ours: sj.sweep {n} points x {duration:g} s (subprocess)", flush=True)
    cfg = dict(n=n, duration=duration, chunk=64, repeats=1 if a.quick else 2, subset=sub, ys_path=f"{tmp}/ours.npy")
    ours = run_worker("sweep_ours", cfg)
    ours["gimbal_rate_err_rad_s_max_on_subset"] = max_err(np.load(cfg["ys_path"]))
    ours["points_per_s"] = n / ours["run_s"]["median"]
    ours["points_per_s_incl_compile"] = n / ours["first_call_s"]
    ours["label"] = (
        "ours: sj.sweep (defaults: on a CPU point after point, chunks of 64, "
        f"{ours['solver']['solver']} {ours['solver']['rtol']:g}, lean loop, figures included)"
    )
    out["ours"] = ours
    ours_err = ours["gimbal_rate_err_rad_s_max_on_subset"]
    if not a.quick:
        # profile: the same sweep in chunks of 1024 (all points in one vmap): per-op overhead vs lockstep
        cfg2 = dict(cfg, chunk=1024, vectorise=True, repeats=1, ys_path=f"{tmp}/ours1024.npy")
        big = run_worker("sweep_ours", cfg2)
        out["profile_chunk_1024"] = dict(
            label="ours: sj.sweep chunk_size=1024, vectorise=True",
            run_s=big["run_s"],
            compile_s=big["compile_s"],
            peak_rss_MiB=big["peak_rss_MiB"],
            lockstep_efficiency=big["lockstep_efficiency"],
            points_per_s=n / big["run_s"]["median"],
        )
        print(
            f"  ours, chunk 1024: {big['run_s']['median']:.1f} s run, peak RSS {big['peak_rss_MiB']:.0f} MiB",
            flush=True,
        )
    print(
        f"  ours: {ours['run_s']['median']:.1f} s run ({ours['points_per_s']:.1f} points/s), compile "
        f"{ours['compile_s']:.1f} s, peak RSS {ours['peak_rss_MiB']:.0f} MiB, err {ours_err:.2e}",
        flush=True,
    )

    # scipy loop over the subset at the forward case's matched rtol (scan here on the subset)
    print("[sweep] scipy DOP853 loop over the subset", flush=True)
    scan = []
    pick = None
    for rtol in (1e-7, 3e-8, 1e-8, 3e-9, 1e-9, 3e-10, 1e-10):
        t0 = time.perf_counter()
        ys = np.stack(
            [
                B.solve(
                    B.coupled_rhs(p, coef, float(r), *C.DRIVE), ts, B.steady_state(p, coef, float(r)), "DOP853", rtol
                ).y.T
                for r in speeds[sub]
            ]
        )
        wall = time.perf_counter() - t0
        e = max_err(ys)
        scan.append(dict(rtol=rtol, wall_s=wall, gimbal_rate_err_rad_s_max=e))
        print(f"  rtol {rtol:.0e}: {wall:.1f} s for {len(sub)} points, err {e:.2e}", flush=True)
        if e <= 2 * ours_err:
            pick = scan[-1]
            break
    pick = pick or scan[-1]
    rss0 = C.peak_rss_mib()
    _, t = C.timed_plain(
        lambda: [
            B.solve(
                B.coupled_rhs(p, coef, float(r), *C.DRIVE),
                ts,
                B.steady_state(p, coef, float(r)),
                "DOP853",
                pick["rtol"],
            )
            for r in speeds[sub]
        ],
        1 if a.quick else 2,
    )
    out["scipy_loop"] = dict(
        label=f"scipy DOP853 loop over a {len(sub)}-point subset",
        subset_points=len(sub),
        rtol=pick["rtol"],
        atol=f"{pick['rtol']:g} * state scale",
        scan=scan,
        run_s=t["run_s"],
        points_per_s=len(sub) / t["run_s"]["median"],
        gimbal_rate_err_rad_s_max_on_subset=pick["gimbal_rate_err_rad_s_max"],
        matched=pick["gimbal_rate_err_rad_s_max"] <= 2 * ours_err,
        extrapolated_full_sweep_s=n * t["run_s"]["median"] / len(sub),
        peak_rss_MiB_parent=rss0,
    )

    # batched NumPy RK4: choose the largest dt (dividing 1 ms) whose subset error matches ours
    print("[sweep] batched NumPy RK4: dt scan on the subset", flush=True)
    rk_scan = []
    dts = (2e-5, 1e-5, 5e-6, 4e-6, 2.5e-6, 2e-6, 1.25e-6, 1e-6)  # divisors of 1 ms, loosest first
    for dt in dts:
        rhs = B.coupled_rhs_batched(p, coef, speeds[sub], *C.DRIVE)
        y0 = np.stack([B.steady_state(p, coef, float(r)) for r in speeds[sub]])
        t0 = time.perf_counter()
        ys = np.transpose(B.rk4_batched(rhs, y0, duration, dt), (1, 0, 2))
        e = max_err(ys) if np.all(np.isfinite(ys)) else float("inf")
        rk_scan.append(dict(dt=dt, wall_s_subset=time.perf_counter() - t0, gimbal_rate_err_rad_s_max=e))
        print(f"  dt {dt:.1e}: err {e:.2e}", flush=True)
        if e <= 2 * ours_err:
            break
    dt = rk_scan[-1]["dt"]
    cfg = dict(n=n, duration=duration, dt=dt, repeats=1, subset=sub, ys_path=f"{tmp}/rk4.npy")
    print(f"[sweep] batched NumPy RK4 dt {dt:g} over all {n} points (subprocess)", flush=True)
    rk = run_worker("sweep_rk4", cfg)
    rk["gimbal_rate_err_rad_s_max_on_subset"] = max_err(np.load(cfg["ys_path"]))
    rk["scan"] = [
        dict(
            d,
            gimbal_rate_err_rad_s_max=(
                None if not math.isfinite(d["gimbal_rate_err_rad_s_max"]) else d["gimbal_rate_err_rad_s_max"]
            ),
        )
        for d in rk_scan
    ]
    rk["matched"] = rk["gimbal_rate_err_rad_s_max_on_subset"] <= 2 * ours_err
    rk["points_per_s"] = n / rk["run_s"]["median"]
    rk["label"] = f"batched NumPy RK4 (all points at once), dt={dt:g}"
    out["rk4_batched"] = rk
    print(
        f"  RK4: {rk['run_s']['median']:.1f} s ({rk['points_per_s']:.1f} points/s), peak RSS {rk['peak_rss_MiB']:.0f} MiB",
        flush=True,
    )
    out["ratios"] = dict(
        throughput_vs_scipy_loop=C.ratio(ours["points_per_s"], out["scipy_loop"]["points_per_s"]),
        throughput_vs_rk4_batched=C.ratio(ours["points_per_s"], rk["points_per_s"]),
        throughput_vs_scipy_loop_incl_compile=C.ratio(
            ours["points_per_s_incl_compile"], out["scipy_loop"]["points_per_s"]
        ),
    )
    out["targets"] = dict(
        scipy_200x=dict(
            target=">= 200x the scipy loop's throughput",
            value=out["ratios"]["throughput_vs_scipy_loop"],
            met=bool((out["ratios"]["throughput_vs_scipy_loop"] or 0) >= 200),
        )
    )
    return out


# ------------------------------------------------------------------------------------------------
# logs shared by the gradient and fit cases


def _scenarios(duration):
    # those of tests/test_fit.py::_make_logs (name, rpm, drive frequency, reversal time, phase)
    return [
        ("c4000", 4000.0, 45e3, None, 0.3),
        ("c6000", 6000.0, 45e3, None, 1.3),
        ("rev5000", 5000.0, 41e3, duration / 2, 2.0),
    ]


def _logs(duration, tmpdir):
    from test_fit import _make_logs

    return _make_logs(pathlib.Path(tmpdir), duration, scenarios=_scenarios(duration))


class ScipyModel:
    """The fit's residuals on the scipy model: angle misfit of each log, encoder offset profiled
    out, in units of 1 urad (as ``identification.Problem``)."""

    def __init__(self, logs, duration, base_overrides, rtol):
        self.logs = logs
        self.sc = _scenarios(duration)
        self.base = B.params(base_overrides)
        self.rtol = rtol
        self.nfev = 0

    def residuals(self, x5, phases):
        p = dict(self.base)
        p.update(dict(zip(FREE, (float(v) for v in x5))))
        coef = B.bearing_coefficient(p)
        out = []
        for lg, (name, rpm, freq, t_rev, _), ph in zip(self.logs, self.sc, phases):
            steps = [(0.0, math.pi / 2)] + ([] if t_rev is None else [(t_rev, -math.pi / 2)])
            th = B.simulate_log(p, rpm, freq, 400.0, steps, float(ph), np.asarray(lg.t), "DOP853", self.rtol, coef)
            r = th - np.asarray(lg.theta)
            out.append((r - r.mean()) / 1e-6)
        self.nfev += 1
        return np.concatenate(out)

    def loss(self, x5, phases):
        r = self.residuals(x5, phases)
        return 0.5 * float(r @ r)


def _matched_rtol(a) -> float:
    """The DOP853 rtol matched to ours in the forward case (from this run's record when present)."""
    fw = getattr(a, "_record", {}).get("cases", {}).get("forward")
    if fw and fw.get("dop853", {}).get("matched"):
        return float(fw["dop853"]["rtol"])
    return 1e-9


def _long_log(duration, tmpdir) -> str:
    """One constant-drive log at 4500 rpm, synthesised at rtol 1e-9 (1e-10 needs > 500k steps for 10 s)."""
    from test_fit import TRUTH

    import identification as idn
    import sgcmg_jax as sj

    truth = sj.set_params(sj.paper_params(), TRUTH)
    ts = np.round(np.arange(0.0, duration, 1e-3), 9)
    inputs = sj.Inputs.constant(4500.0)
    tr = sj.simulate(
        truth,
        inputs,
        ts,
        y0=sj.steady_initial_state(truth, inputs, spin_angle=0.3),
        rtol=1e-9,
        atol=1e-9,
        max_steps=2_000_000,
    )
    lg = idn.write_log(
        pathlib.Path(tmpdir) / "c4500_long",
        t=ts,
        theta=np.asarray(tr.theta),
        flywheel_speed_rpm=4500.0,
        constant_inputs={"drive_frequency_Hz": 45e3, "drive_voltage_V": 400.0, "drive_phase_rad": math.pi / 2},
        sample_period_s=1e-3,
        label="c4500_long",
        experiment="custom",
        synthetic=True,
    )
    return str(lg.path)


def case_gradient(a) -> dict:
    import jax
    import jax.numpy as jnp
    from test_fit import _start

    import identification as idn
    import sgcmg_jax as sj

    duration = 0.3 if a.quick else 2.0
    reps = 2 if a.quick else 3
    tmp = tempfile.mkdtemp(prefix="sgcmg-bench-")
    print(f"[gradient] synthesising 3 logs x {duration:g} s", flush=True)
    logs = _logs(duration, tmp)
    base = sj.set_params(sj.paper_params(), FIXED)
    start = _start()
    x0 = np.array([start[k] for k in FREE])
    phases = np.array([s[4] for s in _scenarios(duration)])
    out: dict = dict(
        logs=3,
        duration_s=duration,
        parameters=FREE,
        point="start values (+-50 % of the truth)",
        phases="true",
        repeats=reps,
    )
    pr_r = idn.Problem(logs, FREE, base, options=idn.FitOptions(progress=False), kind="levels", forward=False)
    pr_f = idn.Problem(logs, FREE, base, options=idn.FitOptions(progress=False), kind="levels", forward=True)
    ph = jnp.asarray(phases)

    def loss_r(v):
        return 0.5 * jnp.sum(pr_r._residuals_x(jnp.concatenate([v, ph])) ** 2)

    def loss_f(v):
        return 0.5 * jnp.sum(pr_f._residuals_x(jnp.concatenate([v, ph])) ** 2)

    xv = jnp.asarray(x0)
    fns = dict(forward=jax.jit(loss_r), reverse=jax.jit(jax.grad(loss_r)), forward_mode=jax.jit(jax.jacfwd(loss_f)))
    vals = {}
    for k, f in fns.items():
        rec: dict = {}
        with C_measure(rec):
            v, t = C.timed(lambda f=f: jax_ready(f(xv)), reps)
        rec.update(t)
        vals[k] = np.asarray(v)
        out[k] = rec
        print(f"  {k}: {rec['run_s']['median']:.2f} s run, compile {rec['compile_s']:.1f} s", flush=True)
    # central differences on the scipy model (relative step 1e-4 of each parameter)
    rtol = _matched_rtol(a)
    sm = ScipyModel(logs, duration, FIXED, rtol)
    _, tf = C.timed_plain(lambda: sm.loss(x0, phases), 1)
    h = 1e-4

    def fd():
        g = np.empty(5)
        for i in range(5):
            e = np.zeros(5)
            e[i] = h * x0[i]
            g[i] = (sm.loss(x0 + e, phases) - sm.loss(x0 - e, phases)) / (2 * e[i])
        return g

    gfd, tg = C.timed_plain(fd, 1)
    out["scipy_forward"] = dict(label=f"scipy model loss (DOP853 rtol {rtol:g})", **tf)
    out["scipy_fd"] = dict(
        label=f"central FD on the scipy model (10 evaluations, step 1e-4 relative, DOP853 rtol {rtol:g})", **tg
    )
    rel = lambda g: float(np.max(np.abs(g - vals["reverse"]) / np.maximum(np.abs(vals["reverse"]), 1e-300)))  # noqa: E731
    out["agreement"] = dict(
        forward_mode_vs_reverse_rel=rel(vals["forward_mode"]),
        scipy_fd_vs_reverse_rel=rel(gfd),
        gradient=vals["reverse"].tolist(),
        gradient_fd=gfd.tolist(),
    )
    f_med = out["forward"]["run_s"]["median"]
    out["ratios"] = dict(
        reverse_over_forward=C.ratio(out["reverse"]["run_s"]["median"], f_med),
        forward_mode_over_forward=C.ratio(out["forward_mode"]["run_s"]["median"], f_med),
        scipy_fd_over_forward=C.ratio(tg["run_s"]["median"], f_med),
        scipy_fd_over_scipy_forward=C.ratio(tg["run_s"]["median"], tf["run_s"]["median"]),
        scipy_fd_over_reverse=C.ratio(tg["run_s"]["median"], out["reverse"]["run_s"]["median"]),
    )
    print("[gradient] reverse gradient through one 10 s log (subprocess, peak RSS)", flush=True)
    g10 = run_worker("grad10", dict(duration=2.0 if a.quick else 10.0, log=_long_log(2.0 if a.quick else 10.0, tmp)))
    g10["peak_increment_MiB"] = g10["peak_rss_MiB"] - g10["peak_rss_after_load_MiB"]
    # the figure for the target: peak RSS of the process while compiling and running the gradient
    g10["grad_peak_MiB"] = g10["hwm_grad_MiB"] if g10.get("peak_reset_before_grad") else g10["peak_rss_MiB"]
    out["grad_10s_log"] = g10
    out["targets"] = dict(
        reverse_3x=dict(
            target="reverse gradient <= 3x a forward solve",
            value=out["ratios"]["reverse_over_forward"],
            met=bool(out["ratios"]["reverse_over_forward"] <= 3),
        ),
        memory_1GiB=dict(
            target="peak memory of a gradient through a 10 s log <= 1 GiB (process peak RSS)",
            value_MiB=g10["grad_peak_MiB"],
            met=bool(g10["grad_peak_MiB"] <= 1024) and not a.quick,
            note="whole process (python + jax + XLA compile + the solve) while the gradient is "
            "compiled and run (VmHWM reset before it); the log loader alone peaked at "
            f"{g10['peak_rss_after_load_MiB']:.0f} MiB",
        ),
    )
    return out


# ------------------------------------------------------------------------------------------------
# fit


class _Cap(Exception):
    pass


def case_fit(a) -> dict:
    from scipy.optimize import least_squares
    from test_fit import TRUTH, _start

    import identification as idn
    import sgcmg_jax as sj

    duration = 0.3 if a.quick else 2.0
    cap = a.fit_cap if a.fit_cap is not None else (60.0 if a.quick else 900.0)
    tmp = tempfile.mkdtemp(prefix="sgcmg-bench-")
    print(f"[fit] synthesising 3 logs x {duration:g} s", flush=True)
    logs = _logs(duration, tmp)
    base = sj.set_params(sj.paper_params(), FIXED)
    start = {k: _start()[k] for k in FREE}
    out: dict = dict(
        logs=3,
        duration_s=duration,
        parameters=FREE,
        start={k: start[k] / TRUTH[k] for k in FREE},
        repeats=1,
        note="one run each (a fit takes minutes)",
    )

    def perr(vals):
        return {k: float(v / TRUTH[k] - 1) for k, v in zip(FREE, vals)}

    print("[fit] ours: identification.fit (defaults)", flush=True)
    rec: dict = {}
    t0 = time.perf_counter()
    with C_measure(rec):
        res = idn.fit(logs, FREE, base=base, start=start, options=idn.FitOptions(progress=False))
    wall = time.perf_counter() - t0
    errs = perr(res.values)
    rec.update(
        label="ours: identification.fit (LM, forward-mode Jacobian, 2 stages)",
        wall_s=wall,
        run_s_excl_compile=wall - rec["compile_events_s"],
        setup_s=res.compile_time_s,
        iterations=int(res.iterations),
        converged=bool(res.converged),
        final_cost=float(res.cost),
        rel_errors=errs,
        max_abs_rel_error=max(abs(e) for e in errs.values()),
    )
    out["ours"] = rec
    print(
        f"  ours: {wall:.1f} s ({rec['compile_events_s']:.1f} s compile), {res.iterations} iterations, max rel err "
        f"{rec['max_abs_rel_error']:.2e}",
        flush=True,
    )

    # scipy least_squares on the scipy model; phases started where ours started (its 8-point grid)
    rtol = _matched_rtol(a)
    sm = ScipyModel(logs, duration, FIXED, rtol)
    pr = idn.Problem(logs, FREE, base, options=idn.FitOptions(progress=False), kind="levels")
    ph0 = pr.initial_nuisance(pr.transform.to_unconstrained({sj.resolve_name(k): v for k, v in start.items()}, base))
    x0 = np.array([start[k] for k in FREE])
    z0 = np.concatenate([np.zeros(5), ph0])  # log(x / x_start), phases
    best = dict(cost=np.inf, z=z0.copy())
    t_start = time.perf_counter()

    def fun(z):
        if time.perf_counter() - t_start > cap:
            raise _Cap()
        r = sm.residuals(x0 * np.exp(z[:5]), z[5:])
        c = 0.5 * float(r @ r)
        if c < best["cost"]:
            best.update(cost=c, z=z.copy())
        return r

    print(f"[fit] scipy least_squares (trf, 2-point FD, DOP853 rtol {rtol:g}), cap {cap:.0f} s", flush=True)
    status, message, nit = None, None, None
    try:
        ls = least_squares(fun, z0, method="trf", jac="2-point", diff_step=1e-4, x_scale=1.0)
        status, message, z_fin, nit = int(ls.status), str(ls.message), ls.x, int(ls.njev)
        capped = False
    except _Cap:
        capped, z_fin = True, best["z"]
    wall_s = time.perf_counter() - t_start
    errs_s = perr(x0 * np.exp(z_fin[:5]))
    out["scipy"] = dict(
        label="scipy.optimize.least_squares trf, 2-point FD Jacobian (diff_step 1e-4) on the scipy model",
        rtol=rtol,
        cap_s=cap,
        wall_s=wall_s,
        capped=capped,
        converged=(not capped) and status is not None and status > 0,
        status=status,
        message=message if not capped else "did not converge within cap",
        residual_evaluations=sm.nfev,
        jacobian_evaluations=nit,
        best_cost=best["cost"],
        rel_errors=errs_s,
        max_abs_rel_error=max(abs(e) for e in errs_s.values()),
        phases_start="ours' 8-point grid (computed by sgcmg, not timed)",
    )
    print(f"  scipy: {wall_s:.1f} s, capped={capped}, max rel err {out['scipy']['max_abs_rel_error']:.2e}", flush=True)
    out["ratios"] = dict(
        speedup_vs_scipy=C.ratio(wall_s, wall), speedup_vs_scipy_excl_compile=C.ratio(wall_s, rec["run_s_excl_compile"])
    )
    out["targets"] = dict(
        scipy_30x=dict(
            target=">= 30x faster than the scipy fit",
            value=out["ratios"]["speedup_vs_scipy"],
            met=bool(out["ratios"]["speedup_vs_scipy"] >= 30),
            note="lower bound when the scipy fit hit its cap" if capped else None,
        ),
        under_30s=dict(
            target="under 30 s after compile", value=rec["run_s_excl_compile"], met=bool(rec["run_s_excl_compile"] < 30)
        ),
    )
    return out


# ------------------------------------------------------------------------------------------------
# cold start


def case_cold(a) -> dict:
    from test_fit import _make_logs

    tmp = pathlib.Path(tempfile.mkdtemp(prefix="sgcmg-bench-"))
    (tmp / "logs").mkdir()
    logs = _make_logs(tmp / "logs", 0.3, scenarios=[("c4000", 4000.0, 45e3, None, 0.3)])
    log = str(logs[0].path)
    iters = 2
    exe = shutil.which("sgcmg") or os.path.join(os.path.dirname(sys.executable), "sgcmg")
    cmd = [exe, "fit", log, "--free", "sigma0,F_S", "--max-iterations", str(iters), "--no-plots"]
    env = {k: v for k, v in os.environ.items() if k not in ("SGCMG_NO_CACHE", "JAX_COMPILATION_CACHE_DIR")}
    cache = tmp / "cache"
    out: dict = dict(
        command="sgcmg fit LOG " + " ".join(cmd[3:]) + " --out DIR",
        log="one synthetic 0.3 s log (c4000)",
        cache_dir="fresh temporary SGCMG_CACHE_DIR",
    )
    runs = {}
    # EQX_ON_ERROR=nan: equinox's runtime checks (eqx.error_if, inside diffrax's solve even with
    # throw=False) become NaNs instead of jax.pure_callback host callbacks; jax does not write
    # programs with host callbacks to the persistent cache, so only this variant caches the big ones.
    nan_cache = tmp / "cache_nan"
    for label, extra in (
        ("first_run_empty_cache", {"SGCMG_CACHE_DIR": str(cache)}),
        ("second_run_warm_cache", {"SGCMG_CACHE_DIR": str(cache)}),
        ("cache_disabled", {"SGCMG_NO_CACHE": "1"}),
        ("eqx_on_error_nan_first_run", {"SGCMG_CACHE_DIR": str(nan_cache), "EQX_ON_ERROR": "nan"}),
        ("eqx_on_error_nan_second_run", {"SGCMG_CACHE_DIR": str(nan_cache), "EQX_ON_ERROR": "nan"}),
    ):
        t0 = time.perf_counter()
        r = subprocess.run(cmd + ["--out", str(tmp / label)], env={**env, **extra}, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise RuntimeError(f"sgcmg fit failed ({label}): {r.stderr[-2000:]}")
        runs[label] = dict(wall_s=wall, load=C.load())
        if label in ("first_run_empty_cache", "eqx_on_error_nan_first_run"):
            files = list((cache if label == "first_run_empty_cache" else nan_cache).rglob("*"))
            runs[label]["cache_entries"] = sum(1 for f in files if f.is_file())
            runs[label]["cache_MiB"] = sum(f.stat().st_size for f in files if f.is_file()) / 2**20
        print(f"  {label}: {wall:.1f} s", flush=True)
    # the part of a run that is neither compile nor solve: python + jax import
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import sgcmg_jax, identification, sgcmg_cli.main"], check=True, env=env)
    runs["import_only_s"] = time.perf_counter() - t0
    out.update(runs)
    out["targets"] = dict(
        cold_20s=dict(
            target="cold start <= 20 s",
            value=runs["first_run_empty_cache"]["wall_s"],
            met=bool(runs["first_run_empty_cache"]["wall_s"] <= 20),
        ),
        warm_5s=dict(
            target="warm <= 5 s",
            value=runs["second_run_warm_cache"]["wall_s"],
            met=bool(runs["second_run_warm_cache"]["wall_s"] <= 5),
        ),
    )
    return out


# ------------------------------------------------------------------------------------------------
# the README's main job


def case_main(a) -> dict:
    """``sgcmg fit data/logs`` as the README runs it: compile included (persistent cache off, as on
    a fresh clone), then again with a warm cache; the answer compared with the reference record
    (benchmarks/results/main_job_reference.json: the fit before the compile-once work)."""
    root = HERE.parent
    exe = shutil.which("sgcmg") or os.path.join(os.path.dirname(sys.executable), "sgcmg")
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="sgcmg-bench-"))
    env = {k: v for k, v in os.environ.items() if k not in ("SGCMG_NO_CACHE", "JAX_COMPILATION_CACHE_DIR")}
    out: dict = dict(command="sgcmg fit data/logs --out DIR")
    for label, extra in (
        ("no_cache", {"SGCMG_NO_CACHE": "1"}),
        ("empty_cache", {"SGCMG_CACHE_DIR": str(tmp / "cache")}),
        ("warm_cache", {"SGCMG_CACHE_DIR": str(tmp / "cache")}),
    ):
        if a.quick and label != "no_cache":
            continue
        t0 = time.perf_counter()
        r = subprocess.run(
            [exe, "fit", "data/logs", "--out", str(tmp / label), "--no-plots"],
            cwd=root,
            env={**env, **extra},
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise RuntimeError(f"sgcmg fit failed ({label}): {r.stderr[-2000:]}")
        doc = json.loads((tmp / label / "fit.json").read_text())
        out[label] = dict(
            wall_s=wall,
            fit_s=doc["wall_time_s"],
            iterations=doc["iterations"],
            cost=doc["cost"],
            status=doc["status"],
            values={n: p["value"] for n, p in doc["parameters"].items()},
            stderr={n: p["stderr"] for n, p in doc["parameters"].items()},
            load=C.load(),
        )
        print(f"  {label}: {wall:.1f} s (fit {doc['wall_time_s']:.1f} s, {doc['iterations']} iterations)", flush=True)
    ref_path = HERE / "results" / "main_job_reference.json"
    if ref_path.exists():
        ref = json.loads(ref_path.read_text())
        now = out["no_cache"]
        shift = {n: (now["values"][n] - ref["values"][n]) / ref["stderr"][n] for n in ref["values"]}
        out["reference"] = dict(
            path=str(ref_path.relative_to(root)),
            wall_s=ref["wall_s"],
            iterations=ref["iterations"],
            shift_in_stderr=shift,
            max_abs_shift_in_stderr=max(abs(v) for v in shift.values()),
        )
        out["targets"] = dict(
            same_answer=dict(
                target="main job: every value within 0.1 standard error of the reference",
                value=out["reference"]["max_abs_shift_in_stderr"],
                met=bool(out["reference"]["max_abs_shift_in_stderr"] <= 0.1),
            )
        )
    out.setdefault("targets", {})["main_90s"] = dict(
        target="main job <= 90 s, compile included",
        value=out["no_cache"]["wall_s"],
        met=bool(out["no_cache"]["wall_s"] <= 90),
    )
    return out


# ------------------------------------------------------------------------------------------------
# table


def _f(x, spec=".3g"):
    return "-" if x is None else format(x, spec)


def _med(d):
    return None if d is None else d["median"]


def table(record: dict) -> list[list[str]]:
    cs = record["cases"]
    rows = []
    if "forward" in cs:
        c = cs["forward"]
        o = c["ours"]
        rows.append(
            [
                "forward",
                o["label"],
                f"{_f(o['run_s']['median'] * 1e3)} ms",
                _f(o["compile_s"], ".2f") + " s",
                f"{o['accepted_steps']} steps; rate err {_f(o['gimbal_rate_err_rad_s'], '.2e')} rad/s",
                "1",
            ]
        )
        for k, key in (("dop853", "speedup_vs_dop853"), ("radau", "speedup_vs_radau")):
            b = c[k]
            rows.append(
                [
                    "",
                    f"{b['label']} rtol {b['rtol']:g}" + ("" if b["matched"] else " (not matched)"),
                    f"{_f(b['run_s']['median'] * 1e3)} ms",
                    "-",
                    f"{b['nfev']} f evals; rate err {_f(b['gimbal_rate_err_rad_s'], '.2e')} rad/s",
                    f"ours {_f(c['ratios'][key])}x faster",
                ]
            )
        b = c["rk4_paper"]
        rows.append(
            [
                "",
                b["label"],
                f"{_f(b['run_s']['median'] * 1e3)} ms",
                "-",
                f"{b['steps']} steps; rate err {_f(b['gimbal_rate_err_rad_s'], '.2e')} rad/s",
                f"ours {_f(c['ratios']['speedup_vs_rk4_paper'])}x faster, "
                f"{_f(c['ratios']['accuracy_gain_vs_rk4_paper'])}x more accurate",
            ]
        )
        b = c["rk4_paper_diffrax"]
        rows.append(
            [
                "",
                b["label"],
                f"{_f(b['run_s']['median'] * 1e3)} ms",
                _f(b["compile_s"], ".2f") + " s",
                f"rate err {_f(b['gimbal_rate_err_rad_s'], '.2e')} rad/s",
                "(for comparison)",
            ]
        )
        if "profile_end_point_only" in c:
            b = c["profile_end_point_only"]
            rows.append(
                [
                    "",
                    b["label"] + " (profile)",
                    f"{_f(b['run_s']['median'] * 1e3)} ms",
                    "-",
                    f"{_f(b['time_per_step_us'])} us per step (1 kHz grid: {_f(o['time_per_step_us'])})",
                    "",
                ]
            )
    if "sweep" in cs:
        c = cs["sweep"]
        o = c["ours"]
        rows.append(
            [
                "sweep",
                f"{o['label']}, {c['points']} x {c['duration_s']:g} s",
                f"{_f(o['run_s']['median'])} s = {_f(o['points_per_s'])} points/s",
                _f(o["compile_s"], ".1f") + " s",
                f"peak RSS {o['peak_rss_MiB']:.0f} MiB; err {_f(o['gimbal_rate_err_rad_s_max_on_subset'], '.2e')}"
                + (
                    f"; lockstep eff. {o['lockstep_efficiency']:.2f}"
                    if o.get("lockstep_efficiency") is not None
                    else ""
                ),
                "1",
            ]
        )
        if "profile_chunk_1024" in c:
            b = c["profile_chunk_1024"]
            rows.append(
                [
                    "",
                    b["label"] + " (profile)",
                    f"{_f(b['run_s']['median'])} s = {_f(b['points_per_s'])} points/s",
                    _f(b["compile_s"], ".1f") + " s",
                    f"peak RSS {b['peak_rss_MiB']:.0f} MiB; lockstep eff. {b['lockstep_efficiency']:.2f}",
                    "",
                ]
            )
        b = c["scipy_loop"]
        rows.append(
            [
                "",
                f"{b['label']} rtol {b['rtol']:g}",
                f"{_f(b['points_per_s'])} points/s",
                "-",
                f"err {_f(b['gimbal_rate_err_rad_s_max_on_subset'], '.2e')}; full sweep ~{b['extrapolated_full_sweep_s']:.0f} s",
                f"ours {_f(c['ratios']['throughput_vs_scipy_loop'])}x throughput",
            ]
        )
        b = c["rk4_batched"]
        rows.append(
            [
                "",
                b["label"],
                f"{_f(b['run_s']['median'])} s = {_f(b['points_per_s'])} points/s",
                "-",
                f"peak RSS {b['peak_rss_MiB']:.0f} MiB; err {_f(b['gimbal_rate_err_rad_s_max_on_subset'], '.2e')}",
                f"ours {_f(c['ratios']['throughput_vs_rk4_batched'])}x throughput",
            ]
        )
    if "gradient" in cs:
        c = cs["gradient"]
        r = c["ratios"]
        rows.append(
            [
                "gradient",
                f"ours: one forward loss evaluation (3 logs x {c['duration_s']:g} s)",
                f"{_f(c['forward']['run_s']['median'])} s",
                _f(c["forward"]["compile_s"], ".1f") + " s",
                "",
                "1",
            ]
        )
        rows.append(
            [
                "",
                "ours: jax.grad (reverse, RecursiveCheckpointAdjoint)",
                f"{_f(c['reverse']['run_s']['median'])} s",
                _f(c["reverse"]["compile_s"], ".1f") + " s",
                f"10 s log: peak RSS {c['grad_10s_log'].get('grad_peak_MiB', c['grad_10s_log']['peak_rss_MiB']):.0f} MiB",
                f"{_f(r['reverse_over_forward'])}x forward",
            ]
        )
        rows.append(
            [
                "",
                "ours: jax.jacfwd (diffrax ForwardMode)",
                f"{_f(c['forward_mode']['run_s']['median'])} s",
                _f(c["forward_mode"]["compile_s"], ".1f") + " s",
                f"vs reverse {_f(c['agreement']['forward_mode_vs_reverse_rel'], '.1e')} rel",
                f"{_f(r['forward_mode_over_forward'])}x forward",
            ]
        )
        rows.append(
            [
                "",
                c["scipy_fd"]["label"],
                f"{_f(c['scipy_fd']['run_s']['median'])} s",
                "-",
                f"vs reverse {_f(c['agreement']['scipy_fd_vs_reverse_rel'], '.1e')} rel",
                f"{_f(r['scipy_fd_over_forward'])}x our forward ({_f(r['scipy_fd_over_reverse'])}x our reverse)",
            ]
        )
    if "fit" in cs:
        c = cs["fit"]
        o, s = c["ours"], c["scipy"]
        rows.append(
            [
                "fit",
                o["label"],
                f"{_f(o['wall_s'])} s",
                _f(o["compile_events_s"], ".1f") + " s",
                f"{o['iterations']} it, converged {o['converged']}; max param err {_f(o['max_abs_rel_error'], '.1e')}",
                "1",
            ]
        )
        rows.append(
            [
                "",
                s["label"],
                f"{_f(s['wall_s'])} s" + (" (cap)" if s["capped"] else ""),
                "-",
                f"{s['residual_evaluations']} residual evals, {s['message']}; max param err "
                f"{_f(s['max_abs_rel_error'], '.1e')}",
                f"ours {_f(c['ratios']['speedup_vs_scipy'])}x faster" + (" (lower bound)" if s["capped"] else ""),
            ]
        )
    if "cold" in cs:
        c = cs["cold"]
        rows.append(
            [
                "cold start",
                c["command"],
                f"{_f(c['first_run_empty_cache']['wall_s'])} s",
                "-",
                "first run, empty persistent cache",
                "",
            ]
        )
        rows.append(["", "", f"{_f(c['second_run_warm_cache']['wall_s'])} s", "-", "second run, warm cache", ""])
        rows.append(["", "", f"{_f(c['cache_disabled']['wall_s'])} s", "-", "SGCMG_NO_CACHE=1", ""])
        if "eqx_on_error_nan_first_run" in c:
            for k, lab in (
                ("eqx_on_error_nan_first_run", "EQX_ON_ERROR=nan, empty cache"),
                ("eqx_on_error_nan_second_run", "EQX_ON_ERROR=nan, warm cache"),
            ):
                rows.append(
                    [
                        "",
                        "(profile)",
                        f"{_f(c[k]['wall_s'])} s",
                        "-",
                        lab + (f" ({c[k]['cache_entries']} entries written)" if "cache_entries" in c[k] else ""),
                        "",
                    ]
                )
        rows[-3 if "eqx_on_error_nan_first_run" not in c else -5][4] += (
            f" ({c['first_run_empty_cache'].get('cache_entries')} entries written)"
        )
        rows.append(
            [
                "",
                "python -c 'import sgcmg_jax, identification, sgcmg_cli.main'",
                f"{_f(c['import_only_s'])} s",
                "-",
                "imports only",
                "",
            ]
        )
    if "main" in cs:
        c = cs["main"]
        for k, lab in (
            ("no_cache", "persistent cache off (a fresh clone)"),
            ("empty_cache", "empty persistent cache"),
            ("warm_cache", "warm cache (second run)"),
        ):
            if k in c:
                rows.append(
                    [
                        "main job" if k == "no_cache" else "",
                        c["command"] if k == "no_cache" else "",
                        f"{_f(c[k]['wall_s'])} s",
                        "-",
                        f"{lab}; fit {_f(c[k]['fit_s'])} s, {c[k]['iterations']} it, cost {c[k]['cost']:.6g}",
                        "",
                    ]
                )
        if "reference" in c:
            r = c["reference"]
            rows.append(
                [
                    "",
                    f"reference ({r['path']})",
                    f"{_f(r['wall_s'])} s",
                    "-",
                    f"{r['iterations']} it; values now within {_f(r['max_abs_shift_in_stderr'], '.3f')} SE of it",
                    f"ours {_f(C.ratio(r['wall_s'], c['no_cache']['wall_s']))}x faster",
                ]
            )
    return rows


HEADER = ["case", "method", "run (median)", "compile", "figures", "ratio"]


def markdown(record: dict) -> str:
    m = record["machine"]
    lines = [
        f"Benchmarks ({'quick' if record.get('quick') else 'issue sizes'}): `{record['command']}`; "
        f"{m['cpu_count']} CPU(s) ({m.get('cpu_model')}), jax {m['jax']}, diffrax {m['diffrax']}, scipy "
        f"{m['scipy']}, numpy {m['numpy']}; commit {str(m.get('git_commit'))[:10]}; {record['date']}.",
        "",
    ]
    for name, c in record["cases"].items():
        lines.append(
            f"- {name}: run {c.get('date', '')} at commit {str(c.get('git_commit'))[:10]}, load average before {c.get('load_before')} after "
            f"{c.get('load_after')}, {c.get('elapsed_s', 0):.0f} s"
        )
    lines += ["", "| " + " | ".join(HEADER) + " |", "|" + "|".join("---" for _ in HEADER) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in table(record)]
    lines += ["", "| target | measured | met |", "|---|---|---|"]
    for name, c in record["cases"].items():
        for t in c.get("targets", {}).values():
            v = t.get("value", t.get("value_MiB"))
            vs = ", ".join(_f(x) for x in v) if isinstance(v, list) else _f(v)
            lines.append(
                f"| {t['target']} | {vs}{' MiB' if 'value_MiB' in t else ''} | {'yes' if t['met'] else 'no'} |"
            )
    return "\n".join(lines) + "\n"


def print_table(record):
    rows = [HEADER] + table(record)
    for r in rows:
        print(" | ".join(r))


# ------------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes: a smoke run of a few minutes")
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated subset of {','.join(CASES)}")
    ap.add_argument("--fit-cap", type=float, default=None, help="wall cap of the scipy fit, s (default 900; quick 60)")
    ap.add_argument("--out", default=None, help="JSON record (default benchmarks/results/benchmarks[_quick].json)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--worker-cfg", help=argparse.SUPPRESS)
    ap.add_argument("--worker-out", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        rec = worker(a.worker, json.loads(a.worker_cfg))
        pathlib.Path(a.worker_out).write_text(json.dumps(rec))
        return 0
    cases = [c.strip() for c in a.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad:
        ap.error(f"unknown case(s) {bad}; choose from {CASES}")
    out_path = pathlib.Path(a.out) if a.out else C.RESULTS / ("benchmarks_quick.json" if a.quick else "benchmarks.json")
    import sgcmg_jax as sj

    record = dict(cases={})
    if out_path.exists():
        try:
            old = json.loads(out_path.read_text())
            if bool(old.get("quick")) == a.quick:
                record = old
        except (OSError, ValueError):
            pass
    record.update(
        machine=C.machine_info(),
        quick=a.quick,
        command="python benchmarks/run.py" + (" --quick" if a.quick else ""),
        date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    )
    a._record = record
    fns = dict(
        forward=case_forward, sweep=case_sweep, gradient=case_gradient, fit=case_fit, cold=case_cold, main=case_main
    )
    for name in CASES:
        if name not in cases:
            continue
        lb, t0 = C.load(), time.perf_counter()
        res = fns[name](a)
        res.update(
            load_before=lb,
            load_after=C.load(),
            elapsed_s=time.perf_counter() - t0,
            date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            git_commit=record["machine"].get("git_commit"),
            invocation=" ".join(sys.argv),
        )
        record["cases"][name] = res
        record["cases"] = {k: record["cases"][k] for k in CASES if k in record["cases"]}
        out_path.parent.mkdir(parents=True, exist_ok=True)
        sj.atomic_write_text(out_path, json.dumps(record, indent=2, allow_nan=False, default=float) + "\n")
        sj.atomic_write_text(out_path.with_suffix(".md"), markdown(record))
        print(f"[{name}] done in {res['elapsed_s']:.0f} s; wrote {out_path}", flush=True)
    print()
    print_table(record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
