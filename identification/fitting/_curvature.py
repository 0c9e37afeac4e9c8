"""The curvature warning: does a parameter's information change within its own interval?

A Wald interval (symmetric or transformed, ``_intervals``) takes the standard error at the estimate
to hold over the whole interval.  Where the information changes across it, the interval's coverage
is off.  For each free parameter i with coordinate t_i (``_intervals.coordinate``: ln x, the logit of
a ratio, or linear, the space its reported Wald interval is built in) the check takes the fit's
Gauss-Newton covariance in the unconstrained variables u (free parameters and nuisances),
C = s^2 tau (J^T J)^-1 (J = dr/du at the estimate u_hat; s^2 tau as the fit's error bars), and
g_i = dt_i/du, so that se_t,i = sqrt(g_i^T C g_i), and follows the path

    u(h) = u_hat + h d_i,    d_i = step C g_i / se_t,i,

on which t_i = t_hat_i + h step se_t,i to first order and every other parameter and nuisance sits at
its linearised conditional optimum (the Gauss-Newton prediction of the profile; ``step`` = 1
standard error).  Along it the standard error se_t,i(h) (the same s^2 tau: a change of information,
not of the residuals) is measured two ways:

* **slope** (every parameter): s_i = d ln se_t,i / dh at h = 0, exactly to first order from the
  residuals alone.  With v = (J^T J)^-1 g_i (so d_i = c v, c = step s^2 tau / se_t,i) the derivative of
  se^2 = s^2 tau g^T (J^T J)^-1 g is s^2 tau (2 g'^T v - 2 (J v)^T (J' v)), and J' v = r''[d_i, d_i] / c:
  only the second derivative of the residuals along d_i enters, not the whole Jacobian's change.  It
  is taken from the residuals at the same points as below, r''[d, d] ~ r(u+d) + r(u-d) - 2 r(u), and
  g' ~ (g(u+d) - g(u-d)) / 2: two evaluations of the fit's compiled residuals per parameter (each
  about a third of a Jacobian).  ``slope_ratio = exp(|s_i|)``, the factor per ``step`` standard errors
  of the model the threshold is calibrated in (below), where it is exact up to the second
  difference's error (the slope comes out 2 (cosh x - 1) / x for x = ln r: the ratio +0.6 % at
  r = 1.5, +3 % at 2).
* **Jacobians** (a parameter whose slope ratio lies within ``SCREEN_BAND`` of ``factor``, where
  the decision could turn on the difference): the forward-mode Jacobian at u(+-1) (the fit's
  compiled Levenberg-Marquardt step's, ``_jacobian_of``) and

       ratio_i = max over +- of max(se_+-/se_0, se_0/se_+-)    (>= 1; 1 for a model linear in t_i),

  which also sees what the slope cannot: a standard error that changes faster on one side (on the
  bundled main job omega_s 1.66 against its slope ratio 1.49).

The reported ratio is the Jacobians' where they were made, else the slope ratio; a parameter whose
ratio exceeds ``factor`` (default ``CURVATURE_FACTOR`` = 1.2) is flagged.

Why the others move along C g_i, neither held nor re-optimised: held, a step of one marginal
standard error in t_i lies 1 / sqrt(1 - R_i^2) standard errors outside the confidence region (R_i
the parameter's multiple correlation with the others: ~40 for F_C against omega_s on the bundled
logs, correlation -0.9997), where the information says nothing about the interval; re-optimised
(a profile point) it costs a Levenberg-Marquardt solve per point instead of one Jacobian.  The
linearised optimum is exact for a linear model and first-order right otherwise.

Why 1.2: in the one-parameter model whose standard error changes by a factor r per standard error,
se(t) = se_0 r^((t - t_0) / se_0) (the map phi(t) = int dt / se(t) makes it exactly Gaussian with unit
variance, so the coverage of t_hat +- 1.96 se(t_hat) is a one-dimensional integral), the 95 % Wald
interval covers 0.953 at r = 1.25, 0.933 at r = 1.5, 0.902 at r = 1.7, 0.848 at r = 2 and 0.762 at
r = 2.6 (the gimbal preload's ratio in issue 13: CRLB 0.52 % at the truth, 0.20 % at +0.5 %).  But the
check sees the ratio at the estimate, r^(se(t_hat) / se_0), which is smallest exactly where the Wald
interval misses (an estimate on the informative side, its interval too narrow to reach the truth).
The rule "the profile where the ratio exceeds f, the Wald interval elsewhere" (the profile is exact
in this model) then covers, at its worst over r, 0.887 at f = 1.5 (r = 2.45), 0.913 at 1.3, 0.926
at f = 1.2 (r = 1.29) and 0.932 at 1.15 (``tests/test_curvature.py`` integrates it).  Measured on
issue 13's designed set (``benchmarks/interval_coverage.py``, 40 seeds): the preload's Wald
interval covered 29/40; 13 seeds had ratios 1.22-1.49, below the old 1.5, and 7 of them missed.

Why the screen: a Jacobian costs what a Levenberg-Marquardt iteration does, about three residual
evaluations, so 2 per parameter add a large share to a fit of ~20 iterations; the slope costs 2
residual evaluations per parameter, and only a parameter near the threshold needs the Jacobians'
answer.  Both take the fit's compiled programs (``_jacobian_of``): the check compiles none of its
own but a small one for dt/du.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._intervals import coordinate

CURVATURE_FACTOR = 1.2
"""A parameter is flagged where its standard error at +-1 SE differs from the one at the estimate
by more than this factor (the module's docstring: the reported interval, the profile where flagged,
then covers >= ~93 % in the one-parameter model whatever its curvature)."""

SCREEN_BAND = (1.12, 4.0 / 3.0)
"""A parameter whose slope ratio lies in [factor / SCREEN_BAND[0], factor * SCREEN_BAND[1]] ([1.07,
1.6] at 1.2) gets the two-sided Jacobians: on the bundled main job the slope ratio fell short of the
Jacobians' by a factor up to 1.12 (F_C, at a ratio near 3), and the second difference overstates a
large ratio (3 % at 2); outside the band the flag is the same either way."""

NOT_EVALUATED = "the model could not be evaluated at +-1 SE (non-finite Jacobian): treat the Wald interval as unchecked"

NOT_EVALUATED_RESIDUALS = (
    "the model could not be evaluated at +-1 SE (a failed solve or non-finite residuals): treat the Wald "
    "interval as unchecked"
)


def _inverse_information(jac: np.ndarray) -> np.ndarray:
    """(J^T J)^-1 with column equilibration (the columns mix ln-space parameters and phases in rad);
    a pseudo-inverse, as the fit's covariance, where J^T J is singular."""
    f = jac.T @ jac
    d = np.sqrt(np.clip(np.diag(f), 1e-300, None))
    return np.linalg.pinv(f / np.outer(d, d), rcond=1e-14, hermitian=True) / np.outer(d, d)


