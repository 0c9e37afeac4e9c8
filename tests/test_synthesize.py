"""Synthetic logs: experiment descriptions, the synthesizer, the CLI and the bundled data/ set."""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import math
import pathlib
import re

import numpy as np
import pytest
from helpers import assert_close

import sgcmg_jax as sj
from identification import load_log
from identification.experiments._experiment import (
    ExperimentError,
    experiment_from_log,
    experiment_initial_state,
    experiment_inputs,
    experiment_times,
    initial_state_from_log,
    load_experiment,
    parse_experiment,
)
from identification.experiments._synthesize import mount_response, synthesize
from sgcmg_cli import synthesize as cli

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = REPO / "data"
HALF_PI = math.pi / 2

TRUTH = {
    "friction.sigma0": 1.6e5,
    "friction.sigma1": 25.0,
    "friction.F_S": 15.0,
    "friction.F_C": 9.2,
    "friction.omega_s": 2.2,
    "bearing.preload": 6.0,
}


def sha(path) -> str:
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def params():
    return sj.set_params(sj.paper_params(), TRUTH)


# A short constant-rate experiment with the default (noisy, rippled) measurement.
SHORT = {"experiment": "constant_rate", "duration_s": 0.2, "flywheel_speed_rpm": 4000, "measurement": {"seed": 3}}
# A clean reversal: no noise, no ripple, no mount; the step lies on the sample grid.
CLEAN_REVERSAL = {
    "experiment": "reversal",
    "duration_s": 0.2,
    "flywheel_speed_rpm": 4500,
    "drive": {"phase_rad": {"steps": [[0.0, HALF_PI], [0.1, -HALF_PI]]}},
    "initial": {"gimbal_rate_rad_s": 0.05},
    "measurement": {"angle_noise_rad": 0.0, "speed_ripple_fraction": 0.0, "seed": 11},
}


# --------------------------------------------------------------------------------------------------
# Determinism and quantization
# --------------------------------------------------------------------------------------------------


def test_same_call_writes_same_bytes(tmp_path, params):
    a = synthesize(params, SHORT, tmp_path / "a")
    b = synthesize(params, SHORT, tmp_path / "b")
    assert sha(tmp_path / "a.csv") == sha(tmp_path / "b.csv") == a.sha256 == b.sha256
    assert sha(tmp_path / "a.json") == sha(tmp_path / "b.json")
    c = synthesize(params, SHORT, tmp_path / "c", seed=4)
    assert c.sha256 != a.sha256, "another seed must give other noise"
    assert a.metadata["synthetic"] is True
    assert a.metadata["x_seed"] == 3 and c.metadata["x_seed"] == 4
    assert c.metadata["x_experiment"]["measurement"]["seed"] == 4
    assert a.metadata["true_params"] == sj.params_to_dict(params)
    assert a.columns == ("time_s", "gimbal_angle_counts", "flywheel_speed_rpm")  # ripple -> a column
    assert set(a.metadata["constant_inputs"]) == {"drive_frequency_Hz", "drive_voltage_V", "drive_phase_rad"}
    # The hall reading: 0.1 rpm resolution, ripple about 0.1 % around 4000 rpm.
    assert_close(np.round(a.flywheel_speed_rpm * 10), a.flywheel_speed_rpm * 10, rtol=0, atol=1e-6, what="0.1 rpm")
    assert 1.0 < np.ptp(a.flywheel_speed_rpm) < 20.0


def test_quantization_step_is_two_pi_over_counts(tmp_path, params):
    desc = copy.deepcopy(SHORT)
    desc["measurement"]["encoder_counts_per_rev"] = 4096
    log = load_log(synthesize(params, desc, tmp_path / "q").path)
    step = 2 * math.pi / 4096
    assert log.encoder_counts_per_rev == 4096
    assert log.encoder_resolution_rad == step
    assert log.theta_counts.dtype.kind == "i"
    assert np.array_equal(log.theta, log.theta_counts * step)
    steps = np.diff(log.theta) / step
    assert_close(steps, np.round(steps), rtol=0, atol=1e-9, what="angle steps in counts")
    # The smallest nonzero change of the reading is one count.
    moves = np.abs(np.diff(log.theta))
    assert_close(moves[moves > 0].min(), step, rtol=1e-9, what="smallest angle step")


