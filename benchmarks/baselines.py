"""What a user would write instead: scipy and NumPy versions of the benchmark cases.

The vector field is the independent NumPy model of ``tests/reference.py`` (``coupled_rhs``, plain
Python floats and ``math``: the fastest form for scipy's one-state-at-a-time calls), imported, not
copied.  What that module lacks is added here, written from the same equations:

- ``coupled_rhs_batched``: the same vector field vectorised over a batch of flywheel speeds
  (NumPy arrays of shape (B, 9)), for the batched fixed-step RK4 sweep;
- ``steady_state``: the steady unbalance orbit of the flywheel (docs/model.md; ``synchronous_state``)
  as the initial rocking state;
- ``simulate_log``: a log's simulation with a stepped drive phase (integrated piecewise, the
  drive phase being constant between steps), for the fit and gradient baselines;
- ``rk4_batched``: classical RK4 at constant dt over a batch (the paper's integrator).
"""

from __future__ import annotations

import math
import time

import _common  # noqa: F401  (sys.path to tests/)
import numpy as np
from reference import bearing_coefficient, coupled_rhs, default_reference_params, k_phi_coupled, wave_speed
from scipy.integrate import solve_ivp

# The scaled state of sgcmg_jax (STATE_SCALE): typical magnitudes of each component.  scipy's atol
# is absolute per component, so a user matches accuracy with atol = rtol * scale.
STATE_SCALE = np.array([1e-6, 1e-6, 1e-3, 1e-3, 1.0, 1e-2, 1e-5, 1.0, 1.0])


def params(overrides: dict | None = None) -> dict:
    p = default_reference_params()
    p.update(overrides or {})
    return p


def steady_state(p: dict, coef: float, rpm: float, spin_angle: float = 0.0, gimbal_rate: float = 0.0) -> np.ndarray:
    """State at rest in the gimbal with the flywheel on its steady rocking orbit:
    z = phi + i psi = T_u exp(i spin) / (k_phi + (I_p - I_r) Omega^2 + i c Omega)."""
    spin = rpm * 2 * math.pi / 60
    k = k_phi_coupled(p, coef, gimbal_rate, spin)
    a = p["U_d"] * spin**2 / (k + (p["I_p"] - p["I_r"]) * spin**2 + 1j * p["c_rock"] * spin)
    z = a * complex(math.cos(spin_angle), math.sin(spin_angle))
    dz = 1j * spin * z
    return np.array([z.real, z.imag, dz.real, dz.imag, 0.0, gimbal_rate, 0.0, spin_angle, 0.0])


def solve(rhs, ts, y0, method: str, rtol: float, t0: float | None = None):
    """scipy solve_ivp with atol = rtol * STATE_SCALE; raises on failure."""
    t0 = float(ts[0]) if t0 is None else t0
    sol = solve_ivp(rhs, (t0, float(ts[-1])), y0, method=method, t_eval=ts, rtol=rtol, atol=rtol * STATE_SCALE)
    if not sol.success:
        raise RuntimeError(f"scipy {method} failed: {sol.message}")
    return sol


def forward(method: str, rtol: float, duration: float, rpm: float = 4500.0, drive=(45e3, 400.0, math.pi / 2)):
    """The forward case from rest: (ys (n, 9), record)."""
    p = params()
    ts = np.linspace(0.0, duration, int(round(duration / 1e-3)) + 1)
    rhs = coupled_rhs(p, bearing_coefficient(p), rpm, *drive)
    t = time.perf_counter()
    sol = solve(rhs, ts, np.zeros(9), method, rtol)
    wall = time.perf_counter() - t
    rec = dict(
        nfev=int(sol.nfev), njev=int(sol.njev), nlu=int(sol.nlu), wall_s=wall, steps=int(sol.t.size) if False else None
    )
    return sol.y.T, rec


# ------------------------------------------------------------------------------------------------
# Logs with stepped drive phase (fit and gradient baselines)


