"""The design request (JSON) of ``sgcmg design-experiment`` and its validation (docs/experiment_design.md).

The request fixes the free parameters, the values they are planned at, the number of logs, their
total duration, the schedule's ``kind`` and its shape, the physical limits and the criterion.  Two
kinds: "segments" (``Schedule``: equal drive segments per log, a step at each boundary, Adam) and
"switching" (``SwitchingSchedule``: one speed, frequency and voltage per log, the phase switching
smoothly between levels at switch times that are design variables, L-BFGS-B).  A key of the other
kind is an error, not ignored.  Its keys are a
table of ``identification.SchemaKey`` checked by the one schema walker
(``identification.check_keys``); every problem is a :class:`DesignError` in the request's voice:
``FILE: key: problem. Fix: ...``.  ``load_design_request`` returns a typed, frozen
:class:`DesignRequest`; ``data/design_request.json`` (segments) and
``data/design_request_switching.json`` (switching) are examples.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from typing import Any

import identification as idf

from ._experiment_design import ScheduleLimits
from ._objective import DesignError

__all__ = [
    "DesignRequest",
    "REQUEST_KEYS",
    "LIMIT_KEYS",
    "KINDS",
    "KIND_KEYS",
    "START_KEYS",
    "load_design_request",
    "parse_design_request",
]

REQUEST_KEYS = {
    "free": "free parameters (default: the gimbal model's six)",
    "params": "parameter file (JSON, SI) the design is planned at, relative to the request; null: the paper's",
    "total_duration_s": "total log time (s), split equally over the experiments",
    "experiments": "number of logs",
    "kind": '"segments" (default: drive segments per log, Adam) or "switching" (smooth switches at designed times)',
    "segments": "drive segments per log (equal lengths; a step at each boundary); kind segments",
    "sample_period_s": "sample period (s), default 0.001",
    "criterion": '"D" (default), "A" or "E"',
    "iterations": "optimiser iterations (default 20)",
    "learning_rate": "Adam step in the unconstrained variables (default 0.1); kind segments",
    "switches": "phase switches per log (default 2); kind switching",
    "switch_width_s": "time constant of a switch's tanh (s), default 0.002; kind switching",
    "switch_window": "a switch time's window half-width, a fraction of the spacing (default 0.4); kind switching",
    "gtol": "L-BFGS-B's tolerance on the projected gradient (default 1e-3); kind switching",
    "ftol": "L-BFGS-B's tolerance on the criterion's change per iteration (default 1e-3); kind switching",
    "first_step": "the largest first step of L-BFGS-B, as a fraction of each range (default 0.05); kind switching",
    "start": "start {flywheel_speed_rpm, frequency_Hz, voltage_V: one per log, phase_rad}; kind switching",
    "spin_angles_rad": "the flywheel's angles at a log's start (rad) the information is averaged over (default [0]: "
    "the angle the descriptions write); kind switching",
    "speed_resolution_rpm": "the logged flywheel speed's resolution (rpm) for the designed set's SDs beside its bounds "
    "(default 0.1, the synthesizer's; 0: none)",
    "rtol": "solver tolerance while optimising (default 1e-8; the reported bounds always use the default)",
    "limits": "physical limits: flywheel_speed_rpm, voltage_V, frequency_Hz, phase_rad ([lo, hi]), gimbal_rate_rad_s",
    "measurement": "measurement block of every designed log (docs/experiments.md)",
    "baseline": "experiment descriptions to compare against: a folder or a list of files, relative to the request",
    "notes": "free text",
}
"""Every key a design request may give, with what it means (the CLI's reference)."""
LIMIT_KEYS = ("flywheel_speed_rpm", "voltage_V", "frequency_Hz", "phase_rad", "gimbal_rate_rad_s")
"""The keys of a request's ``limits`` block."""
KINDS = ("segments", "switching")
"""The schedule kinds of a request: ``Schedule`` and ``SwitchingSchedule``."""
KIND_KEYS = {
    "segments": ("segments", "learning_rate"),
    "switching": (
        "switches",
        "switch_width_s",
        "switch_window",
        "gtol",
        "ftol",
        "first_step",
        "start",
        "spin_angles_rad",
    ),
}
"""The keys that belong to one kind only."""
START_KEYS = ("flywheel_speed_rpm", "frequency_Hz", "voltage_V", "phase_rad")
"""The keys of a switching request's ``start`` block."""


@dataclasses.dataclass(frozen=True)
class DesignRequest:
    """A validated design request, defaults filled in (docs/experiment_design.md).

    Attributes:
        total_duration_s: the total log time (s), split equally over the experiments.
        experiments: the number of logs.
        segments: drive segments per log.
        sample_period_s: the sample period (s).
        iterations: the optimiser's iterations.
        learning_rate: Adam's step in the unconstrained variables.
        rtol: the solver tolerance while optimising.
        criterion: "D", "A" or "E".
        free: the free parameters, or None (the gimbal model's default).
        params: the parameter file (absolute path), or None (the paper's).
        limits: the physical limits.
        measurement: the measurement block of every designed log.
        baseline: the baseline's experiment files (absolute paths).
        duration_s: each log's duration (s): ``total_duration_s / experiments``.
        kind: "segments" or "switching".
        switches: phase switches per log (kind switching).
        switch_width_s: a switch's tanh time constant (s) (kind switching).
        switch_window: a switch time's window half-width, a fraction of the spacing (kind switching).
        gtol: L-BFGS-B's projected-gradient tolerance (kind switching).
        ftol: L-BFGS-B's tolerance on the criterion's change (kind switching).
        first_step: L-BFGS-B's largest first step, a fraction of each range (kind switching).
        start: the start design {flywheel_speed_rpm, frequency_Hz, voltage_V: tuples of one value
            per log, phase_rad: a float}, or None: speeds spread over their range, the lowest
            frequency, the highest voltage, 0.95 of the phase limit (kind switching).
        spin_angles_rad: the flywheel's angles at a log's start (rad) that each log's information is
            averaged over (``SwitchingSchedule.blocks``; kind switching).
        speed_resolution_rpm: the logged speed's resolution (rpm) of
            ``sgcmg_design.speed_noise_covariance``, reported beside the designed set's bounds
            (0: not computed).
    """

    total_duration_s: float
    experiments: int
    segments: int
    sample_period_s: float
    iterations: int
    learning_rate: float
    rtol: float
    criterion: str
    free: tuple[str, ...] | None
    params: str | None
    limits: ScheduleLimits
    measurement: Mapping[str, Any]
    baseline: tuple[str, ...]
    duration_s: float
    kind: str = "segments"
    switches: int = 2
    switch_width_s: float = 0.002
    switch_window: float = 0.4
    gtol: float = 1e-3
    ftol: float = 1e-3
    first_step: float = 0.05
    start: Mapping[str, Any] | None = None
    speed_resolution_rpm: float = 0.1
    spin_angles_rad: tuple[float, ...] = (0.0,)


class _RequestStyle(idf.SchemaStyle):
    """The request's voice: ``FILE: key: problem. Fix: ...``; unknown keys in sorted order."""

    extensions = None
    null = "error"

    def __init__(self, path):
        self.path = path

    def error(self, key, problem, fix):
        return DesignError(f"{self.path}: {key}: {problem}. Fix: {fix}")

    def unknown(self, where, names, allowed, key):
        if where == "limits":
            return self.error(f"limits.{sorted(names)[0]}", "unknown limit", "use " + ", ".join(LIMIT_KEYS))
        return self.error(sorted(names)[0], "unknown key", "use one of " + ", ".join(REQUEST_KEYS))

    def missing(self, dotted, key):
        return self.error(dotted, "missing", key.missing or key.fix)

    def wrong(self, dotted, key, value, why):
        return self.error(dotted, (key.problem or "is wrong").format(value=value), key.fix)


def _number_key(lo: float, hi: float, *, integer: bool = False, default: Any = None, **kw) -> idf.SchemaKey:
    """A number in [lo, hi]; with ``integer`` a whole number (3.0 counts), returned as int."""

    def parse(v, key: str, ctx):
        if idf.number_problem(v) is not None:
            raise ctx.style.error(key, f"{v!r} is not a number", f"give {REQUEST_KEYS[key]}")
        if integer and int(v) != v:
            raise ctx.style.error(key, f"{v!r} is not a whole number", "give a whole number")
        if idf.number_problem(v, least=lo, most=hi) is not None:
            raise ctx.style.error(key, f"{v} is outside [{lo:g}, {hi:g}]", "give a value within that range")
        return int(v) if integer else float(v)

    return idf.SchemaKey("any", default=default, parse=parse, **kw)


def _pair(default: tuple[float, float], lo_ok: float, hi_ok: float) -> idf.SchemaKey:
    """A [lo, hi] range within [lo_ok, hi_ok]."""

    def parse(v, key: str, ctx):
        err = ctx.style.error
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)):
            raise err(key, f"{v!r} is not a [lo, hi] pair of numbers", "give two numbers, lo <= hi")
        lo, hi = float(v[0]), float(v[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise err(key, f"[{lo}, {hi}] is not finite with lo <= hi", "swap or correct them")
        if lo < lo_ok or hi > hi_ok:
            raise err(key, f"[{lo}, {hi}] leaves the range [{lo_ok:g}, {hi_ok:g}]", "stay within it")
        return (lo, hi)

    return idf.SchemaKey("any", default=list(default), parse=parse)


def _rate(v, key: str, ctx) -> float:
    if idf.number_problem(v, least=0.0, least_open=True) is not None or not v < 100:
        raise ctx.style.error(key, f"{v!r} is not a rate in (0, 100) rad/s", "give the rig's limit in rad/s")
    return float(v)


def _free(v, key: str, ctx) -> tuple[str, ...]:
    if not (isinstance(v, list) and v and all(isinstance(n, str) for n in v)):
        raise ctx.style.error(key, f"{v!r} is not a list of parameter names", 'e.g. ["sigma0", "F_S"]')
    return tuple(v)


def _params(v, key: str, ctx) -> str:
    if not isinstance(v, str):
        raise ctx.style.error(key, f"{v!r} is not a file name", "give a parameter file or null")
    return os.path.join(ctx.source, v)


def _baseline(v, key: str, ctx) -> tuple[str, ...]:
    files = [v] if isinstance(v, str) else v
    if not (isinstance(files, list) and all(isinstance(f, str) for f in files)):
        raise ctx.style.error(key, f"{v!r} is not a folder or a list of files", "give one of those")
    out = []
    for f in files:
        full = os.path.join(ctx.source, f)
        if os.path.isdir(full):
            out += sorted(os.path.join(full, n) for n in os.listdir(full) if n.endswith(".json"))
        elif os.path.isfile(full):
            out.append(full)
        else:
            raise ctx.style.error(key, f"{full} does not exist", "give an existing folder or file")
    return tuple(out)


def _start(v, key: str, ctx) -> dict[str, Any]:
    err = ctx.style.error
    if not isinstance(v, dict):
        raise err(key, f"{v!r} is not an object", "give {" + ", ".join(START_KEYS) + "}")
    unknown = sorted(set(v) - set(START_KEYS))
    if unknown:
        raise err(f"start.{unknown[0]}", "unknown key", "use " + ", ".join(START_KEYS))
    missing = [k for k in START_KEYS if k not in v]
    if missing:
        raise err(f"start.{missing[0]}", "missing", "give " + ", ".join(START_KEYS))
    out: dict[str, Any] = {}
    for k in START_KEYS[:3]:
        x = v[k]
        if not (isinstance(x, list) and x and all(idf.number_problem(e) is None for e in x)):
            raise err(f"start.{k}", f"{x!r} is not a list of numbers", "give one value per log")
        out[k] = tuple(float(e) for e in x)
    if idf.number_problem(v["phase_rad"]) is not None:
        raise err("start.phase_rad", f"{v['phase_rad']!r} is not a number", "give the phase level (rad)")
    out["phase_rad"] = float(v["phase_rad"])
    return out


def _angles(v, key: str, ctx) -> tuple[float, ...]:
    if not (isinstance(v, list) and 1 <= len(v) <= 64 and all(idf.number_problem(a) is None for a in v)):
        raise ctx.style.error(
            key,
            f"{v!r} is not a list of 1 to 64 finite angles",
            "give the angles in rad, e.g. [0, 1.5708, 3.1416, 4.7124]",
        )
    return tuple(float(a) for a in v)


_HALF_PI = math.pi / 2
SCHEMA: dict[str, idf.SchemaKey] = {
    "total_duration_s": _number_key(
        1e-3, 600.0, required=True, missing="give the total log time in seconds (the bundled set: 7)"
    ),
    "kind": idf.SchemaKey(
        "choice",
        'use "segments" or "switching"',
        choices=KINDS,
        default="segments",
        problem="{value!r} is not a schedule kind",
    ),
    "experiments": _number_key(1, 50, integer=True, default=1),
    "segments": _number_key(1, 50, integer=True, default=2),
    "sample_period_s": _number_key(1e-5, 0.1, default=0.001),
    "iterations": _number_key(0, 10000, integer=True, default=20),
    "learning_rate": _number_key(1e-6, 10.0, default=0.1),
    "switches": _number_key(0, 200, integer=True, default=2),
    "switch_width_s": _number_key(1e-5, 1.0, default=0.002),
    "switch_window": _number_key(0.01, 0.49, default=0.4),
    "gtol": _number_key(0.0, 1e3, default=1e-3),
    "ftol": _number_key(0.0, 1e3, default=1e-3),
    "first_step": _number_key(1e-6, 1.0, default=0.05),
    "start": idf.SchemaKey("any", null="keep", default=None, parse=_start),
    "spin_angles_rad": idf.SchemaKey("any", default=[0.0], parse=_angles),
    "speed_resolution_rpm": _number_key(0.0, 100.0, default=0.1),
    "rtol": _number_key(1e-13, 1e-3, default=1e-8),
    "criterion": idf.SchemaKey(
        "choice", 'use "D", "A" or "E"', choices=("D", "A", "E"), default="D", problem="{value!r} is not a criterion"
    ),
    "free": idf.SchemaKey("any", null="keep", default=None, parse=_free),
    "params": idf.SchemaKey("any", null="keep", default=None, parse=_params),
    "limits": idf.SchemaKey(
        "object",
        "give {" + ", ".join(LIMIT_KEYS) + "}",
        problem="not an object",
        default={},
        keys={
            "flywheel_speed_rpm": _pair((3000, 6000), 0, 30000),
            "voltage_V": _pair((100, 400), 0, 2000),
            "frequency_Hz": _pair((45000, 45000), 1e3, 1e6),
            "phase_rad": _pair((-_HALF_PI, _HALF_PI), -_HALF_PI - 1e-12, _HALF_PI + 1e-12),
            "gimbal_rate_rad_s": idf.SchemaKey("any", default=1.0, parse=_rate),
        },
    ),
    "measurement": idf.SchemaKey(
        "object", "give a measurement block (docs/experiments.md)", problem="not an object", default={}
    ),
    "baseline": idf.SchemaKey("any", null="keep", default=None, parse=_baseline),
    "notes": idf.SchemaKey("any"),
}


def parse_design_request(doc: Any, path: str | os.PathLike) -> DesignRequest:
    """A :class:`DesignRequest` from a parsed request document; ``path``: the request file.

    File names in it (``params``, ``baseline``) are relative to the file's folder.

    Raises:
        DesignError: ``FILE: key: problem. Fix: ...`` for the first problem.
    """
    path = os.fspath(path)
    if not isinstance(doc, dict):
        raise DesignError(f"{path}: a design request is a JSON object (see docs/experiment_design.md)")
    style = _RequestStyle(path)
    kind = doc.get("kind", "segments")
    for other, keys in KIND_KEYS.items():
        given = [k for k in keys if k in doc]
        if other != kind and kind in KINDS and given:
            raise style.error(
                given[0],
                f'belongs to kind "{other}", and this request is kind "{kind}"',
                f'drop it, or set "kind": "{other}"',
            )
    r = idf.check_keys(doc, SCHEMA, style, source=os.path.dirname(os.path.abspath(path)))
    dur = r["total_duration_s"] / r["experiments"]
    n = dur / r["sample_period_s"]
    if abs(n - round(n)) > 1e-6:
        raise style.error(
            "total_duration_s",
            f"each log ({dur:g} s) is not a whole number of samples of {r['sample_period_s']:g} s ({n:g})",
            "choose total_duration_s, experiments and sample_period_s so that it is",
        )
    if r["start"] is not None:
        for k in START_KEYS[:3]:
            if len(r["start"][k]) != r["experiments"]:
                raise style.error(
                    f"start.{k}",
                    f"{len(r['start'][k])} values for {r['experiments']} experiments",
                    "give one value per log",
                )
    if kind == "segments" and round(n) % r["segments"]:
        raise style.error(
            "segments",
            f"each log ({dur:g} s = {n:g} samples) does not split into {r['segments']} segments of whole samples",
            "choose total_duration_s, experiments and segments so that it does",
        )
    return DesignRequest(
        total_duration_s=r["total_duration_s"],
        experiments=r["experiments"],
        segments=r["segments"],
        sample_period_s=r["sample_period_s"],
        iterations=r["iterations"],
        learning_rate=r["learning_rate"],
        rtol=r["rtol"],
        criterion=r["criterion"],
        free=r["free"],
        params=r["params"],
        limits=ScheduleLimits(**r["limits"]),
        measurement=r["measurement"],
        baseline=r["baseline"] or (),
        duration_s=dur,
        kind=r["kind"],
        switches=r["switches"],
        switch_width_s=r["switch_width_s"],
        switch_window=r["switch_window"],
        gtol=r["gtol"],
        ftol=r["ftol"],
        first_step=r["first_step"],
        start=r["start"],
        speed_resolution_rpm=r["speed_resolution_rpm"],
        spin_angles_rad=tuple(r["spin_angles_rad"]),
    )


def load_design_request(path: str | os.PathLike) -> DesignRequest:
    """Read and validate a design request file (docs/experiment_design.md).

    Args:
        path: the request's JSON file.

    Returns:
        The :class:`DesignRequest`, defaults filled in.

    Raises:
        DesignError: naming the file, the key and the fix (invalid JSON, a key given twice, or what
            :func:`parse_design_request` finds).
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            doc = idf.strict_loads(fh.read(), constants=True)
    except idf.DuplicateKey as exc:
        raise DesignError(f"{path}: {exc.args[0]}: is given twice. Fix: keep one of the two entries") from None
    except json.JSONDecodeError as exc:
        raise DesignError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}): {exc.msg}") from None
    return parse_design_request(doc, path)
