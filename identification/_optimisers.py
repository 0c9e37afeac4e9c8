"""The optimisers of a fit, driven chunk by chunk so that a fit can checkpoint and resume.

Each runner takes a ``Problem`` and offers ``chunk(u, solver_state, steps) -> (u, solver_state,
iterations done, converged)``, its solver state JSON-serialisable, so that a resumed fit continues
on the same path.  ``RUNNERS`` maps ``FitOptions.method`` to its runner.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import optimistix as optx

from ._problem import Problem


class LMRunner:
    """optimistix Levenberg-Marquardt driven step by step, so that a fit can checkpoint.

    A chunk re-initialises the solver at the last accepted point with the saved trust-region step
    size (its damping); an uninterrupted fit runs the same chunks, so a resumed fit follows the
    same path to the same answer.
    """

    forward = True  # Gauss-Newton Jacobians by forward-mode sensitivities
    initial_state = 1.0  # optimistix's initial trust-region step size

    def __init__(self, problem: Problem):
        o = problem.options
        self.problem = problem
        self.solver = optx.LevenbergMarquardt(rtol=o.lm_rtol, atol=o.lm_atol)
        fn = problem.lm_fn_aux
        n = problem.n_residuals
        f_struct = jax.ShapeDtypeStruct((n,), jnp.float64)
        solver = self.solver
        self._init = eqx.filter_jit(lambda y, a: solver.init(fn, y, a, {}, f_struct, None, frozenset()))
        self._step = eqx.filter_jit(lambda y, st, a: solver.step(fn, y, a, {}, st, frozenset()))
        self._term = eqx.filter_jit(lambda y, st, a: solver.terminate(fn, y, a, {}, st, frozenset()))

    def chunk(self, u0: np.ndarray, step_size: float, steps: int):
        args = jnp.asarray(self.problem.normaliser)
        y = jnp.asarray(u0)
        st = self._init(y, args)
        st = eqx.tree_at(lambda s: s.search_state.step_size, st, jnp.asarray(step_size, jnp.float64))
        done, converged = 0, False
        for _ in range(steps):
            y, st, _ = self._step(y, st, args)
            done += 1
            stop, result = self._term(y, st, args)
            if bool(stop):
                converged = bool(result == optx.RESULTS.successful)
                break
        return np.asarray(y), float(st.search_state.step_size), done, converged


class AdamRunner:
    """optax Adam on the same cost, with its state checkpointed as plain lists."""

    forward = False  # a reverse-mode gradient: diffrax's ForwardMode adjoint cannot be reversed
    initial_state = None

    def __init__(self, problem: Problem):
        o = problem.options
        self.problem = problem
        self.opt = optax.adam(o.adam_learning_rate)
        self._vg = jax.jit(jax.value_and_grad(lambda u, a: 0.5 * jnp.sum((problem._residuals_u(u) * a) ** 2)))
        self._upd = jax.jit(lambda g, s, u: self.opt.update(g, s, u))

    def chunk(self, u0: np.ndarray, saved_state, steps: int):
        a = jnp.asarray(self.problem.normaliser)
        u = jnp.asarray(u0)
        state = self.opt.init(u)
        if saved_state is not None:
            leaves, tdef = jax.tree_util.tree_flatten(state)
            state = jax.tree_util.tree_unflatten(
                tdef, [jnp.asarray(x, dtype=leaf.dtype) for x, leaf in zip(saved_state, leaves)]
            )
        prev = None
        converged = False
        done = 0
        for _ in range(steps):
            done += 1
            val, g = self._vg(u, a)
            upd, state = self._upd(g, state, u)
            u = optax.apply_updates(u, upd)
            if prev is not None and abs(prev - float(val)) <= self.problem.options.lm_rtol * abs(float(val)):
                converged = True
                break
            prev = float(val)
        saved = [np.asarray(x).tolist() for x in jax.tree_util.tree_leaves(state)]
        return np.asarray(u), saved, done, converged


RUNNERS: dict[str, type[LMRunner] | type[AdamRunner]] = {"lm": LMRunner, "adam": AdamRunner}
