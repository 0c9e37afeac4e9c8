"""``sgcmg fit``: fit friction and stiffness parameters to encoder logs, write fit.json and plots."""

from __future__ import annotations

import argparse
import os
import shlex
import sys

import numpy as np

from ._common import UsageError


def add_parser(subparsers) -> argparse.ArgumentParser:
    f = subparsers.add_parser(
        "fit",
        help="fit friction/stiffness parameters to encoder logs (fit.json with errors bars, plots)",
        description="Fit the coupled SGCMG model to sgcmg-log/1 logs, or a 1-DOF friction axis to "
        "axis-log/1 logs (docs/log_format.md; `sgcmg import` makes them from EMPS and HSM150). "
        "Positive parameters are fitted in log space, F_C as a ratio to F_S, offsets linearly; per-log "
        "nuisances (encoder offset, flywheel phase) are estimated. Results go to OUT/fit.json (atomically) "
        "and OUT/*.png.",
    )
    f.add_argument("logs", nargs="+", metavar="LOG", help="log CSV files (or their stems, or a folder)")
    f.add_argument(
        "--free",
        default=None,
        help="comma-separated free parameters (gimbal: dotted or short names, default "
        "sigma0,sigma1,F_S,F_C,omega_s,preload; axis: default by --friction)",
    )
    f.add_argument(
        "--friction",
        # sgcmg_jax.AXIS_FRICTION, written out (the parser is built before jax may be imported);
        # tests/test_cli.py checks the two agree
        choices=["none", "coulomb", "stribeck", "lugre"],
        default=None,
        help="axis logs only: the friction law (default coulomb; none = the no-friction baseline)",
    )
    f.add_argument(
        "--validate",
        nargs="+",
        default=[],
        metavar="LOG",
        help="axis logs only: held-out logs to simulate with the fitted parameters; their errors "
        "go to fit.json under 'validation'",
    )
    # sgcmg_jax.VELOCITY_ESTIMATORS' names, written out so that --help needs no JAX import
    f.add_argument(
        "--loop",
        choices=["continuous", "sampled"],
        default=None,
        help="closed-loop axis logs only: simulate the loop law continuously on the true state (default) or "
        "as a digital controller sampled at the log's rate, its command held over the period (--velocity, "
        "--delay-samples)",
    )
    f.add_argument(
        "--velocity",
        choices=["central2", "backward", "filtered", "true"],
        default=None,
        help="--loop sampled: the controller's velocity estimate, (q_k - q_{k-2})/2h (central2, default: the "
        "EMPS bench's), (q_k - q_{k-1})/h (backward), backward through a first-order low-pass (filtered, "
        "--velocity-cutoff) or the true velocity sampled (true)",
    )
    f.add_argument(
        "--velocity-cutoff", type=float, default=None, metavar="HZ", help="--velocity filtered: cut-off (default 100)"
    )
    f.add_argument(
        "--delay-samples", type=int, default=None, metavar="N", help="--loop sampled: computation delay (default 0)"
    )
    f.add_argument(
        "--mount",
        nargs="?",
        type=float,
        const=66.0,
        default=None,
        metavar="HZ",
        help="gimbal logs: read the angle through the stand's flexible mount (a resonance driven by the "
        "gimbal acceleration), its frequency, damping and gain fitted too (added to a --free list; "
        "--fix NAME=VALUE holds one); HZ: the start frequency "
        "(default 66, the paper's stand; the fit's diagnostics name the one they find)",
    )
    f.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE", help="fix a parameter (SI units)")
    f.add_argument("--params", help="base parameter file (JSON); default: the paper's Table 1")
    f.add_argument("--start", help="JSON file of start values for free parameters")
    f.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI", help="search bounds")
    # identification.FitOptions checks it too; named here so that --help needs no JAX import
    # idim: the EMPS benchmark's inverse-model least squares, axis logs only (sgcmg_cli.fit_idim)
    f.add_argument("--method", choices=["lm", "lbfgs", "adam", "idim"], default="lm")
    f.add_argument("--max-iterations", type=int, default=60)
    f.add_argument("--out", default="fit_out", help="output folder (default fit_out)")
    f.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.json")
    f.add_argument(
        "--multistart",
        type=int,
        default=1,
        metavar="N",
        help="N seeded starts within a factor 2 of the start; keeps the lowest cost (no checkpoints)",
    )
    f.add_argument("--seed", type=int, default=0, help="seed of the multistart draws")
    prof = f.add_mutually_exclusive_group()
    prof.add_argument(
        "--profile",
        action="store_true",
        help="profile-likelihood 95 %% intervals for every free parameter (each point re-optimised: a "
        "few LM iterations per point, ~10-15 points per parameter); reported instead of the Wald ones",
    )
    prof.add_argument(
        "--profile-flagged",
        action="store_true",
        help="profile the parameters the identifiability report flags (weak, correlated, poorly determined, "
        "curved), even after a fit that did not converge. The default profiles them after a converged fit",
    )
    prof.add_argument(
        "--no-profile",
        action="store_true",
        help="no profiles: Wald intervals only, the flagged parameters named in the report (on the bundled "
        "logs this saves about 3x the fit's own time)",
    )
    f.add_argument(
        "--curvature-check",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="check each parameter's standard error within +-1 SE of its estimate (on by default; 2 residual "
        "evaluations per free parameter, 2 Jacobians more for one near the threshold); those that change by more "
        "than 1.2x are flagged and profiled. --no-curvature-check skips it",
    )
    f.add_argument("--no-plots", action="store_true")
    f.set_defaults(func=cmd_fit)
    return f


