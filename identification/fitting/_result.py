"""The result of a fit (``FitResult``), its table, and fit.json (``result_document``, written
atomically by ``write_result``)."""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import diffrax
import jax
import numpy as np
import optimistix as optx

import sgcmg_jax as sj

from .._errors import FitSpecError
from ._diagnostics import diagnostic_lines, fit_status
from ._intervals import bound_text, interval_entries, interval_table_lines, reported_interval
from ._problem import Problem


@dataclasses.dataclass
class ChannelFit:
    """One measured channel of one log at a fit's optimum, in the channel's physical unit.

    Attributes:
        unit: the channel's unit ("rad", "m"; "" where the plug-in does not say).
        measured: the log's samples, shape (n,).
        fitted: the simulated samples, offset-corrected where the plug-in profiles the offset, (n,).
        residual: fitted - measured, shape (n,).
    """

    unit: str
    measured: np.ndarray
    fitted: np.ndarray
    residual: np.ndarray


@dataclasses.dataclass
class LogFit:
    """One log of a fit: where it came from and its channels at the optimum.

    Attributes:
        label: the log's label (as the reports and diagnostics name it).
        path: the log's file.
        sha256: the hash of the log's data file (None where not read from a file).
        sidecar_sha256: the hash of its sidecar (None where none).
        ts: the sample times (s), shape (n,).
        channels: channel -> ``ChannelFit``.
        true_params: the ``true_params`` a synthetic log's sidecar records ({name: value}), or None.
    """

    label: str
    path: str
    sha256: str | None
    sidecar_sha256: str | None
    ts: np.ndarray
    channels: dict[str, ChannelFit]
    true_params: dict | None = None


def log_fits(problem: Problem, u, predictions=None) -> list[LogFit]:
    """The ``LogFit`` of every log of ``problem`` at the unconstrained optimum ``u``
    (``predictions``: ``problem.evaluate(u)``'s, where at hand)."""
    out = []
    for d, chans in zip(problem.datas, problem.channel_results(u, predictions)):
        meta = getattr(d.log, "metadata", None)
        truth = meta.get("true_params") if isinstance(meta, dict) else None
        out.append(
            LogFit(
                label=d.label,
                path=str(d.log.path),
                sha256=getattr(d.log, "sha256", None),
                sidecar_sha256=getattr(d.log, "sidecar_sha256", None),
                ts=np.asarray(d.ts),
                channels={
                    c: ChannelFit(problem.model.channel_unit(c, d), ch["measured"], ch["fitted"], ch["residual"])
                    for c, ch in chans.items()
                },
                true_params=dict(truth) if truth else None,
            )
        )
    return out


