"""Experiment design with switch times as design variables (issue 31, item 3): L-BFGS-B from
several starts, then the Cramer-Rao table of the bundled set, the issue-13 design and the new one.

    python benchmarks/experiment_design_switching.py optimise --start A [--iterations 15] [--rtol 1e-7] [--hold NAME ...]
        [--spin-angles RAD ...] [--from-iterate K]
    python benchmarks/experiment_design_switching.py table
    python benchmarks/experiment_design_switching.py physics
    python benchmarks/experiment_design_switching.py phase [--folders DIR ...] [--angles RAD ...]
    python benchmarks/experiment_design_switching.py path [--record START_RECORD] [--every 5] [--angles RAD ...]
    python benchmarks/experiment_design_switching.py ruggedness [--start A] [--rtols 1e-7 1e-9] [--hold speed_rpm]
    python benchmarks/experiment_design_switching.py mc [--seeds 10] [--experiments DIR] [--variant V] [--record PATH]
    python benchmarks/experiment_design_switching.py refit --record MC_RECORD --seeds 0 [--starts 4]
    python benchmarks/experiment_design_switching.py noise [--variants V ...] [--seeds 8] [--experiments DIR] [--record PATH]

``optimise``: four logs of 1.75 s (7 s, the bundled set's total), six smooth phase switches per log
(``sgcmg_design.SwitchingSchedule``, tanh time constant 2 ms), per log the flywheel speed,
frequency, voltage, seven phase levels and six switch times (64 variables), within the issue-13
request's limits (3000-6000 rpm, 50-400 V, 41-46 kHz, |phase| <= pi/2, |gimbal rate| <= 4 rad/s);
D-optimal for the six parameters at the truth ``data/params_true.json`` (the goal is stated
there), solver rtol = atol = 1e-7 while optimising.  ``sgcmg_design.optimise_lbfgs``: gtol 1e-3,
ftol 1e-3 (absolute, in log det), first step at most 5 % of each range.  Each start's record ``benchmarks/results/experiment_design_switching/start_X.json`` is
rewritten after every iteration (resumable: a finished start is skipped, an unfinished one
restarts from its last iterate).

``mc``: a small Monte Carlo of the designed set (synthesize at the truth, fit from the paper's
values), RMS error against the CRLB, to ``benchmarks/results/experiment_design_switching_mc.json``.

``mc --variant V``: the same with one part of the synthesis switched off (``VARIANTS``), to
``..._mc_V.json``.

``refit``: seeds of an ``mc`` record fitted again from several starts (``identification.multistart``),
into the record's ``refits``.

``noise`` (issue 31.3, why the errors exceed the bound): per ``VARIANTS`` entry (the synthesis as
``mc``'s, or with the speed noise, the ripple, the hall sensor's 0.1 rpm rounding or the encoder's
quantisation off, or solved at 1e-11, or noiseless) and seed (``mc``'s seeds), the fit's error by
one Gauss-Newton step from the truth (``linearised_errors``: the fit's error to first order, about
a second per seed instead of a fit's minutes), the RMS / CRLB with the chi-square 95 % interval
of an RMS from n seeds (``rms_interval``); the linearised errors against the full fits of ``mc``
where both exist; and the prediction of ``sgcmg_design.speed_noise_covariance``.  Resumable, to
``benchmarks/results/experiment_design_switching_noise.json``.  The ``no_speed_noise`` variant
sets a constant of the synthesizer's that has no public switch (looked up by name: a diagnostic).

``physics``: hard reversals at fixed frequencies, the correlation against the reachable slip; the
slips of the three sets go into ``table``'s record (run it after ``table``, which rewrites that
record for the best design).

``ruggedness``: at a start's end, the objective along its own projected gradient at several step
sizes and tolerances, against the gradient's prediction (why L-BFGS-B stops), to
``benchmarks/results/experiment_design_switching_ruggedness.json``.

``phase``: each set's information with every log's initial flywheel angle moved (how much of a
design hangs on the flywheel's angle when the drive starts), to
``benchmarks/results/experiment_design_switching_phase.json``.

``path``: every few iterates of a start's record, at several initial flywheel angles (as
``phase``): the design along the optimiser's path that keeps the goal at every angle (the robust
pick, written to ``.../experiment_design_switching/experiments_robust_STEM/``), to
``benchmarks/results/experiment_design_switching_path_STEM.json`` (STEM: the start record's).

``table``: the best finished start's (or variant's) descriptions (the smooth drive as a one-sample staircase) to
``.../experiment_design_switching/experiments/designed_K.json``, and the CRLB and the F_C-omega_s
correlation of the three sets at the truth and at the paper's values
(``identification.information_matrix``, default tolerance) to
``benchmarks/results/experiment_design_switching.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import importlib
import json
import math
import os
import pathlib
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
sys.path[:0] = [str(REPO)]

import numpy as np  # noqa: E402

import identification as idf  # noqa: E402
import sgcmg_jax as sj  # noqa: E402
from sgcmg_design import (  # noqa: E402
    ScheduleLimits,
    SwitchingSchedule,
    lbfgs_objective,
    optimise_lbfgs,
    speed_noise_covariance,
)

DIR = HERE / "results" / "experiment_design_switching"
OUT = HERE / "results" / "experiment_design_switching.json"
FREE = ["friction.sigma0", "friction.sigma1", "friction.F_S", "friction.F_C", "friction.omega_s", "bearing.preload"]
LIMITS = ScheduleLimits(
    flywheel_speed_rpm=(3000.0, 6000.0),
    voltage_V=(50.0, 400.0),
    frequency_Hz=(41000.0, 46000.0),
    phase_rad=(-math.pi / 2, math.pi / 2),
    gimbal_rate_rad_s=4.0,
)
N_LOGS, N_SWITCHES, DURATION = 4, 6, 1.75
# the starts: speeds (rpm), frequencies (Hz), voltages (V), phase amplitude (rad)
STARTS = {
    "A": ([3000, 4000, 5000, 6000], [41000, 41000, 41000, 45000], [400] * 4, 1.5),
    "B": ([3500, 4200, 4800, 5500], [41500] * 4, [400] * 4, 1.2),
    "C": ([6000, 5000, 4000, 3000], [42000, 44000, 42000, 44000], [350] * 4, 1.4),
    "D": ([3300, 3900, 4700, 5500], [43500] * 4, [390] * 4, 1.4),
}


def _write(path: pathlib.Path, doc) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(doc, fh, indent=1)
    os.replace(tmp, path)


def _end(rec: dict) -> tuple[float, dict]:
    """(objective, values) of a start's record: a finished start's result, an unfinished one's best
    iterate so far."""
    if rec.get("finished"):
        return rec["result"]["objective"], rec["result"]["values"]
    it = max(rec["iterations"], key=lambda i: i["objective"])
    return it["objective"], it["values"]


def _variant_start(plain: dict, from_iterate: int | None) -> dict:
    """A variant's first design: its plain start's end, or that start's iterate K (0: the start)."""
    if from_iterate is None:
        return _end(plain)[1]
    return plain["start_values"] if from_iterate == 0 else plain["iterations"][from_iterate - 1]["values"]


