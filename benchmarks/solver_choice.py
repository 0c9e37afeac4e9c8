"""Does Dopri8 beat Tsit5 at equal accuracy under the fused CPU loop (issue 28)?

    python benchmarks/solver_choice.py [--parts forward,fit,jacobian,tangents] [--repeats 5]
        [--dopri8-rtols 3e-9,5e-9,7e-9,1e-8,3e-8,1e-7] [--jacobian-rtols R,...]

Everything under the package's default configuration (the fused CPU loop, ``sgcmg_jax/_runtime.py``).

``forward``: ``sj.simulate`` 1 s from rest at 3700, 4500 and 5600 rpm, 1 kHz outputs (the paper's
drive), in this process: Tsit5 at rtol = atol = 1e-8 (today's default) against Dopri8 at
``--dopri8-rtols`` (atol = rtol).  Each setting compiled first, then ``--repeats`` rounds that
time every setting once in turn (interleaved: a load change on the shared machine hits all alike);
median wall and CPU seconds.  Errors (``convergence.errors``: the gimbal rate, the rocking angles,
maxima over the grid) against Dopri8 at rtol = atol = 1e-12 per speed, as
``benchmarks/convergence.py`` does.  f evals from the tableau (``convergence.rhs_per_step``).  The
pick: the loosest Dopri8 rtol whose medians over the speeds of the rate error and of the rocking
error are both no worse than Tsit5 1e-8's; the speed-up there is the sum of Tsit5's median walls
(and CPU) over Dopri8's.

``fit``: the main job, ``python -m sgcmg_cli fit data/logs --no-plots --out DIR``, once per solver
(Tsit5 1e-8, Dopri8 at the forward pick) with an empty persistent cache (compile included, as on a
fresh clone) and once more with the cache it filled (the programs loaded: the run's own cost),
each in its own process.  The solver is switched in the child only, for the measurement:
``sgcmg_jax._simulate.default_solver`` (and its import in ``_sampled_gimbal``) replaced and
``SGCMGFitModel.solver_defaults``' rtol/atol set.  Cost, iterations, fit wall, the process's wall
and CPU, and the answers' differences from Tsit5's in Tsit5's standard errors.

``jacobian``: the fit's forward-mode Jacobian (``Problem.value_and_jac_u``: the gimbal plug-in's
default solve, ``GIMBAL_TOLERANCE_SCALE``, ``diffrax.ForwardMode()``, the default free parameters,
"levels" residuals) on the bundled logs (``data/logs``), at the fit's answer (the values and phases
of the ``fit`` part's Tsit5 run when it exists, else the paper's values with zero phases).  One child
process per solver (switched as in ``fit``): time of one Jacobian (median of ``--repeats`` after
compile, wall and CPU) and each column's relative error, ``|J_j - J_ref,j| / |J_ref,j|`` (2-norms
over the residuals), against a converged reference: Dopri8 with ``ErrorControlledForward`` at rtol
= atol = 1e-11.  Tsit5 at 1e-8 against Dopri8 at ``--jacobian-rtols`` (default: the pick and 1e-8).

``tangents``: why the fit's figures differ from the forward solve's: 4500 rpm from the steady
orbit, the forward solve and ``jax.jacfwd`` (six tangents, ``ForwardMode``) under ``STATE_SCALE``
and under the fit's ``GIMBAL_TOLERANCE_SCALE``: steps and CPU time, Tsit5 1e-8 against Dopri8 at
the pick.

Writes ``benchmarks/results/solver_choice.json`` atomically (parts run now replace their entries,
the others are kept) and prints the tables.  The machine is recorded; on the shared 2-core machine
the CPU times are the steadier figure.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
from typing import Any

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import _common as C  # noqa: E402  (puts tests/ on sys.path)
import convergence  # noqa: E402
import diffrax  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import sgcmg_jax as sj  # noqa: E402

RPMS = (3700.0, 4500.0, 5600.0)
# the gimbal plug-in's default free parameters (SGCMGFitModel.default_free)
FREE = ("friction.sigma0", "friction.sigma1", "friction.F_S", "friction.F_C", "friction.omega_s", "bearing.preload")
DEFAULT_DOPRI8_RTOLS = (3e-9, 5e-9, 7e-9, 1e-8, 3e-8, 1e-7)
TSIT5_RTOL = 1e-8
REF_RTOL = 1e-12
JAC_REF_RTOL = 1e-11
SOLVERS = {"Tsit5": diffrax.Tsit5, "Dopri8": diffrax.Dopri8}
RESULT = C.RESULTS / "solver_choice.json"

# Run first in a child process: the solver and the fit plug-in's tolerance switched for the
# measurement only (SOLVER_CHOICE=<diffrax solver class>, SOLVER_CHOICE_RTOL=<rtol = atol>).  The
# package offers no solver option for the fit, so this reaches into sgcmg_jax's private modules on
# purpose (a measurement, not a use of the API).
_SWITCH = """
import os, types
os.environ.setdefault("EQX_ON_ERROR", "nan")  # as sgcmg_cli.main does before equinox is imported
import diffrax
import sgcmg_jax._sampled_gimbal as _g
import sgcmg_jax._simulate as _s
import identification as _idn
_cls = getattr(diffrax, os.environ["SOLVER_CHOICE"])
_rtol = float(os.environ["SOLVER_CHOICE_RTOL"])
_s.default_solver = _g.default_solver = lambda: _cls()
_idn.SGCMGFitModel.solver_defaults = types.MappingProxyType(
    dict(_idn.SGCMGFitModel.solver_defaults, rtol=_rtol, atol=_rtol))
