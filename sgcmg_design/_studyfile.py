"""The study file ("sgcmg-study/1", JSON) and its validation, with errors that say the fix.

Layout (every key but ``variables`` and ``operating_points`` optional; SI units, rates in deg/s)::

    {
      "format": "sgcmg-study/1",
      "description": "free text",
      "params": "params.json" | {"sigma0": 3e5, ...},       // base design; default paper_params()
      "drive": {"frequency_Hz": 45e3, "voltage_V": 400, "kp": 5, "ki": 200, "open_loop_phase_rad": 1.5708},
      "objective": {"metric": "smooth_amplitude" | "amplitude" | "std" | "harmonic", "harmonic": 1,
                    "amplitude_temperature_deg_s": 0.02,   // the smooth amplitude's T
                    "aggregate": "worst_case" | "weighted_sum", "temperature_deg_s": 0.1},
                    // defaults: sgcmg_design.Objective's (metric "smooth_amplitude")
      "operating_points": [{"rpm": 4000, "gimbal_rate_deg_s": 8, "weight": 1}, ...]
                          | {"rpm": [4000, 5000, 6000], "gimbal_rate_deg_s": 8},   // null: open loop
      "variables": {"D_m": [7e-3, 14e-3],
                    "Z": {"bounds": [6, 14], "integer": true},
                    "drive.voltage_V": {"bounds": [200, 600], "start": 400}},
      "simulation": {"duration": 0.25, "dt": 5e-4, "t_stable": 0.1, "rtol": 1e-8, "atol": 1e-8,
                     "max_steps": 200000, "stiffness": "coupled", "torque": "reaction",
                     "gradient": "forward" | "reverse"},
      "optimiser": {"max_iterations": 30, "rtol": 1e-5, "memory": 10, "max_step": 1.0}
    }

A relative ``params`` path is read relative to the study file.  ``load_study`` returns
``(Study, optimiser options)``; every problem is a ``DesignError`` naming the key.  The keys are
tables of ``identification.SchemaKey`` checked by the one schema walker
(``identification.check_keys``), worded in the study file's voice (``KEY = VALUE: problem``).
"""

from __future__ import annotations

import json
import os
import pathlib
from collections.abc import Mapping
from typing import Any

import identification as idf
import sgcmg_jax as sj

from ._objective import DesignError, Objective
from ._study import Drive, OperatingPoint, Simulation, Study, Variable

STUDY_FORMAT = "sgcmg-study/1"
"""The ``format`` key a study file carries (the layout in the module docstring)."""
_TOP = (
    "format",
    "description",
    "params",
    "drive",
    "objective",
    "operating_points",
    "variables",
    "simulation",
    "optimiser",
)
_OBJECTIVE = {
    "metric": "metric",
    "aggregate": "aggregate",
    "harmonic": "harmonic",
    "temperature_deg_s": "temperature",
    "amplitude_temperature_deg_s": "amplitude_temperature",
}
_DRIVE = ("frequency_Hz", "voltage_V", "kp", "ki", "open_loop_phase_rad")
_SIM = ("duration", "dt", "t_stable", "rtol", "atol", "max_steps", "stiffness", "torque", "gradient")
OPTIMISER_DEFAULTS: dict[str, Any] = {"max_iterations": 30, "rtol": 1e-5, "memory": 10, "max_step": 1.0}


class _StudyStyle(idf.SchemaStyle):
    """The study file's voice: ``KEY = VALUE: problem`` (``load_study`` prefixes the file)."""

    extensions = None
    null = "error"

    def error(self, key, problem, fix):
        return DesignError(f"{problem}. Fix: {fix}" if fix else problem)

    def unknown(self, where, names, allowed, key):
        return DesignError(
            f"{where or 'study'}: unknown key(s) {', '.join(map(repr, names))}; "
            f"known keys are {', '.join(allowed if where else _TOP)}"
        )

    def missing(self, dotted, key):
        if key.missing:
            return DesignError(key.missing.format(parent=dotted.rpartition(".")[0]))
        return DesignError(f"the study has no {dotted!r}. Fix: add it (see docs/design.md)")

    def wrong(self, dotted, key, value, why):
        if key.problem:
            return DesignError(key.problem.format(name=dotted, value=value))
        if key.type == "object":
            return DesignError(f"{dotted} must be a JSON object, got {type(value).__name__}")
        return DesignError(f"{dotted} = {value!r}: must be a finite number")


