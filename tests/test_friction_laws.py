"""Friction laws as types: each against its closed form, one registry, one interface.

References are the laws' formulas written out here (Canudas de Wit et al. 1995, Eqs. 3-5; the
paper's Eqs. 26-28, 32, 33), at slips far beyond the smoothing width, where sgn is 1 to rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import assert_close

import sgcmg_jax as sj

C = sj.ContactCoefficients(sigma0=2e5, sigma1=30.0, sigma2=0.7, F_C=10.0, F_S=15.0, v_s=2.6, eps=1e-6)
V = np.array([-8.0, -2.6, -0.3, 0.3, 1.0, 2.6, 8.0])


def _g(v):
    return C.F_C + (C.F_S - C.F_C) * np.exp(-((v / C.v_s) ** 2))


def test_the_registry_names_each_law_once_and_each_law_says_what_it_reads():
    fields = set(sj.ContactCoefficients._fields)
    for name, law in sj.FRICTION_LAWS.items():
        assert law.name == name and law.equation
        assert set(law.parameters) <= fields, (name, law.parameters)
        assert sj.friction_law(name) == law() and sj.friction_law(law()) == law()
    assert sj.LuGre.stateful and not any(law.stateful for n, law in sj.FRICTION_LAWS.items() if n != "lugre")


@pytest.mark.parametrize(
    "name, reference",
    [
        ("none", lambda v: 0.0 * v),
        ("coulomb", lambda v: C.F_C * np.sign(v) + C.sigma2 * v),
        ("stribeck", lambda v: _g(v) * np.sign(v) + C.sigma2 * v),
        ("quasistatic", lambda v: _g(v) * np.sign(v)),
        ("taylor", lambda v: (C.F_S - (C.F_S - C.F_C) * (v / C.v_s) ** 2) * np.sign(v)),
    ],
)
def test_a_static_law_is_its_closed_form_and_has_no_state(name, reference):
    force, zdot = sj.friction_law(name)(V, np.full_like(V, 3e-5), C)
    # the smoothed sgn is 1 - eps^2 / (2 v^2) from the exact one: 6e-12 at the smallest slip here
    assert_close(np.asarray(force), reference(V), rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(zdot), 0.0)


def test_lugre_at_its_steady_state_is_the_stribeck_law_and_its_rate_is_eq_27():
    law = sj.LuGre()
    z_ss = _g(V) * np.sign(V) / C.sigma0  # dz/dt = 0 (CdW 1995, Eq. 5)
    force, zdot = law(V, z_ss, C)
    assert_close(np.asarray(zdot), np.zeros_like(V), rtol=0, atol=1e-9)
    assert_close(np.asarray(force), _g(V) * np.sign(V) + C.sigma2 * V, rtol=1e-9)
    z = np.full_like(V, 2e-5)
    force, zdot = law(V, z, C)
    expected_rate = V - C.sigma0 * np.abs(V) * z / _g(V)
    assert_close(np.asarray(zdot), expected_rate, rtol=1e-10)
    assert_close(np.asarray(force), C.sigma0 * z + C.sigma1 * expected_rate + C.sigma2 * V, rtol=1e-10)


def test_unknown_and_unsupported_laws_are_refused_with_the_choices():
    with pytest.raises(ValueError, match="use one of"):
        sj.friction_law("lugr")
    with pytest.raises(ValueError, match=r"friction='coulomb': use one of \('lugre',\)"):
        sj.friction_law("coulomb", allowed=("lugre",))
    with pytest.raises(ValueError, match="use one of"):
        sj.SGCMGModel(friction="dahl")


def test_the_gimbal_model_holds_the_law_and_a_name_or_a_type_give_one_program():
    assert sj.SGCMGModel().friction == sj.LuGre()
    assert sj.SGCMGModel(friction="quasistatic") == sj.SGCMGModel(friction=sj.QuasiStatic())
    p = sj.paper_params()
    inputs = sj.Inputs.constant(4500.0, drive_phase_rad=math.pi / 2)
    ts = np.linspace(0.0, 0.05, 51)
    a = sj.simulate(p, inputs, ts, model=sj.SGCMGModel(friction="quasistatic"))
    b = sj.simulate(p, inputs, ts, model=sj.SGCMGModel(friction=sj.QuasiStatic()))
    np.testing.assert_array_equal(np.asarray(a.ys), np.asarray(b.ys))
