"""IDIM-LS, the EMPS benchmark's estimator (identification/_idim.py), against known truth, the
published values and the errors-in-variables closed form; and ``sgcmg fit --method idim``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import identification as idn
from identification import IdimSettings, idim_ls

TRUTH = dict(inertia=2.0, viscous=3.0, F_C=1.5, offset=0.3)
LOOP = dict(kp=30.0, kv=4.0, gain=5.0, saturation=50.0)
# Janot, Gautier and Brunot (2019), the benchmark's IDIM-LS on DATA_EMPS, as its MATLAB files print
# them (Simulation_EMPS.m: M1 = 95.1089, Fv1 = 203.5034, Fc1 = 20.3935, OF1 = -3.1648)
EMPS_PUBLISHED = {"inertia": 95.1089, "viscous": 203.5034, "F_C": 20.3935, "offset": -3.1648}


def _closed_loop_truth(T=3.0, h=1e-3, sub=10):
    """An independent simulation (plain RK4, ``sub`` steps a sample; not the library's solver) of
    M q'' = F - F_v q' - F_C tanh(q'/1e-4) - F_0 in the continuous PD loop F = gain kv (kp (r - q) - q'),
    r = 0.1 (1 - cos(2 pi t / 1.5)) + 0.03 (1 - cos(2 pi t / 0.5)) m: at rest at both ends, moving in
    both directions up to 0.8 m/s.  Returns t, q, F, r sampled every ``h``."""
    M, fv, fc, f0 = TRUTH.values()
    kp, kv, g = LOOP["kp"], LOOP["kv"], LOOP["gain"]
    ts = np.arange(round(T / h) + 1) * h

    def ref(t):
        return 0.1 * (1 - math.cos(2 * math.pi * t / 1.5)) + 0.03 * (1 - math.cos(2 * math.pi * t / 0.5))

    def field(t, q, v):
        F = g * kv * (kp * (ref(t) - q) - v)
        return F, (F - fv * v - fc * math.tanh(v / 1e-4) - f0) / M

    q = v = 0.0
    Q, Fs = np.empty(ts.size), np.empty(ts.size)
    dt = h / sub
    for k, t in enumerate(ts):
        Q[k], Fs[k] = q, field(t, q, v)[0]
        for j in range(sub):
            s = t + j * dt
            a1 = field(s, q, v)[1]
            a2 = field(s + dt / 2, q + dt / 2 * v, v + dt / 2 * a1)[1]
            a3 = field(s + dt / 2, q + dt / 2 * (v + dt / 2 * a1), v + dt / 2 * a2)[1]
            a4 = field(s + dt, q + dt * (v + dt / 2 * a2), v + dt * a3)[1]
            q += dt / 6 * (v + 2 * (v + dt / 2 * a1) + 2 * (v + dt / 2 * a2) + (v + dt * a3))
            v += dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    return ts, Q, Fs, np.array([ref(t) for t in ts])


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("idim")
    ts, q, F, r = _closed_loop_truth()

    def log(name, position, res=None):
        side = {"encoder_resolution": res} if res else {}
        return idn.write_axis_log(
            tmp / name,
            t=ts,
            axis="linear",
            position=position,
            reference=r,
            command=F / LOOP["gain"],
            loop=LOOP,
            sample_period_s=1e-3,
            sidecar=side,
        )

    res = 1e-5  # a coarse encoder: 10 um counts
    return log("exact", q), log("quantised", np.round(q / res) * res, res)


def test_idim_ls_recovers_a_quantised_closed_loop_axis(synthetic):
    _, quantised = synthetic
    r = idim_ls(quantised)  # the benchmark's settings: 100 Hz Butterworth, decimation 10
    truth = np.array(list(TRUTH.values()))
    assert r.names == list(TRUTH)
    assert abs(r.values[0] / truth[0] - 1) < 0.01, r.table()
    # every estimate within 3 of its own standard errors (the sign(v) regressor misreads the
    # moments of sticking at reversals, which the errors must cover)
    assert np.all(np.abs(r.values - truth) < 3 * r.stderr), r.table()
    assert np.all(r.stderr < 0.2 * np.abs(truth))


def test_a_filter_too_wide_biases_the_mass_by_the_errors_in_variables_closed_form(synthetic):
    """The inverse model regresses the force on q'' taken from the noisy position: with the whole
    band kept (cut-off 450 Hz, no decimation) the quantisation noise in q'' attenuates M by
    var(a) / (var(a) + var(n)), a the acceleration column of the exact log, n the noise the
    quantisation adds to it; the benchmark's band keeps the noise out."""
    exact, quantised = synthetic
    wide = IdimSettings(cutoff_hz=450.0, decimation=1)
    r_wide, r_exact = idim_ls(quantised, wide), idim_ls(exact, wide)
    a = r_exact.X[:, 0]
    n = r_wide.X[:, 0] - a
    predicted = TRUTH["inertia"] * np.var(a) / (np.var(a) + np.var(n))
    assert r_wide.values[0] < 0.95 * TRUTH["inertia"], "the noise bias must show"
    assert r_wide.values[0] < TRUTH["inertia"] - 5 * r_wide.stderr[0], "beyond its own standard error"
    assert abs(r_wide.values[0] / predicted - 1) < 0.01, (r_wide.values[0], predicted)
    assert abs(r_exact.values[0] / TRUTH["inertia"] - 1) < 0.002  # no noise, no bias
    assert abs(idim_ls(quantised).values[0] / TRUTH["inertia"] - 1) < 0.01


def test_idim_ls_on_data_emps_gives_the_published_values(real_data_dir, tmp_path):
    est = idn.emps_to_log(real_data_dir / "emps" / "DATA_EMPS.mat", tmp_path / "est")
    r = idim_ls(est)
    for n, v in zip(r.names, r.values):
        assert round(float(v), 4) == EMPS_PUBLISHED[n], f"{n}: {v:.6f} vs published {EMPS_PUBLISHED[n]}"
    # the relative error of the benchmark's IDIM-LS fit, 4.08 %, and its observation matrix's condition
    # number, "about 26-30" (Janot et al. 2019, as summarised in docs/real_data.md)
    assert round(100 * r.relative_error, 2) == 4.08
    assert 25 < r.condition < 30
    assert not r.warnings and abs(r.inertia_half_cutoff / r.values[0] - 1) < 0.01  # M 94.94 kg at 50 Hz
    # DATA_EMPS ends moving (0.042 m/s): dropping the filter's end transient moves M by 0.007 kg only
    assert abs(idim_ls(est, IdimSettings(end_border=None)).values[0] - r.values[0]) < 0.02


def test_cli_idim_writes_fit_json_for_an_axis_log(synthetic, tmp_path, capsys):
    from sgcmg_cli.main import main

    _, quantised = synthetic
    out = tmp_path / "out"
    assert main(["fit", str(quantised.path), "--method", "idim", "--out", str(out)]) == 0
    doc = json.loads((out / "fit.json").read_text())
    assert doc["format"] == "sgcmg-fit/1" and doc["method"] == "idim" and doc["model"] == "axis"
    assert set(doc["parameters"]) == set(TRUTH)
    m = doc["parameters"]["inertia"]
    assert m["ci95"][0] < TRUTH["inertia"] < m["ci95"][1] and m["unit"] == "kg"
    assert doc["idim"]["cutoff_hz"] == 100.0 and doc["idim"]["decimation"] == 10
    assert "IDIM-LS" in capsys.readouterr().out


def test_cli_idim_on_a_gimbal_log_is_a_clear_error(tmp_path, capsys):
    from conftest import REPO

    from sgcmg_cli.main import main

    out = tmp_path / "out"
    code = main(["fit", str(REPO / "data" / "logs" / "constant_rate_4000.csv"), "--method", "idim", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert "axis" in err and "gimbal" in err and "Fix:" in err and "--method lm" in err
    assert not out.exists(), "nothing is written for bad input"


def test_idim_ls_refuses_what_it_cannot_estimate(synthetic):
    _, quantised = synthetic
    with pytest.raises(idn.FitSpecError, match="not linear in its parameters"):
        idim_ls(quantised, friction="lugre")
    with pytest.raises(idn.FitSpecError, match="Nyquist"):
        idim_ls(quantised, IdimSettings(cutoff_hz=600.0))


def _spin_up_log(tmp_path, name, sign, res=2 * math.pi / 1e4):
    """An HSM150-like torque-step record in closed form: J w' = T - B w - F_C sgn(w) - F_0 from rest
    (w = w_inf (1 - exp(-t / tau)), tau = J / B), the torque stepped at 10 s, 20 s at 1 kHz; it ends
    spinning at w_inf.  The angle integrates the exponential exactly and is rounded to ``res``."""
    J, B, fc, f0 = SPIN["inertia"], SPIN["viscous"], SPIN["F_C"], SPIN["offset"]
    ts = np.arange(20001) * 1e-3
    torque = sign * np.where(ts < 10.0, 0.05, 0.06)
    tau = J / B
    q, w = np.empty(ts.size), np.empty(ts.size)
    w0 = q0 = 0.0
    for lo, hi in ((0.0, 10.0), (10.0, 20.0 + 1e-9)):
        m = (ts >= lo) & (ts < hi)
        s = ts[m] - lo
        w_inf = (sign * (0.05 if lo == 0.0 else 0.06) - sign * fc - f0) / B
        w[m] = w_inf + (w0 - w_inf) * np.exp(-s / tau)
        q[m] = q0 + w_inf * s + (w0 - w_inf) * tau * (1 - np.exp(-s / tau))
        s_end = hi - lo if lo == 0.0 else 0.0
        w0 = w_inf + (w0 - w_inf) * math.exp(-s_end / tau)
        q0 = q0 + w_inf * s_end + (w[m][0] - w_inf) * tau * (1 - math.exp(-s_end / tau))
    return idn.write_axis_log(
        tmp_path / name,
        t=ts,
        axis="rotary",
        position=np.round(q / res) * res,
        force=torque,
        sample_period_s=1e-3,
        sidecar={"encoder_resolution": res},
    )


SPIN = {"inertia": 1.5e-4, "viscous": 1.1e-4, "F_C": 0.026, "offset": 0.009}


def test_a_record_that_ends_moving_needs_the_filters_end_transient_dropped(tmp_path):
    logs = [_spin_up_log(tmp_path, "pos", 1.0), _spin_up_log(tmp_path, "neg", -1.0)]
    bench = idim_ls(logs)  # the benchmark's settings: nothing dropped at the end
    fixed = idim_ls(logs, IdimSettings(end_border=None))
    # measured: 4.38e-5 with the benchmark's settings (HSM150's IDIM-LS gave 4.39e-5), 1.488e-4 without
    # the end transient (the 1.5e-4 truth, 0.8 % low: the quantisation's errors-in-variables bias)
    assert abs(fixed.values[0] / SPIN["inertia"] - 1) < 0.02, fixed.table()
    assert bench.values[0] < 0.5 * SPIN["inertia"], bench.table()
    assert any("end transient" in w for w in bench.warnings), bench.warnings
    assert not fixed.warnings, fixed.warnings
