"""Issue 17: the residual diagnostics of every bundled log at its synthetic truth (no fit).

At the true parameters (``data/params_true.json``) and the logs' own initial flywheel phase, a log's
residual is what the model cannot explain by construction: the measurement noise and quantization
for the clean logs, plus the mount's motion for ``data/robustness/constant_rate_4000_mount66``
(once without and once with the mount model).  False alarms on the clean logs would show here.

    nice -n 10 python benchmarks/diagnostics_at_truth.py

Writes ``benchmarks/results/diagnostics_at_truth.json`` atomically (all logs in one go).
"""

from __future__ import annotations

import json
import pathlib
import time

import jax.numpy as jnp
import numpy as np

import sgcmg_jax as sj
from identification import Problem, SGCMGFitModel, load_log, residual_diagnostics

REPO = pathlib.Path(__file__).resolve().parents[1]
OUT = REPO / "benchmarks" / "results" / "diagnostics_at_truth.json"


def _one(path: pathlib.Path, model: SGCMGFitModel) -> dict:
    truth = sj.load_params(REPO / "data" / "params_true.json", sj.paper_params())
    log = load_log(path)
    pr = Problem([log], ["friction.sigma0"], truth, None, kind="levels", model=model)
    u0 = pr.transform.to_unconstrained({"friction.sigma0": float(sj.get_param(truth, "friction.sigma0"))}, truth)
    phase = float(log.metadata["x_experiment"]["initial"]["spin_angle_rad"])
    t0 = time.perf_counter()
    diag = residual_diagnostics(pr, jnp.asarray(np.concatenate([u0, [phase]])))
    (e,) = diag["logs"]
    return dict(
        log=str(path.relative_to(REPO)),
        mount_model=model.mount,
        verdict=diag["verdict"],
        residual_std_rad=e["residual_std"],
        noise_floor_rad=e["noise_floor"],
        std_over_floor=e["std_over_floor"],
        autocorrelation_time=e["autocorrelation_time"],
        ljung_box_p=e["ljung_box"]["p_value"],
        peaks=e["peaks"],
        findings=[f["message"] + " -> " + f["fix"] for f in diag["findings"]],
        seconds=time.perf_counter() - t0,
    )


def main() -> None:
    rows = [_one(p, SGCMGFitModel()) for p in sorted((REPO / "data" / "logs").glob("*.csv"))]
    mount_log = REPO / "data" / "robustness" / "constant_rate_4000_mount66.csv"
    rows += [_one(mount_log, SGCMGFitModel()), _one(mount_log, SGCMGFitModel(mount=True))]
    for r in rows:
        print(
            f"{r['log']:<50} mount model {r['mount_model']!s:<5} SD/floor {r['std_over_floor']:6.2f} "
            f"tau {r['autocorrelation_time']:5.2f} LB p {r['ljung_box_p']:.2g}  {r['verdict']}"
        )
    sj.atomic_write_text(OUT, json.dumps(dict(rows=rows), indent=2) + "\n")


if __name__ == "__main__":
    main()
