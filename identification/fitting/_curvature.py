"""The curvature warning: does a parameter's information change within its own interval?

A Wald interval (symmetric or transformed, ``_intervals``) takes the standard error at the estimate
to hold over the whole interval.  Where the information changes across it, the interval's coverage
is off.  For each free parameter i with coordinate t_i (``_intervals.coordinate``: ln x, the logit of
a ratio, or linear, the space its reported Wald interval is built in) the check:

1. takes the fit's Gauss-Newton covariance in the unconstrained variables u (free parameters and
   nuisances), C = s^2 tau (J^T J)^-1 (J = dr/du at the estimate u_hat; s^2 tau as the fit's error
   bars), and g_i = dt_i/du, so that se_t,i = sqrt(g_i^T C g_i);
2. moves to u_+- = u_hat +- h C g_i / se_t,i: the point where t_i = t_hat_i +- h se_t,i to first
   order and every other parameter and nuisance sits at its linearised conditional optimum (the
   Gauss-Newton prediction of the profile; h = ``step``, 1 standard error);
3. evaluates J there (one forward-mode Jacobian per point, 2 p in all, the fit's own compiled
   program) and compares the standard error there with the one at the estimate (the same s^2 tau:
   a change of information, not of the residuals):

       ratio_i = max over +- of max(se_+-/se_0, se_0/se_+-)    (>= 1; 1 for a model linear in t_i).

A parameter whose ratio exceeds ``factor`` (default ``CURVATURE_FACTOR`` = 1.5) is flagged.

Why the others move along C g_i, neither held nor re-optimised: held, a step of one marginal
standard error in t_i lies 1 / sqrt(1 - R_i^2) standard errors outside the confidence region (R_i
the parameter's multiple correlation with the others: ~40 for F_C against omega_s on the bundled
logs, correlation -0.9997), where the information says nothing about the interval; re-optimised
(a profile point) it costs a Levenberg-Marquardt solve per point instead of one Jacobian.  The
linearised optimum is exact for a linear model and first-order right otherwise.

Why 1.5: in the one-parameter model whose standard error changes by a factor r per standard error,
se(t) = se_0 r^((t - t_0) / se_0) (the map phi(t) = int dt / se(t) makes it exactly Gaussian with unit
variance, so the coverage of t_hat +- 1.96 se(t_hat) is a one-dimensional integral), the 95 % Wald
interval covers 0.953 at r = 1.25, 0.933 at r = 1.5, 0.902 at r = 1.7, 0.848 at r = 2 and 0.762 at
r = 2.6 (the gimbal preload's ratio in issue 13: CRLB 0.52 % at the truth, 0.20 % at +0.5 %).
Below 1.5 a Wald interval stays within ~2 points of its nominal 95 %.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._intervals import coordinate

CURVATURE_FACTOR = 1.5
"""A parameter is flagged where its standard error at +-1 SE differs from the one at the estimate
by more than this factor (the module's docstring: a Wald interval then covers < ~93 %)."""

NOT_EVALUATED = "the model could not be evaluated at +-1 SE (non-finite Jacobian): treat the Wald interval as unchecked"


def _inverse_information(jac: np.ndarray) -> np.ndarray:
    """(J^T J)^-1 with column equilibration (the columns mix ln-space parameters and phases in rad);
    a pseudo-inverse, as the fit's covariance, where J^T J is singular."""
    f = jac.T @ jac
    d = np.sqrt(np.clip(np.diag(f), 1e-300, None))
    return np.linalg.pinv(f / np.outer(d, d), rcond=1e-14, hermitian=True) / np.outer(d, d)


def curvature_ratios(
    jacobian: Callable[[np.ndarray], np.ndarray],
    u: np.ndarray,
    t_of_u: Callable,
    variance: float,
    *,
    step: float = 1.0,
) -> list[dict]:
    """The check for every coordinate t_i of ``t_of_u``: the model-independent core.

    Args:
        jacobian: u -> dr/du, shape (n_residuals, n_u).
        u: the estimate, shape (n_u,).
        t_of_u: u -> the p coordinates t (jax-traceable; p <= n_u: the rest of u are nuisances).
        variance: s^2 tau, the residual variance the error bars are scaled by (> 0).
        step: the offset in standard errors of t_i (default 1).

    Returns:
        Per coordinate {"se_t", "se_t_minus", "se_t_plus", "ratio"}: se_t at the estimate and at
        t_hat -+ step se_t (None there, and ratio None, where the Jacobian is not finite or t_i is
        not determined).
    """
    u = np.asarray(u, np.float64)
    g_of = jax.jit(jax.jacfwd(lambda v: jnp.asarray(t_of_u(v))))

    def se_all(jac, at):
        cinv = _inverse_information(jac) * variance
        g = np.asarray(g_of(jnp.asarray(at)))
        return cinv, g, np.sqrt(np.clip(np.einsum("ij,jk,ik->i", g, cinv, g), 0.0, None))

    cov, g0, se0 = se_all(np.asarray(jacobian(u)), u)
    out = []
    for i in range(g0.shape[0]):
        row: dict = dict(se_t=float(se0[i]), se_t_minus=None, se_t_plus=None, ratio=None)
        out.append(row)
        if not (np.isfinite(se0[i]) and se0[i] > 0):
            continue
        du = step * (cov @ g0[i]) / se0[i]
        ratio = 1.0
        for key, sign in (("se_t_minus", -1.0), ("se_t_plus", 1.0)):
            at = u + sign * du
            jac = np.asarray(jacobian(at))
            if not np.all(np.isfinite(jac)):
                ratio = math.inf
                continue
            se = float(se_all(jac, at)[2][i])
            row[key] = se
            ratio = max(ratio, se / se0[i], se0[i] / se) if se > 0 else math.inf
        row["ratio"] = None if not math.isfinite(ratio) else float(ratio)
    return out


def _t_of_u(problem) -> Callable:
    """u -> the coordinates t of the fit's free parameters (``_intervals.coordinate``), traceable."""
    tr = problem.transform
    coords = [coordinate(tr, problem.base, n) for n in tr.names]

    def t_of_u(u):
        x = tr.to_physical(u[: problem.n_phys], problem.base)
        ts = []
        for n, c in zip(tr.names, coords):
            if c.kind == "log":
                ts.append(jnp.log(x[n]))
            elif c.kind == "logit":
                r = x[n] / c.upper
                ts.append(jnp.log(r) - jnp.log1p(-r))
            else:
                ts.append(x[n] / c.scale)
        return jnp.stack(ts)

    return t_of_u


def curvature_check(
    problem, u: np.ndarray, variance: float, *, step: float = 1.0, factor: float = CURVATURE_FACTOR
) -> dict:
    """The curvature warning of a fit (the module's docstring), for ``identifiability["curvature"]``.

    Args:
        problem: the fitted ``Problem`` (its last stage).
        u: the estimate in the unconstrained variables (physical, then nuisances).
        variance: s^2 tau, the variance the fit's error bars are scaled by.
        step: the offset in standard errors (default 1).
        factor: the flagging threshold on the ratio (default ``CURVATURE_FACTOR``).

    Returns:
        {"factor", "step_se", "jacobians", "wall_s", "method", "parameters": {name: {"ratio",
        "se_t", "se_t_minus", "se_t_plus", "flagged", "note"}}}; a ratio of None (the model not
        evaluable at +-1 SE) is flagged with its note.  The problem's remembered Jacobian (the
        estimate's) is restored.
    """
    t0 = time.perf_counter()
    u = np.asarray(u, np.float64)
    r0, j0 = problem.value_and_jac_u(u)
    calls = [0]

    def jacobian(at):
        if np.array_equal(at, u):
            return j0
        calls[0] += 1
        return problem.value_and_jac_u(at)[1]

    try:
        rows = curvature_ratios(jacobian, u, _t_of_u(problem), variance, step=step)
    finally:
        problem.remember_jacobian(u, r0, j0)  # the estimate's, for whatever asks next
    params = {}
    for n, row in zip(problem.transform.names, rows):
        ratio = row["ratio"]
        determined = row["se_t"] > 0 and math.isfinite(row["se_t"])
        if not determined:
            note = "not checked: the parameter is not determined (zero information)"
            flag = False
        elif ratio is None:
            note, flag = NOT_EVALUATED, True
        else:
            flag = ratio > factor
            note = (
                f"the standard error changes by a factor {ratio:.3g} within +-{step:g} SE (above {factor:g}): "
                "the Wald interval's coverage falls short, the profile interval is the one to report"
                if flag
                else ""
            )
        params[n] = dict(row, flagged=flag, note=note)
    return dict(
        factor=factor,
        step_se=step,
        method="Gauss-Newton standard error in the interval's coordinate at t_hat +- step se_t, the other "
        "parameters and nuisances at their linearised conditional optimum (one Jacobian per point)",
        jacobians=calls[0],
        wall_s=time.perf_counter() - t0,
        parameters=params,
    )
