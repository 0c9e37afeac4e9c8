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

from ._errors import FitSpecError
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
        self.evaluations = 0  # Jacobian evaluations: optimistix linearises once per step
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
            self.evaluations += 1
            stop, result = self._term(y, st, args)
            if bool(stop):
                converged = bool(result == optx.RESULTS.successful)
                break
        return np.asarray(y), float(st.search_state.step_size), done, converged


def _restore(template, saved):
    """An optax state rebuilt from the plain lists of its leaves (``_saved``), in ``template``'s
    tree structure and dtypes: float64 lists read back from JSON are bit-identical, so a resumed
    fit continues on the same path."""
    if saved is None:
        return template
    leaves, tdef = jax.tree_util.tree_flatten(template)
    if len(saved) != len(leaves):
        raise FitSpecError(
            f"checkpointed optimiser state has {len(saved)} parts, this optimiser {len(leaves)}: the "
            "checkpoint belongs to other settings; delete it or drop --resume"
        )
    return jax.tree_util.tree_unflatten(tdef, [jnp.asarray(x, dtype=leaf.dtype) for x, leaf in zip(saved, leaves)])


def _saved(state) -> list:
    return [np.asarray(x).tolist() for x in jax.tree_util.tree_leaves(state)]


class LBFGSRunner:
    """optax L-BFGS with its zoom line search (strong Wolfe conditions) on the fit's cost.

    The cost is that of Levenberg-Marquardt, f(u) = 1/2 sum (a r_i(u))^2 over the same residuals,
    transformed parameters and stages (a: the stage's normaliser, so f = 1/2 at the start), its
    gradient by reverse mode through diffrax (``RecursiveCheckpointAdjoint``): one backward pass
    for all free parameters and nuisances, where LM's forward-mode Jacobian carries one tangent
    per unknown.  One iteration: the direction -H^-1 g from the last ``lbfgs_memory`` steps, then
    the line search, each of whose trials is one value-and-gradient evaluation (the accepted
    trial's gradient starts the next iteration).  Converged when g^T H^-1 g / 2, the decrease the
    quadratic model still predicts, is below ``lbfgs_rtol`` times the cost, in an iteration whose
    line search accepted at least half the quasi-Newton step with a sufficient decrease (after a
    run of backtracked short steps H^-1 is small too, and so is the prediction: without this
    guard L-BFGS stopped the gimbal benchmark's increments stage at 44 % of its start cost, after
    15 iterations and 106 evaluations).

    The solver state (memory, last value and gradient, line-search step) is checkpointed as the
    plain lists of its leaves, so a resumed fit continues on the same path.  ``evaluations``
    counts value-and-gradient evaluations done by this runner.
    """

    forward = False  # a reverse-mode gradient: diffrax's ForwardMode adjoint cannot be reversed
    initial_state = None

    def __init__(self, problem: Problem):
        o = problem.options
        self.problem = problem
        self.rtol = o.lbfgs_rtol
        self.evaluations = 0
        # optax.lbfgs() is this chain (with scale(-1) between); kept apart so that the direction,
        # and with it the predicted decrease, is at hand.  Initial guess 1: the quasi-Newton step
        # is the natural first trial (optax's advice for L-BFGS).  Hager and Zhang's approximate
        # Wolfe test accepts a step that raises the cost by up to approx_dec_rtol of it (optax's
        # default 1e-6 let a fit climb by that much at its floor); lbfgs_rtol keeps it within the
        # convergence test's own tolerance.
        direction = optax.scale_by_lbfgs(memory_size=o.lbfgs_memory)
        search = optax.scale_by_zoom_linesearch(
            max_linesearch_steps=20, initial_guess_strategy="one", approx_dec_rtol=o.lbfgs_rtol
        )
        residuals = problem.residuals_u

        def cost(u, a):
            return 0.5 * jnp.sum((residuals(u) * a) ** 2)

        def init(u):
            return direction.init(u), search.init(u)

        def step(u, state, a):
            # the value and gradient at u: the line search's accepted trial, stored in its state
            value, grad = state[1].value, state[1].grad
            p_grad, s_dir = direction.update(grad, state[0], u)
            d = -jnp.asarray(p_grad)  # u is one flat array, so are the updates
            upd, s_ls = search.update(d, state[1], u, value=value, grad=grad, value_fn=lambda v: cost(v, a))
            get = lambda name: jnp.asarray(optax.tree.get(s_ls, name))  # noqa: E731
            # the quadratic model is trusted only where the line search took (nearly) its full
            # step with a sufficient decrease: after backtracking to tiny steps the L-BFGS memory
            # holds tiny steps, H^-1 shrinks, and the predicted decrease with it
            trusted = (get("learning_rate") >= 0.5) & (get("decrease_error") <= 0)
            predicted = jnp.where(trusted, -0.5 * jnp.vdot(jnp.asarray(grad), d), jnp.inf)
            return u + jnp.asarray(upd), (s_dir, s_ls), value, predicted, get("num_linesearch_steps")

        # a fresh state's first value and gradient come from their own program, not from a branch
        # of the step's: one reverse-mode program fewer in the step to compile
        self._value_and_grad = jax.jit(jax.value_and_grad(cost))
        self._step = jax.jit(step)
        self._init = jax.jit(init)

    def value_and_grad(self, u) -> tuple[float, np.ndarray]:
        """The cost f(u) = 1/2 sum (a r_i(u))^2 and its reverse-mode gradient, as the runner uses them."""
        v, g = self._value_and_grad(jnp.asarray(u), jnp.asarray(self.problem.normaliser))
        return float(v), np.asarray(g)

    def chunk(self, u0: np.ndarray, saved_state, steps: int):
        a = jnp.asarray(self.problem.normaliser)
        u = jnp.asarray(u0)
        state = _restore(self._init(u), saved_state)
        if not np.isfinite(float(state[1].value)):  # fresh: no line search has run yet
            value, grad = self._value_and_grad(u, a)
            self.evaluations += 1
            state = (state[0], state[1]._replace(value=value, grad=grad))
        converged, done = False, 0
        for _ in range(steps):
            u, state, value, predicted, trials = self._step(u, state, a)
            self.evaluations += int(trials)
            done += 1
            if float(predicted) <= self.rtol * float(value):
                converged = True
                break
        return np.asarray(u), _saved(state), done, converged


