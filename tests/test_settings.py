"""simulate takes its solver settings as one object; keyword options replace its fields."""

from __future__ import annotations

import dataclasses
import math

import diffrax
import numpy as np
import pytest

import sgcmg_jax as sj


def test_the_keyword_options_are_exactly_the_settings_fields():
    fields = [f.name for f in dataclasses.fields(sj.SolverSettings)]
    assert list(sj.SolverOptions.__annotations__) == fields


def test_options_replace_the_fields_of_the_settings_they_are_given_with():
    p = sj.paper_params()
    inputs = sj.Inputs.constant(4500.0, drive_phase_rad=math.pi / 2)
    ts = np.linspace(0.0, 0.02, 21)
    loose = sj.SolverSettings(rtol=1e-5, atol=1e-5, solver=diffrax.Dopri5())
    a = sj.simulate(p, inputs, ts, settings=loose, rtol=1e-9, atol=1e-9)
    b = sj.simulate(p, inputs, ts, settings=sj.SolverSettings(rtol=1e-9, atol=1e-9, solver=diffrax.Dopri5()))
    c = sj.simulate(p, inputs, ts, settings=loose)
    np.testing.assert_array_equal(np.asarray(a.ys), np.asarray(b.ys))
    assert int(a.num_steps) > int(c.num_steps)  # the override took: a tighter solve takes more steps


def test_an_unknown_option_names_the_fields():
    with pytest.raises(
        TypeError, match=r"unknown solver option\(s\) rtoll: use the fields of sgcmg_jax.SolverSettings"
    ):
        sj.simulate(sj.paper_params(), sj.Inputs.constant(), np.linspace(0.0, 0.01, 3), rtoll=1e-9)
