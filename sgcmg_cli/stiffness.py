"""``sgcmg stiffness``: bearing stiffness vs radial load, or vs flywheel speed and gimbal rate (Fig. 10)."""

from __future__ import annotations

import argparse
import math

import numpy as np

from ._common import load_params, pyplot, savefig, write_csv


def add_parser(subparsers) -> argparse.ArgumentParser:
    k = subparsers.add_parser(
        "stiffness", help="bearing stiffness vs load, or vs flywheel speed and gimbal rate (Fig. 10)"
    )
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
    return k


def cmd_stiffness(a: argparse.Namespace) -> int:
    import jax.numpy as jnp

    import sgcmg_jax as sj

    params = load_params(a.params)
    b = params.bearing
    if a.vs == "load":
        load = np.linspace(0.0, a.load_max, a.n)
        k = sj.radial_stiffness(b, jnp.asarray(load))
        k_phi = sj.rotational_stiffness(b, jnp.asarray(load))
        write_csv(a.out, {"radial_load_N": load, "k_radial_N_per_m": k, "k_phi_N_m_per_rad": k_phi})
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
        write_csv(a.out, cols)
        x, xl = rpm, "flywheel speed (rpm)"
    if a.plot:
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(7, 5))
        for lab, y in curves.items():
            ax.plot(x, y, label=lab or None)
        ax.set_xlabel(xl)
        ax.set_ylabel("k_phi (N m/rad)")
        ax.set_title(f"bearing rotational stiffness (preload {float(b.preload):g} N)")
        if len(curves) > 1:
            ax.legend()
        savefig(fig, a.plot)
    return 0
