"""The full coupled model against an independent scipy reference, convergence, conservation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_close
from reference import bearing_coefficient, coupled_rhs, default_reference_params
from scipy.integrate import solve_ivp

import sgcmg_jax as sj

T_END = 0.2
TS = np.linspace(0.0, T_END, 201)


def _scipy_reference(rpm, stiffness="coupled", y0=None):
    p = default_reference_params()
    rhs = coupled_rhs(p, bearing_coefficient(p), rpm, 45e3, 400.0, np.pi / 2, stiffness=stiffness)
    y0 = np.zeros(9) if y0 is None else y0
    sol = solve_ivp(rhs, (0.0, T_END), y0, method="DOP853", t_eval=TS, rtol=1e-11, atol=1e-15)
    assert sol.success, sol.message
    return sol.y.T


@pytest.fixture(scope="module")
def scipy_coupled_4500():
    return _scipy_reference(4500.0)


def test_parameters_of_reference_are_the_package_defaults():
    # The reference restates the defaults by hand; if a default moves, this says so first.
    ref = default_reference_params()
    mine = sj.params_to_dict(sj.paper_params())
    for k, v in ref.items():
        full = sj.resolve_name(k)
        assert_close(mine[full], v, rtol=1e-15, what=full)


def test_coupled_model_matches_scipy_dop853(scipy_coupled_4500):
    ref = scipy_coupled_4500
    tr = sj.simulate(sj.paper_params(), sj.Inputs.constant(4500.0), TS, rtol=1e-10, atol=1e-10)
    ys = np.asarray(tr.ys)
    # gimbal rate and angle: relative to their range; rocking: relative to its amplitude
    for i, name in [(5, "omega"), (4, "theta"), (0, "phi"), (1, "psi"), (6, "xi")]:
        scale = np.abs(ref[:, i]).max()
        assert_close(ys[:, i], ref[:, i], atol=2e-7 * scale, rtol=0, what=name)


def test_normal_model_matches_scipy_dop853():
    ref = _scipy_reference(4000.0, stiffness="constant")
    tr = sj.simulate(sj.paper_params(), sj.Inputs.constant(4000.0), TS, model=sj.normal_model(), rtol=1e-10, atol=1e-10)
    ys = np.asarray(tr.ys)
    for i, name in [(5, "omega"), (0, "phi"), (1, "psi")]:
        scale = np.abs(ref[:, i]).max()
        assert_close(ys[:, i], ref[:, i], atol=2e-7 * scale, rtol=0, what=name)


def test_default_solver_is_converged(scipy_coupled_4500):
    p, inp = sj.paper_params(), sj.Inputs.constant(4500.0)
    a = sj.simulate(p, inp, TS)
    b = sj.simulate(p, inp, TS, rtol=sj.DEFAULT_RTOL / 2, atol=sj.DEFAULT_ATOL / 2)
    scale = np.abs(np.asarray(b.omega)).max()
    moved = np.abs(np.asarray(a.omega) - np.asarray(b.omega)).max() / scale
    assert moved < 1e-6, f"halving the tolerance moved the gimbal rate by {moved:.2e} (relative)"
    # and the default is close to the tight scipy reference
    err = np.abs(np.asarray(a.omega) - scipy_coupled_4500[:, 5]).max() / scale
    assert err < 1e-5, f"default solver differs from the scipy reference by {err:.2e}"


def test_gimbal_plus_flywheel_angular_momentum_balance():
    """d/dt [J w + I_r psi' - I_p Omega phi + U_d Omega cos(spin)] = r0 F - C_R w, pointwise.

    The z angular momentum of gimbal + flywheel (the unbalance's own momentum U_d Omega cos(Omega t)
    is what produces Q) changes only by the external torques: the USM contact and the gimbal damping.
    Checked on the vector field at random states by a forward-mode derivative.
    """
    p = sj.paper_params()
    inp = sj.Inputs.constant(5000.0)
    args = sj.make_args(sj.SGCMGModel(), p, inp)
    fw = p.flywheel
    inertia = p.usm.I_R + fw.I_r + p.gimbal.I_gy
    spin = 5000.0 * 2 * np.pi / 60

    def momentum(y):
        return inertia * y[5] + fw.I_r * y[3] - fw.I_p * spin * y[0] + fw.U_d * spin * jnp.cos(y[7])

    rng = np.random.default_rng(0)
    for _ in range(5):
        y = jnp.asarray(
            [
                *(rng.normal(size=2) * 1e-5),
                *(rng.normal(size=2) * 1e-2),
                0.3,
                rng.normal() * 0.5,
                rng.normal() * 1e-5,
                rng.uniform(0, 6.3),
                0.0,
            ]
        )
        dy = sj.vector_field(0.0, y, args)
        _, dl = jax.jvp(momentum, (y,), (dy,))
        out = sj.derived_outputs(0.0, y, args)
        external = out["drive_torque"] - p.gimbal.C_R * y[5]
        assert_close(dl, external, rtol=1e-9, atol=1e-12 * float(jnp.abs(out["T_z"])), what="dL/dt")


def test_reaction_torque_equals_momentum_form():
    """T_z(reaction) = I_r psi'' - I_p Omega phi' - T_u sin(spin) along the flow (docs/model.md)."""
    p = sj.paper_params()
    inp = sj.Inputs.constant(4500.0)
    args = sj.make_args(sj.SGCMGModel(), p, inp)
    y = jnp.asarray([2e-6, -1e-6, 3e-3, 1e-3, 0.1, 0.7, 1e-5, 1.0, 0.0])
    dy = sj.vector_field(0.0, y, args)
    fw, spin = p.flywheel, 4500.0 * 2 * np.pi / 60
    t_u = fw.U_d * spin**2
    expected = fw.I_r * dy[3] - fw.I_p * spin * y[2] - t_u * jnp.sin(y[7])
    assert_close(sj.derived_outputs(0.0, y, args)["T_z"], expected, rtol=1e-12)


def test_torque_variants_differ_and_paper_variant_matches_eq9():
    p = sj.paper_params()
    fw = p.flywheel
    q, dq, ddq = jnp.asarray([1e-6, 2e-6]), jnp.asarray([1e-3, -2e-3]), jnp.asarray([3.0, -1.0])
    spin, w, k = 400.0, 0.5, 1e5
    paper = sj.gimbal_disturbance_torque(fw, q, dq, ddq, k, spin, 0.0, w, "paper")
    euler = sj.gimbal_disturbance_torque(fw, q, dq, ddq, k, spin, 0.0, w, "euler")
    # Eq. 9 by hand: I_r psi'' + omega I_r phi' - phi' I_r Omega
    assert_close(paper, 2.9e-3 * -1.0 + 0.5 * 2.9e-3 * 1e-3 - 1e-3 * 2.9e-3 * 400.0, rtol=1e-13)
    # Eq. 8 z row: I_r psi'' + (I_p - I_r) Omega phi'
    assert_close(euler, 2.9e-3 * -1.0 + (5.46e-3 - 2.9e-3) * 400.0 * 1e-3, rtol=1e-13)
    with pytest.raises(ValueError, match="torque"):
        sj.SGCMGModel(torque="nonsense")
