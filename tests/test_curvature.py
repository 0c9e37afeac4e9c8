"""The curvature warning (``identification.fitting._curvature``; issue 31, item 2).

References independent of the code: closed-form Jacobians whose standard error is constant (a
linear model) or changes by a known factor per standard error (se(u) = se_0 e^(c (u - u_0)), ratio
e^(c se_0) exactly), the conditional mean of a Gaussian for where the other parameters go, closed-
form second differences of closed-form residuals, central differences of the analytic standard
error along the path for the slope, and fits through ``identification.fit`` on the closed-form
plug-ins of tests/profile_models.py.
"""

from __future__ import annotations

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest
from profile_models import LinearModel, RiseModel, toy_log

import identification as idn
from identification.fitting._curvature import CURVATURE_FACTOR, SCREEN_BAND, curvature_ratios, curvature_slopes

OPTS = idn.FitOptions(progress=False, coloured_residuals=False, converged_se=0)


def _each(r):
    """A ``curvature_slopes`` residuals argument from a one-point residual function."""
    return lambda points: [r(p) for p in points]


def test_linear_model_has_ratio_one():
    """r = y - A u: the Jacobian is constant, so the standard error is the same everywhere."""
    a = np.linspace(1.0, 2.0, 50)[:, None] * np.array([[1.0, 0.3]]) + np.array([[0.0, 1.0]])
    rows = curvature_ratios(lambda u: -a, np.array([0.2, -0.1]), lambda u: u, 0.01)
    for r in rows:
        assert r["ratio"] == pytest.approx(1.0, abs=1e-12)
        assert r["se_t_plus"] == pytest.approx(r["se_t"], rel=1e-12)


@pytest.mark.parametrize("c", [0.5, 3.0, 20.0])
def test_exponential_information_gives_its_closed_form_ratio(c):
    """J(u) = -e^(-c u) (n samples): se(u) = sqrt(var / n) e^(c u), so at u_hat +- se_0 the ratio
    is e^(c se_0) on both sides (one parameter: the step is exactly one standard error)."""
    n, var, u0 = 40, 0.04, 0.3

    def jac(u):
        return -np.exp(-c * u[0]) * np.ones((n, 1))

    (row,) = curvature_ratios(jac, np.array([u0]), lambda u: u, var)
    se0 = math.sqrt(var / n) * math.exp(c * u0)
    assert row["se_t"] == pytest.approx(se0, rel=1e-12)
    assert row["ratio"] == pytest.approx(math.exp(c * se0), rel=1e-12)
    assert row["se_t_plus"] == pytest.approx(se0 * math.exp(c * se0), rel=1e-12)
    assert row["se_t_minus"] == pytest.approx(se0 * math.exp(-c * se0), rel=1e-12)


def test_the_others_move_to_their_conditional_optimum():
    """Two correlated parameters; the information of u_1 depends on u_2 only (J's first column
    scales with e^(-u_2)).  Held, u_2 would not move and the ratio of u_1 would be 1; the check
    moves u_2 to its conditional mean given u_1 = u_hat_1 + se_1 (Gaussian: C_21 / C_11 se_1),
    where the closed-form ratio is e^(|C_21| / se_1)."""
    n, var = 60, 0.01
    base = np.stack([np.linspace(1, 2, n), np.linspace(1, 2, n) ** 2], axis=1)

    def jac(u):
        return -base * np.array([math.exp(-u[1]), 1.0])

    u0 = np.array([0.0, 0.0])
    cov = var * np.linalg.inv(jac(u0).T @ jac(u0))
    se1 = math.sqrt(cov[0, 0])
    shift = cov[1, 0] / se1  # u_2's move at u_1 = u_hat_1 + se_1
    # the standard error of u_1 with J's first column scaled by e^(-shift): C_11 scales by e^(2 shift)
    expected = math.exp(abs(shift))
    row = curvature_ratios(jac, u0, lambda u: u, var)[0]
    assert abs(shift) > 0.01  # the parameters are correlated enough for the move to matter
    assert row["ratio"] == pytest.approx(expected, rel=1e-10)


def test_a_jacobian_that_cannot_be_evaluated_is_not_a_silent_number():
    def jac(u):
        return np.full((10, 1), np.nan) if u[0] > 0.5 else -np.ones((10, 1))

    (row,) = curvature_ratios(jac, np.array([0.45]), lambda u: u, 1.0)
    assert row["ratio"] is None