def _dt_du_of(t_of_u: Callable | None) -> Callable[[np.ndarray], np.ndarray]:
    """points (m, n_u) -> dt/du at each, shape (m, p, n_u): ``t_of_u``'s Jacobian, one compiled call."""
    if t_of_u is None:
        raise ValueError("give t_of_u (u -> the coordinates t) or dt_du (points -> dt/du)")
    f = jax.jit(jax.vmap(jax.jacfwd(lambda v: jnp.asarray(t_of_u(v)))))
    return lambda pts: np.asarray(f(jnp.asarray(np.asarray(pts, np.float64))))


def _standard_errors(cov: np.ndarray, g: np.ndarray) -> np.ndarray:
    return np.sqrt(np.clip(np.einsum("ij,jk,ik->i", g, cov, g), 0.0, None))


def _paths(jac: np.ndarray, u: np.ndarray, dt_du: Callable, variance: float, step: float, p: int | None = None) -> dict:
    """What both checks share: (J^T J)^-1, g_i and se_t,i at the estimate, v_i = (J^T J)^-1 g_i and
    c_i (d_i = c_i v_i), the points u_hat + d_i, u_hat - d_i (rows 2 i, 2 i + 1; u_hat itself for a
    coordinate not determined) and dt/du there."""
    finv = _inverse_information(np.asarray(jac))
    # dt/du at the estimate from a call of the points' shape (2 p rows): one program serves both
    n_t = int(np.shape(dt_du(u[None]))[1]) if p is None else p
    g0 = dt_du(np.repeat(u[None], 2 * n_t, axis=0))[0]
    se0 = _standard_errors(finv * variance, g0)
    todo = [i for i in range(g0.shape[0]) if np.isfinite(se0[i]) and se0[i] > 0]
    vs = np.zeros_like(g0)
    cs = np.zeros(g0.shape[0])
    for i in todo:
        vs[i], cs[i] = finv @ g0[i], step * variance / se0[i]
    d = cs[:, None] * vs
    points = np.stack([u + d, u - d], axis=1).reshape(-1, u.size)
    return dict(finv=finv, g0=g0, se0=se0, todo=todo, vs=vs, cs=cs, points=points, gs=dt_du(points))


