"""``sgcmg simulate``: simulate the coupled model; a CSV with units in its header, and a plot."""

from __future__ import annotations

import argparse
import math

import numpy as np

from ._common import UsageError, load_params, pyplot, savefig, write_csv


def add_parser(subparsers) -> argparse.ArgumentParser:
    s = subparsers.add_parser("simulate", help="simulate the coupled model; CSV (units in header) and optional plot")
    s.add_argument("--params", help="parameter file (JSON, SI units); default: the paper's Table 1")
    s.add_argument("--rpm", type=float, default=4500.0, help="flywheel speed, rpm (default 4500)")
    s.add_argument("--duration", type=float, default=1.0, help="simulated time, s (default 1)")
    s.add_argument("--dt-out", type=float, default=1e-3, help="output sample period, s (default 1e-3)")
    s.add_argument("--frequency", type=float, default=45e3, help="USM drive frequency, Hz (Table 2: 45e3)")
    s.add_argument("--voltage", type=float, default=400.0, help="USM drive voltage, V (Table 2: 400)")
    s.add_argument("--phase-deg", type=float, default=90.0, help="USM phase difference, deg (Table 2: 90)")
    s.add_argument("--initial-rate-deg-s", type=float, default=0.0, help="initial gimbal rate, deg/s")
    s.add_argument("--model", choices=["coupled", "normal"], default="coupled")
    s.add_argument("--torque", choices=["reaction", "euler", "paper"], default="reaction")
    s.add_argument("--friction", choices=["lugre", "quasistatic", "taylor"], default="lugre")
    s.add_argument("--rtol", type=float, default=1e-8)
    s.add_argument("--max-steps", type=int, default=2_000_000)
    s.add_argument("--out", default="simulation.csv", help="output CSV (default simulation.csv)")
    s.add_argument("--plot", help="also write a plot to this PNG")
    s.set_defaults(func=cmd_simulate)
    return s


def cmd_simulate(a: argparse.Namespace) -> int:
    import sgcmg_jax as sj

    params = load_params(a.params)
    inputs = sj.Inputs.constant(a.rpm, a.frequency, a.voltage, math.radians(a.phase_deg))
    model = sj.SGCMGModel(
        stiffness="constant" if a.model == "normal" else "coupled", torque=a.torque, friction=a.friction
    )
    if not (a.duration > 0 and a.dt_out > 0):
        raise UsageError(f"--duration ({a.duration}) and --dt-out ({a.dt_out}) must be > 0 seconds")
    n = int(round(a.duration / a.dt_out)) + 1
    ts = np.linspace(0.0, a.duration, n)
    y0 = sj.initial_state(gimbal_rate=math.radians(a.initial_rate_deg_s))
    traj = sj.simulate(params, inputs, ts, y0=y0, model=model, rtol=a.rtol, max_steps=a.max_steps)
    out = sj.trajectory_outputs(traj, params, inputs, model)
    cols = {
        "time_s": ts,
        "gimbal_angle_rad": traj.theta,
        "gimbal_rate_rad_s": traj.omega,
        "phi_rad": traj.phi,
        "psi_rad": traj.psi,
        "xi_rad": traj.xi,
        "k_phi_N_m_per_rad": out["k_phi"],
        "T_z_N_m": out["T_z"],
        "w_st_rad_s": out["w_st"],
    }
    write_csv(a.out, cols)
    print(f"solver steps: {int(traj.num_steps)} accepted, {int(traj.num_rejected_steps)} rejected")
    if a.plot:
        plt = pyplot()
        fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        ax[0].plot(ts, np.degrees(np.asarray(traj.omega)))
        ax[0].set_ylabel("gimbal rate (deg/s)")
        ax[1].plot(ts, np.asarray(traj.phi) * 1e6, label="phi")
        ax[1].plot(ts, np.asarray(traj.psi) * 1e6, label="psi")
        ax[1].set_ylabel("rocking (urad)")
        ax[1].legend()
        ax[2].plot(ts, np.asarray(out["k_phi"]))
        ax[2].set_ylabel("k_phi (N m/rad)")
        ax[2].set_xlabel("time (s)")
        fig.suptitle(f"{a.model} model, {a.rpm:g} rpm")
        savefig(fig, a.plot)
    return 0
