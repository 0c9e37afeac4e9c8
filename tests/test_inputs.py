"""Input signals padded to common knot counts are the same functions of time, and share programs.

``Signal.padded`` and ``stackable_inputs`` let logs that differ only in how many drive steps they
have (a constant drive, one reversal, one voltage step) run in one program of the fit: the padded
signals must equal the originals at every time a solve can reach, bit for bit, and a solve of the
padded inputs must follow the same path (the extra jump times lie beyond its end).
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
from helpers import assert_close

import sgcmg_jax as sj


def _probe_times(sig):
    knots = np.asarray(sig.ts)
    near = np.concatenate([knots, np.nextafter(knots, -np.inf), np.nextafter(knots, np.inf)])
    return np.sort(np.concatenate([near, np.linspace(-1.0, 50.0, 997), [1e3, 1e6]]))


@pytest.mark.parametrize(
    "sig",
    [
        sj.Signal.constant(math.pi / 2),
        sj.Signal.steps([0.0, 0.4], [math.pi / 2, -math.pi / 2]),
        sj.Signal.steps([0.0, 0.1, 0.3], [400.0, 250.0, 0.0]),
        sj.Signal.linear([0.0, 0.5, 1.0], [4000.0, 4500.0, 4200.0]),
    ],
    ids=["constant", "reversal", "two-steps", "linear"],
)
def test_a_padded_signal_is_the_same_function_of_time(sig):
    k = sig.ts.shape[-1]
    padded = sig.padded(k + 3)
    assert padded.ts.shape == (k + 3,) and padded.interpolation == sig.interpolation
    assert np.all(np.diff(np.asarray(padded.ts)) > 0)
    t = _probe_times(sig)
    f, g = jax.vmap(sig)(t), jax.vmap(padded)(t)
    np.testing.assert_array_equal(np.asarray(f), np.asarray(g))
    # the padding's jump times (a held signal's knots) lie beyond any solve
    if padded.jump_times is not None:
        assert np.all(np.asarray(padded.jump_times)[max(k - 1, 0) :] >= 1e8)


def test_padding_to_fewer_knots_is_refused():
    with pytest.raises(ValueError, match="pad to n >= 2"):
        sj.Signal.steps([0.0, 0.4], [1.0, -1.0]).padded(1)


def _inputs(alpha, volts=sj.Signal.constant(400.0)):
    return sj.Inputs(sj.Signal.constant(4500.0), sj.Signal.constant(45e3), volts, alpha)


def test_stackable_inputs_give_one_structure_and_leave_other_families_alone():
    const = _inputs(sj.Signal.constant(math.pi / 2))
    rev = _inputs(sj.Signal.steps([0.0, 0.2], [math.pi / 2, -math.pi / 2]))
    step = _inputs(sj.Signal.constant(math.pi / 2), sj.Signal.steps([0.0, 0.1, 0.2], [400.0, 200.0, 300.0]))
    loop = sj.SpeedLoop(sj.Signal.constant(0.1), 0.5, 5.0)
    looped = sj.Inputs(
        const.flywheel_speed_rpm, const.drive_frequency_Hz, const.drive_voltage_V, rev.drive_phase_rad, loop
    )
    out = sj.stackable_inputs([const, rev, step, looped])

    def shapes(x):
        leaves, tdef = jax.tree_util.tree_flatten(x)
        return tdef, [np.shape(v) for v in leaves]

    assert shapes(out[0]) == shapes(out[1]) == shapes(out[2])
    assert out[0].drive_voltage_V.ts.shape == (3,) and out[1].drive_phase_rad.ts.shape == (2,)
    # a speed loop is another structure: padded only among its own kind (here: alone, unchanged)
    assert shapes(out[3]) == shapes(looped)
    jax.tree_util.tree_map(lambda a, b: np.testing.assert_array_equal(a, b), out[3], looped)


def test_a_solve_of_padded_inputs_follows_the_same_path():
    params = sj.paper_params()
    rev = _inputs(sj.Signal.steps([0.0, 0.15], [math.pi / 2, -math.pi / 2]))
    const = _inputs(sj.Signal.constant(math.pi / 2))
    ts = np.linspace(0.0, 0.3, 301)
    for inp, n in ((rev, 4), (const, 2)):
        y0 = sj.steady_initial_state(params, inp)
        a = sj.simulate(params, inp, ts, y0=y0)
        padded = jax.tree_util.tree_map(
            lambda s: s.padded(n), inp, is_leaf=lambda x: isinstance(x, sj.Signal) and x.interpolation == "hold"
        )
        b = sj.simulate(params, padded, ts, y0=y0)
        assert_close(np.asarray(b.ys), np.asarray(a.ys), rtol=1e-9, atol=1e-12)