"""

_FIT_CHILD = (
    _SWITCH
    + """
import sys
from sgcmg_cli.main import main
sys.exit(main(sys.argv[1:]))
"""
)

_JAC_CHILD = (
    _SWITCH
    + """
import json, sys, time
import numpy as np
import jax.numpy as jnp
import sgcmg_jax as sj
import identification as idn
cfg = json.loads(sys.argv[1])
adjoint = sj.ErrorControlledForward() if cfg["error_controlled"] else None
model = idn.SGCMGFitModel(forward_adjoint=adjoint)
logs = idn.load_logs(cfg["logs"])
base = sj.set_params(sj.paper_params(), cfg["values"])
pr = idn.Problem(logs, list(cfg["values"]), base, options=idn.FitOptions(progress=False), model=model, kind="levels")
x = np.array([cfg["values"][n] for n in pr.transform.names])
u_phys = np.asarray(pr.transform.to_unconstrained({n: float(v) for n, v in zip(pr.transform.names, x)}, base))
nu = cfg["nuisances"] or [0.0] * (pr.n_logs * pr.n_nuis)
u = jnp.asarray(np.concatenate([u_phys, nu]))
# the program behind Problem.value_and_jac_u, called directly: that method returns the Jacobian it
# remembered for an equal u, and each repeat must solve
from identification.fitting._problem import _value_and_jac
import jax
def once():
    r, j = _value_and_jac(pr.core, u)
    jax.block_until_ready(j)
    return r, j
t0, c0 = time.perf_counter(), time.process_time()
r, jac = once()
first = time.perf_counter() - t0
walls, cpus = [], []
for _ in range(cfg["repeats"]):
    t0, c0 = time.perf_counter(), time.process_time()
    once()
    walls.append(time.perf_counter() - t0); cpus.append(time.process_time() - c0)
np.save(cfg["out"], np.asarray(jac))
print(json.dumps(dict(first_call_s=first, run_s=walls, cpu_s=cpus, n_phys=pr.n_phys,
                      names=list(pr.transform.names), shape=list(np.asarray(jac).shape),
                      cost=float(0.5 * np.sum(np.asarray(r) ** 2)))))