# --------------------------------------------------------------------------------------------------
# Exactness: clean synthesis = simulate; log -> inputs = the simulated inputs
# --------------------------------------------------------------------------------------------------


def test_clean_synthesis_reproduces_simulate_and_log_inputs_are_exact(tmp_path, params):
    synthesize(params, CLEAN_REVERSAL, tmp_path / "rev")
    inputs = experiment_inputs(CLEAN_REVERSAL)
    ts = experiment_times(CLEAN_REVERSAL)
    y_rest = np.asarray(experiment_initial_state(CLEAN_REVERSAL))
    # the synthesizer starts the flywheel on its steady rocking orbit
    y0 = sj.steady_initial_state(params, inputs, gimbal_rate=y_rest[5], xi=y_rest[6], spin_angle=y_rest[7])
    traj = sj.simulate(params, inputs, ts, y0=y0)
    theta = np.asarray(traj.theta)
    res = 2 * math.pi / 2**19
    loaded = load_log(tmp_path / "rev.csv")
    assert np.array_equal(loaded.t, ts)
    assert np.array_equal(loaded.theta_counts, np.rint(theta / res).astype(np.int64))
    assert_close(loaded.theta, theta, rtol=0, atol=res / 2 * (1 + 1e-9), what="clean reading vs simulate")
    assert loaded.columns == ("time_s", "gimbal_angle_counts", "drive_phase_rad")
    assert loaded.metadata["constant_inputs"] == {
        "flywheel_speed_rpm": 4500.0,
        "drive_frequency_Hz": 45000.0,
        "drive_voltage_V": 400.0,
    }

    rebuilt = experiment_from_log(loaded)
    assert rebuilt.drive_phase_rad.interpolation == "hold"
    assert np.array_equal(np.asarray(rebuilt.drive_phase_rad.ts), [0.0, 0.1])
    for name, sig in inputs.signals().items():
        other = rebuilt.signals()[name]
        assert sig.interpolation == other.interpolation, name
        assert np.array_equal(np.asarray(sig.ts), np.asarray(other.ts)), name
        assert np.array_equal(np.asarray(sig.values), np.asarray(other.values)), name
    y0_log = np.asarray(initial_state_from_log(loaded))
    assert np.array_equal(y0_log, y_rest)
    y0_again = sj.steady_initial_state(params, rebuilt, gimbal_rate=y0_log[5], xi=y0_log[6], spin_angle=y0_log[7])
    again = sj.simulate(params, rebuilt, loaded.t, y0=y0_again)
    assert np.array_equal(np.asarray(again.ys), np.asarray(traj.ys)), "rebuilt inputs must simulate identically"


def test_log_inputs_with_ripple_and_speed_loop(tmp_path, params):
    desc = {
        "experiment": "constant_rate",
        "duration_s": 0.2,
        "flywheel_speed_rpm": 5000,
        "drive": {"phase_rad": 0.0},
        "speed_loop": {"reference_rad_s": {"steps": [[0.0, 0.05], [0.1, 0.1]]}, "kp": 5.0, "ki": 200.0},
        "measurement": {"angle_noise_rad": 0.0, "seed": 5},
    }
    log = load_log(synthesize(params, desc, tmp_path / "loop").path)
    assert log.metadata["speed_loop"]["kp"] == 5.0 and log.metadata["speed_loop"]["actuator"] == "phase"
    assert "reference_rate_rad_s" in log.columns  # a varying reference is logged
    rebuilt = experiment_from_log(log)
    truth = experiment_inputs(desc)
    assert rebuilt.flywheel_speed_rpm.interpolation == "linear"
    assert np.array_equal(np.asarray(rebuilt.flywheel_speed_rpm.ts), log.t)
    # The rebuilt speed is the hall reading: within 0.05 rpm of the true rippled speed.
    assert_close(
        rebuilt.flywheel_speed_rpm.values,
        truth.flywheel_speed_rpm.values,
        rtol=0,
        atol=0.05 + 1e-9,
        what="hall speed vs true speed",
    )
    loop = rebuilt.speed_loop
    assert loop is not None and loop.actuator == "phase"
    assert float(loop.kp) == 5.0 and float(loop.ki) == 200.0
    assert np.array_equal(np.asarray(loop.reference_rad_s.ts), [0.0, 0.1])
    assert np.array_equal(np.asarray(loop.reference_rad_s.values), [0.05, 0.1])
    ts = experiment_times(desc)
    a = sj.simulate(params, truth, ts, y0=sj.steady_initial_state(params, truth))
    b = sj.simulate(params, rebuilt, ts, y0=sj.steady_initial_state(params, rebuilt))
    # Only the 0.05 rpm hall rounding differs: far below one encoder count.
    assert_close(b.theta, a.theta, rtol=0, atol=1e-7, what="theta, rebuilt vs true inputs")
    res = 2 * math.pi / 2**19
    assert_close(log.theta, a.theta, rtol=0, atol=res / 2 * (1 + 1e-9), what="noise-free reading")
    assert abs(float(a.omega[-1]) - 0.1) < 0.05  # the loop follows the reference


