"""Error-controlled forward sensitivities (``sgcmg_jax.ErrorControlledForward``, ``_sensitivity.py``).

Reference independent of the code under test: central differences in ln p (h = 1e-4) of the plain
solve at rtol = atol = 1e-12 (truncation ~1e-8, the solver's noise ~1e-8 relative).  The figure is
each Jacobian column's relative 2-norm error over the samples.  The gimbal angle over 0.15 s from
the steady orbit, the six parameters the gimbal fit frees, the fit's tolerance scale.
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sgcmg_jax as sj

NAMES = ("friction.sigma0", "friction.sigma1", "friction.F_S", "friction.F_C", "friction.omega_s", "bearing.preload")
TS = jnp.linspace(0.0, 0.15, 151)
BASE = sj.paper_params()
U0 = jnp.log(jnp.array([float(sj.params_to_dict(BASE)[n]) for n in NAMES]))


def _theta(u, rpm, rtol, adjoint):
    p = sj.set_params(BASE, dict(zip(NAMES, jnp.exp(u))))
    inputs = sj.Inputs.constant(rpm)
    y0 = sj.steady_initial_state(p, inputs)
    tr = sj.simulate(
        p, inputs, TS, y0=y0, rtol=rtol, atol=rtol, adjoint=adjoint, tolerance_scale=sj.GIMBAL_TOLERANCE_SCALE
    )
    return tr.theta


# the converged solve, the speed an argument: one program for every speed the tests use
_converged = jax.jit(lambda u, rpm: _theta(u, rpm, 1e-12, None))
_REF: dict[float, np.ndarray] = {}


def _reference(rpm: float) -> np.ndarray:
    if rpm not in _REF:
        h = 1e-4
        f = lambda u: np.asarray(_converged(u, rpm))  # noqa: E731
        _REF[rpm] = np.stack([(f(U0.at[j].add(h)) - f(U0.at[j].add(-h))) / (2 * h) for j in range(len(NAMES))], axis=1)
    return _REF[rpm]


_CONTROLLED: dict[float, tuple[np.ndarray, np.ndarray]] = {}


def _controlled_solve(rtol: float) -> tuple[np.ndarray, np.ndarray]:
    """(the error-controlled Jacobian, the primal of that differentiated solve) at 4500 rpm, from
    one program (computed once per rtol for the tests below)."""
    if rtol not in _CONTROLLED:

        def th(u):
            y = _theta(u, 4500.0, rtol, sj.ErrorControlledForward())
            return y, y  # (the output differentiated, the primal as aux): one solve

        jac, primal = jax.jit(jax.jacfwd(th, has_aux=True))(U0)
        _CONTROLLED[rtol] = (np.asarray(jac), np.asarray(primal))
    return _CONTROLLED[rtol]


def _controlled(rtol: float) -> np.ndarray:
    return _controlled_solve(rtol)[0]


def _column_errors(jac, ref) -> np.ndarray:
    return np.linalg.norm(np.asarray(jac) - ref, axis=0) / np.linalg.norm(ref, axis=0)


@pytest.mark.parametrize("rtol", [1e-6, 1e-8])
def test_error_controlled_columns_are_within_1e_3_of_converged_differences(rtol):
    ref = _reference(4500.0)
    jac, th = _controlled_solve(rtol)
    err = _column_errors(jac, ref)
    assert np.all(err < 1e-3), dict(zip(NAMES, err))
    # the primal of the differentiated solve is the solution too (its steps are the joint system's)
    th_ref = np.asarray(_converged(U0, 4500.0))
    assert float(np.max(np.abs(th - th_ref))) < 1e3 * rtol * float(np.max(np.abs(th_ref)))


def test_error_control_is_what_holds_the_columns_at_a_loose_tolerance():
    # the same solve differentiated through the primal's steps (ForwardMode): at rtol 1e-6 the
    # weakest column (the preload's) is off by far more than the controlled one
    ref = _reference(4500.0)
    free = jax.jit(jax.jacfwd(lambda u: _theta(u, 4500.0, 1e-6, diffrax.ForwardMode())))(U0)
    e_free, e_ctrl = _column_errors(free, ref).max(), _column_errors(_controlled(1e-6), ref).max()
    assert e_ctrl < 1e-3 and e_free > 10 * e_ctrl, (e_free, e_ctrl)


def test_one_direction_and_batched_primals_give_the_same_columns():
    # jax.jvp (one column, the rule unbatched), vmap over two speeds outside jacfwd (the fit's
    # layout: every column at once per lane) and jacfwd outside vmap (a solve per lane and column)
    rpms = jnp.array([4500.0, 5000.0])
    refs = [_reference(float(r)) for r in rpms]
    adj = sj.ErrorControlledForward()
    _, col = jax.jvp(lambda u: _theta(u, 4500.0, 1e-7, adj), (U0,), (jnp.eye(6)[2],))
    assert _column_errors(col[:, None], refs[0][:, 2:3])[0] < 1e-3
    outer = jax.jit(jax.vmap(jax.jacfwd(lambda u, r: _theta(u, r, 1e-7, adj)), in_axes=(None, 0)))(U0, rpms)
    inner = jax.jit(jax.jacfwd(lambda u: jax.vmap(lambda r: _theta(u, r, 1e-7, adj))(rpms)))(U0)
    for k in range(2):
        assert np.all(_column_errors(outer[k], refs[k]) < 1e-3)
        assert np.all(_column_errors(inner[k], refs[k]) < 1e-3)


def test_error_controlled_needs_adaptive_steps():
    with pytest.raises(ValueError, match="adaptive"):
        sj.simulate(BASE, sj.Inputs.constant(), TS, adjoint=sj.ErrorControlledForward(), adaptive=False, dt0=1e-5)
