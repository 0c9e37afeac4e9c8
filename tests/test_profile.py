"""Intervals of a fit: Wald in the transformed space and profile likelihood (issue 18).

References independent of the code: closed-form linear least squares (where profile and Wald
coincide exactly), the closed-form profile of a model linear in all but one parameter, and finite
differences of the residuals in the transformed coordinate.  The fits run through the fitter
itself (``identification.fit``) on closed-form plug-ins (``tests/profile_models.py``), never
started at the truth.
"""

from __future__ import annotations

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest
from profile_models import LinearModel, RiseModel, rise_profile_ssr, toy_log
from scipy.optimize import brentq

import identification as idn

CHI2 = 3.841458820694124
# converged_se=0: these fits are compared with closed forms to 1e-7, so they run to LM's own test,
# not to the default statistical stop (within 0.05 standard errors of the minimum)
OPTS = idn.FitOptions(progress=False, coloured_residuals=False, converged_se=0)
T_LIN = np.linspace(0.0, 3.0, 200)
T_RISE = np.linspace(0.05, 1.0, 40)


@pytest.fixture(scope="module")
def linear_fit():
    m = LinearModel()
    lg = toy_log(m, dict(F_S=2.0, F_C=1.0, offset=0.5), T_LIN, 0.05, seed=1)
    res = idn.fit([lg], model=m, start=dict(F_S=3.0, F_C=0.6, offset=0.1), options=OPTS)
    return res, lg


def _rise_fit(k_true, noise, seed, options=OPTS):
    m = RiseModel()
    lg = toy_log(m, dict(A=1.0, k=k_true), T_RISE, noise, seed)
    return idn.fit([lg], model=m, start=dict(A=0.7, k=1.6 * k_true), options=options), lg


def test_linear_model_profile_equals_wald_equals_closed_form(linear_fit, tmp_path):
    res, lg = linear_fit
    # closed form: ordinary least squares on the basis, s^2 = SSR / (n - p)
    g1, g2 = LinearModel.basis(T_LIN)
    X = np.column_stack([g1, g2, np.ones_like(T_LIN)])
    beta, *_ = np.linalg.lstsq(X, lg.y, rcond=None)
    r = lg.y - X @ beta
    s2 = r @ r / (T_LIN.size - 3)
    se = np.sqrt(s2 * np.diag(np.linalg.inv(X.T @ X)))
    np.testing.assert_allclose(res.values, beta, rtol=1e-7)
    np.testing.assert_allclose(res.stderr, se, rtol=1e-6)
    prof = idn.profile(res, "all", z_tol=1e-5, lr_tol=1e-8)
    assert set(prof) == {"F_S", "F_C", "offset"}
    for i, n in enumerate(res.names):
        lo, hi = prof[n].interval
        assert prof[n].status == "identified"
        # profile (F_C held below a free F_S included) == symmetric Wald, to 1e-4 of a std. error
        assert abs(lo - (beta[i] - 1.959963984540054 * se[i])) < 1e-4 * se[i], n
        assert abs(hi - (beta[i] + 1.959963984540054 * se[i])) < 1e-4 * se[i], n
        # the profile's own points lie on the closed-form parabola LR = ((x - x_hat) / se)^2
        p = prof[n]
        np.testing.assert_allclose(p.statistic, ((p.values - beta[i]) / se[i]) ** 2, atol=1e-6)
    iv = res.identifiability["intervals"]
    # transformed Wald: asymmetric for the log-coordinate F_S, the symmetric one for the signed offset
    lo, hi = iv["F_S"]["transformed_wald"]
    assert lo > 0 and (hi - res.values[0]) > (res.values[0] - lo)
    np.testing.assert_allclose(iv["offset"]["transformed_wald"], iv["offset"]["wald"], rtol=1e-12)
    # fit.json: the symmetric interval stays, the reported one is the profile
    doc = idn.write_result(res, tmp_path / "fit.json")
    back = json.loads((tmp_path / "fit.json").read_text())
    assert back["parameters"]["F_S"]["interval"] == "profile"
    assert back["parameters"]["F_S"]["ci95"] == doc["parameters"]["F_S"]["ci95"]
    assert back["identifiability"]["profiles"]["F_C"]["status"] == "identified"
    assert "profile" in res.table().splitlines()[1]
    # the plot: one panel per profile (curve, threshold, intervals)
    from sgcmg_cli.profile_plot import plot_profiles

    assert plot_profiles(res, tmp_path / "p.png") and (tmp_path / "p.png").stat().st_size > 10_000


