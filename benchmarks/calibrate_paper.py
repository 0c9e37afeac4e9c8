"""Calibrate the paper's unstated parameters to its figures, once per structural choice.

    nice -n 10 python benchmarks/calibrate_paper.py [--structures reaction,paper+mount,...] [--max-steps N]
    nice -n 10 python benchmarks/calibrate_paper.py --continue --structures reaction --max-steps 40 \
        --out benchmarks/results/calibration_converged.json   # on from the record's calibrated values

Writes ``benchmarks/results/calibration.json`` atomically after every LM step (the choice in
progress under "partial") and after every finished choice; a rerun skips the finished choices
and restarts an unfinished one from its last recorded point (a restart of LM: the damping starts
afresh, so the path is not bit-identical to an uninterrupted run).  Settings: those of
``sgcmg_design.CalibrationSettings()`` (recorded in the file).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import os
import pathlib
import platform
import subprocess
import time

import sgcmg_design as sd
import sgcmg_jax as sj

OUT = pathlib.Path(__file__).parent / "results" / "calibration.json"
ORDER = ("reaction", "paper", "reaction+mount", "euler", "paper+mount", "euler+mount")


def informed_start() -> sd.CalibrationPoint:
    """The defaults with ki from Fig. 22's mean settling time (17.5 s) in closed form.

    With the contact stuck, omega = w_max sin(alpha) ~ w_max (kp e + ki int e) (w_max: the stator
    speed at alpha = pi/2, 0.738 rad/s): a first-order loop with pole w_max ki / (1 + w_max kp), 2 %
    settling ln(50) / pole.  From the defaults' ki = 200 (settling 0.08 s) the first attempt's
    first Gauss-Newton step jumped to ki ~ 1e-3 (settling ~1e4 s), where the settling surrogate
    saturates on a 30 s run and LM stayed (record benchmarks/results/calibration_from_defaults.json)."""
    p = sj.paper_params()
    w_max = float(sj.stator_wave_speed(p.usm, 45e3, 400.0, math.pi / 2))
    kp = 5.0
    ki = (1.0 + w_max * kp) * math.log(50.0) / (17.5 * w_max)
    return sd.CalibrationPoint(p, kp=kp, ki=ki)


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except Exception:  # pragma: no cover - not a git checkout
        return "unknown"


def _save(doc: dict, out: pathlib.Path = OUT) -> None:
    sj.atomic_write_text(out, json.dumps(doc, indent=1, sort_keys=False) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--structures", default=",".join(ORDER))
    ap.add_argument("--max-steps", type=int, default=10)
    ap.add_argument("--markdown", action="store_true", help="only write benchmarks/results/calibration.md")
    ap.add_argument("--ship", action="store_true", help="only write the package's calibrated sets from the record")
    ap.add_argument("--out", type=pathlib.Path, default=OUT, help=f"the record to write (default {OUT.name})")
    ap.add_argument(
        "--continue",
        dest="cont",
        action="store_true",
        help=f"start each choice from its calibrated values in {OUT.name} (LM restarted there: on to convergence)",
    )
    a = ap.parse_args()
    if a.ship:
        ship()
        return
    if a.markdown:
        markdown()
        return
    # shortest faithful runs: 0.3 s steady runs (stable window 0.15 s = 10 revolutions at 4000 rpm),
    # 0.7 s from rest (the 0.41 s transient ends before the last 20 %)
    settings = sd.CalibrationSettings(duration=0.3, rest_duration=0.7)
    out = a.out
    doc = json.loads(out.read_text()) if out.exists() else {}
    doc.setdefault("results", {})
    record = json.loads(OUT.read_text())["results"] if a.cont else {}
    doc["settings"] = dataclasses.asdict(settings)
    doc["machine"] = dict(node=platform.node(), cpus=os.cpu_count(), python=platform.python_version())
    doc["targets"] = [
        dict(
            key=t.key,
            figure=t.figure,
            source=t.source,
            value=t.value,
            tolerance=t.tolerance,
            unit=t.unit,
            setup=t.setup,
            reading=t.reading,
        )
        for t in sd.PAPER_TARGETS
    ]
    for label in a.structures.split(","):
        if label in doc["results"]:
            print(label, "done, skipped")
            continue
        structure = sd.Structure.from_label(label)
        partial = doc.get("partial", {}).get(label)
        if partial is None and a.cont:
            partial = dict(step=0, values=record[label]["values"], cost=record[label]["cost"], from_record=OUT.name)
        start = sd.apply_values(partial["values"]) if partial else informed_start()
        t0 = time.perf_counter()
        load0 = os.getloadavg()

        def progress(step, values, cost, label=label):
            doc.setdefault("partial", {})[label] = dict(
                step=step, values=values, cost=cost, elapsed_s=time.perf_counter() - t0
            )
            _save(doc, out)
            print(f"{label} step {step}: cost {cost:.4g}  {values}", flush=True)

        res = sd.calibrate(structure, start=start, settings=settings, max_steps=a.max_steps, progress=progress)
        rec = res.to_dict()
        rec.update(
            commit=_commit(),
            date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            load_before=load0,
            load_after=os.getloadavg(),
            resumed_from=partial,
        )
        doc["results"][label] = rec
        doc.get("partial", {}).pop(label, None)
        _save(doc, out)
        print(f"{label}: cost {res.cost_start:.4g} -> {res.cost:.4g} in {res.steps} steps, {res.seconds:.0f} s")


def _cell(value: float, residual: float) -> str:
    # a failed or unsettled figure (inf) carries the optimiser's penalty residual: show it as such
    return "not settled" if not math.isfinite(value) else f"{value:.3g} ({residual:+.1f})"


def markdown() -> None:
    """benchmarks/results/calibration.md: per choice the calibrated values and, per target, the
    paper's value, the model at the defaults and calibrated, and the residuals in tolerances."""
    doc = json.loads(OUT.read_text())
    res = doc["results"]
    labels = [k for k in ORDER if k in res]
    lines = ["| unknown | default | " + " | ".join(labels) + " |", "|---|---|" + "---|" * len(labels)]
    names = sorted({n for k in labels for n in res[k]["values"]})
    for n in names:
        start = next(res[k]["start"][n] for k in labels if n in res[k]["start"])
        cells = [f"{res[k]['values'][n]:.4g}" if n in res[k]["values"] else "-" for k in labels]
        lines.append(f"| {n} | {start:.4g} | " + " | ".join(cells) + " |")
    lines.append(
        "| cost (1/2 sum r^2) | "
        + " / ".join(f"{res[k]['cost_start']:.4g}" for k in labels)
        + " | "
        + " | ".join(f"{res[k]['cost']:.4g}" for k in labels)
        + " |"
    )
    lines.append(
        "| LM steps, wall s | - | " + " | ".join(f"{res[k]['steps']}, {res[k]['seconds']:.0f}" for k in labels) + " |"
    )
    lines += ["", "Model value (residual in tolerances) per target: defaults -> calibrated.", ""]
    lines.append("| target | paper +- tol | " + " | ".join(labels) + " |")
    lines.append("|---|---|" + "---|" * len(labels))
    for t in doc["targets"]:
        cells = []
        for k in labels:
            row = res[k]["table"][t["key"]]
            cells.append(
                f"{_cell(row['model_start'], row['residual_start'])} -> {_cell(row['model'], row['residual'])}"
            )
        lines.append(
            f"| {t['key']} ({t['source'][:3]}.) | {t['value']:g} +- {t['tolerance']:.2g} {t['unit']} | "
            + " | ".join(cells)
            + " |"
        )
    text = "\n".join(lines) + "\n"
    sj.atomic_write_text(OUT.with_suffix(".md"), text)
    print(text)


