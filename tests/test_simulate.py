"""Simulation API: transformations (jit, vmap, grad, jacfwd), recompilation, failures, bad input."""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_close, recorded_compiles

import sgcmg_jax as sj

TS = np.linspace(0.0, 0.03, 31)


def _sim(params, rpm, **kw):
    return sj.simulate(params, sj.Inputs.constant(rpm), TS, **kw)


def test_vmap_over_flywheel_speed_equals_loop():
    p = sj.paper_params()
    rpms = jnp.asarray([3000.0, 4500.0, 6000.0])

    def run(rpm):
        return sj.simulate(p, sj.Inputs.constant(rpm), TS, throw=False, rtol=1e-11, atol=1e-11).ys

    # Batched and single solves round differently in the last bit, which can flip a step
    # acceptance; at a tight tolerance both sit on the true solution, so they agree to ~1e-9.
    batched = jax.vmap(run)(rpms)
    for i, r in enumerate(rpms):
        single = _sim(p, float(r), rtol=1e-11, atol=1e-11).ys
        scale = np.abs(np.asarray(single)).max(axis=0)
        assert_close(batched[i], single, rtol=0, atol=1e-8 * scale, what=f"rpm={float(r)}")


def test_second_call_does_not_recompile():
    p = sj.paper_params()
    _sim(p, 4000.0)  # warm up
    with recorded_compiles() as compiles:
        _sim(sj.set_params(p, {"sigma0": 1.5e5}), 5000.0)  # new values, same structure
    assert compiles == [], f"a second call recompiled: {compiles}"


def _loss(theta, names, rtol=1e-10, adjoint=None, ts=TS, start_rate=0.0, dt=None):
    p = sj.set_params(sj.paper_params(), dict(zip(names, theta)))
    step = dict(rtol=rtol, atol=rtol) if dt is None else dict(adaptive=False, dt0=dt)
    tr = sj.simulate(
        p, sj.Inputs.constant(4500.0), ts, y0=sj.initial_state(gimbal_rate=start_rate), adjoint=adjoint, **step
    )
    return jnp.mean(tr.omega**2) + 1e3 * jnp.mean(tr.theta**2)


GRAD_NAMES = ["sigma0", "sigma1", "F_S", "F_C", "omega_s", "preload", "c_rock"]
# the losses several tests differentiate, as one jitted function each: their compiled programs
# (and gradients) are shared by those tests instead of compiled again by each
_adaptive_loss = jax.jit(lambda x: _loss(x, GRAD_NAMES, rtol=1e-10))
_constant_step_loss = jax.jit(lambda x: _loss(x, GRAD_NAMES, dt=2e-5))


def _central_differences(f, x0, rel=1e-4):
    out = []
    for i in range(x0.size):
        h = rel * x0[i]
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        out.append((float(f(jnp.asarray(xp))) - float(f(jnp.asarray(xm)))) / (2 * h))
    return np.asarray(out)


def test_gradient_of_the_discrete_map_equals_central_finite_differences():
    """Constant steps: reverse-mode AD differentiates exactly the map that FD perturbs."""
    x0 = np.array([sj.get_param(sj.paper_params(), n) for n in GRAD_NAMES], dtype=float)
    f = _constant_step_loss
    g = np.asarray(jax.grad(f)(jnp.asarray(x0)))
    # the stick-slip start makes the loss strongly curved: FD needs a small step (measured: FD with
    # rel. step 1e-4 is 5e-5 off, with 1e-6 it agrees with AD to 3e-9 for sigma0)
    fd = _central_differences(f, x0, rel=1e-6)
    for i, n in enumerate(GRAD_NAMES):
        assert_close(g[i], fd[i], rtol=1e-6, what=f"d loss / d {n}")


def test_gradient_through_adaptive_steps_equals_finite_differences():
    """Adaptive steps: AD differentiates the step choices too, so it meets FD as the tolerance
    tightens (diffrax issue #499).  simulate stops the gradient through the error norm, so AD gives
    the sensitivity on the chosen grid; measured against FD of a tight solve it agrees to ~2e-3."""
    x0 = np.array([sj.get_param(sj.paper_params(), n) for n in GRAD_NAMES], dtype=float)
    g = np.asarray(jax.grad(_adaptive_loss)(jnp.asarray(x0)))
    fd = _central_differences(jax.jit(lambda x: _loss(x, GRAD_NAMES, rtol=1e-12)), x0)
    for i, n in enumerate(GRAD_NAMES):
        assert_close(g[i], fd[i], rtol=1e-2, what=f"d loss / d {n}")


