"""Logs of a one-degree-of-freedom friction axis: the "axis-log/1" format, a validating loader, a writer.

Same container as "sgcmg-log/1" (``NAME.csv`` with unit-carrying column names + a JSON sidecar
``NAME.json``), other columns, all in SI units: ``time_s`` (s), ``position_m`` / ``position_rad``,
``velocity_m_s`` / ``velocity_rad_s``, ``force_N`` / ``torque_Nm`` (open loop), ``reference_m`` /
``reference_rad`` and ``command_V`` (closed loop), and ``x_...`` extras.  The format and every
check are documented in docs/log_format.md ("Axis logs"); what both formats share (errors, files,
the strict CSV table, strict JSON, the sidecar checker) is ``identification.logs._logio``.  Real data
sets are converted into it by ``identification.logs._readers``.  Every problem raises ``LogError`` naming
the file, line and column, what is wrong and ``Fix: ...``; a log file is never modified.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._schema import Key
from ._logio import (
    LogError,
    checked_before_writing,
    csv_text,
    first,
    float_cells,
    nearest,
    read_bytes,
    read_table,
    readonly,
    refuse_overwrite,
    resolve,
    sha256_hex,
    write_pair,
)
from ._sidecar import check_sidecar, format_key, parse_sidecar, sidecar_format, sidecar_text

AXIS_LOG_FORMAT = "axis-log/1"
"""The ``format`` value of an axis log's sidecar (docs/log_format.md, "Axis logs")."""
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
# a velocity beyond this is a unit error (mm labelled m, degrees labelled rad)
MAX_SPEED = {"linear": 20.0, "rotary": 2000.0}
_SIDECAR_TEMPLATE = '{"format": "axis-log/1", "axis": "linear", "sample_period_s": 0.001}'
_HEADER_EXAMPLE = "time_s,position_m,force_N"


def _number_key(fix: str, **kw) -> Key:
    return Key("number", fix, **kw)


# The loop law: command = kv (kp (r - q) - v), force = gain * clip(command, +-saturation).
_LOOP_SCHEMA = {
    "kp": _number_key('write the position gain in 1/s, e.g. "kp": 10.0', required=True, positive=True, unit="1/s"),
    "kv": _number_key(
        'write the velocity gain in command units s/m (or s/rad), e.g. "kv": 100.0', required=True, positive=True
    ),
    "gain": _number_key(
        'write the force per command unit, e.g. "gain": 35.0 (command = kv (kp (r - q) - v), force = gain * command)',
        required=True,
        positive=True,
    ),
    "saturation": _number_key(
        'write the command limit in command units, e.g. "saturation": 10.0, or null for none', positive=True
    ),
}
_LOOP_KEYS = tuple(_LOOP_SCHEMA)
# The sidecar schema (docs/log_format.md, "Axis logs"); null means the same as an absent key.
_SIDECAR_SCHEMA = {
    "format": format_key(
        AXIS_LOG_FORMAT,
        f'set "format": "{AXIS_LOG_FORMAT}" (docs/log_format.md, "Axis logs"); load_logs reads either format',
    ),
    "axis": Key(
        "choice",
        'add "axis": "linear" (m, N, kg) or "axis": "rotary" (rad, N m, kg m^2)',
        required=True,
        choices=AXIS_KINDS,
    ),
    "sample_period_s": _number_key('add "sample_period_s": 0.001 for 1 kHz', required=True, positive=True, unit="s"),
    "encoder_resolution": _number_key(
        'write the position step of one count, e.g. "encoder_resolution": 1e-6',
        positive=True,
        unit="m or rad per count",
    ),
    "loop": Key(
        "object",
        'write {"kp": ..., "kv": ..., "gain": ..., "saturation": ...}, or leave it out '
        "for an open-loop log with a force column",
        keys=_LOOP_SCHEMA,
    ),
    "disturbance": Key(
        "choice",
        "'reconstructed': the part of the logged command the loop law does not explain (test pulses); 'none' otherwise",
        choices=("none", "reconstructed"),
    ),
    "initial": Key(
        "object",
        'write "initial": {"velocity": 0.0}',
        keys={
            "velocity": _number_key('write the velocity at the first sample, e.g. "velocity": 0.0', unit="m/s or rad/s")
        },
    ),
    "label": Key("string", 'write it in double quotes: "label": "..."'),
    "notes": Key("string", 'write it in double quotes: "notes": "..."'),
    "source": Key("string", 'write it in double quotes: "source": "..."'),
    "catalogue": Key(
        "object",
        'write the manufacturer values as {"name": number, ...}',
        values=_number_key("write the catalogue value as a plain JSON number"),
    ),
    "role": Key("string", 'write it in double quotes, e.g. "role": "estimation"'),
}
AXIS_SIDECAR_KEYS = tuple(_SIDECAR_SCHEMA)


