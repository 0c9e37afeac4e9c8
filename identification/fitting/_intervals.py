"""The 95 % intervals of a fit: symmetric Wald, Wald in the transformed space, and which to report.

Each free parameter x has a *coordinate* t(x) that maps its physical range onto the whole real line,
the space the fit works in (``_transform.ParameterTransform``) up to a monotone map:

* a positive parameter: t = ln x (x in (0, inf));
* a ratio-paired one (F_C < F_S) whose upper is fixed: t = logit(x / upper) (x in (0, upper));
* a ratio-paired one whose upper is free too: t = ln x (the upper is itself uncertain, so the
  marginal range of x is (0, inf));
* a signed one (an offset): t = x / s, linear.

The Gauss-Newton covariance transforms exactly under a reparametrisation at the same point
(J_t = J_x dx/dt), so the standard error of t is se_t = |dt/dx| se_x (tau inflation included), and
the *transformed Wald* interval x(t_hat +- 1.96 se_t) is asymmetric and never leaves the physical
range.  For a signed parameter it equals the symmetric one.  The symmetric interval x_hat +- 1.96 se_x
(``FitResult.ci95``) stays in fit.json for comparison.  Profile-likelihood intervals
(``identification.profile``) replace both where computed; ``identifiability["intervals"]`` says
for each parameter which one is reported and why.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
from scipy import stats

_T95 = float(stats.norm.ppf(0.975))  # two-sided 95 % quantile of the normal distribution, 1.95996

NOT_IDENTIFIABLE = "not identifiable from these data"


@dataclasses.dataclass(frozen=True)
class Coordinate:
    """t(x) of one parameter: ``kind`` "log", "logit" (x / upper) or "linear" (x / scale)."""

    kind: str
    upper: float = 1.0
    scale: float = 1.0

    def to_t(self, x):
        if self.kind == "log":
            return math.log(x) if x > 0 else -math.inf
        if self.kind == "logit":
            r = x / self.upper
            return math.log(r / (1 - r)) if 0 < r < 1 else (-math.inf if r <= 0 else math.inf)
        return x / self.scale

    def from_t(self, t):
        """x(t); works on floats and on traced jax values."""
        if self.kind == "log":
            return jnp.exp(t) if not isinstance(t, float) else math.exp(min(t, 700.0))
        if self.kind == "logit":
            if isinstance(t, float):
                return self.upper / (1 + math.exp(-max(min(t, 700.0), -700.0)))
            return self.upper / (1 + jnp.exp(-t))
        return t * self.scale

    def dt_dx(self, x: float) -> float:
        if self.kind == "log":
            return 1.0 / x
        if self.kind == "logit":
            r = x / self.upper
            return 1.0 / (self.upper * r * (1 - r))
        return 1.0 / self.scale

    @property
    def physical_range(self) -> tuple[float, float]:
        return {"log": (0.0, math.inf), "logit": (0.0, self.upper)}.get(self.kind, (-math.inf, math.inf))


def coordinate(transform, base, name: str) -> Coordinate:
    """The coordinate of ``name`` in a fit with this ``ParameterTransform`` and base parameters."""
    if name in transform.scales:
        return Coordinate("linear", scale=transform.scales[name])
    up = transform.ratios.get(name)
    if up is not None and up not in transform.names:
        return Coordinate("logit", upper=float(transform.space.get_param(base, up)))
    return Coordinate("log")


def transformed_wald(problem, x: np.ndarray, se: np.ndarray, level_z: float = _T95) -> dict[str, dict]:
    """Per free parameter: its coordinate, se_t = |dt/dx| se_x and the interval x(t_hat +- z se_t).

    x, se: physical values and standard errors (the fit's, tau inflation included), shape (p,).
    Returns {name: {"coordinate", "se_t", "wald", "transformed_wald"}} ([lo, hi], physical units).
    """
    out = {}
    tr = problem.transform
    for i, n in enumerate(tr.names):
        c = coordinate(tr, problem.base, n)
        xi, si = float(x[i]), float(se[i])
        t, st = c.to_t(xi), abs(c.dt_dx(xi)) * si if math.isfinite(si) else math.inf
        lo, hi = (c.from_t(t - level_z * st), c.from_t(t + level_z * st)) if math.isfinite(st) else c.physical_range
        out[n] = dict(
            coordinate=c.kind,
            se_t=st,
            wald=[xi - level_z * si, xi + level_z * si],
            transformed_wald=[float(lo), float(hi)],
        )
    return out


def curvature_flagged(identifiability: dict) -> list[str]:
    """The parameters the curvature check (``_curvature.curvature_check``) flagged: their standard
    error changes by more than its factor within +-1 SE (empty where the check did not run)."""
    cur = (identifiability.get("curvature") or {}).get("parameters") or {}
    return [n for n, c in cur.items() if c.get("flagged")]


def flagged(identifiability: dict, names) -> list[str]:
    """The free parameters the identifiability report flags: poorly determined, in a correlated
    pair, a leading member of a weakly determined combination, or curved (their information changes
    within their interval: ``curvature_flagged``), in the fit's order."""
    out = set(identifiability.get("poorly", [])) | set(curvature_flagged(identifiability))
    for c in identifiability.get("correlated", []):
        out.update(c["pair"])
    for w in identifiability.get("weak", []):
        out.update(k for k in w["combination"] if k in names)
    return [n for n in names if n in out]


def interval_report(identifiability: dict, names, wald: dict[str, dict]) -> dict[str, dict]:
    """The ``identifiability["intervals"]`` entry before any profile: per parameter the Wald
    intervals, the reported one and why."""
    weak = set(flagged(identifiability, names))
    curved = (identifiability.get("curvature") or {}).get("parameters") or {}
    out = {}
    for n in names:
        w = dict(wald[n])
        if w["coordinate"] == "linear":
            why = "Wald (a signed parameter: linear coordinate, the symmetric interval)"
        else:
            space = "log" if w["coordinate"] == "log" else "logit of the ratio"
            why = f"transformed Wald (in {space} space, mapped back: inside the physical range)"
            if n in weak:
                why += "; flagged weak/correlated/poorly/curved: the linearisation may mislead, run a profile"
        c = curved.get(n) or {}
        if c.get("flagged"):
            # a signed parameter's symmetric interval is a linearisation too: the same advice
            why += f"{'' if w['coordinate'] != 'linear' else '; run a profile'} (curvature: {c['note']})"
        w.update(reported="transformed_wald", ci95_reported=list(w["transformed_wald"]), why=why)
        out[n] = w
    return out


def reported_interval(identifiability: dict, name: str, fallback) -> tuple[float | None, float | None, str]:
    """(lo, hi, tag) of the reported 95 % interval of ``name`` (None: a side the profile never
    crossed); ``fallback``: the symmetric interval, for results made without an interval report."""
    iv = (identifiability.get("intervals") or {}).get(name)
    if iv is None:
        return float(fallback[0]), float(fallback[1]), "Wald"
    lo, hi = iv["ci95_reported"]
    tag = {"transformed_wald": "log-Wald" if iv["coordinate"] != "linear" else "Wald", "profile": "profile"}
    t = str(tag.get(iv["reported"], iv["reported"]))
    if iv["coordinate"] == "logit" and iv["reported"] == "transformed_wald":
        t = "logit-Wald"
    return lo, hi, t


def interval_table_lines(identifiability: dict) -> list[str]:
    """Lines for ``FitResult.table``: which interval is reported, and the parameters a profile
    declared not identifiable."""
    ivs = identifiability.get("intervals") or {}
    if not ivs:
        return []
    lines = [
        "95 % intervals: log-Wald/logit-Wald = Wald in the fit's transformed space, mapped back "
        "(asymmetric, inside the physical range); profile = likelihood ratio (re-optimised); "
        "symmetric Wald in fit.json (ci95)"
    ]
    for n, iv in ivs.items():
        if iv["reported"] == "profile" and iv.get("profile_status") == NOT_IDENTIFIABLE:
            lines.append(f"{n}: {NOT_IDENTIFIABLE} ({iv['why']})")
    cur = (identifiability.get("curvature") or {}).get("parameters") or {}
    for n in curvature_flagged(identifiability):
        c, iv = cur[n], ivs.get(n, {})
        size = f"by a factor {c['ratio']:.3g}" if c.get("ratio") is not None else "(not evaluable there)"
        factor = identifiability["curvature"]["factor"]
        head = f"curvature: {n}'s standard error changes {size} within +-1 SE (flagged above {factor:g})"
        if iv.get("reported") == "profile":
            lines.append(f"{head}: its profile interval is reported")
        else:
            lines.append(f"{head}: its Wald interval may not cover 95 %; profile it (sgcmg fit --profile-flagged)")
    weak = [n for n, iv in ivs.items() if iv["reported"] != "profile" and "run a profile" in iv["why"]]
    if weak:
        lines.append(
            f"flagged, interval from a linearisation: {', '.join(weak)}: profile them for intervals to "
            "believe (sgcmg fit --profile-flagged, identification.profile)"
        )
    return lines


def bound_text(v) -> str:
    """One bound of an interval for the table: a number, or "open" for a side never crossed."""
    return "open" if v is None else f"{v:.6g}"


def interval_entries(identifiability: dict, name: str) -> dict:
    """The interval entries of one parameter in fit.json's "parameters" (beside the symmetric
    ``ci95``): ``ci95_transformed``, ``ci95_reported`` and ``interval`` (which one); where the
    curvature check ran, ``curvature_ratio`` (its ratio, None where not evaluable) and
    ``curvature_flagged``."""
    iv = (identifiability.get("intervals") or {}).get(name)
    if iv is None:
        return {}
    out = dict(ci95_transformed=iv["transformed_wald"], ci95_reported=iv["ci95_reported"], interval=iv["reported"])
    c = ((identifiability.get("curvature") or {}).get("parameters") or {}).get(name)
    if c is not None:
        out.update(curvature_ratio=c["ratio"], curvature_flagged=bool(c["flagged"]))
    return out