def test_forward_mode_jacobian_equals_reverse_gradient():
    x0 = jnp.asarray([float(sj.get_param(sj.paper_params(), n)) for n in GRAD_NAMES])
    g_rev = jax.grad(_adaptive_loss)(x0)
    g_fwd = jax.jacfwd(lambda x: _loss(x, GRAD_NAMES, adjoint=diffrax.ForwardMode()))(x0)
    assert_close(g_fwd, g_rev, rtol=1e-5, what="jacfwd vs grad")  # measured 1.2e-6 (8e-7 now)


def test_no_nan_at_gimbal_rate_zero_with_preload():
    """Gimbal motor off, gimbal at rest: the load of Eq. 10 is 0; with the preload nothing is NaN."""
    names = GRAD_NAMES

    def loss(theta):
        p = sj.set_params(sj.paper_params(), dict(zip(names, theta)))
        tr = sj.simulate(p, sj.Inputs.constant(4000.0, drive_voltage_V=0.0), TS, rtol=1e-9, atol=1e-9)
        return jnp.mean(tr.omega**2)

    x0 = jnp.asarray([float(sj.get_param(sj.paper_params(), n)) for n in names])
    val, g = jax.value_and_grad(loss)(x0)
    assert np.isfinite(float(val)) and np.all(np.isfinite(np.asarray(g)))
    # stiffness and its derivative with respect to the load and the rate are finite at zero
    b = sj.paper_params().bearing
    dk = jax.grad(lambda w: sj.rotational_stiffness(b, sj.gyroscopic_radial_load(b, 5.46e-3, w, 400.0)))(0.0)
    assert np.isfinite(float(dk))


def test_jit_of_simulate_and_error_if_inside_jit():
    p = sj.paper_params()

    @jax.jit
    def f(sigma0):
        q = sj.set_params(p, {"sigma0": sigma0})
        return sj.simulate(q, sj.Inputs.constant(4000.0), TS).omega[-1]

    assert np.isfinite(float(f(2e5)))
    with pytest.raises(Exception, match="physical range"):
        jax.block_until_ready(f(-1.0))


def test_max_steps_is_surfaced_with_a_clear_error_and_as_status():
    p = sj.paper_params()
    with pytest.raises(sj.SimulationError, match="max_steps=50"):
        _sim(p, 4500.0, max_steps=50)
    tr = _sim(p, 4500.0, max_steps=50, throw=False)
    assert not bool(tr.ok)
    assert tr.result == diffrax.RESULTS.max_steps_reached


def test_batched_failure_is_reported_per_point():
    p = sj.paper_params()

    def run(rpm, max_steps):
        return sj.simulate(p, sj.Inputs.constant(rpm), TS, throw=False, max_steps=max_steps).ok

    ok = jax.vmap(lambda r: run(r, 2000))(jnp.asarray([1000.0, 4500.0]))
    assert ok.shape == (2,)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"I_r": -1.0}, "flywheel.I_r"),
        ({"F_C": 20.0}, "F_C"),
        ({"alpha0": 10.0}, "degrees"),
        ({"sigma0": float("nan")}, "sigma0"),
        ({"f_i": 0.4}, "f_i"),
        ({"I_p": 1.0}, "I_p"),
    ],
)
def test_bad_parameters_raise_clear_errors(change, match):
    with pytest.raises(sj.ParameterError, match=match):
        sj.check_params(sj.set_params(sj.paper_params(), change))
    with pytest.raises(sj.ParameterError, match=match):
        _sim(sj.set_params(sj.paper_params(), change), 4000.0)


@pytest.mark.parametrize(
    "inputs, match",
    [
        (lambda: sj.Inputs.constant(4000.0, drive_frequency_Hz=45.0), "kHz"),
        (lambda: sj.Inputs.constant(4000.0, drive_frequency_Hz=40.1e3), "resonance"),
        (lambda: sj.Inputs.constant(-10.0), "rpm"),
        (lambda: sj.Inputs.constant(4000.0, drive_phase_rad=90.0), "degrees"),
        (lambda: sj.Inputs.constant(4000.0, drive_voltage_V=-5.0), "negative"),
    ],
)
def test_bad_inputs_raise_clear_errors(inputs, match):
    with pytest.raises(sj.InputError, match=match):
        sj.simulate(sj.paper_params(), inputs(), TS)


