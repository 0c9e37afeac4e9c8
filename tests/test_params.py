"""Parameter metadata declared once: units, bounds, the concrete and the traced check, the generic
get/set/to-dict/from-dict on the gimbal (nested, dotted names) and on the axis (flat names)."""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sgcmg_jax as sj

CLASSES = [sj.SGCMGParams, sj.AxisParams]


def _metadata_units(cls, prefix=""):
    """{dotted name: unit} read straight from the dataclass fields (not through the package's walk)."""
    out = {}
    for f in dataclasses.fields(cls):
        if isinstance(f.default, eqx.Module):
            out.update(_metadata_units(type(f.default), f"{prefix}{f.name}."))
        else:
            assert "unit" in f.metadata, f"{cls.__name__}.{f.name} declares no unit"
            assert isinstance(f.metadata["unit"], str) and f.metadata["unit"], f"{cls.__name__}.{f.name}"
            assert f.metadata["doc"], f"{cls.__name__}.{f.name} has no doc"
            out[prefix + f.name] = f.metadata["unit"]
    return out


@pytest.mark.parametrize("cls", CLASSES)
def test_every_field_declares_its_unit_and_the_tables_are_the_metadata(cls):
    units = _metadata_units(cls)
    assert sj.parameter_units(cls) == units
    assert sj.parameter_units(cls()) == units
    assert sj.parameter_names(cls) == list(units)
    # PyTree order: the names follow the leaves
    assert len(jax.tree_util.tree_leaves(cls())) == len(units)
    assert set(sj.parameter_bounds(cls)) == set(units)
    # the docstrings (help()) show every unit
    for name, unit in units.items():
        leaf = name.rsplit(".", 1)[-1]
        group = cls if "." not in name else type(getattr(cls(), name.split(".")[0]))
        assert f"{leaf} ({unit};" in group.__doc__, name


def test_parameter_units_default_to_the_gimbal_and_bounds_describe_themselves():
    assert sj.parameter_units() == sj.parameter_units(sj.SGCMGParams)
    b = sj.parameter_bounds()
    assert b["friction.sigma0"] == sj.Bounds(0.0, None, True, False)
    assert b["bearing.alpha0"] == sj.Bounds(0.0, math.pi / 2, False, True)
    assert str(b["bearing.nu_r"]) == "(-1, 0.5)" and str(b["flywheel.U_d"]) == ">= 0"
    assert b["friction.sigma0"].describe("N/rad") == "must be > 0 (N/rad)"
    assert sj.parameter_bounds(sj.AxisParams)["offset"] == sj.Bounds()


def _outside(b: sj.Bounds) -> list[float]:
    """Values just outside each end of the bounds (the end itself where it is open)."""
    out = []
    if b.lo is not None:
        out.append(b.lo if b.lo_open else b.lo - 1e-3 * max(1.0, abs(b.lo)))
    if b.hi is not None:
        out.append(b.hi if b.hi_open else b.hi + 1e-3 * max(1.0, abs(b.hi)))
    return out


# one violation per bound, generated from the metadata, plus hand-written ones (the four bounds the
# traced check once skipped: zeta < 1, the Poisson ranges, f_i > 0.5, I_p <= 2 I_r) and every
# cross-field constraint
GIMBAL_BAD = (
    [{n: v} for n, b in sj.parameter_bounds(sj.SGCMGParams).items() for v in _outside(b)]
    + [{n: math.nan} for n in sj.parameter_names(sj.SGCMGParams)]
    + [
        {"usm.zeta": 1.0},
        {"usm.zeta": 2.0},
        {"bearing.nu_r": 0.5},
        {"bearing.nu_R": -1.0},
        {"bearing.f_i": 0.5},
        {"bearing.f_o": 0.45},
        {"flywheel.I_p": 2 * 2.9e-3 * 1.01},
        {"friction.F_C": 16.6},
        {"friction.F_C": 20.0},
        {"bearing.d": 0.01},
        {"friction.sigma0": math.inf},
    ]
)
AXIS_BAD = (
    [{n: v} for n, b in sj.parameter_bounds(sj.AxisParams).items() for v in _outside(b)]
    + [{n: math.nan} for n in sj.parameter_names(sj.AxisParams)]
    + [{"F_S": 0.9}]
)


def _both_checks(p, friction=None):
    try:
        sj.check_params(p, friction)
        concrete = True
    except sj.ParameterError:
        concrete = False
    traced = jax.jit(sj.params_ok, static_argnums=1)(p, friction)
    return concrete, bool(sj.params_ok(p, friction)), bool(traced)


@pytest.mark.parametrize("change", GIMBAL_BAD, ids=lambda c: ",".join(f"{k}={v:g}" for k, v in c.items()))
def test_params_ok_agrees_with_check_params_on_every_gimbal_bound(change):
    p = sj.set_params(sj.paper_params(), change)
    assert _both_checks(p) == (False, False, False)
    (name,) = change
    with pytest.raises(sj.ParameterError, match=name.replace(".", r"\.")):
        sj.check_params(p)


