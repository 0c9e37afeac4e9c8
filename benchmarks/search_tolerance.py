"""Can a fit iterate at a looser solver tolerance?  The primal error and the Jacobian's error per rtol.

    python benchmarks/search_tolerance.py

Issue 11 proposed "tolerances tied to the measurement noise for early iterations".  Two figures
decide it, per rtol = atol in {1e-8 (the fit's default), 3e-8, 1e-7, 1e-6, 3e-6, 1e-5}:

* primal: for each bundled log (``data/logs``), the gimbal fit model's simulation (paper
  parameters, the log's inputs and initial state, flywheel phase 0.3 rad) against a converged solve
  at 1e-10: accepted steps and the largest angle difference after removing the mean (the fit
  profiles the encoder offset out), in counts of the log's encoder;
* Jacobian: the forward-mode Jacobian the Levenberg-Marquardt iterations use
  (``jax.jacfwd`` of ``identification.Problem.residuals_u``: diffrax ForwardMode through the same
  adaptive solve), against the one at 1e-10: the largest relative column error, (a) at the paper's
  parameters on two bundled logs (constant 4000 rpm, reversal 4500 rpm), the six default free
  parameters and the two phases; (b) at the start of the fit tests (``tests/test_fit.py``: three
  0.3 s noise-free logs, the six parameters at +-50 % of the truth, the increments stage).

Step counts and errors do not depend on the machine's load; wall times do and are not recorded.
Writes ``benchmarks/results/search_tolerance.json`` atomically and prints the table.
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
from _common import REPO, RESULTS, machine_info  # noqa: E402

import identification as idn  # noqa: E402
import sgcmg_jax as sj  # noqa: E402

RTOLS = (1e-10, 1e-8, 3e-8, 1e-7, 1e-6, 3e-6, 1e-5)


def _jacobian_errors(logs, model, base, names, values, phases, kind) -> dict[float, float]:
    """Per rtol after the first: the largest relative column error of the forward-mode Jacobian
    of ``names`` at ``values`` (and the flywheel ``phases``) against the one at ``RTOLS[0]``."""
    out, ref = {}, None
    for rtol in RTOLS:
        pr = idn.Problem(logs, list(names), base, options=idn.FitOptions(rtol=rtol, atol=rtol), kind=kind, model=model)
        u = np.concatenate([pr.transform.to_unconstrained(values, base), phases])
        jac = np.asarray(jax.jacfwd(pr.residuals_u)(jnp.asarray(u)))
        if ref is None:
            ref = jac
            continue
        cols = np.linalg.norm(jac - ref, axis=0) / np.linalg.norm(ref, axis=0)
        out[rtol] = float(np.max(cols)) if np.all(np.isfinite(cols)) else float("inf")
    return out


def bundled_starts(model, base):
    """Per bundled log: its prepared data and the state the gimbal fit model starts it from (the
    log's initial gimbal rate and contact state, flywheel phase 0.3 rad)."""
    out = []
    for lg in idn.load_logs(REPO / "data" / "logs"):
        d = model.prepare(lg, idn.FitOptions())
        y0 = sj.steady_initial_state(
            base, d.inputs, t0=d.ts[0], gimbal_rate=d.init[0], xi=d.init[1], theta=0.0, spin_angle=0.3
        )
        out.append((lg, d, y0))
    return out


def main() -> None:
    # the simulation default scale, as recorded (since then the plug-in's own default is
    # GIMBAL_TOLERANCE_SCALE: benchmarks/tolerance_scale.py)
    model = idn.SGCMGFitModel(tolerance_scale=sj.STATE_SCALE)
    base = sj.paper_params()
    rows = []
    starts = bundled_starts(model, base)
    logs = [lg for lg, _, _ in starts]
    for _, d, y0 in starts:
        out = {}
        for rtol in RTOLS:
            tr = sj.simulate(base, d.inputs, jnp.asarray(d.ts), y0=y0, rtol=rtol, atol=rtol, max_steps=2_000_000)
            th = np.asarray(tr.theta)
            out[rtol] = (int(tr.num_steps), th - th.mean())
        count = d.scales["angle"]
        ref = out[RTOLS[0]][1]
        for rtol in RTOLS[1:]:
            steps, th = out[rtol]
            rows.append(
                dict(
                    log=d.label,
                    rtol=rtol,
                    steps=steps,
                    steps_ratio_to_default=out[1e-8][0] / steps,
                    max_error_counts=float(np.max(np.abs(th - ref)) / count),
                )
            )
    jac_logs = [lg for lg in logs if lg.path.stem in ("constant_rate_4000", "reversal_4500")]
    jac_err = _jacobian_errors(
        jac_logs, model, base, model.default_free, model.params_to_dict(base), [0.3, 0.3], "levels"
    )
    with tempfile.TemporaryDirectory() as tmp:
        tlogs = test_fit._make_logs(pathlib.Path(tmp), 0.3)
        start = {model.resolve_name(k): v for k, v in test_fit._start().items()}
        jac_err_start = _jacobian_errors(tlogs, model, base, start, start, [0.3, 1.3, 2.0], "increments")
    worst = {r: max(x["max_error_counts"] for x in rows if x["rtol"] == r) for r in RTOLS[1:]}
    ratio = {r: float(np.mean([x["steps_ratio_to_default"] for x in rows if x["rtol"] == r])) for r in RTOLS[1:]}
    print(
        f"{'rtol':>8} {'worst angle error (counts)':>28} {'steps at 1e-8 / steps':>24} "
        f"{'Jacobian error (a)':>20} {'(b)':>10}"
    )
    for r in RTOLS[1:]:
        print(f"{r:>8.0e} {worst[r]:>28.3g} {ratio[r]:>24.2f} {jac_err[r]:>20.3g} {jac_err_start[r]:>10.3g}")
    doc = dict(
        machine=machine_info(),
        what=__doc__.split("\n\n")[1],
        rows=rows,
        worst_error_counts={f"{r:.0e}": worst[r] for r in RTOLS[1:]},
        mean_step_ratio={f"{r:.0e}": ratio[r] for r in RTOLS[1:]},
        jacobian_max_relative_column_error={f"{r:.0e}": jac_err[r] for r in RTOLS[1:]},
        jacobian_max_relative_column_error_at_test_start={f"{r:.0e}": jac_err_start[r] for r in RTOLS[1:]},
    )
    RESULTS.mkdir(exist_ok=True)
    sj.atomic_write_text(RESULTS / "search_tolerance.json", json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