def test_nonlinear_profile_matches_the_closed_form_profile():
    res, lg = _rise_fit(2.0, 0.1, seed=3)
    prof = idn.profile(res, ["k"], z_tol=1e-4, lr_tol=1e-7)["k"]
    # for fixed k the model is linear in A: the profile SSR in closed form, its crossings by brentq
    kh = float(res.values[1])
    s2 = res.identifiability["residual_std"] ** 2
    ssr_min = rise_profile_ssr(kh, T_RISE, lg.y)

    def f(k):
        return rise_profile_ssr(k, T_RISE, lg.y) - ssr_min - CHI2 * s2

    lo, hi = brentq(f, kh / 100, kh, xtol=1e-12), brentq(f, kh, 100 * kh, xtol=1e-12)
    assert abs(prof.interval[0] / lo - 1) < 1e-4 and abs(prof.interval[1] / hi - 1) < 1e-4
    # asymmetric, and not the Wald interval: the curvature of the valley matters here
    wald = res.identifiability["intervals"]["k"]["wald"]
    assert abs(wald[0] - lo) > 0.05 * (hi - lo)
    assert prof.lm_iterations > 0 and prof.points >= 4 and prof.lower_cost is None


def test_flat_side_is_reported_not_identifiable():
    # k = 40 on t >= 0.05: the rise is over before the data start, so k has no upper bound
    res, _ = _rise_fit(40.0, 0.05, seed=3)
    prof = idn.profile(res, ["k"])["k"]
    assert prof.interval[0] is not None and prof.interval[1] is None
    assert prof.status == "not identifiable from these data"
    assert prof.sides == {"lower": "crossed", "upper": "search limit reached without crossing"}
    assert np.all(prof.statistic[prof.values > res.values[1]] < CHI2)  # flat all the way
    table = res.table()
    assert "not identifiable from these data" in table and "open]" in table
    assert res.identifiability["intervals"]["k"]["ci95_reported"][1] is None


def _fd_se_in_coordinate(res, name, to_t, from_t):
    """The Gauss-Newton std. error of t(name) from central differences of the residuals in t
    (the other parameters as they are: the physical values), s^2 from the fit."""
    pr = res.rebuild_problem()
    x = np.array(res.values, np.float64)
    i = res.names.index(name)
    t0 = to_t(x[i])
    cols = []
    for j in range(len(x)):
        h = 1e-6 * max(abs(x[j]), 1.0)
        if j == i:
            xp, xm = x.copy(), x.copy()
            xp[j], xm[j] = from_t(t0 + 1e-6), from_t(t0 - 1e-6)
            h = 1e-6
        else:
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
        rp = np.asarray(pr.residuals_x(jnp.asarray(xp)))
        rm = np.asarray(pr.residuals_x(jnp.asarray(xm)))
        cols.append((rp - rm) / (2 * h))
    J = np.column_stack(cols)
    s2 = res.identifiability["residual_std"] ** 2
    return math.sqrt(s2 * np.linalg.inv(J.T @ J)[i, i])


