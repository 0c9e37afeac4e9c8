"""Independent NumPy/SciPy reference of the coupled SGCMG model, written from the equations of the
paper (and docs/model.md for the documented deviations), sharing no code with sgcmg_jax.

Used by tests only: a scipy ``solve_ivp`` on ``coupled_rhs`` is the reference the JAX model must
match.
"""

from __future__ import annotations

import math

from scipy.optimize import brentq
from scipy.special import ellipe, ellipk

TABLE1 = dict(
    I_r=2.9e-3,
    I_p=5.46e-3,
    U_d=2e-6,
    l=0.1,
    I_gy=0.27e-3,
    C_R=2.46e-4,
    d=2e-3,
    D_m=9.5e-3,
    alpha0=math.radians(10.0),
    Z=8.0,
    f_i=0.515,
    f_o=0.525,
    E_r=320e9,
    E_R=210e9,
    nu_r=0.26,
    nu_R=0.3,
    I_R=3.5e-6,
    f_n=4.0e4,
    c_mech=1.74e-9,
    zeta=0.01,
    r0=35e-3,
    omega_s=2.6,
    F_S=16.6,
    F_C=10.0,
)
# This project's documented defaults for what the paper lacks (docs/model.md).
EXTRA = dict(c_rock=0.1052, k_phi_normal=1.9e5, preload=5.0, eps_rate=1e-3, sigma0=2.0e5, sigma1=30.0, eps_slip=1e-4)


def default_reference_params() -> dict:
    return {**TABLE1, **EXTRA}


def hertz_deflection_constants(p: dict) -> tuple[float, float]:
    """(c_inner, c_outer) in m/N^(2/3): delta = c Q^(2/3), Harris' point contact, exact ellipse."""
    g = p["d"] * math.cos(p["alpha0"]) / p["D_m"]
    e_eq = 2.0 / ((1 - p["nu_r"] ** 2) / p["E_r"] + (1 - p["nu_R"] ** 2) / p["E_R"])
    out = []
    for f, sgn in ((p["f_i"], +1), (p["f_o"], -1)):
        conform = 2 * g / (1 - g) if sgn > 0 else -2 * g / (1 + g)
        sum_rho = (4 - 1 / f + conform) / p["d"]
        f_rho = (1 / f + conform) / (4 - 1 / f + conform)

        def eq(kappa):
            m = 1 - 1 / kappa**2
            return ((kappa**2 + 1) * ellipe(m) - 2 * ellipk(m)) / ((kappa**2 - 1) * ellipe(m)) - f_rho

        kappa = brentq(eq, 1.0001, 100.0, xtol=1e-15, rtol=1e-15)
        m = 1 - 1 / kappa**2
        big_k, big_e = ellipk(m), ellipe(m)
        out.append((4.5 * big_k**3 * sum_rho / (math.pi**2 * e_eq**2 * kappa**2 * big_e)) ** (1 / 3))
    return out[0], out[1]


def bearing_coefficient(p: dict) -> float:
    """A + B of Eq. 21 with Stribeck's Q_d = 4.37 F_r / Z (Eq. 18)."""
    ci, co = hertz_deflection_constants(p)
    return (ci + co) * (4.37 / p["Z"]) ** (2 / 3)


def k_phi_coupled(p: dict, coef: float, omega: float, spin: float) -> float:
    abs_w = omega * omega / math.sqrt(omega * omega + p["eps_rate"] ** 2)
    f_r = abs_w * p["I_p"] * abs(spin) / p["l"]
    k = 1.5 / coef * (f_r + p["preload"]) ** (1 / 3)
    return k * p["l"] ** 2 / 2


def wave_speed(p: dict, f: float, v0: float, alpha: float) -> float:
    r = f / p["f_n"]
    return p["c_mech"] * v0 * 2 * math.pi * f / math.sqrt((1 - r * r) ** 2 + (2 * p["zeta"] * r) ** 2) * math.sin(alpha)


def coupled_rhs(p: dict, coef: float, rpm: float, f: float, v0: float, alpha: float, stiffness="coupled"):
    """NumPy vector field of the default model (coupled stiffness, reaction torque, LuGre)."""
    spin = rpm * 2 * math.pi / 60
    w_st = wave_speed(p, f, v0, alpha)
    t_u = p["U_d"] * spin**2
    inertia = p["I_R"] + p["I_r"] + p["I_gy"]

    def rhs(t, y):
        phi, psi, dphi, dpsi, theta, omega, xi, spin_angle, _ = y
        k = k_phi_coupled(p, coef, omega, spin) if stiffness == "coupled" else p["k_phi_normal"]
        ddphi = (t_u * math.cos(spin_angle) - p["c_rock"] * dphi - spin * p["I_p"] * dpsi - k * phi) / p["I_r"]
        ddpsi = (t_u * math.sin(spin_angle) - p["c_rock"] * dpsi + spin * p["I_p"] * dphi - k * psi) / p["I_r"]
        torque_on_gimbal = k * psi + p["c_rock"] * dpsi
        v = w_st - omega
        g = p["F_C"] + (p["F_S"] - p["F_C"]) * math.exp(-((v / p["omega_s"]) ** 2))
        dxi = v - p["sigma0"] * math.sqrt(v * v + p["eps_slip"] ** 2) * xi / g
        friction = p["sigma0"] * xi + p["sigma1"] * dxi
        domega = (p["r0"] * friction - p["C_R"] * omega + torque_on_gimbal) / inertia
        return [dphi, dpsi, ddphi, ddpsi, omega, domega, dxi, spin, 0.0]

    return rhs