def _parse_assignments(items, what):
    out = {}
    for it in items:
        if "=" not in it:
            raise UsageError(f"{what} {it!r}: expected NAME=VALUE")
        k, v = it.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def cmd_fit(a: argparse.Namespace) -> int:
    import json

    from identification import FitOptions, fit, load_logs, model_for_logs, multistart, write_result

    if a.method == "idim":
        from .fit_idim import cmd_fit_idim

        return cmd_fit_idim(a)
    # every input is checked before anything is written: OUT is made only once the fit can start
    options = FitOptions(method=a.method, max_iterations=a.max_iterations, curvature_check=a.curvature_check)
    logs = load_logs(a.logs)  # files, stems or folders (every log in them)
    model = model_for_logs(logs, friction=a.friction)
    if a.mount is not None:
        model = _with_mount(model, a.mount)
    model = _with_loop(model, a)
    if a.validate and not model.validates:
        raise UsageError(
            f"--validate is not offered for the {model.name} model's logs; compare fits on held-out logs by hand"
        )
    fixed = {k: _number(v, f"--fix {k}") for k, v in _parse_assignments(a.fix, "--fix").items()}
    free = [s for s in a.free.split(",") if s] if a.free else None
    if a.mount is None:
        _refuse_mount_names([*(free or []), *fixed])
    base = model.start_params(logs, options) if a.params is None else model.base_from_file(a.params)
    if fixed:
        base = model.check_params(model.set_params(base, {model.resolve_name(k): v for k, v in fixed.items()}))
    held = {model.resolve_name(k) for k in fixed}
    if free is None:
        # --fix takes a parameter out of the default list: holding it is what the user asked
        free = [n for n in model.default_free if model.resolve_name(n) not in held]
    else:
        clash = {model.resolve_name(n) for n in free} & held
        if clash:
            raise UsageError(f"{sorted(clash)} both free and fixed: drop it from --free or from --fix")
    if a.mount is not None:
        free = _free_the_mount(model, free, held, listed=a.free is not None)
    sources = _held_sources(model, a, held)
    start = None
    if a.start:
        with open(a.start, encoding="utf-8") as fh:
            try:
                start = json.load(fh)
            except json.JSONDecodeError as exc:
                raise UsageError(f"--start {a.start}: not valid JSON ({exc}). Fix: write {{name: value}}") from None
    bounds = {}
    for k, v in _parse_assignments(a.bounds, "--bounds").items():
        lo, sep, hi = v.partition(":")
        if not sep:
            raise UsageError(f"--bounds {k}={v}: expected NAME=LO:HI, e.g. sigma0=1e4:1e7")
        bounds[k] = (_number(lo, f"--bounds {k} (low)"), _number(hi, f"--bounds {k} (high)"))
    if a.multistart > 1:
        res, all_fits = multistart(
            logs,
            free,
            n_starts=a.multistart,
            seed=a.seed,
            base=base,
            start=start,
            bounds=bounds,
            options=options,
            model=model,
            held_sources=sources,
        )
        print("multistart costs: " + ", ".join(f"{r.cost:.6g}" for r in all_fits))
    else:
        res = fit(
            logs,
            free,
            base=base,
            start=start,
            bounds=bounds,
            options=options,
            model=model,
            checkpoint=os.path.join(a.out, "checkpoint.json"),
            resume=a.resume,
            held_sources=sources,
        )
    _profiles(res, a)
    command = "sgcmg " + " ".join(shlex.quote(x) for x in sys.argv[1:]) if sys.argv else None
    validation = _validate(res, model, a.validate) if a.validate else None
    os.makedirs(a.out, exist_ok=True)
    write_result(res, os.path.join(a.out, "fit.json"), command=command, extra=dict(validation=validation))
    print(res.table())
    if validation:
        for v in validation:
            print(f"validation {v['label']}: " + ", ".join(f"{k} {v[k]:.4g}" for k in v if k != "label"))
    print(f"wrote {os.path.join(a.out, 'fit.json')}  (wall {res.wall_time_s:.1f} s)")
    if not a.no_plots:
        _plots(res, a.out)
    return 0


