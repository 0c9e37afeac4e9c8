"""``sgcmg sweep``: batched simulations over flywheel speeds and/or a parameter; one CSV row per point.

    sgcmg sweep --rpm-min 1000 --rpm-max 6000 --n 11 --out sweep.csv
    sgcmg sweep --param sigma0 --values 1e5,2e5,4e5 [--rpm 4500] --out sigma0.csv
    sgcmg sweep --param sigma0 --param-min 1e5 --param-max 4e5 --n 4 --out sigma0.csv
    sgcmg sweep --rpm-min 3000 --rpm-max 6000 --n 4 --param preload --values 2,5,10 --out grid.csv

A parameter together with an explicit ``--rpm-min/--rpm-max`` range gives the grid (outer product,
speed varying slowest).  Columns and units: ``sgcmg_jax.SweepResult``.  Failed points
(solver status) are listed on stdout and kept in the CSV with ok=0 and NaN figures.

Wire it into the main parser with ``add_parser(subparsers)``; it also runs as
``python -m sgcmg_cli sweep ...``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ._common import UsageError

DEFAULT_RPM_MIN = 1000.0
DEFAULT_RPM_MAX = 6000.0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``sweep`` sub-command on an ``argparse`` sub-parsers object; returns it."""
    s = subparsers.add_parser(
        "sweep",
        help="batched simulations over flywheel speeds and/or a parameter: CSV of fluctuation, harmonics, "
        "stiffness and transient figures per point",
        description="Simulate the SGCMG once per point (jitted, vmapped, in chunks) and write one CSV row per "
        "point: gimbal-rate fluctuation amplitude/std and 1x/2x/3x harmonics (deg/s) in the stable period, "
        "k_phi mean and fluctuation (N m/rad), phi transient length (s), solver status. Sweeps the flywheel "
        "speed (--rpm-min/--rpm-max/--n), a parameter (--param with --values or --param-min/--param-max), "
        "or both (a grid).",
    )
    s.add_argument("--params", help="parameter file (JSON, SI units); default: the paper's Table 1")
    s.add_argument("--rpm-min", type=float, help=f"lowest flywheel speed, rpm (default {DEFAULT_RPM_MIN:g})")
    s.add_argument("--rpm-max", type=float, help=f"highest flywheel speed, rpm (default {DEFAULT_RPM_MAX:g})")
    s.add_argument("--n", type=int, default=11, help="points of each linear range (default 11)")
    s.add_argument(
        "--rpm",
        type=float,
        default=4500.0,
        help="fixed flywheel speed of a parameter sweep without --rpm-min/--rpm-max, rpm (default 4500)",
    )
    s.add_argument("--param", metavar="NAME", help="parameter to sweep (dotted or short name, e.g. sigma0)")
    s.add_argument("--values", metavar="A,B,C", help="comma-separated values of --param (SI units)")
    s.add_argument("--param-min", type=float, help="lowest value of --param (with --param-max and --n)")
    s.add_argument("--param-max", type=float, help="highest value of --param")
    s.add_argument("--duration", type=float, default=0.5, help="simulated time per point, s (default 0.5)")
    s.add_argument("--dt-out", type=float, default=1e-3, help="output sample period, s (default 1e-3)")
    s.add_argument("--t-stable", type=float, default=0.3, help="start of the stable period, s (default 0.3)")
    s.add_argument("--model", choices=["coupled", "normal"], default="coupled")
    s.add_argument(
        "--y0",
        choices=["steady", "rest"],
        default="steady",
        help="initial state: flywheel on its steady rocking orbit (default) or at rest",
    )
    s.add_argument(
        "--rtol",
        type=float,
        help="solver tolerance, rtol = atol, with Tsit5 (default: sgcmg_jax.sweep's, Dopri8 at 7e-9)",
    )
    s.add_argument("--max-steps", type=int, help="solver step limit per point (default: sgcmg_jax.DEFAULT_MAX_STEPS)")
    s.add_argument("--chunk-size", type=int, default=64, help="points per compiled batch (default 64)")
    s.add_argument(
        "--shard",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="spread each chunk over all JAX devices (default: when there are several; on a CPU machine "
        "sgcmg makes one device per core, at most 8; SGCMG_DEVICES=N sets the count, 1 keeps one device)",
    )
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.add_argument("--out", required=True, help="output CSV (units in the header)")
    s.set_defaults(func=cmd_sweep)
    return s


