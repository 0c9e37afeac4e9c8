"""``sgcmg synthesize``: simulate an experiment description and write a synthetic encoder log.

    sgcmg synthesize [--params FILE] --experiment FILE --out STEM [--seed N] [--overwrite]

Wire it into the main parser with ``add_parser(subparsers)``; it also runs as
``python -m sgcmg_cli synthesize ...`` (same arguments, same bytes written).
"""

from __future__ import annotations

import argparse
import sys
import time


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``synthesize`` sub-command on an ``argparse`` sub-parsers object; returns it."""
    s = subparsers.add_parser(
        "synthesize",
        help="simulate an experiment (JSON) and write a synthetic encoder log (STEM.csv + STEM.json)",
        description="Simulate an experiment description (docs/experiments.md) with the coupled model and write "
        "a synthetic sgcmg-log/1 log: quantized encoder counts with noise, the hall-sensor flywheel speed, "
        "and a sidecar with the true parameters. Deterministic: the same command writes the same bytes.",
    )
    s.add_argument(
        "--params", help="parameter file (JSON, SI units) of the true parameters; default: the paper's Table 1"
    )
    s.add_argument("--experiment", required=True, help="experiment description (JSON, docs/experiments.md)")
    s.add_argument(
        "--out", required=True, help="output stem: writes STEM.csv and STEM.json (a .csv/.json suffix is accepted)"
    )
    s.add_argument("--seed", type=int, help="random seed; overrides the experiment file's measurement.seed")
    s.add_argument("--overwrite", action="store_true", help="replace existing log files")
    s.set_defaults(func=cmd_synthesize)
    return s


def cmd_synthesize(a: argparse.Namespace) -> int:
    """Run ``sgcmg synthesize`` for parsed arguments; prints what it wrote.  Returns the exit code."""
    import sgcmg_jax as sj
    from identification import ExperimentError, load_experiment, synthesize

    if a.seed is not None and a.seed < 0:
        print("sgcmg synthesize: error: --seed must be >= 0", file=sys.stderr)
        return 2
    try:
        desc = load_experiment(a.experiment)
        params = sj.paper_params() if a.params is None else sj.load_params(a.params)
        t0 = time.perf_counter()
        log = synthesize(params, desc, a.out, overwrite=a.overwrite, seed=a.seed)
        elapsed = time.perf_counter() - t0
    except ExperimentError as exc:
        print(f"sgcmg synthesize: error: {exc}", file=sys.stderr)
        return 2
    seed = log.metadata["x_seed"]
    print(
        f"wrote {log.path} ({log.n_samples} samples, {log.duration:g} s, columns {', '.join(log.columns)}; "
        f"sha256 {log.sha256})"
    )
    print(
        f"wrote {log.sidecar_path} (synthetic, experiment {log.experiment!r}, label {log.label!r}, seed {seed}; "
        f"sha256 {log.sidecar_sha256})"
    )
    print(f"simulated and measured in {elapsed:.2f} s")
    return 0
