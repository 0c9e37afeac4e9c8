"""Plots of profile likelihoods (``identification.profile``): the curve, the threshold, the intervals."""

from __future__ import annotations

import io
import math
import os


def plot_profiles(result, path) -> str | None:
    """One panel per profiled parameter of ``result`` (its ``identifiability["profiles"]``): the
    likelihood-ratio statistic LR against the parameter, the chi2_1 threshold, the profile interval
    (shaded; an open side reaches the panel's edge), the symmetric Wald interval (dashed) and the
    transformed-space Wald interval (dotted).  Written atomically to ``path`` (PNG); returns it,
    or None when nothing was profiled."""
    profs = result.identifiability.get("profiles") or {}
    if not profs:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sgcmg_jax import atomic_write_bytes

    ivs = result.identifiability.get("intervals") or {}
    n = len(profs)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.8 * rows), squeeze=False)
    for ax, (name, pr) in zip(axes.flat, profs.items()):
        xs, lr = pr["curve"]["values"], pr["curve"]["statistic"]
        ax.plot(xs, lr, "o-", ms=3, label="profile LR")
        ax.axhline(pr["threshold"], color="k", lw=0.8, label=f"threshold {pr['threshold']:.2f}")
        lo, hi = pr["interval"]
        ax.axvspan(lo if lo is not None else min(xs), hi if hi is not None else max(xs), color="C0", alpha=0.12)
        iv = ivs.get(name, {})
        for key, style, lab in (("wald", "--", "Wald"), ("transformed_wald", ":", "transformed Wald")):
            if key in iv:
                for k, b in enumerate(iv[key]):
                    ax.axvline(b, color="C3" if key == "wald" else "C2", ls=style, lw=1, label=lab if k == 0 else None)
        ax.axvline(pr["value"], color="k", lw=0.5)
        if pr["coordinate"] == "log" and min(xs) > 0:
            ax.set_xscale("log")
        ax.set_ylim(-0.2, max(2.5 * pr["threshold"], min(max(lr), 4 * pr["threshold"])))
        ax.set_xlabel(name)
        ax.set_ylabel("2 dC / (s^2 tau)")
        ax.set_title(f"{name}: {pr['status']}", fontsize=9)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(os.fspath(path), buf.getvalue())
    return os.fspath(path)
