"""The optimisers of a fit, driven chunk by chunk so that a fit can checkpoint and resume.

Each runner is an ``AbstractRunner``: it takes a ``Problem`` and offers ``chunk(u, solver_state,
steps) -> (u, solver_state, iterations done, converged)``, its solver state JSON-serialisable, so
that a resumed fit continues on the same path.  ``RUNNERS`` maps ``FitOptions.method`` to its
runner.
"""

from __future__ import annotations

import abc
import functools
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import optimistix as optx

from .._errors import FitSpecError
from ._problem import Problem


# The solver's programs, module-level so that every runner of equal settings and shapes (the
# stages of a fit, a second fit, a profile's points) reuses them: the solver and the residual
# function are static (compared by value and by identity), the problem's data ride in ``args``.
@eqx.filter_jit
def _lm_init(solver, fn, y, args, n):
    return solver.init(fn, y, args, {}, jax.ShapeDtypeStruct((n,), jnp.float64), None, frozenset())


@eqx.filter_jit
def _lm_step(solver, fn, y, st, args):
    return solver.step(fn, y, args, {}, st, frozenset())


@eqx.filter_jit
def _lm_terminate(solver, fn, y, st, args):
    return solver.terminate(fn, y, args, {}, st, frozenset())


def _step_ready(st, saved=None):
    """``init``'s state with strong types (its counters are weak-typed integers, the step returns
    strong ones: the first chunk's step would be traced and compiled twice, ~17 s more for the
    bundled job), its arrays replaced by ``saved``'s where given (a checkpointed state).  The
    static half needs nothing: optimistix's step carries its input's over to its output."""
    arrays = eqx.filter(st, eqx.is_array)
    if saved is not None:
        arrays = _restore(arrays, saved)
    arrays = jax.tree_util.tree_map(lambda x: jnp.asarray(x, x.dtype), arrays)
    return eqx.combine(arrays, eqx.filter(st, eqx.is_array, inverse=True))


@eqx.filter_jit
def _gn_distance(st, dof):
    """The Gauss-Newton step's length in standard errors at the state's point: ||P r|| / s, P the
    projection onto the Jacobian's columns, s^2 = ||r||^2 / dof (invariant to the normaliser)."""
    r = st.f_info.residual
    jac = st.f_info.jac.as_matrix()
    delta, *_ = jnp.linalg.lstsq(jac, r)
    return jnp.linalg.norm(jac @ delta) / jnp.sqrt(jnp.sum(r**2) / dof), jnp.max(jnp.abs(r))


class AbstractRunner(abc.ABC):
    """What the fit driver (``_fit``) needs of an optimiser: the interface of every runner.

    Attributes:
        forward: whether the runner's stage problems simulate with forward-mode sensitivities
            (a Gauss-Newton Jacobian) rather than reverse mode (a gradient); a class attribute.
        initial_state: the solver state a fresh stage starts from (``chunk``'s ``saved``); a class
            attribute.
        problem: the ``Problem`` (or a problem-like object: the profile's) it minimises.
        evaluations: Jacobian (LM) or value-and-gradient (L-BFGS, Adam) evaluations so far.
    """

    forward: ClassVar[bool]
    initial_state: ClassVar[Any]

    def __init__(self, problem: Problem):
        self.problem = problem
        self.evaluations = 0

    def set_stopping(self, *, stall_rtol: float, converged_se: float | None, dof: int) -> None:  # noqa: B027
        """The stage's stopping tests that a runner applies within a chunk (Levenberg-Marquardt:
        a run of small decreases, a short Gauss-Newton step); a runner that tests per chunk only
        ignores them (the default)."""

    @abc.abstractmethod
    def chunk(self, u0: np.ndarray, saved, steps: int) -> tuple[np.ndarray, Any, int, bool]:
        """Up to ``steps`` iterations from ``u0`` and the solver state ``saved`` (``initial_state``
        or what the last chunk returned): (u, solver state, iterations done, converged)."""

    def residuals_and_jacobian(self, u) -> tuple[np.ndarray, np.ndarray] | None:
        """(residuals, Jacobian) at ``u`` from the runner's own last evaluation, unnormalised,
        where it has them at ``u``; None (the default) otherwise (the driver then evaluates)."""
        return None