def _text(v, dotted, ctx) -> str:
    return str(v)


def _simulation(kw: dict[str, Any]) -> Simulation:
    try:
        sim = Simulation(**kw)
        sim.model()
    except ValueError as exc:
        raise DesignError(f"simulation: {exc}") from None
    return sim


def _built(keys: dict[str, idf.SchemaKey], build) -> idf.SchemaKey:
    """An object of ``keys``, checked, then ``build(checked)`` (what rejects a bad combination)."""
    obj = idf.SchemaKey("object", keys=keys)
    return idf.SchemaKey("any", default={}, parse=lambda v, dotted, ctx: build(_one(dotted, v, obj)))


_NUMBER = idf.SchemaKey("number")
_ANY = idf.SchemaKey("any")
_REQUIRED = ("operating_points", "variables")
# in the order of the file's layout, which is the order of the checks
SCHEMA: dict[str, idf.SchemaKey] = {
    "format": idf.SchemaKey(
        "choice",
        choices=(STUDY_FORMAT,),
        default=STUDY_FORMAT,
        problem="format {value!r}: this version reads " + repr(STUDY_FORMAT),
    ),
    "description": _ANY,
    "params": idf.SchemaKey("any", null="keep", parse=lambda v, dotted, ctx: _params(v, ctx.source)),
    "drive": _built({k: _NUMBER for k in _DRIVE}, lambda d: Drive(**d)),
    "objective": _built(
        {k: _NUMBER if k.endswith("_deg_s") else _ANY for k in _OBJECTIVE},
        lambda d: Objective(**{_OBJECTIVE[k]: v for k, v in d.items()}),
    ),
    "operating_points": idf.SchemaKey("any", required=True),
    "variables": idf.SchemaKey("any", required=True),
    "simulation": _built(
        {
            k: idf.SchemaKey("any", parse=_text)
            if k in ("stiffness", "torque", "gradient")
            else idf.SchemaKey("integer", least=1, problem="{name} = {value!r}: must be a whole number >= 1")
            if k == "max_steps"
            else _NUMBER
            for k in _SIM
        },
        _simulation,
    ),
    "optimiser": idf.SchemaKey(
        "object",
        default={},
        keys={
            "max_iterations": idf.SchemaKey(
                "integer", least=0, default=30, problem="{name} = {value!r}: must be a whole number >= 0"
            ),
            **{k: idf.SchemaKey("any", default=v) for k, v in OPTIMISER_DEFAULTS.items() if k != "max_iterations"},
        },
    ),
}
_POINT = idf.SchemaKey(
    "object",
    keys={
        "rpm": idf.SchemaKey("number", required=True, missing="{parent} needs 'rpm' (flywheel speed)"),
        "gimbal_rate_deg_s": idf.SchemaKey("number", null="keep", default=8.0),
        "weight": idf.SchemaKey("number", default=1.0),
    },
)
_VARIABLE = idf.SchemaKey(
    "object",
    keys={
        "bounds": idf.SchemaKey("any", null="keep", default=None),
        "start": idf.SchemaKey("number", null="keep", default=None),
        "integer": idf.SchemaKey("bool", default=False, problem="{name} must be true or false"),
    },
)


def _one(name: str, v: Any, key: idf.SchemaKey) -> Any:
    """``v`` checked as the object ``name`` of schema ``key`` (the study's voice)."""
    return idf.check_keys({name: v}, {name: key}, _StudyStyle())[name]


def _points(spec: Any) -> list[OperatingPoint]:
    if isinstance(spec, Mapping):
        d = _one("operating_points", spec, idf.SchemaKey("object", keys=dict.fromkeys(_POINT.keys or {}, _ANY)))
        if not isinstance(d.get("rpm"), list) or not d["rpm"]:
            raise DesignError("operating_points.rpm must be a non-empty list of flywheel speeds (rpm)")
        spec = [{**d, "rpm": r} for r in d["rpm"]]
    if not isinstance(spec, list) or not spec:
        raise DesignError("operating_points must be a non-empty list of {rpm, gimbal_rate_deg_s, weight}")
    out = []
    for i, p in enumerate(spec):
        d = _one(f"operating_points[{i}]", p, _POINT)
        out.append(OperatingPoint(d["rpm"], d["gimbal_rate_deg_s"], d["weight"]))
    return out


