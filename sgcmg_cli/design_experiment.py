"""``sgcmg design-experiment``: the drive schedule that determines the friction parameters best.

    sgcmg design-experiment REQUEST.json --out DIR [--iterations N]

The request (JSON; ``data/design_request.json`` is an example, docs/experiment_design.md the
reference) fixes the free parameters, the values they are planned at, the number of logs, their
total duration, the drive segments per log, the physical limits and the criterion.  Writes to DIR
(atomically): ``experiments/designed_K.json`` (experiment descriptions, valid input for
``sgcmg synthesize``), ``design.json`` (the request, the predicted standard errors and
correlations of the designed and the baseline set, the optimiser's history, run times),
``schedule.png`` and ``information.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from typing import Any

from ._common import UsageError, savefig


def add_parser(subparsers) -> argparse.ArgumentParser:
    s = subparsers.add_parser(
        "design-experiment",
        help="optimise a drive schedule for identification (D-optimal design) and compare it with a baseline set",
        description="Optimise the drive schedule (phase, voltage, frequency per segment, flywheel speed per log) "
        "of a set of experiments of fixed total duration so that the Fisher information of the free parameters "
        "is largest (D-, A- or E-optimal in relative units), within the request's physical limits.",
    )
    s.add_argument("request", help="design request (JSON); see docs/experiment_design.md")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--iterations", type=int, help="override the request's iterations")
    s.set_defaults(func=cmd_design_experiment)
    return s


def parse_request(path: str):
    """The request, validated, defaults filled in (``sgcmg_design.load_design_request``); a problem is a
    ``UsageError`` naming the file, the key and the fix."""
    import sgcmg_design as sd

    try:
        return sd.load_design_request(path)
    except sd.DesignError as exc:
        raise UsageError(str(exc)) from None


def schedule_figure(schedule, values, rates):
    """The figure of schedule.png: over the logs' time laid end to end (s), each log its colour: the drive phase
    (rad) and voltage (V) per segment, and the predicted gimbal rate (rad/s) against the rig's
    limit (dashed); thin lines part the logs.  ``rates``: per log, the predicted gimbal rate
    (rad/s) at the schedule's sample period."""
    import numpy as np

    from ._common import axis_label, figure

    k_n = schedule.n_experiments
    fig, axes = figure(3, 1, height=7.4, sharex=True)
    t_off = 0.0
    for k, d in enumerate(schedule.descriptions(values)):
        t = np.array([s[0] for s in d["drive"]["phase_rad"]["steps"]] + [d["duration_s"]]) + t_off
        for ax, key in zip(axes[:2], ("phase_rad", "voltage_V")):
            v = [s[1] for s in d["drive"][key]["steps"]]
            ax.step(t, v + [v[-1]], where="post", color=f"C{k % 10}")
        tr = np.arange(rates[k].size) * schedule.sample_period_s + t_off
        axes[2].plot(tr, rates[k], color=f"C{k % 10}", label=f"log {k + 1}: {d['flywheel_speed_rpm']:.0f} rpm")
        t_off += d["duration_s"]
        for ax in axes:
            ax.axvline(t_off, color="0.75", lw=0.6)
    lim = schedule.limits.gimbal_rate_rad_s
    axes[2].axhline(lim, color="r", ls="--", lw=0.9, label="rate limit")
    axes[2].axhline(-lim, color="r", ls="--", lw=0.9)
    axes[0].set_ylabel(axis_label("drive phase", "rad"))
    axes[1].set_ylabel(axis_label("drive voltage", "V"))
    axes[2].set_ylabel(axis_label("gimbal rate", "rad/s"))
    axes[2].set_xlabel(axis_label("time, the logs one after another", "s"))
    # above the panel: the rates run up to the limits, where a legend inside would hide them
    axes[2].legend(ncol=min(k_n + 1, 4), loc="lower right", bbox_to_anchor=(1.0, 1.0), frameon=False, borderaxespad=0.2)
    axes[0].set_title("designed schedule: drive segments per log, predicted rate (dashed: the rig's limit)")
    return fig