def test_transformed_wald_stays_in_the_physical_range():
    # high noise: the symmetric interval of k reaches below 0, the log-space one cannot
    res, _ = _rise_fit(2.0, 0.6, seed=5)
    iv = res.identifiability["intervals"]["k"]
    assert iv["wald"][0] < 0 < iv["transformed_wald"][0]
    se_t = _fd_se_in_coordinate(res, "k", math.log, math.exp)
    assert abs(iv["se_t"] / se_t - 1) < 1e-5
    kh = res.values[1]
    np.testing.assert_allclose(
        iv["transformed_wald"], [kh * math.exp(-1.96 * se_t), kh * math.exp(1.96 * se_t)], rtol=1e-3
    )
    # flagged (std. error > 50 %): the report says so and recommends a profile
    assert "k" in res.identifiability["poorly"] and "run a profile" in iv["why"]
    line = next(ln for ln in res.table().splitlines() if ln.startswith("flagged, interval from a linearisation:"))
    assert "k" in line.split(":")[1].replace(" ", "").split(",")
    # names=None profiles exactly the flagged ones (the curvature check's too: identification.fitting._curvature)
    flagged = {"k"} | {n for c in res.identifiability["correlated"] for n in c["pair"]}
    flagged |= {n for n, c in res.identifiability.get("curvature", {}).get("parameters", {}).items() if c["flagged"]}
    assert set(idn.profile(res, max_points=2)) == flagged


def test_logit_coordinate_of_a_ratio_below_a_fixed_upper():
    # F_S fixed: F_C / F_S is a bounded ratio, its transformed Wald stays inside (0, F_S)
    m = LinearModel()
    lg = toy_log(m, dict(F_S=2.0, F_C=1.9, offset=0.5), T_LIN[:40], 0.3, seed=2)
    res = idn.fit([lg], ["F_C", "offset"], model=m, base=dict(F_S=2.0, F_C=1.0, offset=0.5), options=OPTS)
    iv = res.identifiability["intervals"]["F_C"]
    assert iv["coordinate"] == "logit"
    assert 0 < iv["transformed_wald"][0] < iv["transformed_wald"][1] < 2.0
    se_t = _fd_se_in_coordinate(res, "F_C", lambda x: math.log(x / (2 - x)), lambda t: 2 / (1 + math.exp(-t)))
    assert abs(iv["se_t"] / se_t - 1) < 1e-5
    assert "logit-Wald" in res.table()


def test_a_profile_starts_from_the_jacobian_the_fit_remembered(linear_fit, monkeypatch):
    """The Gauss-Newton tangent at the estimate uses the Jacobian the fit remembered there: profiling
    every parameter (F_C held below a free F_S among them) runs no Jacobian program of the fit's.
    The estimate carried through the held embedding is the same point only to rounding, so looking
    it up there missed, and a fresh process compiled that program only for this (on the main job:
    benchmarks/results/compile_breakdown_c398c4d.json)."""
    import identification.fitting._problem as problem_module

    res, _ = linear_fit
    calls = []
    original = problem_module._value_and_jac

    def counted(core, u):
        calls.append(np.asarray(u))
        return original(core, u)

    monkeypatch.setattr(problem_module, "_value_and_jac", counted)
    prof = idn.profile(res, "all")
    assert all(p.status == "identified" for p in prof.values())
    assert calls == [], f"{len(calls)} Jacobian evaluations outside the profiles' own programs"


def test_profile_rejects_bad_requests(linear_fit):
    res, _ = linear_fit
    with pytest.raises(idn.FitSpecError, match="not a free parameter"):
        idn.profile(res, ["sigma0"])
    with pytest.raises(idn.FitSpecError, match="level"):
        idn.profile(res, ["F_S"], level=95)


