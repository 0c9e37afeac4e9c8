"""LuGre friction element (sgcmg_jax._friction) and stator wave speed (sgcmg_jax._usm).

References are independent of the code under test: a NumPy vector field with a true |v| integrated by
scipy's Radau, closed forms written out here, and hand computations with the numbers in the comments.
"""

from __future__ import annotations

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_close
from scipy.integrate import solve_ivp

from sgcmg_jax import FrictionParams, USMParams
from sgcmg_jax._friction import (
    lugre_force,
    lugre_state_rate,
    quasistatic_force,
    smooth_abs,
    smooth_sign,
    steady_state_force,
    stribeck_curve,
    taylor_force,
)
from sgcmg_jax._usm import stator_wave_speed, stator_wave_speed_printed

# ------------------------------------------------------------------------------------------------
# Canudas de Wit, Olsson, Astrom, Lischinsky 1995 (IEEE TAC 40(3)), stick-slip example: a 1 kg mass
# on LuGre friction, pulled through a 2 N/m spring whose free end moves at 0.1 m/s.
S0, S1, S2 = 1e5, math.sqrt(1e5), 0.4  # N/m, N s/m, N s/m
FC, FS, VS = 1.0, 1.5, 1e-3  # N, N, m/s
M, K, VP = 1.0, 2.0, 0.1  # kg, N/m, m/s
# |v| smoothing width for the benchmark.  While stuck the mass creeps at dF/dt / sigma0 = K VP / S0 =
# 2e-6 m/s; eps = 1e-8 m/s is 200x below that, and the eps tests below show that its effect on the
# period is ~5e-9 relative.
EPS = 1e-8  # m/s
T_END = 30.0  # s: four slips (t ~ 7.6, 14.0, 20.4, 26.7 s), i.e. three full stick-slip periods
TS = np.linspace(0.0, T_END, 60001)  # 0.5 ms sampling for locating crossings


def _diffrax_vector_field(t, y, eps):
    x, v, z = y[0], y[1], y[2]
    zdot = lugre_state_rate(v, z, S0, FC, FS, VS, eps)
    F = lugre_force(v, z, zdot, S0, S1, S2)
    return jnp.stack([v, (K * (VP * t - x) - F) / M, zdot])


@jax.jit
def _diffrax_benchmark(eps):
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_diffrax_vector_field),
        diffrax.Kvaerno5(),
        t0=0.0,
        t1=T_END,
        dt0=None,
        y0=jnp.zeros(3),
        args=eps,
        saveat=diffrax.SaveAt(ts=jnp.asarray(TS)),
        stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-13),
        max_steps=200_000,
    )
    return sol.ys


def _numpy_vector_field(t, y):
    # Written independently of sgcmg_jax, with the true |v| of Canudas de Wit et al. (Eqs. 1-4 there,
    # with their g_CdW = g / sigma0): the smoothed model must converge to this one as eps -> 0.
    x, v, z = y
    g = FC + (FS - FC) * np.exp(-((v / VS) ** 2))
    zdot = v - S0 * abs(v) * z / g
    F = S0 * z + S1 * zdot + S2 * v
    return [v, (K * (VP * t - x) - F) / M, zdot]


def _numpy_jacobian(t, y):
    # Analytic Jacobian: Radau with finite-difference Jacobians is several times slower here.
    x, v, z = y
    e = np.exp(-((v / VS) ** 2))
    g = FC + (FS - FC) * e
    dg = (FS - FC) * e * (-2.0 * v / VS**2)
    dzd_dv = 1.0 - S0 * z * (np.sign(v) * g - abs(v) * dg) / g**2
    dzd_dz = -S0 * abs(v) / g
    dF_dv = S1 * dzd_dv + S2
    dF_dz = S0 + S1 * dzd_dz
    return np.array([[0.0, 1.0, 0.0], [-K / M, -dF_dv / M, -dF_dz / M], [0.0, dzd_dv, dzd_dz]])


def _numpy_friction(y):
    x, v, z = y
    g = FC + (FS - FC) * np.exp(-((v / VS) ** 2))
    return S0 * z + S1 * (v - S0 * np.abs(v) * z / g) + S2 * v


@pytest.fixture(scope="module")
def scipy_benchmark():
    r = solve_ivp(
        _numpy_vector_field,
        (0.0, T_END),
        [0.0, 0.0, 0.0],
        method="Radau",
        t_eval=TS,
        rtol=1e-10,
        atol=1e-13,
        jac=_numpy_jacobian,
    )
    assert r.status == 0, r.message
    return r.y.T


@pytest.fixture(scope="module")
def diffrax_benchmark():
    return np.asarray(_diffrax_benchmark(EPS))


