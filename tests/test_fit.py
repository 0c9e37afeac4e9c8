"""Identification: recovery from synthetic logs, honest intervals, resume, the constraint layer."""

from __future__ import annotations

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_close

import identification as idn
import identification.fitting._optimisers as fitmod
import sgcmg_jax as sj

TRUTH = {"sigma0": 1.6e5, "sigma1": 25.0, "F_S": 15.0, "F_C": 9.2, "omega_s": 2.2, "preload": 6.0}
# +-50 % (and F_C, F_S moved apart so that the ordering stays valid): never the truth
START_FACTORS = {"sigma0": 1.5, "sigma1": 0.6, "F_S": 1.3, "F_C": 0.7, "omega_s": 1.4, "preload": 0.5}


def _truth_params():
    return sj.set_params(sj.paper_params(), TRUTH)


def _make_logs(tmp_path, duration, *, noise=0.0, counts=None, seed=0, scenarios=None):
    """Synthetic logs written with identification.write_log: an encoder angle and constant or
    stepped drive columns.  ``counts``: quantise to that many counts per revolution."""
    ts = np.round(np.arange(0.0, duration, 1e-3), 9)
    rng = np.random.default_rng(seed)
    scenarios = scenarios or [
        ("c4000", 4000.0, 45e3, None, 0.3),
        ("c6000", 6000.0, 45e3, None, 1.3),
        ("rev5000", 5000.0, 41e3, duration / 2, 2.0),
    ]
    logs = []
    for name, rpm, freq, t_rev, phase, *rest in scenarios:
        volts = rest[0] if rest else 400.0
        alpha = (
            sj.Signal.constant(math.pi / 2)
            if t_rev is None
            else sj.Signal.steps([0.0, t_rev], [math.pi / 2, -math.pi / 2])
        )
        inputs = sj.Inputs(sj.Signal.constant(rpm), sj.Signal.constant(freq), sj.Signal.constant(volts), alpha)
        y0 = sj.steady_initial_state(_truth_params(), inputs, spin_angle=phase)
        tr = sj.simulate(_truth_params(), inputs, ts, y0=y0, rtol=1e-10, atol=1e-10)
        theta = np.asarray(tr.theta) + noise * rng.normal(size=ts.size)
        const = {"drive_frequency_Hz": freq, "drive_voltage_V": volts}
        kw = {}
        if t_rev is None:
            const["drive_phase_rad"] = math.pi / 2
        else:
            kw["drive"] = {"drive_phase_rad": np.where(ts < t_rev, math.pi / 2, -math.pi / 2)}
        if counts:
            kw.update(
                theta_counts=np.round(theta / (2 * np.pi) * counts).astype(np.int64), encoder_counts_per_rev=counts
            )
        else:
            kw["theta"] = theta
        lg = idn.write_log(
            tmp_path / name,
            t=ts,
            flywheel_speed_rpm=rpm,
            constant_inputs=const,
            sample_period_s=1e-3,
            label=name,
            experiment="custom",
            synthetic=True,
            **kw,
        )
        logs.append(idn.load_log(lg.path))
    return logs


def _start():
    return {k: TRUTH[k] * f for k, f in START_FACTORS.items()}


def test_transform_keeps_coulomb_below_static_friction():
    tr = idn.ParameterTransform(["F_S", "F_C", "sigma0"], space=idn.SGCMGFitModel())
    base = sj.paper_params()
    for u in np.random.default_rng(1).normal(scale=5.0, size=(50, 3)):
        vals = tr.to_physical(jnp.asarray(u), base)
        assert 0 < float(vals["friction.F_C"]) < float(vals["friction.F_S"])
        assert float(vals["friction.sigma0"]) > 0
    x = {"friction.F_S": 15.0, "friction.F_C": 9.2, "friction.sigma0": 1.6e5}
    back = tr.to_physical(jnp.asarray(tr.to_unconstrained(x, base)), base)
    for k, v in x.items():
        assert_close(back[k], v, rtol=1e-13, what=k)
    with pytest.raises(idn.FitSpecError, match="F_C"):
        tr.to_unconstrained({**x, "friction.F_C": 20.0}, base)
    with pytest.raises(KeyError, match="unknown parameter"):
        idn.ParameterTransform(["sigma9"], space=idn.SGCMGFitModel())


