"""The result of a fit (``FitResult``), its table, and fit.json (``result_document``, written
atomically by ``write_result``)."""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping

import diffrax
import jax
import numpy as np
import optimistix as optx

import sgcmg_jax as sj

from ._diagnostics import diagnostic_lines, fit_status
from ._intervals import bound_text, interval_entries, interval_table_lines, reported_interval
from ._problem import Problem


@dataclasses.dataclass
class FitResult:
    """The outcome of ``fit``: values, errors, intervals, identifiability, diagnostics (fit.json's content).

    p is the number of free parameters; values in SI units (``problem.model.unit(name)``).

    Attributes:
        names: the free parameters, in order (length p).
        values: the estimates, shape (p,).
        stderr: their standard errors (Gauss-Newton, widened for coloured residuals), shape (p,).
        ci95: value +- 1.96 stderr, shape (p, 2); the interval reported (transformed Wald or profile)
            is in ``identifiability["intervals"]``.
        correlation: correlation matrix of the estimates, shape (p, p).
        phases: the per-log nuisances at the optimum (the gimbal: the flywheel phase at the first
            sample, rad, one per log).
        cost: the final cost, half the sum of squared scaled residuals.
        iterations: optimiser iterations over all stages.
        converged: whether the last stage met its convergence test.
        history: the cost after each chunk (the first entry of each stage: its start).
        identifiability: the identifiability report (poorly determined, correlated pairs, weak
            combinations with suggested experiments, intervals, profiles).
        start: the start values, {name: value}.
        problem: the ``Problem`` that was fitted.
        u: the optimum in the unconstrained variables (physical, then nuisances).
        wall_time_s: wall time of the fit (s).
        compile_time_s: the start's time (s): the phase grid (8 residual evaluations) including the
            first compile of the model.
        diagnostics: ``residual_diagnostics`` at the optimum, or None (default).
        evaluations: Jacobians (LM) or value-and-gradients (L-BFGS, Adam) the optimiser made (default 0).
        history_iterations: the iterations done at each ``history`` entry (default empty).
        history_stages: the stage's residual kind at each ``history`` entry ("increments", "levels";
            the cost jumps where it changes: another cost function) (default empty).
        held_sources: {name: where its value came from} for every parameter held at its value in
            ``problem.base`` (``fit``'s ``held_sources``; default empty: ``held`` then says "the
            fit's base").
    """

    names: list[str]
    values: np.ndarray
    stderr: np.ndarray
    ci95: np.ndarray
    correlation: np.ndarray
    phases: np.ndarray
    cost: float
    iterations: int
    converged: bool
    history: list[float]
    identifiability: dict
    start: dict
    problem: Problem
    u: np.ndarray
    wall_time_s: float
    compile_time_s: float
    diagnostics: dict | None = None  # identification._diagnostics.residual_diagnostics
    evaluations: int = 0  # Jacobians (LM) or value-and-gradients (L-BFGS, Adam) the optimiser made
    history_iterations: list[int] = dataclasses.field(default_factory=list)  # iterations at each history entry
    history_stages: list[str] = dataclasses.field(default_factory=list)  # the stage's kind at each entry
    held_sources: dict[str, str] = dataclasses.field(default_factory=dict)

    def held(self) -> dict[str, dict]:
        """The parameters not fitted: {name: {"value", "unit", "source"}}, in the model's order,
        values in SI units from ``problem.base``."""
        model = self.problem.model
        return {
            n: dict(value=v, unit=model.unit(n), source=self.held_sources.get(n, "the fit's base"))
            for n, v in model.params_to_dict(self.problem.base).items()
            if n not in self.names
        }

    def table(self) -> str:
        lines = [f"{'parameter':<18}{'value':>14}{'std. error':>13}{'95 % interval':>30}{'start':>12}   interval"]
        for i, n in enumerate(self.names):
            lo, hi, how = reported_interval(self.identifiability, n, self.ci95[i])
            lines.append(
                f"{n:<18}{self.values[i]:>14.6g}{self.stderr[i]:>13.3g}   [{bound_text(lo):>11}, {bound_text(hi):>11}]"
                f"{self.start[n]:>12.6g}   {how}"
            )
        lines.extend(_held_lines(self.held(), len(self.names)))
        lines.append(f"cost {self.cost:.6g}  iterations {self.iterations}  converged {self.converged}")
        for w in self.identifiability["weak"]:
            lines.append(f"weakly determined: {w['combination']} -> try {w['suggested_experiment']}")
        for c in self.identifiability.get("correlated", []):
            lines.append(
                f"only a combination determined: {c['pair'][0]} and {c['pair'][1]} (correlation "
                f"{c['correlation']:+.3f}) -> try {c['suggested_experiment']}"
            )
        if self.identifiability["poorly"]:
            lines.append("poorly determined (std. error > 50 %): " + ", ".join(self.identifiability["poorly"]))
        lines.extend(interval_table_lines(self.identifiability))
        lines.extend(diagnostic_lines(self.diagnostics))
        return "\n".join(lines)