def _slip_onsets(v):
    """Times at which the velocity rises through the drive speed VP (one per slip, interpolated).

    Upward crossings of v = 0 are not one per cycle: at the end of each slip the mass overshoots to
    v ~ -3e-4 m/s and crosses zero twice.  The crossing of VP happens once, in the steep rise.
    """
    i = np.nonzero((v[:-1] < VP) & (v[1:] >= VP))[0]
    return TS[i] + (VP - v[i]) / (v[i + 1] - v[i]) * (TS[1] - TS[0])


def _period(v):
    onsets = _slip_onsets(v)
    assert len(onsets) >= 4, f"expected >= 4 slips in {T_END} s, got {onsets}"
    periods = np.diff(onsets)
    # A limit cycle from the second slip on: each period the same (the first stick starts from rest).
    assert_close(periods, periods.mean(), rtol=1e-6, what="stick-slip periods of one run")
    return periods.mean()


def test_benchmark_period_matches_scipy(diffrax_benchmark, scipy_benchmark):
    T_dfx = _period(diffrax_benchmark[:, 1])
    T_ref = _period(scipy_benchmark[:, 1])
    # Asked for ~1e-3; both solutions are converged (rtol 1e-10) and the smoothing bias is ~5e-9,
    # so a much tighter 1e-6 is safe and a real check.
    assert_close(T_dfx, T_ref, rtol=1e-6, what="stick-slip period, diffrax vs scipy Radau")
    assert 5.0 < T_ref < 8.0, T_ref  # measured 6.36272 s; guards against a degenerate reference


def test_benchmark_trajectory_matches_scipy(diffrax_benchmark, scipy_benchmark):
    idx = [np.searchsorted(TS, t) for t in (2.0, 7.0, 7.7, 12.0, 18.0, 25.0, 30.0)]
    a, e = diffrax_benchmark[idx], scipy_benchmark[idx]
    # Scales: x up to ~3 m, v up to 0.37 m/s, F ~ 1.5 N.  Observed differences are < 1e-7.
    assert_close(a[:, 0], e[:, 0], atol=1e-6, what="position x (m)")
    assert_close(a[:, 1], e[:, 1], atol=1e-5, what="velocity v (m/s)")
    F_dfx = np.asarray(
        jax.vmap(lambda y: lugre_force(y[1], y[2], lugre_state_rate(y[1], y[2], S0, FC, FS, VS, EPS), S0, S1, S2))(
            jnp.asarray(a)
        )
    )
    assert_close(F_dfx, _numpy_friction(e.T), atol=1e-5, what="friction force (N)")
    # Break-away: the friction force peaks just below F_S (1.477 N observed) before each slip.
    assert 1.45 < float(np.max(_numpy_friction(scipy_benchmark.T))) < 1.6


def test_benchmark_eps_halving_negligible(diffrax_benchmark):
    half = np.asarray(_diffrax_benchmark(EPS / 2))
    # The smoothing changes the vector field only where |v| <~ eps (brief reversals at slip end),
    # by O(eps^2 / |v|) elsewhere; the period is even in eps, so its bias is ~C eps^2.  Halving eps
    # removes 3/4 of that bias.  Requiring the change below 1e-7 relative (observed ~5e-9) keeps the
    # smoothing 4 orders below the 1e-3 agreement asked of the benchmark.
    assert_close(_period(diffrax_benchmark[:, 1]), _period(half[:, 1]), rtol=1e-7, what="period vs eps/2")
    assert_close(diffrax_benchmark[:, 0], half[:, 0], atol=1e-6, what="x(t) vs eps/2 (m)")


def test_benchmark_eps_bias_scales_as_eps_squared(scipy_benchmark):
    # With a 100x wider eps the bias is measurable: it must shrink 4x when eps halves, which shows
    # that the smoothed model converges to the true-|v| model and at what rate.
    T_ref = _period(scipy_benchmark[:, 1])
    bias1 = _period(np.asarray(_diffrax_benchmark(1e-6))[:, 1]) - T_ref
    bias2 = _period(np.asarray(_diffrax_benchmark(5e-7))[:, 1]) - T_ref
    assert bias1 < 0  # a wider smooth |v| over-damps the bristles at reversals: shorter period
    assert_close(bias1 / bias2, 4.0, rtol=0.05, what="period bias ratio eps vs eps/2")


# ------------------------------------------------------------------------------------------------
# Steady-state force at constant sliding velocity.

V_SLIDE = np.array([1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 1e-1])
V_SLIDE = np.concatenate([V_SLIDE, -V_SLIDE])
T_SS = 10.0  # s: the slowest decay time g / (S0 |v|) is 0.15 s at 1e-4 m/s, so e^-67 is left