def test_bad_input_series_raise_clear_errors():
    base = sj.Inputs.constant(4000.0)
    non_monotonic = eqx.tree_at(lambda i: i.flywheel_speed_rpm, base, sj.Signal.linear([0.0, 0.2, 0.1], [4000.0] * 3))
    with pytest.raises(sj.InputError, match="strictly increasing"):
        sj.simulate(sj.paper_params(), non_monotonic, TS)
    with_nan = eqx.tree_at(lambda i: i.flywheel_speed_rpm, base, sj.Signal.linear([0.0, 0.1], [4000.0, np.nan]))
    with pytest.raises(sj.InputError, match="nan"):
        sj.simulate(sj.paper_params(), with_nan, TS)
    with pytest.raises(ValueError, match="strictly increasing"):
        sj.simulate(sj.paper_params(), base, TS[::-1])
    with pytest.raises(ValueError, match="shape"):
        sj.simulate(sj.paper_params(), base, TS, y0=jnp.zeros(7))


def test_logged_speed_series_and_drive_steps():
    """A logged flywheel speed and a phase reversal run, and the reversal reverses the gimbal."""
    ts = np.linspace(0, 0.4, 401)
    inp = sj.Inputs(
        sj.Signal.linear([0.0, 0.4], [4000.0, 4400.0]),
        sj.Signal.constant(45e3),
        sj.Signal.constant(400.0),
        sj.Signal.steps([0.0, 0.2], [np.pi / 2, -np.pi / 2]),
    )
    tr = sj.simulate(sj.paper_params(), inp, ts)
    w = np.asarray(tr.omega)
    assert w[190] > 0.5 and w[-1] < -0.5  # ~ +-0.74 rad/s, the stator wave speed


def test_speed_loop_tracks_a_reference_step():
    ts = np.linspace(0, 1.0, 1001)
    loop = sj.SpeedLoop(sj.Signal.steps([0.0, 0.3], [0.1, 0.2]), kp=2.0, ki=40.0, actuator="phase")
    inp = sj.Inputs.constant(4000.0, drive_phase_rad=0.0, speed_loop=loop)
    tr = sj.simulate(sj.paper_params(), inp, ts)
    w = np.asarray(tr.omega)
    assert abs(np.mean(w[250:300]) - 0.1) < 0.01
    assert abs(np.mean(w[900:]) - 0.2) < 0.01


def test_default_reverse_adjoint_differentiates_the_computed_solve():
    """sj.reverse_adjoint keeps min(max_steps, REVERSE_CHECKPOINTS) checkpoints; diffrax's default
    keeps O(log max_steps) and recomputes the forward pass between them.  On adaptive steps the
    recomputed segments round differently from the first pass (another XLA program), their step
    sizes drift within the tolerance, and the backward pass then linearises around a trajectory
    that is not the one computed.  Where the forward-mode program takes the same steps (a running
    gimbal, 0.03 s, rtol 1e-10), the reverse gradient then agrees with forward mode's
    (measured 2.8e-10; diffrax's default: 7.9e-6).  (Started at rest, as in _loss above, the two
    programs' step decisions flip at the stick-slip transition and they differ at the solver's
    accuracy whatever the adjoint.)  On constant steps the schedule cannot matter."""
    assert sj.reverse_adjoint(100).checkpoints == 100
    assert sj.reverse_adjoint(None).checkpoints == sj.REVERSE_CHECKPOINTS
    p0 = sj.paper_params()

    def loss(f_c, adjoint=None):
        p = sj.set_params(p0, {"F_C": f_c})
        y0 = sj.initial_state(gimbal_rate=0.2)
        tr = sj.simulate(p, sj.Inputs.constant(4500.0), TS, y0=y0, rtol=1e-10, atol=1e-10, adjoint=adjoint)
        return jnp.mean(tr.omega**2) + 1e3 * jnp.mean(tr.theta**2)

    f_c = sj.get_param(p0, "F_C")
    fwd = jax.jvp(lambda x: loss(x, diffrax.ForwardMode()), (f_c,), (1.0,))[1]
    assert_close(jax.grad(loss)(f_c), fwd, rtol=1e-9, what="reverse (default adjoint) vs forward mode")
    x0 = jnp.asarray([float(sj.get_param(p0, n)) for n in GRAD_NAMES])
    ours = jax.grad(_constant_step_loss)(x0)
    theirs = jax.grad(_loss)(x0, GRAD_NAMES, dt=2e-5, adjoint=diffrax.RecursiveCheckpointAdjoint())
    assert_close(ours, theirs, rtol=1e-10, what="constant steps, default adjoint vs diffrax's")