def simulate_log(
    p: dict,
    rpm: float,
    freq: float,
    volts: float,
    phase_steps,
    spin_angle: float,
    ts: np.ndarray,
    method: str,
    rtol: float,
    coef: float | None = None,
) -> np.ndarray:
    """Gimbal angle theta(ts) of one log.  ``phase_steps``: [(t_from, alpha), ...] (zero-order
    hold, first at ts[0]).  Starts on the steady rocking orbit with the gimbal at rest."""
    coef = bearing_coefficient(p) if coef is None else coef
    y = steady_state(p, coef, rpm, spin_angle)
    out = np.empty(ts.size)
    bounds = [s[0] for s in phase_steps[1:]] + [np.inf]
    t0 = float(ts[0])
    for (t_from, alpha), t_to in zip(phase_steps, bounds):
        rhs = coupled_rhs(p, coef, rpm, freq, volts, alpha)
        sel = (ts >= t_from) & (ts < t_to) if t_to != np.inf else ts >= t_from
        t_end = float(ts[-1]) if t_to == np.inf else float(t_to)
        if t_end <= t0:
            continue
        t_eval = ts[sel]
        sol = solve_ivp(
            rhs,
            (t0, t_end),
            y,
            method=method,
            t_eval=np.concatenate([t_eval, [t_end]]) if (t_eval.size == 0 or t_eval[-1] < t_end) else t_eval,
            rtol=rtol,
            atol=rtol * STATE_SCALE,
        )
        if not sol.success:
            raise RuntimeError(f"scipy {method} failed: {sol.message}")
        out[sel] = sol.y[4, : t_eval.size]
        y = sol.y[:, -1].copy()
        t0 = t_end
    return out


# ------------------------------------------------------------------------------------------------
# Batched NumPy: the same vector field over a batch of flywheel speeds


def coupled_rhs_batched(p: dict, coef: float, rpm: np.ndarray, f: float, v0: float, alpha: float):
    """The vector field of ``reference.coupled_rhs`` (coupled stiffness, reaction torque, LuGre)
    for a batch: ``rhs(t, Y)`` with Y of shape (B, 9) returns dY/dt (B, 9)."""
    spin = np.asarray(rpm, dtype=np.float64) * 2 * math.pi / 60
    w_st = wave_speed(p, f, v0, alpha)
    t_u = p["U_d"] * spin**2
    inertia = p["I_R"] + p["I_r"] + p["I_gy"]
    load_coef = p["I_p"] * np.abs(spin) / p["l"]
    kfac = 1.5 / coef * p["l"] ** 2 / 2
    eps2 = p["eps_rate"] ** 2
    sp_ip = spin * p["I_p"]
    c, i_r = p["c_rock"], p["I_r"]
    dF = p["F_S"] - p["F_C"]

    def rhs(t, y):
        phi, psi, dphi, dpsi, omega, xi, sa = y[:, 0], y[:, 1], y[:, 2], y[:, 3], y[:, 5], y[:, 6], y[:, 7]
        abs_w = omega * omega / np.sqrt(omega * omega + eps2)
        k = kfac * np.cbrt(abs_w * load_coef + p["preload"])
        out = np.empty_like(y)
        out[:, 0] = dphi
        out[:, 1] = dpsi
        out[:, 2] = (t_u * np.cos(sa) - c * dphi - sp_ip * dpsi - k * phi) / i_r
        out[:, 3] = (t_u * np.sin(sa) - c * dpsi + sp_ip * dphi - k * psi) / i_r
        out[:, 4] = omega
        v = w_st - omega
        g = p["F_C"] + dF * np.exp(-((v / p["omega_s"]) ** 2))
        dxi = v - p["sigma0"] * np.sqrt(v * v + p["eps_slip"] ** 2) * xi / g
        out[:, 5] = (p["r0"] * (p["sigma0"] * xi + p["sigma1"] * dxi) - p["C_R"] * omega + k * psi + c * dpsi) / inertia
        out[:, 6] = dxi
        out[:, 7] = spin
        out[:, 8] = 0.0
        return out

    return rhs


def rk4_batched(rhs, y0: np.ndarray, duration: float, dt: float, out_dt: float = 1e-3) -> np.ndarray:
    """Classical RK4 at constant dt on a batch; the state every ``out_dt``: (n_out, B, 9)."""
    # stays: the baseline itself (the paper's integrator as a user writes it); scipy has no fixed-step RK4
    stride = int(round(out_dt / dt))
    n_out = int(round(duration / out_dt)) + 1
    assert abs(stride * dt - out_dt) < 1e-15
    y = np.array(y0, dtype=np.float64)
    out = np.empty((n_out,) + y.shape)
    out[0] = y
    h2, h6 = dt / 2, dt / 6
    k = 0
    for j in range(1, n_out):
        for _ in range(stride):
            t = k * dt
            k1 = rhs(t, y)
            k2 = rhs(t + h2, y + h2 * k1)
            k3 = rhs(t + h2, y + h2 * k2)
            k4 = rhs(t + dt, y + dt * k3)
            y = y + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            k += 1
        out[j] = y
    return out
