"""Fitting a model plug-in to logs: residuals, Levenberg-Marquardt / optax, uncertainty.

The fit works in the unconstrained space of ``_transform.ParameterTransform``.  The model plug-in
(``identification.models``) simulates each log's measured channels; residuals are their misfits
(samples or sample-to-sample increments), each channel in its own residual unit, with a channel's
offset profiled out where the plug-in asks (the gimbal's encoder offset: its least-squares value is
the mean misfit) and per-log nuisances fitted (the gimbal's flywheel phase).  Logs whose inputs
share a structure are batched with ``jax.vmap``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import optimistix as optx

import sgcmg_jax as sj

from ._transform import FitSpecError, ParameterTransform
from .models import FitModel, LogData, model_for_logs

DEFAULT_FREE = ("sigma0", "sigma1", "F_S", "F_C", "omega_s", "preload")  # the gimbal model's
DEFAULT_RANGE = 30.0


@dataclasses.dataclass
class FitOptions:
    """Settings of a fit.  ``method``: "lm" (optimistix Levenberg-Marquardt, forward-mode Jacobian
    through diffrax; the default) or "adam" (optax).  ``dt``: ``None`` (default) simulates with adaptive
    steps at ``rtol``/``atol``; a number takes constant steps of that size (s), whose Jacobian is
    exactly that of the discrete map, but explicit steps go unstable in fast slip (the bristle
    relaxation rate sigma0 |v| / g reaches ~1e5 /s), so only for logs without large slip.  ``checkpoint_every``: LM iterations per chunk (a checkpoint is
    written after each chunk, so a killed fit resumes on the same path).  ``stagnation_rtol``: a stage
    also ends when a whole chunk lowers the cost by less than this fraction (with noisy data that is
    far below one unit of the noise variance in the sum of squares).  ``coloured_residuals``: widen the
    error bars by the residuals' autocorrelation time (see ``uncertainty``)."""

    method: str = "lm"
    max_iterations: int = 60
    checkpoint_every: int = 5
    dt: float | None = None
    rtol: float = 1e-8
    atol: float = 1e-8
    max_steps: int = 400_000
    lm_rtol: float = 1e-7
    lm_atol: float = 1e-9
    adam_learning_rate: float = 0.05
    stagnation_rtol: float = 1e-6
    phase_grid: int = 8
    progress: bool = True
    coloured_residuals: bool = True


def _group(datas: Sequence[LogData]) -> list[list[int]]:
    """Indices of logs whose inputs (and lengths) share one PyTree structure: they can be vmapped."""
    groups: dict[tuple, list[int]] = {}
    for i, d in enumerate(datas):
        leaves, tdef = jax.tree_util.tree_flatten(d.inputs)
        key = (tdef, tuple(np.shape(x) for x in leaves), d.ts.size)
        groups.setdefault(key, []).append(i)
    return list(groups.values())


KINDS = ("levels", "increments")