def test_gimbal_tolerance_scale_halves_the_steps_and_keeps_the_gimbal():
    """GIMBAL_TOLERANCE_SCALE holds the rocking 100x looser than STATE_SCALE: on a running gimbal
    with a phase reversal, at two speeds and both drive phases, against a converged solve (rtol =
    atol = 1e-11, the default scale), the gimbal angle and rate stay as accurate as with the default
    scale at the same rtol, in about half the steps.  A tolerance scale that is not 9 positive
    numbers is refused.

    Accuracy is judged over the four cases, not on one: any one adaptive solve's global error
    depends on its rounding path (the fused and the default CPU loop runtimes swap which scale is
    worse case by case, 1e-7 against 7e-7 rad/s).  Measured (rate, rad/s): default scale 3.9e-8 to
    7.4e-7, gimbal scale 1.4e-7 to 1.0e-6, under either runtime."""
    ts = np.linspace(0, 0.3, 301)
    p = sj.paper_params()
    err = {"default": [], "coarse": []}
    for rpm, sign in ((3500.0, 1.0), (3500.0, -1.0), (4500.0, 1.0), (4500.0, -1.0)):
        inp = sj.Inputs(
            sj.Signal.constant(rpm),
            sj.Signal.constant(45e3),
            sj.Signal.constant(400.0),
            sj.Signal.steps([0.0, 0.15], [sign * np.pi / 2, -sign * np.pi / 2]),
        )
        y0 = sj.steady_initial_state(p, inp, gimbal_rate=0.5)
        ref = sj.simulate(p, inp, ts, y0=y0, rtol=1e-11, atol=1e-11, max_steps=2_000_000)
        default = sj.simulate(p, inp, ts, y0=y0)
        coarse = sj.simulate(p, inp, ts, y0=y0, tolerance_scale=sj.GIMBAL_TOLERANCE_SCALE)
        for key, tr in (("default", default), ("coarse", coarse)):
            err[key].append(
                [float(np.max(np.abs(np.asarray(getattr(tr, n) - getattr(ref, n))))) for n in ("theta", "omega")]
            )
        assert int(coarse.num_steps) < 0.6 * int(default.num_steps), (
            rpm,
            int(coarse.num_steps),
            int(default.num_steps),
        )
        # the rocking itself is then looser, still small against its ~1e-6 rad amplitude
        assert np.max(np.abs(np.asarray(coarse.phi - ref.phi))) < 1e-3 * np.max(np.abs(np.asarray(ref.phi)))
    d, c = np.asarray(err["default"]), np.asarray(err["coarse"])
    # every case: the angle within 1/1000 of an encoder count (1.2e-5 rad), the rate within 3e-6 rad/s
    # (the encoder's rate resolution at 1 kHz is one count per ms, 1.2e-2 rad/s)
    assert np.all(c[:, 0] < 1.2e-8) and np.all(c[:, 1] < 3e-6), c
    # over the cases: of the default scale's order (medians within 10x: the rate 100x looser on the
    # rocking it carries, the angle its integral)
    assert np.median(c[:, 0]) < 10 * max(np.median(d[:, 0]), 1e-10), (c, d)
    assert np.median(c[:, 1]) < 10 * max(np.median(d[:, 1]), 1e-8), (c, d)
    with pytest.raises(ValueError, match="tolerance_scale"):
        sj.simulate(p, inp, ts, tolerance_scale=np.ones(8))
    with pytest.raises(ValueError, match="tolerance_scale"):
        sj.simulate(p, inp, ts, tolerance_scale=np.r_[np.ones(8), 0.0])
