"""Wald vs transformed-space Wald vs profile-likelihood intervals on the gimbal (issue 18).

Cases:
  issue  the case of issue 18: logs constant_rate_4000, reversal_4500, speed_step_4500; sigma0,
         sigma1, F_S, F_C, omega_s free, preload fixed at its true 6.0; started at the truth times
         (1.4, 0.6, 1.3, 0.7, 1.45) (within +-50 %, never the truth).
  main   the bundled main job, ``sgcmg fit data/logs`` (six free, from the paper's values).

Profiles are computed for the parameters the identifiability report flags (``--names`` to choose).
The fit checkpoints to out/profile_gimbal/CASE/checkpoint.json (a rerun resumes it); the record goes
atomically to benchmarks/results/profile_gimbal_CASE.json after the fit and after each profile,
the plot to docs/figures/profile_gimbal_CASE.png.  Run: nice -n 10 python benchmarks/profile_gimbal.py issue
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import identification as idn  # noqa: E402
import sgcmg_jax as sj  # noqa: E402
from sgcmg_cli.profile_plot import plot_profiles  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
LOGS = REPO / "data" / "logs"
ISSUE_FREE = ["sigma0", "sigma1", "F_S", "F_C", "omega_s"]
ISSUE_FACTORS = dict(sigma0=1.4, sigma1=0.6, F_S=1.3, F_C=0.7, omega_s=1.45)


def _write(path, doc):
    sj.atomic_write_text(path, json.dumps(doc, indent=2, default=float) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case", choices=["issue", "main"])
    ap.add_argument("--names", default=None, help="comma-separated parameters to profile (default: the flagged)")
    ap.add_argument("--suffix", default="", help="appended to the record's and plot's names (a second process)")
    a = ap.parse_args(argv)
    out = REPO / "out" / "profile_gimbal" / a.case
    out.mkdir(parents=True, exist_ok=True)
    record_path = HERE / "results" / f"profile_gimbal_{a.case}{a.suffix}.json"
    model = idn.SGCMGFitModel()
    opts = idn.FitOptions(progress=False)
    if a.case == "issue":
        logs = idn.load_logs(
            [str(LOGS / f"{s}.csv") for s in ("constant_rate_4000", "reversal_4500", "speed_step_4500")]
        )
        truth = logs[0].metadata["true_params"]
        base = model.set_params(model.start_params(logs, opts), {"bearing.preload": 6.0})
        free = ISSUE_FREE
        start = {n: truth[model.resolve_name(n)] * f for n, f in ISSUE_FACTORS.items()}
    else:
        logs = idn.load_logs([str(LOGS)])
        truth = logs[0].metadata["true_params"]
        base, free, start = None, None, None
    t0 = time.perf_counter()
    res = idn.fit(
        logs, free, base=base, start=start, model=model, options=opts, checkpoint=out / "checkpoint.json", resume=True
    )
    fit_s = time.perf_counter() - t0
    ivs = res.identifiability["intervals"]
    rec = dict(
        case=a.case,
        logs=[lg.label for lg in logs],
        machine_load_before=os.getloadavg(),
        fit=dict(
            wall_s=fit_s,
            iterations=res.iterations,
            cost=res.cost,
            converged=res.converged,
            resumed_note="wall_s of this run only",
        ),
        flagged=idn_flagged(res),
        correlation=dict(names=res.names, matrix=np.asarray(res.correlation).tolist()),
        parameters={
            n: dict(
                truth=truth.get(n),
                value=float(res.values[i]),
                stderr=float(res.stderr[i]),
                wald=ivs[n]["wald"],
                transformed_wald=ivs[n]["transformed_wald"],
                coordinate=ivs[n]["coordinate"],
            )
            for i, n in enumerate(res.names)
        },
        profiles={},
        table=res.table(),
    )
    _write(record_path, rec)
    print(res.table(), flush=True)
    names = a.names.split(",") if a.names else rec["flagged"]
    for n in names:
        prof = idn.profile(res, [n], progress=True)[model.resolve_name(n)]
        d = prof.to_json()
        rec["profiles"][prof.name] = d
        rec["parameters"][prof.name]["profile"] = list(prof.interval)
        rec["parameters"][prof.name]["profile_status"] = prof.status
        rec["table"] = res.table()
        rec["machine_load_after"] = os.getloadavg()
        _write(record_path, rec)
        print(
            f"profile {prof.name}: {prof.interval} {prof.status}; {prof.lm_iterations} LM iterations, "
            f"{prof.points} points, {prof.wall_s:.0f} s",
            flush=True,
        )
        plot_profiles(res, REPO / "docs" / "figures" / f"profile_gimbal_{a.case}{a.suffix}.png")
    print(res.table())


def idn_flagged(res):
    """The parameters the report flags (the ones ``identification.profile`` takes by default)."""
    idf = res.identifiability
    out = set(idf["poorly"]) | {n for c in idf["correlated"] for n in c["pair"]}
    out |= {k for w in idf["weak"] for k in w["combination"] if k in res.names}
    return [n for n in res.names if n in out]


if __name__ == "__main__":
    main()