@jax.jit
def _diffrax_steady_force(v):
    def solve_one(vi):
        term = diffrax.ODETerm(lambda t, z, a: lugre_state_rate(vi, z, S0, FC, FS, VS, EPS))
        sol = diffrax.diffeqsolve(
            term,
            diffrax.Kvaerno5(),
            0.0,
            T_SS,
            None,
            jnp.asarray(0.0),
            stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-14),
            max_steps=10_000,
        )
        z = sol.ys[-1]
        return lugre_force(vi, z, lugre_state_rate(vi, z, S0, FC, FS, VS, EPS), S0, S1, S2)

    return jax.vmap(solve_one)(v)


def test_steady_state_force_curve():
    closed = (FC + (FS - FC) * np.exp(-((V_SLIDE / VS) ** 2))) * np.sign(V_SLIDE) + S2 * V_SLIDE

    def scipy_force(v):
        r = solve_ivp(
            lambda t, z: v - S0 * abs(v) * z / (FC + (FS - FC) * np.exp(-((v / VS) ** 2))),
            (0.0, T_SS),
            [0.0],
            method="Radau",
            rtol=1e-11,
            atol=1e-15,
        )
        return S0 * r.y[0, -1] + S2 * v  # zdot = 0 at steady state

    ref = np.array([scipy_force(v) for v in V_SLIDE])
    assert_close(ref, closed, rtol=1e-8, what="scipy steady state vs closed form")
    # Smoothing bias is eps^2 / (2 v^2) <= 5e-9 relative at 1e-4 m/s.
    got = np.asarray(_diffrax_steady_force(jnp.asarray(V_SLIDE)))
    assert_close(got, closed, rtol=2e-8, what="diffrax steady state vs closed form")
    assert_close(steady_state_force(V_SLIDE, FC, FS, VS, S2), closed, rtol=1e-14, what="steady_state_force")
    # Without the viscous term the quasi-static reduction (xi' = 0) is that same curve.
    assert_close(
        quasistatic_force(V_SLIDE, FC, FS, VS, EPS),
        closed - S2 * V_SLIDE,
        rtol=1e-8,
        what="quasistatic_force vs steady state",
    )


def test_stribeck_and_smoothing_primitives():
    assert_close(stribeck_curve(0.0, FC, FS, VS), FS, what="g(0) = F_S")
    assert_close(stribeck_curve(VS, FC, FS, VS), FC + (FS - FC) / math.e, what="g(v_s)")
    assert_close(stribeck_curve(-2 * VS, FC, FS, VS, exponent=1), FC + (FS - FC) * math.exp(-2), what="exp 1")
    assert_close(smooth_abs(0.0, 1e-3), 1e-3, what="smooth_abs(0)")
    x = np.array([-2.0, -1e-3, 0.0, 1e-3, 3.0])
    assert_close(smooth_abs(x, 1e-3) * smooth_sign(x, 1e-3), x, rtol=1e-15, what="|x| sgn x = x")
    # The point of the smoothing: finite derivatives of the state rate at zero slip.
    d = jax.grad(lambda v: lugre_state_rate(v, 1e-5, S0, FC, FS, VS, EPS))(0.0)
    assert_close(d, 1.0, what="d zdot / dv at v = 0 (|v| has zero slope there)")


# ------------------------------------------------------------------------------------------------
# Quasi-static and Taylor reductions (Eqs. 31-33), with Table 1's friction numbers.

TAB_FC, TAB_FS, TAB_WS = 10.0, 16.6, 2.6  # N, N, rad/s (Table 1)


def test_table1_values_are_what_the_tests_assume():
    fp = FrictionParams()
    assert_close([fp.F_C, fp.F_S, fp.omega_s], [TAB_FC, TAB_FS, TAB_WS], what="Table 1 friction")


def test_taylor_is_second_order_expansion_of_quasistatic():
    eps = 1e-5  # rad/s, FrictionParams default
    u = np.array([0.03, 0.05, 0.1, 0.2])
    for sgn in (1.0, -1.0):
        v = sgn * u * TAB_WS
        diff = np.asarray(quasistatic_force(v, TAB_FC, TAB_FS, TAB_WS, eps)) - np.asarray(
            taylor_force(v, TAB_FC, TAB_FS, TAB_WS, eps)
        )
        # exp(-u^2) = 1 - u^2 + u^4/2 - u^6/6 + u^8/24 ...: Eq. 33 keeps the terms to u^2, so the
        # difference is (F_S - F_C) u^4/2 (1 - u^2/3 + u^4/12 ...).  Checking the ratio to
        # (1 - u^2/3) within u^4/6 fails if the expansion were wrong at any order up to u^6.  The
        # 1e-8 covers rounding: diff is ~1e-6 of forces of ~17 N at u = 0.03.
        leading = (TAB_FS - TAB_FC) * u**4 / 2 * sgn
        assert_close(
            diff / leading,
            1.0 - u**2 / 3,
            rtol=u**4 / 6 + 1e-8,
            what=f"(quasistatic - taylor) / ((F_S - F_C) u^4 / 2), sign {sgn}",
        )


