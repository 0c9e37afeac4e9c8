"""``sgcmg design-experiment``: the drive schedule that determines the friction parameters best.

    sgcmg design-experiment REQUEST.json --out DIR [--iterations N]

The request (JSON; ``data/design_request.json`` and ``data/design_request_switching.json`` are
examples, docs/experiment_design.md the reference) fixes the free parameters, the values they are
planned at, the number of logs, their total duration, the schedule's kind ("segments": drive
segments per log, Adam; "switching": smooth phase switches at designed times, L-BFGS-B), the
physical limits and the criterion.  Writes to DIR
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
    """The figure of schedule.png: over the logs' time laid end to end (s), each log its colour: the
    drive phase (rad) and voltage (V) as the descriptions give them (steps, or one value per log),
    and the predicted gimbal rate (rad/s) against the rig's limit (dashed); thin lines part the
    logs.  ``rates``: per log, the predicted gimbal rate (rad/s) at the schedule's sample period."""
    import numpy as np

    from ._common import axis_label, figure

    k_n = schedule.n_experiments
    fig, axes = figure(3, 1, height=7.4, sharex=True)
    t_off = 0.0
    for k, d in enumerate(schedule.descriptions(values)):
        for ax, key in zip(axes[:2], ("phase_rad", "voltage_V")):
            spec = d["drive"][key]
            if isinstance(spec, dict):
                tk = np.array([s[0] for s in spec["steps"]] + [d["duration_s"]]) + t_off
                v = [s[1] for s in spec["steps"]]
            else:  # one value for the whole log (a switching schedule's voltage)
                tk, v = np.array([0.0, d["duration_s"]]) + t_off, [float(spec)]
            ax.step(tk, v + [v[-1]], where="post", color=f"C{k % 10}")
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
    axes[0].set_title("designed schedule: the drive of each log, predicted rate (dashed: the rig's limit)")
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


def _check_frequency(request: str, limits, params) -> None:
    """The USM's speed model (Eq. 29) holds only away from the stator resonance f_n (1 +- zeta)."""
    fn, zeta = float(params.usm.f_n), float(params.usm.zeta)
    f_lo, f_hi = limits.frequency_Hz
    if f_lo <= fn * (1 + zeta) and f_hi >= fn * (1 - zeta):
        raise UsageError(
            f"{request}: limits.frequency_Hz [{f_lo:g}, {f_hi:g}] reaches the stator resonance band "
            f"{fn * (1 - zeta):.6g}-{fn * (1 + zeta):.6g} Hz, where the speed model (Eq. 29) breaks down. Fix: "
            f"keep the range above {fn * (1 + zeta):.6g} Hz"
        )


def switching_start(req) -> dict:
    """A switching request's start design (``SwitchingSchedule.start``'s arguments): the request's
    ``start`` block, or speeds spread evenly over their range, the lowest frequency, the highest
    voltage and 0.95 of the phase limit (the reversals that slip fastest)."""
    if req.start is not None:
        return dict(req.start)
    lim, n = req.limits, req.experiments
    lo, hi = lim.flywheel_speed_rpm
    speeds = [0.5 * (lo + hi)] if n == 1 else [lo + (hi - lo) * k / (n - 1) for k in range(n)]
    phase = 0.95 * min(abs(lim.phase_rad[0]), abs(lim.phase_rad[1]))
    return dict(
        flywheel_speed_rpm=speeds,
        frequency_Hz=[lim.frequency_Hz[0]] * n,
        voltage_V=[lim.voltage_V[1]] * n,
        phase_rad=phase,
    )