@pytest.mark.parametrize("change", AXIS_BAD, ids=lambda c: ",".join(f"{k}={v:g}" for k, v in c.items()))
def test_params_ok_agrees_with_check_params_on_every_axis_bound(change):
    p = sj.set_params(sj.AxisParams(), change)
    assert _both_checks(p) == (False, False, False)
    with pytest.raises(sj.ParameterError, match=next(iter(change))):
        sj.check_params(p, "lugre")


def test_valid_sets_pass_both_checks_and_the_axis_f_s_rule_depends_on_the_friction_law():
    assert _both_checks(sj.paper_params()) == (True, True, True)
    assert _both_checks(sj.AxisParams()) == (True, True, True)
    low = sj.AxisParams(F_C=1.0, F_S=0.5)  # F_S unused by "none" and "coulomb"
    for friction in ("none", "coulomb"):
        assert _both_checks(low, friction) == (True, True, True)
    for friction in ("stribeck", "lugre", None):
        assert _both_checks(low, friction) == (False, False, False)
    # the axis allows F_S = F_C (the Coulomb limit of the Stribeck law); the gimbal does not
    assert _both_checks(sj.AxisParams(F_C=1.0, F_S=1.0), "lugre") == (True, True, True)
    assert _both_checks(sj.set_params(sj.paper_params(), {"F_C": 16.6}))[0] is False


def test_params_ok_is_per_point_under_vmap_and_a_group_checks_on_its_own():
    zetas = jnp.asarray([0.01, 1.0, 0.5])
    ok = jax.vmap(lambda z: sj.params_ok(sj.set_params(sj.paper_params(), {"zeta": z})))(zetas)
    assert np.asarray(ok).tolist() == [True, False, True]
    bad = sj.set_params(sj.paper_params(), {"zeta": zetas})
    assert not bool(sj.params_ok(bad))
    with pytest.raises(sj.ParameterError, match=r"usm\.zeta = \[0\.01 1\.   0\.5 \]"):
        sj.check_params(bad)
    with pytest.raises(sj.ParameterError, match="I_p"):
        sj.check_params(sj.FlywheelParams(I_p=1.0))
    assert not bool(sj.params_ok(sj.FlywheelParams(I_p=1.0)))


def test_generic_get_set_and_dict_round_trip_on_the_gimbal():
    p = sj.paper_params()
    d = sj.params_to_dict(p)
    assert list(d) == sj.parameter_names()
    moved = {n: v * 1.01 if n != "friction.F_C" else v for n, v in d.items()}
    q = sj.params_from_dict(moved)
    assert sj.params_to_dict(q) == moved
    assert sj.params_to_dict(sj.params_from_dict(d, base=q)) == d
    nested = sj.params_from_dict({"friction": {"sigma0": 1.5e5}, "units": {}, "_note": "x"})
    assert float(sj.get_param(nested, "sigma0")) == 1.5e5 == float(sj.get_param(nested, "friction.sigma0"))
    r = sj.set_params(p, {"sigma0": 3e5, "bearing.preload": 7.0})
    assert float(r.friction.sigma0) == 3e5 and float(r.bearing.preload) == 7.0
    assert sj.resolve_name("sigma0") == "friction.sigma0" == sj.resolve_name("sigma0", sj.SGCMGParams)
    with pytest.raises(KeyError, match="nearest known: .*sigma0"):
        sj.resolve_name("sigma_0")
    with pytest.raises(sj.ParameterError, match="must be a number"):
        sj.params_from_dict({"sigma0": "1e5"})

    @jax.jit
    def f(s):
        return sj.get_param(sj.set_params(p, {"sigma0": s}), "friction.sigma0")

    assert float(f(2.5e5)) == 2.5e5


def test_generic_get_set_and_dict_round_trip_on_the_axis():
    p = sj.AxisParams()
    d = sj.params_to_dict(p)
    assert list(d) == sj.parameter_names(sj.AxisParams)
    moved = {n: v + 0.5 for n, v in d.items()}
    for q in (
        sj.params_from_dict(moved, sj.AxisParams),
        sj.params_from_dict(moved, p),
    ):
        assert isinstance(q, sj.AxisParams) and sj.params_to_dict(q) == moved
    q = sj.set_params(p, {"inertia": 3.0})
    assert float(sj.get_param(q, "inertia")) == 3.0
    assert sj.params_to_dict(sj.set_params(p, {"inertia": 3.0})) == sj.params_to_dict(q)
    assert sj.resolve_name("F_C", p) == "F_C" == sj.resolve_name("F_C", sj.AxisParams)
    with pytest.raises(KeyError, match="nearest known: F_C"):
        sj.resolve_name("friction.F_C", sj.AxisParams)
    with pytest.raises(KeyError, match="known"):
        sj.params_from_dict({"mass": 1.0}, sj.AxisParams())


def test_params_from_dict_validates_axis_params():
    with pytest.raises(sj.ParameterError, match="inertia"):
        sj.params_from_dict({"inertia": -1.0}, sj.AxisParams())
    with pytest.raises(sj.ParameterError, match="F_S"):
        sj.params_from_dict({"F_C": 2.0, "F_S": 1.0}, sj.AxisParams())
    assert float(sj.params_from_dict({"F_C": 2.0, "F_S": 1.0}, sj.AxisParams(), friction="coulomb").F_C) == 2.0
