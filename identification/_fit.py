"""Fitting the SGCMG model to encoder logs: residuals, Levenberg-Marquardt / optax, uncertainty.

The fit works in the unconstrained space of ``_transform.ParameterTransform``.  Residuals are the
encoder angle misfit, with the encoder offset of each log profiled out (its least-squares value is
the mean misfit) and the flywheel phase at the first sample fitted as a per-log nuisance.  Logs
whose inputs share a structure are batched with ``jax.vmap``.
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

from ._logs import GimbalLog
from ._transform import FitSpecError, ParameterTransform

DEFAULT_FREE = ("sigma0", "sigma1", "F_S", "F_C", "omega_s", "preload")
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
    far below one unit of the noise variance in the sum of squares)."""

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
    model: sj.SGCMGModel = dataclasses.field(default_factory=sj.SGCMGModel)


@dataclasses.dataclass
class _LogData:
    log: GimbalLog
    inputs: sj.Inputs
    ts: np.ndarray
    theta: np.ndarray
    omega0: float
    xi0: float


def _prepare(log: GimbalLog) -> _LogData:
    """Model inputs and initial gimbal state of a log.

    A log is taken to start with the gimbal at rest and the contact relaxed (the paper's
    experiments switch the drive on at t = 0) unless its sidecar's ``x_experiment.initial`` says
    otherwise, and with the flywheel rocking on its steady unbalance orbit (it has been spinning);
    the flywheel phase is always a fitted nuisance.
    """
    from ._experiment import experiment_from_log, initial_state_from_log

    ts = np.asarray(log.t, dtype=np.float64)
    th = np.asarray(log.theta, dtype=np.float64)
    y0 = np.asarray(initial_state_from_log(log))
    return _LogData(log, experiment_from_log(log), ts, th, float(y0[5]), float(y0[6]))


def _group(datas: Sequence[_LogData]) -> list[list[int]]:
    """Indices of logs whose inputs (and lengths) share one PyTree structure: they can be vmapped."""
    groups: dict[tuple, list[int]] = {}
    for i, d in enumerate(datas):
        leaves, tdef = jax.tree_util.tree_flatten(d.inputs)
        key = (tdef, tuple(np.shape(x) for x in leaves), d.ts.size)
        groups.setdefault(key, []).append(i)
    return list(groups.values())