def _schedule(req) -> tuple[Any, dict | None]:
    """(the request's schedule, its start design: None for "segments", whose start is its own).
    Every designed log is checked to be a valid description (for "switching" also a staircase
    the log reads back as steps).

    Raises:
        ValueError, identification.ExperimentError: a schedule or description that is not valid."""
    import sgcmg_design as sd

    if req.kind == "segments":
        schedule = sd.Schedule(
            req.experiments,
            req.segments,
            req.duration_s,
            req.limits,
            sample_period_s=req.sample_period_s,
            measurement=dict(req.measurement),
        )
        schedule.descriptions(schedule.start_values())
        return schedule, None
    schedule = sd.SwitchingSchedule(
        req.experiments,
        req.switches,
        req.duration_s,
        req.limits,
        width_s=req.switch_width_s,
        window=req.switch_window,
        sample_period_s=req.sample_period_s,
        measurement=dict(req.measurement),
    )
    st = switching_start(req)
    start = schedule.start(st["flywheel_speed_rpm"], st["frequency_Hz"], st["voltage_V"], st["phase_rad"])
    schedule.descriptions(start)
    return schedule, start


def _optimise(req, schedule, start, params, t0) -> tuple[dict, dict]:
    """Run the request's optimiser: (the design's values, the record for design.json)."""
    import identification as idf
    import sgcmg_design as sd

    opts = idf.FitOptions(rtol=req.rtol, atol=req.rtol)
    free = None if req.free is None else list(req.free)
    if req.kind == "switching":
        blocks, im = schedule.blocks(free, params, options=opts, spin_angles_rad=req.spin_angles_rad)
    else:
        blocks, im = schedule.blocks(free, params, options=opts)

    def progress(it, obj, _vals):
        print(f"iteration {it}: criterion {obj:.4f} ({time.perf_counter() - t0:.0f} s)", flush=True)

    if req.kind == "segments":
        res = sd.optimise_design(
            blocks,
            schedule.space,
            criterion=req.criterion,
            iterations=req.iterations,
            learning_rate=req.learning_rate,
            callback=progress,
        )
        return res.values, dict(
            names=im.names,
            rate_penalty=res.penalty,
            history=res.history,
            start_criterion=res.start_criterion,
            optimiser=dict(
                method="optax.adam", iterations=res.iterations, learning_rate=req.learning_rate, rtol=req.rtol
            ),
        )
    lb = sd.optimise_lbfgs(
        blocks,
        schedule.bounds,
        start,
        criterion=req.criterion,
        max_iterations=req.iterations,
        gtol=req.gtol,
        ftol=req.ftol,
        first_step=req.first_step,
        callback=progress,
    )
    return lb.values, dict(
        names=im.names,
        rate_penalty=lb.penalty,
        history=lb.history,
        start_criterion=lb.start_objective,
        optimiser=dict(
            method="scipy L-BFGS-B",
            iterations=lb.iterations,
            evaluations=lb.evaluations,
            converged=lb.converged,
            message=lb.message,
            projected_gradient=lb.projected_gradient,
            gtol=req.gtol,
            ftol=req.ftol,
            first_step=req.first_step,
            rtol=req.rtol,
        ),
        switching=dict(
            switches=req.switches,
            switch_width_s=req.switch_width_s,
            switch_window=req.switch_window,
            spin_angles_rad=list(req.spin_angles_rad),
        ),
    )


