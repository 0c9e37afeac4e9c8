"""Experiment design: the information of planned experiments and the schedule optimiser.

References independent of the code under test: a central finite-difference Jacobian of the
fitter's residuals, the closed-form D-optimal design of an exponential decay (Box and Lucas 1959),
and the spread of fits to synthesised logs (known truth).
"""

from __future__ import annotations

import copy
import math

import jax.numpy as jnp
import numpy as np
import pytest

import identification as idf
import sgcmg_jax as sj

FREE = ["friction.sigma0", "friction.F_S", "friction.omega_s"]


def _reversal(duration=0.1, t_rev=0.05, rpm=4500.0):
    return idf.parse_experiment(
        {
            "label": "short reversal",
            "experiment": "reversal",
            "duration_s": duration,
            "flywheel_speed_rpm": rpm,
            "drive": {"phase_rad": {"steps": [[0.0, math.pi / 2], [t_rev, -math.pi / 2]]}},
            # no ripple: the planned inputs are the nominal ones
            "measurement": {"speed_ripple_fraction": 0.0, "seed": 3},
        }
    )


def test_measurement_sigma_adds_quantisation_as_uniform_noise():
    d = _reversal()
    q = 2 * math.pi / 2**19
    assert idf.measurement_sigma(d) == pytest.approx(math.sqrt(2e-6**2 + q**2 / 12), rel=1e-12)
    d["measurement"]["angle_noise_rad"] = 0.0
    assert idf.measurement_sigma(d) == pytest.approx(q / math.sqrt(12), rel=1e-12)


def test_information_is_jtj_over_s2_of_the_fitters_residuals_and_matches_finite_differences():
    """F = J^T J / s^2 (flywheel phase eliminated) with J the Jacobian of the fitter's residuals
    (``Problem.residuals_u``, no Jacobian code) by central differences in ln x and in the phase, on
    a 0.1 s reversal with three free parameters.  Tolerances: the information at rtol = atol =
    1e-10, the differences at 1e-11 (at the default 1e-8 the forward sensitivities themselves are
    good to ~1e-3 only).  Two logs, the second noisier: information adds, scaled by 1 / s^2.  And
    the CRLB that fit.json reports (``fit_crlb``) equals the planned bound."""
    desc = _reversal()
    noisy = copy.deepcopy(desc)
    noisy["measurement"]["angle_noise_rad"] = 4e-6
    p = sj.paper_params()
    info = idf.information_matrix([desc, noisy], FREE, p, options=idf.FitOptions(rtol=1e-10, atol=1e-10))
    opts = idf.FitOptions(rtol=1e-11, atol=1e-11)
    pr = idf.Problem([idf.planned_data(desc)], FREE, p, None, opts, kind="levels")
    x0 = np.array([float(sj.get_param(p, n)) for n in FREE])
    u0 = np.concatenate([np.log(x0), [0.0]])  # unbounded positive parameters: u = ln x
    scale = pr.scales["angle"]

    def res(u):
        return np.asarray(pr.residuals_u(jnp.asarray(u))) * scale  # rad

    cols = []
    for i in range(u0.size):
        h = 1e-4
        e = np.zeros(u0.size)
        e[i] = h
        cols.append((res(u0 + e) - res(u0 - e)) / (2 * h))
    jac = np.stack(cols, axis=1)
    s2 = idf.measurement_sigma(desc) ** 2
    f = jac.T @ jac / s2
    f_fd = f[:3, :3] - np.outer(f[:3, 3], f[3, :3]) / f[3, 3]
    rel = np.linalg.norm(info.fisher_logs[0] - f_fd) / np.linalg.norm(f_fd)
    assert rel < 1e-4, (rel, info.fisher_logs[0], f_fd)
    # the second log: the same Jacobian, a larger noise
    ratio = s2 / idf.measurement_sigma(noisy) ** 2
    np.testing.assert_allclose(info.fisher_logs[1], ratio * info.fisher_logs[0], rtol=1e-10)
    np.testing.assert_allclose(info.fisher, info.fisher_logs.sum(axis=0))
    # the bound is the inverse: relative and absolute units agree with it
    f_tot = (1 + ratio) * f_fd
    cov = np.linalg.inv(f_tot)
    np.testing.assert_allclose(info.crlb_relative, np.sqrt(np.diag(cov)), rtol=2e-4)
    np.testing.assert_allclose(info.crlb, x0 * np.sqrt(np.diag(cov)), rtol=2e-4)
    np.testing.assert_allclose(info.fisher_absolute, f_tot / np.outer(x0, x0), rtol=2e-4)
    assert np.all(np.abs(info.correlation) <= 1 + 1e-12)
    table = idf.crlb(info)
    assert table["friction.F_S"]["crlb"] == pytest.approx(info.crlb[1])
    # the bound fit.json reports beside each stderr (fit_crlb: the fit's covariance with the
    # planned noise in place of the residual variance) is the planned one of the first log
    from identification.fitting._information import fit_crlb
    from identification.fitting._uncertainty import uncertainty

    bound = fit_crlb(pr, uncertainty(pr, u0))
    assert bound is not None
    one = x0 * np.sqrt(np.diag(np.linalg.inv(info.fisher_logs[0])))
    np.testing.assert_allclose([bound[n] for n in FREE], one, rtol=1e-4)


