"""The sampled-data loop (sgcmg_jax._sampled): velocity estimators in closed form, the sampled axis
against scipy solve_ivp per interval with NumPy controller code, finite-difference gradients, and
output error on a synthetic bench whose controller feeds back the two-sample velocity."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_close
from scipy.integrate import solve_ivp

import identification as idn
import sgcmg_jax as sj

P = dict(inertia=2.0, viscous=3.0, F_C=1.5, offset=0.3, eps_v=1e-3)
LOOP = dict(kp=30.0, kv=4.0, gain=5.0, saturation=1.5)
H = 1e-3


# -- velocity estimators ------------------------------------------------------------------------
def test_velocity_estimators_on_a_parabola_have_their_closed_forms_and_lags():
    # q = t^2: backward (q_k - q_{k-1}) / h = 2 t_k - h, two-sample (q_k - q_{k-2}) / 2h = 2 t_k - 2h:
    # the true velocity 2t delayed by their lag_samples (1/2 and 1)
    ts = np.arange(50) * H
    q = ts**2
    for est, lag in ((sj.BackwardDifference(), 0.5), (sj.TwoSampleDifference(), 1.0)):
        v = np.asarray(sj.estimate_velocity(est, q, H, v0=0.0))
        assert est.lag_samples == lag
        assert_close(v[3:], 2 * (ts[3:] - lag * H), rtol=1e-12, atol=1e-15, what=est.name)
    # filtered: on a ramp q = c t its output settles at c; on the parabola it lags 1/2 + a / (1 - a)
    a = math.exp(-2 * math.pi * 50.0 * H)
    f = sj.FilteredDerivative(cutoff_hz=50.0)
    ramp = np.asarray(sj.estimate_velocity(f, 0.3 * np.arange(400) * H, H, v0=0.3))
    assert_close(ramp, 0.3, rtol=1e-12, what="filtered derivative of a ramp started at its speed")
    t2 = np.arange(2000) * H
    v = np.asarray(sj.estimate_velocity(f, t2**2, H, v0=0.0))
    assert_close(v[-1], 2 * (t2[-1] - (0.5 + a / (1 - a)) * H), rtol=1e-9, what="filtered lag")


def test_estimator_registry_and_bad_settings_raise_clear_errors():
    assert set(sj.VELOCITY_ESTIMATORS) == {"true", "backward", "central2", "filtered"}
    assert isinstance(sj.velocity_estimator("central2"), sj.TwoSampleDifference)
    filt = sj.velocity_estimator("filtered", cutoff_hz=200.0)
    assert isinstance(filt, sj.FilteredDerivative) and float(filt.cutoff_hz) == 200.0
    with pytest.raises(ValueError, match="central2"):
        sj.velocity_estimator("central")
    with pytest.raises(ValueError, match="positive frequency"):
        sj.FilteredDerivative(cutoff_hz=-1.0)
    with pytest.raises(ValueError, match="delay_samples"):
        sj.SampledPDLoop(**LOOP, delay_samples=-1)
    with pytest.raises(ValueError, match="AbstractVelocityEstimator"):
        sj.SampledPDLoop(**LOOP, velocity="central2")  # a name, not an estimator
    with pytest.raises(ValueError, match="open-loop"):
        idn.AxisFitModel("coulomb", closed_loop=False, loop="sampled")
    with pytest.raises(ValueError, match="loop="):
        idn.AxisFitModel("coulomb", closed_loop=True, loop="discrete")
    inp = sj.AxisInputs.closed_loop(np.arange(10) * H, np.zeros(10), sj.SampledPDLoop(**LOOP))
    with pytest.raises(ValueError, match="substeps"):
        sj.simulate_axis(sj.AxisParams(**P), inp, np.arange(10) * H, model=sj.AxisModel("coulomb"), substeps=0)


# -- the sampled axis against an independent reference ------------------------------------------
def _numpy_sampled_axis(p, loop, ts, r, kind, delay=0, cutoff_hz=None):
    """Coulomb + viscous axis M v' = F - F_v v - F_C v / sqrt(v^2 + eps^2) - F_0 under a digital PD
    loop written here from the loop law (sharing no code with sgcmg_jax): at each sample the
    velocity estimate, the command clipped and held (after ``delay`` samples), and the plant over
    the interval by scipy DOP853."""
    M, fv, fc, f0, eps = (p[k] for k in ("inertia", "viscous", "F_C", "offset", "eps_v"))
    kp, kv, g, sat = (loop[k] for k in ("kp", "kv", "gain", "saturation"))
    h = ts[1] - ts[0]
    y = np.array([0.0, 0.0])
    q1 = q2 = 0.0  # q_{k-1}, q_{k-2}: at rest before the record
    vf = 0.0
    queue = None
    qs, vs, fs = [], [], []

    def rhs(t, x, F):
        v = x[1]
        return [v, (F - fv * v - fc * v / math.sqrt(v * v + eps * eps) - f0) / M]

    for k in range(ts.size):
        q, v = y
        if kind == "true":
            vh = v
        elif kind == "backward":
            vh = (q - q1) / h
        elif kind == "central2":
            vh = (q - q2) / (2 * h)
        else:
            assert cutoff_hz is not None
            a = math.exp(-2 * math.pi * cutoff_hz * h)
            vf = a * vf + (1 - a) * (q - q1) / h
            vh = vf
        q1, q2 = q, q1
        F = g * min(max(kv * (kp * (r[k] - q) - vh), -sat), sat)
        if queue is None:
            queue = [F] * delay  # the first command, already applied before the record
        queue.append(F)
        F = queue.pop(0)
        qs.append(q)
        vs.append(v)
        fs.append(F)
        sol = solve_ivp(rhs, (ts[k], ts[k] + h), y, method="DOP853", rtol=1e-12, atol=1e-14, args=(F,))
        y = sol.y[:, -1]
    return np.array(qs), np.array(vs), np.array(fs)


@pytest.mark.parametrize(
    "kind,delay,substeps",
    [("central2", 0, None), ("backward", 2, None), ("filtered", 0, None), ("true", 1, None), ("central2", 0, 4)],
)
def test_sampled_axis_matches_scipy_per_interval_with_numpy_controller(kind, delay, substeps):
    ts = np.arange(400) * H
    r = 0.01 * np.sin(2 * np.pi * 4.0 * ts) + 0.004 * np.sin(2 * np.pi * 11.0 * ts)  # reversals
    q_ref, v_ref, f_ref = _numpy_sampled_axis(P, LOOP, ts, r, kind, delay, cutoff_hz=80.0)
    est = sj.velocity_estimator(kind, **({"cutoff_hz": 80.0} if kind == "filtered" else {}))
    loop = sj.SampledPDLoop(**LOOP, velocity=est, delay_samples=delay)
    tr = sj.simulate_axis(
        sj.AxisParams(**P),
        sj.AxisInputs.closed_loop(ts, r, loop),
        ts,
        model=sj.AxisModel("coulomb"),
        substeps=substeps,
        rtol=1e-11,
        atol=1e-13,
    )
    assert bool(tr.ok)
    assert float(np.max(np.abs(f_ref))) == pytest.approx(LOOP["gain"] * LOOP["saturation"])  # it saturates
    # measured, as fractions of each signal's range: adaptive at rtol 1e-11 at most 1.8e-12 in q, v and
    # the force (2e-8 at the default rtol 1e-7); 4 fixed Tsit5 steps a sample at most 8.6e-8 (8 steps:
    # 5.5e-10).  A narrower sgn (EMPS's 1.3e-4 m/s) makes the reversals stiffer: fixed steps then need
    # more substeps, which is why the adaptive solve is the default
    tol = 1e-10 if substeps is None else 3e-7
    assert_close(tr.q / np.ptp(q_ref), q_ref / np.ptp(q_ref), atol=tol, what="q")
    assert_close(tr.v / np.ptp(v_ref), v_ref / np.ptp(v_ref), atol=tol, what="v")
    assert_close(tr.force / np.ptp(f_ref), f_ref / np.ptp(f_ref), atol=tol, what="held force")


def test_sampled_loop_with_the_true_velocity_tends_to_the_continuous_loop_as_h_shrinks():
    # ZOH of the loop law: the error falls as O(h) (first order in the sample period)
    errs = []
    T = 0.3
    for h in (2e-3, 1e-3, 5e-4):
        ts = np.arange(int(round(T / h)) + 1) * h
        r = 0.01 * np.sin(2 * np.pi * 4.0 * ts)
        p, m = sj.AxisParams(**P), sj.AxisModel("coulomb")
        cont = sj.simulate_axis(p, sj.AxisInputs.closed_loop(ts, r, sj.PDLoop(**LOOP)), ts, model=m, rtol=1e-11)
        loop = sj.SampledPDLoop(**LOOP, velocity=sj.SampledVelocity())
        samp = sj.simulate_axis(p, sj.AxisInputs.closed_loop(ts, r, loop), ts, model=m, rtol=1e-11)
        errs.append(float(np.max(np.abs(samp.q - cont.q))))
    assert 1.6 < errs[0] / errs[1] < 2.4 and 1.6 < errs[1] / errs[2] < 2.4, errs


# -- gradients ----------------------------------------------------------------------------------
def _loss(values, substeps, forward):
    ts = jnp.arange(300) * H
    r = 0.01 * jnp.sin(2 * jnp.pi * 4.0 * ts)
    loop = sj.SampledPDLoop(**LOOP, velocity=sj.TwoSampleDifference(), delay_samples=1)
    p = sj.set_params(sj.AxisParams(**{**P, "eps_v": 1e-2}), values)
    import diffrax

    tr = sj.simulate_axis(
        p,
        sj.AxisInputs.closed_loop(ts, r, loop),
        ts,
        model=sj.AxisModel("coulomb"),
        substeps=substeps,
        rtol=1e-12,
        atol=1e-14,
        adjoint=diffrax.ForwardMode() if forward else None,
    )
    return 1e4 * jnp.sum(tr.q**2) + 1e-2 * jnp.sum(tr.force**2)


@pytest.mark.parametrize("substeps,forward", [(4, False), (4, True), (None, True)])
def test_sampled_loop_gradients_match_central_finite_differences(substeps, forward):
    names = ["inertia", "viscous", "F_C", "offset"]
    x0 = {n: P[n] for n in names}
    f = lambda v: _loss(v, substeps, forward)  # noqa: E731
    g = jax.jacfwd(f)(x0) if forward else jax.grad(f)(x0)
    big = max(abs(float(g[n]) * P[n]) for n in names)
    for n in names:
        h = 1e-5 * abs(P[n])
        fd = (f({**x0, n: P[n] + h}) - f({**x0, n: P[n] - h})) / (2 * h)
        # fixed steps: the same smooth function for AD and differences; adaptive: the step choices
        # move between the perturbed solves (frozen norm), so differences carry their noise
        tol = 1e-6 if substeps else 1e-4
        assert_close(g[n] * P[n], fd * P[n], rtol=tol, atol=tol * big, what=f"d loss / d {n}")


# -- output error on a synthetic bench ----------------------------------------------------------
EMPS_LIKE = dict(inertia=95.1089, viscous=203.5034, F_C=20.3935, offset=-3.1648)
EMPS_LOOP = dict(kp=160.18, kv=243.45, gain=35.15, saturation=10.0)


def _bench_log(tmp_path, name):
    """A synthetic EMPS bench written in NumPy (RK4, 10 steps a sample; no sgcmg_jax code): its
    controller reads a 5e-8 m encoder at 1 kHz, feeds back (q_k - q_{k-2}) / 2h and holds its command."""
    M, fv, fc, f0 = (EMPS_LIKE[k] for k in ("inertia", "viscous", "F_C", "offset"))
    kp, kv, g, sat = (EMPS_LOOP[k] for k in ("kp", "kv", "gain", "saturation"))
    eps, res, n_sub = 1e-4, 5e-8, 10
    ts = np.round(np.arange(0.0, 4.0, H), 9)
    # EMPS's kind of reference: constant speeds (0.04-0.125 m/s) both ways, joined by 0.84 m/s^2 ramps
    target = np.array([0.042, 0.125, 0.083, -0.042, -0.125, -0.083, 0.125, -0.042])[(ts // 0.5).astype(int)]
    vr = np.zeros(ts.size)
    for k in range(1, ts.size):
        vr[k] = vr[k - 1] + np.clip(target[k] - vr[k - 1], -0.84 * H, 0.84 * H)
    r = np.concatenate([[0.0], np.cumsum(vr[:-1]) * H])
    q = v = 0.0
    q1 = q2 = 0.0
    qs, us = np.empty(ts.size), np.empty(ts.size)

    def acc(v_, F):
        return (F - fv * v_ - fc * v_ / math.sqrt(v_ * v_ + eps * eps) - f0) / M

    dt = H / n_sub
    for k in range(ts.size):
        qm = round(q / res) * res
        u = min(max(kv * (kp * (r[k] - qm) - (qm - q2) / (2 * H)), -sat), sat)
        qs[k], us[k] = qm, u
        q1, q2 = qm, q1
        F = g * u
        for _ in range(n_sub):
            a1 = acc(v, F)
            a2 = acc(v + 0.5 * dt * a1, F)
            a3 = acc(v + 0.5 * dt * a2, F)
            a4 = acc(v + dt * a3, F)
            q += dt / 6 * (v + 2 * (v + 0.5 * dt * a1) + 2 * (v + 0.5 * dt * a2) + (v + dt * a3))
            v += dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    return idn.write_axis_log(
        tmp_path / name,
        t=ts,
        axis="linear",
        position=qs,
        reference=r,
        command=us,
        loop=EMPS_LOOP,
        sample_period_s=H,
        sidecar={"encoder_resolution": res, "initial": {"velocity": 0.0}, "disturbance": "none"},
    )


def test_output_error_with_the_sampled_loop_recovers_the_mass_and_the_continuous_loop_does_not(tmp_path):
    log = _bench_log(tmp_path, "bench")
    got = {}
    for loop in ("sampled", "continuous"):
        model = idn.AxisFitModel("coulomb", closed_loop=True, loop=loop, velocity="central2")
        base = sj.AxisParams(**EMPS_LIKE, eps_v=1e-4)  # the bench's sgn width
        start = {n: EMPS_LIKE[n] * f for n, f in zip(EMPS_LIKE, (1.1, 0.9, 1.1, 0.9))}
        res = idn.fit(
            [log], list(EMPS_LIKE), base=base, start=start, model=model, options=idn.FitOptions(max_iterations=20)
        )
        got[loop] = dict(zip(res.names, map(float, res.values)))
    m_s, m_c = got["sampled"]["inertia"], got["continuous"]["inertia"]
    assert abs(m_s / EMPS_LIKE["inertia"] - 1) < 0.01, got
    # the continuous loop absorbs the 1 ms velocity lag as negative mass (measured -4.6 %; issue 14:
    # -4.7 kg of 95 on the bench); the sampled one recovers every parameter to 1e-5 here
    assert m_c / EMPS_LIKE["inertia"] - 1 < -0.03, got
    for n in ("viscous", "F_C", "offset"):
        assert abs(got["sampled"][n] / EMPS_LIKE[n] - 1) < 0.01, (n, got)


def test_cli_fits_a_closed_loop_log_with_the_sampled_loop_and_refuses_misuse(tmp_path, capsys):
    import json

    from sgcmg_cli.main import main

    log = _bench_log(tmp_path, "bench")
    out = tmp_path / "out"
    args = ["fit", str(log.path), "--fix", "eps_v=1e-4", "--max-iterations", "10", "--no-plots", "--out", str(out)]
    assert main([*args, "--loop", "sampled", "--velocity", "central2", "--delay-samples", "0"]) == 0
    doc = json.loads((out / "fit.json").read_text())
    assert abs(doc["parameters"]["inertia"]["value"] / EMPS_LIKE["inertia"] - 1) < 0.01
    # sampled-only options without --loop sampled, and --velocity-cutoff without the filtered derivative
    assert main([*args, "--velocity", "backward"]) == 2
    assert "add --loop sampled" in capsys.readouterr().err
    assert main([*args, "--loop", "sampled", "--velocity-cutoff", "50"]) == 2
    assert "--velocity filtered" in capsys.readouterr().err