def curvature_ratios(
    jacobian: Callable[[np.ndarray], np.ndarray],
    u: np.ndarray,
    t_of_u: Callable | None,
    variance: float,
    *,
    step: float = 1.0,
    which: Sequence[int] | None = None,
    dt_du: Callable[[np.ndarray], np.ndarray] | None = None,
    paths: dict | None = None,
) -> list[dict]:
    """The two-sided Jacobian check for the coordinates t_i of ``t_of_u``: the model-independent core.

    Args:
        jacobian: u -> dr/du, shape (n_residuals, n_u).
        u: the estimate, shape (n_u,).
        t_of_u: u -> the p coordinates t (jax-traceable; p <= n_u: the rest of u are nuisances);
            ignored where ``dt_du`` is given.
        variance: s^2 tau, the residual variance the error bars are scaled by (> 0).
        step: the offset in standard errors of t_i (default 1).
        which: the coordinates to check (default all); the others' rows carry se_t only.
        dt_du: points (m, n_u) -> dt/du there, shape (m, p, n_u) (default: ``t_of_u`` differentiated).
        paths: the points already laid out by ``curvature_slopes``' caller (internal; default: laid
            out here from the estimate's Jacobian).

    Returns:
        Per coordinate {"se_t", "se_t_minus", "se_t_plus", "ratio"}: se_t at the estimate and at
        t_hat -+ step se_t (None there, and ratio None, where the Jacobian is not finite, t_i is
        not determined or not in ``which``).
    """
    u = np.asarray(u, np.float64)
    if paths is None:
        paths = _paths(np.asarray(jacobian(u)), u, _dt_du_of(t_of_u) if dt_du is None else dt_du, variance, step)
    se0 = paths["se0"]
    out = [dict(se_t=float(s), se_t_minus=None, se_t_plus=None, ratio=None) for s in se0]
    for i in range(se0.size) if which is None else which:
        if i not in paths["todo"]:
            continue
        row, ratio = out[i], 1.0
        for key, k in (("se_t_minus", 2 * i + 1), ("se_t_plus", 2 * i)):
            jac = np.asarray(jacobian(paths["points"][k]))
            if not np.all(np.isfinite(jac)):
                ratio = math.inf
                continue
            se = float(_standard_errors(_inverse_information(jac) * variance, paths["gs"][k, i][None])[0])
            row[key] = se
            ratio = max(ratio, se / se0[i], se0[i] / se) if se > 0 else math.inf
        row["ratio"] = None if not math.isfinite(ratio) else float(ratio)
    return out