def _profiles(res, a: argparse.Namespace) -> None:
    """Profile intervals where the Wald ones cannot be trusted (issue 31): by default the flagged
    parameters after a converged fit; every parameter with ``--profile``; none with ``--no-profile``.
    After a fit that did not converge a profile would be measured from a point that is not the
    optimum, so the default skips it and says so (``--profile-flagged`` forces it)."""
    from identification import flagged_parameters, profile

    if a.no_profile:
        return
    if a.profile:
        profile(res, "all", progress=True)  # reported in res's table and fit.json
        return
    names = flagged_parameters(res)
    if not names:
        return
    if not (res.converged or a.profile_flagged):
        print(
            f"profiles skipped for the flagged {', '.join(names)}: the fit did not converge, and a profile is "
            "measured from the optimum. Fix: --resume the fit to convergence, or force them with --profile-flagged"
        )
        return
    print(f"profiling the flagged {', '.join(names)} (Wald intervals unreliable there; --no-profile skips this)")
    profile(res, names, progress=True)


def _with_loop(model, a: argparse.Namespace):
    """The axis plug-in with ``--loop``/``--velocity``/``--delay-samples``/``--velocity-cutoff`` applied."""
    from identification.models import AxisFitModel

    sampled_only = {
        "--velocity": a.velocity,
        "--velocity-cutoff": a.velocity_cutoff,
        "--delay-samples": a.delay_samples,
    }
    given = [k for k, v in sampled_only.items() if v is not None]
    if a.loop is None and not given:
        return model
    if not isinstance(model, AxisFitModel) or not model.closed_loop:
        raise UsageError("--loop, --velocity and --delay-samples apply to closed-loop axis logs (e.g. EMPS): drop them")
    if a.loop != "sampled" and given:
        raise UsageError(f"{', '.join(given)} set the sampled controller: add --loop sampled")
    if a.velocity_cutoff is not None and a.velocity != "filtered":
        raise UsageError("--velocity-cutoff is the filtered derivative's: add --velocity filtered")
    if a.loop == "continuous":
        return model
    import sgcmg_jax as sj

    try:
        opts = {} if a.velocity_cutoff is None else {"cutoff_hz": a.velocity_cutoff}
        velocity = sj.velocity_estimator(a.velocity or "central2", **opts)
        return AxisFitModel(
            model.friction, closed_loop=True, loop="sampled", velocity=velocity, delay_samples=a.delay_samples or 0
        )
    except ValueError as exc:
        raise UsageError(f"{exc}") from None


def _with_mount(model, start_hz: float):
    """The gimbal plug-in with the mount model on, its resonance started at ``start_hz``."""
    from identification.models import SGCMGFitModel

    if not isinstance(model, SGCMGFitModel):
        raise UsageError("--mount applies to gimbal (sgcmg-log/1) logs only. Fix: drop --mount")
    if not (start_hz > 0 and np.isfinite(start_hz)):
        raise UsageError(f"--mount {start_hz}: the start frequency must be a positive number of Hz, e.g. --mount 66")
    return SGCMGFitModel(model.model, phase_grid=model.phase_grid, mount=True, mount_start=dict(resonance_Hz=start_hz))


