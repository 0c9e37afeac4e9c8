"""``sgcmg simulate``: simulate the coupled model; a CSV with units in its header, and a plot."""

from __future__ import annotations

import argparse
import math

import numpy as np

from ._common import UsageError, load_params, savefig, write_csv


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
    # sgcmg_jax.GIMBAL_FRICTION, written out: the parser is built before jax may be imported
    # (main: EQX_ON_ERROR and the devices come first); tests/test_cli.py checks the two agree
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
        title = f"{a.model} model, {a.rpm:g} rpm, {a.voltage:g} V, phase {a.phase_deg:g} deg"
        savefig(simulation_figure(ts, traj.omega, traj.phi, traj.psi, out["k_phi"], title=title), a.plot)
    return 0


def simulation_figure(ts, omega, phi, psi, k_phi, *, title: str):
    """Three panels over time ``ts`` (s): the gimbal rate ``omega`` (rad/s, drawn in deg/s), the
    flywheel's rocking angles ``phi`` and ``psi`` (rad, drawn with an SI prefix: urad) and the
    bearing's rotational stiffness ``k_phi`` (N m/rad, prefixed where large: kN m/rad).  Returns
    the figure."""
    from ._common import axis_label, figure, unit_scale

    fig, ax = figure(3, 1, height=7.2, sharex=True)
    ts = np.asarray(ts, dtype=np.float64)
    ax[0].plot(ts, np.degrees(np.asarray(omega)))
    ax[0].set_ylabel(axis_label("gimbal rate", "deg/s"))
    phi, psi = np.asarray(phi, dtype=np.float64), np.asarray(psi, dtype=np.float64)
    f, unit = unit_scale(np.concatenate([phi, psi]), "rad")
    ax[1].plot(ts, f * phi, label="phi (about x_w)")
    ax[1].plot(ts, f * psi, label="psi (about z_s, the gimbal axis)")
    ax[1].set_ylabel(axis_label("rocking angle", unit))
    # above the panel, not over the oscillation
    ax[1].legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=2, frameon=False, borderaxespad=0.2)
    k_phi = np.asarray(k_phi, dtype=np.float64)
    f, unit = unit_scale(k_phi, "N m/rad")
    ax[2].plot(ts, f * k_phi)
    ax[2].set_ylabel(axis_label("stiffness k_phi", unit))
    ax[2].set_xlabel(axis_label("time", "s"))
    fig.suptitle(title)
    return fig