def _baseline(req, names, params, doc) -> Any:
    """The baseline set's bounds (mount logs skipped: their information is not modelled), into ``doc``."""
    import identification as idf

    base_descs = []
    for f in req.baseline:
        d = idf.load_experiment(f)
        if d["measurement"]["mount_resonance_Hz"] is not None and d["measurement"]["mount_gain"] > 0:
            doc["baseline_skipped"].append(f)
            continue
        base_descs.append(d)
    baseline = idf.information_matrix(base_descs, names, params)
    doc["baseline"] = _bounds_doc(baseline)
    doc["total_duration_s"]["baseline"] = float(sum(d["duration_s"] for d in base_descs))
    return baseline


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
    _check_frequency(a.request, limits, params)
    t0 = time.perf_counter()
    try:
        schedule, start = _schedule(req)
    except (ValueError, idf.ExperimentError) as exc:
        raise UsageError(f"{a.request}: {exc}") from None
    os.makedirs(os.path.join(a.out, "experiments"), exist_ok=True)
    values, record = _optimise(req, schedule, start, params, t0)
    names = record.pop("names")
    t_opt = time.perf_counter() - t0
    descs = schedule.descriptions(values)
    files = []
    for k, d in enumerate(descs):
        f = os.path.join(a.out, "experiments", f"designed_{k + 1}.json")
        sj.atomic_write_json(f, d)
        files.append(f)
        print(f"wrote {f}")
    t1 = time.perf_counter()
    designed = idf.information_matrix(descs, names, params)
    rates = sd.predicted_rates(descs, params)
    max_rate = [float(abs(r).max()) for r in rates]
    doc: dict[str, Any] = dict(
        format="sgcmg-experiment-design/1",
        request=os.path.abspath(a.request),
        kind=req.kind,
        criterion=req.criterion,
        free=names,
        designed=_bounds_doc(designed),
        baseline=None,
        baseline_files=list(req.baseline),
        baseline_skipped=[],
        total_duration_s=dict(designed=req.total_duration_s, baseline=None),
        experiments=[os.path.relpath(f, a.out) for f in files],
        design_variables=values,
        max_gimbal_rate_rad_s=max_rate,
        rate_limit_rad_s=limits.gimbal_rate_rad_s,
        **record,
        wall_time_s=dict(optimise=t_opt, bounds=None),
    )
    out_json = os.path.join(a.out, "design.json")
    # written before the baseline's bounds too, so that a failure there keeps the design
    sj.atomic_write_json(out_json, doc)
    baseline = _baseline(req, names, params, doc) if req.baseline else None
    if req.speed_resolution_rpm > 0:
        # the bounds leave out the logged speed's resolution error, which a fit sees (issue 31.3)
        cov = sd.speed_noise_covariance(descs, names, params, resolution_rpm=req.speed_resolution_rpm)
        doc["designed"]["with_speed_resolution"] = dict(
            resolution_rpm=cov.resolution_rpm,
            sd_relative=dict(zip(cov.names, cov.sd_relative.tolist())),
            sd_over_crlb=dict(zip(cov.names, cov.ratio.tolist())),
        )
    doc["wall_time_s"]["bounds"] = time.perf_counter() - t1
    sj.atomic_write_json(out_json, doc)
    print(f"wrote {out_json}")
    savefig(schedule_figure(schedule, values, rates), os.path.join(a.out, "schedule.png"))
    base_se = None if baseline is None else baseline.crlb_relative
    info_fig = information_figure(names, base_se, designed.crlb_relative, doc["history"], req.criterion)
    savefig(info_fig, os.path.join(a.out, "information.png"))
    _print_table(names, designed, baseline, doc)
    over = [k + 1 for k, r in enumerate(max_rate) if r > limits.gimbal_rate_rad_s * 1.001]
    if over:
        print(
            f"warning: logs {over} exceed the gimbal rate limit {limits.gimbal_rate_rad_s} rad/s "
            "(the penalty did not hold them): lower limits.voltage_V or raise iterations"
        )
    return 0


def _print_table(names, designed, baseline, doc) -> None:
    """The bounds per parameter; with a speed resolution also the designed set's SD with it."""
    speed = doc["designed"].get("with_speed_resolution")
    head = f"{'parameter':<18}{'value':>12}{'CRLB designed':>16}"
    print(head + (f"{'SD with speed':>16}" if speed else "") + f"{'CRLB baseline':>16}")
    for i, n in enumerate(names):
        w = f"{100 * speed['sd_relative'][n]:>15.3g}%" if speed else ""
        b = "" if baseline is None else f"{100 * baseline.crlb_relative[i]:>15.3g}%"
        print(f"{n:<18}{designed.values[i]:>12.5g}{100 * designed.crlb_relative[i]:>15.3g}%{w}{b}")
    print(
        f"max |correlation|: designed {doc['designed']['max_abs_correlation']:.3f}"
        + ("" if baseline is None else f", baseline {doc['baseline']['max_abs_correlation']:.3f}")
    )