def test_information_rejects_bad_input():
    with pytest.raises(idf.FitSpecError, match="no experiments"):
        idf.information_matrix([], FREE)
    d = _reversal()
    d["measurement"]["mount_resonance_Hz"] = 66.0
    with pytest.raises(idf.FitSpecError, match="mount"):
        idf.information_matrix(d, FREE)
    with pytest.raises(KeyError):
        idf.information_matrix(_reversal(), ["friction.sigma9"])


def test_optimiser_finds_the_d_optimal_sampling_of_an_exponential_decay():
    """y(t) = A exp(-t / tau) sampled at two times t1, t2 in [a, b], noise s: with relative
    sensitivities dy/dlnA = y, dy/dln tau = y t / tau, det F = A^4 exp(-2 (t1 + t2) / tau)
    (t2 - t1)^2 / (tau^2 s^4), maximal at t1 = a, t2 = a + tau (for b >= a + tau): the locally
    D-optimal design of Box and Lucas (1959, Biometrika 46, 77-90, Section 3: one sample at the
    start of the range, one a time constant later).  The optimiser starts far from it."""
    import sgcmg_design as sd

    tau, amp, s = 0.8, 2.0, 0.01
    a, b = 0.1, 4.0

    def fn(v):
        t = v
        y = amp * jnp.exp(-t / tau)
        jac = jnp.stack([y, y * t / tau], axis=1)
        return jac.T @ jac / s**2, jnp.zeros(())

    space = sd.DesignSpace({"t1": (a, b), "t2": (a, b)}, {"t1": 2.0, "t2": 3.5})
    res = sd.optimise_design([sd.Block(fn, ["t1", "t2"])], space, criterion="D", iterations=400, learning_rate=0.1)
    t1, t2 = sorted([res.values["t1"], res.values["t2"]])
    assert t1 == pytest.approx(a, abs=0.01)
    assert t2 == pytest.approx(a + tau, abs=0.01)
    assert a < t1 and t2 < b  # inside the bounds (the transform's)
    assert res.criterion > res.start_criterion + 1.0
    # the closed-form criterion at the optimum
    det = amp**4 * math.exp(-2 * (t1 + t2) / tau) * (t2 - t1) ** 2 / (tau**2 * s**4)
    assert res.criterion == pytest.approx(math.log(det), rel=1e-9)


def test_design_space_and_criteria_reject_bad_input():
    import sgcmg_design as sd

    with pytest.raises(ValueError, match="strictly inside"):
        sd.DesignSpace({"t": (0.0, 1.0)}, {"t": 1.0})
    with pytest.raises(ValueError, match="no start"):
        sd.DesignSpace({"t": (0.0, 1.0)}, {})
    with pytest.raises(ValueError, match="criterion"):
        sd.criterion_value(jnp.eye(2), "Z")
    f = jnp.diag(jnp.array([4.0, 1.0]))
    assert float(sd.criterion_value(f, "D")) == pytest.approx(math.log(4.0))
    assert float(sd.criterion_value(f, "A")) == pytest.approx(-math.log(1.25))
    assert float(sd.criterion_value(f, "E")) == pytest.approx(0.0, abs=1e-12)
    # a signed variable (the phase) keeps within its bounds at any u
    sp = sd.DesignSpace({"ph": (-math.pi / 2, math.pi / 2)}, {"ph": 0.3})
    assert float(sp.values(jnp.asarray(sp.u0))["ph"]) == pytest.approx(0.3)
    for u in (-50.0, 50.0):
        assert -math.pi / 2 <= float(sp.values(jnp.asarray([u]))["ph"]) <= math.pi / 2