# slow for CI's 12-minute budget (the suite's longest test): the noisy test below fits the same
# three logs from the same +-50 % start in CI (truths inside their intervals); this stricter
# noise-free 0.1 % check of all six parameters runs with -m slow
@pytest.mark.slow
def test_noise_free_logs_recover_every_parameter_to_0p1_percent(tmp_path):
    logs = _make_logs(tmp_path, 0.3)
    res = idn.fit(logs, list(TRUTH), start=_start(), options=idn.FitOptions(max_iterations=60, progress=False))
    for n, v in zip(res.names, res.values):
        short = n.split(".")[1]
        rel = abs(v / TRUTH[short] - 1)
        assert rel < 1e-3, f"{n}: {v} vs truth {TRUTH[short]} (relative error {rel:.2e}); {res.table()}"


def test_noisy_quantised_logs_truth_inside_95_percent_intervals(tmp_path):
    logs = _make_logs(tmp_path, 0.3, noise=3e-6, counts=2**19, seed=11)
    free = ["sigma0", "sigma1", "F_S", "F_C", "omega_s"]
    res = idn.fit(
        logs,
        free,
        start={k: _start()[k] for k in free},
        base=sj.set_params(sj.paper_params(), {"preload": 6.0}),
        options=idn.FitOptions(max_iterations=40, progress=False),
    )
    for i, n in enumerate(res.names):
        lo, hi = res.ci95[i]
        t = TRUTH[n.split(".")[1]]
        assert lo < t < hi, f"{n}: truth {t} outside [{lo}, {hi}]\n{res.table()}"
        assert res.stderr[i] > 0
    # the residual standard deviation is that of the noise plus quantisation
    expected = math.sqrt(3e-6**2 + (2 * math.pi / 2**19) ** 2 / 12)
    assert res.identifiability["residual_std_rad"] == pytest.approx(expected, rel=0.15)