@pytest.mark.parametrize("c", [0.5, 3.0, 8.0])
def test_slope_of_exponential_information_is_its_closed_form(c):
    """r(u) = e^(-c u) / c - y (n samples; J = -e^(-c u)): ln se is linear in u with slope c, so the
    slope per standard error is x = c se_0, and the second difference over +-step se_0 gives
    2 (cosh x_s - 1) / x_s / step exactly (x_s = c step se_0), which tends to x as the step shrinks."""
    n, var, u0 = 40, 0.04, 0.3
    y = np.linspace(0.0, 1.0, n)

    def r(u):
        return np.exp(-c * u[0]) / c * np.ones(n) - y

    jac = -np.exp(-c * u0) * np.ones((n, 1))
    se0 = math.sqrt(var / n) * math.exp(c * u0)
    x = c * se0
    (row,) = curvature_slopes(_each(r), jac, np.array([u0]), lambda u: u, var)
    assert row["se_t"] == pytest.approx(se0, rel=1e-12)
    assert row["slope"] == pytest.approx(2 * (math.cosh(x) - 1) / x, rel=1e-7)
    assert row["slope_ratio"] == pytest.approx(math.exp(2 * (math.cosh(x) - 1) / x), rel=1e-7)
    (small,) = curvature_slopes(_each(r), jac, np.array([u0]), lambda u: u, var, step=1e-3)
    assert small["slope"] == pytest.approx(x, rel=1e-5)


def test_slope_is_the_derivative_of_the_standard_error_along_the_path():
    """Two correlated parameters, r = y - u_1 b_1 e^(-u_2) - u_2 b_2, and a nonlinear coordinate
    t_2 = e^(u_2) (so dt/du changes along the path too): the slope at a small step equals the
    central difference of ln se_t(h) computed from the analytic Jacobian at u_hat + h d_i, d_i the
    conditional-mean move C g_i / se_i (computed here), for each coordinate."""
    n, var = 60, 0.01
    b1, b2 = np.linspace(1, 2, n), np.linspace(1, 2, n) ** 2
    y = np.cos(np.linspace(0, 3, n))

    def r(u):
        return y - u[0] * b1 * np.exp(-u[1]) - u[1] * b2

    def jac(u):
        return -np.stack([b1 * np.exp(-u[1]), b2 - u[0] * b1 * np.exp(-u[1])], axis=1)

    def grad_t(u):  # dt/du of t = (u_1, e^(u_2))
        return np.array([[1.0, 0.0], [0.0, math.exp(u[1])]])

    def se(u, i):
        g = grad_t(u)[i]
        return math.sqrt(var * g @ np.linalg.inv(jac(u).T @ jac(u)) @ g)

    u0 = np.array([0.7, 0.2])
    rows = curvature_slopes(_each(r), jac(u0), u0, lambda u: jnp.stack([u[0], jnp.exp(u[1])]), var, step=1e-3)
    cov = var * np.linalg.inv(jac(u0).T @ jac(u0))
    eps = 1e-5
    for i in range(2):
        d = cov @ grad_t(u0)[i] / se(u0, i)
        expected = (math.log(se(u0 + eps * d, i)) - math.log(se(u0 - eps * d, i))) / (2 * eps)
        assert abs(expected) > 0.01  # the standard error does change along the path
        assert rows[i]["slope"] == pytest.approx(expected, rel=1e-4), i


def test_residuals_that_cannot_be_evaluated_give_no_slope():
    def r(u):
        return None if u[0] > 0.5 else -u[0] * np.ones(10)

    (row,) = curvature_slopes(_each(r), -np.ones((10, 1)), np.array([0.45]), lambda u: u, 1.0)
    assert row["slope"] is None and row["slope_ratio"] is None