def ship() -> None:
    """Write sgcmg_jax/calibrated/paper_figures.json: every finished choice whose calibrated cost
    is below the cost of the paper's defaults (the sets ``sgcmg_jax.calibrated_params`` offers)."""
    doc = json.loads(OUT.read_text())
    sets = {}
    for label, rec in doc["results"].items():
        if rec["resumed_from"] is not None or not rec["cost"] < rec["cost_start"]:
            continue
        v = rec["values"]
        sets[label] = dict(
            torque=label.split("+")[0],
            params={k: v[k] for k in v if not k.startswith(("loop.", "mount."))},
            loop={k.split(".")[1]: v[k] for k in v if k.startswith("loop.")},
            mount={k.split(".")[1]: v[k] for k in v if k.startswith("mount.")} or None,
            cost_start=rec["cost_start"],
            cost=rec["cost"],
        )
    out = pathlib.Path(sj.__file__).parent / "calibrated" / "paper_figures.json"
    source = (
        "benchmarks/calibrate_paper.py (record benchmarks/results/calibration.json, commit "
        + ", ".join(sorted({doc["results"][k]["commit"][:10] for k in sets}))
        + "): sgcmg_design.calibrate to sgcmg_design.PAPER_TARGETS; cost = 1/2 sum r^2 of the log residuals "
        "ln(model / paper) / ln(1 + tol / paper) (calibrate's form='log'), cost_start at the start "
        "(the defaults with ki from Fig. 22 in closed form, benchmarks/calibrate_paper.py:informed_start)"
    )
    sj.atomic_write_text(out, json.dumps(dict(source=source, sets=sets), indent=1) + "\n")
    print("wrote", out, sorted(sets))


if __name__ == "__main__":
    main()
