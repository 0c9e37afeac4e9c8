"""The 1-DOF friction axis (sgcmg_jax._axis): scipy on an independent NumPy field, closed forms,
finite-difference gradients, vmap, errors."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_close
from scipy.integrate import solve_ivp

import sgcmg_jax as sj

P = dict(inertia=2.0, viscous=3.0, F_C=1.5, F_S=2.2, v_s=0.05, sigma0=4e3, sigma1=40.0, offset=0.3, eps_v=1e-4)


def _numpy_lugre_rhs(t, y, p, force):
    """LuGre axis written from Canudas de Wit et al. 1995 (Eqs. 3-5), sharing no code with sgcmg_jax."""
    q, v, z = y
    g = p["F_C"] + (p["F_S"] - p["F_C"]) * math.exp(-((v / p["v_s"]) ** 2))
    absv = math.sqrt(v * v + p["eps_v"] ** 2)
    zdot = v - p["sigma0"] * absv * z / g
    f = p["sigma0"] * z + p["sigma1"] * zdot + p["viscous"] * v
    return [v, (force(t) - f - p["offset"]) / p["inertia"], zdot]


def test_lugre_axis_matches_scipy_radau_on_an_independent_field():
    ts = np.linspace(0.0, 3.0, 601)
    force = lambda t: 4.0 * math.sin(2.0 * t) + 0.5  # noqa: E731  (reversals: stick and slip)
    ref = solve_ivp(
        _numpy_lugre_rhs, (0, 3), [0, 0, 0], method="Radau", t_eval=ts, rtol=1e-11, atol=1e-13, args=(P, force)
    )
    assert ref.success
    inp = sj.AxisInputs.open_loop(np.linspace(0, 3, 30001), [force(t) for t in np.linspace(0, 3, 30001)])
    tr = sj.simulate_axis(sj.AxisParams(**P), inp, ts, model=sj.AxisModel("lugre"), rtol=1e-10, atol=1e-12)
    # the JAX force is sampled at 1e-4 s and interpolated linearly: error ~ (1e-4)^2 / 8 * 16
    span = np.ptp(ref.y, axis=1)
    for i, name in enumerate(sj.AXIS_STATE_NAMES):
        assert_close(np.asarray(tr.ys[:, i]) / span[i], ref.y[i] / span[i], atol=2e-6, what=name)


def test_coulomb_axis_spin_up_has_the_closed_form_exponential():
    # M v' = F - F_C - F_v v - F_0 for v > 0: v = v_inf (1 - exp(-t F_v / M))
    p = sj.AxisParams(**{**P, "eps_v": 1e-7})
    ts = np.linspace(0.0, 4.0, 401)
    F = 10.0
    inp = sj.AxisInputs.open_loop(ts, np.full_like(ts, F))
    y0 = jnp.array([0.0, 1e-2, 0.0])  # already moving: sgn(v) = 1 (to eps^2 / 2 v^2)
    tr = sj.simulate_axis(p, inp, ts, y0=y0, model=sj.AxisModel("coulomb"), rtol=1e-11, atol=1e-13)
    v_inf = (F - P["F_C"] - P["offset"]) / P["viscous"]
    tau = P["inertia"] / P["viscous"]
    exact = v_inf + (1e-2 - v_inf) * np.exp(-ts / tau)
    assert_close(tr.v, exact, rtol=1e-7, what="v(t)")


def test_closed_loop_without_coulomb_friction_is_the_linear_second_order_system():
    # with F_C -> 0 the loop + axis is linear: M q'' + (F_v + kv g) q' + kp kv g q = kp kv g r - F_0;
    # its exact solution by the matrix exponential (scipy), and its rest point r - F_0 / (kp kv g)
    from scipy.linalg import expm

    kp, kv, g = 20.0, 5.0, 2.0
    loop = sj.PDLoop(kp=kp, kv=kv, gain=g, saturation=1e3)
    p = {**P, "F_C": 1e-12}
    ts = np.linspace(0.0, 3.0, 301)
    inp = sj.AxisInputs.closed_loop(ts, np.full_like(ts, 0.1), loop)
    tr = sj.simulate_axis(sj.AxisParams(**p), inp, ts, model=sj.AxisModel("coulomb"), rtol=1e-11, atol=1e-13)
    M, c, k = p["inertia"], p["viscous"] + kv * g, kp * kv * g
    A = np.array([[0.0, 1.0], [-k / M, -c / M]])
    q_inf = 0.1 - p["offset"] / k
    x = np.array([expm(A * t) @ np.array([-q_inf, 0.0]) for t in ts])
    assert_close(tr.q, q_inf + x[:, 0], atol=1e-9, what="q(t)")
    assert_close(tr.force, k * (0.1 - q_inf - x[:, 0]) - kv * g * x[:, 1], atol=1e-7, what="loop force")


def test_saturation_limits_the_loop_force():
    loop = sj.PDLoop(kp=100.0, kv=10.0, gain=2.0, saturation=1.0)
    ts = np.linspace(0.0, 0.5, 51)
    inp = sj.AxisInputs.closed_loop(ts, np.full_like(ts, 1.0), loop)
    tr = sj.simulate_axis(sj.AxisParams(**P), inp, ts, model=sj.AxisModel("coulomb"))
    assert float(jnp.max(jnp.abs(tr.force))) <= 2.0 + 1e-12
    assert_close(tr.force[1], 2.0, rtol=1e-12, what="saturated force")


def _loss(values, model):
    ts = jnp.linspace(0.0, 2.0, 201)
    inp = sj.AxisInputs.open_loop(ts, 4.0 * jnp.sin(3.0 * ts) + 1.0)
    # a wider sgn than the default: the reversals are then resolved smoothly, and AD and finite
    # differences see the same smooth function.  Tight tolerances: finite differences across
    # adaptive grids are noisy (at rtol 1e-10 they still differ from the converged AD value by 6e-4)
    p = sj.set_params(sj.AxisParams(**{**P, "eps_v": 1e-2}), values)
    tr = sj.simulate_axis(p, inp, ts, model=model, rtol=1e-12, atol=1e-14)
    return jnp.sum(tr.q**2) + jnp.sum(tr.v**2)


@pytest.mark.parametrize("friction", ["coulomb", "lugre"])
def test_gradients_match_central_finite_differences(friction):
    model = sj.AxisModel(friction)
    names = ["inertia", "viscous", "F_C", "offset"] + (["sigma0", "F_S"] if friction == "lugre" else [])
    x0 = {n: P[n] for n in names}
    g = jax.grad(lambda v: _loss(v, model))(x0)
    # dimensionless sensitivities x dL/dx, compared to 2e-4 of the largest
    big = max(abs(float(g[n]) * P[n]) for n in names)
    for n in names:
        h = 1e-5 * abs(P[n])
        fd = (_loss({**x0, n: P[n] + h}, model) - _loss({**x0, n: P[n] - h}, model)) / (2 * h)
        assert_close(g[n] * P[n], fd * P[n], rtol=2e-4, atol=2e-4 * big, what=f"d loss / d {n}")


def test_vmap_over_inertia_equals_a_loop():
    ts = jnp.linspace(0.0, 1.0, 101)
    inp = sj.AxisInputs.open_loop(ts, 3.0 * jnp.sin(5.0 * ts))
    masses = jnp.array([1.0, 2.0, 3.0])

    def run(m):
        return sj.simulate_axis(sj.set_params(sj.AxisParams(**P), {"inertia": m}), inp, ts, rtol=1e-10, atol=1e-12).q

    batched = jax.vmap(run)(masses)
    # batched and single solves round differently (XLA fuses them differently) and a marginal step
    # acceptance then goes the other way (step counts differ by a few %): equal to the solver
    # tolerance, not bitwise (measured 2e-5 of range at rtol 1e-7, 7e-8 at 1e-10)
    for i, m in enumerate(masses):
        single = run(m)
        assert_close(batched[i], single, atol=1e-6 * float(jnp.ptp(single)), what=f"inertia {float(m)}")


def test_bad_axis_parameters_and_options_raise_clear_errors():
    with pytest.raises(sj.ParameterError, match="inertia"):
        sj.check_params(sj.AxisParams(**{**P, "inertia": -1.0}), "lugre")
    with pytest.raises(sj.ParameterError, match="F_S"):
        sj.check_params(sj.AxisParams(**{**P, "F_S": 1.0}), "lugre")
    with pytest.raises(ValueError, match="friction"):
        sj.AxisModel("dahl")
    with pytest.raises(KeyError, match="known"):
        sj.set_params(sj.AxisParams(), {"mass": 1.0})