def test_quiet_on_the_linear_plugin():
    """A model linear in its parameters (fitted in log, logit and linear coordinates): every ratio
    below the factor, the signed offset's exactly 1 (its coordinate is linear, the model linear in
    it), nothing flagged, and fit.json carries the ratios."""
    m = LinearModel()
    lg = toy_log(m, dict(F_S=2.0, F_C=1.0, offset=0.5), np.linspace(0.0, 3.0, 200), 0.05, seed=1)
    res = idn.fit([lg], model=m, start=dict(F_S=3.0, F_C=0.6, offset=0.1), options=OPTS)
    cur = res.identifiability["curvature"]
    # every slope ratio far below the screen's band: no Jacobian, 2 residual evaluations per parameter
    assert cur["factor"] == CURVATURE_FACTOR and cur["jacobians"] == 0 and cur["evaluations"] == 2 * len(res.names)
    for n, c in cur["parameters"].items():
        assert not c["flagged"] and c["ratio"] < 1.05 and c["ratio_from"] == "slope", (n, c)
    assert cur["parameters"]["offset"]["ratio"] == pytest.approx(1.0, abs=1e-8)
    doc = idn.result_document(res)
    for n in res.names:
        assert doc["parameters"][n]["curvature_ratio"] == cur["parameters"][n]["ratio"]
        assert doc["parameters"][n]["curvature_flagged"] is False
    assert "curvature:" not in res.table()
    json.dumps(doc)  # JSON-ready


@pytest.fixture(scope="module")
def curved_fit():
    """y = A (1 - e^(-k t)), 40 samples on [0.05, 1] s, noise 0.3: A and k barely determined and
    their information changes by a factor ~1.6 within one standard error."""
    m = RiseModel()
    lg = toy_log(m, dict(A=1.0, k=3.0), np.linspace(0.05, 1.0, 40), 0.3, seed=1000)
    return idn.fit([lg], model=m, start=dict(A=0.7, k=4.8), options=OPTS)


def test_fires_on_a_curved_model_and_the_profile_is_reported(curved_fit):
    res = curved_fit
    cur = res.identifiability["curvature"]["parameters"]
    assert cur["A"]["flagged"] and cur["A"]["ratio"] > CURVATURE_FACTOR
    # near the threshold: the screen sent it to the two-sided Jacobians
    assert cur["A"]["ratio_from"] == "jacobians" and cur["A"]["se_t_plus"] is not None
    assert "curvature" in res.identifiability["intervals"]["A"]["why"]
    assert idn.result_document(res)["parameters"]["A"]["curvature_flagged"] is True
    table = res.table()
    assert "curvature: A's standard error changes by a factor" in table and "profile it" in table
    # the default profile (names=None) takes the flagged ones: the report then names the profile
    prof = idn.profile(res)
    assert "A" in prof
    assert res.identifiability["intervals"]["A"]["reported"] == "profile"
    assert "its profile interval is reported" in res.table()


def test_the_check_is_an_option(curved_fit):
    assert idn.FitOptions().curvature_check is True  # on by default: its cost (docs/identification.md)
    res = idn.fit(
        [curved_fit.rebuild_problem().datas[0].log],
        model=RiseModel(),
        start=dict(A=0.7, k=4.8),
        options=OPTS.replace(curvature_check=False),
    )
    assert "curvature" not in res.identifiability
    assert "curvature_ratio" not in idn.result_document(res)["parameters"]["A"]
    np.testing.assert_allclose(res.values, curved_fit.values, rtol=1e-10)


def test_the_ratio_follows_the_closed_form_profile_information(curved_fit):
    """The ratio of k against an independent computation: the Gauss-Newton standard error of ln k
    of y = A (1 - e^(-k t)) (A free too) from the analytic Jacobian, at the points the check moves
    to (t_k = ln k_hat +- se, A at its conditional mean under the fit's covariance)."""
    res = curved_fit
    t = np.asarray(res.rebuild_problem().datas[0].ts)
    s2 = res.identifiability["residual_std"] ** 2

    def jac_log(a, k):  # d y / d (ln A, ln k)
        e = np.exp(-k * t)
        return np.stack([a * (1 - e), a * k * t * e], axis=1)

    a0, k0 = res.values
    j0 = jac_log(a0, k0)
    cov = s2 * np.linalg.inv(j0.T @ j0)
    se = math.sqrt(cov[1, 1])
    ratios = []
    for sign in (-1, 1):
        d = sign * cov[:, 1] / se  # (ln A, ln k) moves
        j = jac_log(a0 * math.exp(d[0]), k0 * math.exp(d[1]))
        ratios.append(math.sqrt(s2 * np.linalg.inv(j.T @ j)[1, 1]) / se)
    expected = max(max(r, 1 / r) for r in ratios)
    # the fit's u is the log inside its search box (a logistic map): the same point to first order
    assert res.identifiability["curvature"]["parameters"]["k"]["ratio"] == pytest.approx(expected, rel=0.03)