def schedule() -> SwitchingSchedule:
    return SwitchingSchedule(N_LOGS, N_SWITCHES, DURATION, LIMITS)


def optimise(
    start: str,
    iterations: int,
    rtol: float = 1e-7,
    hold: tuple[str, ...] = (),
    spin_angles: tuple[float, ...] = (0.0,),
    from_iterate: int | None = None,
) -> None:
    """One start (resumable).  With ``rtol`` other than 1e-7, a ``hold`` (name parts of variables
    held at their values) or several ``spin_angles`` (the information averaged over the flywheel's
    angle at the start, ``SwitchingSchedule.blocks``), a variant: it starts from the plain start's
    end (its best iterate if unfinished), or from its iterate ``from_iterate`` (0: the start
    design), and keeps its own record under ``DIR / "variants"``, which ``table`` reads too."""
    truth = sj.load_params(REPO / "data" / "params_true.json")
    sch = schedule()
    variant = rtol != 1e-7 or bool(hold) or tuple(spin_angles) != (0.0,)
    name = f"start_{start}" + (
        f"_rtol{rtol:g}"
        + "".join(f"_hold-{h}" for h in hold)
        + (f"_spin{len(spin_angles)}" if tuple(spin_angles) != (0.0,) else "")
        + (f"_from{from_iterate}" if from_iterate is not None else "")
        if variant
        else ""
    )
    rec_path = (DIR / "variants" if variant else DIR) / f"{name}.json"
    rec = json.loads(rec_path.read_text()) if rec_path.exists() else None
    if rec and rec.get("finished"):
        print(f"{name}: finished already ({rec['result']['message']})")
        return
    x0 = sch.start(*STARTS[start])
    if variant:
        x0 = _variant_start(json.loads((DIR / f"start_{start}.json").read_text()), from_iterate)
    previous = []
    if rec and rec.get("iterations"):
        x0 = rec["iterations"][-1]["values"]
        previous = rec["iterations"]
        print(f"start {start}: resuming from iteration {len(previous)}", flush=True)
    n_previous = len(previous)
    rec = {
        "start": start,
        "start_values": sch.start(*STARTS[start]),
        "rtol": rtol,
        "held": list(hold),
        "spin_angles_rad": list(spin_angles),
        "from_iterate": from_iterate,
        "iterations": previous,
        "finished": False,
    }
    _write(rec_path, rec)
    blocks, _ = sch.blocks(FREE, truth, options=idf.FitOptions(rtol=rtol, atol=rtol), spin_angles_rad=spin_angles)
    bounds = {n: ((x0[n], x0[n]) if any(h in n for h in hold) else b) for n, b in sch.bounds.items()}
    t0 = time.perf_counter()

    def cb(it, obj, vals):
        rec["iterations"].append({"objective": obj, "wall_s": time.perf_counter() - t0, "values": vals})
        _write(rec_path, rec)
        print(
            f"{name} iteration {len(rec['iterations'])}: objective {obj:.4f} ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )

    res = optimise_lbfgs(
        blocks,
        bounds,
        x0,
        criterion="D",
        max_iterations=iterations,
        gtol=1e-3,
        ftol=1e-3,
        first_step=0.05,
        callback=cb,
    )
    rec["finished"] = True
    rec["result"] = {
        "objective": res.objective,
        "criterion": res.criterion,
        "penalty": res.penalty,
        "start_objective": res.start_objective,
        "iterations": res.iterations,
        "evaluations": res.evaluations,
        "converged": res.converged,
        "message": res.message,
        "projected_gradient": res.projected_gradient,
        "wall_s": res.wall_s,
        "values": res.values,
        "resumed_after": n_previous,
    }
    _write(rec_path, rec)
    print(
        f"{name}: {res.message}; objective {res.start_objective:.3f} -> {res.objective:.3f} "
        f"in {res.iterations} iterations, {res.evaluations} evaluations, {res.wall_s:.0f} s",
        flush=True,
    )


def _summary(info: idf.Information) -> dict:
    c = info.correlation
    i, j = info.names.index("friction.F_C"), info.names.index("friction.omega_s")
    off = np.abs(c - np.eye(len(info.names)))
    return {
        "crlb_relative": dict(zip(info.names, info.crlb_relative.tolist())),
        "corr_F_C_omega_s": float(c[i, j]),
        "max_abs_correlation": float(off.max()),
        "log_det_fisher": float(np.linalg.slogdet(info.fisher)[1]),
    }


def table() -> None:
    truth = sj.load_params(REPO / "data" / "params_true.json")
    sch = schedule()
    starts = {}
    for p in sorted(glob.glob(str(DIR / "start_*.json"))):
        r = json.loads(pathlib.Path(p).read_text())
        starts[r["start"]] = r
    # the variants (another rtol, variables held) continue a start: the best end of all is the design
    # (their objectives differ from the plain runs' by the tolerance's error, ~0.015 in log det)
    # (not those averaged over the flywheel's angle: another criterion, whose objectives do not compare)
    for p in sorted(glob.glob(str(DIR / "variants" / "start_*.json"))):
        r = json.loads(pathlib.Path(p).read_text())
        if len(r.get("spin_angles_rad", [0.0])) == 1:
            starts[pathlib.Path(p).stem.removeprefix("start_")] = r
    # a finished start's end, or an unfinished start's best iterate so far (recorded as such)
    ends = {k: _end(r) for k, r in starts.items() if r.get("finished") or r["iterations"]}
    if not starts:  # no start has recorded an iterate yet: start A's own design
        starts = {"A": {"start": "A", "start_values": sch.start(*STARTS["A"]), "iterations": [], "finished": False}}
    if ends:
        best = max(ends, key=lambda k: ends[k][0])
        values = ends[best][1]
    else:  # no iterate yet: the first start's own design
        best = sorted(starts)[0]
        values = starts[best]["start_values"]
    done = starts
    for k, d in enumerate(sch.descriptions(values)):
        _write(DIR / "experiments" / f"designed_{k + 1}.json", d)
    for k, d in enumerate(sch.descriptions(done[best]["start_values"])):
        _write(DIR / "experiments_start" / f"start_{k + 1}.json", d)
    sets = {
        "bundled": [p for p in sorted(glob.glob(str(REPO / "data" / "experiments" / "*.json"))) if "mount" not in p],
        "issue13": sorted(glob.glob(str(HERE / "results" / "experiment_design" / "experiments" / "*.json"))),
        "switching": sorted(glob.glob(str(DIR / "experiments" / "*.json"))),
        "switching_start": [d for d in sch.descriptions(done[best]["start_values"])],
    }
    out = {
        "format": "sgcmg-experiment-design-switching/1",
        "command": "python benchmarks/experiment_design_switching.py table",
        "design": {
            "logs": N_LOGS,
            "switches_per_log": N_SWITCHES,
            "duration_s": DURATION,
            "switch_width_s": sch.width_s,
            "limits": LIMITS.__dict__,
            "planned_at": "data/params_true.json",
            "criterion": "D",
            "optimiser": "L-BFGS-B (scipy), gtol 1e-3, ftol 1e-3 (absolute, log det), first step 5 % of each range, solver rtol = atol = 1e-7 (a variant: its own rtol and held variables, in its record under variants/)",
        },
        "starts": {
            k: (
                r.get("result")
                or {
                    "finished": False,
                    "iterations_done": len(r["iterations"]),
                    "objectives": [i["objective"] for i in r["iterations"]],
                    "wall_s": r["iterations"][-1]["wall_s"] if r["iterations"] else 0.0,
                }
            )
            for k, r in starts.items()
        },
        "best_start": best,
        "sets": {},
    }
    for name, descs in sets.items():
        row = {}
        for at, params in (("truth", truth), ("paper", None)):
            t0 = time.perf_counter()
            row[at] = _summary(idf.information_matrix(descs, FREE, params))
            print(
                f"{name} at {at}: {row[at]['corr_F_C_omega_s']:+.4f} "
                + " ".join(f"{v * 100:.3g}%" for v in row[at]["crlb_relative"].values())
                + f" ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
        out["sets"][name] = row
    _write(OUT, out)


def _reversals(speed, f, volts, switches, k, dur=DURATION, amp=math.pi / 2) -> dict:
    steps, sign = [[0.0, amp]], 1
    for t in switches:
        sign = -sign
        steps.append([t, sign * amp])
    doc = {
        "label": f"reversals {k}",
        "experiment": "custom",
        "duration_s": dur,
        "sample_period_s": 0.001,
        "flywheel_speed_rpm": speed,
        "drive": {"frequency_Hz": f, "voltage_V": volts, "phase_rad": {"steps": steps}},
        "initial": {"gimbal_rate_rad_s": 0.0, "xi_rad": 0.0, "spin_angle_rad": 0.0},
        "measurement": {"seed": k},
    }
    return idf.parse_experiment(doc)


def slip_speeds(descs, params) -> dict:
    """The USM contact's slip |w_st - omega| (rad/s) over a set's logs at ``params`` (nominal
    inputs, 1 ms samples): its largest value, and the fraction of the log time it spends above
    omega_s and above 2 omega_s (where exp(-(v/omega_s)^2) < 0.02: the Coulomb level alone)."""
    ws = float(sj.get_param(params, "friction.omega_s"))
    slips = []
    for d in descs:
        d = idf.parse_experiment({**d, "measurement": {**d["measurement"], "speed_ripple_fraction": 0.0}})
        inputs = idf.experiment_inputs(d)
        ts = idf.experiment_times(d)
        tr = sj.simulate(params, inputs, ts, y0=idf.experiment_initial_state(d))
        out = sj.trajectory_outputs(tr, params, inputs)
        slips.append(np.abs(np.asarray(out["w_st"]) - np.asarray(tr.ys[:, 5])))
    v = np.concatenate(slips)
    return {
        "omega_s": ws,
        "max_slip_rad_s": float(v.max()),
        "max_slip_per_log": [float(x.max()) for x in slips],
        "fraction_above_omega_s": float(np.mean(v > ws)),
        "fraction_above_2_omega_s": float(np.mean(v > 2 * ws)),
    }


def physics() -> None:
    """Hard reversals every 0.25 s at +-pi/2, four logs of 1.75 s at 3000-6000 rpm, 400 V: the
    F_C-omega_s correlation and the bounds at the truth against the drive frequencies (the stator
    speed and so the largest slip, twice the stator speed after a reversal)."""
    truth = sj.load_params(REPO / "data" / "params_true.json")
    sw = [0.25 * i for i in range(1, 7)]
    speeds = [3000, 4000, 5000, 6000]
    for fs in ([41000] * 4, [45000] * 4, [41000, 41000, 41000, 45000], [41000, 45000, 41000, 45000]):
        info = idf.information_matrix(
            [_reversals(s, f, 400, sw, k) for k, (s, f) in enumerate(zip(speeds, fs))], FREE, truth
        )
        print(f"{fs}: {_summary(info)}", flush=True)
    sets = {
        "bundled": [
            idf.load_experiment(p)
            for p in sorted(glob.glob(str(REPO / "data" / "experiments" / "*.json")))
            if "mount" not in p
        ],
        "issue13": [
            idf.load_experiment(p)
            for p in sorted(glob.glob(str(HERE / "results" / "experiment_design" / "experiments" / "*.json")))
        ],
        "switching": [idf.load_experiment(p) for p in sorted(glob.glob(str(DIR / "experiments" / "*.json")))],
    }
    slip = {k: slip_speeds(v, truth) for k, v in sets.items() if v}
    for k, v in slip.items():
        print(f"slip, {k}: {v}", flush=True)
    if OUT.exists():
        doc = json.loads(OUT.read_text())
        doc["slip_at_truth"] = slip
        _write(OUT, doc)


MC_OUT = HERE / "results" / "experiment_design_switching_mc.json"


def _mc_logs(truth, synth_descs, patch, rewrite, seed: int, tmp: str) -> list:
    """``mc``'s logs of one seed: each description synthesized at the truth (measurement seed
    1000 seed + k), loaded back (and rewritten by a variant)."""
    logs = []
    for k, d in enumerate(synth_descs):
        stem = os.path.join(tmp, f"log{k}")
        with patch:
            idf.synthesize(truth, d, stem, seed=1000 * seed + k)
        log = idf.load_log(stem + ".csv")
        logs.append(log if rewrite is None else rewrite(log, d, 1000 * seed + k))
    return logs


def refit(record: str, seeds: list[int], starts: int, max_iterations: int) -> None:
    """A Monte Carlo record's seeds fitted again from ``starts`` points (``identification.multistart``:
    the paper's values and log-uniform draws within a factor 2, draw seed 0): whether a fit that
    ended in a second minimum is found from other starts.  Into the record's ``refits`` (only the
    baseline variant's synthesis; resumable per seed)."""
    truth = sj.load_params(REPO / "data" / "params_true.json")
    tv = {n: float(sj.get_param(truth, n)) for n in FREE}
    path = pathlib.Path(record)
    rec = json.loads(path.read_text())
    if rec.get("variant", "baseline") != "baseline":
        raise SystemExit(f"{path}: refit reads the baseline synthesis only")
    descs = [idf.load_experiment(f) for f in sorted(glob.glob(os.path.join(REPO, rec["experiments"], "*.json")))]
    if [json.dumps(d["drive"], sort_keys=True) for d in descs] != rec["drives"]:
        raise SystemExit(f"{path}: its experiments folder no longer holds the drives it was run on")
    synth_descs, patch, rewrite = _variant("baseline", descs)
    refits = rec.setdefault("refits", {})
    for seed in seeds:
        if str(seed) in refits:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            logs = _mc_logs(truth, synth_descs, patch, rewrite, seed, tmp)
            t0 = time.perf_counter()
            best, all_ = idf.multistart(
                logs,
                FREE,
                n_starts=starts,
                base=sj.paper_params(),
                options=idf.FitOptions(max_iterations=max_iterations),
            )
            wall = time.perf_counter() - t0
        refits[str(seed)] = {
            "command": f"python benchmarks/experiment_design_switching.py refit --record {os.path.relpath(path, REPO)} "
            f"--seeds {seed} --starts {starts}",
            "starts": [
                {
                    "cost": float(r.cost),
                    "relative_error": {n: float(v) / tv[n] - 1 for n, v in zip(FREE, r.values)},
                    "status": idf.result_document(r)["status"],
                }
                for r in all_
            ],
            "best_cost": float(best.cost),
            "best_relative_error": {n: float(v) / tv[n] - 1 for n, v in zip(FREE, best.values)},
            "wall_s": wall,
        }
        _write(path, rec)
        print(
            f"seed {seed}: costs {[round(x['cost'], 1) for x in refits[str(seed)]['starts']]} ({wall:.0f} s)",
            flush=True,
        )


def monte_carlo(
    seeds: int, max_iterations: int, folder: str, variant: str = "baseline", record: str | None = None
) -> None:
    """Synthesize the designed set at the truth (measurement seed 1000 s + k: noise, quantisation,
    the descriptions' 0.1 % speed ripple; a ``VARIANTS`` entry switches one part off), fit the six
    from the paper's values (never the truth), record each fit; resumable (the record, ``MC_OUT``
    or for a variant ``..._mc_VARIANT.json``, or ``record``, rewritten after every fit; a record of
    another design's drives is refused, never replaced)."""
    truth = sj.load_params(REPO / "data" / "params_true.json")
    tv = {n: float(sj.get_param(truth, n)) for n in FREE}
    descs = [idf.load_experiment(f) for f in sorted(glob.glob(os.path.join(folder, "*.json")))]
    if not descs:
        raise SystemExit("no designed experiments: run 'table' first")
    out = MC_OUT if variant == "baseline" else MC_OUT.with_name(f"{MC_OUT.stem}_{variant}.json")
    out = pathlib.Path(record) if record else out
    synth_descs, patch, rewrite = _variant(variant, descs)
    rec = json.loads(out.read_text()) if out.exists() else {}
    labels = [json.dumps(d["drive"], sort_keys=True) for d in descs]
    if rec and rec.get("drives") != labels:
        raise SystemExit(f"{out} holds another design's record: pass --record PATH for this one")
    if not rec:
        info = idf.information_matrix(descs, FREE, truth)
        rec = {
            "experiments": os.path.relpath(folder, REPO),
            "drives": labels,
            "crlb_relative_at_truth": dict(zip(FREE, info.crlb_relative.tolist())),
            "variant": variant,
            "variant_description": VARIANTS[variant],
            "fits": {},
        }
    for seed in range(seeds):
        if str(seed) in rec["fits"]:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            logs = _mc_logs(truth, synth_descs, patch, rewrite, seed, tmp)
            t0, c0 = time.perf_counter(), time.process_time()
            res = idf.fit(logs, FREE, base=sj.paper_params(), options=idf.FitOptions(max_iterations=max_iterations))
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            doc = idf.result_document(res)
        p = doc["parameters"]
        rec["fits"][str(seed)] = {
            "values": {n: p[n]["value"] for n in FREE},
            "stderr": {n: p[n]["stderr"] for n in FREE},
            "status": doc["status"],
            "iterations": doc["iterations"],
            "cost": doc["cost"],
            "wall_s": wall,
            "cpu_s": cpu,
        }
        fits = rec["fits"].values()
        rec["summary"] = {
            n: {
                "rms_relative_error": float(np.sqrt(np.mean([(f["values"][n] / tv[n] - 1) ** 2 for f in fits]))),
                "rms_over_crlb": float(
                    np.sqrt(np.mean([(f["values"][n] / tv[n] - 1) ** 2 for f in fits]))
                    / rec["crlb_relative_at_truth"][n]
                ),
                "rms_over_crlb_95": [
                    x / rec["crlb_relative_at_truth"][n]
                    for x in rms_interval(np.array([f["values"][n] / tv[n] - 1 for f in fits]))[1:]
                ],
                "median_stderr_over_crlb": float(
                    np.median([f["stderr"][n] / tv[n] for f in fits]) / rec["crlb_relative_at_truth"][n]
                ),
            }
            for n in FREE
        }
        rec["n_seeds"] = len(rec["fits"])
        rec["load_average"] = [round(x, 2) for x in os.getloadavg()]
        _write(out, rec)
        print(f"seed {seed}: {doc['status']}, {wall:.0f} s", flush=True)


PHASE_OUT = HERE / "results" / "experiment_design_switching_phase.json"


def _at_angles(descs: list[dict], angles: list[float], params) -> list[dict]:
    """``_summary`` of a set's information at ``params`` with every log's initial flywheel angle set
    to each of ``angles`` (rad) in turn."""
    rows = []
    for a in angles:
        shifted = [idf.parse_experiment({**d, "initial": {**d["initial"], "spin_angle_rad": a}}) for d in descs]
        rows.append({"spin_angle_rad": a, **_summary(idf.information_matrix(shifted, FREE, params))})
    return rows


def phase_study(folders: list[str], angles: list[float]) -> None:
    """Each set's log det F and CRLBs at the truth with every log's initial flywheel spin angle set
    to each of ``angles`` (rad; the descriptions hold 0): how much of a design's information hangs
    on where the flywheel is when the drive starts.  Record ``PHASE_OUT``."""
    truth = sj.load_params(REPO / "data" / "params_true.json")
    rec = {"command": "python benchmarks/experiment_design_switching.py phase", "angles_rad": angles, "sets": {}}
    for folder in folders:
        descs = [idf.load_experiment(f) for f in sorted(glob.glob(os.path.join(folder, "*.json")))]
        rows = _at_angles(descs, angles, truth)
        for row in rows:
            print(
                f"{os.path.relpath(folder, REPO)} at {row['spin_angle_rad']:.3f} rad: log det "
                f"{row['log_det_fisher']:.3f}",
                flush=True,
            )
        rec["sets"][os.path.relpath(folder, REPO)] = rows
        _write(PHASE_OUT, rec)


PATH_OUT = HERE / "results" / "experiment_design_switching_path_{stem}.json"
GOAL_CORR, GOAL_CRLB = 0.95, 0.005


def path_study(record: str, every: int, angles: list[float]) -> None:
    """Every ``every``-th iterate of a start's record (and its first and last) written as
    descriptions and evaluated at the truth with every log's initial flywheel angle set to each of
    ``angles`` (as ``phase``): which design along the optimiser's path keeps the goal (|corr(F_C,
    omega_s)| <= 0.95, every CRLB <= 0.5 %) at every angle, and at what log det.  The robust pick,
    the iterate with the largest smallest log det over the angles among those that keep the goal
    at all of them, is written to ``DIR / "experiments_robust_STEM"`` (STEM the record's).
    Iterate 0 is the record's start design.  Resumable (an iterate already in the record
    ``PATH_OUT`` of that STEM is skipped)."""
    truth = sj.load_params(REPO / "data" / "params_true.json")
    sch = schedule()
    src = pathlib.Path(record)
    doc = json.loads(src.read_text())
    # iterate 0: the design the record started from (a variant's: its start's end or iterate K)
    start = None
    if "variants" in src.parts:
        start = _variant_start(json.loads((DIR / f"start_{doc['start']}.json").read_text()), doc.get("from_iterate"))
    its = [{"objective": float("nan"), "values": start or doc["start_values"]}] + doc["iterations"]
    picks = sorted({0, len(its) - 1, *range(0, len(its), every)})
    out = pathlib.Path(str(PATH_OUT).format(stem=src.stem))
    rec = json.loads(out.read_text()) if out.exists() else {}
    if rec.get("record") != os.path.relpath(src, REPO) or rec.get("angles_rad") != angles:
        rec = {
            "command": f"python benchmarks/experiment_design_switching.py path --record {os.path.relpath(src, REPO)} "
            f"--every {every}",
            "record": os.path.relpath(src, REPO),
            "angles_rad": angles,
            "goal": {"abs_corr_F_C_omega_s": GOAL_CORR, "crlb_relative": GOAL_CRLB},
            "iterates": {},
        }
    for i in picks:
        if str(i) in rec["iterates"]:
            continue
        t0 = time.perf_counter()
        rows = _at_angles(sch.descriptions(its[i]["values"]), angles, truth)
        ok = [abs(r["corr_F_C_omega_s"]) <= GOAL_CORR and max(r["crlb_relative"].values()) <= GOAL_CRLB for r in rows]
        logdets = [r["log_det_fisher"] for r in rows]
        rec["iterates"][str(i)] = {
            "iteration": i,
            "smooth_objective": its[i]["objective"],
            "angles": rows,
            "goal_at_every_angle": all(ok),
            "log_det_min": min(logdets),
            "log_det_mean": float(np.mean(logdets)),
            "worst_abs_corr": max(abs(r["corr_F_C_omega_s"]) for r in rows),
            "wall_s": time.perf_counter() - t0,
        }
        _write(out, rec)
        e = rec["iterates"][str(i)]
        print(
            f"iterate {i}: log det min {e['log_det_min']:.2f} mean {e['log_det_mean']:.2f}, worst |corr| "
            f"{e['worst_abs_corr']:.3f}, goal at every angle: {e['goal_at_every_angle']} ({e['wall_s']:.0f} s)",
            flush=True,
        )
    robust = [k for k, e in rec["iterates"].items() if e["goal_at_every_angle"]]
    if robust:
        best = max(robust, key=lambda k: rec["iterates"][k]["log_det_min"])
        rec["robust_pick"] = {
            "iterate": int(best),
            **{k: rec["iterates"][best][k] for k in ("iteration", "log_det_min", "log_det_mean", "worst_abs_corr")},
        }
        folder = DIR / f"experiments_robust_{src.stem}"
        for k, d in enumerate(sch.descriptions(its[int(best)]["values"])):
            _write(folder / f"robust_{k + 1}.json", d)
        _write(out, rec)
        print(f"robust pick: iterate {rec['robust_pick']['iteration']}, written to {folder}")


# --------------------------------------------------------------------------------------------------
# Why L-BFGS-B stops: the criterion along its own gradient (noise and ripple)
# --------------------------------------------------------------------------------------------------

RUGGED_OUT = HERE / "results" / "experiment_design_switching_ruggedness.json"


def ruggedness(start: str, rtols: list[float], hold: list[str], steps: list[float]) -> None:
    """At a start's end (its best iterate if unfinished): the objective's change along the unit
    projected gradient d (scaled variables) for each step h, against the gradient's prediction
    h g.d, at each solver tolerance, with the variables whose name contains a ``hold`` entry left
    out of d (one row per case).  One evaluation per h; record ``RUGGED_OUT`` (rewritten per case)."""
    truth = sj.load_params(REPO / "data" / "params_true.json")
    sch = schedule()
    vals = _end(json.loads((DIR / f"start_{start}.json").read_text()))[1]
    rec = {"command": "python benchmarks/experiment_design_switching.py ruggedness", "start": start, "cases": []}
    for held in [[]] + [hold] if hold else [[]]:
        for rtol in rtols:
            blocks, _ = sch.blocks(FREE, truth, options=idf.FitOptions(rtol=rtol, atol=rtol))
            ev = lbfgs_objective(blocks, sch.bounds, vals, criterion="D")
            free, x = ev.names, ev.scaled(vals)
            t0 = time.process_time()
            obj, g, *_ = ev(x)
            pg = np.where(((x <= 0) & (g < 0)) | ((x >= 1) & (g > 0)), 0.0, g)
            pg[[i for i, n in enumerate(free) if any(h in n for h in held)]] = 0.0
            d = pg / np.linalg.norm(pg)
            rows = []
            for h in steps:
                change = ev(np.clip(x + h * d, 0.0, 1.0))[0] - obj
                rows.append({"h": h, "change": change, "predicted": h * float(np.dot(g, d))})
                print(
                    f"rtol {rtol:g} held {held}: h {h:.0e} change {change:+.3e} predicted {rows[-1]['predicted']:+.3e}",
                    flush=True,
                )
            rec["cases"].append(
                {
                    "rtol": rtol,
                    "held": held,
                    "objective": obj,
                    "largest_projected_gradient": float(np.max(np.abs(pg))),
                    "at": free[int(np.argmax(np.abs(pg)))],
                    "steps": rows,
                    "cpu_s": time.process_time() - t0,
                }
            )
            _write(RUGGED_OUT, rec)


# --------------------------------------------------------------------------------------------------
# Which part of the synthesis the bound leaves out (issue 31.3): the linearised Monte Carlo
# --------------------------------------------------------------------------------------------------

NOISE_OUT = HERE / "results" / "experiment_design_switching_noise.json"
# each variant switches one part of the synthesis off (or tightens it); "baseline" is the MC's own
VARIANTS = {
    "baseline": "the synthesis as in 'mc' (ripple 0.1 %, speed noise r/4, hall 0.1 rpm, counts, 1e-8)",
    "no_speed_noise": "the white noise on the flywheel speed off (SPEED_NOISE_OF_RIPPLE = 0; ripple kept)",
    "no_ripple": "speed_ripple_fraction = 0 (no ripple, and so no speed noise: a constant logged speed)",
    "no_hall_rounding": "the logged speed not rounded to 0.1 rpm (the synthesis's speed series exactly)",
    "no_quantisation": "encoder 2^40 counts/rev, angle noise raised to the same total SD (same bound)",
    "tight_synthesis": "the synthesis solved at rtol = atol = 1e-11 (the fit's model at its 1e-8)",
    "noiseless": "no ripple, no angle noise, 2^40 counts: what is left is solver error alone",
}


class _patched:
    """Set module attributes for the duration of a ``with`` block (the variants' switches)."""

    def __init__(self, *triples):
        self.triples, self.old = triples, []

    def __enter__(self):
        for mod, name, value in self.triples:
            self.old.append((mod, name, getattr(mod, name)))
            setattr(mod, name, value)

    def __exit__(self, *exc):
        for mod, name, value in reversed(self.old):
            setattr(mod, name, value)


def _exact_speed(log: Any, desc: dict, seed: int) -> Any:
    """``log`` with its speed column the speed the flywheel ran at (``true_flywheel_speed``: the
    synthesizer's first draws of the same seed), not rounded to the hall sensor's 0.1 rpm."""
    exact = idf.true_flywheel_speed(dict(desc, measurement=dict(desc["measurement"], seed=seed)))
    return dataclasses.replace(log, flywheel_speed_rpm=np.asarray(exact, np.float64))


def _variant(name: str, descs: list[dict]):
    """(descriptions, patch context, log rewrite) of a variant."""
    measured = [dict(d, measurement=dict(d["measurement"])) for d in descs]
    patch = _patched()
    rewrite: Callable[[Any, dict, int], Any] | None = None
    if name == "no_speed_noise":
        # the synthesizer's speed noise has no public switch: this ablation sets its module
        # constant (looked up by name, for this diagnostic alone)
        ex = importlib.import_module("identification.experiments._experiment")
        patch = _patched((ex, "SPEED_NOISE_OF_RIPPLE", 0.0))
    elif name == "no_ripple":
        for d in measured:
            d["measurement"]["speed_ripple_fraction"] = 0.0
    elif name == "no_hall_rounding":
        rewrite = _exact_speed

    elif name in ("no_quantisation", "noiseless"):
        for d in measured:
            m = d["measurement"]
            m["angle_noise_rad"] = 0.0 if name == "noiseless" else idf.measurement_sigma(d)
            m["encoder_counts_per_rev"] = 2**40
            if name == "noiseless":
                m["speed_ripple_fraction"] = 0.0
    elif name == "tight_synthesis":
        simulate = sj.simulate

        def tight(*a, **k):
            return simulate(*a, **{**k, "rtol": 1e-11, "atol": 1e-11})

        patch = _patched((sj, "simulate", tight))  # while synthesizing only (the fit's solves after)
    elif name != "baseline":
        raise SystemExit(f"unknown variant {name!r}: use one of {sorted(VARIANTS)}")
    return [idf.parse_experiment(d) for d in measured], patch, rewrite


def linearised_errors(logs, truth) -> dict:
    """One Gauss-Newton step of the fit's last stage (levels, the offset profiled out) from the
    truth: delta = -(J^T J)^-1 J^T r at (x_true, the true flywheel phases), J in ln x and the
    phases.  To first order in the noise this is the fit's error ln(x_hat / x_true) (the fit's
    minimiser of the same residual); the covariance s^2 (J^T J)^-1 with s^2 = |r + J delta|^2 / dof
    is its reported one."""
    import jax
    import jax.numpy as jnp

    pr = idf.Problem(logs, FREE, truth, None, idf.FitOptions(), kind="levels", forward=True)
    p = pr.n_phys
    u_phys = pr.transform.to_unconstrained({n: float(sj.get_param(truth, n)) for n in FREE}, truth)
    phases = [float(lg.metadata["x_experiment"]["initial"]["spin_angle_rad"]) for lg in logs]
    r, jac_u = pr.value_and_jac_u(np.concatenate([u_phys, phases]))

    def lnx(up):
        phys = pr.transform.to_physical(up, pr.base)
        return jnp.log(jnp.stack([phys[n] for n in pr.transform.names]))

    dlnx_du = np.asarray(jax.jacfwd(lnx)(jnp.asarray(u_phys)))
    jac = np.concatenate([np.linalg.solve(dlnx_du.T, jac_u[:, :p].T).T, jac_u[:, p:]], axis=1)
    delta = -np.linalg.lstsq(jac, r, rcond=None)[0]
    s2 = float(np.sum((r + jac @ delta) ** 2)) / pr.dof
    cov = s2 * np.linalg.inv(jac.T @ jac)
    names = list(pr.transform.names)
    return {
        "error_lnx": dict(zip(names, delta[:p].tolist())),
        "stderr_lnx": dict(zip(names, np.sqrt(np.diag(cov))[:p].tolist())),
        "residual_sd_rad": math.sqrt(s2) * pr.scale,
    }


def rms_interval(x: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """The RMS of n centred errors and a ``level`` interval of the SD it estimates: n RMS^2 / SD^2
    is chi-square with n degrees of freedom for Gaussian errors of zero mean."""
    from scipy.stats import chi2

    n = x.size
    rms = float(np.sqrt(np.mean(x**2)))
    a = (1 - level) / 2
    return rms, rms * math.sqrt(n / chi2.ppf(1 - a, n)), rms * math.sqrt(n / chi2.ppf(a, n))


def _noise_summary(rec: dict) -> dict:
    crlb = rec["crlb_relative_at_truth"]
    out = {}
    for v, fits in rec["variants"].items():
        if not fits:
            continue
        row = {}
        for n in FREE:
            e = np.array([f["error_lnx"][n] for f in fits.values()])
            rms, lo, hi = rms_interval(e)
            row[n] = {
                "rms_over_crlb": rms / crlb[n],
                "rms_over_crlb_95": [lo / crlb[n], hi / crlb[n]],
                "mean_over_crlb": float(np.mean(e)) / crlb[n],
                "median_stderr_over_crlb": float(np.median([f["stderr_lnx"][n] for f in fits.values()])) / crlb[n],
            }
        out[v] = {"n_seeds": len(fits), "parameters": row}
    return out


def noise(variants: list[str], seeds: int, folder: str, out: pathlib.Path = NOISE_OUT) -> None:
    """The linearised Monte Carlo of each variant, ``seeds`` seeds (the 'mc' seeds: measurement
    seed 1000 s + k), resumable (``out`` rewritten after every seed; a record of another design's
    drives is refused, never replaced)."""
    truth = sj.load_params(REPO / "data" / "params_true.json")
    descs = [idf.load_experiment(f) for f in sorted(glob.glob(os.path.join(folder, "*.json")))]
    rec = json.loads(out.read_text()) if out.exists() else {}
    labels = [json.dumps(d["drive"], sort_keys=True) for d in descs]
    if rec and rec.get("drives") != labels:
        raise SystemExit(f"{out} holds another design's record: pass --record PATH for this one")
    if rec.get("drives") != labels:
        mc = json.loads(MC_OUT.read_text()) if MC_OUT.exists() else {}
        crlb = mc.get("crlb_relative_at_truth") if mc.get("drives") == labels else None
        if crlb is None:
            crlb = dict(zip(FREE, idf.information_matrix(descs, FREE, truth).crlb_relative.tolist()))
        rec = {
            "format": "sgcmg-experiment-design-switching-noise/1",
            "method": linearised_errors.__doc__,
            "experiments": os.path.relpath(folder, REPO),
            "drives": labels,
            "crlb_relative_at_truth": crlb,
            "variant_descriptions": VARIANTS,
            "variants": {},
        }
    rec["command"] = (
        f"python benchmarks/experiment_design_switching.py noise --variants {' '.join(variants)} --seeds {seeds}"
        f" --experiments {os.path.relpath(folder, REPO)} --record {os.path.relpath(out, REPO)}"
    )
    for v in variants:
        vd, patch, rewrite = _variant(v, descs)
        fits = rec["variants"].setdefault(v, {})
        for seed in range(seeds):
            if str(seed) in fits:
                continue
            t0, c0 = time.perf_counter(), time.process_time()
            with tempfile.TemporaryDirectory() as tmp, patch:
                logs = []
                for k, d in enumerate(vd):
                    stem = os.path.join(tmp, f"log{k}")
                    idf.synthesize(truth, d, stem, seed=1000 * seed + k)
                    log = idf.load_log(stem + ".csv")
                    logs.append(log if rewrite is None else rewrite(log, d, 1000 * seed + k))
            fits[str(seed)] = {
                **linearised_errors(logs, truth),
                "wall_s": time.perf_counter() - t0,
                "cpu_s": time.process_time() - c0,
            }
            rec["summary"] = _noise_summary(rec)
            rec["load_average"] = [round(x, 2) for x in os.getloadavg()]
            _write(out, rec)
            s = rec["summary"][v]["parameters"]
            print(
                f"{v} seed {seed}: "
                + " ".join(f"{n.split('.')[1]} {s[n]['rms_over_crlb']:.2f}" for n in FREE)
                + f" ({fits[str(seed)]['wall_s']:.0f} s)",
                flush=True,
            )
    if "prediction" not in rec:
        t0, c0 = time.perf_counter(), time.process_time()
        cov = speed_noise_covariance(descs, FREE, truth)
        rec["prediction"] = {
            "what": "sgcmg_design.speed_noise_covariance at the truth (nominal inputs): the fit's SD of ln x "
            "with the logged speed's 0.1 rpm resolution as white input noise, over the white-noise CRLB",
            "resolution_rpm": cov.resolution_rpm,
            "sd_over_crlb": dict(zip(cov.names, cov.ratio.tolist())),
            "sd_relative": dict(zip(cov.names, cov.sd_relative.tolist())),
            # the speed term scales as d^2: SD / CRLB at a finer logged speed
            "sd_over_crlb_at_resolution": {
                str(d): dict(
                    zip(
                        cov.names, np.sqrt(1 + np.diag(cov.speed_part) / cov.crlb_relative**2 * (d / 0.1) ** 2).tolist()
                    )
                )
                for d in (0.03, 0.01)
            },
            "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0,
        }
        _write(out, rec)
    rec["validation"] = _validation(rec)
    _write(out, rec)
    print("predicted SD / CRLB:", {n.split(".")[1]: round(x, 2) for n, x in rec["prediction"]["sd_over_crlb"].items()})


def _validation(rec: dict) -> dict | None:
    """The linearised errors against the full fits of 'mc' (the same seeds and synthesis): the
    largest |difference| per parameter in CRLB units, over the seeds both have."""
    out = {}
    crlb = rec["crlb_relative_at_truth"]
    truth = sj.load_params(REPO / "data" / "params_true.json")
    for v in rec["variants"]:
        path = MC_OUT if v == "baseline" else MC_OUT.with_name(f"{MC_OUT.stem}_{v}.json")
        mc = json.loads(path.read_text()) if path.exists() else {}
        if mc.get("drives") != rec["drives"]:
            continue
        common = sorted(set(mc["fits"]) & set(rec["variants"][v]), key=int)
        if not common:
            continue
        diff = {
            n: max(
                abs(
                    math.log(mc["fits"][k]["values"][n] / float(sj.get_param(truth, n)))
                    - rec["variants"][v][k]["error_lnx"][n]
                )
                / crlb[n]
                for k in common
            )
            for n in FREE
        }
        out[v] = {"seeds": len(common), "max_abs_difference_over_crlb": diff, "full_fits": os.path.relpath(path, REPO)}
    return out or None


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    o = sub.add_parser("optimise")
    o.add_argument("--start", required=True, choices=sorted(STARTS))
    o.add_argument("--iterations", type=int, default=15)
    o.add_argument("--rtol", type=float, default=1e-7, help="solver tolerance while optimising (default 1e-7)")
    o.add_argument("--hold", nargs="*", default=[], help="name parts of variables held (a variant: see optimise)")
    o.add_argument(
        "--spin-angles", nargs="+", type=float, default=[0.0], help="flywheel angles (rad) the information averages"
    )
    o.add_argument("--from-iterate", type=int, default=None, help="a variant's start: the plain start's iterate K")
    sub.add_parser("table")
    ph = sub.add_parser("phase")
    ph.add_argument(
        "--folders",
        nargs="+",
        default=[str(DIR / k) for k in ("experiments", "experiments_mc", "experiments_start")],
        help="folders of descriptions (default: the design, the one after iteration 1, start A)",
    )
    ph.add_argument("--angles", nargs="+", type=float, default=[0.0, math.pi / 2, math.pi, 3 * math.pi / 2])
    pa = sub.add_parser("path")
    pa.add_argument("--record", default=str(DIR / "variants" / "start_A_rtol1e-09_hold-speed_rpm.json"))
    pa.add_argument("--every", type=int, default=5)
    pa.add_argument("--angles", nargs="+", type=float, default=[0.0, math.pi / 2, math.pi, 3 * math.pi / 2])
    rg = sub.add_parser("ruggedness")
    rg.add_argument("--start", default="A", choices=sorted(STARTS))
    rg.add_argument("--rtols", nargs="+", type=float, default=[1e-7, 1e-9])
    rg.add_argument("--hold", nargs="*", default=["speed_rpm"], help="name parts left out of the direction")
    rg.add_argument("--steps", nargs="+", type=float, default=[1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2])
    sub.add_parser("physics")
    m = sub.add_parser("mc")
    m.add_argument("--seeds", type=int, default=10)
    m.add_argument("--max-iterations", type=int, default=40)
    m.add_argument("--experiments", default=str(DIR / "experiments"), help="folder of the set's descriptions")
    m.add_argument("--variant", default="baseline", choices=sorted(VARIANTS), help="what the synthesis leaves out")
    m.add_argument("--record", default=None, help="the record to write (default by variant; one per design)")
    rf = sub.add_parser("refit")
    rf.add_argument("--record", default=str(MC_OUT))
    rf.add_argument("--seeds", nargs="+", type=int, required=True)
    rf.add_argument("--starts", type=int, default=4)
    rf.add_argument("--max-iterations", type=int, default=40)
    nz = sub.add_parser("noise")
    nz.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=sorted(VARIANTS))
    nz.add_argument("--seeds", type=int, default=8)
    nz.add_argument("--experiments", default=str(DIR / "experiments_mc"), help="folder of the set's descriptions")
    nz.add_argument("--record", default=str(NOISE_OUT), help="the record to write (one per design)")
    a = ap.parse_args()
    if a.cmd == "optimise":
        optimise(a.start, a.iterations, a.rtol, tuple(a.hold), tuple(a.spin_angles), a.from_iterate)
    elif a.cmd == "physics":
        physics()
    elif a.cmd == "mc":
        monte_carlo(a.seeds, a.max_iterations, a.experiments, a.variant, a.record)
    elif a.cmd == "refit":
        refit(a.record, a.seeds, a.starts, a.max_iterations)
    elif a.cmd == "phase":
        phase_study(a.folders, a.angles)
    elif a.cmd == "path":
        path_study(a.record, a.every, a.angles)
    elif a.cmd == "ruggedness":
        ruggedness(a.start, a.rtols, a.hold, a.steps)
    elif a.cmd == "noise":
        noise(a.variants, a.seeds, a.experiments, pathlib.Path(a.record))
    else:
        table()


if __name__ == "__main__":
    main()
