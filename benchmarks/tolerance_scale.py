"""How loosely may the solver hold the rocking when the outputs are the gimbal's?  Steps and errors
per rocking tolerance factor.

    python benchmarks/tolerance_scale.py

``sgcmg_jax.simulate`` integrates the state divided by a per-component ``tolerance_scale`` (default
``STATE_SCALE``: the rocking angles at 1e-6 rad, their rates at 1e-3 rad/s).  Here the four rocking
components of that scale are multiplied by 1 (the default), 100 (``GIMBAL_TOLERANCE_SCALE``, what
the fits use), 1000 and 10 000, at rtol = atol = 1e-8, and each is measured as
``search_tolerance.py`` measures a tolerance:

* primal: each bundled log (``data/logs``), simulated as the gimbal fit model does (paper
  parameters, the log's inputs and initial state, flywheel phase 0.3 rad), against a converged solve
  (rtol = atol = 1e-10, default scale): accepted steps and the largest angle difference after
  removing the mean (the fit profiles the encoder offset out), in rad and in encoder counts;
* Jacobian: the forward-mode Jacobian the Levenberg-Marquardt iterations use, against the one at
  1e-10 with the default scale: the largest relative column error, (a) at the paper's parameters
  on two bundled logs (constant 4000 rpm, reversal 4500 rpm), the six default free parameters and the
  two phases; (b) at the start of the fit tests (three 0.3 s noise-free logs, the six parameters at
  +-50 % of the truth, the increments stage).

Step counts and errors do not depend on the machine's load.  Writes
``benchmarks/results/tolerance_scale.json`` atomically and prints the table.
"""

from __future__ import annotations

import json
import pathlib
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "tests")]

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import test_fit  # noqa: E402  (tests/: the fit tests' scenarios)
from _common import RESULTS, machine_info  # noqa: E402
from search_tolerance import bundled_starts  # noqa: E402  (the fit model's start of each bundled log)

import identification as idn  # noqa: E402
import sgcmg_jax as sj  # noqa: E402

FACTORS = (1, 100, 1000, 10_000)
RTOL = 1e-8
REF_RTOL = 1e-10


def scale_of(factor: float) -> tuple[float, ...]:
    return tuple(v * factor if i < 4 else v for i, v in enumerate(sj.STATE_SCALE))


def _jacobian(logs, base, names, values, phases, kind, rtol, factor):
    model = idn.SGCMGFitModel(tolerance_scale=scale_of(factor))
    pr = idn.Problem(logs, list(names), base, options=idn.FitOptions(rtol=rtol, atol=rtol), kind=kind, model=model)
    u = np.concatenate([pr.transform.to_unconstrained(values, base), phases])
    return np.asarray(jax.jacfwd(pr.residuals_u)(jnp.asarray(u)))


def _column_error(jac, ref) -> float:
    cols = np.linalg.norm(jac - ref, axis=0) / np.linalg.norm(ref, axis=0)
    return float(np.max(cols)) if np.all(np.isfinite(cols)) else float("inf")


def main() -> None:
    model = idn.SGCMGFitModel()
    base = sj.paper_params()
    rows = []
    starts = bundled_starts(model, base)
    logs = [lg for lg, _, _ in starts]
    for _, d, y0 in starts:

        def run(rtol, factor, d=d, y0=y0):
            tr = sj.simulate(
                base,
                d.inputs,
                jnp.asarray(d.ts),
                y0=y0,
                rtol=rtol,
                atol=rtol,
                max_steps=2_000_000,
                tolerance_scale=scale_of(factor),
            )
            th = np.asarray(tr.theta)
            return int(tr.num_steps), th - th.mean()

        _, ref = run(REF_RTOL, 1)
        steps = {f: run(RTOL, f) for f in FACTORS}
        for f in FACTORS:
            err = float(np.max(np.abs(steps[f][1] - ref)))
            rows.append(
                dict(
                    log=d.label,
                    rocking_factor=f,
                    steps=steps[f][0],
                    steps_ratio_to_default=steps[1][0] / steps[f][0],
                    max_error_rad=err,
                    max_error_counts=err / d.scales["angle"],
                )
            )
    jac_logs = [lg for lg in logs if lg.path.stem in ("constant_rate_4000", "reversal_4500")]
    names, values = model.default_free, model.params_to_dict(base)
    ref_a = _jacobian(jac_logs, base, names, values, [0.3, 0.3], "levels", REF_RTOL, 1)
    jac_a = {
        f: _column_error(_jacobian(jac_logs, base, names, values, [0.3, 0.3], "levels", RTOL, f), ref_a)
        for f in FACTORS
    }
    with tempfile.TemporaryDirectory() as tmp:
        tlogs = test_fit._make_logs(pathlib.Path(tmp), 0.3)
        start = {model.resolve_name(k): v for k, v in test_fit._start().items()}
        ph = [0.3, 1.3, 2.0]
        ref_b = _jacobian(tlogs, base, start, start, ph, "increments", REF_RTOL, 1)
        jac_b = {
            f: _column_error(_jacobian(tlogs, base, start, start, ph, "increments", RTOL, f), ref_b) for f in FACTORS
        }
    worst = {f: max(x["max_error_rad"] for x in rows if x["rocking_factor"] == f) for f in FACTORS}
    mean_steps = {f: float(np.mean([x["steps"] for x in rows if x["rocking_factor"] == f])) for f in FACTORS}
    print(f"{'factor':>7} {'mean steps':>11} {'worst angle error (rad)':>24} {'Jacobian error (a)':>19} {'(b)':>9}")
    for f in FACTORS:
        print(f"{f:>7} {mean_steps[f]:>11.0f} {worst[f]:>24.3g} {jac_a[f]:>19.3g} {jac_b[f]:>9.3g}")
    doc = dict(
        machine=machine_info(),
        what=__doc__.split("\n\n")[1],
        rtol=RTOL,
        reference_rtol=REF_RTOL,
        rows=rows,
        mean_steps={str(f): mean_steps[f] for f in FACTORS},
        worst_error_rad={str(f): worst[f] for f in FACTORS},
        jacobian_max_relative_column_error={str(f): jac_a[f] for f in FACTORS},
        jacobian_max_relative_column_error_at_test_start={str(f): jac_b[f] for f in FACTORS},
    )
    RESULTS.mkdir(exist_ok=True)
    sj.atomic_write_text(RESULTS / "tolerance_scale.json", json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