def test_taylor_goes_negative_beyond_threshold():
    eps = 1e-5
    v_thr = TAB_WS * math.sqrt(TAB_FS / (TAB_FS - TAB_FC))  # = 2.6 sqrt(16.6 / 6.6) = 4.1234 rad/s
    assert_close(v_thr, 4.1233996, rtol=1e-7, what="threshold")
    f = lambda v: float(taylor_force(v, TAB_FC, TAB_FS, TAB_WS, eps))  # noqa: E731
    assert f(0.999 * v_thr) > 0 and f(1.001 * v_thr) < 0
    assert f(-0.999 * v_thr) < 0 and f(-1.001 * v_thr) > 0
    assert abs(f(v_thr)) < 1e-12
    # The quasi-static curve it approximates never drops below F_C.
    q = quasistatic_force(np.linspace(0.5, 20.0, 50), TAB_FC, TAB_FS, TAB_WS, eps)
    assert np.all(np.asarray(q) > TAB_FC * (1 - 1e-12))


# ------------------------------------------------------------------------------------------------
# Stator wave speed (Eq. 29), Table 2 drive: f = 45 kHz, V0 = 400 V (peak to peak), alpha = pi/2.


def _omega_st_numpy(f, V0=400.0, alpha=math.pi / 2, c=1.74e-9, fn=4.0e4, zeta=0.01):
    r = f / fn
    return c * V0 * 2 * np.pi * f / np.sqrt((1 - r**2) ** 2 + (2 * zeta * r) ** 2) * np.sin(alpha)


def test_stator_wave_speed_table2():
    usm = USMParams()
    # By hand: f/f_n = 1.125, 1 - 1.265625 = -0.265625, squared 0.070556640625; (2 * 0.01 * 1.125)^2 =
    # 0.00050625; radicand 0.071062890625, root 0.2665762379.  c V0 2 pi f = 1.74e-9 * 400 *
    # 282743.3388 = 0.1967893638.  Ratio 0.7382104 rad/s = 42.2963 deg/s.
    hand = 1.74e-9 * 400.0 * 2 * math.pi * 45e3 / math.sqrt(0.071062890625)
    w = stator_wave_speed(usm, 45e3, 400.0, math.pi / 2)
    assert_close(w, hand, rtol=1e-13, what="omega_st at Table 2")
    assert_close(w, 0.7382104, rtol=1e-6, what="omega_st ~ 0.738 rad/s")
    assert_close(math.degrees(float(w)), 42.2963, rtol=1e-5, what="omega_st in deg/s")
    assert_close(stator_wave_speed(usm, 45e3, 400.0, -math.pi / 2), -hand, rtol=1e-13, what="alpha -> -alpha")
    assert_close(stator_wave_speed(usm, 45e3, 400.0, math.pi / 6), hand / 2, rtol=1e-13, what="sin(alpha)")


def test_stator_wave_speed_printed_form():
    usm = USMParams()
    # Printed radicand at 45 kHz: -0.265625 + 0.00050625 < 0.
    assert np.isnan(float(stator_wave_speed_printed(usm, 45e3, 400.0, math.pi / 2)))
    # Below resonance it is defined: 30 kHz, r = 0.75: radicand 0.4375 + 0.000225 = 0.437725.
    hand = 1.74e-9 * 400.0 * 2 * math.pi * 30e3 / math.sqrt(0.437725)
    assert_close(stator_wave_speed_printed(usm, 30e3, 400.0, math.pi / 2), hand, rtol=1e-13, what="printed, 30 kHz")


def test_stator_wave_speed_gradient_in_frequency():
    usm = USMParams()
    grad = jax.grad(lambda f: stator_wave_speed(usm, f, 400.0, math.pi / 2))
    for f0 in (45e3, 39.8e3, 30e3):  # 39.8 kHz: on the resonance peak (its maximum, slope 0, is at f_n)
        g = float(grad(f0))
        assert np.isfinite(g)
        # Central difference of the independent NumPy formula; the resonance half-width
        # zeta f_n = 400 Hz sets the scale, so h = 0.1 Hz leaves a truncation error ~ (h/400)^2.
        h = 0.1
        fd = (_omega_st_numpy(f0 + h) - _omega_st_numpy(f0 - h)) / (2 * h)
        assert_close(g, fd, rtol=1e-6, what=f"d omega_st / df at {f0} Hz")
