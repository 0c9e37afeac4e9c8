"""The search of a profile side (``_profile``): where the next point goes, and how a bracketed
crossing of the threshold is refined.  Pure numerics on the points found so far, (t, z, v) with
z = sqrt(LR) and v the re-optimised others; the re-optimisation itself is ``_profile``'s.  The
method is stated in ``_profile``'s docstring."""

from __future__ import annotations

import math

import numpy as np

DZ_MAX = 0.8  # the search aims each point at most this much higher in z = sqrt(LR) than the last
OVERSHOOT = 0.1  # ... and, once the threshold is within reach, this much above z_c
GROWTH = 3.0  # a step grows at most this factor (and shrinks at most 1 / 4) from the last
LOG_STEP = 1.0  # the largest step in a log or logit coordinate (a factor e), unless on a plateau
PLATEAU_DZ = 0.1  # a step of LOG_STEP or more that moved z by less than this: a plateau


def _extrapolate(below, t, dv_dt):
    """A warm start at t: the optima of the last two points of ``below`` extrapolated linearly, or
    from the estimate along the Gauss-Newton path ``dv_dt`` where only the estimate is known."""
    ta, _, va = below[-1]
    if len(below) >= 2:
        t1, _, v1 = below[-2]
        return va + (va - v1) * ((t - ta) / (ta - t1))
    return va + (t - ta) * dv_dt


def _parabola(points):
    """(co, t_0, w): z = co[0] s^2 + co[1] s + co[2] in s = (t - t_0) / w through three points (t, z)
    (centred and scaled, so that close points stay well conditioned), or None."""
    ts, zs = np.array([p[0] for p in points]), np.array([p[1] for p in points])
    w = float(np.ptp(ts))
    if len(set(ts.tolist())) < 3 or not np.all(np.isfinite(zs)) or w == 0:
        return None
    t0 = float(ts[1])
    return np.polyfit((ts - t0) / w, zs, 2), t0, w


def _quadratic_root(points, target, t_from, d):
    """The nearest t beyond ``t_from`` in direction ``d`` where the parabola through the three
    ``points`` (t, z) reaches ``target``, or None."""
    fit = _parabola(points)
    if fit is None:
        return None
    co, t0, w = fit
    roots = [t0 + w * float(x.real) for x in np.roots(co - np.array([0.0, 0.0, target])) if abs(x.imag) < 1e-9]
    ahead = [x for x in roots if (x - t_from) * d > 0]
    return min(ahead, key=lambda x: abs(x - t_from)) if ahead else None


def _next_step(below, h, zc, kind, room=math.inf):
    """The next step from the last point of ``below`` (t, z, v), outward: aimed at z_a + DZ_MAX, or
    z_c + OVERSHOOT once that is nearer, by the secant slope of the last two points, shortened where
    the parabola through the last three accelerates; within [h / 4, GROWTH h]; in a log or logit
    coordinate at most LOG_STEP, unless the last step was a plateau (z moved by less than
    PLATEAU_DZ over a step of LOG_STEP or more).  On a plateau whose slope, extended over the
    ``room`` left to the search limit, stays below z_c - OVERSHOOT, the step is that room: straight
    to the limit."""
    (t1, z1, _), (ta, za, _) = below[-2], below[-1]
    d = 1.0 if ta > t1 else -1.0
    target = min(za + DZ_MAX, zc + OVERSHOOT)
    slope = (za - z1) / abs(ta - t1)
    h_new = (target - za) / slope if slope > 0 else GROWTH * h
    if len(below) >= 3 and slope > 0:
        pts = [(p[0], p[1]) for p in below[-3:]]
        fit = _parabola(pts)
        tq = _quadratic_root(pts, target, ta, d)
        if fit is not None and fit[0][0] > 0 and tq is not None:  # convex: |dz/dt| grows outward, either side
            h_new = min(h_new, abs(tq - ta))
    h_new = min(max(h_new, 0.25 * h), GROWTH * h)
    plateau = abs(ta - t1) >= LOG_STEP and abs(za - z1) < PLATEAU_DZ
    if plateau and za + max(slope, 0.0) * room < zc - OVERSHOOT:
        return room
    if kind != "linear" and not plateau:
        h_new = min(h_new, LOG_STEP)
    return h_new