def _request(tmp_path, **kw):
    import json

    doc = {"total_duration_s": 0.2, "experiments": 2, "segments": 2, "iterations": 0}
    doc.update(kw)
    for k in [k for k, v in doc.items() if v is None]:
        del doc[k]
    p = tmp_path / "request.json"
    p.write_text(json.dumps(doc))
    return str(p)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (dict(total_duration_s=None), "total_duration_s: missing"),
        (dict(criterion="Q"), "criterion"),
        (dict(segments=3), "does not split into 3 segments"),
        (dict(limits={"phase_rad": [-3.0, 3.0]}), r"limits.phase_rad.*leaves the range"),
        (dict(limits={"voltage_V": [400, 100]}), r"limits.voltage_V.*lo <= hi"),
        (dict(limits={"gimbal_rate_rad_s": -1}), "gimbal_rate_rad_s"),
        (dict(limits={"volts": [1, 2]}), "unknown limit"),
        (dict(iterations=1.5), "whole number"),
        (dict(baseline="nowhere"), "does not exist"),
        (dict(duration=1.0), "unknown key"),
    ],
)
def test_design_request_errors_name_the_key_and_the_fix(tmp_path, change, match):
    from sgcmg_cli._common import UsageError
    from sgcmg_cli.design_experiment import parse_request

    with pytest.raises(UsageError, match=match) as exc:
        parse_request(_request(tmp_path, **change))
    assert "Fix:" in str(exc.value)


def test_design_experiment_cli_reports_a_bad_request_without_a_traceback(tmp_path, capsys):
    from sgcmg_cli.main import main

    rc = main(["design-experiment", _request(tmp_path, criterion="Q"), "--out", str(tmp_path / "out")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "criterion" in err and "Traceback" not in err
    # a bad measurement block is caught before any simulation
    rc = main(["design-experiment", _request(tmp_path, measurement={"angle_noise": 1}), "--out", str(tmp_path / "out")])
    assert rc == 2
    assert "angle_noise" in capsys.readouterr().err
    # the USM's speed model holds only away from the stator resonance (40 kHz +- zeta)
    rc = main(
        ["design-experiment", _request(tmp_path, limits={"frequency_Hz": [39000, 45000]}), "--out", str(tmp_path)]
    )
    assert rc == 2
    assert "resonance band" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (dict(kind="zigzag"), "kind.*not a schedule kind"),
        (dict(kind="switching", segments=None, learning_rate=0.1), 'learning_rate: belongs to kind "segments"'),
        (dict(kind="switching"), 'segments: belongs to kind "segments"'),
        (dict(switches=3), 'switches: belongs to kind "switching"'),
        (dict(kind="switching", segments=None, switches=1.5), "switches.*whole number"),
        (dict(kind="switching", segments=None, switch_window=0.6), r"switch_window.*outside \[0.01, 0.49\]"),
        (dict(kind="switching", segments=None, start={"flywheel_speed_rpm": [3000]}), "start.frequency_Hz: missing"),
        (
            dict(
                kind="switching",
                segments=None,
                start={"flywheel_speed_rpm": [3000], "frequency_Hz": [41000], "voltage_V": [400], "phase_rad": 1},
            ),
            "start.flywheel_speed_rpm: 1 values for 2 experiments",
        ),
        (dict(kind="switching", segments=None, start={"speed": 1}), "start.speed: unknown key"),
        (dict(total_duration_s=0.2005), "not a whole number of samples"),
        (dict(spin_angles_rad=[0.0]), 'spin_angles_rad: belongs to kind "switching"'),
        (dict(kind="switching", segments=None, spin_angles_rad=[]), "spin_angles_rad.*1 to 64 finite angles"),
        (dict(kind="switching", segments=None, spin_angles_rad=[0, "pi"]), "spin_angles_rad.*finite angles"),
    ],
)
def test_switching_request_errors_name_the_key_and_the_fix(tmp_path, change, match):
    from sgcmg_cli._common import UsageError
    from sgcmg_cli.design_experiment import parse_request

    with pytest.raises(UsageError, match=match) as exc:
        parse_request(_request(tmp_path, **change))
    assert "Fix:" in str(exc.value)