class Problem:
    """Logs + free parameters + base parameters: the residual function of the fit."""

    def __init__(self, logs: Sequence[GimbalLog], free: Sequence[str], base: sj.SGCMGParams,
                 bounds: Mapping[str, tuple[float, float]] | None = None, options: FitOptions | None = None,
                 kind: str = "angle", forward: bool = True):
        # forward: forward-mode sensitivities (Gauss-Newton Jacobians); False: reverse mode (the
        # gradient-based optax path), since diffrax's ForwardMode adjoint cannot be reversed.
        self.forward = forward
        if kind not in ("angle", "increments"):
            raise FitSpecError(f"residual kind {kind!r}: use 'angle' or 'increments'")
        self.kind = kind
        if not logs:
            raise FitSpecError("no logs given: pass at least one log file")
        self.options = options or FitOptions()
        self.transform = ParameterTransform(free, bounds)
        self.base = sj.check_params(base)
        self.datas = [_prepare(lg) for lg in logs]
        for d in self.datas:
            sj.check_inputs(d.inputs, base)
        self.groups = _group(self.datas)
        self.n_phys = len(self.transform.names)
        self.n_logs = len(self.datas)
        self.n_per_log = [d.ts.size - (kind == "increments") for d in self.datas]
        self.n_residuals = sum(self.n_per_log)
        # residual scale: one encoder count (or 1 urad); only conditioning depends on it
        res = [d.log.encoder_resolution_rad for d in self.datas if d.log.encoder_resolution_rad]
        self.scale = float(min(res)) if res else 1e-6
        self._stacked = []
        for g in self.groups:
            inp = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[self.datas[i].inputs for i in g])
            ts = jnp.asarray(np.stack([self.datas[i].ts for i in g]))
            th = jnp.asarray(np.stack([self.datas[i].theta for i in g]))
            w0 = jnp.asarray([[self.datas[i].omega0, self.datas[i].xi0] for i in g])
            self._stacked.append((inp, ts, th, w0))
        # Multiplies the residuals in the optimiser only: set so that the start cost is O(1), which
        # makes Levenberg-Marquardt's initial damping (lambda = 1) meaningful.
        self.normaliser = 1.0
        self.residuals_u = jax.jit(self._residuals_u)
        self.residuals_x = jax.jit(self._residuals_x)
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
    def _one(self, params, inputs, ts, theta, init, phase):
        o = self.options
        # the flywheel was spinning before the log began: rocking on its steady orbit
        y0 = sj.steady_initial_state(params, inputs, t0=ts[0], gimbal_rate=init[0], xi=init[1], theta=theta[0],
                                     spin_angle=phase, model=o.model)
        step = dict(rtol=o.rtol, atol=o.atol) if o.dt is None else dict(adaptive=False, dt0=o.dt)
        tr = sj.simulate(params, inputs, ts, y0=y0, model=o.model, max_steps=o.max_steps,
                         adjoint=diffrax.ForwardMode() if self.forward else diffrax.RecursiveCheckpointAdjoint(),
                         throw=False, **step)
        if self.kind == "increments":
            r = jnp.diff(tr.theta) - jnp.diff(theta)  # the encoder offset cancels
        else:
            r = tr.theta - theta
            r = r - jnp.mean(r)  # the encoder offset, profiled out
        r = jnp.where(tr.ok, r, 1.0)  # a failed solve is a huge misfit, not a NaN
        return r / self.scale, tr.ok

    def _residuals_params(self, params, phases):
        out = [None] * self.n_logs
        for g, (inp, ts, th, w0) in zip(self.groups, self._stacked):
            ph = phases[jnp.asarray(g)]
            r, _ = jax.vmap(lambda i, t, y, w, p: self._one(params, i, t, y, w, p))(inp, ts, th, w0, ph)
            for k, idx in enumerate(g):
                out[idx] = r[k]
        return jnp.concatenate(out)

    def _residuals_u(self, u):
        params = self.transform.apply(u[: self.n_phys], self.base)
        return self._residuals_params(params, u[self.n_phys:])

    def _value_and_jac_u(self, u):
        """Residuals and their Jacobian in u, exploiting its block structure: each log depends on
        the shared parameters and on its own phase only, so each log needs p + 1 tangents, not
        p + (number of logs)."""
        p = self.n_phys
        u_phys, phases = u[:p], u[p:]
        rows = [None] * self.n_logs
        jac_shared = [None] * self.n_logs
        jac_phase = [None] * self.n_logs

        def one(up, ph, i, t, y, w):
            params = self.transform.apply(up, self.base)
            r, _ = self._one(params, i, t, y, w, ph)
            return r, r

        jac_one = jax.jacfwd(one, argnums=(0, 1), has_aux=True)
        for g, (inp, ts, th, w0) in zip(self.groups, self._stacked):
            (js, jp), r = jax.vmap(lambda ph, i, t, y, w: jac_one(u_phys, ph, i, t, y, w))(
                phases[jnp.asarray(g)], inp, ts, th, w0)
            for k, idx in enumerate(g):
                rows[idx], jac_shared[idx], jac_phase[idx] = r[k], js[k], jp[k]
        r = jnp.concatenate(rows)
        phase_block = jax.scipy.linalg.block_diag(*[jp[:, None] for jp in jac_phase])
        return r, jnp.concatenate([jnp.concatenate(jac_shared, axis=0), phase_block], axis=1)

    def _residuals_x(self, x):
        """Residuals as a function of the physical values (for the covariance)."""
        vals = {n: x[i] for i, n in enumerate(self.transform.names)}
        params = sj.set_params(self.base, vals)
        return self._residuals_params(params, x[self.n_phys:])

    def cost(self, u) -> float:
        r = self.residuals_u(jnp.asarray(u))
        return 0.5 * float(jnp.sum(r**2))

    def initial_phases(self, u_phys) -> np.ndarray:
        """Per-log flywheel phase at the first sample by a coarse grid (the fit refines it)."""
        grid = np.linspace(0, 2 * np.pi, self.options.phase_grid, endpoint=False)
        best = np.zeros(self.n_logs)
        costs = np.full((self.n_logs, grid.size), np.inf)
        for j, ph in enumerate(grid):
            u = np.concatenate([u_phys, np.full(self.n_logs, ph)])
            r = np.asarray(self.residuals_u(jnp.asarray(u)))
            offs = np.cumsum([0] + self.n_per_log)
            for i in range(self.n_logs):
                costs[i, j] = np.sum(r[offs[i]:offs[i + 1]] ** 2)
        best = grid[np.argmin(costs, axis=1)]
        return best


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


SUGGESTIONS = {
    "friction.F_S": "slip transients: speed steps and reversals (the stick-slip start), sampled faster than 1 kHz",
    "friction.F_C": "slip transients: reversals and steps to low drive voltage, sampled faster than 1 kHz",
    "friction.omega_s": "slip transients at several drive voltages (slip speeds across omega_s)",
    "friction.sigma0": "motor-off or constant-rate logs at several flywheel speeds (the stuck-contact resonance)",
    "friction.sigma1": "constant-rate logs near the contact resonance (flywheel speed sweep)",
    "bearing.preload": "logs at several flywheel speeds and gimbal rates (the stiffness depends on the load)",
}