class Problem:
    """Logs + free parameters + base parameters + a model plug-in: the residual function of the fit.

    ``kind``: "levels" (the samples; "angle" is accepted for gimbal logs) or "increments"
    (sample-to-sample differences).  ``model``: a ``identification.models.FitModel`` (default:
    the plug-in the logs call for).  ``scales``: typical magnitudes of signed parameters.
    """

    def __init__(self, logs: Sequence, free: Sequence[str], base,
                 bounds: Mapping[str, tuple[float, float]] | None = None, options: FitOptions | None = None,
                 kind: str = "levels", forward: bool = True, *, model: FitModel | None = None,
                 scales: Mapping[str, float] | None = None):
        # forward: forward-mode sensitivities (Gauss-Newton Jacobians); False: reverse mode (the
        # gradient-based optax path), since diffrax's ForwardMode adjoint cannot be reversed.
        self.forward = forward
        kind = {"angle": "levels"}.get(kind, kind)
        if kind not in KINDS:
            raise FitSpecError(f"residual kind {kind!r}: use one of {KINDS}")
        self.kind = kind
        if not logs:
            raise FitSpecError("no logs given: pass at least one log file")
        self.model = model_for_logs(logs) if model is None else model
        self.options = options or FitOptions()
        self.transform = ParameterTransform(free, bounds, model=self.model, scales=scales)
        self.base = self.model.check_params(base)
        self.datas = [self.model.prepare(lg, self.options) for lg in logs]
        for d in self.datas:
            self.model.check_data(d, base)
        self.channels = self.model.channels(kind)
        # one residual unit per channel across logs (the finest), so that one variance serves all
        self.scales = {c: float(min(d.scales[c] for d in self.datas)) for c, _ in self.channels}
        self.scale = self.scales[self.channels[0][0]]
        self.groups = _group(self.datas)
        self.n_phys = len(self.transform.names)
        self.n_logs = len(self.datas)
        self.n_nuis = self.model.n_nuisance
        self.n_per_log = [len(self.channels) * (d.ts.size - (kind == "increments")) for d in self.datas]
        self.n_residuals = sum(self.n_per_log)
        self.n_profiled = sum(1 for _, prof in self.channels if prof and kind == "levels")
        self._stacked = []
        for g in self.groups:
            stack = lambda *xs: jnp.stack(xs)  # noqa: E731
            inp = jax.tree_util.tree_map(stack, *[self.datas[i].inputs for i in g])
            ts = jnp.asarray(np.stack([self.datas[i].ts for i in g]))
            tg = {c: jnp.asarray(np.stack([self.datas[i].targets[c] for i in g])) for c, _ in self.channels}
            init = jnp.asarray(np.stack([self.datas[i].init for i in g]))
            self._stacked.append((inp, ts, tg, init))
        # Multiplies the residuals in the optimiser only: set so that the start cost is O(1), which
        # makes Levenberg-Marquardt's initial damping (lambda = 1) meaningful.
        self.normaliser = 1.0
        self.residuals_u = jax.jit(self._residuals_u)
        self.residuals_x = jax.jit(self._residuals_x)
        self._predict_u = jax.jit(self._predictions_u)
        # one function object for the optimiser, so that its compiled solve is reused across chunks
        # Levenberg-Marquardt linearises the residuals (jax.linearize); through diffrax's while
        # loop that would re-run the solve once per Jacobian column.  The custom JVP computes the
        # whole Jacobian in one batched forward-mode pass instead (jacfwd), and the linear map is a
        # matrix product.
        @jax.custom_jvp
        def residuals(u):
            return self._residuals_u(u)

        @residuals.defjvp
        def _residuals_jvp(primals, tangents):
            (u,), (du,) = primals, tangents
            r, jac = self._value_and_jac_u(u)
            return r, jac @ du

        self.lm_fn_aux = lambda u, normaliser: (residuals(u) * normaliser, None)

    # -- model evaluation ------------------------------------------------------------------
    def _one(self, params, inputs, ts, targets, init, nuis):
        pred, ok = self.model.predict(params, inputs, ts, init, nuis, options=self.options, forward=self.forward)
        rs = []
        for c, profile in self.channels:
            if self.kind == "increments":
                r = jnp.diff(pred[c]) - jnp.diff(targets[c])  # an offset cancels
            else:
                r = pred[c] - targets[c]
                if profile:
                    r = r - jnp.mean(r)  # e.g. the encoder offset, profiled out
            # a failed solve is a huge misfit, not a NaN
            rs.append(jnp.where(ok, r / self.scales[c], self.model.failed_residual))
        return jnp.concatenate(rs), ok

    def _nuis(self, flat):
        return jnp.reshape(flat, (self.n_logs, self.n_nuis))

    def _per_group(self, fn, nuis):
        out = [None] * self.n_logs
        for g, (inp, ts, tg, init) in zip(self.groups, self._stacked):
            r = jax.vmap(fn)(inp, ts, tg, init, nuis[jnp.asarray(g)])
            for k, idx in enumerate(g):
                out[idx] = jax.tree_util.tree_map(lambda x: x[k], r)
        return out

    def _residuals_params(self, params, nuis_flat):
        out = self._per_group(lambda i, t, y, w, n: self._one(params, i, t, y, w, n)[0], self._nuis(nuis_flat))
        return jnp.concatenate(out)

    def _residuals_u(self, u):
        params = self.transform.apply(u[: self.n_phys], self.base)
        return self._residuals_params(params, u[self.n_phys:])

    def _predictions_u(self, u):
        params = self.transform.apply(u[: self.n_phys], self.base)
        return self._per_group(
            lambda i, t, y, w, n: self.model.predict(params, i, t, w, n, options=self.options, forward=self.forward),
            self._nuis(u[self.n_phys:]))

    def _value_and_jac_u(self, u):
        """Residuals and their Jacobian in u, exploiting its block structure: each log depends on
        the shared parameters and on its own nuisances only, so each log needs p + k tangents, not
        p + k (number of logs)."""
        p, k = self.n_phys, self.n_nuis
        u_phys, nuis = u[:p], self._nuis(u[p:])

        def one(up, nu, i, t, y, w):
            params = self.transform.apply(up, self.base)
            r, _ = self._one(params, i, t, y, w, nu)
            return r, r

        jac_one = jax.jacfwd(one, argnums=(0, 1), has_aux=True)
        res = self._per_group(lambda i, t, y, w, n: jac_one(u_phys, n, i, t, y, w), nuis)
        r = jnp.concatenate([x[1] for x in res])
        shared = jnp.concatenate([x[0][0] for x in res], axis=0)
        if k == 0:
            return r, shared
        block = jax.scipy.linalg.block_diag(*[x[0][1] for x in res])
        return r, jnp.concatenate([shared, block], axis=1)

    def _residuals_x(self, x):
        """Residuals as a function of the physical values (for the covariance)."""
        vals = {n: x[i] for i, n in enumerate(self.transform.names)}
        params = self.model.set_params(self.base, vals)
        return self._residuals_params(params, x[self.n_phys:])

    def cost(self, u) -> float:
        r = self.residuals_u(jnp.asarray(u))
        return 0.5 * float(jnp.sum(r**2))

    def initial_nuisance(self, u_phys) -> np.ndarray:
        """Start values of the per-log nuisances: a coarse grid, log by log (the fit refines them),
        where the model offers one; zeros otherwise."""
        grid = self.model.nuisance_grid(self.options)
        if self.n_nuis == 0:
            return np.zeros(0)
        if grid is None or self.n_nuis != 1:
            return np.zeros(self.n_logs * self.n_nuis)
        costs = np.full((self.n_logs, grid.size), np.inf)
        offs = np.cumsum([0] + self.n_per_log)
        for j, ph in enumerate(grid):
            r = np.asarray(self.residuals_u(jnp.asarray(np.concatenate([u_phys, np.full(self.n_logs, ph)]))))
            for i in range(self.n_logs):
                costs[i, j] = np.sum(r[offs[i]:offs[i + 1]] ** 2)
        return grid[np.argmin(costs, axis=1)]

    initial_phases = initial_nuisance  # the gimbal model's nuisance is the flywheel phase

    def channel_results(self, u) -> list[dict[str, dict[str, np.ndarray]]]:
        """Per log, per channel: measured, fitted (offset-corrected where the offset is profiled)
        and residual = fitted - measured, in the channel's physical unit."""
        preds = self._predict_u(jnp.asarray(u))
        out = []
        for d, (pred, _ok) in zip(self.datas, preds):
            chans = {}
            for c, profile in self.model.channels("levels"):
                m = np.asarray(d.targets[c])
                f = np.asarray(pred[c])
                if profile:
                    f = f - np.mean(f - m)
                chans[c] = dict(measured=m, fitted=f, residual=f - m)
            out.append(chans)
        return out