def _param_values(a) -> np.ndarray | None:
    if a.param is None:
        if a.values is not None or a.param_min is not None or a.param_max is not None:
            raise UsageError("--values/--param-min/--param-max need --param NAME")
        return None
    if a.values is not None:
        if a.param_min is not None or a.param_max is not None:
            raise UsageError("give either --values or --param-min/--param-max, not both")
        try:
            vals = [float(v) for v in a.values.split(",") if v.strip()]
        except ValueError:
            raise UsageError(f"--values {a.values!r}: expected comma-separated numbers, e.g. 1e5,2e5") from None
        if not vals:
            raise UsageError("--values: no values given")
        return np.asarray(vals)
    if a.param_min is None or a.param_max is None:
        raise UsageError("--param needs --values a,b,c or both --param-min and --param-max")
    return np.linspace(a.param_min, a.param_max, a.n)


def cmd_sweep(a: argparse.Namespace) -> int:
    """Run ``sgcmg sweep`` for parsed arguments; prints what it wrote and the failed points."""
    import sgcmg_jax as sj
    from sgcmg_jax import sweep

    if not (a.duration > 0 and a.dt_out > 0):
        raise UsageError(f"--duration ({a.duration}) and --dt-out ({a.dt_out}) must be > 0 seconds")
    if not 0 <= a.t_stable < a.duration:
        raise UsageError(f"--t-stable ({a.t_stable}) must lie in [0, --duration) = [0, {a.duration})")
    if a.n < 1:
        raise UsageError(f"--n must be >= 1, got {a.n}")
    if a.chunk_size < 1:
        raise UsageError(f"--chunk-size must be >= 1, got {a.chunk_size}")
    params = sj.paper_params() if a.params is None else sj.load_params(a.params)
    model = sj.SGCMGModel(stiffness="constant" if a.model == "normal" else "coupled")
    n_t = int(round(a.duration / a.dt_out)) + 1
    ts = np.linspace(0.0, a.duration, n_t)

    pvals = _param_values(a)
    rpm_range = a.rpm_min is not None or a.rpm_max is not None
    rpm_min = DEFAULT_RPM_MIN if a.rpm_min is None else a.rpm_min
    rpm_max = DEFAULT_RPM_MAX if a.rpm_max is None else a.rpm_max
    if rpm_min > rpm_max:
        raise UsageError(f"--rpm-min ({rpm_min:g}) exceeds --rpm-max ({rpm_max:g})")
    rpms = np.linspace(rpm_min, rpm_max, a.n)
    kw = {}
    if a.rtol is not None:
        kw.update(rtol=a.rtol, atol=a.rtol)
    if a.max_steps is not None:
        kw.update(max_steps=a.max_steps)
    common = dict(
        ts=ts,
        t_stable=a.t_stable,
        y0=a.y0,
        model=model,
        chunk_size=a.chunk_size,
        progress=not a.no_progress,
        shard=a.shard,
        **kw,
    )
    if pvals is None:
        what = f"flywheel speed {rpm_min:g}..{rpm_max:g} rpm ({a.n} points)"
        t0 = time.perf_counter()
        res = sweep(params, None, rpms, **common)
    elif rpm_range:
        name = sj.resolve_name(a.param)
        what = f"grid of flywheel speed ({a.n} points) x {name} ({pvals.size} values)"
        t0 = time.perf_counter()
        res = sweep(params, None, {"flywheel_speed_rpm": rpms, name: pvals}, **common)
    else:
        name = sj.resolve_name(a.param)
        what = f"{name} ({pvals.size} values) at {a.rpm:g} rpm"
        t0 = time.perf_counter()
        res = sweep(params, sj.Inputs.constant(a.rpm), pvals, name=name, **common)
    elapsed = time.perf_counter() - t0
    res.to_csv(a.out)
    print(
        f"wrote {a.out} ({len(res)} rows: {what}; {a.model} model, {a.duration:g} s per point, "
        f"stable from {a.t_stable:g} s)"
    )
    print(
        f"simulated {len(res)} points in {elapsed:.2f} s ({len(res) / max(elapsed, 1e-9):.3g} points/s, "
        f"compile included; {res.info['devices']} device{'s' if res.info['devices'] != 1 else ''})"
    )
    if res.failed.size:
        print(res.describe_failures())
    else:
        print("all points succeeded")
    return 0
