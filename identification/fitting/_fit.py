"""The fit driver: stages, chunks, checkpoints and resume, and the result (``fit``, ``multistart``).

A fit runs the model plug-in's stages in order (a homotopy: for the gimbal, angle increments first,
then the angle itself), each in chunks of ``FitOptions.checkpoint_every`` iterations.  After each
chunk the whole state (``FitState``) is written atomically, so a killed fit resumes on the same
path to the same answer.  The error bars come from the last stage (``_uncertainty``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import sgcmg_jax as sj

from .._errors import FitSpecError
from .._options import FitOptions
from ..models import FitModel, model_for_logs
from ._curvature import curvature_check
from ._diagnostics import residual_diagnostics
from ._information import fit_crlb
from ._intervals import _T95, interval_report, transformed_wald
from ._optimisers import RUNNERS
from ._problem import Problem
from ._result import FitResult, log_fits
from ._uncertainty import uncertainty

# Default search box: a factor DEFAULT_RANGE either side of the start (a ratio parameter such as
# F_C / F_S and a signed one need none).  It keeps a wild Gauss-Newton step from producing a
# machine that cannot be simulated; a result at the edge of the box is flagged.
DEFAULT_RANGE = 30.0


@dataclasses.dataclass
class FitState:
    """Everything a resumed fit needs, as written to the checkpoint (JSON).

    u: the unconstrained variables (physical, then nuisances).  stage: index into the plug-in's
    stages; stage_iterations / iterations: done in this stage / in all.  history: the cost after
    each chunk (the first entry of each stage: its start); history_iterations, history_stages: the
    iterations done and the stage's kind at each entry (the plots' x axis and stage boundaries; the
    cost jumps where the stage, so the residual kind, changes).  normaliser: the residual scale of the
    stage (start cost O(1)); solver_state: the runner's (LM: its whole state's arrays and its stall test).
    evaluations: the runners' Jacobian or gradient evaluations so far.
    """

    names: list[str]
    method: str
    u: list[float]
    stage: int = 0
    stage_iterations: int = 0
    iterations: int = 0
    history: list[float] = dataclasses.field(default_factory=list)
    history_iterations: list[int] = dataclasses.field(default_factory=list)
    history_stages: list[str] = dataclasses.field(default_factory=list)
    normaliser: float | None = None
    solver_state: Any = None
    converged: bool = False
    evaluations: int = 0

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, doc: Mapping, path) -> FitState:
        fields = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(doc, Mapping) or set(doc) != fields:
            raise FitSpecError(
                f"checkpoint {path} is not a checkpoint of this version of the fitter; delete it or drop --resume"
            )
        return cls(**doc)


def _load_checkpoint(path, names, method) -> FitState | None:
    if path is None or not os.path.exists(path):
        return None
    with open(path, encoding="utf-8") as fh:
        try:
            doc = json.load(fh)
        except json.JSONDecodeError:
            raise FitSpecError(f"checkpoint {path} is not valid JSON; delete it or drop --resume") from None
    state = FitState.from_json(doc, path)
    if state.names != names or state.method != method:
        raise FitSpecError(
            f"checkpoint {path} belongs to another fit (free parameters or method differ); delete it or drop --resume"
        )
    return state


def _save(path, state: FitState) -> None:
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        sj.atomic_write_json(path, state.to_json())


def _progress_bar(options: FitOptions, initial: int):
    if not options.progress:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=options.max_iterations, initial=initial, desc="fit", unit="it", file=sys.stderr)


def _start_values(model: FitModel, base, names, start):
    vals = {n: float(model.get_param(base, n)) for n in names}
    for k, v in (start or {}).items():
        vals[model.resolve_name(k)] = float(v)
    return vals


def fit(
    logs: Sequence,
    free: Sequence[str] | None = None,
    *,
    base=None,
    start: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    options: FitOptions | None = None,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    model: FitModel | None = None,
    held_sources: Mapping[str, str] | None = None,
) -> FitResult:
    """Fit ``free`` parameters to ``logs``.

    Args:
        logs: the loaded logs (``GimbalLog`` or ``AxisLog``, one kind), e.g. from ``load_logs``.
        free: parameter names (default: the model's ``default_free``).
        base: parameters for everything not free (default: ``model.start_params``: the paper's set for
            the gimbal, an inverse-model guess from the logs for an axis).
        start: start values of free parameters, {name: value} in SI units (default: their values in
            ``base``).
        bounds: {name: (lo, hi)} search bounds, SI units.
        options: ``FitOptions`` (default ``FitOptions()``).
        checkpoint: a JSON file written atomically after every chunk of iterations (its folder is made
            if missing); default none.
        resume: with ``resume=True`` an existing checkpoint is continued (same chunking, so the same
            answer); default False.
        model: the model plug-in (``identification.models``); default: the one the logs call for
            (``SGCMGFitModel`` for gimbal logs, ``AxisFitModel("coulomb")`` for axis logs).
        held_sources: {name: where its value came from} for parameters held at their value in
            ``base``, recorded in the report (``FitResult.held``); names missing from it get
            ``model.value_source`` where ``base`` is None, "the base given to fit()" otherwise;
            entries of free names are ignored (default None).

    Returns:
        ``FitResult``: values, standard errors, intervals, identifiability, residual diagnostics,
        and the held parameters with their sources.

    Raises:
        FitSpecError: a fit that cannot be run as specified (unknown or doubly freed names, bounds that
            exclude the start, bad ``options``, mixed log kinds), naming the problem and the fix.
    """
    options = options or FitOptions()
    if not isinstance(options, FitOptions):
        raise FitSpecError(f"options must be an identification.FitOptions, got {type(options).__name__}")
    model = model_for_logs(logs) if model is None else model
    model.check_options(options)
    sources = {model.resolve_name(k): str(v) for k, v in (held_sources or {}).items()}
    started = base is None
    if base is None:
        base = model.start_params(logs, options)
    names = [model.resolve_name(n) for n in (model.default_free if free is None else free)]
    held = {
        n: sources.get(n) or (model.value_source(n) if started else "the base given to fit()")
        for n in model.params_to_dict(base)
        if n not in names
    }
    start_vals = _start_values(model, base, names, start)
    box = {
        n: (start_vals[n] / DEFAULT_RANGE, start_vals[n] * DEFAULT_RANGE)
        for n in names
        if n not in model.ratio_pairs and n not in model.signed
    }
    box.update({model.resolve_name(k): v for k, v in (bounds or {}).items()})
    scales = {n: abs(start_vals[n]) or 1.0 for n in names if n in model.signed}
    runner_type = RUNNERS[options.method]
    state = _load_checkpoint(checkpoint, names, options.method) if resume else None
    t_start = time.perf_counter()
    # one Problem per stage; the error bars come from the last stage's residuals, simulated in
    # forward mode (the covariance needs a Jacobian) whatever the optimiser
    stages = [
        Problem(logs, names, base, box, options, kind=kd, forward=runner_type.forward, model=model, scales=scales)
        for kd in model.stages
    ]
    problem = (
        stages[-1]
        if runner_type.forward
        else Problem(logs, names, base, box, options, kind=model.stages[-1], model=model, scales=scales)
    )
    t0 = time.perf_counter()
    if state is None:
        u_phys = stages[0].transform.to_unconstrained(start_vals, base)
        nuisance = problem.initial_nuisance(u_phys)
        state = FitState(names=names, method=options.method, u=np.concatenate([u_phys, nuisance]).tolist())
    setup_time = time.perf_counter() - t0
    bar = _progress_bar(options, state.iterations)
    u = np.asarray(state.u, dtype=np.float64)
    try:
        u = _run_stages(stages, state, u, runner_type, options, checkpoint, bar)
    finally:
        if bar is not None:
            bar.close()
    res = _result(problem, state, u, start_vals, t_start, setup_time)
    res.held_sources = held
    return res


STALL_ITERATIONS = 3
"""Iterations in a row over which the cost must stand still (less than the stage's stagnation rtol)
before the stage counts as converged by stagnation."""


def _run_stages(stages, state: FitState, u, runner_type, options, checkpoint, bar):
    while state.stage < len(stages):
        k = state.stage
        pr = stages[k]
        # the first stages get half the budget each; the last gets whatever is left
        budget = (
            options.max_iterations // 2
            if k < len(stages) - 1
            else options.max_iterations - (state.iterations - state.stage_iterations)
        )
        if state.normaliser is None:
            cost0 = pr.cost(u)
            state.normaliser = 1.0 / math.sqrt(2 * cost0) if cost0 > 0 else 1.0
            state.history.append(cost0)
            state.history_iterations.append(state.iterations)
            state.history_stages.append(pr.kind)
        pr.normaliser = state.normaliser
        final = k == len(stages) - 1
        stagnation_rtol = options.stagnation_rtol if final else options.homotopy_stagnation_rtol
        runner = runner_type(pr)
        # a run of accepted steps that each change the cost by less than the stage's test ends it
        # within a chunk (Levenberg-Marquardt; the others test per chunk and ignore this)
        runner.set_stopping(
            stall_rtol=stagnation_rtol,
            converged_se=options.converged_se if final else options.homotopy_converged_se,
            dof=pr.dof,
        )
        solver_state = runner_type.initial_state if state.solver_state is None else state.solver_state
        converged = False
        flat = 0  # iterations in a row over which the cost stood still (the stagnation test below)
        while not converged and state.stage_iterations < budget:
            steps = min(options.checkpoint_every, budget - state.stage_iterations)
            evaluated = runner.evaluations
            u, solver_state, done, converged = runner.chunk(u, solver_state, steps)
            state.evaluations += runner.evaluations - evaluated
            state.stage_iterations += done
            state.iterations += done
            # the cost from the optimiser's own last evaluation where it has one (no new solve)
            last = runner.residuals_and_jacobian(u)
            if last is not None:
                pr.remember_jacobian(u, *last)
            state.history.append(0.5 * float(np.sum(last[0] ** 2)) if last is not None else pr.cost(u))
            state.history_iterations.append(state.iterations)
            state.history_stages.append(pr.kind)
            # stagnation over STALL_ITERATIONS or more also ends the stage (LM keeps shrinking its
            # trust region on a flat floor without meeting its step-size test); fewer cannot tell a
            # floor from a rejected step (a 1-iteration fit whose step was rejected is not converged)
            before, after = state.history[-2], state.history[-1]
            flat = flat + done if before - after <= stagnation_rtol * abs(after) else 0
            if flat >= STALL_ITERATIONS:
                converged = True
            state.u, state.solver_state, state.converged = u.tolist(), solver_state, converged
            if bar is not None:
                bar.update(done)
                bar.set_postfix(stage=pr.kind, cost=f"{state.history[-1]:.4g}")
            _save(checkpoint, state)
        state.stage, state.stage_iterations, state.normaliser, state.solver_state = k + 1, 0, None, None
        _save(checkpoint, state)
    return u


def _result(problem: Problem, state: FitState, u, start_vals, t_start, setup_time) -> FitResult:
    unc = uncertainty(problem, u)
    p = problem.n_phys
    vals, se = unc["x"][:p], unc["se"][:p]
    # rms of the fitted residuals (of the samples or of their increments), per channel, in its unit
    r, predictions = problem.evaluate(u)
    per = problem.residual_blocks(r)
    rms = {
        c: float(np.sqrt(np.mean(np.square(np.concatenate([p_[j] for p_ in per])))) * problem.scales[c])
        for j, (c, _) in enumerate(problem.channels)
    }
    names = state.names
    model = problem.model
    base_values = model.params_to_dict(problem.base)
    identifiability: dict[str, Any] = dict(
        condition=unc["condition"],
        weak=unc["weak"],
        poorly=unc["poorly"],
        correlated=unc["correlated"],
        residual_std=math.sqrt(unc["s2"]),
        residual_rms=rms,
        autocorrelation_time=unc["tau"],
        error_bar_inflation=math.sqrt(unc["inflation"]),
        stderr_white=dict(zip(names, unc["se_white"][:p].tolist())),
        dof=unc["dof"],
    )
    identifiability.update(problem.model.report_entries(math.sqrt(unc["s2"]), problem.scales))
    # the Cramer-Rao bound of these logs at the fitted values, with the noise they were planned with
    identifiability["crlb"] = fit_crlb(problem, unc)
    if problem.options.curvature_check:  # does the information change within the intervals? (_curvature)
        identifiability["curvature"] = curvature_check(problem, u, unc["s2"] * unc["inflation"], residuals=r)
    # Wald in the transformed space beside the symmetric one, and which is reported (_intervals)
    identifiability["intervals"] = interval_report(identifiability, names, transformed_wald(problem, vals, se))
    return FitResult(
        names=names,
        values=vals,
        stderr=se,
        ci95=np.stack([vals - _T95 * se, vals + _T95 * se], axis=1),
        correlation=unc["corr"][:p, :p],
        phases=unc["x"][p:],
        cost=state.history[-1],
        iterations=state.iterations,
        converged=bool(state.converged),
        history=state.history,
        history_iterations=state.history_iterations,
        history_stages=state.history_stages,
        identifiability=identifiability,
        start=start_vals,
        model_name=model.name,
        method=problem.options.method,
        units={n: model.unit(n) for n in [*base_values, *names]},
        base=problem.base,
        base_values=base_values,
        nuisances=model.nuisance_document(problem.datas, unc["x"][p:]),
        logs=log_fits(problem, u, predictions),
        u=u,
        wall_time_s=time.perf_counter() - t_start,
        compile_time_s=setup_time,
        # does the model explain the data? (residual SD vs noise floor, whiteness, spectral lines)
        diagnostics=residual_diagnostics(problem, u),
        evaluations=state.evaluations,
        _problem=problem,
    )


def multistart(
    logs: Sequence,
    free: Sequence[str] | None = None,
    *,
    n_starts: int = 4,
    spread: float = 2.0,
    seed: int = 0,
    start: Mapping[str, float] | None = None,
    **kw,
) -> tuple[FitResult, list[FitResult]]:
    """Fits from ``n_starts`` points: the given start and log-uniform draws within a factor ``spread`` of it.

    Args:
        logs: the loaded logs, as for ``fit``.
        free: parameter names, as for ``fit``.
        n_starts: the number of fits, the given start included (default 4).
        spread: the draws lie within a factor ``spread`` either side of the start (default 2, > 1).
        seed: seed of the draws (default 0).
        start: the given start, {name: value} (default: as for ``fit``).
        **kw: further keyword arguments of ``fit`` (no checkpoints).

    Returns:
        The lowest-cost ``FitResult`` and the list of all of them, in the order of their starts.

    Raises:
        FitSpecError: ``n_starts`` < 1 or not whole, ``spread`` <= 1, or as for ``fit``.
    """
    if not (isinstance(n_starts, int) and n_starts >= 1):
        raise FitSpecError(f"n_starts = {n_starts!r}: must be a whole number >= 1")
    if not spread > 1:
        raise FitSpecError(f"spread = {spread!r}: must be > 1 (a factor either side of the start)")
    model = kw.get("model") or model_for_logs(logs)
    kw["model"] = model
    base = kw.get("base")
    if base is None:
        base = kw["base"] = model.start_params(logs, kw.get("options") or FitOptions())
        # the start made here, not a base the caller gave: the report names the model's sources
        kw["held_sources"] = {
            **{n: model.value_source(n) for n in model.params_to_dict(base)},
            **(kw.get("held_sources") or {}),
        }
    names = [model.resolve_name(n) for n in (model.default_free if free is None else free)]
    centre = _start_values(model, base, names, start)
    rng = np.random.default_rng(seed)
    starts = [centre]
    for _ in range(n_starts - 1):
        s = {n: centre[n] * float(np.exp(rng.uniform(-np.log(spread), np.log(spread)))) for n in names}
        for lo, up in model.ratio_pairs.items():
            if lo in s and s[lo] >= s.get(up, float(model.get_param(base, up))):
                s[lo] = 0.6 * s.get(up, float(model.get_param(base, up)))
        starts.append(s)
    kw.pop("checkpoint", None)
    results = [fit(logs, names, start=s, **kw) for s in starts]
    return min(results, key=lambda r: r.cost), results