def _free_the_mount(model, free: list[str], held: set[str], *, listed: bool) -> list[str]:
    """``free`` with the mount's parameters that neither ``free`` nor ``--fix`` (``held``) names
    added: ``--mount`` asks for the mount model, and a mount held at its start fits none.

    ``listed``: whether ``free`` is the user's ``--free`` (then what is added is said on stderr)."""
    named = {model.resolve_name(n) for n in free}
    added = [n for n in model.mount_names if n not in named and n not in held]
    if added and listed:
        print(
            f"--mount: fitting {', '.join(added)} too (hold one at a value with --fix NAME=VALUE, "
            "e.g. --fix mount.gain=0.08)",
            file=sys.stderr,
        )
    return [*free, *added]


def _refuse_mount_names(names) -> None:
    """Refuse mount parameters named in --free or --fix without --mount (the plain model has none)."""
    bad = [n for n in names if n.startswith(("mount.", "mount_"))]
    if bad:
        raise UsageError(f"{bad}: mount parameters exist with the mount model only. Fix: add --mount [HZ]")


def _held_sources(model, a: argparse.Namespace, held: set[str]) -> dict[str, str]:
    """Where each parameter's value in the fit's base comes from, as the report names it
    ({canonical name: source}; the fit keeps the entries of the parameters it holds)."""
    from identification.models import SGCMGFitModel

    # the mount model's default base holds the mount's start too
    sources = {n: model.value_source(n, start=a.params is None) for n in model.params_to_dict(model.default_base())}
    if isinstance(model, SGCMGFitModel) and model.mount:
        sources["mount.damping_ratio"] = sources["mount.gain"] = "--mount's default start (the paper's stand)"
        sources["mount.resonance_Hz"] = f"--mount's start frequency ({a.mount:g} Hz)"
    if a.params is not None:
        sources.update({n: f"--params {a.params}" for n in _file_names(model, a.params)})
    sources.update({n: "fixed by --fix" for n in held})
    return sources


def _file_names(model, path: str) -> list[str]:
    """The canonical names a --params file sets (nested groups flattened; other keys skipped:
    the file has been read and checked already)."""
    import json

    with open(path, encoding="utf-8") as fh:
        data = json.load(fh)
    flat = []
    for k, v in data.items():
        if isinstance(v, dict):
            flat.extend(f"{k}.{kk}" for kk in v)
        else:
            flat.append(k)
    out = []
    for k in flat:
        try:
            out.append(model.resolve_name(k))
        except KeyError:  # "units", "comment", "_..." entries
            pass
    return out


def _number(text: str, what: str) -> float:
    from identification import number_text  # the one number rule of every input (a finite plain decimal)

    v = number_text(text)
    if v is None:
        raise UsageError(f"{what}: {text!r} is not a number (a finite plain decimal in SI units, e.g. 1.5e5)")
    return v


def _validate(res, model, paths):
    from identification import load_logs

    params = model.set_params(res.base, dict(zip(res.names, res.values)))
    out = []
    for lg in load_logs(paths):
        v = model.validate(params, lg)
        row = dict(
            label=lg.label,
            position_rms=v["position_rms"],
            position_rel=v["position_rel"],
            velocity_rel=v["velocity_rel"],
        )
        if "force_rel" in v:
            row["force_rel"] = v["force_rel"]
        out.append(row)
    return out


def _plots(res, out):
    """fit_logs.png (per log and channel: the measured and fitted rate, the residual against the
    noise floor, the residual's spectrum with the diagnostics' lines), fit_summary.png (the
    correlation of the estimates; the cost against iteration, the stages marked) and, where
    profiled, fit_profiles.png."""
    from ._common import savefig

    savefig(_logs_figure(res), os.path.join(out, "fit_logs.png"), announce=False)
    savefig(_summary_figure(res), os.path.join(out, "fit_summary.png"), announce=False)
    print(f"wrote {out}/fit_logs.png, {out}/fit_summary.png")
    from .profile_plot import plot_profiles

    if plot_profiles(res, os.path.join(out, "fit_profiles.png")):
        print(f"wrote {out}/fit_profiles.png")


# what the rate of a channel is called on the plots (a channel not listed: "CHANNEL rate")
_RATE_NAMES = {"angle": "gimbal rate", "position": "velocity"}
# the residual kinds of the fit's stages, as the cost history's legend names them
_STAGE_NAMES = {"increments": "increments (sample-to-sample differences)", "levels": "levels (the samples)"}