def test_experiment_from_log_constant_column_and_linear_column():
    from identification.experiments._experiment import _column_signal

    t = np.arange(100) * 1e-3
    s = _column_signal(t, np.full(100, 45e3))
    assert s.ts.shape == (1,) and float(s.values[0]) == 45e3
    ramp = np.linspace(0, 1, 100)
    s = _column_signal(t, ramp)
    assert s.interpolation == "linear" and np.array_equal(np.asarray(s.values), ramp)
    steps = np.where(t < 0.05, 200.0, 400.0)
    s = _column_signal(t, steps)
    assert s.interpolation == "hold" and np.array_equal(np.asarray(s.values), [200.0, 400.0])
    assert np.array_equal(np.asarray(s.ts), [0.0, t[50]])


# --------------------------------------------------------------------------------------------------
# Mount filter
# --------------------------------------------------------------------------------------------------


def test_mount_response_is_the_exact_second_order_response():
    from scipy.integrate import solve_ivp

    f, z = 66.0, 0.05
    w, wd = 2 * math.pi * f, 2 * math.pi * 70.0

    def th(t):
        return 0.3 * t + 1e-4 * t * np.sin(wd * t)

    def om(t):
        return 0.3 + 1e-4 * (np.sin(wd * t) + wd * t * np.cos(wd * t))

    def acc(t):
        return 1e-4 * (2 * wd * np.cos(wd * t) - wd**2 * t * np.sin(wd * t))

    t = np.linspace(0.0, 0.5, 5001)
    m = mount_response(t, th(t), om(t), f, z)
    ref = solve_ivp(
        lambda s, y: [y[1], -w * w * y[0] - 2 * z * w * y[1] + acc(s)],
        (0, 0.5),
        [0.0, 0.0],
        t_eval=t,
        rtol=1e-12,
        atol=1e-16,
        method="DOP853",
    ).y[0]
    assert_close(m, ref, rtol=0, atol=1e-8 * np.abs(ref).max(), what="mount response")


def test_bundled_mount_log_differs_from_its_twin_by_a_66hz_resonance():
    plain = load_log(DATA / "logs" / "constant_rate_4000.csv")
    mount = load_log(DATA / "robustness" / "constant_rate_4000_mount66.csv")
    assert plain.metadata["x_seed"] == mount.metadata["x_seed"]
    assert np.array_equal(plain.flywheel_speed_rpm, mount.flywheel_speed_rpm)  # same seed: same ripple
    d = mount.theta - plain.theta
    assert np.abs(d).max() > 5 * plain.encoder_resolution_rad
    spec = np.abs(np.fft.rfft((d - d.mean())[200:]))
    freqs = np.fft.rfftfreq(d[200:].size, plain.sample_period_s)
    assert 55.0 < freqs[np.argmax(spec[1:]) + 1] < 75.0


# --------------------------------------------------------------------------------------------------
# Bad experiment files
# --------------------------------------------------------------------------------------------------

GOOD = {"experiment": "constant_rate", "duration_s": 1.0, "flywheel_speed_rpm": 4000}


def _with(**changes):
    d = copy.deepcopy(GOOD)
    for k, v in changes.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return d