class LMRunner(AbstractRunner):
    """optimistix Levenberg-Marquardt driven step by step, so that a fit can checkpoint.

    A chunk continues the solver state the last one returned (its arrays, JSON-serialisable: the
    checkpoint holds it), so chunking costs no step and a resumed fit follows the same path to the
    same answer; a fresh stage starts from a trust-region step size.  Within a chunk the stage also
    ends when ``stall_steps`` consecutive accepted steps each lowered the cost by less than
    ``stall_rtol`` of it (a flat floor that optimistix's step-size test does not see), or when the
    Gauss-Newton step is shorter than ``converged_se`` standard errors; the driver sets both.

    ``problem`` offers ``options``, ``model.failed_residual``, ``lm_fn_aux`` (optimistix's
    ``fn(y, args) -> (residuals, aux)``), ``lm_args()`` (its ``args``), ``n_residuals`` and
    ``normaliser``.
    """

    forward = True  # Gauss-Newton Jacobians by forward-mode sensitivities
    initial_state = 1.0  # optimistix's initial trust-region step size

    def __init__(self, problem: Problem, stall_rtol: float = 0.0, stall_steps: int = 2):
        super().__init__(problem)  # evaluations: Jacobians (optimistix linearises once per step)
        o = problem.options
        self.solver = optx.LevenbergMarquardt(rtol=o.lm_rtol, atol=o.lm_atol)
        self.stall_rtol, self.stall_steps = stall_rtol, stall_steps
        # the statistical stop (FitOptions.converged_se): off unless the driver sets both
        self.converged_se: float | None = None
        self.dof: int | None = None
        self.distance: float | None = None  # the last accepted point's, in standard errors
        self._last = None  # (y, solver state) after the last chunk

    def set_stopping(self, *, stall_rtol: float, converged_se: float | None, dof: int) -> None:
        """Within a chunk, end the stage after ``stall_steps`` accepted steps each lowering the cost
        by less than ``stall_rtol`` of it, or at a Gauss-Newton step shorter than ``converged_se``
        standard errors (``dof`` degrees of freedom; None: no such test)."""
        self.stall_rtol, self.converged_se, self.dof = stall_rtol, converged_se, dof

    def chunk(self, u0: np.ndarray, saved, steps: int):
        """``saved``: a trust-region step size (a fresh stage: the solver starts at ``u0``), or the
        whole solver state a chunk returned (its arrays as lists: the next chunk continues where
        the last stopped, with no step spent re-evaluating its point, on a resumed fit too)."""
        fn, solver = self.problem.lm_fn_aux, self.solver
        args = self.problem.lm_args()
        y = jnp.asarray(u0)
        st = _lm_init(solver, fn, y, args, self.problem.n_residuals)
        ref, stalled = None, 0
        if isinstance(saved, dict):
            st = _step_ready(st, saved["state"])
            ref, stalled = saved["stall"]
        else:
            st = eqx.tree_at(lambda s: s.search_state.step_size, st, jnp.asarray(saved, jnp.float64))
            st = _step_ready(st)
        # the stall test's costs are unnormalised (the normaliser: a number, or the profile's pair)
        a = abs(float(np.ravel(np.asarray(self.problem.normaliser))[0]))
        done, converged = 0, False
        st = _uncommitted(st)
        for _ in range(steps):
            y_new, st, _ = _lm_step(solver, fn, y, st, args)
            y_new, st = _uncommitted(y_new), _uncommitted(st)
            done += 1
            self.evaluations += 1
            moved = not bool(jnp.array_equal(y_new, y))
            y = y_new
            if moved and self.stall_rtol > 0:
                c = 0.5 * float(jnp.sum(st.f_info.residual**2)) / a**2
                stalled = stalled + 1 if ref is not None and ref - c <= self.stall_rtol * abs(c) else 0
                ref = c
            if moved and self.converged_se and self.dof:
                d, r_max = _gn_distance(st, self.dof)
                self.distance = float(d)
                # never at a point where a log's solve failed: its residuals are a constant huge
                # misfit with no Jacobian, which makes any step look short against them
                failed = float(r_max) >= 0.5 * self.problem.model.failed_residual * a
                if self.distance < self.converged_se and not failed:
                    converged = True
                    break
            stop, result = _lm_terminate(solver, fn, y, st, args)
            if bool(stop):
                converged = bool(result == optx.RESULTS.successful)
                break
            if stalled >= self.stall_steps:
                converged = True
                break
        if done:
            self._last = (y, st)
        return np.asarray(y), dict(state=_saved_arrays(st), stall=[ref, stalled]), done, converged

    def residuals_and_jacobian(self, u):
        """(residuals, Jacobian) at ``u`` from the solver's own last linearisation, undoing the
        normaliser, where ``u`` is the last chunk's answer (optimistix's first step evaluates
        the start, so after any step its state holds the accepted point's); else None."""
        if self._last is None or not np.array_equal(np.asarray(self._last[0]), np.asarray(u)):
            return None
        _, st = self._last
        a = float(self.problem.normaliser)
        return np.asarray(st.f_info.residual) / a, np.asarray(st.f_info.jac.as_matrix()) / a


