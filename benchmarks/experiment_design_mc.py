"""Monte Carlo of synthesize-then-fit: does the Cramer-Rao bound mean something, and does the
designed experiment set beat the bundled one?

    python benchmarks/experiment_design_mc.py [--seeds 20] [--designed DIR] [--max-iterations 40] [--devices 1]
        [--sets bundled designed] [--ripple FRACTION]

Two sets of equal total duration (7 s): the bundled set (``data/experiments`` less the mount log:
seven 1 s logs mirroring the paper's Section V) and the designed set (``DIR/experiments/*.json``,
written by ``sgcmg design-experiment data/design_request.json --out DIR``; default
``benchmarks/results/experiment_design``).  For each seed s and set, every log is synthesized at
the truth ``data/params_true.json`` with measurement seed 1000 s + k (noise, quantisation,
speed ripple as in the descriptions), and the six parameters (sigma0, sigma1, F_S, F_C, omega_s,
preload) are fitted from the paper's values (``identification.fit``, default options), never from
the truth.  Recorded per fit: values, standard errors, reported 95 % intervals, converged, cost,
wall time.  The summary per set and parameter: RMS relative error over the seeds against the
CRLB at the truth (``identification.information_matrix`` of the set), the fits' median standard
error, and the coverage of the 95 % intervals.

Resumable: ``benchmarks/results/experiment_design_mc.json`` is rewritten atomically after every
fit; fits already in it are skipped.  Sets alternate seed by seed so that both advance together.

``--ripple FRACTION`` (a diagnostic) replaces every description's ``speed_ripple_fraction`` (0:
the logged flywheel speed is the nominal constant, as the bound assumes) and records to
``experiment_design_mc_ripple{FRACTION}.json``.
"""

from __future__ import annotations

import argparse
import copy
import glob
import json
import os
import pathlib
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
sys.path[:0] = [str(REPO)]

import numpy as np  # noqa: E402
from _devices import cpu_devices_from_argv  # noqa: E402

cpu_devices_from_argv()  # before jax's first use

import identification as idf  # noqa: E402
import sgcmg_jax as sj  # noqa: E402

OUT = HERE / "results" / "experiment_design_mc.json"
FREE = ["friction.sigma0", "friction.sigma1", "friction.F_S", "friction.F_C", "friction.omega_s", "bearing.preload"]


def _with_ripple(d: dict, ripple: float | None) -> dict:
    if ripple is None:
        return d
    d = copy.deepcopy(d)
    d["measurement"]["speed_ripple_fraction"] = ripple
    return idf.parse_experiment(d)


def bundled(ripple: float | None = None) -> list[dict]:
    out = []
    for f in sorted(glob.glob(str(REPO / "data" / "experiments" / "*.json"))):
        d = idf.load_experiment(f)
        if d["measurement"]["mount_resonance_Hz"] is None:
            out.append(_with_ripple(d, ripple))
    return out


def designed(folder: str, ripple: float | None = None) -> list[dict]:
    files = sorted(glob.glob(os.path.join(folder, "experiments", "*.json")))
    if not files:
        raise SystemExit(f"no designed experiments in {folder}/experiments: run sgcmg design-experiment first")
    return [_with_ripple(idf.load_experiment(f), ripple) for f in files]


