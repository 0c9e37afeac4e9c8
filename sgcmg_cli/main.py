"""The ``sgcmg`` command line: a face on top of ``sgcmg_jax`` (physics) and ``identification``."""

from __future__ import annotations

import argparse
import io
import math
import os
import sys

import numpy as np


def _write_csv(path: str, columns: dict[str, np.ndarray]) -> None:
    from sgcmg_jax import atomic_write_text

    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=np.float64) for n in names])
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, data, delimiter=",", fmt="%.17g")
    atomic_write_text(path, buf.getvalue())
    print(f"wrote {path} ({data.shape[0]} rows)")


def _savefig(fig, path: str) -> None:
    from sgcmg_jax import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format=os.path.splitext(path)[1].lstrip(".") or "png", dpi=120, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())
    print(f"wrote {path}")


def _load_params(path: str | None):
    import sgcmg_jax as sj

    return sj.paper_params() if path is None else sj.load_params(path)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ------------------------------------------------------------------------------------------------


def cmd_simulate(a: argparse.Namespace) -> int:
    import sgcmg_jax as sj

    params = _load_params(a.params)
    inputs = sj.Inputs.constant(a.rpm, a.frequency, a.voltage, math.radians(a.phase_deg))
    model = sj.SGCMGModel(stiffness="constant" if a.model == "normal" else "coupled", torque=a.torque, friction=a.friction)
    if not (a.duration > 0 and a.dt_out > 0):
        raise ValueError(f"--duration ({a.duration}) and --dt-out ({a.dt_out}) must be > 0 seconds")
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
    _write_csv(a.out, cols)
    print(f"solver steps: {int(traj.num_steps)} accepted, {int(traj.num_rejected_steps)} rejected")
    if a.plot:
        plt = _plt()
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
        _savefig(fig, a.plot)
    return 0


def cmd_campbell(a: argparse.Namespace) -> int:
    import sgcmg_jax as sj

    params = _load_params(a.params)
    rpm = np.linspace(a.rpm_min, a.rpm_max, a.n)
    res = sj.campbell(params, rpm, math.radians(a.gimbal_rate_deg_s), stiffness=a.stiffness, form=a.form)
    _write_csv(
        a.out,
        {
            "flywheel_speed_rpm": rpm,
            "k_phi_N_m_per_rad": res["k_phi"],
            "backward_Hz": res["backward_Hz"],
            "forward_Hz": res["forward_Hz"],
            "excitation_1x_Hz": res["excitation_1x_Hz"],
        },
    )
    if a.plot:
        plt = _plt()
        fig, ax = plt.subplots(figsize=(7, 5))
        ax.plot(rpm, res["backward_Hz"], label="backward whirl")
        ax.plot(rpm, res["forward_Hz"], label="forward whirl")
        for h in (1, 2, 3):
            ax.plot(rpm, h * np.asarray(res["excitation_1x_Hz"]), "k--", lw=0.7)
        ax.set_xlabel("flywheel speed (rpm)")
        ax.set_ylabel("frequency (Hz)")
        ax.set_title(f"Campbell diagram ({a.stiffness} stiffness, Eq. 25 {a.form})")
        ax.legend()
        _savefig(fig, a.plot)
    return 0


def cmd_stiffness(a: argparse.Namespace) -> int:
    import jax.numpy as jnp

    import sgcmg_jax as sj

    params = _load_params(a.params)
    b = params.bearing
    if a.vs == "load":
        load = np.linspace(0.0, a.load_max, a.n)
        k = sj.radial_stiffness(b, jnp.asarray(load))
        k_phi = sj.rotational_stiffness(b, jnp.asarray(load))
        _write_csv(a.out, {"radial_load_N": load, "k_radial_N_per_m": k, "k_phi_N_m_per_rad": k_phi})
        x, y, xl = load, np.asarray(k_phi), "radial load F_r (N)"
        curves = {"": y}
    else:
        rpm = np.linspace(a.rpm_min, a.rpm_max, a.n)
        rates = [float(r) for r in a.gimbal_rates_deg_s.split(",")]
        cols = {"flywheel_speed_rpm": rpm}
        curves = {}
        for r in rates:
            kk = np.asarray(sj.rotational_stiffness_map(params, jnp.asarray(rpm), math.radians(r)))
            cols[f"k_phi_at_{r:g}_deg_s_N_m_per_rad"] = kk
            curves[f"gimbal {r:g} deg/s"] = kk
        _write_csv(a.out, cols)
        x, xl = rpm, "flywheel speed (rpm)"
    if a.plot:
        plt = _plt()
        fig, ax = plt.subplots(figsize=(7, 5))
        for lab, y in curves.items():
            ax.plot(x, y, label=lab or None)
        ax.set_xlabel(xl)
        ax.set_ylabel("k_phi (N m/rad)")
        ax.set_title(f"bearing rotational stiffness (preload {float(b.preload):g} N)")
        if len(curves) > 1:
            ax.legend()
        _savefig(fig, a.plot)
    return 0


# ------------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sgcmg",
        description="Model and identify an ultrasonic-motor-driven single-gimbal control moment gyroscope.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("simulate", help="simulate the coupled model; CSV (units in header) and optional plot")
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

    c = sub.add_parser("campbell", help="whirl frequencies vs flywheel speed (Fig. 12); CSV and plot")
    c.add_argument("--params")
    c.add_argument("--rpm-min", type=float, default=0.0)
    c.add_argument("--rpm-max", type=float, default=6000.0)
    c.add_argument("--n", type=int, default=121)
    c.add_argument("--gimbal-rate-deg-s", type=float, default=120.0, help="gimbal rate for the coupled stiffness")
    c.add_argument("--stiffness", choices=["coupled", "constant"], default="coupled")
    c.add_argument("--form", choices=["corrected", "printed"], default="corrected", help="Eq. 25 corrected or as printed")
    c.add_argument("--out", default="campbell.csv")
    c.add_argument("--plot")
    c.set_defaults(func=cmd_campbell)

    k = sub.add_parser("stiffness", help="bearing stiffness vs load, or vs flywheel speed and gimbal rate (Fig. 10)")
    k.add_argument("--params")
    k.add_argument("--vs", choices=["load", "speed"], default="speed")
    k.add_argument("--load-max", type=float, default=100.0, help="largest radial load, N (--vs load)")
    k.add_argument("--rpm-min", type=float, default=0.0)
    k.add_argument("--rpm-max", type=float, default=6000.0)
    k.add_argument("--gimbal-rates-deg-s", default="0,30,60,120", help="comma-separated gimbal rates, deg/s")
    k.add_argument("--n", type=int, default=121)
    k.add_argument("--out", default="stiffness.csv")
    k.add_argument("--plot")
    k.set_defaults(func=cmd_stiffness)

    from . import fit as fit_cmd
    from . import importdata as import_cmd
    from . import sweep as sweep_cmd
    from . import synthesize as synth_cmd

    sweep_cmd.add_parser(sub)
    synth_cmd.add_parser(sub)
    fit_cmd.add_parser(sub)
    import_cmd.add_parser(sub)

    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    from ._cache import enable_compilation_cache

    enable_compilation_cache()  # before the first compile; SGCMG_NO_CACHE=1 turns it off
    from sgcmg_jax import InputError, ParameterError, SimulationError

    from identification import ExperimentError, FitSpecError, LogError

    known = (ParameterError, InputError, SimulationError, OSError, LogError,
             ExperimentError, FitSpecError, KeyError, ValueError)
    try:
        return int(a.func(a) or 0)
    except known as exc:
        print(f"sgcmg {a.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