@pytest.mark.slow  # ~20 s on an idle machine, 40-80 s on the shared one: a real ODE fit and two profiles
def test_cli_profile_reports_profile_intervals_and_plots_them(tmp_path, capsys):
    """`sgcmg fit --profile` on a short synthetic open-loop axis log (Coulomb friction, 2 free)."""
    import sgcmg_jax as sj
    from sgcmg_cli.main import main

    ts = np.round(np.arange(0.0, 1.0, 1e-3), 9)
    truth = dict(inertia=2.0, viscous=3.0, F_C=1.5, offset=0.3)
    force = 6.0 * np.sin(4.0 * ts) + 2.0 * np.sign(np.sin(2.1 * ts))
    inp = sj.AxisInputs.open_loop(ts, force)
    tr = sj.simulate_axis(
        sj.AxisParams(**truth, eps_v=1e-3), inp, ts, model=sj.AxisModel("coulomb"), rtol=1e-10, atol=1e-12
    )
    q = np.asarray(tr.q) + 2e-6 * np.random.default_rng(4).normal(size=ts.size)
    lg = idn.write_axis_log(
        tmp_path / "est",
        t=ts,
        axis="linear",
        position=q,
        sample_period_s=1e-3,
        sidecar={"encoder_resolution": 1e-7, "initial": {"velocity": 0.0}},
        force=force,
    )
    out = tmp_path / "out"
    args = ["fit", str(lg.path), "--friction", "coulomb", "--free", "viscous,F_C", "--fix", "eps_v=1e-3"]
    fixed = ["--fix", "offset=0.3", "--fix", "inertia=2.0"]
    opt = ["--max-iterations", "20", "--profile", "--curvature-check"]
    assert main([*args, *fixed, *opt, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    doc = json.loads((out / "fit.json").read_text())
    for n, t in truth.items():
        if n in ("offset", "inertia"):
            continue
        p = doc["parameters"][n]
        assert p["interval"] == "profile" and p["ci95"] != p["ci95_reported"]
        lo, hi = p["ci95_reported"]
        assert lo < t < hi, f"{n}: truth {t} outside the profile interval [{lo}, {hi}]"
        # well determined here: profile, Wald and transformed Wald agree to a few % of the width
        w = p["ci95"]
        assert abs(lo - w[0]) < 0.05 * (w[1] - w[0]) and abs(hi - w[1]) < 0.05 * (w[1] - w[0])
        assert doc["identifiability"]["profiles"][n]["lm_iterations"] > 0
        # --curvature-check: well determined, so its ratio is near 1 and nothing is flagged
        assert 1.0 <= p["curvature_ratio"] < 1.5 and p["curvature_flagged"] is False
    assert text.count(" profile\n") == 2
    assert (out / "fit_profiles.png").stat().st_size > 10_000


@pytest.mark.slow  # ~20 realisations of a fit and two profiles: 2-10 minutes on 2 shared cores
def test_coverage_study_reproduces_its_record_and_stays_physical():
    """The Monte Carlo of benchmarks/profile_coverage.py (numbers in docs/identification.md): its
    first 20 realisations rerun here give the recorded intervals; over the whole record the
    transformed-Wald and profile intervals of A and k never reach 0 while the symmetric Wald one
    of k does, and each interval's coverage is within 3 binomial standard errors of 95 %."""
    import pathlib
    import sys

    bench = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"
    sys.path.insert(0, str(bench))
    import profile_coverage as pc

    record = json.loads(pc.result_path("rise").read_text())
    fresh = pc.study(20, None, config=pc.CONFIGS["rise"])
    for new, old in zip(fresh["runs"], record["runs"][:20]):
        assert new["seed"] == old["seed"]
        for n in pc.TRUTH:
            a, b = new["parameters"][n], old["parameters"][n]
            np.testing.assert_allclose(a["wald"], b["wald"], rtol=1e-6)
            np.testing.assert_allclose(a["transformed_wald"], b["transformed_wald"], rtol=1e-6)
            assert (a["profile"][1] is None) == (b["profile"][1] is None)
            assert a["covered"] == b["covered"]
    runs = record["runs"]
    for r in runs:
        for n in pc.TRUTH:
            p = r["parameters"][n]
            assert p["transformed_wald"][0] > 0 and (p["profile"][0] is None or p["profile"][0] > 0)
    assert sum(r["parameters"]["k"]["wald"][0] < 0 for r in runs) > 0
    for n, s in pc.summarise(runs).items():
        for kind in ("wald", "transformed_wald", "profile"):
            c = s[kind]["coverage"]
            assert abs(c - 0.95) < 3 * math.sqrt(0.95 * 0.05 / len(runs)), (n, kind, c)


def test_crossing_refinement_is_not_trapped_by_a_steep_wall():
    """A bracket whose outer point lies far above the threshold (F_C pushed against F_S on the
    gimbal: LR ~ 6e6) must still converge on the crossing, not crawl from the inner point."""
    from identification.fitting._profile_search import _refine

    calls = []

    def solve(t, v0, cut=True):  # LR = (t / 0.1)^2 below a wall at t = 1, 6e6 beyond it
        calls.append(t)
        return v0, (t / 0.1) ** 2 if t < 1 else 6e6, False

    def root(lr):
        return math.sqrt(max(lr, 0.0))

    zc = math.sqrt(CHI2)
    below = [(0.0, 0.0, np.zeros(1)), (0.1, 1.0, np.zeros(1))]
    t, n = _refine(solve, root, below, 3.0, math.sqrt(6e6), np.zeros(1), False, zc, 1e-3, 0, 25)
    assert abs(t - 0.1 * zc) < 1e-3 * 0.1 and len(calls) < 15


def test_linear_model_profile_is_wald_within_z_tol_in_few_points(linear_fit):
    """At the default z_tol (0.03) the endpoint is within z_tol standard errors of the Wald one (LR
    is exactly ((x - x_hat) / se)^2 here, so |z - z_c| < z_tol is |x - x_wald| < z_tol se), in at
    most 5 points a side: z grows linearly in x, so the search aims straight at z_c."""
    res, lg = linear_fit
    g1, g2 = LinearModel.basis(T_LIN)
    X = np.column_stack([g1, g2, np.ones_like(T_LIN)])
    beta, *_ = np.linalg.lstsq(X, lg.y, rcond=None)
    r = lg.y - X @ beta
    se = np.sqrt(r @ r / (T_LIN.size - 3) * np.diag(np.linalg.inv(X.T @ X)))
    prof = idn.profile(res, "all")
    zq = 1.959963984540054
    for i, n in enumerate(res.names):
        p = prof[n]
        lo, hi = p.interval
        assert abs(lo - (beta[i] - zq * se[i])) < 0.03 * se[i], n
        assert abs(hi - (beta[i] + zq * se[i])) < 0.03 * se[i], n
        assert p.points <= 10 and p.points_cut == 0, (n, p.points)


def test_plateau_side_reaches_the_search_limit_in_few_points():
    """k = 40 on t >= 0.05: LR tends to a constant as k -> infinity (the closed-form profile SSR at
    k = 1e4 k_hat is that of A alone fitted to a step), so the upper side is a plateau; the search
    grows its step there and still ends at the limit (the verdict), in at most 8 points rather than
    the >= 9 steps of a factor e that the span ln 1e4 = 9.2 needs."""
    res, lg = _rise_fit(40.0, 0.05, seed=3)
    prof = idn.profile(res, ["k"])["k"]
    kh = float(res.values[1])
    up = prof.values > kh
    assert prof.sides["upper"] == "search limit reached without crossing"
    assert prof.values[-1] == pytest.approx(prof.search_limits[1], rel=1e-9)
    assert 0 < up.sum() <= 8
    # the curve is the closed-form profile at every point of the plateau side
    s2 = res.identifiability["residual_std"] ** 2
    ssr_min = rise_profile_ssr(kh, T_RISE, lg.y)
    closed = [(rise_profile_ssr(k, T_RISE, lg.y) - ssr_min) / s2 for k in prof.values[up]]
    np.testing.assert_allclose(prof.statistic[up], closed, atol=0.02)


def test_search_step_does_not_jump_past_an_accelerating_threshold():
    """z = t^2 (accelerating): from points at t = 0, 0.5, 1 the next step aims at z = 1.8 (at most
    DZ_MAX = 0.8 above the last) by the parabola through them, exactly t = sqrt(1.8) here, where
    the secant of the last two (slope 1.5) would reach z = 2.35, past z_c."""
    from identification.fitting._profile_search import _next_step

    below = [(t, t**2, None) for t in (0.0, 0.5, 1.0)]
    h = _next_step(below, 0.5, math.sqrt(CHI2), "linear")
    assert abs(1.0 + h - math.sqrt(1.8)) < 1e-9
    # z linear in t: the step lands on z_c + 0.1 once that is nearer than z_a + 0.8
    below = [(0.0, 0.0, None), (0.7, 1.4, None)]
    h = _next_step(below, 0.7, math.sqrt(CHI2), "linear")
    assert abs(0.7 + h - (math.sqrt(CHI2) + 0.1) / 2.0) < 1e-12


def test_refinement_with_an_outer_end_stopped_early():
    """The bracket's outer end was stopped early as above the threshold (its LR an upper bound):
    the refinement walks in from the inner side's slope and ends on the crossing of the true
    z = 10 t, to z_tol."""
    from identification.fitting._profile_search import _refine

    calls = []

    def solve(t, v0, cut=True):
        calls.append(t)
        return v0, (10 * t) ** 2, False

    def root(lr):
        return math.sqrt(max(lr, 0.0))

    zc = math.sqrt(CHI2)
    below = [(0.0, 0.0, np.zeros(1)), (0.1, 1.0, np.zeros(1))]
    t, _ = _refine(solve, root, below, 0.5, 50.0, np.zeros(1), True, zc, 1e-3, 0, 25)
    assert abs(10 * t - zc) < 1e-3 and len(calls) <= 4


def test_an_outer_end_cut_as_above_that_is_not_is_solved_again_to_its_optimum():
    """z = t everywhere (threshold crossed at t = z_c ~ 1.96), but the bracket's outer end b = 1.5
    was stopped early at LR 24 (an unconverged start in a slow valley): the points walking in from
    a stay below, so b is solved again without the early stop, comes out below, and the bracket is
    void (t None: the search goes on past b), instead of an interval ending at b."""
    from identification.fitting._profile_search import _refine

    calls = []

    def solve(t, v0, cut=True):
        calls.append((t, cut))
        return v0, t**2, False

    def root(lr):
        return math.sqrt(max(lr, 0.0))

    below = [(0.0, 0.0, np.zeros(1)), (1.0, 1.0, np.zeros(1))]
    t, _ = _refine(solve, root, below, 1.5, math.sqrt(24.0), np.zeros(1), True, math.sqrt(CHI2), 0.03, 0, 25)
    assert t is None and below[-1][0] == 1.5 and abs(below[-1][1] - 1.5) < 1e-12
    assert calls[-1] == (1.5, False) and len(calls) == 3


def test_plateau_step_grows_or_goes_to_the_limit():
    """A step of a factor e (1 in ln x) that moved z by 0.05 is a plateau: the next step may triple
    past the cap of 1, and goes straight to the search limit where z's slope extended there stays
    below z_c - 0.1 (1.45 + 0.05 * 5 = 1.70 < 1.86), not where it would not (1.45 + 0.05 * 10)."""
    from identification.fitting._profile_search import _next_step

    below = [(0.0, 1.40, None), (1.0, 1.45, None)]
    zc = math.sqrt(CHI2)
    assert _next_step(below, 1.0, zc, "log", room=5.0) == 5.0
    assert _next_step(below, 1.0, zc, "log", room=10.0) == pytest.approx(3.0)
    # not a plateau (z moved by 0.3): capped at 1 in a log coordinate
    assert _next_step([(0.0, 1.1, None), (1.0, 1.4, None)], 1.0, zc, "log", room=10.0) == pytest.approx(1.0)
