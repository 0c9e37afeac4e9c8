"""Cost of one solver step, side by side: diffeqsolve variants, the lean loop, batched sweeps.

    python benchmarks/step_cost.py [--quick]

Forward solve: coupled model, default parameters, 4500 rpm, from rest, outputs at 1 kHz
(``--quick``: 0.2 s, else 1 s).  Every variant is compiled first, then all are run in turn,
``--repeats`` rounds, interleaved (the machine is shared: absolute times drift, ratios within a
round do not); figures are medians of wall and process CPU time divided by the attempted steps
(accepted + rejected).  The reference "fori" row is the vector field alone: 6 evaluations per
iteration of a ``lax.fori_loop`` (what a Tsit5 step needs), no control.

Sweep: ``sj.sweep`` over flywheel speeds 1000..6000 rpm from the steady orbit, 0.5 s (``--quick``:
0.1 s), with ``chunk_size`` = batch = number of points (1, 8, 64, 256); per point-step = run time
/ total attempted steps of the batch.  A vmapped loop runs every lane until the slowest finishes:
``lockstep_efficiency`` = steps done / (lanes x steps of the slowest lane).

Batched vector field (``--lanes``): the vector field alone, ``vmap``-ped over B lanes (speeds
1000..6000 rpm, gimbal at 0.1 rad/s) in a ``lax.fori_loop``, per lane-evaluation: does a batch make
the physics cheaper per point (it would, were XLA's CPU code vectorised across the lanes)?  Beside
it, one solve of B = 64 points as a single ODE on the (64, 9) state with one shared step size (the
error norm the largest lane RMS: every lane held to its own tolerance), against ``vmap`` of
``simulate`` over the same points (each lane its own steps): the lockstep form the issue proposed.

Writes ``benchmarks/results/step_cost.json`` (atomically) and prints the table.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import diffrax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import sgcmg_jax as sj  # noqa: E402
from sgcmg_jax import STATE_SCALE, SGCMGModel, frozen_rms_norm, make_args, vector_field  # noqa: E402


def _diffrax_variant(solver, tol, saveat="ts", adjoint=None):
    scale = jnp.asarray(STATE_SCALE)

    @jax.jit
    def run(p, inp, ts, y0):
        args = make_args(SGCMGModel(), p, inp)
        field = lambda t, z, a: vector_field(t, z * scale, a) / scale  # noqa: E731
        sa = diffrax.SaveAt(ts=ts) if saveat == "ts" else diffrax.SaveAt(t1=True)
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field),
            solver,
            ts[0],
            ts[-1],
            None,
            y0 / scale,
            args=args,
            saveat=sa,
            max_steps=sj.DEFAULT_MAX_STEPS,
            throw=False,
            stepsize_controller=diffrax.PIDController(rtol=tol, atol=tol, norm=frozen_rms_norm),
            adjoint=adjoint or diffrax.RecursiveCheckpointAdjoint(),
        )
        return sol.ys, sol.stats["num_accepted_steps"] + sol.stats["num_rejected_steps"]

    return run


def _simulate_variant(**kw):
    def run(p, inp, ts, y0):
        tr = sj.simulate(p, inp, ts, y0=y0, throw=False, **kw)
        return tr.ys, tr.num_steps + tr.num_rejected_steps

    return run


def _lean_t1(solver, tol):
    """The lean loop with outputs at t0 and t1 only (what the output grid costs)."""

    def run(p, inp, ts, y0):
        tr = sj.simulate(
            p, inp, ts[jnp.asarray([0, -1])], y0=y0, throw=False, engine="lean", solver=solver, rtol=tol, atol=tol
        )
        return tr.ys, tr.num_steps + tr.num_rejected_steps

    return run


def _fori(n_iter):
    from _common import field_evaluations

    @jax.jit
    def run(p, inp, ts, y0):
        return field_evaluations(make_args(SGCMGModel(), p, inp), y0, n_iter), jnp.asarray(n_iter)

    return run


def lanes_case(lanes, repeats: int) -> dict:
    """Per lane-evaluation cost of the vmapped vector field, and a shared-step batch against vmap."""
    import _common as C

    def median_run(f, *args):
        # (last result, median wall s, median CPU s) of ``repeats`` runs after a compiling one
        out, rec = C.timed(lambda: jax.block_until_ready(f(*args)), repeats)
        return out, rec["run_s"]["median"], rec["cpu_s"]["median"]

    p = sj.paper_params()
    rows = []
    for b in lanes:
        inputs = jax.vmap(sj.Inputs.constant)(jnp.linspace(1000.0, 6000.0, b))
        args = jax.vmap(lambda inp: make_args(SGCMGModel(), p, inp))(inputs)
        y0 = jax.vmap(lambda inp: sj.steady_initial_state(p, inp, gimbal_rate=0.1))(inputs)
        n = max(2000, 200_000 // b)

        @jax.jit
        def loop(y, args=args, n=n):
            def body(i, y):
                return y + 1e-9 * jax.vmap(lambda yy, aa: vector_field(i * 1e-6, yy, aa))(y, args)

            return jax.lax.fori_loop(0, n, body, y)

        _, w, c = median_run(loop, y0)
        rows.append(
            dict(lanes=b, evaluations=n, ns_per_lane_eval_wall=w / n / b * 1e9, ns_per_lane_eval_cpu=c / n / b * 1e9)
        )
        print(
            f"  vector field, {b:4d} lanes: {rows[-1]['ns_per_lane_eval_wall']:.1f} ns per lane-evaluation", flush=True
        )

    b, duration = 64, 0.5
    ts = jnp.linspace(0.0, duration, 501)
    inputs = jax.vmap(sj.Inputs.constant)(jnp.linspace(1000.0, 6000.0, b))
    y0 = jax.vmap(lambda inp: sj.steady_initial_state(p, inp))(inputs)
    scale = jnp.asarray(STATE_SCALE)

    @jax.jit
    def vmapped(inputs, y0):
        tr = jax.vmap(lambda inp, y: sj.simulate(p, inp, ts, y0=y, throw=False))(inputs, y0)
        return tr.ys, tr.num_steps

    def norm(e):  # (lanes, 9): every lane held to its own tolerance
        r = jnp.sqrt(jnp.mean(e * e, axis=-1))
        return jax.lax.stop_gradient(jnp.max(jnp.where(jnp.isfinite(r), r, 0.0)))

    @jax.jit
    def lockstep(inputs, y0):
        args = jax.vmap(lambda inp: make_args(SGCMGModel(), p, inp))(inputs)

        def field(t, z, a):
            return jax.vmap(lambda zz, aa: vector_field(t, zz * scale, aa) / scale)(z, a)

        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field),
            diffrax.Tsit5(),
            0.0,
            ts[-1],
            None,
            y0 / scale,
            args=args,
            saveat=diffrax.SaveAt(ts=ts),
            stepsize_controller=diffrax.PIDController(rtol=sj.DEFAULT_RTOL, atol=sj.DEFAULT_ATOL, norm=norm),
            max_steps=sj.DEFAULT_MAX_STEPS,
            throw=False,
        )
        return jnp.moveaxis(sol.ys, 0, 1) * scale, sol.stats["num_accepted_steps"]

    batch = {}
    for name, f in (("vmap", vmapped), ("lockstep", lockstep)):
        (ys, steps), w, c = median_run(f, inputs, y0)
        steps = np.asarray(steps)
        lane_steps = float(steps.sum()) if steps.ndim else float(steps) * b
        batch[name] = dict(
            wall_s=w,
            cpu_s=c,
            steps_max=int(steps.max()),
            lane_steps=lane_steps,
            us_per_lane_step_wall=w / lane_steps * 1e6,
            us_per_point_wall=w / b * 1e6,
            ys=np.asarray(ys),
        )
        print(f"  {name:8s} 64 x {duration} s: {w:.2f} s, {int(steps.max())} steps (largest lane)", flush=True)
    diff = float(np.max(np.abs(batch["lockstep"]["ys"][..., 5] - batch["vmap"]["ys"][..., 5])))
    for v in batch.values():
        v.pop("ys")
    return dict(vector_field=rows, batch_64=dict(points=b, duration_s=duration, max_rate_diff_rad_s=diff, **batch))


def _time_round(fns: dict, args_of, rec: dict):
    for k, f in fns.items():
        t, c = time.perf_counter(), time.process_time()
        jax.block_until_ready(f(*args_of(k)))
        rec[k]["wall"].append(time.perf_counter() - t)
        rec[k]["cpu"].append(time.process_time() - c)


def forward_case(duration: float, repeats: int) -> dict:
    p, inp = sj.paper_params(), sj.Inputs.constant(4500.0)
    ts = jnp.linspace(0.0, duration, int(round(duration * 1000)) + 1)
    y0 = sj.initial_state()
    tol = sj.DEFAULT_RTOL
    fns = {
        "simulate default (diffeqsolve Tsit5 1e-8, ts grid)": _simulate_variant(),
        "diffeqsolve SaveAt(t1=True)": _diffrax_variant(diffrax.Tsit5(), tol, saveat="t1"),
        "diffeqsolve ForwardMode adjoint": _diffrax_variant(diffrax.Tsit5(), tol, adjoint=diffrax.ForwardMode()),
        "diffeqsolve Dopri5 1e-8": _diffrax_variant(diffrax.Dopri5(), tol),
        "diffeqsolve Dopri8 1e-7": _diffrax_variant(diffrax.Dopri8(), 1e-7),
        "lean Tsit5 1e-8 (ts grid)": _simulate_variant(engine="lean"),
        "lean Tsit5 1e-8, ForwardMode (lax.while_loop)": _simulate_variant(
            engine="lean", adjoint=diffrax.ForwardMode()
        ),
        "lean Tsit5 1e-8, outputs t0,t1 only": _lean_t1(diffrax.Tsit5(), tol),
        "lean Dopri5 1e-8": _simulate_variant(engine="lean", solver=diffrax.Dopri5()),
        "lean Dopri8 1e-7": _simulate_variant(engine="lean", solver=diffrax.Dopri8(), rtol=1e-7, atol=1e-7),
        "fori_loop: 6 vector-field evals per iteration (no solver)": _fori(int(26_000 * duration)),
    }
    rec = {k: dict(wall=[], cpu=[]) for k in fns}
    out: dict = {}
    steps, first, ys = {}, {}, {}
    for k, f in fns.items():
        t = time.perf_counter()
        o = jax.block_until_ready(f(p, inp, ts, y0))
        first[k] = time.perf_counter() - t
        steps[k] = int(o[1])
        ys[k] = np.asarray(o[0])
        print(f"  compiled {k}: {first[k]:.1f} s, {steps[k]} steps", flush=True)
    for _ in range(repeats):
        _time_round(fns, lambda k: (p, inp, ts, y0), rec)
    ref_ys = ys["simulate default (diffeqsolve Tsit5 1e-8, ts grid)"]
    amp = np.maximum(np.abs(ref_ys).max(axis=0), 1e-300)
    for k in fns:
        w, c = statistics.median(rec[k]["wall"]), statistics.median(rec[k]["cpu"])
        row = dict(
            steps=steps[k],
            wall_ms=w * 1e3,
            cpu_ms=c * 1e3,
            us_per_step_wall=w / steps[k] * 1e6,
            us_per_step_cpu=c / steps[k] * 1e6,
            first_call_s=first[k],
            wall_s=rec[k]["wall"],
            cpu_s=rec[k]["cpu"],
        )
        if k.startswith("lean") and "Tsit5" in k and ys[k].shape == ref_ys.shape:
            row["max_rel_diff_vs_default"] = float(np.max(np.abs(ys[k] - ref_ys) / amp))
        out[k] = row
    return dict(duration_s=duration, rpm=4500.0, output_dt_s=1e-3, repeats=repeats, rows=out)


def sweep_case(duration: float, batches, repeats: int) -> dict:
    p = sj.paper_params()
    ts = np.linspace(0.0, duration, int(round(duration * 1000)) + 1)
    rows = []
    for b in batches:
        speeds = np.linspace(1000.0, 6000.0, b)
        fns = {
            e: (
                lambda e=e: sj.sweep(
                    p, None, speeds, ts=ts, t_stable=duration / 2, chunk_size=b, progress=False, engine=e
                )
            )
            for e in ("diffrax", "lean")
        }
        res = {}
        for e, f in fns.items():
            t = time.perf_counter()
            res[e] = f()
            res[e + "_first"] = time.perf_counter() - t
        rec = {e: dict(wall=[], cpu=[]) for e in fns}
        for _ in range(repeats):
            for e, f in fns.items():
                t, c = time.perf_counter(), time.process_time()
                f()
                rec[e]["wall"].append(time.perf_counter() - t)
                rec[e]["cpu"].append(time.process_time() - c)
        for e in fns:
            r = res[e]
            st = r.table["num_steps"] + r.table["num_rejected_steps"]
            w, c = statistics.median(rec[e]["wall"]), statistics.median(rec[e]["cpu"])
            row = dict(
                engine=e,
                batch=b,
                points=b,
                steps_total=int(st.sum()),
                steps_max=int(st.max()),
                lockstep_efficiency=float(st.sum() / (st.max() * b)),
                wall_s=w,
                cpu_s=c,
                us_per_point_step_wall=w / st.sum() * 1e6,
                us_per_point_step_cpu=c / st.sum() * 1e6,
                us_per_lockstep_lane_step_cpu=c / (st.max() * b) * 1e6,
                first_call_s=res[e + "_first"],
                failed=int(r.failed.size),
            )
            rows.append(row)
            print(
                f"  sweep batch {b:4d} {e:8s}: {row['us_per_point_step_cpu']:.3f} us/point-step (cpu), "
                f"{row['us_per_point_step_wall']:.3f} (wall), lockstep eff {row['lockstep_efficiency']:.2f}",
                flush=True,
            )
        a, bb = (np.asarray(res[e].table["fluctuation_std_deg_s"]) for e in ("diffrax", "lean"))
        rows[-1]["max_rel_diff_fluctuation_std_vs_diffrax"] = float(np.max(np.abs(a - bb) / np.abs(a)))
    return dict(duration_s=duration, rpm_range=[1000.0, 6000.0], y0="steady", rows=rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--batches", type=str, default="1,8,64,256")
    ap.add_argument("--lanes", type=str, default="1,8,64,512", help="lane counts of the batched vector field")
    ap.add_argument("--only-lanes", action="store_true", help="run the batched-vector-field case only, into its record")
    a = ap.parse_args(argv)
    reps = a.repeats or (3 if a.quick else 5)
    import _common as C

    name = "step_cost_quick.json" if a.quick else "step_cost.json"
    if a.only_lanes:
        path = C.RESULTS / name
        record = json.loads(path.read_text()) if path.exists() else {}
        print("[step_cost] lanes", flush=True)
        record["lanes"] = dict(
            machine=C.machine_info(), load_before=C.load(), **lanes_case([int(x) for x in a.lanes.split(",")], reps)
        )
        record["lanes"]["load_after"] = C.load()
        sj.atomic_write_text(path, json.dumps(record, indent=1))
        print(f"wrote {path}")
        return
    record = dict(machine=C.machine_info(), load_before=C.load())
    print("[step_cost] forward", flush=True)
    record["forward"] = forward_case(0.2 if a.quick else 1.0, reps)
    print("[step_cost] sweep", flush=True)
    record["sweep"] = sweep_case(0.1 if a.quick else 0.5, [int(x) for x in a.batches.split(",")], 1 if a.quick else 3)
    print("[step_cost] lanes", flush=True)
    record["lanes"] = lanes_case([int(x) for x in a.lanes.split(",")], reps)
    record["load_after"] = C.load()

    print(f"\nus per step (median of {reps}, interleaved); forward {record['forward']['duration_s']:g} s")
    print(f"{'variant':60s} {'steps':>7s} {'us/step cpu':>12s} {'us/step wall':>13s}")
    for k, r in record["forward"]["rows"].items():
        extra = f"  max rel diff {r['max_rel_diff_vs_default']:.1e}" if "max_rel_diff_vs_default" in r else ""
        print(f"{k:60s} {r['steps']:7d} {r['us_per_step_cpu']:12.3f} {r['us_per_step_wall']:13.3f}{extra}")
    print(f"\nsweep per point-step, {record['sweep']['duration_s']:g} s per point")
    print(f"{'batch':>5s} {'engine':8s} {'us/pt-step cpu':>15s} {'wall':>8s} {'lockstep eff':>13s}")
    for r in record["sweep"]["rows"]:
        print(
            f"{r['batch']:5d} {r['engine']:8s} {r['us_per_point_step_cpu']:15.3f} {r['us_per_point_step_wall']:8.3f}"
            f" {r['lockstep_efficiency']:13.2f}"
        )
    sj.atomic_write_text(C.RESULTS / name, json.dumps(record, indent=1))
    print(f"\nwrote {C.RESULTS / name}")


if __name__ == "__main__":
    main()
