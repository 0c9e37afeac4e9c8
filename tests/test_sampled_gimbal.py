"""The gimbal's sampled speed loop against a hand-rolled reference, and its continuous limit.

Reference: the controller written out in NumPy, the plant advanced sample by sample with
``sj.simulate`` at tight tolerance under the held phase (a constant drive phase per interval).
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import assert_close

import sgcmg_jax as sj

P = sj.paper_params()
R, KP, KI = 0.1, 5.0, 1.4


def _inputs(phase=0.0, loop=None):
    return sj.Inputs.constant(4500.0, drive_phase_rad=phase, speed_loop=loop)


def test_the_sampled_loop_is_the_law_held_between_samples():
    h, n = 1e-3, 16
    ts = np.arange(n) * h
    loop = sj.SampledSpeedLoop(sj.Signal.constant(R), kp=KP, ki=KI, velocity=sj.BackwardDifference())
    tr = sj.simulate_sampled_speed_loop(P, _inputs(), loop, ts, rtol=1e-11, atol=1e-11)
    assert bool(tr.ok)
    y = np.asarray(sj.initial_state())
    theta_prev, integral, ref = y[4] - y[5] * h, 0.0, [y]
    for k in range(n - 1):
        w_hat = (y[4] - theta_prev) / h
        e = R - w_hat
        integral += h * e
        alpha = float(np.clip(KP * e + KI * integral, -np.pi / 2, np.pi / 2))
        theta_prev = y[4]
        seg = sj.simulate(P, _inputs(alpha), np.array([k * h, (k + 1) * h]), y0=y, rtol=1e-11, atol=1e-11)
        y = np.asarray(seg.ys[-1])
        ref.append(y)
    ref = np.asarray(ref)
    assert_close(np.asarray(tr.omega), ref[:, 5], rtol=1e-6, atol=1e-9)
    assert_close(np.asarray(tr.theta), ref[:, 4], rtol=1e-6, atol=1e-11)


def test_with_the_true_rate_and_fine_samples_it_tends_to_the_continuous_loop():
    t_end = 0.1
    cont = sj.Inputs.constant(4500.0, drive_phase_rad=0.0, speed_loop=sj.SpeedLoop(sj.Signal.constant(R), KP, KI))
    errors = []
    for h in (1e-3, 2e-4):
        ts = np.arange(0.0, t_end + h / 2, h)
        w_cont = float(sj.simulate(P, cont, ts).omega[-1])
        loop = sj.SampledSpeedLoop(sj.Signal.constant(R), kp=KP, ki=KI, velocity=sj.SampledVelocity())
        w = float(sj.simulate_sampled_speed_loop(P, _inputs(), loop, ts).omega[-1])
        errors.append(abs(w - w_cont) / abs(w_cont))
    assert errors[1] < 0.1 and errors[1] < errors[0], errors


def test_a_continuous_loop_in_the_inputs_is_refused():
    loop = sj.SampledSpeedLoop(sj.Signal.constant(R), kp=KP, ki=KI)
    with pytest.raises(ValueError, match="inputs.speed_loop is set"):
        sj.simulate_sampled_speed_loop(P, _inputs(loop=sj.SpeedLoop(sj.Signal.constant(R), KP, KI)), loop, [0.0, 1e-3])
    with pytest.raises(ValueError, match="kp = -1.0 must be >= 0"):
        sj.SampledSpeedLoop(sj.Signal.constant(R), kp=-1.0, ki=KI)