def _uncommitted(tree):
    """``tree`` with its arrays as fresh host-made ones.  On several devices a step's outputs carry the
    logs' mesh as their sharding, its inputs from ``init`` do not, and jit compiles a program per
    input sharding: without this the step was traced and compiled twice (~22 s more on the bundled
    job).  The copy is the solver state, a Jacobian's size: nothing against a step's solves."""
    arrays, rest = eqx.partition(tree, eqx.is_array)
    arrays = jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)), arrays)
    return eqx.combine(arrays, rest)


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


def _saved_arrays(state) -> list:
    """The array leaves of a state holding other objects too (an optimistix state's operators)."""
    return _saved(eqx.filter(state, eqx.is_array))


def _cost(u, core, a):
    """f(u) = 1/2 sum (a r_i(u))^2: the cost L-BFGS and Adam minimise (LM's, a its normaliser)."""
    return 0.5 * jnp.sum((core.residuals_u(u) * a) ** 2)


@eqx.filter_jit
def _value_and_grad(core, u, a):
    return jax.value_and_grad(_cost)(u, core, a)


@functools.cache
def _lbfgs_parts(memory: int, rtol: float):
    """optax.lbfgs() is this chain (with scale(-1) between); kept apart so that the direction, and
    with it the predicted decrease, is at hand.  Initial guess 1: the quasi-Newton step is the
    natural first trial (optax's advice for L-BFGS).  Hager and Zhang's approximate Wolfe test
    accepts a step that raises the cost by up to approx_dec_rtol of it (optax's default 1e-6 let a
    fit climb by that much at its floor); lbfgs_rtol keeps it within the convergence test's own
    tolerance.  Cached: the same transformation objects, so the compiled step is found again."""
    direction = optax.scale_by_lbfgs(memory_size=memory)
    search = optax.scale_by_zoom_linesearch(max_linesearch_steps=20, initial_guess_strategy="one", approx_dec_rtol=rtol)
    return direction, search


@eqx.filter_jit
def _lbfgs_init(memory, rtol, u):
    direction, search = _lbfgs_parts(memory, rtol)
    return direction.init(u), search.init(u)