def _logs_figure(res):
    """One row per log and channel, three panels: the rate (sample-to-sample differences / dt) of
    the measured and fitted channel, the residual (fitted - measured) with +-1 noise floor (the
    diagnostics'), and its amplitude spectrum (2 |FFT| / n: a sinusoid's amplitude) with the lines
    the diagnostics found, from ``res.logs``.  Every axis in the channel's unit (``ChannelFit.unit``), prefixed
    where the values are small (urad); the residuals and their spectra of one channel share one
    unit and one scale over all the logs, so that the rows compare."""
    from matplotlib.ticker import NullFormatter

    from ._common import FIG_WIDTH, axis_label, pyplot, unit_scale

    plt = pyplot()
    diag = {(e["log"], e["channel"]): e for e in (res.diagnostics or {}).get("logs", [])}
    rows = [(lf, c, ch) for lf in res.logs for c, ch in lf.channels.items()]
    # one residual unit per channel: from every log's residual and noise floor
    pooled: dict[str, list] = {}
    for d, c, ch in rows:
        pooled.setdefault(c, [ch.unit]).extend([ch.residual, [diag.get((d.label, c), {}).get("noise_floor") or 0.0]])
    res_unit = {c: unit_scale(np.concatenate(v[1:]), v[0]) for c, v in pooled.items()}
    shared: dict[str, list] = {}  # channel -> (residual, spectrum axes, lines marked) per row
    fig = plt.figure(figsize=(FIG_WIDTH, 0.5 + 2.9 * len(rows)), layout="constrained")
    subs = fig.subfigures(len(rows), 1, squeeze=False)[:, 0]
    for k, (sub, (d, c, ch)) in enumerate(zip(subs, rows)):
        unit = ch.unit
        name = os.path.splitext(os.path.basename(d.path))[0]
        title = name if d.label in (name, d.path) else f"{name}: {d.label}"
        sub.suptitle(f"{title}  [{c}]", fontsize=11, ha="left", x=0.01, fontweight="bold")
        ax = sub.subplots(1, 3, gridspec_kw=dict(width_ratios=[1.1, 1.1, 1]))
        t, dt = d.ts, np.diff(d.ts)
        rates = np.diff(ch.measured) / dt, np.diff(ch.fitted) / dt
        f_rate, u_rate = unit_scale(np.concatenate(rates), f"{unit}/s" if unit else "")
        ax[0].plot(t[1:], f_rate * rates[0], lw=1.2, color="C0", label="measured")
        ax[0].plot(t[1:], f_rate * rates[1], lw=0.7, color="C1", label="fitted")
        ax[0].set_ylabel(axis_label(_RATE_NAMES.get(c, f"{c} rate"), u_rate))
        ri = ch.residual
        e = diag.get((d.label, c), {})
        floor = e.get("noise_floor")
        f_res, u_res = res_unit[c]
        ax[1].plot(t, f_res * ri, lw=0.7, color="C2")
        if floor:
            for sign in (-1, 1):
                ax[1].axhline(sign * f_res * floor, color="k", ls="--", lw=0.9)
        sd = f"SD {f_res * float(np.std(ri)):.3g} {u_res}".rstrip()
        stats = sd + (f"; dashed: \u00b1noise floor {f_res * floor:.3g} {u_res}".rstrip() if floor else "")
        head = "residual = fitted \N{MINUS SIGN} measured\n" if k == 0 else ""
        ax[1].set_title(head + stats)
        ax[1].set_ylabel(axis_label("residual", u_res))
        freq = np.fft.rfftfreq(ri.size, float(np.median(dt)))[1:]
        amp = 2.0 * np.abs(np.fft.rfft(ri - ri.mean()))[1:] / ri.size
        ax[2].semilogy(freq, f_res * amp, lw=0.7, color="C2")
        ax[2].yaxis.set_minor_formatter(NullFormatter())  # decades only: "6x10^1 4x10^1 ..." crowds
        for p in e.get("peaks", []):
            j = int(np.argmin(np.abs(freq - p["frequency_Hz"])))
            tag = f"{p['harmonic']}x" if p.get("harmonic") else f"{p['frequency_Hz']:.0f} Hz"
            ax[2].plot(freq[j], f_res * amp[j], "v", color="C3", ms=6)
            ax[2].annotate(tag, (freq[j], f_res * amp[j]), xytext=(0, 6), textcoords="offset points", ha="center",
                           fontsize=9, color="C3")  # fmt: skip
        shared.setdefault(c, []).append((ax[1], ax[2], bool(e.get("peaks"))))
        ax[2].set_ylabel(axis_label("residual amplitude", u_res))
        for a, xl in zip(ax, ("time (s)", "time (s)", "frequency (Hz)")):
            a.set_xlabel(xl)
        if k == 0:
            # the legend above the panel, where it hides no data
            ax[0].legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, frameon=False, borderaxespad=0.2)
            ax[2].set_title("residual spectrum\n" + r"$\blacktriangledown$ lines found (Nx: flywheel)")
    # one channel's residuals and spectra on the same scales in every row (the same ticks: the rows
    # compare at a glance), with room for the lines' labels on the spectra
    for panels in shared.values():
        lims = np.array([[*a1.get_ylim(), *a2.get_ylim()] for a1, a2, _ in panels])
        peaks = any(p for _, _, p in panels)
        for a1, a2, _ in panels:
            a1.set_ylim(lims[:, 0].min(), lims[:, 1].max())
            a2.set_ylim(lims[:, 2].min(), lims[:, 3].max() * (4 if peaks else 1))
    return fig