def uncertainty(problem: Problem, u: np.ndarray) -> dict:
    """Gauss-Newton covariance in physical units, scaled by the residual variance."""
    x_phys = problem.transform.to_physical(jnp.asarray(u[: problem.n_phys]), problem.base)
    x = np.concatenate([[float(x_phys[n]) for n in problem.transform.names], u[problem.n_phys:]])
    jac = np.asarray(jax.jacfwd(problem.residuals_x)(jnp.asarray(x)))
    r = np.asarray(problem.residuals_x(jnp.asarray(x)))
    n, p = jac.shape
    dof = max(n - p - problem.n_logs, 1)  # the profiled offsets use one degree of freedom each
    s2 = float(r @ r) / dof
    # relative sensitivities dr/dln(x) = x dr/dx, for conditioning and identifiability
    colscale = np.where(np.abs(x) > 0, np.abs(x), 1.0)
    colscale[problem.n_phys:] = 1.0
    js = jac * colscale
    fisher = js.T @ js
    evals, evecs = np.linalg.eigh(fisher)
    cov_s = np.linalg.pinv(fisher, rcond=1e-14, hermitian=True) * s2
    cov = cov_s * np.outer(colscale, colscale)
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    names = problem.transform.names
    report = []
    cond = float(evals.max() / max(evals.min(), 1e-300))
    for k in range(evals.size):
        # the standard deviation of this combination of relative changes (1 = 100 %)
        rel_sd = math.sqrt(s2 / evals[k]) if evals[k] > 0 else math.inf
        if rel_sd > 0.5 or evals[k] / evals.max() < 1e-12:
            v = evecs[:, k]
            comp = [(names[i] if i < problem.n_phys else f"phase[{i - problem.n_phys}]", float(v[i]))
                    for i in np.argsort(-np.abs(v)) if abs(v[i]) > 0.2]
            lead = [c for c, _ in comp if c in SUGGESTIONS]
            report.append({
                "eigenvalue_ratio": float(evals[k] / evals.max()),
                "relative_std": rel_sd,
                "combination": {c: round(w, 4) for c, w in comp},
                "meaning": "the data constrain this combination of relative changes only weakly",
                "suggested_experiment": "; ".join(SUGGESTIONS[c] for c in lead) or "more varied excitation",
            })
    poorly = [names[i] for i in range(problem.n_phys) if se[i] > 0.5 * abs(x[i])]
    # pairs the data cannot tell apart: only a combination of the two is determined
    correlated = []
    for i in range(problem.n_phys):
        for j in range(i + 1, problem.n_phys):
            if abs(corr[i, j]) > 0.99:
                lead = [n for n in (names[i], names[j]) if n in SUGGESTIONS]
                correlated.append({
                    "pair": [names[i], names[j]], "correlation": float(corr[i, j]),
                    "meaning": "only a combination of these two is determined by the data",
                    "suggested_experiment": "; ".join(dict.fromkeys(SUGGESTIONS[n] for n in lead)) or "more varied excitation",
                })
    return dict(x=x, se=se, cov=cov, corr=corr, s2=s2, dof=dof, condition=cond, weak=report, poorly=poorly,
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
    logs: Sequence[GimbalLog],
    free: Sequence[str] = DEFAULT_FREE,
    *,
    base: sj.SGCMGParams | None = None,
    start: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    options: FitOptions | None = None,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
) -> FitResult:
    """Fit ``free`` parameters to ``logs``.

    base: parameters for everything not free (default: the paper's set; ``--fix`` values go here).
    start: start values of free parameters (default: their values in ``base``).
    checkpoint: a JSON file written atomically after every chunk of iterations; with
    ``resume=True`` an existing checkpoint is continued (same chunking, so the same answer).
    """
    base = sj.paper_params() if base is None else base
    options = options or FitOptions()
    names = [sj.resolve_name(n) for n in free]
    start_vals = {n: float(sj.get_param(base, n)) for n in names}
    for k, v in (start or {}).items():
        start_vals[sj.resolve_name(k)] = float(v)
    # Default search box: a factor DEFAULT_RANGE either side of the start (F_C is a ratio to F_S
    # and needs none).  It keeps a wild Gauss-Newton step from producing a machine that cannot be
    # simulated; a result at the edge of the box is flagged.
    box = {n: (start_vals[n] / DEFAULT_RANGE, start_vals[n] * DEFAULT_RANGE) for n in names if n != "friction.F_C"}
    box.update({sj.resolve_name(k): v for k, v in (bounds or {}).items()})
    # Two stages (a homotopy): angle increments first -- a transient misfit early in a log then
    # does not shift every later sample, so the start is far less rugged -- then the angle itself,
    # whose white-noise model the covariance assumes.
    forward = options.method == "lm"
    stages = [Problem(logs, names, base, box, options, kind="increments", forward=forward),
              Problem(logs, names, base, box, options, kind="angle", forward=forward)]
    problem = stages[-1] if forward else Problem(logs, names, base, box, options, kind="angle")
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
        phases = problem.initial_phases(u_phys)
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
    ci = np.stack([vals - tcrit * se, vals + tcrit * se], axis=1)
    return FitResult(
        names=names, values=vals, stderr=se, ci95=ci, correlation=unc["corr"][:n_phys, :n_phys],
        phases=unc["x"][n_phys:], cost=history[-1], iterations=iterations, converged=converged,
        history=history, identifiability=dict(condition=unc["condition"], weak=unc["weak"], poorly=unc["poorly"],
                                              correlated=unc["correlated"],
                                              residual_std_rad=math.sqrt(unc["s2"]) * problem.scale,
                                              dof=unc["dof"]),
        start=start_vals, problem=problem, u=u, wall_time_s=time.perf_counter() - t_start,
        compile_time_s=compile_time,
    )


