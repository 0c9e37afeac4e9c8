"""The stand's mount as a measurement model (identification.experiments._mount, SGCMGFitModel(mount=True)):
derivatives against finite differences, the plug-in's names and errors, the CLI's --mount, and the
fit's prediction against the synthetic mount log's truth."""

from __future__ import annotations

import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_diagnostics import at_truth

import sgcmg_jax as sj
from identification import FitSpecError
from identification.experiments._mount import MountParams, mount_reading, mount_response, oversampled_times
from identification.fitting._diagnostics import diagnostic_lines, residual_diagnostics
from identification.models import SGCMGFitModel
from sgcmg_cli.main import main

REPO = pathlib.Path(__file__).resolve().parents[1]
T = np.linspace(0.0, 0.3, 3001)
WD = 2 * math.pi * 70.0
TH = 0.3 * T + 1e-4 * T * np.sin(WD * T)
OM = 0.3 + 1e-4 * (np.sin(WD * T) + WD * T * np.cos(WD * T))


def test_mount_response_derivatives_match_finite_differences():
    @jax.jit
    def f(p):
        return mount_response(T, TH, OM, p[0], p[1])[::50]

    p0 = jnp.array([66.0, 0.05])
    jf = np.asarray(jax.jacfwd(f)(p0))
    jr = np.asarray(jax.jacrev(f)(p0))
    fd = np.zeros_like(jf)
    for i, h in enumerate((1e-4, 1e-6)):
        e = np.zeros(2)
        e[i] = h
        fd[:, i] = (np.asarray(f(p0 + e)) - np.asarray(f(p0 - e))) / (2 * h)
    scale = np.abs(fd).max(axis=0)
    np.testing.assert_allclose(jf / scale, fd / scale, atol=1e-6)
    np.testing.assert_allclose(jr, jf, rtol=1e-10, atol=1e-12 * scale.max())


def test_oversampled_grid_holds_the_samples_and_the_reading_adds_the_gain():
    t = np.arange(5) * 1e-3
    tf = oversampled_times(t, 10)
    assert tf.size == 41 and np.allclose(tf[::10], t) and np.allclose(np.diff(tf), 1e-4)
    tfj = np.asarray(oversampled_times(jnp.asarray(t), 10))
    np.testing.assert_allclose(tfj, tf)
    mp = MountParams(66.0, 0.05, 0.1)
    thf, omf = 0.3 * tf + 1e-4 * np.sin(WD * tf), 0.3 + 1e-4 * WD * np.cos(WD * tf)
    r = np.asarray(mount_reading(tf, thf, omf, mp, 10))
    m = np.asarray(mount_response(tf, thf, omf, 66.0, 0.05))
    np.testing.assert_allclose(r, thf[::10] + 0.1 * m[::10], rtol=0, atol=1e-18)


def test_plugin_names_values_and_errors():
    model = SGCMGFitModel(mount=True, mount_start={"resonance_Hz": 62.0})
    assert model.default_free[-3:] == ("mount.resonance_Hz", "mount.damping_ratio", "mount.gain")
    base = sj.paper_params()
    assert model.resolve_name("mount_gain") == "mount.gain" and model.resolve_name("sigma0") == "friction.sigma0"
    assert model.get_param(base, "mount.resonance_Hz") == 62.0 and model.get_param(base, "mount.gain") == 0.1
    both = model.set_params(base, {"mount.gain": 0.2, "friction.sigma0": 1e5})
    d = model.params_to_dict(model.check_params(both))
    assert d["mount.gain"] == 0.2 and d["friction.sigma0"] == 1e5 and d["mount.resonance_Hz"] == 62.0
    assert model.unit("mount.resonance_Hz") == "Hz"
    with pytest.raises(FitSpecError, match="mount.gain"):
        model.check_params(model.set_params(base, {"mount.gain": -1.0}))
    with pytest.raises(FitSpecError, match="unknown"):
        SGCMGFitModel(mount=True, mount_start={"frequency": 60.0})
    with pytest.raises(KeyError):  # without the mount there is no mount parameter
        SGCMGFitModel().resolve_name("mount.gain")
    assert "--mount 66.2" in SGCMGFitModel().resonance_advice(66.2)


