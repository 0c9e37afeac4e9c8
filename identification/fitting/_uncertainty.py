"""Uncertainty and identifiability of a fit: the Gauss-Newton covariance, coloured-residual
correction, and the report of weakly determined parameter combinations."""

from __future__ import annotations

import math

import numpy as np

from ._diagnostics import autocorrelation_time
from ._problem import Problem


def _integrated_autocorrelation_time(segments, max_lag: int = 2000) -> float:
    """tau = 1 + 2 sum_k rho_k of residual segments (``_diagnostics.autocorrelation_time``: the sum
    stops at the first non-positive autocorrelation), averaged over segments weighted by length.
    White residuals give ~1; a Gauss-Newton variance that assumes white residuals is too small by tau."""
    num, den = 0.0, 0
    for r in segments:
        r = np.asarray(r, np.float64)
        if r.size < 8 or not np.any(r - np.mean(r)):
            continue
        num += r.size * autocorrelation_time(r, max_lag)
        den += r.size
    return num / den if den else 1.0


def uncertainty(problem: Problem, u: np.ndarray) -> dict:
    """Gauss-Newton covariance in physical units, scaled by the residual variance.

    With ``FitOptions.coloured_residuals`` (the default) the covariance is further multiplied by the
    residuals' integrated autocorrelation time tau (n / tau effectively independent samples): real
    data carry model error, which is never white, and white-noise error bars would then be too
    narrow by sqrt(tau).  Both are reported (``se`` and ``se_white``)."""
    u = np.asarray(u, np.float64)
    x = problem.x_of_u(u)
    # the fitter's own forward-mode Jacobian (one program for the fit and its error bars)
    r, jac = problem.value_and_jac_x(u)
    dof = problem.dof
    s2 = float(r @ r) / dof
    segments = [row for ri in problem.residual_blocks(r) for row in ri]
    tau = _integrated_autocorrelation_time(segments)
    inflate = max(tau, 1.0) if problem.options.coloured_residuals else 1.0
    # relative sensitivities dr/dln(x) = x dr/dx, for conditioning and identifiability
    colscale = np.where(np.abs(x) > 0, np.abs(x), 1.0)
    names = problem.transform.names
    signed = problem.model.signed
    for i, nm in enumerate(names):
        if nm in signed:  # an offset near 0 has no relative scale: its typical magnitude instead
            colscale[i] = max(abs(x[i]), problem.transform.scales.get(nm, 1.0))
    colscale[problem.n_phys :] = 1.0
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
            comp = [
                (names[i] if i < problem.n_phys else nuis_names[i - problem.n_phys], float(v[i]))
                for i in np.argsort(-np.abs(v))
                if abs(v[i]) > 0.2
            ]
            lead = [c for c, _ in comp if c in suggestions]
            report.append(
                {
                    "eigenvalue_ratio": float(evals[k] / evals.max()),
                    "relative_std": rel_sd,
                    "combination": {c: round(w, 4) for c, w in comp},
                    "meaning": "the data constrain this combination of relative changes only weakly",
                    "suggested_experiment": "; ".join(suggestions[c] for c in lead) or "more varied excitation",
                }
            )
    # relative to the value, except for signed ones (an offset consistent with 0 is determined)
    poorly = [names[i] for i in range(problem.n_phys) if names[i] not in signed and se[i] > 0.5 * abs(x[i])]
    # pairs the data cannot tell apart: only a combination of the two is determined
    correlated = []
    for i in range(problem.n_phys):
        for j in range(i + 1, problem.n_phys):
            if abs(corr[i, j]) > 0.99:
                lead = [n for n in (names[i], names[j]) if n in suggestions]
                correlated.append(
                    {
                        "pair": [names[i], names[j]],
                        "correlation": float(corr[i, j]),
                        "meaning": "only a combination of these two is determined by the data",
                        "suggested_experiment": "; ".join(dict.fromkeys(suggestions[n] for n in lead))
                        or "more varied excitation",
                    }
                )
    return dict(
        u=u,
        x=x,
        se=se,
        se_white=se_white,
        cov=cov,
        corr=corr,
        s2=s2,
        dof=dof,
        tau=tau,
        inflation=inflate,
        condition=cond,
        weak=report,
        poorly=poorly,
        correlated=correlated,
        jac_rank=int(np.sum(evals > evals.max() * 1e-12)),
    )