def one_fit(descs, truth, seed: int, max_iterations: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        logs = []
        for k, d in enumerate(descs):
            stem = os.path.join(tmp, f"log{k}")
            idf.synthesize(truth, d, stem, seed=1000 * seed + k)
            logs.append(idf.load_log(stem + ".csv"))
        t0 = time.perf_counter()
        res = idf.fit(logs, FREE, base=sj.paper_params(), options=idf.FitOptions(max_iterations=max_iterations))
        wall = time.perf_counter() - t0
        doc = idf.result_document(res)
    p = doc["parameters"]
    return dict(
        values={n: p[n]["value"] for n in FREE},
        stderr={n: p[n]["stderr"] for n in FREE},
        ci95_reported={n: p[n].get("ci95_reported", p[n]["ci95"]) for n in FREE},
        crlb_at_fit={n: p[n].get("crlb") for n in FREE},
        converged=doc["iterations"] < max_iterations or bool(res.converged),
        iterations=doc["iterations"],
        cost=doc["cost"],
        status=doc["status"],
        wall_time_s=wall,
    )


EXPLAINED = "converged, model explains the data"


def summary(record: dict, truth_vals: dict) -> dict:
    """Per set and parameter: RMS error against the CRLB, median standard error, coverage; over all
    fits, and (``explained``) over those the fitter itself trusts (status ``EXPLAINED``: not stopped
    by the budget, no model-mismatch warning), as a user who reads the status would."""
    out = {}
    for name, s in record["sets"].items():
        if not s["fits"]:
            continue
        out[name] = _summary_of(s, s["fits"], truth_vals)
        ok = {k: f for k, f in s["fits"].items() if f["status"] == EXPLAINED}
        out[name]["explained"] = _summary_of(s, ok, truth_vals) if ok else None
        out[name]["statuses"] = {
            st: sum(f["status"] == st for f in s["fits"].values())
            for st in sorted({f["status"] for f in s["fits"].values()})
        }
    return out


def _summary_of(s: dict, fits: dict, truth_vals: dict) -> dict:
    rows = {}
    for i, n in enumerate(FREE):
        x = np.array([f["values"][n] for f in fits.values()])
        rel = x / truth_vals[n] - 1.0
        cover = [f["ci95_reported"][n][0] <= truth_vals[n] <= f["ci95_reported"][n][1] for f in fits.values()]
        crlb = s["crlb_relative_at_truth"][i]
        rms = float(np.sqrt(np.mean(rel**2)))
        rows[n] = dict(
            rms_relative_error=rms,
            crlb_relative=crlb,
            rms_over_crlb=rms / crlb if crlb > 0 else None,
            median_stderr_relative=float(np.median([f["stderr"][n] / truth_vals[n] for f in fits.values()])),
            coverage_95=float(np.mean(cover)),
            mean_relative_error=float(np.mean(rel)),
        )
    return dict(n_seeds=len(fits), parameters=rows)


def merged(record: dict, settings: dict, out: pathlib.Path) -> dict:
    """The record on disk at ``out`` (another process may have added fits of another set) with
    this process's sets and fits added: the union, so that whichever process writes keeps them all."""
    disk = json.loads(out.read_text()) if out.exists() else {}
    if disk.get("settings") != settings:
        return record
    for name, s in record["sets"].items():
        d = disk["sets"].setdefault(name, s)
        d["fits"].update(s["fits"])
    return disk


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--designed", default=str(HERE / "results" / "experiment_design"))
    ap.add_argument("--max-iterations", type=int, default=40)
    ap.add_argument("--devices", type=int, default=1, help="CPU devices each fit's logs are dealt over (default 1)")
    ap.add_argument(
        "--sets",
        nargs="+",
        default=["bundled", "designed"],
        choices=["bundled", "designed"],
        help="which sets this process fits (two processes, one per set, may share the record)",
    )
    ap.add_argument("--ripple", type=float, default=None, help="override speed_ripple_fraction (a diagnostic)")
    a = ap.parse_args()
    out = OUT if a.ripple is None else HERE / "results" / f"experiment_design_mc_ripple{a.ripple:g}.json"
    truth = sj.load_params(REPO / "data" / "params_true.json")
    truth_vals = {n: float(sj.get_param(truth, n)) for n in FREE}
    sets = {}
    if "bundled" in a.sets:
        sets["bundled"] = bundled(a.ripple)
    if "designed" in a.sets:
        sets["designed"] = designed(a.designed, a.ripple)
    record = json.loads(out.read_text()) if out.exists() else {}
    settings = dict(free=FREE, max_iterations=a.max_iterations, designed=os.path.relpath(a.designed, REPO))
    if a.ripple is not None:
        settings["speed_ripple_fraction"] = a.ripple
    if record.get("settings") != settings:
        record = dict(settings=settings, sets={})
    record["seeds_requested"] = a.seeds
    for name, descs in sets.items():
        if name not in record["sets"]:
            info = idf.information_matrix(descs, FREE, truth)
            record["sets"][name] = dict(
                labels=info.labels,
                total_duration_s=float(sum(d["duration_s"] for d in descs)),
                crlb_relative_at_truth=info.crlb_relative.tolist(),
                correlation_at_truth=info.correlation.tolist(),
                fits={},
            )
            record = merged(record, settings, out)
            sj.atomic_write_json(out, record)
    for seed in range(a.seeds):
        for name, descs in sets.items():
            fits = record["sets"][name]["fits"]
            if str(seed) in fits:
                continue
            t0 = time.perf_counter()
            fits[str(seed)] = one_fit(descs, truth, seed, a.max_iterations)
            record = merged(record, settings, out)
            record["summary"] = summary(record, truth_vals)
            record["updated"] = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
            record["load_average"] = [round(x, 2) for x in os.getloadavg()]
            sj.atomic_write_json(out, record)
            print(f"{name} seed {seed}: {time.perf_counter() - t0:.0f} s", flush=True)
    # the summary again over everything on disk (a rerun with every fit done only refreshes it)
    record = merged(record, settings, out)
    record["summary"] = summary(record, truth_vals)
    sj.atomic_write_json(out, record)
    print(json.dumps(record.get("summary"), indent=1))


if __name__ == "__main__":
    main()