@eqx.filter_jit
def _lbfgs_step(memory, rtol, core, u, state, a):
    direction, search = _lbfgs_parts(memory, rtol)
    # the value and gradient at u: the line search's accepted trial, stored in its state
    value, grad = state[1].value, state[1].grad
    p_grad, s_dir = direction.update(grad, state[0], u)
    d = -jnp.asarray(p_grad)  # u is one flat array, so are the updates
    upd, s_ls = search.update(d, state[1], u, value=value, grad=grad, value_fn=lambda v: _cost(v, core, a))
    get = lambda name: jnp.asarray(optax.tree.get(s_ls, name))  # noqa: E731
    # the quadratic model is trusted only where the line search took (nearly) its full step with
    # a sufficient decrease: after backtracking to tiny steps the L-BFGS memory holds tiny steps,
    # H^-1 shrinks, and the predicted decrease with it
    trusted = (get("learning_rate") >= 0.5) & (get("decrease_error") <= 0)
    predicted = jnp.where(trusted, -0.5 * jnp.vdot(jnp.asarray(grad), d), jnp.inf)
    return u + jnp.asarray(upd), (s_dir, s_ls), value, predicted, get("num_linesearch_steps")


class LBFGSRunner(AbstractRunner):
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
    counts value-and-gradient evaluations done by this runner.  The programs are module-level
    (``_lbfgs_step``, ``_value_and_grad``): every stage and fit of equal settings reuses them.
    """

    forward = False  # a reverse-mode gradient: diffrax's ForwardMode adjoint cannot be reversed
    initial_state = None

    def __init__(self, problem: Problem):
        super().__init__(problem)
        o = problem.options
        self.rtol = o.lbfgs_rtol
        self.memory = o.lbfgs_memory

    def value_and_grad(self, u) -> tuple[float, np.ndarray]:
        """The cost f(u) = 1/2 sum (a r_i(u))^2 and its reverse-mode gradient, as the runner uses them."""
        v, g = _value_and_grad(self.problem.core, jnp.asarray(u), jnp.asarray(self.problem.normaliser))
        return float(v), np.asarray(g)

    def chunk(self, u0: np.ndarray, saved_state, steps: int):
        core, a = self.problem.core, jnp.asarray(self.problem.normaliser)
        u = jnp.asarray(u0)
        state: Any = _restore(_lbfgs_init(self.memory, self.rtol, u), saved_state)
        if not np.isfinite(float(state[1].value)):  # fresh: no line search has run yet
            value, grad = _value_and_grad(core, u, a)
            self.evaluations += 1
            state = (state[0], state[1]._replace(value=value, grad=grad))
        converged, done = False, 0
        for _ in range(steps):
            u, state, value, predicted, trials = _lbfgs_step(self.memory, self.rtol, core, u, state, a)
            self.evaluations += int(trials)
            done += 1
            if float(predicted) <= self.rtol * float(value):
                converged = True
                break
        return np.asarray(u), _saved(state), done, converged


@functools.cache
def _adam(lr: float, final: float | None, n: int):
    if final is None:
        return optax.adam(lr)
    return optax.adam(
        optax.exponential_decay(lr, transition_steps=1, decay_rate=(final / lr) ** (1.0 / n), end_value=final)
    )


@eqx.filter_jit
def _adam_update(settings, g, s, u):
    return _adam(*settings).update(g, s, u)


class AdamRunner(AbstractRunner):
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
        super().__init__(problem)
        o = problem.options
        self.settings = (o.adam_learning_rate, o.adam_final_learning_rate, o.max_iterations)
        self.opt = _adam(*self.settings)

    def chunk(self, u0: np.ndarray, saved_state, steps: int):
        core, a = self.problem.core, jnp.asarray(self.problem.normaliser)
        u = jnp.asarray(u0)
        state = _restore(self.opt.init(u), saved_state)
        prev = None
        converged = False
        done = 0
        for _ in range(steps):
            done += 1
            val, g = _value_and_grad(core, u, a)
            self.evaluations += 1
            upd, state = _adam_update(self.settings, g, state, u)
            u = optax.apply_updates(u, upd)
            if prev is not None and abs(prev - float(val)) <= self.problem.options.lm_rtol * abs(float(val)):
                converged = True
                break
            prev = float(val)
        return np.asarray(u), _saved(state), done, converged


RUNNERS: dict[str, type[AbstractRunner]] = {
    "lm": LMRunner,
    "lbfgs": LBFGSRunner,
    "adam": AdamRunner,
}
