"""Elliptic integrals and Hertz ball-bearing stiffness (paper Sec. III.C, Eqs. 10-24).

References are independent of the code under test: scipy's elliptic integrals and brentq, the
curvatures written from the raceway radii (Harris & Kotzalas), Harris' form of the deflection
formula, MODEL_NOTES.md's printed numbers, and central finite differences.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize
import scipy.special
from helpers import assert_close

from sgcmg_jax._bearing import (
    contact_constants,
    curvature_differences,
    curvature_sums,
    deflection_coefficient,
    gyroscopic_radial_load,
    radial_stiffness,
    rotational_stiffness,
    solve_ellipticity,
)
from sgcmg_jax._elliptic import ellipe, ellipk, ellipke
from sgcmg_jax._params import BearingParams, FlywheelParams

RPM = 2.0 * math.pi / 60.0
DEG = math.pi / 180.0


# --------------------------------------------------------------------------------------------
# Independent reference (numpy/scipy), written from Harris & Kotzalas rather than from the code.


def _ref_F_of_kappa(kappa):
    m = 1.0 - 1.0 / kappa**2
    K, E = scipy.special.ellipk(m), scipy.special.ellipe(m)
    return ((kappa**2 + 1.0) * E - 2.0 * K) / ((kappa**2 - 1.0) * E)


def _ref_kappa(F):
    return scipy.optimize.brentq(lambda k: _ref_F_of_kappa(k) - F, 1.0 + 1e-7, 1e5, xtol=1e-14, rtol=1e-15)


def _ref_contacts(d, D_m, alpha0, Z, f_i, f_o, E_r, E_R, nu_r, nu_R):
    """Per contact: (sum_rho, F_rho, kappa, K, E, c) from principal curvatures and brentq."""
    ca = math.cos(alpha0)
    ball = 2.0 / d  # rho_I1 = rho_I2
    # Raceway curvature in the rolling direction: distance from the contact to the bearing axis
    # along the contact normal, (D_m/cos a -+ d)/2; convex (inner) positive, concave (outer) negative.
    races = {
        "inner": (2.0 * ca / (D_m - d * ca), -1.0 / (f_i * d)),
        "outer": (-2.0 * ca / (D_m + d * ca), -1.0 / (f_o * d)),
    }
    E_eq = 2.0 / ((1.0 - nu_r**2) / E_r + (1.0 - nu_R**2) / E_R)
    out = {}
    for name, (rho_II1, rho_II2) in races.items():
        s = 2.0 * ball + rho_II1 + rho_II2
        F = ((ball - ball) + (rho_II1 - rho_II2)) / s
        kappa = _ref_kappa(F)
        m = 1.0 - 1.0 / kappa**2
        K, E = scipy.special.ellipk(m), scipy.special.ellipe(m)
        # Harris: delta = (2K/pi) (pi/(2 kappa^2 E))^(1/3) (3Q/(E' sum_rho))^(2/3) (sum_rho/2), Q = 1 N.
        c = (2.0 * K / math.pi) * (math.pi / (2.0 * kappa**2 * E)) ** (1 / 3) * (3.0 / (E_eq * s)) ** (2 / 3) * s / 2.0
        out[name] = (s, F, kappa, K, E, c)
    return out


def _ref_of(b: BearingParams):
    names = ("d", "D_m", "alpha0", "Z", "f_i", "f_o", "E_r", "E_R", "nu_r", "nu_R")
    return _ref_contacts(*(float(getattr(b, n)) for n in names))


def _replace(b: BearingParams, **values) -> BearingParams:
    names = list(values)
    return eqx.tree_at(lambda p: [getattr(p, n) for n in names], b, [jnp.float64(v) for v in values.values()])


# --------------------------------------------------------------------------------------------
# Elliptic integrals.


def test_ellipk_ellipe_match_scipy():
    # The Table 1 contacts sit at m = 0.975 and 0.992; cover 0 .. 0.995 densely, and beyond.
    m = np.concatenate([np.linspace(0.0, 0.995, 4001), 1.0 - np.logspace(-2.3, -4, 50)])
    K, E = jax.jit(ellipke)(m)
    assert_close(K, scipy.special.ellipk(m), rtol=1e-12, what="K(m)")
    assert_close(E, scipy.special.ellipe(m), rtol=1e-12, what="E(m)")
    assert_close(ellipk(m), scipy.special.ellipk(m), rtol=1e-12, what="ellipk")
    assert_close(ellipe(m), scipy.special.ellipe(m), rtol=1e-12, what="ellipe")


def test_elliptic_derivatives_equal_closed_forms():
    m = np.linspace(1e-3, 0.995, 997)
    K, E = scipy.special.ellipk(m), scipy.special.ellipe(m)
    dK = (E - (1.0 - m) * K) / (2.0 * m * (1.0 - m))
    dE = (E - K) / (2.0 * m)
    assert_close(jax.jit(jax.vmap(jax.grad(ellipk)))(m), dK, rtol=1e-10, what="dK/dm (grad)")
    assert_close(jax.jit(jax.vmap(jax.grad(ellipe)))(m), dE, rtol=1e-10, what="dE/dm (grad)")
    # Forward mode through the same recursion; diagonal Jacobian of an elementwise function.
    assert_close(jnp.diag(jax.jacfwd(ellipk)(m[::50])), dK[::50], rtol=1e-10, what="dK/dm (jacfwd)")
    # m = 0: the closed forms are 0/0, their limits are +-pi/8.
    assert_close(jax.grad(ellipk)(0.0), math.pi / 8, rtol=1e-14, what="dK/dm at 0")
    assert_close(jax.grad(ellipe)(0.0), -math.pi / 8, rtol=1e-14, what="dE/dm at 0")


# --------------------------------------------------------------------------------------------
# Contact ellipse.


def test_solve_ellipticity_matches_brentq_and_fd():
    F = np.array([0.05, 0.3, 0.6, 0.85, 0.8913, 0.9549, 0.98, 0.995, 0.999])
    ref = np.array([_ref_kappa(f) for f in F])
    solve = jax.jit(jax.vmap(solve_ellipticity))
    assert_close(solve(F), ref, rtol=1e-10, what="kappa(F) vs brentq")

    dkappa = jax.jit(jax.vmap(jax.grad(solve_ellipticity)))(F)
    h = 1e-4 * (1.0 - F)
    fd = (solve(F + h) - solve(F - h)) / (2.0 * h)
    assert_close(dkappa, fd, rtol=1e-6, what="dkappa/dF_rho vs central differences")
    assert_close(jnp.diag(jax.jacfwd(solve)(F)), dkappa, rtol=1e-12, what="jacfwd vs grad")


# --------------------------------------------------------------------------------------------
# Hertz constants.

_OTHER_BEARING = dict(d=3.2e-3, D_m=14.0e-3, alpha0=0.3, Z=9.0, f_i=0.52, f_o=0.53, E_R=200e9, nu_R=0.29)


@pytest.mark.parametrize("overrides", [{}, _OTHER_BEARING], ids=["table1", "other"])
def test_hertz_constants_match_scipy_reference(overrides):
    b = _replace(BearingParams(), **overrides)
    ref = _ref_of(b)
    inner, outer = jax.jit(contact_constants)(b)
    s_i, s_o = curvature_sums(b)
    F_i, F_o = curvature_differences(b)
    for name, got, s, F in (("inner", inner, s_i, F_i), ("outer", outer, s_o, F_o)):
        r_s, r_F, r_kappa, r_K, r_E, r_c = ref[name]
        assert_close(s, r_s, rtol=1e-12, what=f"{name} sum_rho")
        assert_close(F, r_F, rtol=1e-12, what=f"{name} F_rho")
        assert_close(got.sum_rho, r_s, rtol=1e-12, what=f"{name} contact.sum_rho")
        assert_close(got.F_rho, r_F, rtol=1e-12, what=f"{name} contact.F_rho")
        assert_close(got.kappa, r_kappa, rtol=1e-8, what=f"{name} kappa")
        assert_close(got.K, r_K, rtol=1e-8, what=f"{name} K")
        assert_close(got.E, r_E, rtol=1e-8, what=f"{name} E")
        assert_close(got.deflection_constant, r_c, rtol=1e-8, what=f"{name} deflection constant")

    Z = float(b.Z)
    coef = (ref["inner"][5] + ref["outer"][5]) * (4.37 / Z) ** (2 / 3)
    assert_close(deflection_coefficient(b), coef, rtol=1e-8, what="A + B")
    # The paper's printed form of A and B (Eqs. 19-21) with its rounded 2.0573.
    E_eq = 2.0 / ((1 - float(b.nu_r) ** 2) / float(b.E_r) + (1 - float(b.nu_R) ** 2) / float(b.E_R))
    paper = sum(
        2.0573 * (K**3 * s / (E_eq**2 * kappa**2 * E * Z**2)) ** (1 / 3) for s, _, kappa, K, E, _ in ref.values()
    )
    assert_close(deflection_coefficient(b), paper, rtol=3e-5, what="A + B vs the paper's 2.0573 form")


def test_hertz_constants_match_model_notes():
    inner, outer = contact_constants(BearingParams())
    # Half a unit of the last digit printed in MODEL_NOTES.md.
    assert_close(inner.kappa, 11.077, atol=5e-4, what="inner kappa")
    assert_close(inner.K, 3.7969, atol=5e-5, what="inner K")
    assert_close(inner.E, 1.01344, atol=5e-6, what="inner E")
    assert_close(outer.kappa, 6.357, atol=5e-4, what="outer kappa")
    assert_close(outer.K, 3.2499, atol=5e-5, what="outer K")
    assert_close(outer.E, 1.03410, atol=5e-6, what="outer E")
    assert_close(inner.deflection_constant, 1.50385e-7, atol=5e-13, what="inner deflection constant")
    assert_close(outer.deflection_constant, 1.62699e-7, atol=5e-13, what="outer deflection constant")


# --------------------------------------------------------------------------------------------
# Loads and stiffness.


def test_radial_stiffness_model_notes_operating_point():
    b = _replace(BearingParams(), preload=0.0)
    I_p = float(FlywheelParams().I_p)
    F_r = gyroscopic_radial_load(b, I_p, 120 * DEG, 4500 * RPM)
    assert_close(F_r, 120 * DEG * I_p * 4500 * RPM / 0.1, rtol=1e-6, what="Eq. 10 load")
    assert_close(F_r, 54.0, rtol=5e-3, what="MODEL_NOTES: F_r about 54 N")
    # Sign of either rate does not change the load (Eq. 10 with magnitudes).
    assert_close(gyroscopic_radial_load(b, I_p, -120 * DEG, -4500 * RPM), F_r, rtol=1e-14, what="load sign")
    assert_close(radial_stiffness(b, 54.0), 2.71e7, rtol=5e-3, what="MODEL_NOTES: k about 2.71e7 N/m")
    assert_close(rotational_stiffness(b, 54.0), 1.35e5, rtol=5e-3, what="MODEL_NOTES: k_phi about 1.35e5")
    assert_close(rotational_stiffness(b, 54.0), radial_stiffness(b, 54.0) * 0.1**2 / 2, rtol=1e-14, what="Eq. 24")


def test_stiffness_scales_as_cube_root_of_load():
    b0 = _replace(BearingParams(), preload=0.0)
    F = np.array([1e-3, 1.0, 54.0, 1e4])
    assert_close(radial_stiffness(b0, 8 * F) / radial_stiffness(b0, F), 2.0, rtol=1e-12, what="k(8F)/k(F), no preload")
    k_ratio = rotational_stiffness(b0, 27 * F) / rotational_stiffness(b0, F)
    assert_close(k_ratio, 3.0, rtol=1e-12, what="k_phi(27F)/k_phi(F)")
    # With the default 5 N preload: cube-root law far above the preload, not near it.
    b = BearingParams()
    big = np.array([1e5, 1e6])
    assert_close(radial_stiffness(b, 8 * big) / radial_stiffness(b, big), 2.0, rtol=2e-5, what="large-load ratio")
    assert_close(
        radial_stiffness(b, 8.0) / radial_stiffness(b, 1.0),
        (13.0 / 6.0) ** (1 / 3),
        rtol=1e-12,
        what="ratio near the preload",
    )


def test_preload_makes_rest_stiffness_finite_and_smooth():
    b = BearingParams()  # preload 5 N
    I_p = float(FlywheelParams().I_p)
    coef = float(deflection_coefficient(b))
    k0 = radial_stiffness(b, 0.0)
    assert_close(k0, 1.5 / coef * 5.0 ** (1 / 3), rtol=1e-12, what="k at rest")
    assert_close(jax.grad(lambda F: radial_stiffness(b, F))(0.0), float(k0) / 15.0, rtol=1e-12, what="dk/dF_r at 0")

    def k_phi_of_rate(w):
        return rotational_stiffness(b, gyroscopic_radial_load(b, I_p, w, 4500 * RPM))

    g0 = jax.grad(k_phi_of_rate)(0.0)
    assert np.isfinite(float(g0)), "d k_phi / d gimbal rate at rest is not finite"
    assert_close(g0, 0.0, atol=1e-12, what="load is flat in the gimbal rate at rest")
    # Finite and equal to differences just off rest, where the smoothing of |omega| acts.
    w, h = 2e-3, 1e-7
    fd = (k_phi_of_rate(w + h) - k_phi_of_rate(w - h)) / (2 * h)
    assert_close(jax.grad(k_phi_of_rate)(w), fd, rtol=1e-6, what="d k_phi / d gimbal rate near rest")
    grads = jax.grad(lambda p: rotational_stiffness(p, 0.0))(b)
    for leaf in jax.tree_util.tree_leaves(grads):
        assert np.all(np.isfinite(np.asarray(leaf))), "parameter gradient at rest not finite"


@pytest.mark.parametrize("preload", [0.0, 5.0])
def test_rotational_stiffness_gradients_equal_finite_differences(preload):
    b = _replace(BearingParams(), preload=preload)
    F_r = 54.0

    f = jax.jit(rotational_stiffness)
    g_b, g_F = jax.jit(jax.grad(rotational_stiffness, argnums=(0, 1)))(b, F_r)

    h = 1e-5 * F_r
    assert_close(g_F, (f(b, F_r + h) - f(b, F_r - h)) / (2 * h), rtol=1e-6, what="d k_phi / d F_r")

    for name in ("d", "D_m", "Z", "f_i", "f_o", "preload", "alpha0", "l", "E_R", "nu_r"):
        x = float(getattr(b, name))
        step = 1e-5 * (abs(x) if x != 0 else 1.0)
        fd = (f(_replace(b, **{name: x + step}), F_r) - f(_replace(b, **{name: x - step}), F_r)) / (2 * step)
        assert_close(getattr(g_b, name), fd, rtol=1e-6, atol=1e-9 * float(f(b, F_r)), what=f"d k_phi / d {name}")
    assert abs(float(g_b.f_i)) > 0 and abs(float(g_b.alpha0)) > 0, "geometry must reach the ellipse solve"


def test_vmap_over_loads_equals_loop():
    b = BearingParams()
    loads = np.concatenate([[0.0], np.logspace(-3, 4, 15)])
    coef = deflection_coefficient(b)
    batched = jax.jit(jax.vmap(lambda F: rotational_stiffness(b, F, coef)))(loads)
    looped = np.array([float(rotational_stiffness(b, F)) for F in loads])
    assert_close(batched, looped, rtol=1e-13, what="vmap over loads")

    # A batch of bearings (the ellipse solve under vmap) equals a loop as well.
    ds = np.array([1.5e-3, 2e-3, 2.5e-3])
    batch = jax.jit(jax.vmap(lambda d: rotational_stiffness(_replace(b, d=d), 54.0)))(ds)
    loop = np.array([float(rotational_stiffness(_replace(b, d=d), 54.0)) for d in ds])
    assert_close(batch, loop, rtol=1e-13, what="vmap over ball diameter")
