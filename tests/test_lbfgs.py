"""optax L-BFGS (``--method lbfgs``): its reverse-mode gradient, its checkpointed path, its answer.

References: central finite differences of the same cost (the gradient), an uninterrupted run of
the same chunks (resume), and Levenberg-Marquardt's minimum on the same synthetic log, itself
checked against the known truth (the answer).  The problem is a 1-DOF Coulomb friction axis:
much cheaper to simulate and compile than the gimbal.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import identification as idn
import identification.fitting._optimisers as optmod
import sgcmg_jax as sj

TRUTH = dict(inertia=2.0, viscous=3.0, F_C=1.5, offset=0.3)
AWAY = dict(inertia=1.5, viscous=0.6, F_C=1.4, offset=0.5)  # start factors: never the truth
TIGHT = dict(rtol=1e-10, atol=1e-12)  # the cost is then smooth far below the tolerances tested


def _log(tmp_path, duration, noise=1e-7, seed=0):
    """An open-loop axis log: a 3 Hz sine plus a 2 Hz square force, so that the velocity reverses
    (Coulomb friction and the force offset are then told apart), with white position noise of
    ``noise`` (m; the encoder resolution is 1e-7 m)."""
    ts = np.round(np.arange(0.0, duration, 1e-3), 9)
    force = 6.0 * np.sin(2 * np.pi * 3 * ts) + 2.0 * np.sign(np.sin(2 * np.pi * 2 * ts))
    inputs = sj.AxisInputs.open_loop(ts, force)
    p = sj.AxisParams(**TRUTH, eps_v=1e-3)
    tr = sj.simulate_axis(p, inputs, ts, model=sj.AxisModel("coulomb"), rtol=1e-11, atol=1e-13)
    q = np.asarray(tr.q) + noise * np.random.default_rng(seed).normal(size=ts.size)
    return idn.write_axis_log(
        tmp_path / "axis",
        t=ts,
        axis="linear",
        position=q,
        sample_period_s=1e-3,
        sidecar={"encoder_resolution": 1e-7, "initial": {"velocity": 0.0}},
        force=force,
    )


def _start():
    return {n: TRUTH[n] * AWAY[n] for n in TRUTH}


def test_options_name_the_bad_lbfgs_or_adam_setting():
    assert idn.FitOptions(method="lbfgs").method == "lbfgs"
    with pytest.raises(idn.FitSpecError, match="lbfgs_memory = 0: must be a whole number >= 1"):
        idn.FitOptions(method="lbfgs", lbfgs_memory=0)
    with pytest.raises(idn.FitSpecError, match="lbfgs_rtol = -1.0: must be a positive number"):
        idn.FitOptions(lbfgs_rtol=-1.0)
    with pytest.raises(idn.FitSpecError, match="adam_final_learning_rate = 0.1: .* no larger than adam_learning_rate"):
        idn.FitOptions(method="adam", adam_learning_rate=0.05, adam_final_learning_rate=0.1)
    with pytest.raises(idn.FitSpecError, match="unknown method 'bfgs': use one of 'lm', 'lbfgs', 'adam'"):
        idn.FitOptions(method="bfgs")


def test_cli_takes_method_lbfgs(tmp_path, capsys):
    from sgcmg_cli.main import main

    # argparse accepts the method; the run then stops at the missing log (status 2, named)
    assert main(["fit", str(tmp_path / "missing.csv"), "--method", "lbfgs", "--out", str(tmp_path / "o")]) == 2
    assert "missing" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["fit", str(tmp_path / "missing.csv"), "--method", "bfgs"])
    assert "invalid choice: 'bfgs'" in capsys.readouterr().err


@pytest.fixture(scope="module")
def reverse_problem(tmp_path_factory):
    """The fit's residuals on a short log in reverse mode (what L-BFGS differentiates), with the
    cost normalised to 1/2 at the start, as the fitter does."""
    logs = [_log(tmp_path_factory.mktemp("lbfgs"), 0.1)]
    model = idn.model_for_logs(logs)
    base = sj.AxisParams(**TRUTH, eps_v=1e-3)
    options = idn.FitOptions(method="lbfgs", progress=False, **TIGHT)
    pr = idn.Problem(logs, list(TRUTH), base, None, options, kind="increments", forward=False, model=model)
    u0 = pr.transform.to_unconstrained(_start(), base)
    pr.normaliser = 1.0 / np.sqrt(2 * pr.cost(u0))
    return pr, u0, optmod.LBFGSRunner(pr)  # one runner: its programs compile once for both tests


def test_reverse_mode_gradient_of_the_cost_matches_central_differences(reverse_problem):
    pr, u0, runner = reverse_problem
    value, g = runner.value_and_grad(u0)
    assert value == pytest.approx(0.5, rel=1e-12)  # the normalised start cost
    h = 1e-4
    fd = np.array([(pr.cost(u0 + h * e) - pr.cost(u0 - h * e)) / (2 * h) for e in np.eye(u0.size)]) * pr.normaliser**2
    # The adaptive solver's step sequence changes with the parameters, which puts a noise of
    # ~2e-8 relative into the cost (measured: central differences with h = 1e-7 are noise); at
    # h = 1e-4 that noise and the O(h^2) truncation leave ~1e-3 of the largest component.
    # (Reverse mode agrees with the forward-mode J^T r to 3e-8 on this problem.)
    np.testing.assert_allclose(g, fd, rtol=0, atol=2e-3 * np.max(np.abs(fd)))
    assert np.min(np.abs(fd)) > 5 * 2e-3 * np.max(np.abs(fd))  # a wrong or missing component fails
    assert np.max(np.abs(g / fd - 1)) > 0  # not the same computation


# slow for CI's 12-minute budget: the checkpoint-and-resume driver is the one test_fit's killed-and-
# resumed LM fit checks in CI; this checks L-BFGS's own state round trip (-m slow)
@pytest.mark.slow
def test_lbfgs_chunks_resume_on_the_same_path(reverse_problem):
    pr, u0, runner = reverse_problem
    before = runner.evaluations
    u_once, _, done, _ = runner.chunk(u0, None, 2)
    assert done == 2
    u_part, saved, _, _ = runner.chunk(u0, None, 1)
    saved = json.loads(json.dumps(saved))  # what a checkpoint holds
    u_resumed, _, _, _ = runner.chunk(u_part, saved, 1)
    np.testing.assert_array_equal(u_resumed, u_once)  # bit for bit: the same path
    assert pr.cost(u_once) < 0.5 * pr.cost(u0)
    # at least one value-and-gradient per iteration, plus one for each fresh start
    assert runner.evaluations - before >= (2 + 1) + (1 + 1) + 1
    with pytest.raises(idn.FitSpecError, match="checkpointed optimiser state has 3 parts"):
        runner.chunk(u0, saved[:3], 1)


@pytest.mark.slow
def test_lbfgs_reaches_the_levenberg_marquardt_minimum(tmp_path):
    """From a start 25-80 % away from the truth, L-BFGS ends at LM's minimum: a cost no higher to
    1e-6 relative and the same parameters to 1e-4 (measured: -1.2e-6 and 3.6e-6, docs/identification.md).
    A noisy log, so that the minimum has a cost to compare (noise-free, both costs go to ~0)."""
    logs = [_log(tmp_path, 0.4)]
    model = idn.model_for_logs(logs)
    base = sj.AxisParams(**TRUTH, eps_v=1e-3)
    fits = {
        m: idn.fit(
            logs,
            list(TRUTH),
            base=base,
            start=_start(),
            model=model,
            options=idn.FitOptions(method=m, max_iterations=80, checkpoint_every=10, progress=False, **TIGHT),
        )
        for m in ("lm", "lbfgs")
    }
    lm, lb = fits["lm"], fits["lbfgs"]
    for m, r in fits.items():  # the figures docs/identification.md quotes (pytest -s shows them)
        print(f"{m}: {r.iterations} iterations, {r.evaluations} evaluations, cost {r.cost!r}, {r.wall_time_s:.0f} s")
    print(f"cost ratio - 1: {lb.cost / lm.cost - 1:.2e}; parameters: {np.max(np.abs(lb.values / lm.values - 1)):.2e}")
    assert lb.names == lm.names
    # at least as low as LM's minimum, to 1e-6: measured, L-BFGS ends 1.2e-6 below the point where
    # LM's step-size test stops it (LM's own stop is that far from the floor)
    assert lb.cost / lm.cost - 1 < 1e-6, (lb.cost, lm.cost)
    assert lb.cost / lm.cost - 1 > -1e-5, (lb.cost, lm.cost)  # and the same minimum
    np.testing.assert_allclose(lb.values, lm.values, rtol=1e-4)
    # and LM's minimum is the truth, to its error bars (noise 1e-7 m on 400 samples)
    for n, v, se in zip(lm.names, lm.values, lm.stderr):
        assert abs(v - TRUTH[n]) < 4 * se, f"{n}: {v} +- {se} vs truth {TRUTH[n]}"
    assert lb.evaluations > lb.iterations  # counted: the line search's trials and the first gradient