def test_killed_and_resumed_fit_gives_the_same_result(tmp_path, monkeypatch):
    logs = _make_logs(tmp_path, 0.2, scenarios=[("c4000", 4000.0, 45e3, None, 0.3)])
    free = ["sigma0", "F_S"]
    start = {"sigma0": 2.4e5, "F_S": 19.0}
    # 4 one-iteration chunks, killed in the second: as strong a test as more, and CI's budget is tight
    opts = dict(max_iterations=4, checkpoint_every=1, progress=False)
    full = idn.fit(logs, free, start=start, options=idn.FitOptions(**opts), checkpoint=tmp_path / "full.json")
    full_doc = idn.result_document(full)

    calls = {"n": 0}
    original = fitmod.LMRunner.chunk

    def dying_chunk(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt("killed")
        return original(self, *a, **kw)

    ck = tmp_path / "ck.json"
    monkeypatch.setattr(fitmod.LMRunner, "chunk", dying_chunk)
    with pytest.raises(KeyboardInterrupt):
        idn.fit(logs, free, start=start, options=idn.FitOptions(**opts), checkpoint=ck)
    monkeypatch.setattr(fitmod.LMRunner, "chunk", original)
    assert json.loads(ck.read_text())["iterations"] > 0
    resumed = idn.fit(logs, free, start=start, options=idn.FitOptions(**opts), checkpoint=ck, resume=True)
    doc = idn.result_document(resumed)
    for n in full_doc["parameters"]:
        assert doc["parameters"][n]["value"] == full_doc["parameters"][n]["value"]
        assert doc["parameters"][n]["stderr"] == full_doc["parameters"][n]["stderr"]
    assert doc["iterations"] == full_doc["iterations"]
    # the cost history keeps its iterations and stages across the kill (the plots' x axis, stage marks)
    for key in ("cost_history", "cost_history_iterations", "cost_history_stages"):
        assert doc[key] == full_doc[key], key
    assert len(doc["cost_history_iterations"]) == len(doc["cost_history"]) == len(doc["cost_history_stages"])


def test_fit_json_is_complete_and_identifiability_flags_an_undetermined_parameter(tmp_path):
    # gimbal motor off: the contact never slips, so the Stribeck velocity cannot be determined
    logs = _make_logs(tmp_path, 0.25, scenarios=[("off4000", 4000.0, 45e3, None, 0.3, 0.0)])
    res = idn.fit(
        logs,
        ["sigma0", "omega_s"],
        start={"sigma0": 1.9e5, "omega_s": 2.0},
        options=idn.FitOptions(max_iterations=6, progress=False),
    )
    assert "friction.omega_s" in res.identifiability["poorly"]
    assert any("friction.omega_s" in w["combination"] for w in res.identifiability["weak"])
    assert "friction.sigma0" not in res.identifiability["poorly"]
    doc = idn.write_result(res, tmp_path / "fit.json", command="sgcmg fit test")
    on_disk = json.loads((tmp_path / "fit.json").read_text())
    assert on_disk["parameters"].keys() == doc["parameters"].keys()
    for key in (
        "parameters",
        "correlation",
        "cost",
        "iterations",
        "status",
        "data",
        "software",
        "command",
        "identifiability",
    ):
        assert key in on_disk
    assert len(on_disk["data"][0]["sha256"]) == 64
    p = on_disk["parameters"]["friction.sigma0"]
    assert p["ci95"][0] < p["value"] < p["ci95"][1] and p["unit"] == "N/rad"
    assert abs(on_disk["correlation"]["matrix"][0][0] - 1) < 1e-12


@pytest.mark.slow
def test_monte_carlo_coverage_of_95_percent_intervals(tmp_path):
    """Coverage over seeds (run with -m slow): the fraction of (seed, parameter) pairs whose 95 %
    interval holds the truth.  Printed, and asserted loosely (>= 80 %) given the small sample."""
    free = ["sigma0", "sigma1", "F_S", "F_C", "omega_s"]
    hits, total = 0, 0
    for seed in range(8):
        folder = tmp_path / f"s{seed}"
        folder.mkdir()
        logs = _make_logs(folder, 0.3, noise=3e-6, counts=2**19, seed=100 + seed)
        res = idn.fit(
            logs,
            free,
            start={k: _start()[k] for k in free},
            base=sj.set_params(sj.paper_params(), {"preload": 6.0}),
            options=idn.FitOptions(max_iterations=40, progress=False),
        )
        for i, n in enumerate(res.names):
            lo, hi = res.ci95[i]
            hits += lo < TRUTH[n.split(".")[1]] < hi
            total += 1
    print(f"coverage of the 95 % intervals: {hits}/{total} = {hits / total:.2f}")
    assert hits / total >= 0.8


def test_cli_fit_writes_fit_json_and_plots_and_rejects_a_bad_log(tmp_path, capsys):
    from sgcmg_cli.main import main

    logs = _make_logs(tmp_path, 0.25, scenarios=[("c4000", 4000.0, 45e3, None, 0.3)])
    out = tmp_path / "out"
    code = main(
        ["fit", str(logs[0].path), "--free", "sigma0", "--fix", "preload=6", "--max-iterations", "4", "--out", str(out)]
    )
    assert code == 0
    doc = json.loads((out / "fit.json").read_text())
    assert list(doc["parameters"]) == ["friction.sigma0"]
    assert doc["fixed"]["bearing.preload"] == 6.0
    assert (out / "fit_logs.png").stat().st_size > 0 and (out / "fit_summary.png").stat().st_size > 0
    assert "friction.sigma0" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    bad.write_text(logs[0].path.read_text().replace("time_s", "time_ms"))
    (tmp_path / "bad.json").write_text((tmp_path / "c4000.json").read_text())
    assert main(["fit", str(bad), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "time_ms" in err and "Fix" in err


def test_the_stagnation_stop_ends_a_stage_that_cannot_improve(tmp_path, monkeypatch):
    """An optimiser that makes no progress: each stage ends after its first chunk (not at its
    iteration budget), and the last stage's result is reported as stopped there."""
    import identification.fitting._optimisers as opt

    logs = _make_logs(tmp_path, 0.25, scenarios=[("c4000", 4000.0, 45e3, None, 0.3)])
    calls = []

    def stuck(self, u, solver_state, steps):
        calls.append(self.problem.kind)
        return np.asarray(u), solver_state, steps, False

    monkeypatch.setattr(opt.LMRunner, "chunk", stuck)
    res = idn.fit(
        logs,
        ["sigma0"],
        start={"sigma0": 2.0e5},
        options=idn.FitOptions(max_iterations=40, checkpoint_every=5, progress=False),
    )
    assert calls == ["increments", "levels"]
    assert res.iterations == 10
    assert res.values[0] == pytest.approx(2.0e5, rel=1e-12)  # nothing moved it


def test_bad_options_are_refused_before_any_work():
    with pytest.raises(idn.FitSpecError, match="unknown method 'bfgs'"):
        idn.FitOptions(method="bfgs")
    for bad in (dict(max_iterations=0), dict(rtol=-1.0), dict(homotopy_stagnation_rtol=-1.0)):
        with pytest.raises(idn.FitSpecError, match=next(iter(bad))):
            idn.FitOptions(**bad)
    with pytest.raises(idn.FitSpecError, match="adaptive steps only"):
        idn.fit([], options=idn.FitOptions(dt=1e-4), model=idn.AxisFitModel())