def _variables(spec: Any) -> list[Variable]:
    if not isinstance(spec, Mapping) or not spec:
        raise DesignError('variables must be a non-empty object {"name": [lo, hi], ...}')
    out = []
    for name, v in spec.items():
        where = f"variables.{name}"
        d = _one(where, {"bounds": v} if isinstance(v, list) else v, _VARIABLE)
        b = d["bounds"]
        if not isinstance(b, list) or len(b) != 2:
            raise DesignError(f"{where}: bounds must be [lo, hi] (SI units), got {b!r}")
        lo, hi = (float(_one(f"{where}.bounds[{k}]", b[k], _NUMBER)) for k in (0, 1))
        out.append(Variable(name, lo, hi, d["start"], d["integer"]))
    return out


def _params(p: Any, base_dir):
    try:
        if isinstance(p, str):
            return sj.load_params(pathlib.Path(base_dir) / p)
        if isinstance(p, Mapping):
            return sj.check_params(sj.params_from_dict(p))
    except (sj.ParameterError, KeyError) as exc:
        raise DesignError(f"params: {exc.args[0] if exc.args else exc}") from None
    if p is not None:
        raise DesignError("params must be a file name or an object {name: value}")
    return sj.paper_params()


def parse_study(doc: Any, base_dir: str | os.PathLike = ".") -> tuple[Study, dict[str, Any]]:
    """A ``Study`` and its optimiser options from a parsed study document (see module docstring).

    Args:
        doc: the parsed JSON document.
        base_dir: the folder a ``params`` file name is relative to (default ``"."``).

    Returns:
        The ``Study`` and the optimiser options (``max_iterations``, ``rtol``, ``memory``, ``max_step``;
        defaults 30, 1e-5, 10, 1.0).

    Raises:
        DesignError: a wrong format, missing ``operating_points`` or ``variables``, bad parameters,
            simulation or optimiser settings, or what ``Study`` rejects.
    """
    if not isinstance(doc, Mapping):
        raise DesignError(f"study must be a JSON object, got {type(doc).__name__}")
    style = _StudyStyle()
    # what the whole file is comes first: its keys, its format, the two keys it cannot do without
    unknown = [k for k in doc if k not in SCHEMA]
    if unknown:
        raise style.unknown("", unknown, tuple(SCHEMA), None)
    if "format" in doc:
        idf.check_keys({"format": doc["format"]}, {"format": SCHEMA["format"]}, style)
    for key in _REQUIRED:
        if key not in doc:
            raise style.missing(key, SCHEMA[key])
    d = idf.check_keys(doc, SCHEMA, style, source=base_dir)
    study = Study(
        d["objective"],
        _points(d["operating_points"]),
        _variables(d["variables"]),
        params=sj.paper_params() if d.get("params") is None else d["params"],
        drive=d["drive"],
        simulation=d["simulation"],
    )
    return study, d["optimiser"]


def load_study(path: str | os.PathLike) -> tuple[Study, dict[str, Any]]:
    """Read and validate a study file (docs/design.md).

    Args:
        path: the study's JSON file; a ``params`` file it names is read relative to its folder.

    Returns:
        The ``Study`` and its optimiser options (``max_iterations``, ``rtol``, ``memory``,
        ``max_step``), as ``parse_study`` returns them.

    Raises:
        DesignError: naming the file and the problem (invalid JSON, or what ``parse_study`` finds).
    """
    path = pathlib.Path(path)
    try:
        doc = idf.strict_loads(path.read_text(encoding="utf-8"), constants=True)
    except idf.DuplicateKey as exc:
        raise DesignError(f"{path}: the key {exc.args[0]!r} is given twice. Fix: keep one of the two entries") from None
    except json.JSONDecodeError as exc:
        raise DesignError(f"{path}: not valid JSON ({exc})") from None
    try:
        return parse_study(doc, path.parent)
    except DesignError as exc:
        raise DesignError(f"{path}: {exc}") from None