def information_figure(names, base_se, des_se, history, criterion):
    """The figure of information.png: the Cramer-Rao bounds (1 sigma, % of the planned value, log axis) of the
    baseline and the designed set beside each other, with 5 % marked; and the criterion (a
    logarithm: a pure number) less the rate penalty against the iteration.  ``base_se``, ``des_se``:
    the relative bounds (fractions) per parameter of ``names``; ``base_se`` None: no baseline."""
    import numpy as np
    from matplotlib.ticker import MaxNLocator

    from ._common import axis_label, figure, plain_log_ticks

    fig, (a1, a2) = figure(1, 2, height=4.4, gridspec_kw=dict(width_ratios=[1.3, 1]))
    x = np.arange(len(names))
    if base_se is not None:
        a1.bar(x - 0.2, 100 * np.asarray(base_se), 0.4, label="baseline set")
    a1.bar(x + 0.2, 100 * np.asarray(des_se), 0.4, label="designed set")
    a1.axhline(5.0, color="k", ls="--", lw=0.8, label="5 %")
    a1.set_yscale("log")
    plain_log_ticks(a1.yaxis)  # per cents: 0.5, 1, 2, 5, 10, not 10^0
    a1.set_xticks(x, [n.split(".")[-1] for n in names], rotation=30, ha="right")
    a1.grid(False, axis="x")
    a1.set_ylabel(axis_label("Cramer-Rao bound, 1 sigma", "% of the value"))
    a1.set_title("predicted standard errors")
    a1.legend(loc="best")
    a2.plot(history, marker="o", ms=4)
    a2.xaxis.set_major_locator(MaxNLocator(integer=True))
    a2.set_xlabel("iteration")
    what = {"D": "log det F", "A": "-log trace F^-1", "E": "log lambda_min F"}[criterion]
    a2.set_ylabel(f"criterion {what}, less the penalty")
    a2.set_title(f"{criterion}-optimal design: the optimiser")
    return fig


def _bounds_doc(info) -> dict:
    import numpy as np

    c = np.abs(info.correlation - np.diag(np.diag(info.correlation)))
    return dict(
        parameters=info.table(),
        correlation=dict(names=info.names, matrix=info.correlation.tolist()),
        max_abs_correlation=float(c.max()),
        log_det_fisher=float(np.linalg.slogdet(info.fisher)[1]),
        logs=info.labels,
    )