def curvature_slopes(
    residuals: Callable[[list[np.ndarray]], list[np.ndarray | None]],
    jac: np.ndarray,
    u: np.ndarray,
    t_of_u: Callable | None,
    variance: float,
    *,
    step: float = 1.0,
    dt_du: Callable[[np.ndarray], np.ndarray] | None = None,
    paths: dict | None = None,
) -> list[dict]:
    """The slope of ln se_t along each coordinate's path (the module's docstring), from residuals only.

    Args:
        residuals: a list of points u -> their residual vectors (None for a point where the model
            cannot be evaluated); called once, with the estimate first, then u_hat + d_i, u_hat - d_i
            for each determined coordinate (so that a caller may dispatch them all before waiting
            for any).
        jac: dr/du at the estimate, shape (n_residuals, n_u).
        u: the estimate, shape (n_u,).
        t_of_u: u -> the p coordinates t, as for ``curvature_ratios`` (ignored where ``dt_du`` is given).
        variance: s^2 tau (> 0).
        step: the half-width of the second difference in standard errors of t_i (default 1).
        dt_du: points (m, n_u) -> dt/du there, shape (m, p, n_u) (default: ``t_of_u`` differentiated).
        paths: as for ``curvature_ratios`` (internal).

    Returns:
        Per coordinate {"se_t", "slope", "slope_ratio"}: se_t at the estimate, d ln se_t / d(t / se_t)
        (per standard error) and exp(|slope| step), the factor se_t changes by over ``step`` standard
        errors to first order (None, both, where t_i is not determined or a point not evaluable).
    """
    u = np.asarray(u, np.float64)
    jac = np.asarray(jac)
    if paths is None:
        paths = _paths(jac, u, _dt_du_of(t_of_u) if dt_du is None else dt_du, variance, step)
    se0, todo, pts, gs = paths["se0"], paths["todo"], paths["points"], paths["gs"]
    out = [dict(se_t=float(s), slope=None, slope_ratio=None) for s in se0]
    rs = residuals([u] + [pts[k] for i in todo for k in (2 * i, 2 * i + 1)])
    r0 = rs[0]
    for j, i in enumerate(todo):
        rp, rm = rs[1 + 2 * j], rs[2 + 2 * j]
        if r0 is None or rp is None or rm is None:
            continue
        v, c = paths["vs"][i], paths["cs"][i]
        gprime = (gs[2 * i, i] - gs[2 * i + 1, i]) / 2.0  # d g_i / dh
        d2r = np.asarray(rp) - 2.0 * np.asarray(r0) + np.asarray(rm)  # r''[d_i, d_i]
        dphi = variance * (2.0 * gprime @ v - (2.0 / c) * (jac @ v) @ d2r)
        s = dphi / (2.0 * se0[i] ** 2)  # d ln se_t / dh, h = 1 at step standard errors
        if not math.isfinite(s):
            continue
        out[i].update(slope=float(s / step), slope_ratio=math.exp(min(abs(s), 700.0)))  # capped: finite, flagged
    return out


@eqx.filter_jit
def _coordinate_jacobians(core, kinds: tuple, uppers, scales, points):
    """dt/du of the fit's coordinates at each of ``points`` (m, n_u): one program per problem
    structure, compiled once per process (the core's arrays and the coordinates' constants traced)."""
    tr, n_phys = core.transform, core.spec.n_phys

    def t_of_u(u):
        x = tr.to_physical(u[:n_phys], core.base)
        ts = []
        for j, (n, kind) in enumerate(zip(tr.names, kinds)):
            if kind == "log":
                ts.append(jnp.log(x[n]))
            elif kind == "logit":
                r = x[n] / uppers[j]
                ts.append(jnp.log(r) - jnp.log1p(-r))
            else:
                ts.append(x[n] / scales[j])
        return jnp.stack(ts)

    return jax.vmap(jax.jacfwd(t_of_u))(points)