"""
)


def f_evals(solver, info) -> int:
    per, once = convergence.rhs_per_step(solver)
    return per * (info["accepted_steps"] + info["rejected_steps"]) + once


# ------------------------------------------------------------------------------------------------
# forward


def part_forward(a) -> dict:
    ts = C.ts_grid(1.0)
    params = sj.paper_params()
    settings = [("Tsit5", TSIT5_RTOL)] + [("Dopri8", r) for r in a.dopri8_rtols]
    refs, calls, rows = {}, {}, {}
    for rpm in RPMS:
        inputs = sj.Inputs.constant(rpm)
        tr = sj.simulate(params, inputs, ts, solver=diffrax.Dopri8(), rtol=REF_RTOL, atol=REF_RTOL, max_steps=4_000_000)
        refs[rpm] = np.asarray(tr.ys)
        for name, rtol in settings:
            solver = SOLVERS[name]()

            def call(inputs=inputs, solver=solver, rtol=rtol):
                tr = sj.simulate(params, inputs, ts, solver=solver, rtol=rtol, atol=rtol, throw=False)
                jax.block_until_ready(tr.ys)
                return tr

            t0 = time.perf_counter()
            tr = call()
            first = time.perf_counter() - t0
            info: dict[str, Any] = dict(
                ok=bool(np.asarray(tr.ok)),
                accepted_steps=int(tr.num_steps),
                rejected_steps=int(tr.num_rejected_steps),
                first_call_s=first,
            )
            info["f_evals"] = f_evals(solver, info)
            info["error"] = convergence.errors(np.asarray(tr.ys), refs[rpm])
            calls[(rpm, name, rtol)] = call
            rows[(rpm, name, rtol)] = dict(info, walls=[], cpus=[])
    for _ in range(a.repeats):  # interleaved rounds
        for key, call in calls.items():
            t0, c0 = time.perf_counter(), time.process_time()
            call()
            rows[key]["walls"].append(time.perf_counter() - t0)
            rows[key]["cpus"].append(time.process_time() - c0)
    out_rows = []
    for (rpm, name, rtol), r in rows.items():
        walls, cpus = r.pop("walls"), r.pop("cpus")
        r.update(rpm=rpm, solver=name, rtol=rtol, atol=rtol, run_s=C.stats(walls), cpu_s=C.stats(cpus))
        r["us_per_step"] = 1e6 * r["cpu_s"]["median"] / r["accepted_steps"]
        r["ns_per_f_eval"] = 1e9 * r["cpu_s"]["median"] / r["f_evals"]
        out_rows.append(r)
        print(
            f"{rpm:5.0f} rpm {name:6s} {rtol:7.0e}: {r['accepted_steps']:6d} acc {r['rejected_steps']:5d} rej "
            f"{r['f_evals']:7d} f, wall {1e3 * r['run_s']['median']:6.1f} ms cpu {1e3 * r['cpu_s']['median']:6.1f} ms, "
            f"rate {r['error']['gimbal_rate_err_rel']:.2e} rocking {r['error']['rocking_err_rel']:.2e} rel",
            flush=True,
        )

    def summary(name, rtol):
        sel = [r for r in out_rows if r["solver"] == name and r["rtol"] == rtol]
        return dict(
            solver=name,
            rtol=rtol,
            median_rate_err_rel=float(np.median([r["error"]["gimbal_rate_err_rel"] for r in sel])),
            median_rocking_err_rel=float(np.median([r["error"]["rocking_err_rel"] for r in sel])),
            sum_wall_s=sum(r["run_s"]["median"] for r in sel),
            sum_cpu_s=sum(r["cpu_s"]["median"] for r in sel),
            sum_f_evals=sum(r["f_evals"] for r in sel),
            sum_steps=sum(r["accepted_steps"] for r in sel),
        )

    base = summary("Tsit5", TSIT5_RTOL)
    summaries = [base]
    pick = None
    for rtol in sorted(a.dopri8_rtols):
        s = summary("Dopri8", rtol)
        s["rate_ok"] = s["median_rate_err_rel"] <= base["median_rate_err_rel"]
        s["rocking_ok"] = s["median_rocking_err_rel"] <= base["median_rocking_err_rel"]
        s["speedup_wall"] = base["sum_wall_s"] / s["sum_wall_s"]
        s["speedup_cpu"] = base["sum_cpu_s"] / s["sum_cpu_s"]
        s["f_eval_ratio"] = base["sum_f_evals"] / s["sum_f_evals"]
        summaries.append(s)
        if s["rate_ok"] and s["rocking_ok"]:
            pick = rtol  # ascending: the last that passes is the loosest
    for s in summaries:
        print(
            f"{s['solver']:6s} {s['rtol']:7.0e}: median rate err {s['median_rate_err_rel']:.2e}, rocking "
            f"{s['median_rocking_err_rel']:.2e}; sum cpu {1e3 * s['sum_cpu_s']:.1f} ms, wall {1e3 * s['sum_wall_s']:.1f} ms"
            + (f"; speed-up cpu {s['speedup_cpu']:.2f}x wall {s['speedup_wall']:.2f}x" if "speedup_cpu" in s else "")
        )
    picked = next((s for s in summaries if s["solver"] == "Dopri8" and s["rtol"] == pick), None)
    print(
        f"pick: Dopri8 rtol {pick:g}, speed-up {picked['speedup_cpu']:.2f}x cpu, {picked['speedup_wall']:.2f}x wall"
        if picked
        else "pick: no Dopri8 rtol matches Tsit5 1e-8's errors"
    )
    return dict(
        rpms=list(RPMS),
        reference=f"sj.simulate Dopri8 rtol = atol = {REF_RTOL:g} per speed",
        repeats=a.repeats,
        rows=out_rows,
        summaries=summaries,
        pick_rtol=pick,
        pick=picked,
        criterion="loosest Dopri8 rtol whose medians over the speeds of the rate error and of the rocking error "
        "(relative, convergence.errors) are both no worse than Tsit5 1e-8's",
    )


# ------------------------------------------------------------------------------------------------
# the fit's Jacobian


def _child_env(name: str, rtol: float) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR",)}
    env.update(SOLVER_CHOICE=name, SOLVER_CHOICE_RTOL=repr(rtol), SGCMG_NO_CACHE="1", PYTHONPATH=str(C.REPO))
    return env


def _jacobian_point(doc: dict) -> tuple[dict, list]:
    fit = doc.get("fit", {}).get("runs", {}).get("empty_cache", {}).get("Tsit5")
    if fit:
        return fit["values"], fit["nuisances"]
    names = FREE
    d = sj.params_to_dict(sj.paper_params())
    return {n: float(d[n]) for n in names}, []


def part_jacobian(a, doc: dict) -> dict:
    values, nuisances = _jacobian_point(doc)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="solver-choice-"))
    logs = sorted(str(p) for p in (C.REPO / "data" / "logs").glob("*.csv"))
    runs = {}
    variants = [("reference", "Dopri8", JAC_REF_RTOL, True, 0), ("Tsit5", "Tsit5", TSIT5_RTOL, False, a.repeats)]
    variants += [(f"Dopri8 {r:g}", "Dopri8", r, False, a.repeats) for r in a.jacobian_rtols]
    for label, name, rtol, ec, repeats in variants:
        cfg: dict[str, Any] = dict(
            logs=logs,
            values=values,
            nuisances=nuisances,
            error_controlled=ec,
            repeats=repeats,
            out=str(tmp / f"{len(runs)}.npy"),
        )
        t0 = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-c", _JAC_CHILD, json.dumps(cfg)],
            cwd=C.REPO,
            env=_child_env(name, rtol),
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            raise RuntimeError(f"jacobian child {label} failed: {r.stderr[-3000:]}")
        rec = json.loads(r.stdout.strip().splitlines()[-1])
        rec.update(solver=name, rtol=rtol, error_controlled=ec, process_wall_s=time.perf_counter() - t0)
        rec["jac"] = np.load(cfg["out"])
        if repeats:
            rec["run_s"], rec["cpu_s"] = C.stats(rec["run_s"]), C.stats(rec["cpu_s"])
        runs[label] = rec
        print(f"jacobian {label}: first call {rec['first_call_s']:.1f} s", flush=True)
    ref = runs["reference"]["jac"]
    norms = np.linalg.norm(ref, axis=0)
    names = runs["reference"]["names"]
    n_phys = runs["reference"]["n_phys"]
    labels = names + [f"nuisance[{k}]" for k in range(ref.shape[1] - n_phys)]
    out = {}
    for label, rec in runs.items():
        jac = rec.pop("jac")
        if label == "reference":
            out[label] = {k: v for k, v in rec.items() if k not in ("run_s", "cpu_s")}
            continue
        cols = np.linalg.norm(jac - ref, axis=0) / norms
        rec["column_errors"] = dict(zip(labels, [float(c) for c in cols]))
        rec["worst_physical_column_error"] = float(np.max(cols[:n_phys]))
        rec["worst_nuisance_column_error"] = float(np.max(cols[n_phys:])) if cols.size > n_phys else None
        out[label] = rec
        print(
            f"jacobian {label:12s}: wall {1e3 * rec['run_s']['median']:7.1f} ms cpu {1e3 * rec['cpu_s']['median']:7.1f} ms, "
            f"worst column error {rec['worst_physical_column_error']:.2e} (nuisances {rec['worst_nuisance_column_error']:.2e})",
            flush=True,
        )
    base = out["Tsit5"]
    for label, rec in out.items():
        if label.startswith("Dopri8"):
            rec["speedup_wall"] = base["run_s"]["median"] / rec["run_s"]["median"]
            rec["speedup_cpu"] = base["cpu_s"]["median"] / rec["cpu_s"]["median"]
            print(f"jacobian {label}: speed-up {rec['speedup_cpu']:.2f}x cpu, {rec['speedup_wall']:.2f}x wall")
    return dict(
        logs=[pathlib.Path(p).name for p in logs],
        point=dict(values=values, nuisances=nuisances),
        reference=f"Dopri8, ErrorControlledForward, rtol = atol = {JAC_REF_RTOL:g}",
        repeats=a.repeats,
        runs=out,
    )


# ------------------------------------------------------------------------------------------------
# the main job's fit


def _fit_once(name: str, rtol: float, out_dir: pathlib.Path, cache: pathlib.Path) -> dict:
    env = _child_env(name, rtol)
    env.pop("SGCMG_NO_CACHE")
    env["SGCMG_CACHE_DIR"] = str(cache)
    t0, c0 = time.perf_counter(), os.times()
    r = subprocess.run(
        [sys.executable, "-c", _FIT_CHILD, "fit", "data/logs", "--no-plots", "--out", str(out_dir)],
        cwd=C.REPO,
        env=env,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    c1 = os.times()
    if r.returncode != 0:
        raise RuntimeError(f"fit ({name}) failed: {r.stderr[-3000:]}")
    fj = json.loads((out_dir / "fit.json").read_text())
    return dict(
        solver=name,
        rtol=rtol,
        process_wall_s=wall,
        process_cpu_s=(c1.children_user - c0.children_user) + (c1.children_system - c0.children_system),
        fit_s=fj["wall_time_s"],
        iterations=fj["iterations"],
        evaluations=fj["evaluations"],
        cost=fj["cost"],
        status=fj["status"],
        values={n: p["value"] for n, p in fj["parameters"].items()},
        stderr={n: p["stderr"] for n, p in fj["parameters"].items()},
        # per log in the fit's (sorted) order: the flywheel phase (rad)
        nuisances=[float(x) for v in fj["nuisances"].values() for x in v.values()],
        load=C.load(),
    )


def part_fit(a, pick: float) -> dict:
    """Per solver: a run with an empty persistent cache (compile included, as on a fresh clone),
    then one with the cache it filled (the programs loaded, not compiled: the run's own cost)."""
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="solver-choice-fit-"))
    runs: dict = {}
    for cache_state in ("empty_cache", "warm_cache"):
        for name, rtol in (("Tsit5", TSIT5_RTOL), ("Dopri8", pick)):
            rec = _fit_once(name, rtol, tmp / f"{name}_{cache_state}", tmp / f"cache_{name}")
            runs.setdefault(cache_state, {})[name] = rec
            print(
                f"fit {name} ({cache_state}): {rec['process_wall_s']:.1f} s wall, {rec['process_cpu_s']:.1f} s cpu "
                f"(fit {rec['fit_s']:.1f} s, {rec['iterations']} iterations, cost {rec['cost']:.4f})",
                flush=True,
            )
    for cache_state, rr in runs.items():
        t, d = rr["Tsit5"], rr["Dopri8"]
        d["shift_in_tsit5_stderr"] = {n: (d["values"][n] - t["values"][n]) / t["stderr"][n] for n in t["values"]}
        d["max_abs_shift_in_stderr"] = max(abs(v) for v in d["shift_in_tsit5_stderr"].values())
        d["stderr_ratio"] = {n: d["stderr"][n] / t["stderr"][n] for n in t["stderr"]}
        d["speedup_process_wall"] = t["process_wall_s"] / d["process_wall_s"]
        d["speedup_process_cpu"] = t["process_cpu_s"] / d["process_cpu_s"]
        d["speedup_fit_wall"] = t["fit_s"] / d["fit_s"]
        print(
            f"fit ({cache_state}): Dopri8 {d['speedup_process_wall']:.2f}x process wall, "
            f"{d['speedup_process_cpu']:.2f}x cpu, {d['speedup_fit_wall']:.2f}x fit wall; answers within "
            f"{d['max_abs_shift_in_stderr']:.3f} Tsit5 SE"
        )
    return dict(
        command="python -m sgcmg_cli fit data/logs --no-plots --out DIR (SGCMG_CACHE_DIR: a fresh folder per "
        "solver, empty then warm)",
        runs=runs,
    )