BAD = [
    (_with(duration_s=None), "duration_s", "is missing"),
    (_with(experiment="reversl"), "experiment", "did you mean 'reversal'"),
    (_with(flywheel_speed_rpm=418.9e3), "flywheel_speed_rpm", "0..30000"),
    (_with(drive={"phase_rad": 90}), "drive.phase_rad", "degrees"),
    (_with(drive={"frequency_Hz": 45}), "drive.frequency_Hz", "kHz"),
    (_with(drive={"voltge_V": 200}), "drive.voltge_V", "did you mean 'voltage_V'"),
    (
        _with(drive={"voltage_V": {"steps": [[0.0, 200], [0.0, 400]]}}),
        "drive.voltage_V.steps[1]",
        "strictly increasing",
    ),
    (_with(drive={"voltage_V": {"steps": [[0.1, 200]]}}), "drive.voltage_V.steps[0]", "t = 0"),
    (_with(drive={"voltage_V": {"steps": [[0.0, 200], [1.5, 400]]}}), "drive.voltage_V.steps[1]", "duration_s"),
    (_with(experiment="motor_off"), "drive.voltage_V", "voltage 0"),
    (_with(duration_s=1.0005), "duration_s", "whole number of sample periods"),
    (_with(sample_period_s=1.0), "sample_period_s", "ms"),
    (_with(measurement={"encoder_counts_per_rev": 2.0**19}), "measurement.encoder_counts_per_rev", "integer"),
    (_with(measurement={"seed": -1}), "measurement.seed", "integer >= 0"),
    (_with(measurement={"mount_resonance_Hz": 600}), "measurement.mount_resonance_Hz", "Nyquist"),
    (_with(measurement={"speed_ripple_fraction": 0.5}), "measurement.speed_ripple_fraction", "percent"),
    (_with(speed_loop={"kp": 1.0, "ki": 2.0}), "speed_loop.reference_rad_s", "is missing"),
    (_with(speed_loop={"reference_rad_s": 0.1, "kp": -1.0, "ki": 2.0}), "speed_loop.kp", ">= 0"),
    (
        _with(speed_loop={"reference_rad_s": 0.1, "kp": 1.0, "ki": 2.0, "actuator": "voltage"}),
        "speed_loop.actuator",
        "phase",
    ),
    (_with(seed=3), "seed", "measurement"),
    (_with(durations=1.0), "durations", "did you mean 'duration_s'"),
]


@pytest.mark.parametrize("doc,key,text", BAD, ids=[b[1] + "-" + str(i) for i, b in enumerate(BAD)])
def test_bad_experiment_raises_a_clear_error(tmp_path, doc, key, text):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ExperimentError) as info:
        load_experiment(path)
    err = info.value
    assert err.key == key
    msg = str(err)
    assert str(path) in msg and f"key {key!r}" in msg and "Fix:" in msg
    assert text in msg, msg


def test_experiment_file_syntax_errors(tmp_path):
    p = tmp_path / "syntax.json"
    p.write_text('{"experiment": "custom",\n "duration_s": 1.0,}')
    with pytest.raises(ExperimentError, match=r"not valid JSON \(line 2"):
        load_experiment(p)
    p.write_text('{"experiment": "custom", "experiment": "reversal"}')
    with pytest.raises(ExperimentError, match="given twice"):
        load_experiment(p)
    with pytest.raises(ExperimentError, match="not found"):
        load_experiment(tmp_path / "missing.json")
    p.write_text("[1, 2]")
    with pytest.raises(ExperimentError, match="JSON object"):
        load_experiment(p)


def test_parse_is_idempotent_and_fills_defaults(tmp_path):
    p = tmp_path / "my_run.json"
    p.write_text(json.dumps({**GOOD, "x_operator": "lab A"}))
    d = load_experiment(p)
    assert d["label"] == "my_run" and d["x_operator"] == "lab A"
    assert d["sample_period_s"] == 0.001
    assert d["drive"] == {"frequency_Hz": 45e3, "voltage_V": 400.0, "phase_rad": HALF_PI}
    assert d["measurement"]["encoder_counts_per_rev"] == 2**19 and d["speed_loop"] is None
    assert parse_experiment(d) == d
    assert json.loads(json.dumps(d)) == d


# --------------------------------------------------------------------------------------------------
# Overwrite protection and the CLI
# --------------------------------------------------------------------------------------------------


def test_refuses_to_overwrite(tmp_path, params):
    synthesize(params, SHORT, tmp_path / "x")
    before = sha(tmp_path / "x.csv")
    with pytest.raises(FileExistsError, match="overwrite"):
        synthesize(params, SHORT, tmp_path / "x", seed=8)
    assert sha(tmp_path / "x.csv") == before
    synthesize(params, SHORT, tmp_path / "x", seed=8, overwrite=True)
    assert sha(tmp_path / "x.csv") != before