def _columns(axis: str) -> dict[str, str]:
    i = 0 if axis == "linear" else 1
    return {stem: names[i] for stem, names in _COLUMN_STEMS.items()}


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class AxisLog:
    """One loaded axis log; arrays float64, shape (n,), read-only, SI units (m or rad, N or N m).

    ``force`` is the applied input of an open-loop log; ``reference`` and ``command`` with the
    sidecar's ``loop`` describe a closed-loop one.  Made by ``load_axis_log`` (or the writers and
    converters that return what they wrote); not built by hand.

    Attributes:
        path: the log's ``.csv`` file.
        sidecar_path: its ``.json`` sidecar.
        label: the sidecar's label.
        axis: ``"linear"`` (m, N) or ``"rotary"`` (rad, N m).
        t: sample times (s), shape (n,).
        position: position (m or rad), shape (n,).
        velocity: logged velocity (m/s or rad/s), shape (n,), or None.
        force: applied force or torque (N or N m) of an open-loop log, shape (n,), or None.
        reference: position reference of a closed loop (m or rad), shape (n,), or None.
        command: the loop's logged command (V, or the loop's unit), shape (n,), or None.
        sample_period_s: the sidecar's sample period (s).
        encoder_resolution: one encoder count (m or rad), or None.
        loop: the sidecar's loop (``kp``, ``kv``, ``gain``, ``saturation``, ...) of a closed-loop log,
            or None for an open-loop one.
        metadata: the whole sidecar (dict, as read).
        sha256: hex SHA-256 of the ``.csv`` file's bytes.
        sidecar_sha256: hex SHA-256 of the sidecar's bytes.
        columns: the CSV header as written.
        extras: the ``x_`` columns, as logged: ``{name: array of shape (n,)}``.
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
        return (
            f"AxisLog(label={self.label!r}, axis={self.axis!r}, n_samples={self.n_samples}, "
            f"closed_loop={self.closed_loop}, path={str(self.path)!r})"
        )


def is_axis_log(path) -> bool:
    """Whether a log is an axis log.

    Args:
        path: a log's .csv, its .json sidecar or its stem.

    Returns:
        True when the sidecar of ``path`` declares "axis-log/1" (False when it cannot be read).
    """
    return sidecar_format(path) == AXIS_LOG_FORMAT


def _check_header(cpath: Path, names: list[str], doc: dict) -> None:
    """The format's header rules, after the generic ones of ``_logio.read_table``."""
    axis = doc["axis"]
    cols = _columns(axis)
    other = _columns("rotary" if axis == "linear" else "linear")
    known = set(cols.values())
    for name in names:
        if name in known or name.startswith("x_"):
            continue
        if name in other.values():
            stem = next(s for s, n in other.items() if n == name)
            kind = "rotary" if axis == "linear" else "linear"
            raise LogError(
                cpath,
                f"column {name!r} is in {kind} units but the sidecar says axis {axis!r}",
                f"rename it {cols[stem]!r} (converting the values), or fix the sidecar's axis",
                line=1,
                column=name,
            )
        near = nearest(name, known)
        raise LogError(
            cpath,
            f"unknown column {name!r}" + (f" (did you mean {near!r}?)" if near else ""),
            f"columns of a {axis} axis log are {', '.join(sorted(known))}, or 'x_'-prefixed "
            "extras; values in SI units (convert mm to m, degrees to rad)",
            line=1,
            column=name,
        )
    for stem in ("time", "position"):
        if cols[stem] not in names:
            raise LogError(
                cpath, f"no {cols[stem]!r} column ({_COLUMN_STEMS[stem][2]})", f"add the column {cols[stem]!r}", line=1
            )
    if doc.get("loop") is not None:
        for stem in ("reference", "command"):
            if cols[stem] not in names:
                raise LogError(
                    cpath,
                    f"the sidecar describes a control loop but the log has no {cols[stem]!r} column",
                    f"log the loop's {_COLUMN_STEMS[stem][2]} as "
                    f"{cols[stem]!r}, or drop 'loop' for an open-loop log with a force column",
                    line=1,
                )
    elif cols["force"] not in names:
        raise LogError(
            cpath,
            f"an open-loop log needs the input column {cols['force']!r}",
            f"log the applied {'force in N' if axis == 'linear' else 'torque in N m'}, or "
            "describe the control loop in the sidecar's 'loop'",
            line=1,
        )