def test_a_mount_above_nyquist_is_refused_before_any_solve():
    from identification import fit, load_logs

    logs = load_logs([str(REPO / "data" / "robustness" / "constant_rate_4000_mount66.csv")])
    with pytest.raises(FitSpecError, match="Nyquist"):
        fit(logs, ["mount.gain"], model=SGCMGFitModel(mount=True, mount_start={"resonance_Hz": 700.0}))


def test_cli_mount_is_for_gimbal_logs_with_a_positive_frequency(capsys, tmp_path):
    log = str(REPO / "data" / "robustness" / "constant_rate_4000_mount66.csv")
    assert main(["fit", log, "--mount", "-5", "--out", str(tmp_path / "o")]) != 0
    assert "--mount -5.0" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_mount_log_warns_without_the_mount_model_and_not_with_it_and_its_clean_twin_never():
    """The robustness log (66 Hz mount) and its clean twin (same seed), their first 0.4 s, at the
    truth through the mount model: with the mount's gain ~0 (1e-300: the plain model's reading) the
    mount log's residual is the mount's motion and the diagnostics warn, pointing to --mount, while
    the twin's is the encoder noise; with the true gain the mount model is the synthesizer's
    measurement model and the mount log's residual is the noise again (one compiled residual)."""
    paths = [
        REPO / "data" / "logs" / "constant_rate_4000.csv",
        REPO / "data" / "robustness" / "constant_rate_4000_mount66.csv",
    ]
    pr, u_of = at_truth(paths, SGCMGFitModel(mount=True), n=400, free="mount.gain")  # start: 66 Hz, 0.05, 0.1
    diag = residual_diagnostics(pr, u_of(1e-300))
    clean, mount = diag["logs"]
    assert clean["findings"] == [] and clean["std_over_floor"] < 1.2
    assert {"excess", "coloured", "line"} <= set(mount["findings"]) and mount["std_over_floor"] > 10
    assert diag["verdict"] == "model mismatch"
    # the line sits at the flywheel's 66.7 Hz (4000 rpm) as well as near the mount's 66 Hz: the
    # report says so and points to the mount model
    (line,) = [f for f in diag["findings"] if f["kind"] in ("resonance", "flywheel_line")]
    assert 64.0 < line["frequency_Hz"] < 69.0 and "--mount" in line["fix"]
    assert any("--mount" in ln for ln in diagnostic_lines(diag))
    _, mount = residual_diagnostics(pr, u_of())["logs"]
    assert mount["std_over_floor"] < 1.1 and mount["findings"] == [], mount


@pytest.mark.slow
def test_fit_with_the_mount_model_recovers_friction_and_mount_from_away_from_the_truth():
    """Issue 17's verification (recorded in benchmarks/results/mount_fit_mount.json by
    benchmarks/mount_fit.py, the same fit): two 0.8 s logs through the 66 Hz mount, five friction
    parameters started at the paper's values (8-25 % off), the mount at 63 Hz, 0.1, 0.05."""
    from identification import FitOptions, fit, load_logs, result_document

    truth = sj.load_params(REPO / "data" / "params_true.json", sj.paper_params())
    base = sj.set_params(sj.paper_params(), {"bearing.preload": float(sj.get_param(truth, "bearing.preload"))})
    names = ["friction.sigma0", "friction.sigma1", "friction.F_S", "friction.F_C", "friction.omega_s"]
    logs = load_logs(
        [str(REPO / "benchmarks" / "mount_logs" / f"{n}.csv") for n in ("steps_4000_mount66", "reversal_5000_mount66")]
    )
    model = SGCMGFitModel(mount=True, mount_start={"resonance_Hz": 63.0, "damping_ratio": 0.1, "gain": 0.05})
    res = fit(
        logs,
        names + ["mount.resonance_Hz", "mount.damping_ratio", "mount.gain"],
        base=base,
        model=model,
        options=FitOptions(progress=False),
    )
    covered = 0
    for i, n in enumerate(res.names[:5]):
        t = float(sj.get_param(truth, n))
        assert abs(res.values[i] / t - 1) < 0.05, (n, res.values[i], t)
        covered += res.ci95[i, 0] <= t <= res.ci95[i, 1]
    assert covered >= 4
    assert abs(res.values[5] / 66.0 - 1) < 0.01
    assert result_document(res)["diagnostics"]["verdict"] == "model explains the data"