def test_the_screen_s_premise_on_the_curved_model(curved_fit):
    """The screen sends a parameter to the Jacobians only near the threshold; that is safe where the
    slope ratio is within SCREEN_BAND of the two-sided Jacobians' ratio (method="jacobians", every
    parameter).  On the rise model it is (A: 1.55 against 1.61, k: 1.25 against 1.35), and the
    ratios the screen took from the Jacobians are the same numbers."""
    from identification.fitting._curvature import curvature_check

    res = curved_fit
    var = res.identifiability["residual_std"] ** 2 * res.identifiability["error_bar_inflation"] ** 2
    full = curvature_check(res.rebuild_problem(), res.u, var, method="jacobians")
    assert full["jacobians"] == 2 * len(res.names) and full["evaluations"] == 0
    screened = res.identifiability["curvature"]["parameters"]
    for n in res.names:
        exact, cheap = full["parameters"][n]["ratio"], screened[n]["slope_ratio"]
        assert 1 / SCREEN_BAND[1] < cheap / exact < SCREEN_BAND[0], n
        if screened[n]["ratio_from"] == "jacobians":
            assert screened[n]["ratio"] == pytest.approx(exact, rel=1e-12)


def test_the_check_runs_the_fits_programs_and_compiles_once_per_process():
    """The check evaluates the fit's own compiled residuals and Jacobian (no new trace of either),
    and its one program of its own (the coordinates' dt/du) is not compiled again for a second fit
    of other data of the same shapes (jax's cache of each jit: its number of signatures)."""
    from identification.fitting import _curvature as K
    from identification.fitting import _problem as P

    def sizes():
        return [f._cached._cache_size() for f in (P._primal, P._value_and_jac, K._coordinate_jacobians)]

    m = RiseModel()
    t = np.linspace(0.05, 1.0, 40)
    first = idn.fit([toy_log(m, dict(A=1.0, k=3.0), t, 0.3, seed=11)], model=m, start=dict(A=0.7, k=4.8), options=OPTS)
    before = sizes()
    var = first.identifiability["residual_std"] ** 2 * first.identifiability["error_bar_inflation"] ** 2
    again = K.curvature_check(first.rebuild_problem(), first.u, var)
    second = idn.fit([toy_log(m, dict(A=1.0, k=3.0), t, 0.3, seed=12)], model=m, start=dict(A=0.7, k=4.8), options=OPTS)
    assert sizes() == before
    assert again["parameters"]["A"]["ratio"] == pytest.approx(
        first.identifiability["curvature"]["parameters"]["A"]["ratio"]
    )
    assert not np.allclose(first.values, second.values) and "curvature" in second.identifiability


def test_the_jacobian_from_the_solver_s_first_step_is_the_problem_s(curved_fit):
    """The check takes its Jacobians from the fit's compiled Levenberg-Marquardt step (no program
    of its own); at a point away from the estimate it equals ``Problem.value_and_jac_u``'s."""
    from identification.fitting._curvature import _jacobian_of

    pr = curved_fit.rebuild_problem()
    at = np.asarray(curved_fit.u) + np.array([0.05, -0.1])
    np.testing.assert_allclose(_jacobian_of(pr)(at), pr.value_and_jac_u(at)[1], rtol=1e-12, atol=1e-14)


def test_jnp_coordinates_are_used():
    """t_of_u may be any traceable map: the check differentiates it (here t = 2 u)."""
    rows = curvature_ratios(lambda u: -np.ones((5, 1)), np.array([0.0]), lambda u: 2.0 * jnp.asarray(u), 1.0)
    assert rows[0]["se_t"] == pytest.approx(2.0 / math.sqrt(5.0))