def _check_time(cpath: Path, jpath: Path, t: np.ndarray, lines: np.ndarray, sp: float) -> np.ndarray:
    """Strictly increasing, median step = ``sample_period_s`` (s) to 1 %, no gap; returns the steps."""
    with np.errstate(over="ignore", invalid="ignore"):  # huge stamps: an inf step is a gap below
        dt = np.diff(t)
    k = first(dt <= 0)
    if k is not None:
        raise LogError(
            cpath,
            f"time does not increase: {float(t[k + 1])!r} s follows {float(t[k])!r} s",
            "sort the rows by time and drop duplicated samples",
            line=int(lines[k + 1]),
            column="time_s",
        )
    med = float(np.median(dt))
    if abs(med - sp) > 0.01 * sp:
        raise LogError(
            jpath,
            f"sample_period_s = {sp} s but the median time step of {cpath.name} is {med:.6g} s",
            "correct sample_period_s (or the time column's unit: it must be seconds)",
        )
    k = first(~(dt <= 1.5 * med))
    if k is not None:
        step = float(dt[k])
        raise LogError(
            cpath,
            f"a gap in time: {step:.6g} s between samples, {step / med:.3g} sample periods",
            "cut the log at the gap into two logs, or re-record",
            line=int(lines[k + 1]),
            column="time_s",
        )
    return dt


def _check_speed(cpath: Path, axis: str, q: np.ndarray, dt: np.ndarray, lines: np.ndarray, column: str) -> None:
    """The position may not move faster than any plausible axis (a unit error: mm or degrees)."""
    with np.errstate(over="ignore", invalid="ignore"):  # huge positions: an inf speed is too fast
        speed = np.abs(np.diff(q)) / dt
    k = first(~(speed <= MAX_SPEED[axis]))
    if k is None:
        return
    top = float(np.max(speed))
    u = "m/s" if axis == "linear" else "rad/s"
    raise LogError(
        cpath,
        f"the position changes at up to {top:.4g} {u}, beyond any plausible {axis} axis "
        f"({MAX_SPEED[axis]:g} {u}): the unit cannot be right",
        "write positions in m (divide mm by 1000) or rad (multiply degrees by pi/180)",
        line=int(lines[k + 1]),
        column=column,
    )


def _parse(cpath: Path, cdata: bytes, jpath: Path, jdata: bytes, min_samples: int) -> AxisLog:
    """Check and load the bytes of an axis log (shared by load_axis_log and the writer's check)."""
    doc = parse_sidecar(jpath, jdata, _SIDECAR_TEMPLATE)
    check_sidecar(jpath, doc, _SIDECAR_SCHEMA)
    axis = doc["axis"]
    cols = _columns(axis)
    table = read_table(
        cpath, cdata, example=_HEADER_EXAMPLE, check_names=lambda names: _check_header(cpath, names, doc)
    )
    n = table.lines.size
    if n < min_samples:
        raise LogError(cpath, f"only {n} samples (at least {min_samples} needed)", "log a longer record")
    arr, lines = table.values, table.lines
    sp = float(doc["sample_period_s"])
    if n >= 2:
        dt = _check_time(cpath, jpath, arr["time_s"], lines, sp)
        _check_speed(cpath, axis, arr[cols["position"]], dt, lines, cols["position"])
    ro = {name: readonly(v) for name, v in arr.items()}
    return AxisLog(
        path=cpath,
        sidecar_path=jpath,
        label=doc.get("label") or cpath.stem,
        axis=axis,
        t=ro["time_s"],
        position=ro[cols["position"]],
        velocity=ro.get(cols["velocity"]),
        force=ro.get(cols["force"]),
        reference=ro.get(cols["reference"]),
        command=ro.get(cols["command"]),
        sample_period_s=sp,
        encoder_resolution=doc.get("encoder_resolution"),
        loop=doc.get("loop"),
        metadata=doc,
        sha256=sha256_hex(cdata),
        sidecar_sha256=sha256_hex(jdata),
        columns=tuple(table.names),
        extras={name: ro[name] for name in table.names if name.startswith("x_")},
    )


def load_axis_log(path, *, min_samples: int = 100) -> AxisLog:
    """Load and validate one "axis-log/1" log.

    Args:
        path: the .csv, the .json sidecar or the stem.
        min_samples: fewest samples accepted (default 100).

    Returns:
        The ``AxisLog``.

    Raises:
        LogError: the first problem found (file, line, column, the problem and its fix).
    """
    cpath, jpath = resolve(path)
    cdata = read_bytes(cpath, "log file", "check the path; a log is NAME.csv plus its sidecar NAME.json")
    jdata = read_bytes(jpath, "sidecar file", f"create {jpath.name} next to {cpath.name}, at least {_SIDECAR_TEMPLATE}")
    return _parse(cpath, cdata, jpath, jdata, min_samples)


