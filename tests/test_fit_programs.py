"""A fit's programs are compiled once per process, and the answers do not depend on it.

The residuals, the Levenberg-Marquardt step (with the forward-mode Jacobian inside) and the error
bars' Jacobian are module-level programs of the problem's traced data (``identification.fitting._problem``):
a second fit of logs of the same shapes, with other values and from another start, compiles
nothing; the error bars reuse the optimiser's last Jacobian, which equals a fresh one.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_close
from test_fit import TRUTH, _make_logs

import identification as idn
import identification.fitting._optimisers as O
import identification.fitting._problem as P
from identification.fitting._problem import Problem, _value_and_jac

SCENARIO = [("c6000", 6000.0, 45e3, None, 1.3)]
FREE = ["sigma0", "F_S", "preload"]


def _opts():
    return idn.FitOptions(max_iterations=6, checkpoint_every=3, progress=False)


PROGRAMS = (P._primal, P._value_and_jac, O._lm_init, O._lm_step, O._lm_terminate)


def _traces():
    # how many signatures each program has been traced and compiled for (jax's cache of the jit)
    return [f._cached._cache_size() for f in PROGRAMS]


def test_a_second_fit_of_other_logs_of_the_same_shapes_compiles_nothing(tmp_path):
    a = _make_logs(tmp_path / "a", 0.25, scenarios=SCENARIO, noise=2e-6, seed=1)
    b = _make_logs(tmp_path / "b", 0.25, scenarios=SCENARIO, noise=2e-6, seed=2)
    first = idn.fit(a, FREE, start={k: 1.3 * TRUTH[k] for k in FREE}, options=_opts())
    before = _traces()
    second = idn.fit(b, FREE, start={k: 0.8 * TRUTH[k] for k in FREE}, options=_opts())
    assert _traces() == before
    # it did fit other data: a different answer, both stages run
    assert not np.allclose(first.values, second.values, rtol=1e-9)
    assert second.iterations > 3


def test_the_error_bars_jacobian_is_the_optimisers_last_and_equals_a_fresh_one(tmp_path):
    logs = _make_logs(tmp_path, 0.25, scenarios=SCENARIO)
    res = idn.fit(logs, FREE, start={k: 1.2 * TRUTH[k] for k in FREE}, options=_opts())
    pr = res.rebuild_problem()
    cached_r, cached_j = pr.value_and_jac_u(res.u)  # remembered from the last LM step
    r, j = _value_and_jac(pr.core, jnp.asarray(res.u))
    assert_close(cached_r, np.asarray(r), rtol=0, atol=1e-10)
    assert_close(cached_j, np.asarray(j), rtol=1e-10, atol=1e-12 * float(np.max(np.abs(j))))


def test_increments_are_the_sample_differences_padded_with_a_leading_zero(tmp_path):
    logs = _make_logs(tmp_path, 0.25, scenarios=SCENARIO)
    model = idn.model_for_logs(logs)
    base = model.default_base()
    lev = Problem(logs, ["sigma0"], base, None, _opts(), kind="levels", model=model)
    inc = Problem(logs, ["sigma0"], base, None, _opts(), kind="increments", model=model)
    u = np.array([np.log(1.2e5), 0.3])
    r_lev = np.asarray(lev.residuals_u(jnp.asarray(u)))
    r_inc = np.asarray(inc.residuals_u(jnp.asarray(u)))
    assert r_inc.shape == r_lev.shape and r_inc[0] == 0.0
    # levels less their mean offset: the increments of both are the same numbers
    assert_close(r_inc[1:], np.diff(r_lev), rtol=0, atol=1e-9 * float(np.max(np.abs(r_lev))))
    (blk,) = inc.residual_blocks(r_inc)
    assert blk.shape == (1, r_lev.size - 1)


def test_the_gimbal_plug_in_holds_the_rocking_looser_and_the_residuals_do_not_move(tmp_path):
    """The plug-in solves at sgcmg_jax.GIMBAL_TOLERANCE_SCALE (half the steps: tests/test_simulate.py,
    benchmarks/tolerance_scale.py); its residuals equal those at the simulation default STATE_SCALE to
    far below one encoder count (the residual unit).  A scale that is not 9 positive numbers is refused."""
    import pytest

    import sgcmg_jax as sj

    assert idn.SGCMGFitModel().tolerance_scale == sj.GIMBAL_TOLERANCE_SCALE
    for bad in ([1.0] * 8, [1.0] * 8 + [-1.0], [1.0] * 8 + [float("nan")]):
        with pytest.raises(ValueError, match="tolerance_scale"):
            idn.SGCMGFitModel(tolerance_scale=bad)
    logs = _make_logs(tmp_path, 0.2, scenarios=SCENARIO)
    u = None
    res = {}
    cases = (
        ("gimbal", sj.GIMBAL_TOLERANCE_SCALE, None),
        ("default", sj.STATE_SCALE, None),
        ("converged", sj.STATE_SCALE, idn.FitOptions(rtol=1e-10, atol=1e-10)),
    )
    for name, sc, opts in cases:
        pr = Problem(logs, FREE, sj.paper_params(), options=opts, model=idn.SGCMGFitModel(tolerance_scale=sc))
        if u is None:
            start = {n: 1.2 * TRUTH[k] for k, n in zip(FREE, pr.transform.names)}
            u = np.concatenate([pr.transform.to_unconstrained(start, pr.base), [0.7]])
        res[name] = np.asarray(pr.residuals_u(jnp.asarray(u)))
    err = {k: float(np.max(np.abs(res[k] - res["converged"]))) for k in ("gimbal", "default")}
    # in encoder counts (the residual unit)
    assert err["gimbal"] < max(3 * err["default"], 3e-3), err


def test_a_result_is_plain_data_and_rebuilds_its_problem_from_the_logs(tmp_path):
    logs = _make_logs(tmp_path, 0.25, scenarios=SCENARIO)
    res = idn.fit(logs, FREE, start={k: 1.2 * TRUTH[k] for k in FREE}, options=_opts())
    live = res.rebuild_problem()
    (lf,) = res.logs
    ch = lf.channels["angle"]
    # the per-log data are the residuals the fit minimised (levels, offset profiled out), in rad
    r = np.asarray(live.residuals_u(res.u)) * live.scales["angle"]
    assert_close(ch.residual, r, rtol=0, atol=1e-15)
    assert_close(ch.fitted - ch.measured, ch.residual, rtol=0, atol=1e-15)
    assert ch.unit == "rad" and lf.sha256 == logs[0].sha256
    assert res.units["friction.sigma0"] == "N/rad" and set(res.base_values) >= set(res.names)
    # a new Problem from the same logs: the same residuals, the same normalised cost
    again = res.rebuild_problem(logs)
    assert again is not live
    assert_close(np.asarray(again.residuals_u(res.u)), np.asarray(live.residuals_u(res.u)), rtol=0, atol=0)
    assert again.normaliser == live.normaliser
    with pytest.raises(idn.FitSpecError, match="not the fit's"):
        res.rebuild_problem(logs + logs)
