"""The optimiser of a design study: L-BFGS on the bounded variables, and the rounding of whole-number ones.

``optimise`` minimises a ``Study``'s (or a ``FunctionStudy``'s) objective over its variables in the
transformed space of ``identification.ParameterTransform`` (every trial design inside the bounds);
``round_integers`` re-simulates the whole numbers next to a relaxed integer variable (the number of
balls ``Z``) and keeps the better.  ``FunctionStudy`` is a study of any differentiable function of
the parameters (no simulation).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

import identification as idn
import sgcmg_jax as sj

from ._objective import DesignError
from ._ruggedness import path_ruggedness
from ._study import DRIVE_VARIABLES, Drive, Evaluation, Study, Variable, _DesignNames, resolve_variable


@dataclasses.dataclass
class OptimResult:
    """What ``optimise`` did.

    Attributes:
        start: the ``Evaluation`` of the start design.
        optimum: the ``Evaluation`` of the last accepted iterate.
        history: the accepted iterates: dicts of iteration, objective, values, evaluations so far
            (and, after the start, the step length taken and ``slope_start`` / ``slope_end``: the
            derivative along the step at its start and at its end times the step, g . du, deg/s).
        converged: whether the convergence test was met.
        message: why it stopped.
        iterations: iterations done.
        evaluations: value-and-gradient evaluations made.
        seconds: wall time (s).
        ruggedness: how rugged the objective was along the path (``path_ruggedness`` of the history at
            the study's solver rtol: steps whose end derivatives disagree in sign with the change
            achieved, and the mismatch; steps below the solver's noise apart).
    """

    start: Evaluation
    optimum: Evaluation
    history: list[dict[str, Any]]
    converged: bool
    message: str
    iterations: int
    evaluations: int
    seconds: float
    ruggedness: dict[str, Any] = dataclasses.field(default_factory=dict)


@functools.cache
def _lbfgs_update(memory: int):
    # jitted once per memory size: the eager update dispatches dozens of small operations per call
    return jax.jit(optax.scale_by_lbfgs(memory_size=memory).update)


def optimise(
    study: Study | FunctionStudy,
    *,
    max_iterations: int = 30,
    rtol: float = 1e-5,
    memory: int = 10,
    max_step: float = 1.0,
    max_backtracks: int = 12,
    callback: Callable[[dict[str, Any]], None] | None = None,
) -> OptimResult:
    """Minimise the study's objective over its bounded variables with L-BFGS.

    On the transformed variables u (``identification.ParameterTransform``): the direction
    ``d = -H^-1 g`` from optax's ``scale_by_lbfgs`` (memory ``memory``), clipped to at most
    ``max_step`` in any u (a unit of u moves a variable by a good part of its log range), then a
    backtracking (Armijo) line search that halves the step until ``J(u + s d) <= J(u) + 1e-4 s g.d``;
    every trial is one value-and-gradient evaluation, and the accepted trial's gradient starts the
    next iteration.  A trial whose solve fails counts as J = inf (backs off).  Stops when the
    decrease the quadratic model predicts, ``-g.d / 2``, or the decrease achieved in an iteration
    falls below ``rtol`` times J (converged), after ``max_iterations``, or when the line search
    finds no decrease (a kink or the solver's noise floor: not converged).  Along the way it records how
    rugged the objective was at the scale of its steps (``OptimResult.ruggedness``, ``path_ruggedness``).

    Args:
        study: a ``Study`` or ``FunctionStudy``.
        max_iterations: most L-BFGS iterations (default 30).
        rtol: the convergence test's fraction of J (default 1e-5).
        memory: the number of past steps L-BFGS keeps (default 10).
        max_step: the largest step in any u (default 1).
        max_backtracks: most halvings of the step in one line search (default 12).
        callback: ``callback(event)`` is called after every evaluation (a progress bar); ``event`` is a
            dict (kind "evaluation" or "iteration", objective, best, iteration).  Default none.

    Returns:
        The ``OptimResult``.

    Raises:
        DesignError: the start design does not simulate (solver failure or non-finite state).
    """
    t0 = time.perf_counter()
    direction = optax.scale_by_lbfgs(memory_size=memory)
    update = _lbfgs_update(memory)
    u = jnp.asarray(study.u_of(study.start_values()))
    ev, g = study.evaluate_u(u)
    n_eval = 1
    if not ev.ok or not np.isfinite(ev.objective):
        raise DesignError(
            "the start design does not simulate (solver failure or non-finite state). Fix: raise "
            "simulation.max_steps, loosen rtol, or change the start"
        )
    start = ev
    history = [dict(iteration=0, objective=ev.objective, values=ev.values, evaluations=n_eval)]
    state = direction.init(u)
    converged, message, it = False, "max_iterations reached", 0
    emit = callback or (lambda e: None)
    emit(dict(kind="evaluation", objective=ev.objective, best=ev.objective, iteration=0))
    for it in range(1, max_iterations + 1):
        p, state = update(jnp.asarray(g), state, u)
        d = -np.asarray(p)
        slope = float(g @ d)
        if not slope < 0:  # not a descent direction (curvature lost at a kink): steepest descent
            d, slope = -g, -float(g @ g)
        scale = max_step / max(float(np.max(np.abs(d))), 1e-300)
        if scale < 1.0:
            d, slope = d * scale, slope * scale
        predicted = -0.5 * slope
        # the line search stays ours: a trial is a host-side evaluation that may fail (ok False: backs
        # off) and is reported to the callback; optax's line searches call a traced value function
        s, accepted = 1.0, None
        for _ in range(max_backtracks):
            trial, g_trial = study.evaluate_u(np.asarray(u) + s * d)
            n_eval += 1
            emit(dict(kind="evaluation", objective=trial.objective, best=ev.objective, iteration=it))
            if trial.ok and np.isfinite(trial.objective) and trial.objective <= ev.objective + 1e-4 * s * slope:
                accepted = (trial, g_trial)
                break
            s *= 0.5
        if accepted is None:
            message = "line search found no decrease (kink or solver noise floor)"
            it -= 1
            break
        decrease = ev.objective - accepted[0].objective
        du = s * d
        u = jnp.asarray(np.asarray(u) + du)
        slope_start = float(np.asarray(g) @ du)
        ev, g = accepted
        history.append(
            dict(
                iteration=it,
                objective=ev.objective,
                values=ev.values,
                evaluations=n_eval,
                step=s,
                slope_start=slope_start,
                slope_end=float(np.asarray(g) @ du),
            )
        )
        emit(dict(kind="iteration", objective=ev.objective, best=ev.objective, iteration=it))
        if (s == 1.0 and predicted <= rtol * abs(ev.objective)) or decrease <= rtol * abs(ev.objective):
            converged, message = True, "converged (predicted or achieved decrease below rtol x J)"
            break
    seconds = time.perf_counter() - t0
    sim = getattr(study, "sim", None)  # a closed-form FunctionStudy has no solver: the default resolution
    rug = path_ruggedness(history, sim.rtol) if sim is not None else path_ruggedness(history)
    return OptimResult(start, ev, history, converged, message, it, n_eval, seconds, rug)


def round_integers(study: Study | FunctionStudy, values: Mapping[str, float]) -> dict[str, Any]:
    """Re-simulate the whole-number neighbours of the integer variables and keep the best.

    The neighbours are floor and ceil, inside the bounds; the others stay at ``values``.  With no
    integer variable the design itself is re-simulated (one candidate).

    Args:
        study: a ``Study`` or ``FunctionStudy``.
        values: the design, {variable name: value}, e.g. ``OptimResult.optimum.values``.

    Returns:
        ``{"values", "objective", "candidates": [{"values", "objective", "ok"}], "evaluation"}``: the
        best candidate's values, objective (deg/s) and ``Evaluation``, and every candidate tried.
    """
    ints = [v for v in study.variables if v.integer]
    options = []
    for v in ints:
        x = float(values[v.name])
        near = sorted(
            {
                min(max(math.floor(x), math.ceil(v.lo)), math.floor(v.hi)),
                max(min(math.ceil(x), math.floor(v.hi)), math.ceil(v.lo)),
            }
        )
        options.append([(v.name, float(n)) for n in near])
    candidates = []
    best: tuple[float, dict[str, float], Evaluation] | None = None
    for combo in itertools.product(*options):
        vals = {**{k: float(x) for k, x in values.items()}, **dict(combo)}
        ev = study.evaluate(vals)
        candidates.append(dict(values=vals, objective=ev.objective, ok=ev.ok))
        if best is None or ev.objective < best[0]:
            best = (ev.objective, vals, ev)
    assert best is not None
    return dict(values=best[1], objective=best[0], candidates=candidates, evaluation=best[2])


class FunctionStudy:
    """A design study whose objective is a closed-form JAX function ``fun(params) -> J``.

    ``fun`` is a function of the parameter PyTree (no simulation: ``synchronous_amplitude``, whirl
    frequencies, stiffness), over bounded parameters, through the same transform layer and the same
    ``optimise``.

    Args:
        fun: ``fun(params) -> J``, a scalar, traceable by JAX.
        variables: ``Variable`` s naming parameters (drive settings need a simulation: ``Study``).
        params: the base design (default ``sgcmg_jax.paper_params()``).

    Raises:
        DesignError: a drive setting as variable, bounds not 0 < lo < hi, or bounds that exclude the
            start.
    """

    def __init__(self, fun: Callable[[sj.SGCMGParams], Any], variables: Sequence[Variable], *, params=None):
        self.params = sj.paper_params() if params is None else params
        self.drive = Drive()
        self.variables = [dataclasses.replace(v, name=resolve_variable(v.name)) for v in variables]
        for v in self.variables:
            if v.name in DRIVE_VARIABLES:
                raise DesignError(
                    f"{v.name} is a drive setting: a closed-form objective of the parameters cannot see it"
                )
            if not (0 < v.lo < v.hi):
                raise DesignError(f"bounds of {v.name} must satisfy 0 < lo < hi, got ({v.lo}, {v.hi})")
            x = float(sj.get_param(self.params, v.name)) if v.start is None else v.start
            if not v.lo < x < v.hi:
                raise DesignError(f"bounds ({v.lo:g}, {v.hi:g}) of {v.name} exclude its start {x:g}")
        self.names = [v.name for v in self.variables]
        self.transform = idn.ParameterTransform(
            self.names, {v.name: (v.lo, v.hi) for v in self.variables}, space=_DesignNames()
        )
        names = tuple(self.names)
        self._vg = jax.jit(jax.value_and_grad(lambda x, p: fun(sj.set_params(p, dict(zip(names, x))))))
        self.evaluations = 0

    start_values = Study.start_values
    _base_value = Study._base_value
    values_of = Study.values_of
    u_of = Study.u_of
    evaluate_u = Study.evaluate_u

    def evaluate(self, values: Mapping[str, float]) -> Evaluation:
        x = jnp.asarray([float(values[n]) for n in self.names])
        j, g = self._vg(x, self.params)
        self.evaluations += 1
        ok = bool(np.isfinite(float(j)))
        vals = {n: float(v) for n, v in zip(self.names, np.asarray(x))}
        return Evaluation(vals, float(j), np.asarray(g), np.zeros(0), np.zeros((0, 0)), ok)