def write_axis_log(
    path,
    *,
    t,
    axis: str,
    position,
    sample_period_s: float | None = None,
    velocity=None,
    force=None,
    reference=None,
    command=None,
    loop: Mapping[str, float] | None = None,
    extras: Mapping[str, Any] | None = None,
    sidecar: Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> AxisLog:
    """Write ``NAME.csv`` + ``NAME.json`` of an "axis-log/1" log atomically and return the log as loaded back.

    Arrays in SI units, each shape (n,).  The content is validated with the loader's checks (at least
    2 samples) before anything is written; existing files are never replaced unless ``overwrite=True``.

    Args:
        path: the .csv, the .json or the stem.
        t: sample times (s).
        axis: ``"linear"`` (m, N) or ``"rotary"`` (rad, N m).
        position: position (m or rad).
        sample_period_s: sample period (s); default the median step of ``t``.
        velocity: logged velocity (m/s or rad/s), optional.
        force: applied force or torque (N or N m) of an open-loop log, optional.
        reference: position reference of a closed loop (m or rad), optional.
        command: the loop's logged command, optional.
        loop: the closed loop's constants (``kp``, ``kv``, ``gain``, ``saturation``), optional.
        extras: further columns, named ``x_...``.
        sidecar: further sidecar keys (label, notes, source, catalogue, disturbance, initial, role,
            x_...).
        overwrite: replace existing files (default False).

    Returns:
        The ``AxisLog`` as loaded back from what was written.

    Raises:
        ValueError: ``axis`` not linear or rotary, an extra column without the ``x_`` prefix, or a
            column whose length differs from ``t``'s.
        LogError: the content fails the loader's checks (nothing is written).
        FileExistsError: a file exists and ``overwrite`` is False.
    """
    if axis not in AXIS_KINDS:
        raise ValueError(f"axis must be 'linear' or 'rotary', not {axis!r}")
    cpath, jpath = resolve(path)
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
    cells = {name: float_cells(v) for name, v in table.items()}
    if any(len(c) != t.size for c in cells.values()):
        raise ValueError("every column must have one value per time sample")
    period = sample_period_s if sample_period_s is not None else np.median(np.diff(t))
    doc = {"format": AXIS_LOG_FORMAT, "axis": axis, "sample_period_s": float(period)}
    if loop is not None:
        doc["loop"] = {k: float(v) for k, v in loop.items()}
    doc.update(dict(sidecar or {}))
    ctext, jtext = csv_text(cells), sidecar_text(doc, cpath)
    refuse_overwrite((cpath, jpath), overwrite, "write_axis_log")
    result = checked_before_writing(
        lambda: _parse(cpath, ctext.encode("utf-8"), jpath, jtext.encode("utf-8"), min_samples=2), "write_axis_log"
    )
    write_pair(cpath, ctext, jpath, jtext)
    return result


def cut_axis_log(
    log: AxisLog, out_stem, *, t_start: float | None = None, t_end: float | None = None, overwrite: bool = False
) -> AxisLog:
    """Write the window [t_start, t_end] (s) of ``log`` as a new log (the original is untouched).

    Time restarts at 0; the sidecar's ``initial.velocity`` becomes the backward-difference velocity
    at the cut (or the logged velocity), so that a fit of the window starts from the right state.

    Args:
        log: the ``AxisLog`` to cut.
        out_stem: the new log's path stem (``out_stem.csv`` + ``out_stem.json``).
        t_start: start of the window (s); default the first sample.
        t_end: end of the window (s); default the last sample.
        overwrite: replace existing files (default False).

    Returns:
        The new ``AxisLog``.

    Raises:
        ValueError: the window holds fewer than 2 samples.
        FileExistsError: a file exists and ``overwrite`` is False.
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
        v0 = float((log.metadata.get("initial") or {}).get("velocity") or 0.0)  # null: absent
    side = {k: v for k, v in log.metadata.items() if k not in ("format", "axis", "sample_period_s", "loop")}
    side["initial"] = {"velocity": v0}
    side["label"] = f"{log.label}[{t[lo]:g}:{t[hi - 1]:g}s]"
    pick = lambda a: None if a is None else np.asarray(a)[sl]  # noqa: E731
    return write_axis_log(
        out_stem,
        t=t[sl] - t[lo],
        axis=log.axis,
        position=q[sl],
        velocity=pick(log.velocity),
        force=pick(log.force),
        reference=pick(log.reference),
        command=pick(log.command),
        loop=log.loop,
        sample_period_s=log.sample_period_s,
        extras={k: np.asarray(v)[sl] for k, v in log.extras.items()},
        sidecar=side,
        overwrite=overwrite,
    )