def cmd_design_experiment(a: argparse.Namespace) -> int:
    import identification as idf
    import sgcmg_design as sd
    import sgcmg_jax as sj

    req = parse_request(a.request)
    if a.iterations is not None:
        if a.iterations < 0:
            raise UsageError("--iterations must be >= 0")
        req = dataclasses.replace(req, iterations=a.iterations)
    params = sj.paper_params() if req.params is None else sj.load_params(req.params)
    limits = req.limits
    fn, zeta = float(params.usm.f_n), float(params.usm.zeta)
    f_lo, f_hi = limits.frequency_Hz
    if f_lo <= fn * (1 + zeta) and f_hi >= fn * (1 - zeta):
        raise UsageError(
            f"{a.request}: limits.frequency_Hz [{f_lo:g}, {f_hi:g}] reaches the stator resonance band "
            f"{fn * (1 - zeta):.6g}-{fn * (1 + zeta):.6g} Hz, where the speed model (Eq. 29) breaks down. Fix: "
            f"keep the range above {fn * (1 + zeta):.6g} Hz"
        )
    try:
        schedule = sd.Schedule(
            req.experiments,
            req.segments,
            req.duration_s,
            limits,
            sample_period_s=req.sample_period_s,
            measurement=dict(req.measurement),
        )
        # every designed log must be a valid description (the measurement block above all)
        schedule.descriptions(schedule.start_values())
    except (ValueError, idf.ExperimentError) as exc:
        raise UsageError(f"{a.request}: {exc}") from None
    os.makedirs(os.path.join(a.out, "experiments"), exist_ok=True)
    t0 = time.perf_counter()
    opts = idf.FitOptions(rtol=req.rtol, atol=req.rtol)
    blocks, im = schedule.blocks(None if req.free is None else list(req.free), params, options=opts)
    names = im.names

    def progress(it, obj, _vals):
        print(f"iteration {it}: criterion {obj:.4f} ({time.perf_counter() - t0:.0f} s)", flush=True)

    res = sd.optimise_design(
        blocks,
        schedule.space,
        criterion=req.criterion,
        iterations=req.iterations,
        learning_rate=req.learning_rate,
        callback=progress,
    )
    t_opt = time.perf_counter() - t0
    descs = schedule.descriptions(res.values)
    files = []
    for k, d in enumerate(descs):
        f = os.path.join(a.out, "experiments", f"designed_{k + 1}.json")
        sj.atomic_write_json(f, d)
        files.append(f)
        print(f"wrote {f}")
    t1 = time.perf_counter()
    designed = idf.information_matrix(descs, names, params)
    rates = schedule.predicted_rates(res.values, params)
    max_rate = [float(abs(r).max()) for r in rates]
    doc: dict[str, Any] = dict(
        format="sgcmg-experiment-design/1",
        request=os.path.abspath(a.request),
        criterion=req.criterion,
        free=names,
        designed=_bounds_doc(designed),
        baseline=None,
        baseline_files=list(req.baseline),
        baseline_skipped=[],
        total_duration_s=dict(designed=req.total_duration_s, baseline=None),
        experiments=[os.path.relpath(f, a.out) for f in files],
        design_variables=res.values,
        max_gimbal_rate_rad_s=max_rate,
        rate_limit_rad_s=limits.gimbal_rate_rad_s,
        rate_penalty=res.penalty,
        history=res.history,
        start_criterion=res.start_criterion,
        optimiser=dict(method="optax.adam", iterations=res.iterations, learning_rate=req.learning_rate, rtol=req.rtol),
        wall_time_s=dict(optimise=t_opt, bounds=None),
    )
    out_json = os.path.join(a.out, "design.json")
    # written before the baseline's bounds too, so that a failure there keeps the design
    sj.atomic_write_json(out_json, doc)
    baseline = None
    if req.baseline:
        base_descs = []
        for f in req.baseline:
            d = idf.load_experiment(f)
            if d["measurement"]["mount_resonance_Hz"] is not None and d["measurement"]["mount_gain"] > 0:
                doc["baseline_skipped"].append(f)  # the information through a mount is not modelled
                continue
            base_descs.append(d)
        baseline = idf.information_matrix(base_descs, names, params)
        doc["baseline"] = _bounds_doc(baseline)
        doc["total_duration_s"]["baseline"] = float(sum(d["duration_s"] for d in base_descs))
    doc["wall_time_s"]["bounds"] = time.perf_counter() - t1
    sj.atomic_write_json(out_json, doc)
    print(f"wrote {out_json}")
    savefig(schedule_figure(schedule, res.values, rates), os.path.join(a.out, "schedule.png"))
    base_se = None if baseline is None else baseline.crlb_relative
    info_fig = information_figure(names, base_se, designed.crlb_relative, res.history, req.criterion)
    savefig(info_fig, os.path.join(a.out, "information.png"))
    print(f"{'parameter':<18}{'value':>12}{'CRLB designed':>16}{'CRLB baseline':>16}")
    for i, n in enumerate(names):
        b = "" if baseline is None else f"{100 * baseline.crlb_relative[i]:>15.3g}%"
        print(f"{n:<18}{designed.values[i]:>12.5g}{100 * designed.crlb_relative[i]:>15.3g}%{b}")
    print(
        f"max |correlation|: designed {doc['designed']['max_abs_correlation']:.3f}"
        + ("" if baseline is None else f", baseline {doc['baseline']['max_abs_correlation']:.3f}")
    )
    over = [k + 1 for k, r in enumerate(max_rate) if r > limits.gimbal_rate_rad_s * 1.001]
    if over:
        print(
            f"warning: logs {over} exceed the gimbal rate limit {limits.gimbal_rate_rad_s} rad/s "
            "(the penalty did not hold them): lower limits.voltage_V or raise iterations"
        )
    return 0