# ------------------------------------------------------------------------------------------------
# why the fit differs from the forward solve: the fit's tolerance scale and the tangents


def part_tangents(a, pick: float) -> dict:
    """4500 rpm, 1 s from the steady rocking orbit, 1 kHz outputs, the six default free parameters
    (in ln p): the forward solve and ``jax.jacfwd`` of the gimbal angle through it
    (``diffrax.ForwardMode()``), under ``STATE_SCALE`` and under the fit's ``GIMBAL_TOLERANCE_SCALE``:
    steps and CPU time (best of ``--repeats`` after compile), Tsit5 1e-8 against Dopri8 at the pick."""
    names = FREE
    base = sj.paper_params()
    u0 = jnp.log(jnp.array([float(sj.params_to_dict(base)[n]) for n in names]))
    ts = jnp.asarray(C.ts_grid(1.0))
    inputs = sj.Inputs.constant(4500.0)

    def run(u, solver, rtol, adjoint, scale):
        p = sj.set_params(base, dict(zip(names, jnp.exp(u))))
        y0 = sj.steady_initial_state(p, inputs)
        return sj.simulate(
            p, inputs, ts, y0=y0, solver=solver, rtol=rtol, atol=rtol, adjoint=adjoint, tolerance_scale=scale,
            throw=False,
        )  # fmt: skip

    def best_cpu(f):
        jax.block_until_ready(f())
        cpus = []
        for _ in range(a.repeats):
            c0 = time.process_time()
            jax.block_until_ready(f())
            cpus.append(time.process_time() - c0)
        return C.stats(cpus)

    rows = []
    for scale_name, scale in (("STATE_SCALE", sj.STATE_SCALE), ("GIMBAL_TOLERANCE_SCALE", sj.GIMBAL_TOLERANCE_SCALE)):
        for name, rtol in (("Tsit5", TSIT5_RTOL), ("Dopri8", pick)):
            solver = SOLVERS[name]()
            fwd = jax.jit(lambda u, solver=solver, rtol=rtol, scale=scale: run(u, solver, rtol, None, scale))
            jac = jax.jit(
                jax.jacfwd(
                    lambda u, solver=solver, rtol=rtol, scale=scale: (
                        run(u, solver, rtol, diffrax.ForwardMode(), scale).theta
                    )
                )
            )
            tr = fwd(u0)
            row: dict[str, Any] = dict(
                tolerance_scale=scale_name,
                solver=name,
                rtol=rtol,
                accepted_steps=int(tr.num_steps),
                rejected_steps=int(tr.num_rejected_steps),
                forward_cpu_s=best_cpu(lambda fwd=fwd: fwd(u0).ys),
                jacfwd_cpu_s=best_cpu(lambda jac=jac: jac(u0)),
            )
            row["f_evals"] = f_evals(solver, row)
            rows.append(row)
            print(
                f"{scale_name:22s} {name:6s} {rtol:7.0e}: {row['accepted_steps']:6d} acc {row['rejected_steps']:5d} rej, "
                f"forward cpu {1e3 * row['forward_cpu_s']['min']:6.1f} ms, jacfwd cpu {1e3 * row['jacfwd_cpu_s']['min']:6.1f} ms",
                flush=True,
            )
    return dict(case="4500 rpm, 1 s from the steady orbit, 1 kHz outputs, six tangents (ln p)", rows=rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--parts", default="forward,fit,jacobian,tangents")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--dopri8-rtols", default=",".join(f"{r:g}" for r in DEFAULT_DOPRI8_RTOLS))
    ap.add_argument("--jacobian-rtols", default=None, help="Dopri8 rtols of the jacobian part (default: pick, 1e-8)")
    a = ap.parse_args()
    a.dopri8_rtols = [float(x) for x in a.dopri8_rtols.split(",")]
    parts = a.parts.split(",")
    doc = json.loads(RESULT.read_text()) if RESULT.exists() else {}
    cmd = "python benchmarks/solver_choice.py " + " ".join(sys.argv[1:])
    machine = dict(C.machine_info(), load_at_start=C.load(), note="2-core machine shared with other jobs")
    if "forward" in parts:
        doc["forward"] = dict(part_forward(a), command=cmd, machine=machine)
    pick = (doc.get("forward") or {}).get("pick_rtol") or TSIT5_RTOL
    if "fit" in parts:
        doc["fit"] = dict(part_fit(a, pick), command=cmd, machine=machine)
    if "jacobian" in parts:
        given = a.jacobian_rtols
        a.jacobian_rtols = [float(x) for x in given.split(",")] if given else sorted({pick, TSIT5_RTOL})
        doc["jacobian"] = dict(part_jacobian(a, doc), command=cmd, machine=machine)
    if "tangents" in parts:
        doc["tangents"] = dict(part_tangents(a, pick), command=cmd, machine=machine)
    sj.atomic_write_text(RESULT, json.dumps(doc, indent=1) + "\n")
    print(f"wrote {RESULT}")


if __name__ == "__main__":
    main()