def test_small_profile_coverage_monte_carlo():
    """A Monte Carlo small enough for every run (the large ones: benchmarks/profile_coverage.py,
    marked slow in tests/test_profile.py, and benchmarks/interval_coverage.py for the gimbal): 12
    realisations of the curved early-rise model (y = A (1 - e^(-k t)), 30 samples on [0.02, 0.35]
    s), fitted away from the truth and k profiled.  The profile's coverage must be consistent with
    95 % (0.95 inside the 99.9 % Clopper-Pearson interval of hits / 12, from scipy), and the
    curvature check must have run on every fit."""
    from scipy import stats

    m = RiseModel()
    t = np.linspace(0.02, 0.35, 30)
    hits = 0
    for seed in range(2000, 2012):
        lg = toy_log(m, dict(A=1.0, k=3.0), t, 0.05, seed)
        res = idn.fit([lg], model=m, start=dict(A=0.7, k=4.8), options=OPTS)
        assert res.identifiability["curvature"]["parameters"]["k"]["ratio"] >= 1.0
        lo, hi = idn.profile(res, "k")["k"].interval
        hits += (lo is None or lo <= 3.0) and (hi is None or 3.0 <= hi)
    ci = stats.binomtest(hits, 12).proportion_ci(confidence_level=0.999, method="exact")
    assert ci.low <= 0.95 <= ci.high, hits


@pytest.mark.slow  # one gimbal fit (0.6 s logs) with the curvature check: ~35 s at load 3, minutes when busy
def test_gimbal_coverage_record_reproduces():
    """benchmarks/interval_coverage.py (numbers in docs/identification.md): the first seed of its
    recorded study rerun here gives the recorded estimates, intervals, flags and coverage."""
    import pathlib
    import sys

    bench = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"
    sys.path.insert(0, str(bench))
    import interval_coverage as ic

    old = ic.read_runs(ic.RUNS)[0]
    new = ic.one_seed(old["set"], old["seed"], old["settings"])
    for n, p in old["parameters"].items():
        q = new["parameters"][n]
        np.testing.assert_allclose(q["value"], p["value"], rtol=1e-5)
        np.testing.assert_allclose(q["transformed_wald"], p["transformed_wald"], rtol=1e-4)
        assert q["covered"] == p["covered"] and q["curvature_flagged"] == p["curvature_flagged"]
        # recorded by the two-sided Jacobians for every parameter; the screened default takes the
        # slope ratio away from the threshold, within SCREEN_BAND of those (the screen's premise)
        assert p["curvature_ratio"] / SCREEN_BAND[0] < q["curvature_ratio"] < p["curvature_ratio"] * SCREEN_BAND[1]


def _reported_coverage(r: float, f: float) -> float:
    """In the one-parameter model se(t) = r^t (t in units of the true se, truth 0; phi(t) =
    (1 - r^-t) / ln r is exactly N(0, 1) about the truth), the coverage of "the profile where the
    ratio at the estimate r^se(t_hat) exceeds f, the 95 % Wald interval t_hat +- 1.96 se(t_hat)
    elsewhere"; the profile is exact there (|phi(t_hat)| <= 1.96).  A quadrature over phi."""
    z = np.linspace(-9.0, 9.0, 200_001)
    w = np.exp(-0.5 * z**2) / np.sqrt(2 * np.pi) * (z[1] - z[0])
    a = math.log(r)
    arg = 1.0 - a * z
    t_hat = np.where(arg > 0, -np.log(np.where(arg > 0, arg, 1.0)) / a, np.inf)  # phi^-1 (open beyond)
    se = np.exp(a * np.minimum(t_hat, 50.0))
    wald = np.abs(t_hat) <= 1.959964 * se
    flagged = a * se > math.log(f)  # r^se > f, in logs (no overflow where se is huge)
    return float(np.sum(w * np.where(flagged, np.abs(z) <= 1.959964, wald)))


def test_the_factor_keeps_the_reported_interval_above_92_percent_whatever_the_curvature():
    # the module's docstring: the check sees the ratio at the estimate, smallest where Wald misses;
    # at the old factor 1.5 the reported interval fell below 90 %, at CURVATURE_FACTOR it does not
    rs = np.linspace(1.02, 6.0, 120)
    worst = min(_reported_coverage(r, CURVATURE_FACTOR) for r in rs)
    assert 0.92 < worst < 0.95
    assert min(_reported_coverage(r, 1.5) for r in rs) < 0.90
    # no curvature: Wald and profile coincide at the nominal level
    assert abs(_reported_coverage(1.0 + 1e-9, CURVATURE_FACTOR) - 0.95) < 1e-3
