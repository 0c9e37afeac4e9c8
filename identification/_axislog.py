"""Logs of a one-degree-of-freedom friction axis: the "axis-log/1" format, a validating loader, a writer.

Same container as "sgcmg-log/1" (``NAME.csv`` with unit-carrying column names + a JSON sidecar
``NAME.json``), other columns.  The format and every check are documented in docs/log_format.md
("Axis logs").  Real data sets are converted into it by ``identification._readers``.  Every problem
raises ``LogError`` naming the file, line and column, what is wrong and ``Fix: ...``; a log file is
never modified.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ._logs import LogError, _bad_cell, _nearest, _NUMBER, _read_bytes, _resolve

AXIS_LOG_FORMAT = "axis-log/1"
AXIS_KINDS = ("linear", "rotary")

# column stem -> (linear name, rotary name, what it is)
_COLUMN_STEMS = {
    "time": ("time_s", "time_s", "time in s"),
    "position": ("position_m", "position_rad", "measured position"),
    "velocity": ("velocity_m_s", "velocity_rad_s", "logged velocity"),
    "force": ("force_N", "torque_Nm", "applied force (linear) or torque (rotary), open-loop input"),
    "reference": ("reference_m", "reference_rad", "position reference of the control loop"),
    "command": ("command_V", "command_V", "controller output in the loop's unit (V)"),
}
AXIS_SIDECAR_KEYS = ("format", "axis", "sample_period_s", "encoder_resolution", "loop", "disturbance", "initial",
                     "label", "notes", "source", "catalogue", "role")
_LOOP_KEYS = ("kp", "kv", "gain", "saturation")
# a velocity beyond this is a unit error (mm labelled m, degrees labelled rad)
MAX_SPEED = {"linear": 20.0, "rotary": 2000.0}
_SIDECAR_TEMPLATE = '{"format": "axis-log/1", "axis": "linear", "sample_period_s": 0.001}'


def _columns(axis: str) -> dict[str, str]:
    i = 0 if axis == "linear" else 1
    return {stem: names[i] for stem, names in _COLUMN_STEMS.items()}


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class AxisLog:
    """One loaded axis log; arrays float64 and read-only, SI units (m or rad, N or N m).

    ``force`` is the applied input of an open-loop log; ``reference`` and ``command`` with the
    sidecar's ``loop`` describe a closed-loop one.  ``extras``: the ``x_`` columns, as logged.
    """

    path: Path
    sidecar_path: Path
    label: str
    axis: str
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray | None
    force: np.ndarray | None
    reference: np.ndarray | None
    command: np.ndarray | None
    sample_period_s: float
    encoder_resolution: float | None
    loop: dict | None
    metadata: dict
    sha256: str
    sidecar_sha256: str
    columns: tuple[str, ...]
    extras: dict

    @property
    def closed_loop(self) -> bool:
        return self.loop is not None

    @property
    def unit(self) -> str:
        return "m" if self.axis == "linear" else "rad"

    @property
    def force_unit(self) -> str:
        return "N" if self.axis == "linear" else "N m"

    @property
    def n_samples(self) -> int:
        return int(self.t.size)

    def __repr__(self):
        return (f"AxisLog(label={self.label!r}, axis={self.axis!r}, n_samples={self.n_samples}, "
                f"closed_loop={self.closed_loop}, path={str(self.path)!r})")


def is_axis_log(path) -> bool:
    """True when the sidecar of ``path`` declares "axis-log/1" (False when it cannot be read)."""
    try:
        _, jpath = _resolve(path)
        with open(jpath, encoding="utf-8-sig") as fh:
            return json.load(fh).get("format") == AXIS_LOG_FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def _number(jpath, key, v, *, positive=True, allow_inf=False):
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and (math.isfinite(v) or (allow_inf and v == math.inf))
    if not ok or (positive and v <= 0):
        raise LogError(jpath, f"{key} must be a {'positive ' if positive else ''}number, not {v!r}",
                       f'write it as a plain JSON number, e.g. "{key.split(".")[-1]}": 1.0')
    return float(v)


def _parse_sidecar(jpath: Path, data: bytes) -> dict:
    try:
        doc = json.loads(data.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise LogError(jpath, "the sidecar is not UTF-8 text", "save it as UTF-8 JSON") from None
    except json.JSONDecodeError as e:
        raise LogError(jpath, f"the sidecar is not valid JSON: {e.msg}",
                       "correct the JSON syntax there (double quotes, no trailing commas)",
                       line=e.lineno, column=e.colno) from None
    if not isinstance(doc, dict):
        raise LogError(jpath, "the sidecar must be a JSON object", f"write at least {_SIDECAR_TEMPLATE}")
    for k in doc:
        if k not in AXIS_SIDECAR_KEYS and not k.startswith("x_"):
            near = _nearest(k, AXIS_SIDECAR_KEYS)
            raise LogError(jpath, f"unknown sidecar key {k!r}" + (f" (did you mean {near!r}?)" if near else ""),
                           f"use one of {', '.join(AXIS_SIDECAR_KEYS)}, or prefix your own keys with 'x_'")
    if doc.get("format") != AXIS_LOG_FORMAT:
        raise LogError(jpath, f"the sidecar's format is {doc.get('format')!r}, not {AXIS_LOG_FORMAT!r}",
                       f'set "format": "{AXIS_LOG_FORMAT}" (docs/log_format.md, "Axis logs")')
    if doc.get("axis") not in AXIS_KINDS:
        raise LogError(jpath, f"axis must be 'linear' or 'rotary', not {doc.get('axis')!r}",
                       'add "axis": "linear" (m, N, kg) or "axis": "rotary" (rad, N m, kg m^2)')
    if "sample_period_s" not in doc:
        raise LogError(jpath, "the sidecar has no 'sample_period_s' (required)", 'add "sample_period_s": 0.001 for 1 kHz')
    _number(jpath, "sample_period_s", doc["sample_period_s"])
    if doc.get("encoder_resolution") is not None:
        _number(jpath, "encoder_resolution", doc["encoder_resolution"])
    loop = doc.get("loop")
    if loop is not None:
        if not isinstance(loop, dict):
            raise LogError(jpath, "loop must be a JSON object or null",
                           'write {"kp": ..., "kv": ..., "gain": ..., "saturation": ...}')
        for k in loop:
            if k not in _LOOP_KEYS:
                raise LogError(jpath, f"loop has an unknown key {k!r}", f"use {', '.join(_LOOP_KEYS)}")
        for k in ("kp", "kv", "gain"):
            if k not in loop:
                raise LogError(jpath, f"loop.{k} is missing", f"add loop.{k} (command = kv (kp (r - q) - v), force = gain * command)")
            _number(jpath, f"loop.{k}", loop[k])
        if "saturation" in loop and loop["saturation"] is not None:
            _number(jpath, "loop.saturation", loop["saturation"])
    dist = doc.get("disturbance", "none")
    if dist not in ("none", "reconstructed"):
        raise LogError(jpath, f"disturbance must be 'none' or 'reconstructed', not {dist!r}",
                       "'reconstructed': the part of the logged command the loop law does not explain (test pulses)")
    init = doc.get("initial")
    if init is not None and (not isinstance(init, dict) or any(k != "velocity" for k in init)):
        raise LogError(jpath, "initial must be an object with the key 'velocity' only", 'write "initial": {"velocity": 0.0}')
    return doc


def _parse(cpath: Path, cdata: bytes, jpath: Path, jdata: bytes, min_samples: int) -> AxisLog:
    doc = _parse_sidecar(jpath, jdata)
    axis = doc["axis"]
    cols = _columns(axis)
    other = _columns("rotary" if axis == "linear" else "linear")
    try:
        text = cdata.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise LogError(cpath, "the log is not UTF-8 text", "save it as UTF-8 CSV") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or not any(c.strip() for c in rows[0]):
        raise LogError(cpath, "the log is empty", "write a header row of column names, then one row per sample")
    header = [c.strip() for c in rows[0]]
    known = set(cols.values())
    for j, name in enumerate(header):
        if name in known or name.startswith("x_"):
            continue
        if name in other.values():
            stem = next(s for s, n in other.items() if n == name)
            raise LogError(cpath, f"column {name!r} is in {'rotary' if axis == 'linear' else 'linear'} units but the "
                           f"sidecar says axis {axis!r}", f"rename it {cols[stem]!r} (converting the values), or fix "
                           "the sidecar's axis", line=1, column=name)
        near = _nearest(name, known)
        raise LogError(cpath, f"unknown column {name!r}" + (f" (did you mean {near!r}?)" if near else ""),
                       f"columns of a {axis} axis log are {', '.join(sorted(known))}, or 'x_'-prefixed extras; "
                       "values in SI units (convert mm to m, degrees to rad)", line=1, column=name)
    if len(set(header)) != len(header):
        dup = next(n for n in header if header.count(n) > 1)
        raise LogError(cpath, f"column {dup!r} appears twice", "keep one of them", line=1, column=dup)
    for stem in ("time", "position"):
        if cols[stem] not in header:
            raise LogError(cpath, f"no {cols[stem]!r} column ({_COLUMN_STEMS[stem][2]})",
                           f"add the column {cols[stem]!r}", line=1)
    closed = doc.get("loop") is not None
    if closed:
        for stem in ("reference", "command"):
            if cols[stem] not in header:
                raise LogError(cpath, f"the sidecar describes a control loop but the log has no {cols[stem]!r} column",
                               f"log the loop's {_COLUMN_STEMS[stem][2]} as {cols[stem]!r}, or drop 'loop' for an "
                               "open-loop log with a force column", line=1)
    elif cols["force"] not in header:
        raise LogError(cpath, f"an open-loop log needs the input column {cols['force']!r}",
                       f"log the applied {'force in N' if axis == 'linear' else 'torque in N m'}, or describe the "
                       "control loop in the sidecar's 'loop'", line=1)
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    if len(body) < min_samples:
        raise LogError(cpath, f"only {len(body)} samples (at least {min_samples} needed)", "log a longer record")
    data = np.empty((len(body), len(header)))
    for i, r in enumerate(body):
        if len(r) != len(header):
            raise LogError(cpath, f"the row has {len(r)} cells but the header has {len(header)}",
                           "give every row one value per column", line=i + 2)
        for j, cell in enumerate(r):
            if not _NUMBER.fullmatch(cell):
                raise _bad_cell(cpath, i + 2, header[j], cell)
            data[i, j] = float(cell)
    arr = {n: data[:, j] for j, n in enumerate(header)}
    t = arr["time_s"]
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0])
        raise LogError(cpath, f"time does not increase: {t[k + 1]!r} s follows {t[k]!r} s",
                       "sort the rows by time and drop duplicated samples", line=k + 3, column="time_s")
    sp = float(doc["sample_period_s"])
    med = float(np.median(dt))
    if abs(med - sp) > 0.01 * sp:
        raise LogError(jpath, f"sample_period_s = {sp} s but the median time step of {cpath.name} is {med:.6g} s",
                       "correct sample_period_s (or the time column's unit: it must be seconds)")
    gap = np.flatnonzero(dt > 1.5 * med)
    if gap.size:
        k = int(gap[0])
        raise LogError(cpath, f"a gap in time: {dt[k]:.6g} s between samples, {dt[k] / med:.3g} sample periods",
                       "cut the log at the gap into two logs, or re-record", line=k + 3, column="time_s")
    q = arr[cols["position"]]
    speed = float(np.max(np.abs(np.diff(q) / dt)))
    if speed > MAX_SPEED[axis]:
        u = "m/s" if axis == "linear" else "rad/s"
        raise LogError(cpath, f"the position changes at up to {speed:.4g} {u}, beyond any plausible {axis} axis "
                       f"({MAX_SPEED[axis]:g} {u}): the unit cannot be right",
                       "write positions in m (divide mm by 1000) or rad (multiply degrees by pi/180)",
                       column=cols["position"])
    ro = {n: _ro(v) for n, v in arr.items()}
    init = doc.get("initial") or {}
    if init.get("velocity") is not None:
        _number(jpath, "initial.velocity", init["velocity"], positive=False)
    return AxisLog(
        path=cpath, sidecar_path=jpath, label=doc.get("label") or cpath.stem, axis=axis, t=ro["time_s"],
        position=ro[cols["position"]], velocity=ro.get(cols["velocity"]), force=ro.get(cols["force"]),
        reference=ro.get(cols["reference"]), command=ro.get(cols["command"]), sample_period_s=sp,
        encoder_resolution=doc.get("encoder_resolution"), loop=doc.get("loop"), metadata=doc,
        sha256=hashlib.sha256(cdata).hexdigest(), sidecar_sha256=hashlib.sha256(jdata).hexdigest(),
        columns=tuple(header),
        extras={n: ro[n] for n in header if n.startswith("x_")},
    )


def _ro(a):
    a = np.ascontiguousarray(a, np.float64)
    a.flags.writeable = False
    return a


def load_axis_log(path, *, min_samples: int = 100) -> AxisLog:
    """Load and validate one axis log (``path``: the .csv, the .json sidecar or the stem)."""
    cpath, jpath = _resolve(path)
    cdata = _read_bytes(cpath, "log file", "check the path; a log is NAME.csv plus its sidecar NAME.json")
    jdata = _read_bytes(jpath, "sidecar file", f"create {jpath.name} next to {cpath.name}, at least {_SIDECAR_TEMPLATE}")
    return _parse(cpath, cdata, jpath, jdata, min_samples)


def write_axis_log(path, *, t, axis: str, position, sample_period_s: float | None = None, velocity=None,
                   force=None, reference=None, command=None, loop: Mapping[str, float] | None = None,
                   extras: Mapping[str, Any] | None = None, sidecar: Mapping[str, Any] | None = None,
                   overwrite: bool = False) -> AxisLog:
    """Write ``NAME.csv`` + ``NAME.json`` atomically and return the log as loaded back.

    Arrays in SI units; ``extras``: further columns, named ``x_...``; ``sidecar``: further sidecar
    keys (label, notes, source, catalogue, disturbance, initial, role, x_...).  The content is
    validated with the loader's checks before anything is written; existing files are never
    replaced unless ``overwrite=True`` (else ``FileExistsError``).
    """
    import sgcmg_jax as sj

    if axis not in AXIS_KINDS:
        raise ValueError(f"axis must be 'linear' or 'rotary', not {axis!r}")
    cpath, jpath = _resolve(path)
    cols = _columns(axis)
    t = np.asarray(t, np.float64)
    table = {cols["time"]: t, cols["position"]: position}
    for stem, v in (("velocity", velocity), ("force", force), ("reference", reference), ("command", command)):
        if v is not None:
            table[cols[stem]] = v
    for k, v in (extras or {}).items():
        if not k.startswith("x_"):
            raise ValueError(f"extra column {k!r} must start with 'x_'")
        table[k] = v
    arrays = [np.asarray(v, np.float64).reshape(-1) for v in table.values()]
    if any(a.size != t.size for a in arrays):
        raise ValueError("every column must have one value per time sample")
    doc = {"format": AXIS_LOG_FORMAT, "axis": axis,
           "sample_period_s": float(sample_period_s if sample_period_s is not None else np.median(np.diff(t)))}
    if loop is not None:
        doc["loop"] = {k: float(v) for k, v in loop.items()}
    doc.update(dict(sidecar or {}))
    buf = io.StringIO()
    buf.write(",".join(table) + "\n")
    for row in zip(*arrays):
        buf.write(",".join(repr(float(x)) for x in row) + "\n")
    ctext = buf.getvalue()
    jtext = json.dumps(doc, indent=2) + "\n"
    _parse(cpath, ctext.encode(), jpath, jtext.encode(), min_samples=2)  # validate before writing
    for p in (cpath, jpath):
        if p.exists() and not overwrite:
            raise FileExistsError(f"{p} exists; choose another name or pass overwrite=True")
    os.makedirs(cpath.parent, exist_ok=True)
    sj.atomic_write_text(cpath, ctext)
    sj.atomic_write_text(jpath, jtext)
    return load_axis_log(cpath)


def cut_axis_log(log: AxisLog, out_stem, *, t_start: float | None = None, t_end: float | None = None,
                 overwrite: bool = False) -> AxisLog:
    """Write the window [t_start, t_end] (s) of ``log`` as a new log (the original is untouched).

    Time restarts at 0; the sidecar's ``initial.velocity`` becomes the backward-difference velocity
    at the cut (or the logged velocity), so that a fit of the window starts from the right state.
    """
    t = np.asarray(log.t)
    lo = 0 if t_start is None else int(np.searchsorted(t, t_start))
    hi = t.size if t_end is None else int(np.searchsorted(t, t_end, side="right"))
    if hi - lo < 2:
        raise ValueError(f"the window [{t_start}, {t_end}] s holds fewer than 2 samples of {log.path}")
    sl = slice(lo, hi)
    q = np.asarray(log.position)
    if log.velocity is not None:
        v0 = float(log.velocity[lo])
    elif lo > 0:
        v0 = float((q[lo] - q[lo - 1]) / (t[lo] - t[lo - 1]))
    else:
        v0 = float((log.metadata.get("initial") or {}).get("velocity", 0.0))
    side = {k: v for k, v in log.metadata.items() if k not in ("format", "axis", "sample_period_s", "loop")}
    side["initial"] = {"velocity": v0}
    side["label"] = f"{log.label}[{t[lo]:g}:{t[hi - 1]:g}s]"
    pick = lambda a: None if a is None else np.asarray(a)[sl]  # noqa: E731
    return write_axis_log(out_stem, t=t[sl] - t[lo], axis=log.axis, position=q[sl], velocity=pick(log.velocity),
                          force=pick(log.force), reference=pick(log.reference), command=pick(log.command),
                          loop=log.loop, sample_period_s=log.sample_period_s,
                          extras={k: np.asarray(v)[sl] for k, v in log.extras.items()}, sidecar=side,
                          overwrite=overwrite)