def test_a_switching_request_reads_with_its_defaults_and_the_example_is_valid(tmp_path):
    from sgcmg_cli.design_experiment import parse_request, switching_start

    req = parse_request(_request(tmp_path, kind="switching", segments=None, limits={"voltage_V": [50, 400]}))
    assert (req.kind, req.switches, req.switch_width_s, req.switch_window) == ("switching", 2, 0.002, 0.4)
    assert req.spin_angles_rad == (0.0,)
    two = parse_request(_request(tmp_path, kind="switching", segments=None, spin_angles_rad=[0, 3.0]))
    assert two.spin_angles_rad == (0.0, 3.0)
    st = switching_start(req)
    assert st["flywheel_speed_rpm"] == [3000.0, 6000.0] and st["voltage_V"] == [400.0, 400.0]
    assert st["phase_rad"] == pytest.approx(0.95 * math.pi / 2)
    ex = parse_request("data/design_request_switching.json")
    assert ex.kind == "switching" and ex.duration_s == 1.75 and ex.switches == 6


def test_design_experiment_cli_runs_a_switching_request_and_writes_its_outputs_atomically(tmp_path):
    """One 0.3 s log, one switch, two parameters, one L-BFGS-B iteration: every output is there,
    complete and no temporary file is left; the designed description is valid input for the
    synthesizer's parser, with the switch time inside its window."""
    import json

    from sgcmg_cli.main import main

    req = _request(
        tmp_path,
        kind="switching",
        total_duration_s=0.3,
        experiments=1,
        segments=None,
        switches=1,
        iterations=1,
        free=["friction.F_S", "friction.omega_s"],
        limits={"frequency_Hz": [41000, 46000], "voltage_V": [50, 400], "gimbal_rate_rad_s": 4.0},
        measurement={"speed_ripple_fraction": 0.0},
    )
    out = tmp_path / "out"
    assert main(["design-experiment", req, "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["design.json", "experiments", "information.png", "schedule.png"]
    assert [p.name for p in (out / "experiments").iterdir()] == ["designed_1.json"]
    doc = json.loads((out / "design.json").read_text())
    assert doc["kind"] == "switching" and doc["optimiser"]["method"] == "scipy L-BFGS-B"
    assert doc["optimiser"]["iterations"] == 1 and len(doc["history"]) == 1
    assert doc["free"] == ["friction.F_S", "friction.omega_s"]
    assert doc["switching"]["spin_angles_rad"] == [0.0]
    t1 = doc["design_variables"]["e0.t1"]
    assert 0.15 - 0.4 * 0.15 <= t1 <= 0.15 + 0.4 * 0.15
    speed = doc["designed"]["with_speed_resolution"]  # the SDs with the logged speed's 0.1 rpm
    assert speed["resolution_rpm"] == 0.1
    assert all(speed["sd_over_crlb"][n] >= 1.0 for n in doc["free"])
    d = idf.load_experiment(out / "experiments" / "designed_1.json")
    assert isinstance(d["drive"]["voltage_V"], float) and len(d["drive"]["phase_rad"]["steps"]) > 2
    for png in ("information.png", "schedule.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_example_request_is_valid():
    from sgcmg_cli.design_experiment import parse_request

    req = parse_request("data/design_request.json")
    assert req.total_duration_s == 7.0 and req.duration_s == 1.75
    assert len(req.baseline) == 8  # data/experiments (the mount log is skipped at run time)


@pytest.mark.slow
def test_small_monte_carlo_fitted_errors_agree_with_the_bound(tmp_path):
    """Six seeds of synthesize-then-fit on a 0.2 s reversal (the loader's minimum: 200 samples;
    noise and quantisation of the default measurement, no ripple), F_S and omega_s free from the
    paper's values (truth: 15.0 N,
    2.2 rad/s): the RMS relative error agrees with the CRLB at the truth within the Monte Carlo's
    sampling error (the relative SD of an RMS over n = 6 draws is ~1/sqrt(2 n) = 0.29: a 3-sigma
    band), and every fit's own standard error is within 20 % of the bound."""
    _monte_carlo(tmp_path, ["friction.F_S", "friction.omega_s"], 6)


def test_tiny_monte_carlo_fitted_errors_agree_with_the_bound(tmp_path):
    """The CI-sized Monte Carlo (the 20-seed study is benchmarks/experiment_design_mc.py): four
    seeds, F_S alone free, same checks (3-sigma band of an RMS over 4 draws: +-1.06, so this catches
    a bound off by more than ~2x; each fit's own standard error within 20 % of the bound)."""
    _monte_carlo(tmp_path, ["friction.F_S"], 4)


def _monte_carlo(tmp_path, free, n):
    truth = sj.set_params(sj.paper_params(), {"friction.F_S": 15.0, "friction.omega_s": 2.2})
    desc = _reversal(duration=0.2, t_rev=0.1)
    info = idf.information_matrix(desc, free, truth)
    # the free parameters start at the paper's values, the fixed ones are the truth's
    paper = sj.paper_params()
    base = sj.set_params(truth, {k: float(sj.get_param(paper, k)) for k in free})
    errs, ses = [], []
    for seed in range(n):
        stem = tmp_path / f"mc{seed}"
        idf.synthesize(truth, desc, stem, seed=seed)
        res = idf.fit([idf.load_log(f"{stem}.csv")], free, base=base)
        errs.append(res.values / info.values - 1.0)
        ses.append(res.stderr / info.values)
    rms = np.sqrt(np.mean(np.square(errs), axis=0))
    band = 3 / math.sqrt(2 * n)
    assert np.all(np.abs(rms / info.crlb_relative - 1) < band), (rms, info.crlb_relative)
    np.testing.assert_allclose(np.asarray(ses), np.broadcast_to(info.crlb_relative, (n, len(free))), rtol=0.2)


# ------------------------------------------------------------------------------------------------
# Switch times as design variables: smooth steps, L-BFGS-B, the switching schedule
# ------------------------------------------------------------------------------------------------


def test_smooth_steps_follow_the_stated_tanh_and_pad_without_change():
    """Signal.smooth_steps against the closed form written with NumPy: value, 10-90 % rise time
    2 atanh(0.8) w, and padding (stacking) leaves every value unchanged."""
    w = 0.002
    ts, vals = np.array([0.0, 0.1, 0.3]), np.array([1.0, -1.0, 0.5])
    sig = sj.Signal.smooth_steps(ts, vals, w)
    t = np.linspace(-0.05, 0.45, 1001)
    ref = 1.0 + (-2.0) * 0.5 * (1 + np.tanh((t - 0.1) / w)) + 1.5 * 0.5 * (1 + np.tanh((t - 0.3) / w))
    got = np.array([float(sig(x)) for x in t])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13)
    one = sj.Signal.smooth_steps([0.0, 0.0 + 1.0], [0.0, 1.0], w)
    t10, t90 = 1.0 + w * np.arctanh(-0.8), 1.0 + w * np.arctanh(0.8)
    assert float(one(t10)) == pytest.approx(0.1, abs=1e-12) and float(one(t90)) == pytest.approx(0.9, abs=1e-12)
    assert t90 - t10 == pytest.approx(2.197 * w, rel=1e-3)
    padded = sig.padded(6)
    assert padded.width == w and padded.interpolation == "smooth"
    np.testing.assert_array_equal(np.array([float(padded(x)) for x in t]), got)
    assert sig.jump_times is None  # nothing for the solver to stop at
    with pytest.raises(ValueError, match="width"):
        sj.Signal.smooth_steps(ts, vals, 0.0)


def test_gradient_of_the_simulated_angle_wrt_a_switch_time_matches_a_central_difference():
    """The point of a smooth switch: d theta(T) / d t_switch by automatic differentiation (reverse
    mode through the solve) against a central finite difference of two solves at a tight
    tolerance.  The step is 10 us, a two-hundredth of the width: the angle is curved in the switch
    time on a scale far below the width (the contact sticks and slips within the transition), and
    steps of 0.1, 0.3 and 1 ms miss the derivative by 1.1 %, 1.9 % and 21 %."""
    import jax

    p = sj.SGCMGParams()
    ts = jnp.linspace(0.0, 0.12, 13)

    def final_angle(t_switch):
        phase = sj.Signal.smooth_steps(jnp.stack([jnp.asarray(0.0), t_switch]), jnp.array([1.5, -1.5]), 0.002)
        inputs = sj.Inputs(sj.Signal.constant(4500.0), sj.Signal.constant(45e3), sj.Signal.constant(400.0), phase)
        tr = sj.simulate(p, inputs, ts, rtol=1e-11, atol=1e-11)
        return tr.theta[-1]

    t0 = 0.05
    g = float(jax.grad(final_angle)(jnp.asarray(t0)))
    h = 1e-5
    fd = (float(final_angle(jnp.asarray(t0 + h))) - float(final_angle(jnp.asarray(t0 - h)))) / (2 * h)
    # a later reversal leaves the gimbal driven forward longer: the final angle grows
    assert g > 0
    assert g == pytest.approx(fd, rel=5e-4)


def test_lbfgs_finds_the_d_optimal_sampling_of_an_exponential_decay_and_says_it_converged():
    """The closed form of Box and Lucas (1959), as for ``optimise_design``: t1 = a, t2 = a + tau;
    L-BFGS-B from (2, 3.5) meets its gradient tolerance in a few tens of iterations."""
    import sgcmg_design as sd

    tau, amp, s = 0.8, 2.0, 0.01
    a, b = 0.1, 4.0

    def fn(v):
        y = amp * jnp.exp(-v / tau)
        jac = jnp.stack([y, y * v / tau], axis=1)
        return jac.T @ jac / s**2, jnp.zeros(())

    res = sd.optimise_lbfgs(
        [sd.Block(fn, ["t1", "t2"])],
        {"t1": (a, b), "t2": (a, b)},
        {"t1": 2.0, "t2": 3.5},
        gtol=1e-8,
        ftol=0.0,
        max_iterations=200,
    )
    assert res.converged, res.message
    t1, t2 = sorted([res.values["t1"], res.values["t2"]])
    assert t1 == pytest.approx(a, abs=1e-6)  # on its bound
    assert t2 == pytest.approx(a + tau, abs=1e-5)
    det = amp**4 * math.exp(-2 * (t1 + t2) / tau) * (t2 - t1) ** 2 / (tau**2 * s**4)
    assert res.criterion == pytest.approx(math.log(det), rel=1e-9)
    assert res.objective > res.start_objective and res.projected_gradient < 1e-6
    with pytest.raises(ValueError, match="no start"):
        sd.optimise_lbfgs([sd.Block(fn, ["t1", "t2"])], {"t1": (a, b), "t2": (a, b)}, {"t1": 2.0})


def test_lbfgs_objective_is_the_closed_form_with_its_central_difference_gradient():
    """``lbfgs_objective``, the optimiser's objective as it sees it, on the exponential decay above:
    log det F in closed form at a scaled point, its gradient against central differences of the
    closed form (in scaled units: d/dx = (hi - lo) d/dv), a held variable kept at its start."""
    import sgcmg_design as sd

    tau, amp, s, a, b = 0.8, 2.0, 0.01, 0.1, 4.0

    def fn(v):
        y = amp * jnp.exp(-v / tau)
        jac = jnp.stack([y, y * v / tau], axis=1)
        return jac.T @ jac / s**2, jnp.zeros(())

    def logdet(t1, t2):
        return math.log(amp**4 * math.exp(-2 * (t1 + t2) / tau) * (t2 - t1) ** 2 / (tau**2 * s**4))

    f = sd.lbfgs_objective([sd.Block(fn, ["t1", "t2"])], {"t1": (a, b), "t2": (1.5, 1.5)}, {"t1": 2.0, "t2": 1.5})
    assert f.names == ["t1"]
    x = f.scaled({"t1": 2.0})
    obj, grad, crit, pen, _ = f(x)
    assert obj == pytest.approx(logdet(2.0, 1.5), rel=1e-12) and crit == obj and pen == 0.0
    h = 1e-6
    fd = (logdet(2.0 + h, 1.5) - logdet(2.0 - h, 1.5)) / (2 * h) * (b - a)
    assert grad[0] == pytest.approx(fd, rel=1e-7)
    assert f.values(x) == pytest.approx({"t1": 2.0, "t2": 1.5})
    with pytest.raises(ValueError, match="criterion"):
        sd.lbfgs_objective([sd.Block(fn, ["t1", "t2"])], {"t1": (a, b)}, {"t1": 2.0}, criterion="Q")


def test_switching_schedule_bounds_and_its_staircase_description():
    """Switch windows are disjoint (the times stay ordered); the description is a valid experiment
    whose phase equals the smooth signal at each sample's midpoint and the levels away from the
    switches."""
    import sgcmg_design as sd

    lim = sd.ScheduleLimits(frequency_Hz=(41000.0, 46000.0), gimbal_rate_rad_s=4.0)
    sch = sd.SwitchingSchedule(2, 3, 1.0, lim, width_s=0.002)
    lo2, hi1 = sch.bounds["e0.t2"][0], sch.bounds["e0.t1"][1]
    assert hi1 < lo2
    st = sch.start([3000, 6000], [41000, 45000], [400, 300], 1.2)
    assert st["e1.phase0"] == pytest.approx(-1.2) and st["e0.t2"] == pytest.approx(0.5)
    d = sch.description(st, 0)
    assert d["experiment"] == "custom" and d["drive"]["frequency_Hz"] == 41000.0
    times = idf.experiment_times(d)
    inputs = idf.experiment_inputs(d)
    smooth = sch.phase_signal(st, 0)
    mids = times[:-1] + 0.0005
    got = np.array([float(inputs.drive_phase_rad(t)) for t in mids])
    ref = np.array([float(smooth(t)) for t in mids])
    near = np.array([min(abs(t - 0.25), abs(t - 0.5), abs(t - 0.75)) <= 2.5 * 0.002 for t in mids])
    np.testing.assert_allclose(got[near], ref[near], atol=1e-12)  # the staircase: the smooth value
    np.testing.assert_allclose(got, ref, atol=0.0068 * 2.4)  # beyond 2.5 w: within 0.67 % of the step
    assert got[0] == pytest.approx(1.2) and got[300] == pytest.approx(-1.2)
    # read back from a log, a column changing in <= 5 % of its intervals is steps, as the rig ran it
    changes = len(d["drive"]["phase_rad"]["steps"]) - 1
    assert changes <= 0.05 * (times.size - 2)
    with pytest.raises(ValueError, match="linear series"):
        sd.SwitchingSchedule(1, 12, 0.13, lim).description(
            sd.SwitchingSchedule(1, 12, 0.13, lim).start([3000], [41000], [400], 1.2), 0
        )


def test_switching_blocks_average_the_information_over_the_flywheels_starting_angle():
    """``spin_angles_rad``: a log's F_k is the mean of its information over the flywheel's angle
    at the start.  Reference: ``identification.information_matrix`` of the written description
    (the 1 ms staircase of the smooth drive, so a few % apart) with the description's angle set to
    each; the angle moves log det F by ~1 here, so the average is told from either angle alone."""
    import sgcmg_design as sd

    lim = sd.ScheduleLimits(frequency_Hz=(41000.0, 46000.0), gimbal_rate_rad_s=4.0)
    sch = sd.SwitchingSchedule(1, 1, 0.3, lim)
    st = sch.start([4500], [41000], [400], 1.5)
    free = ["friction.F_S", "friction.omega_s", "bearing.preload"]
    p = sj.paper_params()
    (blk,), _ = sch.blocks(free, p, spin_angles_rad=(0.0, math.pi))
    got = np.asarray(blk.fn(jnp.asarray([st[n] for n in blk.names]))[0])
    d = sch.description(st, 0)
    at = [
        idf.information_matrix(idf.parse_experiment({**d, "initial": {**d["initial"], "spin_angle_rad": a}}), free, p)
        for a in (0.0, math.pi)
    ]
    ref = 0.5 * (at[0].fisher + at[1].fisher)
    logdet = lambda f: float(np.linalg.slogdet(f)[1])  # noqa: E731
    assert np.linalg.norm(got - ref) < 0.03 * np.linalg.norm(ref)
    assert abs(logdet(got) - logdet(ref)) < 0.1
    assert min(abs(logdet(got) - logdet(a.fisher)) for a in at) > 0.4
    with pytest.raises(ValueError, match="spin_angles_rad"):
        sch.blocks(free, p, spin_angles_rad=())