def _cli(argv):
    parser = argparse.ArgumentParser(prog="sgcmg")
    sub = parser.add_subparsers(dest="command", required=True)
    cli.add_parser(sub)
    a = parser.parse_args(argv)
    return a.func(a)


def test_cli_seed_override_and_errors(tmp_path, capsys):
    exp = tmp_path / "short.json"
    exp.write_text(json.dumps(SHORT))
    out = tmp_path / "cli_short"
    assert _cli(["synthesize", "--experiment", str(exp), "--out", str(out), "--seed", "9"]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}.csv" in printed and f"wrote {out}.json" in printed
    log = load_log(str(out) + ".csv")
    assert log.metadata["x_seed"] == 9 and log.metadata["true_params"] == sj.params_to_dict(sj.paper_params())
    with pytest.raises(FileExistsError):
        _cli(["synthesize", "--experiment", str(exp), "--out", str(out)])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_with(duration_s=None)))
    assert _cli(["synthesize", "--experiment", str(bad), "--out", str(tmp_path / "never")]) == 2
    assert "duration_s" in capsys.readouterr().err
    assert not (tmp_path / "never.csv").exists()


# --------------------------------------------------------------------------------------------------
# The bundled data set
# --------------------------------------------------------------------------------------------------


def _make_data_lines():
    text = (DATA / "make_data.sh").read_text()
    return re.findall(r"^synth (.+?)\s*$", text, flags=re.M)


def test_bundled_logs_load_and_match_their_experiments():
    truth = json.loads((DATA / "params_true.json").read_text())
    truth.pop("units")
    lines = _make_data_lines()
    logs = sorted((DATA / "logs").glob("*.csv")) + sorted((DATA / "robustness").glob("*.csv"))
    assert len(logs) == len(lines) == len(list((DATA / "experiments").glob("*.json"))) == 8
    for csv in logs:
        log = load_log(csv)
        assert log.metadata["synthetic"] is True
        assert log.metadata["true_params"] == truth
        assert log.n_samples == 1001 and log.sample_period_s == 0.001
        desc = load_experiment(DATA / "experiments" / (csv.stem + ".json"))
        desc["measurement"]["seed"] = log.metadata["x_seed"]
        assert log.metadata["x_experiment"] == desc
        assert any(f"/{csv.stem} " in line + " " for line in lines), csv.stem
    for k, v in TRUTH.items():
        assert truth[k] == v and v != sj.params_to_dict(sj.paper_params())[k]


def test_bundled_motor_off_log_regenerates_bit_for_bit(tmp_path, capsys):
    (line,) = [ln for ln in _make_data_lines() if "motor_off_4000 " in ln + " "]
    args = line.replace("$P", str(DATA / "params_true.json")).replace("$E", str(DATA / "experiments"))
    args = args.replace("$L", str(tmp_path)).split()
    args.remove("--overwrite")
    assert _cli(["synthesize", *args]) == 0
    # "bit for bit" covers the data: the CSV exactly, and the sidecar exactly but for its provenance
    # (x_generator.versions names the software that wrote it, which differs with the interpreter
    # and the installed numpy/jax); where the versions match, the sidecar's bytes match too
    assert sha(tmp_path / "motor_off_4000.csv") == sha(DATA / "logs" / "motor_off_4000.csv")
    new, old = (json.loads((d / "motor_off_4000.json").read_text()) for d in (tmp_path, DATA / "logs"))
    new_versions, old_versions = new["x_generator"].pop("versions"), old["x_generator"].pop("versions")
    # The bundled logs were written under XLA's default loop runtime (make_data.sh sets
    # SGCMG_FUSED_LOOP=0); this process runs the fused loop, whose rounding differs, so the adaptive
    # solve takes a path of a few steps more or fewer: the same data, another step count.
    new_steps, old_steps = (g["x_generator"]["solver"].pop("num_steps") for g in (new, old))
    if sj.runtime_settings().fused_loop:
        assert abs(new_steps - old_steps) <= 0.005 * old_steps, (new_steps, old_steps)
    else:
        assert new_steps == old_steps
    assert new == old
    assert set(new_versions) == set(old_versions)
    if new_versions == old_versions and not sj.runtime_settings().fused_loop:
        assert sha(tmp_path / "motor_off_4000.json") == sha(DATA / "logs" / "motor_off_4000.json")