def _refine(solve, root, below, tb, zb, vb, cutb, zc, z_tol, n_pts, max_points, se_t=math.inf):
    """The t where z crosses zc between the last point of ``below`` (a: the converged points under
    the threshold, (t, z, v), outward) and b above it.  Where b is far above (z_b >= 4 z_c, not
    finite, or stopped early as above: a steep wall, e.g. F_C pushed against F_S, where the plain
    secant would crawl from a), the next point extrapolates a's own slope to z_c + OVERSHOOT, within
    10-50 % of the bracket; else the parabola through a's neighbour, a and b (the secant where it
    has no root in the bracket), within 10-90 %.  Warm starts: interpolated between a's and b's
    optima, or extrapolated from a's side where b is far.  Where two points in a row come out
    below at 90 % of the bracket, or twice below against a b stopped early as above, b is solved
    again from a's side to its optimum; if it is then below, it joins
    ``below`` (in place) and t is None: the bracket was void, the search goes on.  Returns
    (t, n_pts).  A point ends it where |z - z_c| < z_tol and also < z_tol se_t times the local slope
    |dz/dt| (to its neighbour across z_c): within z_tol in z and z_tol se_t in t of the crossing."""
    hug = 0
    for _ in range(max_points - n_pts):
        ta, za, va = below[-1]
        far = cutb or not math.isfinite(zb) or zb >= 4 * zc
        hugging = False
        if far:
            f = 0.5
            if len(below) >= 2:
                t1, z1, _ = below[-2]
                slope = (za - z1) / (ta - t1)
                if slope * (tb - ta) > 0:
                    f = min(max((zc + OVERSHOOT - za) / (slope * (tb - ta)), 0.1), 0.5)
        else:
            f = (zc - za) / (zb - za)
            if len(below) >= 2:
                t1, z1, _ = below[-2]
                tq = _quadratic_root([(t1, z1), (ta, za), (tb, zb)], zc, ta, 1.0 if tb > ta else -1.0)
                if tq is not None and 0 < (tq - ta) / (tb - ta) < 1:
                    f = (tq - ta) / (tb - ta)
            hugging = f >= 0.9
            f = min(max(f, 0.1), 0.9)
        t = ta + f * (tb - ta)
        v0 = _extrapolate(below, t, 0.0) if far else va + f * (vb - va)
        v, lr, cut = solve(t, v0)
        n_pts += 1
        z = root(lr)
        if abs(z - zc) < z_tol and not cut:
            # and, where the profile is flatter than the Wald slope 1 / se_t, within z_tol se_t in t
            # of the crossing by the local slope (a flat end would otherwise miss it by far more)
            other = (tb, zb) if z < zc else (ta, za)
            slope = abs(other[1] - z) / abs(other[0] - t) if math.isfinite(other[1]) else math.inf
            if abs(z - zc) <= z_tol * se_t * slope:
                return t, n_pts
        if z < zc:
            below.append((t, z, v))
            hug = hug + 1 if (hugging or cutb) else 0
        else:
            tb, zb, vb, cutb, hug = t, z, v, cut, 0
        if hug >= 2 and n_pts < max_points:
            # twice below at 90 % of the bracket, where the secant put the crossing beyond it, or
            # twice below against a b stopped early as "above": b's own optimum was likely not
            # reached (a slow valley), so it is solved again from the inner side, to its optimum
            # (no early stop: a b cut at LR 24 whose neighbours 1e-5 below it sat at LR 1.9 gave
            # an interval ending at b)
            v2, lr2, cut2 = solve(tb, _extrapolate(below, tb, 0.0), cut=False)
            n_pts += 1
            z2, hug = root(lr2), 0
            if z2 < zc:
                below.append((tb, z2, v2))
                return None, n_pts
            if z2 < zb:
                zb, vb, cutb = z2, v2, cut2
    # budget spent: the secant estimate of the last bracket
    ta, za, _ = below[-1]
    f = min(max((zc - za) / (zb - za), 0.0), 1.0) if math.isfinite(zb) and zb > za else 0.5
    return ta + f * (tb - ta), n_pts