@dataclasses.dataclass
class FitResult:
    """The outcome of ``fit``: values, errors, intervals, identifiability, diagnostics (fit.json's
    content), per-log predictions and residuals, and where they came from: plain data.

    p is the number of free parameters; values in SI units (``units[name]``).  Whoever needs the
    residual function itself (a profile, a Jacobian) gets it from ``rebuild_problem``.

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
        model_name: the model plug-in's name ("sgcmg", "axis").
        method: the optimiser (``FitOptions.method``).
        units: {name: SI unit} of every parameter, free and held.
        base: the parameter PyTree the held parameters were taken from (the fit's base, SI).
        base_values: {name: value} of every parameter in ``base``, in the model's order (SI).
        nuisances: the fitted nuisances as fit.json records them (the gimbal: each log's flywheel
            phase, rad).
        logs: per log, a ``LogFit``: its path, label, hashes, and its channels' measured, fitted
            and residual samples at the optimum.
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
            ``base`` (``fit``'s ``held_sources``; default empty: ``held`` then says "the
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
    model_name: str
    method: str
    units: dict[str, str]
    base: Any
    base_values: dict[str, float]
    nuisances: dict
    logs: list[LogFit]
    u: np.ndarray
    wall_time_s: float
    compile_time_s: float
    diagnostics: dict | None = None  # identification.fitting._diagnostics.residual_diagnostics
    evaluations: int = 0  # Jacobians (LM) or value-and-gradients (L-BFGS, Adam) the optimiser made
    history_iterations: list[int] = dataclasses.field(default_factory=list)  # iterations at each history entry
    history_stages: list[str] = dataclasses.field(default_factory=list)  # the stage's kind at each entry
    held_sources: dict[str, str] = dataclasses.field(default_factory=dict)
    # the last stage's Problem of the fit that made this result: not data (not in fit.json, not
    # compared); ``rebuild_problem`` hands it out or makes a new one from the logs
    _problem: Problem | None = dataclasses.field(default=None, repr=False, compare=False)

    def held(self) -> dict[str, dict]:
        """The parameters not fitted: {name: {"value", "unit", "source"}}, in the model's order,
        values in SI units from ``base``."""
        return {
            n: dict(value=v, unit=self.units[n], source=self.held_sources.get(n, "the fit's base"))
            for n, v in self.base_values.items()
            if n not in self.names
        }

    def rebuild_problem(self, logs: Sequence | None = None) -> Problem:
        """The residual function of this fit's last stage (forward mode, the error bars' own), for
        what needs it rather than the result's data: a profile, a Jacobian, new diagnostics.

        Args:
            logs: None (default): the ``Problem`` the fit ran, kept with the result (no new
                compile, its last Jacobian remembered).  Else the fit's logs, loaded again (the
                same files: ``logs``' sha256 must match), from which a new ``Problem`` of the same
                plug-in, free names, base, bounds, options and stage is made; its programs are the
                ones the fit compiled (they are keyed by value), unless the process is new.

        Returns:
            The ``Problem``, its normaliser the fit's last stage's.

        Raises:
            FitSpecError: a result made without a fit (nothing to rebuild from), or ``logs`` that are
                not the fit's (a different count, order or content).
        """
        fitted = self._problem
        if fitted is None:
            raise FitSpecError(
                "this FitResult carries no fit setup to rebuild its problem from. Fix: rebuild it with "
                "identification.Problem(logs, res.names, res.base, ...) and the fit's options"
            )
        if logs is None:
            return fitted
        logs = list(logs)
        hashes = [getattr(lg, "sha256", None) for lg in logs]
        if hashes != [lf.sha256 for lf in self.logs]:
            raise FitSpecError(
                f"rebuild_problem: {len(logs)} logs given, not the fit's {len(self.logs)} (or not the same "
                f"files in the same order: {[lf.path for lf in self.logs]}). Fix: pass the logs the fit was given"
            )
        tr = fitted.transform
        problem = Problem(
            logs,
            self.names,
            self.base,
            tr.bounds,
            fitted.options,
            kind=fitted.kind,
            forward=True,
            model=fitted.model,
            scales=tr.scales,
        )
        problem.normaliser = fitted.normaliser
        return problem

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
            # the Cramer-Rao bound of the logs given (identification.fitting._information.fit_crlb)
            crlb=(res.identifiability.get("crlb") or {}).get(n),
            unit=res.units[n],
            start=res.start[n],
        )
    truth = {}
    for lf in res.logs:
        tp = lf.true_params
        if tp:
            truth = {n: tp.get(n) for n in res.names if n in tp}
    return dict(
        format="sgcmg-fit/1",
        parameters=params,
        correlation=dict(names=res.names, matrix=res.correlation.tolist()),
        model=res.model_name,
        nuisances=res.nuisances,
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
        method=res.method,
        identifiability=res.identifiability,
        true_params_in_logs=truth or None,
        data=[dict(path=lf.path, sha256=lf.sha256, sidecar_sha256=lf.sidecar_sha256) for lf in res.logs],
        fixed={n: v for n, v in res.base_values.items() if n not in res.names},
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