class AdamRunner:
    """optax Adam on the same cost, with its state checkpointed as plain lists.

    For stochastic or mini-batched objectives; on a deterministic fit L-BFGS or LM converge in
    far fewer gradient evaluations (``FitOptions.adam_final_learning_rate`` says why).  With
    ``adam_final_learning_rate`` the step size decays exponentially from ``adam_learning_rate``
    to it over ``max_iterations`` steps (the step count is in the checkpointed state).
    ``evaluations`` counts value-and-gradient evaluations (one per step).
    """

    forward = False  # a reverse-mode gradient: diffrax's ForwardMode adjoint cannot be reversed
    initial_state = None

    def __init__(self, problem: Problem):
        o = problem.options
        self.problem = problem
        self.evaluations = 0
        lr = o.adam_learning_rate
        if o.adam_final_learning_rate is not None:
            lr = optax.exponential_decay(
                lr,
                transition_steps=1,
                decay_rate=(o.adam_final_learning_rate / lr) ** (1.0 / o.max_iterations),
                end_value=o.adam_final_learning_rate,
            )
        self.opt = optax.adam(lr)
        self._vg = jax.jit(jax.value_and_grad(lambda u, a: 0.5 * jnp.sum((problem.residuals_u(u) * a) ** 2)))
        self._upd = jax.jit(lambda g, s, u: self.opt.update(g, s, u))

    def chunk(self, u0: np.ndarray, saved_state, steps: int):
        a = jnp.asarray(self.problem.normaliser)
        u = jnp.asarray(u0)
        state = _restore(self.opt.init(u), saved_state)
        prev = None
        converged = False
        done = 0
        for _ in range(steps):
            done += 1
            val, g = self._vg(u, a)
            self.evaluations += 1
            upd, state = self._upd(g, state, u)
            u = optax.apply_updates(u, upd)
            if prev is not None and abs(prev - float(val)) <= self.problem.options.lm_rtol * abs(float(val)):
                converged = True
                break
            prev = float(val)
        return np.asarray(u), _saved(state), done, converged


RUNNERS: dict[str, type[LMRunner] | type[LBFGSRunner] | type[AdamRunner]] = {
    "lm": LMRunner,
    "lbfgs": LBFGSRunner,
    "adam": AdamRunner,
}