# ------------------------------------------------------------------------------------------
# Optimisers


class _LMRunner:
    """optimistix Levenberg-Marquardt driven step by step, so that a fit can checkpoint.

    A chunk re-initialises the solver at the last accepted point with the saved trust-region step
    size (its damping); an uninterrupted fit runs the same chunks, so a resumed fit follows the
    same path to the same answer.
    """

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


class _AdamRunner:
    """optax Adam on the same cost, with its state checkpointed as plain lists."""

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
            state = jax.tree_util.tree_unflatten(tdef, [jnp.asarray(x, dtype=l.dtype) for x, l in zip(saved_state, leaves)])
        prev = None
        converged = False
        for k in range(steps):
            val, g = self._vg(u, a)
            upd, state = self._upd(g, state, u)
            u = optax.apply_updates(u, upd)
            if prev is not None and abs(prev - float(val)) <= self.problem.options.lm_rtol * abs(float(val)):
                converged = True
                break
            prev = float(val)
        saved = [np.asarray(x).tolist() for x in jax.tree_util.tree_leaves(state)]
        return np.asarray(u), saved, k + 1, converged


# ------------------------------------------------------------------------------------------
# Uncertainty and identifiability


def _integrated_autocorrelation_time(segments, max_lag: int = 2000) -> float:
    """tau = 1 + 2 sum_k rho_k of residual segments (the initial positive sequence: the sum stops at
    the first non-positive autocorrelation), averaged over segments weighted by length.  White
    residuals give ~1; a Gauss-Newton variance that assumes white residuals is too small by tau."""
    num, den = 0.0, 0
    for r in segments:
        r = np.asarray(r, np.float64) - np.mean(r)
        n = r.size
        if n < 8 or not np.any(r):
            continue
        f = np.fft.rfft(r, 2 * n)
        acf = np.fft.irfft(f * np.conj(f))[: min(n // 4, max_lag)]
        acf = acf / acf[0]
        stop = np.flatnonzero(acf[1:] <= 0)
        k = int(stop[0]) + 1 if stop.size else acf.size
        num += n * (1.0 + 2.0 * float(np.sum(acf[1:k])))
        den += n
    return num / den if den else 1.0


def uncertainty(problem: Problem, u: np.ndarray) -> dict:
    """Gauss-Newton covariance in physical units, scaled by the residual variance.

    With ``FitOptions.coloured_residuals`` (the default) the covariance is further multiplied by the
    residuals' integrated autocorrelation time tau (n / tau effectively independent samples): real
    data carry model error, which is never white, and white-noise error bars would then be too
    narrow by sqrt(tau).  Both are reported (``se`` and ``se_white``)."""
    x_phys = problem.transform.to_physical(jnp.asarray(u[: problem.n_phys]), problem.base)
    x = np.concatenate([[float(x_phys[n]) for n in problem.transform.names], u[problem.n_phys:]])
    jac = np.asarray(jax.jacfwd(problem.residuals_x)(jnp.asarray(x)))
    r = np.asarray(problem.residuals_x(jnp.asarray(x)))
    n, p = jac.shape
    dof = max(n - p - problem.n_logs * problem.n_profiled, 1)  # a profiled offset uses one each
    s2 = float(r @ r) / dof
    offs = np.cumsum([0] + problem.n_per_log)
    segments = []
    for i in range(problem.n_logs):
        ri = r[offs[i]:offs[i + 1]].reshape(len(problem.channels), -1)
        segments.extend(list(ri))
    tau = _integrated_autocorrelation_time(segments)
    inflate = max(tau, 1.0) if problem.options.coloured_residuals else 1.0
    # relative sensitivities dr/dln(x) = x dr/dx, for conditioning and identifiability
    colscale = np.where(np.abs(x) > 0, np.abs(x), 1.0)
    names = problem.transform.names
    signed = problem.model.signed
    for i, nm in enumerate(names):
        if nm in signed:  # an offset near 0 has no relative scale: its typical magnitude instead
            colscale[i] = max(abs(x[i]), problem.transform.scales.get(nm, 1.0))
    colscale[problem.n_phys:] = 1.0
    js = jac * colscale
    fisher = js.T @ js
    evals, evecs = np.linalg.eigh(fisher)
    cov_s = np.linalg.pinv(fisher, rcond=1e-14, hermitian=True) * s2
    cov_white = cov_s * np.outer(colscale, colscale)
    se_white = np.sqrt(np.clip(np.diag(cov_white), 0, None))
    cov = cov_white * inflate
    se = se_white * math.sqrt(inflate)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    report = []
    suggestions = problem.model.suggestions
    nuis_names = problem.model.nuisance_names(problem.datas)
    cond = float(evals.max() / max(evals.min(), 1e-300))
    for k in range(evals.size):
        # the standard deviation of this combination of relative changes (1 = 100 %)
        rel_sd = math.sqrt(s2 * inflate / evals[k]) if evals[k] > 0 else math.inf
        if rel_sd > 0.5 or evals[k] / evals.max() < 1e-12:
            v = evecs[:, k]
            comp = [(names[i] if i < problem.n_phys else nuis_names[i - problem.n_phys], float(v[i]))
                    for i in np.argsort(-np.abs(v)) if abs(v[i]) > 0.2]
            lead = [c for c, _ in comp if c in suggestions]
            report.append({
                "eigenvalue_ratio": float(evals[k] / evals.max()),
                "relative_std": rel_sd,
                "combination": {c: round(w, 4) for c, w in comp},
                "meaning": "the data constrain this combination of relative changes only weakly",
                "suggested_experiment": "; ".join(suggestions[c] for c in lead) or "more varied excitation",
            })
    # relative to the value, except for signed ones (an offset consistent with 0 is determined)
    poorly = [names[i] for i in range(problem.n_phys) if names[i] not in signed and se[i] > 0.5 * abs(x[i])]
    # pairs the data cannot tell apart: only a combination of the two is determined
    correlated = []
    for i in range(problem.n_phys):
        for j in range(i + 1, problem.n_phys):
            if abs(corr[i, j]) > 0.99:
                lead = [n for n in (names[i], names[j]) if n in suggestions]
                correlated.append({
                    "pair": [names[i], names[j]], "correlation": float(corr[i, j]),
                    "meaning": "only a combination of these two is determined by the data",
                    "suggested_experiment": "; ".join(dict.fromkeys(suggestions[n] for n in lead)) or "more varied excitation",
                })
    return dict(x=x, se=se, se_white=se_white, cov=cov, corr=corr, s2=s2, dof=dof, tau=tau, inflation=inflate,
                condition=cond, weak=report, poorly=poorly,
                correlated=correlated,
                jac_rank=int(np.sum(evals > evals.max() * 1e-12)))


# ------------------------------------------------------------------------------------------
# The driver: chunks, checkpoints, resume, results


def _atomic_json(path, obj):
    sj.atomic_write_text(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


@dataclasses.dataclass
class FitResult:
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

    def table(self) -> str:
        lines = [f"{'parameter':<18}{'value':>14}{'std. error':>13}{'95 % interval':>30}{'start':>12}"]
        for i, n in enumerate(self.names):
            lo, hi = self.ci95[i]
            lines.append(f"{n:<18}{self.values[i]:>14.6g}{self.stderr[i]:>13.3g}   [{lo:>11.6g}, {hi:>11.6g}]"
                         f"{self.start[n]:>12.6g}")
        lines.append(f"cost {self.cost:.6g}  iterations {self.iterations}  converged {self.converged}")
        for w in self.identifiability["weak"]:
            lines.append(f"weakly determined: {w['combination']} -> try {w['suggested_experiment']}")
        for c in self.identifiability.get("correlated", []):
            lines.append(f"only a combination determined: {c['pair'][0]} and {c['pair'][1]} (correlation "
                         f"{c['correlation']:+.3f}) -> try {c['suggested_experiment']}")
        if self.identifiability["poorly"]:
            lines.append("poorly determined (std. error > 50 %): " + ", ".join(self.identifiability["poorly"]))
        return "\n".join(lines)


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
) -> FitResult:
    """Fit ``free`` parameters to ``logs``.

    model: the model plug-in (``identification.models``); default: the one the logs call for
    (``SGCMGFitModel`` for gimbal logs, ``AxisFitModel("coulomb")`` for axis logs).
    free: parameter names (default: the model's ``default_free``).
    base: parameters for everything not free (default: the paper's set for the gimbal; for an axis
    ``model.start_params``: for an axis an inverse-model guess from the logs).  start: start values of free parameters
    (default: their values in ``base``).
    checkpoint: a JSON file written atomically after every chunk of iterations; with
    ``resume=True`` an existing checkpoint is continued (same chunking, so the same answer).
    """
    model = model_for_logs(logs) if model is None else model
    options = options or FitOptions()
    if base is None:
        base = model.start_params(logs, options)
    names = [model.resolve_name(n) for n in (model.default_free if free is None else free)]
    start_vals = {n: float(model.get_param(base, n)) for n in names}
    for k, v in (start or {}).items():
        start_vals[model.resolve_name(k)] = float(v)
    # Default search box: a factor DEFAULT_RANGE either side of the start (a ratio parameter such
    # as F_C / F_S and a signed one need none).  It keeps a wild Gauss-Newton step from producing
    # a machine that cannot be simulated; a result at the edge of the box is flagged.
    box = {n: (start_vals[n] / DEFAULT_RANGE, start_vals[n] * DEFAULT_RANGE) for n in names
           if n not in model.ratio_pairs and n not in model.signed}
    box.update({model.resolve_name(k): v for k, v in (bounds or {}).items()})
    scales = {n: abs(start_vals[n]) or 1.0 for n in names if n in model.signed}
    # Stages (a homotopy, as the model lists them): for the gimbal, angle increments first -- a
    # transient misfit early in a log then does not shift every later sample, so the start is far
    # less rugged -- then the angle itself, whose white-noise model the covariance assumes.
    forward = options.method == "lm"
    stages = [Problem(logs, names, base, box, options, kind=kd, forward=forward, model=model, scales=scales)
              for kd in model.stages]
    problem = stages[-1] if forward else Problem(logs, names, base, box, options, kind=model.stages[-1],
                                                 model=model, scales=scales)
    t_start = time.perf_counter()
    state = None
    if resume and checkpoint is not None and os.path.exists(checkpoint):
        with open(checkpoint, encoding="utf-8") as fh:
            state = json.load(fh)
        if state.get("names") != names or state.get("method") != options.method:
            raise FitSpecError(f"checkpoint {checkpoint} belongs to another fit (free parameters or method differ); "
                               "delete it or drop --resume")
    if options.method not in ("lm", "adam"):
        raise FitSpecError(f"unknown method {options.method!r}: use 'lm' or 'adam'")
    t0 = time.perf_counter()
    if state is None:
        u_phys = stages[0].transform.to_unconstrained(start_vals, base)
        phases = problem.initial_nuisance(u_phys)
        state = dict(names=names, method=options.method, u=np.concatenate([u_phys, phases]).tolist(), stage=0,
                     stage_iterations=0, iterations=0, history=[], normaliser=None, solver_state=None,
                     converged=False)
    compile_time = time.perf_counter() - t0
    bar = None
    if options.progress:
        try:
            from tqdm.auto import tqdm

            bar = tqdm(total=options.max_iterations, initial=state["iterations"], desc="fit", unit="it",
                       file=sys.stderr)
        except ImportError:
            bar = None
    u = np.asarray(state["u"], dtype=np.float64)
    while state["stage"] < len(stages):
        k = state["stage"]
        pr = stages[k]
        # the first stage gets half the budget; the last gets whatever is left
        budget = options.max_iterations // 2 if k < len(stages) - 1 else options.max_iterations - (
            state["iterations"] - state["stage_iterations"])
        if state["normaliser"] is None:
            cost0 = pr.cost(u)
            state["normaliser"] = 1.0 / math.sqrt(2 * cost0) if cost0 > 0 else 1.0
            state["history"].append(cost0)
        pr.normaliser = state["normaliser"]
        runner = _LMRunner(pr) if options.method == "lm" else _AdamRunner(pr)
        solver_state = state["solver_state"]
        if solver_state is None and options.method == "lm":
            solver_state = 1.0  # optimistix's initial trust-region step size
        converged = False
        while not converged and state["stage_iterations"] < budget:
            steps = min(options.checkpoint_every, budget - state["stage_iterations"])
            u, solver_state, done, converged = runner.chunk(u, solver_state, steps)
            state["stage_iterations"] += done
            state["iterations"] += done
            state["history"].append(pr.cost(u))
            # stagnation over a whole chunk also ends the stage (LM keeps shrinking its trust
            # region on a flat floor without meeting its step-size test)
            before, after = state["history"][-2], state["history"][-1]
            if before - after <= options.stagnation_rtol * abs(after):
                converged = True
            state.update(u=u.tolist(), solver_state=solver_state, converged=converged)
            if bar is not None:
                bar.update(done)
                bar.set_postfix(stage=pr.kind, cost=f"{state['history'][-1]:.4g}")
            if checkpoint is not None:
                _atomic_json(checkpoint, state)
        state.update(stage=k + 1, stage_iterations=0, normaliser=None, solver_state=None)
        if checkpoint is not None:
            _atomic_json(checkpoint, state)
    if bar is not None:
        bar.close()
    history, iterations = state["history"], state["iterations"]
    converged = bool(state["converged"])
    unc = uncertainty(problem, u)
    n_phys = problem.n_phys
    tcrit = 1.959963984540054
    vals = unc["x"][:n_phys]
    se = unc["se"][:n_phys]
    # rms of the fitted residuals (of the samples or of their increments), per channel, in its unit
    r_all = np.asarray(problem.residuals_u(jnp.asarray(u)))
    offs = np.cumsum([0] + problem.n_per_log)
    per = [r_all[offs[i]:offs[i + 1]].reshape(len(problem.channels), -1) for i in range(problem.n_logs)]
    rms = {c: float(np.sqrt(np.mean(np.square(np.concatenate([p_[j] for p_ in per])))) * problem.scales[c])
           for j, (c, _) in enumerate(problem.channels)}
    ci = np.stack([vals - tcrit * se, vals + tcrit * se], axis=1)
    res = FitResult(
        names=names, values=vals, stderr=se, ci95=ci, correlation=unc["corr"][:n_phys, :n_phys],
        phases=unc["x"][n_phys:], cost=history[-1], iterations=iterations, converged=converged,
        history=history, identifiability=dict(condition=unc["condition"], weak=unc["weak"], poorly=unc["poorly"],
                                              correlated=unc["correlated"],
                                              residual_std=math.sqrt(unc["s2"]),
                                              residual_rms=rms,
                                              autocorrelation_time=unc["tau"],
                                              error_bar_inflation=math.sqrt(unc["inflation"]),
                                              stderr_white=dict(zip(names, unc["se_white"][:n_phys].tolist())),
                                              dof=unc["dof"]),
        start=start_vals, problem=problem, u=u, wall_time_s=time.perf_counter() - t_start,
        compile_time_s=compile_time,
    )
    if model.name == "sgcmg":  # its one channel is the angle: the residual SD in rad
        res.identifiability["residual_std_rad"] = math.sqrt(unc["s2"]) * problem.scale
    return res


def result_document(res: FitResult, *, command: str | None = None) -> dict:
    """The content of fit.json."""
    import sgcmg_jax

    params = {}
    for i, n in enumerate(res.names):
        params[n] = dict(value=float(res.values[i]), stderr=float(res.stderr[i]),
                         ci95=[float(res.ci95[i, 0]), float(res.ci95[i, 1])],
                         stderr_white=float(res.identifiability["stderr_white"][n]),
                         unit=res.problem.model.unit(n), start=res.start[n])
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
        cost=res.cost, cost_history=res.history, iterations=res.iterations,
        status="converged" if res.converged else "not converged (max iterations reached)",
        method=res.problem.options.method,
        identifiability=res.identifiability,
        true_params_in_logs=truth or None,
        data=[dict(path=str(d.log.path), sha256=d.log.sha256, sidecar_sha256=d.log.sidecar_sha256)
              for d in res.problem.datas],
        fixed={n: v for n, v in res.problem.model.params_to_dict(res.problem.base).items() if n not in res.names},
        software=dict(sgcmg_jax=sgcmg_jax.__version__, jax=jax.__version__, diffrax=diffrax.__version__,
                      optimistix=optx.__version__ if hasattr(optx, "__version__") else "?",
                      python=sys.version.split()[0]),
        command=command,
        wall_time_s=res.wall_time_s,
        # the start: phase grid (8 residual evaluations) including the first compile of the model
        setup_time_s=res.compile_time_s,
    )