def result_document(res: FitResult, *, command: str | None = None) -> dict:
    """The content of fit.json."""
    import sgcmg_jax

    params = {}
    for i, n in enumerate(res.names):
        params[n] = dict(value=float(res.values[i]), stderr=float(res.stderr[i]),
                         ci95=[float(res.ci95[i, 0]), float(res.ci95[i, 1])],
                         unit=sj.PARAMETER_UNITS[n], start=res.start[n])
    truth = {}
    for d in res.problem.datas:
        tp = d.log.metadata.get("true_params") if isinstance(d.log.metadata, dict) else None
        if tp:
            truth = {n: tp.get(n) for n in res.names if n in tp}
    return dict(
        format="sgcmg-fit/1",
        parameters=params,
        correlation=dict(names=res.names, matrix=res.correlation.tolist()),
        nuisances={d.log.label or str(d.log.path): dict(flywheel_phase_rad=float(res.phases[i] % (2 * np.pi)))
                   for i, d in enumerate(res.problem.datas)},
        cost=res.cost, cost_history=res.history, iterations=res.iterations,
        status="converged" if res.converged else "not converged (max iterations reached)",
        method=res.problem.options.method,
        identifiability=res.identifiability,
        true_params_in_logs=truth or None,
        data=[dict(path=str(d.log.path), sha256=d.log.sha256, sidecar_sha256=d.log.sidecar_sha256)
              for d in res.problem.datas],
        fixed={n: v for n, v in sj.params_to_dict(res.problem.base).items() if n not in res.names},
        software=dict(sgcmg_jax=sgcmg_jax.__version__, jax=jax.__version__, diffrax=diffrax.__version__,
                      optimistix=optx.__version__ if hasattr(optx, "__version__") else "?",
                      python=sys.version.split()[0]),
        command=command,
        wall_time_s=res.wall_time_s,
        # the start: phase grid (8 residual evaluations) including the first compile of the model
        setup_time_s=res.compile_time_s,
    )


def write_result(res: FitResult, path, *, command: str | None = None) -> dict:
    doc = result_document(res, command=command)
    _atomic_json(path, doc)
    return doc


def multistart(
    logs: Sequence[GimbalLog],
    free: Sequence[str] = DEFAULT_FREE,
    *,
    n_starts: int = 4,
    spread: float = 2.0,
    seed: int = 0,
    start: Mapping[str, float] | None = None,
    **kw,
) -> tuple[FitResult, list[FitResult]]:
    """Fits from ``n_starts`` points: the given start and log-uniform draws within a factor
    ``spread`` of it (seeded).  Returns the lowest-cost fit and all of them."""
    base = kw.get("base") or sj.paper_params()
    names = [sj.resolve_name(n) for n in free]
    centre = {n: float(sj.get_param(base, n)) for n in names}
    centre.update({sj.resolve_name(k): float(v) for k, v in (start or {}).items()})
    rng = np.random.default_rng(seed)
    starts = [centre]
    for _ in range(n_starts - 1):
        s = {n: centre[n] * float(np.exp(rng.uniform(-np.log(spread), np.log(spread)))) for n in names}
        if "friction.F_C" in s and "friction.F_S" in s and s["friction.F_C"] >= s["friction.F_S"]:
            s["friction.F_C"] = 0.6 * s["friction.F_S"]
        starts.append(s)
    kw.pop("checkpoint", None)
    results = [fit(logs, names, start=s, **kw) for s in starts]
    return min(results, key=lambda r: r.cost), results
