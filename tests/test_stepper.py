"""The lean adaptive loop (``simulate(engine="lean")``, ``sgcmg_jax/_stepper.py``) against
``diffrax.diffeqsolve``, the reference path: values, forward- and reverse-mode gradients, vmap,
recompilation.

Why the tolerances are what they are: the lean loop takes diffrax's steps (same tableau,
controller, initial step and end clipping) but forms the stage sums in a different XLA program, so
the two round differently in the last bit.  Until a step's accept/reject decision flips (the
error estimate of this model cancels strongly, so a last-bit change of the stages moves it by
~1e-9 relative), the two trajectories agree to rounding (<= 1e-11 over 0.01 s here).  After a flip
the step sequences differ, and the two agree to the solver's accuracy at the tolerance used:
diffrax's own single-vs-vmapped solves differ in the same way (tests/test_simulate.py).
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_close, recorded_compiles

import sgcmg_jax as sj

TS = np.linspace(0.0, 0.01, 11)
RPM = 4500.0


def _amp(ys):
    return np.maximum(np.abs(np.asarray(ys)).max(axis=0), 1e-300)


def test_lean_equals_diffeqsolve_before_any_step_decision_differs():
    p = sj.paper_params()
    inp = sj.Inputs.constant(RPM)
    ref = sj.simulate(p, inp, TS)
    lean = sj.simulate(p, inp, TS, engine="lean")
    # same step sequence ...
    assert int(lean.num_steps) == int(ref.num_steps)
    assert int(lean.num_rejected_steps) == int(ref.num_rejected_steps)
    # ... and the same values up to rounding (relative to each component's amplitude)
    assert_close(lean.ys, ref.ys, rtol=0, atol=1e-11 * _amp(ref.ys), what="lean vs diffeqsolve")


@pytest.mark.slow  # the opt-in engine's longer checks: run with -m slow (~60 s)
def test_lean_equals_diffeqsolve_at_solver_accuracy_over_a_longer_span():
    # 0.05 s from a running gimbal, steady orbit: step decisions may flip; at rtol 1e-11 both
    # sit on the true solution.
    p = sj.paper_params()
    inp = sj.Inputs.constant(RPM)
    ts = np.linspace(0.0, 0.05, 26)
    y0 = sj.steady_initial_state(p, inp, gimbal_rate=0.3)
    ref = sj.simulate(p, inp, ts, y0=y0, rtol=1e-11, atol=1e-11)
    lean = sj.simulate(p, inp, ts, y0=y0, rtol=1e-11, atol=1e-11, engine="lean")
    assert_close(lean.ys, ref.ys, rtol=0, atol=1e-8 * _amp(ref.ys), what="lean vs diffeqsolve, 1e-11")
    assert abs(int(lean.num_steps) - int(ref.num_steps)) <= 0.01 * int(ref.num_steps)


def _loss(f_c, engine, adjoint=None):
    p = sj.set_params(sj.paper_params(), {"F_C": f_c})
    tr = sj.simulate(
        p,
        sj.Inputs.constant(RPM),
        TS,
        y0=sj.initial_state(gimbal_rate=0.2),
        rtol=1e-10,
        atol=1e-10,
        engine=engine,
        adjoint=adjoint,
    )
    return jnp.mean(tr.omega**2) + 1e3 * jnp.mean(tr.theta**2)


def _jvp(f_c, engine):
    return float(jax.jvp(lambda x: _loss(x, engine, diffrax.ForwardMode()), (f_c,), (1.0,))[1])


@pytest.mark.slow  # the opt-in engine's longer checks: run with -m slow (~60 s)
def test_lean_forward_mode_gradient_equals_diffeqsolve():
    """Forward mode (jax.jvp, ForwardMode: lax.while_loop) of a friction parameter, both paths."""
    f_c = sj.get_param(sj.paper_params(), "F_C")
    assert_close(_jvp(f_c, "lean"), _jvp(f_c, "diffrax"), rtol=1e-8, what="jvp lean vs diffeqsolve")


@pytest.mark.slow  # the opt-in engine's longer checks: run with -m slow (~60 s)
def test_lean_reverse_mode_gradient_equals_diffeqsolve():
    """Reverse mode (jax.grad, checkpointed loop) of a friction parameter, both paths."""
    f_c = sj.get_param(sj.paper_params(), "F_C")
    rev = {e: float(jax.grad(_loss)(f_c, e)) for e in ("diffrax", "lean")}
    # Reverse mode: diffeqsolve's own grad differs from its jvp by up to ~1e-5 relative here
    # (docs/model.md, "The lean loop"); the lean grad sits within that of both.
    assert_close(rev["lean"], rev["diffrax"], rtol=2e-5, what="grad lean vs diffeqsolve")
    assert_close(rev["lean"], _jvp(f_c, "lean"), rtol=2e-5, what="grad vs jvp, lean")


def test_lean_vmap_equals_loop():
    p = sj.paper_params()
    rpms = jnp.asarray([3000.0, 6000.0])

    def run(rpm):
        return sj.simulate(p, sj.Inputs.constant(rpm), TS, throw=False, engine="lean").ys

    batched = jax.vmap(run)(rpms)
    for i, r in enumerate(rpms):
        single = sj.simulate(p, sj.Inputs.constant(float(r)), TS, engine="lean").ys
        # vmapped and single programs round differently (as for diffeqsolve in test_simulate.py)
        assert_close(batched[i], single, rtol=0, atol=1e-9 * _amp(single), what=f"rpm={float(r)}")


def test_lean_second_call_does_not_retrace_or_recompile(monkeypatch):
    from sgcmg_jax import _stepper

    traces = []
    real = _stepper.lean_solve

    def counting(*a, **k):
        traces.append(1)
        return real(*a, **k)

    monkeypatch.setattr(_stepper, "lean_solve", counting)
    p = sj.paper_params()
    ts = np.linspace(0.0, 0.005, 7)  # a structure no other test compiles, so the first call traces
    sj.simulate(p, sj.Inputs.constant(4000.0), ts, engine="lean")
    n_first = len(traces)
    assert n_first >= 1
    with recorded_compiles() as compiles:
        sj.simulate(sj.set_params(p, {"sigma0": 1.5e5}), sj.Inputs.constant(5000.0), ts, engine="lean")
    assert len(traces) == n_first, "a second call re-traced the lean loop"
    assert compiles == [], f"a second call recompiled: {compiles}"


def test_lean_refuses_what_it_does_not_do():
    import pytest

    p = sj.paper_params()
    with pytest.raises(ValueError, match="engine"):
        sj.simulate(p, sj.Inputs.constant(RPM), TS, engine="fast")
    with pytest.raises(ValueError, match="adaptive"):
        sj.simulate(p, sj.Inputs.constant(RPM), TS, engine="lean", adaptive=False, dt0=1e-5)


def _reversal(t_jump=0.004):
    """A drive phase reversal at ``t_jump`` (a step input: both paths clip the steps at it)."""
    c = sj.Inputs.constant(RPM)
    phase = sj.Signal.steps([0.0, t_jump], [np.pi / 2, -np.pi / 2])
    return sj.Inputs(c.flywheel_speed_rpm, c.drive_frequency_Hz, c.drive_voltage_V, phase, None)


def test_lean_clips_at_input_jumps_as_diffeqsolve_does():
    """A step input: a step ends just before the jump, the next starts after it with f afresh.
    Without the fresh evaluation the first step after the reversal would use f of the old phase
    (an O(1) error in the USM torque over one step); both paths take the same steps and agree to
    rounding, and the jump changes the trajectory (so the check can fail)."""
    p = sj.paper_params()
    y0 = sj.steady_initial_state(p, sj.Inputs.constant(RPM), gimbal_rate=0.3)
    ref = sj.simulate(p, _reversal(), TS, y0=y0)
    lean = sj.simulate(p, _reversal(), TS, y0=y0, engine="lean")
    assert int(lean.num_steps) == int(ref.num_steps)
    assert int(lean.num_rejected_steps) == int(ref.num_rejected_steps)
    assert_close(lean.ys, ref.ys, rtol=0, atol=1e-11 * _amp(ref.ys), what="lean vs diffeqsolve across a jump")
    steady = sj.simulate(p, sj.Inputs.constant(RPM), TS, y0=y0)
    assert float(np.abs(np.asarray(steady.omega - ref.omega)).max()) > 1e-3  # the reversal acts


def test_lean_forward_mode_across_a_jump_equals_diffeqsolve():
    p0 = sj.paper_params()
    y0 = sj.steady_initial_state(p0, sj.Inputs.constant(RPM), gimbal_rate=0.3)

    def out(f_s, engine):
        p = sj.set_params(p0, {"F_S": f_s})
        tr = sj.simulate(p, _reversal(), TS, y0=y0, engine=engine, adjoint=diffrax.ForwardMode())
        return tr.theta[-1]

    f_s = sj.get_param(p0, "F_S")
    jv = {e: jax.jvp(lambda x, e=e: out(x, e), (f_s,), (1.0,))[1] for e in ("diffrax", "lean")}
    assert_close(jv["lean"], jv["diffrax"], rtol=1e-8, what="d theta(t1) / d F_S across a jump")