def _summary_figure(res):
    """The correlation matrix of the estimates (values in the cells) and the cost after each chunk
    against the iterations done, each stage its own line, the stage changes marked: the cost is
    another function in each stage (increments, then levels), so it may rise where one begins."""
    from matplotlib.ticker import MaxNLocator

    from ._common import figure

    fig, ax = figure(1, 2, height=4.6, gridspec_kw=dict(width_ratios=[1, 1.15]))
    p = len(res.names)
    short = [n.split(".")[-1] for n in res.names]
    labels = short if len(set(short)) == p else list(res.names)
    im = ax[0].imshow(res.correlation, vmin=-1, vmax=1, cmap="RdBu_r")
    ax[0].set_xticks(range(p), labels, rotation=45 if p > 2 else 0, ha="right" if p > 2 else "center")
    ax[0].set_yticks(range(p), labels)
    ax[0].grid(False)
    if p <= 10:
        for i in range(p):
            for j in range(p):
                r = float(res.correlation[i, j])
                ax[0].text(j, i, f"{r:+.2f}", ha="center", va="center", fontsize=9 if p <= 6 else 7.5,
                           color="white" if abs(r) > 0.6 else "black")  # fmt: skip
    fig.colorbar(im, ax=ax[0], shrink=0.85, label="correlation coefficient")
    ax[0].set_title("correlation of the estimates")
    hist = np.asarray(res.history, dtype=np.float64)
    its = list(res.history_iterations)
    stages = list(res.history_stages)
    a = ax[1]
    if len(its) == hist.size and len(stages) == hist.size:
        x = np.asarray(its, dtype=np.float64)
        starts = [i for i in range(hist.size) if i == 0 or stages[i] != stages[i - 1]]
        for n, i0 in enumerate(starts):
            i1 = starts[n + 1] if n + 1 < len(starts) else hist.size
            a.plot(
                x[i0:i1],
                hist[i0:i1],
                "o-",
                ms=4,
                color=f"C{n}",
                label=f"stage {n + 1}: {_STAGE_NAMES.get(stages[i0], stages[i0])}",
            )
            if n:
                label = "stage change: a new cost, so a jump" if n == 1 else None
                a.axvline(x[i0], color="0.35", ls="--", lw=1, label=label)
        a.set_xlabel("iteration")
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
        # below the panel: the history runs corner to corner, a legend inside would hide a point
        a.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), frameon=False)
    else:  # a result made without the per-entry iterations: the entries in order
        a.plot(hist, "o-", ms=4)
        a.set_xlabel("history entry (one per checkpoint chunk)")
    if hist.size and np.all(hist > 0) and hist.max() > 20 * hist.min():
        a.set_yscale("log")
    a.set_ylabel(r"cost $\frac{1}{2}\Sigma\, r_i^{\,2}$ ($r_i$ in residual units)")
    a.set_title(f"cost history ({res.iterations} iterations)")
    return fig
