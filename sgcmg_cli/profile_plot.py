"""Plots of profile likelihoods (``identification.profile``): the curve, the threshold, the intervals."""

from __future__ import annotations

import math
import os

import numpy as np


def plot_profiles(result, path) -> str | None:
    """One panel per profiled parameter of ``result`` (its ``identifiability["profiles"]``): the
    likelihood-ratio statistic LR against the parameter, the chi2_1 threshold, the profile interval
    (shaded; an open side reaches the panel's edge), the symmetric Wald interval (dashed) and the
    transformed-space Wald interval (dotted); the parameter in its unit, SI-prefixed where its
    values are large or small (``unit_scale``).  Written atomically to ``path`` (PNG); returns it,
    or None when nothing was profiled."""
    profs = result.identifiability.get("profiles") or {}
    if not profs:
        return None
    from ._common import FIG_WIDTH, axis_label, figure, savefig, unit_scale

    ivs = result.identifiability.get("intervals") or {}
    n = len(profs)
    cols = min(n, 2)
    rows = math.ceil(n / cols)
    fig, axes = figure(rows, cols, width=FIG_WIDTH if cols > 1 else 0.6 * FIG_WIDTH, height=0.4 + 3.4 * rows)
    axes = np.atleast_1d(axes)
    for k, (ax, (name, pr)) in enumerate(zip(axes.flat, profs.items())):
        lr = pr["curve"]["statistic"]
        # the parameter in its unit with an SI prefix where large or small (sigma0: kN/m, not x10^5)
        f, unit = unit_scale(pr["curve"]["values"], result.units[name])
        xs = [f * v for v in pr["curve"]["values"]]
        ax.plot(xs, lr, "o-", ms=3, label="profile statistic")
        ax.axhline(pr["threshold"], color="k", lw=0.8, label=f"95 % threshold {pr['threshold']:.2f}")
        lo, hi = pr["interval"]
        ax.axvspan(
            f * lo if lo is not None else min(xs), f * hi if hi is not None else max(xs), color="C0", alpha=0.12,
            label="profile interval",
        )  # fmt: skip
        iv = ivs.get(name, {})
        for key, style, lab in (("wald", "--", "Wald"), ("transformed_wald", ":", "transformed Wald")):
            if key in iv:
                for j, b in enumerate(iv[key]):
                    ax.axvline(
                        f * b, color="C3" if key == "wald" else "C2", ls=style, lw=1, label=lab if j == 0 else None
                    )
        ax.axvline(f * pr["value"], color="k", lw=0.5, label="estimate")
        # a log axis only where the points span a decade or more (else its ticks crowd: 1.52x10^5 ...)
        if pr["coordinate"] == "log" and min(xs) > 0 and max(xs) > 10 * min(xs):
            ax.set_xscale("log")
        ax.set_ylim(-0.2, max(2.5 * pr["threshold"], min(max(lr), 4 * pr["threshold"])))
        ax.set_xlabel(axis_label(name, unit))
        ax.set_ylabel(r"likelihood ratio $2\,\Delta C/(s^2\tau)$")
        ax.set_title(f"{name}: {pr['status']}")
        if k == 0:
            ax.legend(loc="best", fontsize=8.5)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    savefig(fig, os.fspath(path), announce=False)
    return os.fspath(path)
