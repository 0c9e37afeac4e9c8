"""``sgcmg campbell``: whirl frequencies vs flywheel speed (Fig. 12, Eq. 25); CSV and plot."""

from __future__ import annotations

import argparse
import math

import numpy as np

from ._common import load_params, pyplot, savefig, write_csv


def add_parser(subparsers) -> argparse.ArgumentParser:
    c = subparsers.add_parser("campbell", help="whirl frequencies vs flywheel speed (Fig. 12); CSV and plot")
    c.add_argument("--params")
    c.add_argument("--rpm-min", type=float, default=0.0)
    c.add_argument("--rpm-max", type=float, default=6000.0)
    c.add_argument("--n", type=int, default=121)
    c.add_argument("--gimbal-rate-deg-s", type=float, default=120.0, help="gimbal rate for the coupled stiffness")
    c.add_argument("--stiffness", choices=["coupled", "constant"], default="coupled")
    c.add_argument(
        "--form", choices=["corrected", "printed"], default="corrected", help="Eq. 25 corrected or as printed"
    )
    c.add_argument("--out", default="campbell.csv")
    c.add_argument("--plot")
    c.set_defaults(func=cmd_campbell)
    return c


def cmd_campbell(a: argparse.Namespace) -> int:
    import sgcmg_jax as sj

    params = load_params(a.params)
    rpm = np.linspace(a.rpm_min, a.rpm_max, a.n)
    res = sj.campbell(params, rpm, math.radians(a.gimbal_rate_deg_s), stiffness=a.stiffness, form=a.form)
    write_csv(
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
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(7, 5))
        ax.plot(rpm, res["backward_Hz"], label="backward whirl")
        ax.plot(rpm, res["forward_Hz"], label="forward whirl")
        for h in (1, 2, 3):
            ax.plot(rpm, h * np.asarray(res["excitation_1x_Hz"]), "k--", lw=0.7)
        ax.set_xlabel("flywheel speed (rpm)")
        ax.set_ylabel("frequency (Hz)")
        ax.set_title(f"Campbell diagram ({a.stiffness} stiffness, Eq. 25 {a.form})")
        ax.legend()
        savefig(fig, a.plot)
    return 0