def _dt_du(problem) -> Callable[[np.ndarray], np.ndarray]:
    """points -> dt/du of the fit's free parameters' coordinates (``_intervals.coordinate``)."""
    tr = problem.transform
    coords = [coordinate(tr, problem.base, n) for n in tr.names]
    kinds = tuple(c.kind for c in coords)
    # numpy arrays, traced by the program: jnp.asarray of a list would run (and compile) a stack
    uppers = np.asarray([c.upper if c.kind == "logit" else 1.0 for c in coords], np.float64)
    scales = np.asarray([c.scale if c.kind == "linear" else 1.0 for c in coords], np.float64)
    return lambda pts: np.asarray(
        _coordinate_jacobians(problem.core, kinds, uppers, scales, np.asarray(pts, np.float64))
    )


def _evaluable_residuals(problem) -> Callable[[list[np.ndarray]], list[np.ndarray | None]]:
    """Points -> residual vectors by the fit's compiled evaluation, every point dispatched before
    the first is waited for; None where a solve failed or a residual is not finite."""

    def residuals(points):
        outs = [problem.evaluate(p) for p in points]
        res = []
        for r, preds in outs:
            r = np.asarray(r)
            ok = all(bool(np.all(np.asarray(flag))) for _, flag in preds) and bool(np.all(np.isfinite(r)))
            res.append(r if ok else None)
        return res

    return residuals


def _jacobian_of(problem) -> Callable[[np.ndarray], np.ndarray]:
    """u -> dr/du by a program the fit compiled: for a Levenberg-Marquardt fit its solver's first
    step from u (optimistix linearises the start there; the step's Jacobian is the fit's one-pass
    forward-mode one, ``Problem.value_and_jac_u``'s), since the fit itself never needs the
    stand-alone Jacobian program (its error bars take the solver's last Jacobian) and that
    program's trace and compile (~1 CPU-s warm, ~7 cold on the main job) would cost more than the
    Jacobians it serves; else ``Problem.value_and_jac_u``."""
    from ._optimisers import LMRunner

    if problem.options.method != "lm" or not problem.forward:
        return lambda at: problem.value_and_jac_u(at)[1]
    runner = LMRunner(problem)

    def jacobian(at):
        runner.chunk(np.asarray(at, np.float64), LMRunner.initial_state, 1)
        last = runner.residuals_and_jacobian(at)
        return problem.value_and_jac_u(at)[1] if last is None else last[1]

    return jacobian