def _nuisance_doc(res: FitResult) -> dict:
    pr = res.problem
    if pr.model.name == "sgcmg":
        return {d.log.label or str(d.log.path): dict(flywheel_phase_rad=float(res.phases[i] % (2 * np.pi)))
                for i, d in enumerate(pr.datas)}
    names = pr.model.nuisance_names(pr.datas)
    return {n: float(v) for n, v in zip(names, res.phases)}


def write_result(res: FitResult, path, *, command: str | None = None, extra: Mapping | None = None) -> dict:
    """Write fit.json atomically; ``extra``: further top-level entries (None values are dropped)."""
    doc = result_document(res, command=command)
    doc.update({k: v for k, v in (extra or {}).items() if v is not None})
    _atomic_json(path, doc)
    return doc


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
    """Fits from ``n_starts`` points: the given start and log-uniform draws within a factor
    ``spread`` of it (seeded).  Returns the lowest-cost fit and all of them."""
    model = kw.get("model") or model_for_logs(logs)
    kw["model"] = model
    base = kw.get("base")
    if base is None:
        base = kw["base"] = model.start_params(logs, kw.get("options") or FitOptions())
    names = [model.resolve_name(n) for n in (model.default_free if free is None else free)]
    centre = {n: float(model.get_param(base, n)) for n in names}
    centre.update({model.resolve_name(k): float(v) for k, v in (start or {}).items()})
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
