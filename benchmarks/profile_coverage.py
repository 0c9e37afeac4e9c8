"""Monte Carlo coverage of the 95 % intervals: symmetric Wald, transformed-space Wald, profile (issue 18).

The model: ``RiseModel`` of tests/profile_models.py, y = A (1 - exp(-k t)) + white noise, sampled at
N points on [0.05, 1] s; A and k free (k fitted in log space), every fit started away from the truth
(A x 0.7, k x 1.6) through ``identification.fit`` and profiled with ``identification.profile``
(the gimbal's own code, on a model without an ODE so that a realisation costs seconds).  k is
weakly determined and the model is curved in it: the case where a Wald interval misleads.

Each realisation records, per parameter, whether each interval holds the truth (a profile side that
never crossed counts as open: it holds the truth on that side).  The record goes atomically to
benchmarks/results/profile_coverage[_CONFIG].json after every realisation; a rerun resumes it.

Run: nice -n 10 python benchmarks/profile_coverage.py [--n 100] [--config rise|early]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from profile_models import RiseModel, toy_log  # noqa: E402

import identification as idn  # noqa: E402
import sgcmg_jax as sj  # noqa: E402

TRUTH = dict(A=1.0, k=3.0)
CONFIGS = {
    # 15 samples over most of the rise: k weakly determined, its Wald interval often below 0
    "rise": dict(n_samples=15, noise=0.2, t0=0.05, t1=1.0),
    # 30 samples of the early rise only (y ~ A k t): a curved, banana-shaped A-k valley
    "early": dict(n_samples=30, noise=0.05, t0=0.02, t1=0.35),
}
CONFIG = CONFIGS["rise"]


def result_path(name: str) -> pathlib.Path:
    return HERE / "results" / ("profile_coverage.json" if name == "rise" else f"profile_coverage_{name}.json")


def realisation(seed: int, config=CONFIG) -> dict:
    """One noise realisation: fit, intervals and whether each holds the truth."""
    m = RiseModel()
    t = np.linspace(config["t0"], config["t1"], config["n_samples"])
    lg = toy_log(m, TRUTH, t, config["noise"], seed)
    opts = idn.FitOptions(progress=False, coloured_residuals=False, max_iterations=60)
    t0 = time.perf_counter()
    res = idn.fit([lg], model=m, start=dict(A=0.7 * TRUTH["A"], k=1.6 * TRUTH["k"]), options=opts)
    prof = idn.profile(res, "all")
    out = dict(seed=seed, converged=res.converged, cost=res.cost, wall_s=0.0, parameters={})
    ivs = res.identifiability["intervals"]
    for i, n in enumerate(res.names):
        lo, hi = prof[n].interval
        p_lo = -math.inf if lo is None else lo
        p_hi = math.inf if hi is None else hi
        tr = TRUTH[n]
        out["parameters"][n] = dict(
            value=float(res.values[i]),
            wald=ivs[n]["wald"],
            transformed_wald=ivs[n]["transformed_wald"],
            profile=[lo, hi],
            profile_status=prof[n].status,
            profile_lm_iterations=prof[n].lm_iterations,
            covered=dict(
                wald=bool(ivs[n]["wald"][0] <= tr <= ivs[n]["wald"][1]),
                transformed_wald=bool(ivs[n]["transformed_wald"][0] <= tr <= ivs[n]["transformed_wald"][1]),
                profile=bool(p_lo <= tr <= p_hi),
            ),
        )
    out["wall_s"] = time.perf_counter() - t0
    return out


def summarise(runs: list[dict]) -> dict:
    """Coverage (fraction of realisations whose interval holds the truth) with its binomial
    standard error, per parameter and interval."""
    out = {}
    for n in TRUTH:
        out[n] = {}
        for kind in ("wald", "transformed_wald", "profile"):
            hits = [r["parameters"][n]["covered"][kind] for r in runs]
            c = float(np.mean(hits)) if hits else math.nan
            out[n][kind] = dict(coverage=c, stderr=math.sqrt(max(c * (1 - c), 1e-12) / max(len(hits), 1)))
        out[n]["profile_not_identifiable"] = int(
            sum(r["parameters"][n]["profile_status"] != "identified" for r in runs)
        )
        out[n]["wald_below_zero"] = int(sum(r["parameters"][n]["wald"][0] < 0 for r in runs))
    return out


def study(n: int, path=None, seed0: int = 1000, config=CONFIG) -> dict:
    """n realisations (seeds seed0, seed0 + 1, ...), resumed from ``path`` if it holds some."""
    doc = dict(truth=TRUTH, config=config, runs=[])
    if path is not None and pathlib.Path(path).exists():
        doc = json.loads(pathlib.Path(path).read_text())
        if doc.get("config") != config or doc.get("truth") != TRUTH:
            raise SystemExit(f"{path} holds another study's record; move it away to start afresh")
    done = {r["seed"] for r in doc["runs"]}
    for s in range(seed0, seed0 + n):
        if s in done:
            continue
        doc["runs"].append(realisation(s, config))
        doc["summary"] = summarise(doc["runs"])
        doc["n"] = len(doc["runs"])
        doc["wall_s_per_realisation"] = float(np.mean([r["wall_s"] for r in doc["runs"]]))
        if path is not None:
            sj.atomic_write_text(path, json.dumps(doc, indent=1) + "\n")
    doc["summary"] = summarise(doc["runs"])
    return doc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=100, help="realisations (default 100)")
    ap.add_argument("--config", choices=sorted(CONFIGS), default="rise")
    a = ap.parse_args(argv)
    doc = study(a.n, result_path(a.config), config=CONFIGS[a.config])
    print(json.dumps(doc["summary"], indent=1))


if __name__ == "__main__":
    main()