def result_document(res: FitResult, *, command: str | None = None) -> dict:
    """The content of fit.json (format "sgcmg-fit/1").

    Args:
        res: the ``FitResult``.
        command: the command line that made it, recorded as is (default None).

    Returns:
        A JSON-ready dict: parameters (value, stderr, ci95, the reported interval, unit, start),
        correlation, model, nuisances, cost and its history (with the iterations and the stage of
        each entry), status and diagnostics, identifiability, the data's hashes, the free
        parameters' names, the held ones (``fixed``: {name: value}; ``held``: {name: {value, unit,
        source}}), software versions, command and times.
    """
    params = {}
    for i, n in enumerate(res.names):
        params[n] = dict(
            value=float(res.values[i]),
            stderr=float(res.stderr[i]),
            ci95=[float(res.ci95[i, 0]), float(res.ci95[i, 1])],
            # the reported interval (transformed Wald or profile) and how it was made (_intervals)
            **interval_entries(res.identifiability, n),
            stderr_white=float(res.identifiability["stderr_white"][n]),
            # the Cramer-Rao bound of the logs given (identification._information.fit_crlb)
            crlb=(res.identifiability.get("crlb") or {}).get(n),
            unit=res.problem.model.unit(n),
            start=res.start[n],
        )
    truth = {}
    for d in res.problem.datas:
        tp = d.log.metadata.get("true_params") if isinstance(d.log.metadata, dict) else None
        if tp:
            truth = {n: tp.get(n) for n in res.names if n in tp}
    return dict(
        format="sgcmg-fit/1",
        parameters=params,
        correlation=dict(names=res.names, matrix=res.correlation.tolist()),
        model=res.problem.model.name,
        nuisances=_nuisance_doc(res),
        cost=res.cost,
        cost_history=res.history,
        # the iterations done and the stage's residual kind at each entry (the cost jumps where it changes)
        cost_history_iterations=list(res.history_iterations),
        cost_history_stages=list(res.history_stages),
        iterations=res.iterations,
        evaluations=res.evaluations,
        status=fit_status(res.converged, res.diagnostics)[0],
        status_detail=fit_status(res.converged, res.diagnostics)[1],
        diagnostics=res.diagnostics,
        method=res.problem.options.method,
        identifiability=res.identifiability,
        true_params_in_logs=truth or None,
        data=[
            dict(path=str(d.log.path), sha256=d.log.sha256, sidecar_sha256=d.log.sidecar_sha256)
            for d in res.problem.datas
        ],
        fixed={n: v for n, v in res.problem.model.params_to_dict(res.problem.base).items() if n not in res.names},
        free=list(res.names),
        held=res.held(),
        software=dict(
            sgcmg_jax=sj.__version__,
            jax=jax.__version__,
            diffrax=diffrax.__version__,
            optimistix=optx.__version__ if hasattr(optx, "__version__") else "?",
            python=sys.version.split()[0],
        ),
        command=command,
        wall_time_s=res.wall_time_s,
        # the start: phase grid (8 residual evaluations) including the first compile of the model
        setup_time_s=res.compile_time_s,
    )


def _held_lines(held: Mapping[str, Mapping], n_free: int, width: int = 100) -> list[str]:
    """The report's held section: the parameters not fitted, grouped by where their values came
    from (the groups in order of first appearance), wrapped at ``width`` characters."""
    groups: dict[str, list[str]] = {}
    for n, h in held.items():
        groups.setdefault(h["source"], []).append(f"{n} = {h['value']:.6g}")
    lines = [f"free: the {n_free} parameters above; held: {len(held)}, at these values (SI units), from:"]
    for source, items in groups.items():
        line = f"  {source}: "
        for i, item in enumerate(items):
            # a "name = value" item is never split across lines
            sep = ", " if i else ""
            if i and len(line) + len(sep) + len(item) > width:
                lines.append(line + ",")
                line, sep = "    ", ""
            line += sep + item
        lines.append(line)
    return lines


def _nuisance_doc(res: FitResult) -> dict:
    return res.problem.model.nuisance_document(res.problem.datas, res.phases)


def write_result(res: FitResult, path, *, command: str | None = None, extra: Mapping | None = None) -> dict:
    """Write fit.json atomically.

    Args:
        res: the ``FitResult``.
        path: the file to write.
        command: the command line that made it (default None).
        extra: further top-level entries (None values are dropped).

    Returns:
        The document written (``result_document`` plus ``extra``).
    """
    doc = result_document(res, command=command)
    doc.update({k: v for k, v in (extra or {}).items() if v is not None})
    sj.atomic_write_json(path, doc)
    return doc