def curvature_check(
    problem,
    u: np.ndarray,
    variance: float,
    *,
    step: float = 1.0,
    factor: float = CURVATURE_FACTOR,
    method: str = "screened",
    residuals: np.ndarray | jax.Array | None = None,
) -> dict:
    """The curvature warning of a fit (the module's docstring), for ``identifiability["curvature"]``.

    Args:
        problem: the fitted ``Problem`` (its last stage).
        u: the estimate in the unconstrained variables (physical, then nuisances).
        variance: s^2 tau, the variance the fit's error bars are scaled by.
        step: the offset in standard errors (default 1).
        factor: the flagging threshold on the ratio (default ``CURVATURE_FACTOR``).
        method: "screened" (default: the slope for every parameter, the two-sided Jacobians where
            the slope ratio lies within ``SCREEN_BAND`` of ``factor``) or "jacobians" (the two-sided
            Jacobians for every parameter, 2 p Jacobians).
        residuals: ``problem.evaluate(u)``'s residual vector where already at hand (the fit's
            result has it; default: evaluated here).  It must be that program's, not the
            Jacobian's: the second difference takes all three points from one program.

    Returns:
        {"factor", "step_se", "method", "jacobians", "evaluations", "wall_s", "cpu_s", "parameters":
        {name: {"ratio", "ratio_from", "slope", "slope_ratio", "se_t", "se_t_minus", "se_t_plus",
        "flagged", "note"}}}: ``ratio_from`` "jacobians" or "slope", which gave ``ratio``; se_t_minus
        and se_t_plus where the Jacobians were made (None otherwise); a ratio of None (the model not
        evaluable at +-1 SE) is flagged with its note.  The problem's remembered Jacobian (the
        estimate's) is restored.

    Raises:
        ValueError: an unknown ``method``.
    """
    if method not in ("screened", "jacobians"):
        raise ValueError(f"method = {method!r}: use 'screened' (default) or 'jacobians'")
    t0, c0 = time.perf_counter(), time.process_time()
    u = np.asarray(u, np.float64)
    r0, j0 = problem.value_and_jac_u(u)
    calls = [0]
    dt_du = _dt_du(problem)
    jacobian_at = _jacobian_of(problem)

    def jacobian(at):
        if np.array_equal(at, u):
            return j0
        calls[0] += 1
        return jacobian_at(at)

    p = problem.n_phys
    evaluations = 0
    paths = _paths(j0, u, dt_du, variance, step, problem.n_phys)
    try:
        if method == "screened":
            evaluate = _evaluable_residuals(problem)
            if residuals is not None:  # the estimate's, from the caller: one evaluation fewer
                known = np.asarray(residuals)
                evaluate = lambda pts, ev=evaluate: [known] + ev(pts[1:])  # noqa: E731
            slopes = curvature_slopes(evaluate, j0, u, None, variance, step=step, paths=paths)
            evaluations = int(residuals is None) + 2 * len(paths["todo"])
            lo, hi = factor / SCREEN_BAND[0], factor * SCREEN_BAND[1]
            which = [i for i, s in enumerate(slopes) if s["slope_ratio"] is not None and lo <= s["slope_ratio"] <= hi]
        else:
            slopes = [dict(slope=None, slope_ratio=None) for _ in range(p)]
            which = list(range(p))
        rows = curvature_ratios(jacobian, u, None, variance, step=step, which=which, paths=paths)
    finally:
        problem.remember_jacobian(u, r0, j0)  # the estimate's, for whatever asks next
    params = {}
    for i, (n, row, sl) in enumerate(zip(problem.transform.names, rows, slopes)):
        by_jac = i in which
        ratio = row["ratio"] if by_jac else sl["slope_ratio"]
        determined = row["se_t"] > 0 and math.isfinite(row["se_t"])
        if not determined:
            note = "not checked: the parameter is not determined (zero information)"
            flag = False
        elif ratio is None:
            note, flag = (NOT_EVALUATED if by_jac else NOT_EVALUATED_RESIDUALS), True
        else:
            flag = ratio > factor
            note = (
                f"the standard error changes by a factor {ratio:.3g} within +-{step:g} SE (above {factor:g}): "
                "the Wald interval's coverage falls short, the profile interval is the one to report"
                if flag
                else ""
            )
        params[n] = dict(
            ratio=ratio,
            ratio_from="jacobians" if by_jac else "slope",
            slope=sl["slope"],
            slope_ratio=sl["slope_ratio"],
            se_t=row["se_t"],
            se_t_minus=row["se_t_minus"],
            se_t_plus=row["se_t_plus"],
            flagged=flag,
            note=note,
        )
    how = (
        "Gauss-Newton standard error in the interval's coordinate along t_hat +- step se_t, the other "
        "parameters and nuisances at their linearised conditional optimum: "
    )
    how += (
        "its log-slope there from the residuals at +-step (2 evaluations per parameter), and the Jacobians at "
        f"+-step where the slope ratio lies in [{factor / SCREEN_BAND[0]:.3g}, {factor * SCREEN_BAND[1]:.3g}]"
        if method == "screened"
        else "the Jacobians at +-step (2 per parameter)"
    )
    return dict(
        factor=factor,
        step_se=step,
        method=how,
        jacobians=calls[0],
        evaluations=evaluations,
        wall_s=time.perf_counter() - t0,
        cpu_s=time.process_time() - c0,
        parameters=params,
    )
