"""Profile-likelihood intervals of a fitted result (``profile``).

For a free parameter x with coordinate t (``_intervals.coordinate``: ln x, logit of a ratio, or
linear), the profile is the least cost with t held and every other free parameter and nuisance
re-optimised:

    C_p(t) = min over the others of C(t, others),   C = 0.5 sum r^2 (the fit's residuals).

Under Gaussian residuals with variance s^2 (the fit's estimate, SSR / dof), multiplied by the
residuals' autocorrelation time tau where the fit inflates its error bars for coloured residuals
(``FitOptions.coloured_residuals``), the likelihood-ratio statistic is

    LR(t) = 2 (C_p(t) - C_hat) / (s^2 tau),

and the 95 % interval is {x : LR <= chi2_1(0.95) = 3.841}.  The interval follows a curved valley,
is invariant under any monotone reparametrisation and, for a model linear in its parameters,
equals the Wald interval exactly (LR = ((x - x_hat) / se)^2 then).

How it is computed: from t_hat, each side is stepped in t; each point is re-optimised with the
fit's Levenberg-Marquardt (``_optimisers.LMRunner``, the same solver and Jacobian, the held value
passed as an argument so that nothing is recompiled between points).

* Steps.  The first aims at z = sqrt(LR) = DZ_MAX (0.8) by the Wald slope dz/dt = 1 / se_t; each
  next one at z_a + DZ_MAX, or at z_c + OVERSHOOT (z_c = sqrt(3.841), OVERSHOOT = 0.1) once that is
  nearer, by the secant slope of the last two points, shortened to where the parabola through the
  last three reaches the target when z accelerates (convex), so that a growing slope does not throw
  the point far past z_c; a step changes by a factor within [1/4, 3] and, in a log or logit
  coordinate, is at most 1 (a factor e).
* Plateau.  Where a step of 1 or more moved z by less than PLATEAU_DZ (0.1), the cap of 1 is lifted
  (the step may triple), and where that step's slope, extended to the search limit, stays below
  z_c - OVERSHOOT the next point is the limit itself, so that a "not identifiable" side reaches its
  limit in few points; a step that would stop short of the limit by less than half a step goes to
  the limit.  The verdict
  is unchanged in kind: a side is open only if its last point, at the search limit itself, is still
  below the threshold (a rise and fall entirely between two points is missed, at any step size).
* Warm starts.  The first point from the estimate moved along the Gauss-Newton path of the
  conditional optimum, dv/dt = -(J_v^T J_v)^-1 J_v^T J_t (J the fit's Jacobian at the estimate, in
  the held problem's variables v and t: exact for a linear model); later ones from the last two
  optima extrapolated linearly.  Where an extrapolated start lies above RETRY_LR z_c^2 = 1e4 z_c^2
  (where the model may fail to simulate: a flat, huge misfit), the point starts from its
  neighbour's optimum instead if that costs less there; one that ends above it all the same is
  solved again from the neighbour.
* Points below.  A search point whose LR is below the threshold stops once a chunk lowers LR by
  less than LOOSE lr_tol (10 lr_tol, 0.1 by default) instead of ``lr_tol``: an unconverged cost
  bounds the profile's from above, so the point is certainly below (an open side's verdict
  stands), and it only steers the next step.  Points of the crossing's refinement run to
  ``lr_tol``.
* Points far above.  A point is stopped early, as above the threshold, once LR > CUT_LR z_c^2
  (z > 2 z_c) and its last chunk of LM iterations lowered LR by less than 1 / CUT_CHUNKS (1/4) of
  LR - z_c^2: the outer end of a bracket only has to lie above.  Its LR is then an upper bound of
  the profile's there (reported in the curve as found; ``Profile.points_cut`` counts them).  That
  it lies above is a judgement from LM's rate, not a bound: LM's decrease shrinks from chunk to
  chunk, so that at the present rate more than 4 further chunks would be needed to come down to
  the threshold; the budget of ``max_iterations_per_point`` would have ended it above as well
  unless the rate held for most of that budget.
* Crossing.  The first point with z >= z_c brackets the crossing with the last one below.  Where
  that outer point is far above (z >= 4 z_c, or stopped early), the next point extrapolates the
  inner side's slope to z_c + OVERSHOOT, within 10-50 % of the bracket; else it is the root of the
  parabola through the inner point's neighbour and the bracket (the secant's where it has none),
  within 10-90 %; until a point with |z - z_c| < z_tol (not stopped early) is found: that point is
  the endpoint.  Two points in a row below at 90 % of the bracket suggest that the outer point's
  optimum was not reached (a slow valley, the LM budget spent): it is solved again from the inner
  side, and if it is then below the search goes on outward from it.
* Accuracy.  The endpoint's z is within z_tol of z_c, and within z_tol se_t |dz/dt| (the local
  slope, to the neighbour across z_c), so that its t is within z_tol se_t of the crossing (z_tol /
  1.96 of the Wald half-width) where the profile is flatter than the Wald slope 1 / se_t too.
  The default z_tol = 0.03 (1.5 % of the half-width) moves the interval's level by at most
  2 phi(1.96) z_tol ~ 0.35 percentage points.  It is the refinement's tolerance, not the
  profile's accuracy: a point stops when a chunk lowers LR by less than ``lr_tol`` (0.01), and in a
  flat valley (F_C against omega_s on the bundled logs) the same point reached from different warm
  starts differs by up to ~0.5 in LR, ~0.1 in z at the threshold; a tighter z_tol chases that
  error with more points.

A side that reaches the search limit (the fit's search box, or a factor 1e4 of the value where there
is none) without crossing is reported as "not identifiable from these data" on that side, not as a
number.

Where F_C is fitted as a ratio below a free F_S, its profile holds F_C itself (not the ratio) and
re-optimises w = ln(F_S - F_C) in place of F_S, so that F_C < F_S holds at every point.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from .._errors import FitSpecError
from ._intervals import NOT_IDENTIFIABLE, coordinate, flagged
from ._optimisers import LMRunner
from ._profile_search import DZ_MAX, _extrapolate, _next_step, _refine

SEARCH_FACTOR = 1e4  # a log-coordinate side ends at this factor from the value where no box is set
LOGIT_SPAN = 15.0  # a logit-coordinate side: ratios down to ~3e-7 of the upper, up to 1 - 3e-7
# the fit found a cost this much (in LR units) above a profile point: it had not converged
LOWER_COST_LR = 0.1
CUT_LR = 4.0  # a point is stopped as "above" once LR > CUT_LR z_c^2 and its last chunk lowered
CUT_CHUNKS = 4.0  # LR by less than 1 / CUT_CHUNKS of its excess over the threshold
RETRY_LR = 1e4  # a point above RETRY_LR z_c^2 from an extrapolated start is retried from its neighbour
LOOSE = 10.0  # a search point already below the threshold stops at LOOSE lr_tol (LR units) a chunk


def _chi2_1(level: float) -> float:
    """The ``level`` quantile of chi-squared with one degree of freedom (= z_{(1+level)/2}^2)."""
    return float(stats.chi2.ppf(level, 1))


@dataclasses.dataclass
class Profile:
    """The profile of one parameter (made by ``profile``).

    Attributes:
        name: the parameter.
        coordinate: the kind of coordinate t it was profiled in (``_intervals.coordinate``): "log"
            (ln x), "logit" (of x / upper) or "linear" (x / scale).
        value: the fit's estimate (physical units).
        threshold: the LR threshold chi2_1(level).
        values: the physical values profiled (ascending), shape (k,).
        statistic: LR at ``values``, shape (k,).
        z: its signed root (negative below the estimate), shape (k,).
        interval: (lo, hi), physical units; None on a side that never crossed (then ``status`` is "not
            identifiable from these data").
        sides: per side "crossed" or why not.
        status: the verdict on the interval.
        search_limits: (lo, hi), physical units: how far each side searched.
        lower_cost: the lowest cost found on the profile where it lies below the fit's by more than 0.1
            LR units (the fit had not converged), else None.
        lower_cost_at: the parameter value (physical units) of ``lower_cost``, else None.
        lm_iterations: LM iterations the profile took (its cost).
        points: profile points computed.
        wall_s: wall time of the profile (s).
        points_cut: points stopped early as certainly above the threshold (their LR is an upper
            bound: a bracket's outer end needs no converged optimum).
    """

    name: str
    coordinate: str
    value: float
    threshold: float
    values: np.ndarray
    statistic: np.ndarray
    z: np.ndarray
    interval: tuple[float | None, float | None]
    sides: dict[str, str]
    status: str
    search_limits: tuple[float, float]
    lower_cost: float | None
    lower_cost_at: float | None
    lm_iterations: int
    points: int
    wall_s: float
    points_cut: int = 0

    def to_json(self) -> dict:
        return dict(
            coordinate=self.coordinate,
            value=self.value,
            threshold=self.threshold,
            interval=list(self.interval),
            status=self.status,
            sides=self.sides,
            search_limits=list(self.search_limits),
            lower_cost=self.lower_cost,
            lower_cost_at=self.lower_cost_at,
            lm_iterations=self.lm_iterations,
            points=self.points,
            wall_s=self.wall_s,
            points_cut=self.points_cut,
            curve=dict(values=self.values.tolist(), statistic=self.statistic.tolist(), z=self.z.tolist()),
        )


def _u_of_log(tr, name, logx):
    """The fit's unconstrained u of a positive parameter from ln x (jax-traceable)."""
    if name in tr.bounds:
        lo, hi = tr.bounds[name]
        s = (logx - math.log(lo)) / (math.log(hi) - math.log(lo))
        return jnp.log(s) - jnp.log1p(-s)
    return logx


class _Held:
    """The fit's residuals with parameter ``i`` held at coordinate t: a stand-in for ``Problem``
    that ``LMRunner`` drives.  Variables v: u without entry i (with w = ln(F_S - F_C) in F_S's slot
    where F_C is held below a free F_S).  The held t rides in the runner's argument beside the
    normaliser, so one compiled solver serves every point of the profile."""

    def __init__(self, problem, i: int, coord):
        tr = problem.transform
        self.problem, self.i, self.coord = problem, i, coord
        self.options, self.n_residuals = problem.options, problem.n_residuals
        name = tr.names[i]
        up = tr.ratios.get(name)
        self.j = tr.names.index(up) if up in tr.names else None
        self.jv = None if self.j is None else (self.j if self.j < i else self.j - 1)
        self.normaliser = np.array([problem.normaliser, 0.0])

        def u_i(t):
            if coord.kind == "log":
                return _u_of_log(tr, name, t)
            return t  # logit of a fixed-upper ratio and linear: t is the fit's own u

        def embed(v, t):
            u = jnp.concatenate([v[:i], jnp.reshape(u_i(t), (1,)), v[i:]])
            if self.j is not None:
                fs = self._upper(t, v[self.jv])
                u = u.at[self.j].set(_u_of_log(tr, up, jnp.log(fs)))
                u = u.at[i].set(t - jnp.log(fs - jnp.exp(t)))  # logit(F_C / F_S)
            return u

        self.embed = jax.jit(embed)

        @jax.custom_jvp
        def residuals(v, t):
            return problem._residuals_u(embed(v, t))

        @residuals.defjvp
        def _jvp(primals, tangents):
            # the fit's one-pass forward-mode Jacobian (Problem's), chained through the embedding
            (v, t), (dv, dt) = primals, tangents
            u, du = jax.jvp(embed, (v, t), (dv, dt))
            r, jac = problem._value_and_jac_u(u)
            return r, jac @ du

        self.lm_fn_aux = lambda v, a: (residuals(v, a[1]) * a[0], None)

    def lm_args(self):
        """The argument of ``lm_fn_aux``: the pair (the normaliser, the held t)."""
        return jnp.asarray(self.normaliser)

    def _upper(self, t, w):
        """F_S from the held ln F_C = t and the free w: F_S = L + (H - L) sigmoid(w) within F_S's
        box (lo, H), L = max(F_C, lo), so that F_C < F_S and the box both hold for every w;
        F_S = F_C + e^w where F_S has no box."""
        b = self.problem.transform.bounds.get(self.problem.transform.names[self.j])
        if b is None:
            return jnp.exp(t) + jnp.exp(w)
        low = jnp.maximum(jnp.exp(t), b[0])
        return low + (b[1] - low) * jax.nn.sigmoid(w)

    def start(self, u, t) -> np.ndarray:
        """v from a full u of the fit (the held entry dropped; F_S's slot as w)."""
        v = np.delete(np.asarray(u, np.float64), self.i)
        if self.j is not None:
            tr = self.problem.transform
            fs = float(tr.to_physical(jnp.asarray(u[: self.problem.n_phys]), self.problem.base)[tr.names[self.j]])
            fc = math.exp(t)
            b = tr.bounds.get(tr.names[self.j])
            if b is None:
                v[self.jv] = math.log(max(fs - fc, 1e-9 * fs))
            else:
                low = max(fc, b[0])
                f = min(max((fs - low) / (b[1] - low), 1e-9), 1 - 1e-9)
                v[self.jv] = math.log(f / (1 - f))
        return v

    def tangent(self, v, t, u=None) -> np.ndarray:
        """dv/dt of the Gauss-Newton conditional optimum at (v, t): -(J_v^T J_v)^-1 J_v^T J_t, J the
        residuals' Jacobian in (v, t) (the fit's, chained through the embedding); zeros where it is
        not finite.

        ``u``: the fit's own u of the point (v, t), where known (the estimate): the Jacobian the fit
        remembered there is used.  embed(v, t) is the same point only to rounding (t and v are u
        transformed and back), so it would miss that Jacobian and compile and run another program."""
        if u is None:
            u = self.embed(jnp.asarray(v), jnp.asarray(t))
        _, jac = self.problem.value_and_jac_u(np.asarray(u))
        ev, et = jax.jacfwd(self.embed, argnums=(0, 1))(jnp.asarray(v), jnp.asarray(t, jnp.float64))
        jv, jt = jac @ np.asarray(ev), jac @ np.asarray(et)
        dv = -np.linalg.lstsq(jv, jt, rcond=None)[0]
        return dv if np.all(np.isfinite(dv)) else np.zeros_like(dv)

    def cost(self, v, t) -> float:
        return self.problem.cost(self.embed(jnp.asarray(v), jnp.asarray(t)))


def _limits(tr, base, name, coord, t_hat, se_t) -> tuple[float, float]:
    if coord.kind == "log":
        lo, hi = t_hat - math.log(SEARCH_FACTOR), t_hat + math.log(SEARCH_FACTOR)
        if name in tr.bounds:
            blo, bhi = (math.log(b) for b in tr.bounds[name])
            m = 1e-3 * (bhi - blo)  # the bounded transform's u is infinite at the box
            lo, hi = max(lo, blo + m), min(hi, bhi - m)
        up = tr.ratios.get(name)
        if up is not None and up in tr.bounds:  # F_C held below a free F_S: F_S's box caps it
            bhi = math.log(tr.bounds[up][1])
            hi = min(hi, bhi - 1e-3)
        return lo, hi
    if coord.kind == "logit":
        return t_hat - LOGIT_SPAN, t_hat + LOGIT_SPAN
    span = 1e3 * max(se_t if math.isfinite(se_t) else 0.0, abs(t_hat), 1.0)
    return t_hat - span, t_hat + span


def flagged_parameters(result) -> list[str]:
    """The free parameters of ``result`` (a ``FitResult``) whose Wald intervals its identifiability
    report flags: poorly determined, in a correlated pair, leading a weak combination, or curved (the
    curvature check: their information changes within their interval).  These are the ones
    ``profile(result)`` profiles by default, and ``sgcmg fit`` after a converged fit.

    Returns:
        Their names, in the fit's order (empty where nothing is flagged).
    """
    return flagged(result.identifiability, result.names)


def profile(
    result,
    names: Sequence[str] | str | None = None,
    *,
    level: float = 0.95,
    max_points: int = 25,
    z_tol: float = 0.03,
    max_iterations_per_point: int = 30,
    chunk: int = 2,
    lr_tol: float = 1e-2,
    progress: bool = False,
) -> dict[str, Profile]:
    """Profile-likelihood intervals of ``result`` (an ``identification.FitResult``).

    A point is done when a chunk lowers the cost by less than ``FitOptions.stagnation_rtol`` of it and
    less than ``lr_tol`` in LR units, or rejects every step after progress.  The result's report is
    updated in place: ``result.identifiability["intervals"][name]`` then reports the profile interval
    (or "not identifiable from these data") and ``result.identifiability["profiles"][name]`` holds the
    curve, so that ``write_result`` and ``FitResult.table`` show them.

    Args:
        result: the ``FitResult`` to profile.
        names: the free parameters to profile; None (default): those the identifiability report flags
            (poorly determined, in a correlated pair, leading a weak combination); "all": every free one.
        level: the confidence level (default 0.95; threshold chi2_1(level) on LR = 2 dC / (s^2 tau)).
        max_points: profile points per side, refinements included (default 25).
        z_tol: the crossing is refined until |sqrt(LR) - sqrt(threshold)| < z_tol (default 0.03: the
            endpoint within ~z_tol standard errors in t of the crossing; see the module's docstring).
        max_iterations_per_point: the LM budget of one point (default 30).
        chunk: how often (iterations) a point's stagnation test runs (default 2).
        lr_tol: the stagnation test's floor in LR units (default 0.01).
        progress: print each point (value, LR, LM iterations) as it is done (default False).

    Returns:
        {name: Profile}.

    Raises:
        FitSpecError: a name that is not a free parameter of the fit, ``level`` outside (0, 1),
            ``max_points`` < 2, or ``z_tol`` / ``lr_tol`` <= 0.
    """
    problem = result.rebuild_problem()
    if names is None:
        todo = flagged_parameters(result)
    elif isinstance(names, str) and names == "all":
        todo = list(result.names)
    else:
        if isinstance(names, str):
            names = [names]
        todo = []
        for n in names:
            try:
                rn = problem.model.resolve_name(n)
            except (KeyError, ValueError):
                rn = n
            if rn not in result.names:
                raise FitSpecError(f"cannot profile {n!r}: not a free parameter of this fit (free: {result.names})")
            todo.append(rn)
    if not (isinstance(level, float) and 0 < level < 1):
        raise FitSpecError(f"level = {level!r}: must be a number in (0, 1), e.g. 0.95")
    if not (isinstance(max_points, int) and max_points >= 2):
        raise FitSpecError(f"max_points = {max_points!r}: must be a whole number >= 2")
    if not (z_tol > 0 and lr_tol > 0):
        raise FitSpecError(f"z_tol = {z_tol!r}, lr_tol = {lr_tol!r}: must be > 0")
    idf = result.identifiability
    var = idf["residual_std"] ** 2 * idf["error_bar_inflation"] ** 2  # s^2 tau, residual units
    crit = _chi2_1(level)
    u_hat = np.asarray(result.u, np.float64)
    c_hat = problem.cost(u_hat)
    out = {}
    for n in todo:
        if progress:
            print(f"profile {n} ...", flush=True)
        out[n] = _profile_one(
            result, n, u_hat, c_hat, var, crit, max_points, z_tol, max_iterations_per_point, chunk, lr_tol, progress
        )
    _record(result, out, level)
    return out


def _profile_one(result, name, u_hat, c_hat, var, crit, max_points, z_tol, max_its, chunk, lr_tol, progress) -> Profile:
    t0 = time.perf_counter()
    problem = result.rebuild_problem()
    tr = problem.transform
    i = tr.names.index(name)
    coord = coordinate(tr, problem.base, name)
    x_hat = float(result.values[i])
    t_hat = coord.to_t(x_hat)
    se_t = abs(coord.dt_dx(x_hat)) * float(result.stderr[i])
    limits = _limits(tr, problem.base, name, coord, t_hat, se_t)
    held = _Held(problem, i, coord)
    runner = LMRunner(held)  # type: ignore[arg-type]  # duck-typed: options, n_residuals, lm_fn_aux, lm_args
    stag = problem.options.stagnation_rtol
    zc = math.sqrt(crit)
    # ref: the lowest cost seen; where a profile point undercuts the fit (a fit stopped on a flat
    # floor), later points are measured from it and every LR is recomputed from it at the end
    stats = {"its": 0, "cut": 0, "fell_back": False, "step": LMRunner.initial_state, "ref": c_hat, "ref_t": t_hat}
    pts: list[tuple[float, float]] = [(t_hat, c_hat)]

    def solve(t, v0, cut=True, loose=False, fallback=None):
        """Re-optimise at t from v0 (from ``fallback`` where v0's LR exceeds RETRY_LR z_c^2 and
        fallback's cost is lower): (v, LR, cut); cut: stopped early as certainly above (CUT_*);
        loose: a point whose LR is below the threshold may stop at LOOSE lr_tol per chunk."""
        held.normaliser = np.array([problem.normaliser, t])
        v, its, idle, moved, was_cut = np.asarray(v0, np.float64), 0, 0, False, False
        stats["step"] = LMRunner.initial_state  # a converged neighbour's trust region may be tiny
        c_prev = held.cost(v, t)
        if fallback is not None and 2.0 * (c_prev - stats["ref"]) / var > RETRY_LR * crit:
            c_fb = held.cost(fallback, t)
            if c_fb < c_prev:
                v, c_prev = np.asarray(fallback, np.float64), c_fb
                stats["fell_back"] = True
        while its < max_its:
            v, stats["step"], done, conv = runner.chunk(v, stats["step"], min(chunk, max_its - its))
            its += done
            c = held.cost(v, t)
            # A chunk of only rejected steps (no decrease at all) after progress: LM is at the
            # floor (its own step test rarely fires there).  Before any progress it is LM shrinking
            # a too large trust region, not convergence (that point would sit too high and cut the
            # interval short): one more chunk.  A small decrease ends the point too (the fit's
            # stagnation test).
            idle = idle + 1 if c >= c_prev else 0
            moved = moved or c < c_prev
            small = 0 < c_prev - c <= min(stag * abs(c), 0.5 * lr_tol * var)
            # far above the threshold and descending slowly: the point only has to be known to lie
            # above (a bracket's outer end), not where its optimum is
            lr_c, drop = 2.0 * (c - stats["ref"]) / var, 2.0 * (c_prev - c) / var
            far = cut and moved and lr_c > CUT_LR * crit and 0 <= drop * CUT_CHUNKS < lr_c - crit
            # below the threshold already (an upper bound of the profile's LR there): a search point
            # only steers the next step, and needs z to ~0.03, not the crossing's accuracy
            small = small or (loose and moved and lr_c < crit and 0 < drop <= LOOSE * lr_tol)
            c_prev = min(c, c_prev)
            if far:
                was_cut = True
                break
            if conv or small or (idle and moved) or idle >= 2:
                break
        stats["its"] += its
        stats["cut"] += was_cut
        if c_prev < stats["ref"]:
            stats["ref"], stats["ref_t"] = c_prev, t
        lr = 2.0 * (c_prev - stats["ref"]) / var
        pts.append((t, c_prev))
        if progress:
            tag = ", cut: above" if was_cut else ""
            print(f"  {name} = {float(coord.from_t(float(t))):.6g}: LR {lr:.3f} ({its} LM iterations{tag})", flush=True)
        return v, lr, was_cut

    def root(lr):
        return math.sqrt(max(lr, 0.0)) if math.isfinite(lr) else math.inf

    v_hat = held.start(u_hat, t_hat)
    dv_dt = held.tangent(v_hat, t_hat, u=u_hat)  # the Gauss-Newton path of the optimum at the estimate
    crossing, sides = {}, {}
    h0 = _first_step(se_t, t_hat, coord.kind)
    for side, d in (("upper", 1.0), ("lower", -1.0)):
        limit = limits[0] if d < 0 else limits[1]
        # below: the converged points of this side below the threshold, (t, z, v), outward
        below = [(t_hat, 0.0, v_hat)]
        h, n_pts = h0, 0
        sides[side] = "search limit reached without crossing"
        while True:
            if n_pts >= max_points:
                sides[side] = f"no crossing within {max_points} points"
                break
            ta, za, va = below[-1]
            tb = ta + d * h
            # a step that would stop short of the limit by less than half a step goes to the limit
            at_limit = (tb + 0.5 * d * h - limit) * d >= 0
            if at_limit:
                tb = limit
            v0 = _extrapolate(below, tb, dv_dt)
            stats["fell_back"] = False
            vb, lr, cutb = solve(tb, v0, loose=True, fallback=va if len(below) > 1 else None)
            n_pts += 1
            if lr > RETRY_LR * crit and len(below) > 1 and not stats["fell_back"]:
                # an extrapolated start can land where the model fails to simulate (a flat, huge
                # misfit LM cannot leave): before taking it as the crossing, start from the neighbour
                # (not below that: a point merely far above is the same from either start)
                vb2, lr2, cut2 = solve(tb, va, loose=True)
                n_pts += 1
                if lr2 < lr:
                    vb, lr, cutb = vb2, lr2, cut2
            zb = root(lr)
            if zb >= zc:
                t_star, n_pts = _refine(solve, root, below, tb, zb, vb, cutb, zc, z_tol, n_pts, max_points, se_t)
                if t_star is None:  # the outer point, solved again, lies below: search on from it
                    if below[-1][0] == limit:
                        break
                    h = _next_step(below, h, zc, coord.kind, room=abs(limit - below[-1][0]))
                    continue
                crossing[side] = t_star
                sides[side] = "crossed"
                break
            if at_limit:
                break
            below.append((tb, zb, vb))
            h = _next_step(below, h, zc, coord.kind, room=abs(limit - tb))
    return _assemble(name, coord, x_hat, t_hat, c_hat, var, crit, pts, crossing, sides, limits, stats, t0)


def _first_step(se_t: float, t_hat: float, kind: str) -> float:
    """The first step in t: aimed at z = DZ_MAX by the Wald slope 1 / se_t, at most a factor e^0.5
    in a log or logit coordinate."""
    h0 = min(max(DZ_MAX * se_t, 1e-6 * max(abs(t_hat), 1.0)), 0.5 if kind != "linear" else math.inf)
    return h0 if math.isfinite(h0) else 0.1 * max(abs(t_hat), 1.0)


def _assemble(name, coord, x_hat, t_hat, c_hat, var, crit, pts, crossing, sides, limits, stats, t0) -> Profile:
    """The ``Profile`` of the points found (LR measured from the lowest cost seen)."""
    pts.sort()
    ts = np.array([p[0] for p in pts])
    lrs = 2.0 * (np.array([p[1] for p in pts]) - stats["ref"]) / var
    vals = np.array([float(coord.from_t(float(t))) for t in ts])
    z = np.sign(ts - t_hat) * np.sqrt(np.clip(lrs, 0, None))
    lo = float(coord.from_t(crossing["lower"])) if "lower" in crossing else None
    hi = float(coord.from_t(crossing["upper"])) if "upper" in crossing else None
    status = "identified" if len(crossing) == 2 else NOT_IDENTIFIABLE
    lower = float(stats["ref"]) if 2.0 * (c_hat - stats["ref"]) / var > LOWER_COST_LR else None
    return Profile(
        name=name,
        coordinate=coord.kind,
        value=x_hat,
        threshold=crit,
        values=vals,
        statistic=lrs,
        z=z,
        interval=(lo, hi),
        sides=sides,
        status=status,
        search_limits=(float(coord.from_t(limits[0])), float(coord.from_t(limits[1]))),
        lower_cost=lower,
        lower_cost_at=None if lower is None else float(coord.from_t(float(stats["ref_t"]))),
        lm_iterations=stats["its"],
        points=len(pts) - 1,
        wall_s=time.perf_counter() - t0,
        points_cut=stats["cut"],
    )


def _record(result, profiles: dict[str, Profile], level: float) -> None:
    """Write the profiles into the result's report (which interval is reported, and why)."""
    idf = result.identifiability
    ivs = idf.setdefault("intervals", {})
    docs = idf.setdefault("profiles", {})
    for n, pr in profiles.items():
        docs[n] = pr.to_json()
        iv = ivs.setdefault(n, {})
        iv["profile"] = list(pr.interval)
        iv["profile_status"] = pr.status
        iv["reported"] = "profile"
        iv["ci95_reported"] = list(pr.interval)
        thr = f"LR = 2 dC / (s^2 tau) <= chi2_1({level:g}) = {pr.threshold:.3f}"
        if pr.status == NOT_IDENTIFIABLE:
            open_sides = [s for s, v in pr.sides.items() if v != "crossed"]
            iv["why"] = (
                f"profile likelihood ({thr}): {NOT_IDENTIFIABLE}: on the {' and '.join(open_sides)} side "
                f"the statistic stays below the threshold up to the search limit {pr.search_limits}"
            )
        else:
            iv["why"] = (
                f"profile likelihood ({thr}, the others re-optimised): follows the curved valley of the "
                "cost, invariant to the parametrisation; the Wald intervals are kept for comparison"
            )
        if pr.lower_cost is not None:
            iv["why"] += (
                f"; the profile found a lower cost ({pr.lower_cost:.6g} at {pr.name} = {pr.lower_cost_at:.6g}) "
                "than the fit: the fit had stopped on a flat floor, LR is measured from the lower cost, and a "
                "side finished before it was found may be too narrow: refit from there and profile again"
            )
