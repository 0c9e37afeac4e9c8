"""Gimbal encoder logs in the "sgcmg-log/1" format: a validating loader and an exact writer.

A log is ``NAME.csv`` (a header row of unit-carrying column names: ``time_s`` in s,
``gimbal_angle_rad`` in rad or ``gimbal_angle_counts`` in integer counts, ``flywheel_speed_rpm``,
``drive_frequency_Hz``, ``drive_voltage_V``, ``drive_phase_rad``, ...; then numeric rows) plus a
JSON sidecar ``NAME.json`` next to it (``sample_period_s`` in s, ``constant_inputs`` in the columns'
units, ...).  The format and every check made here are documented in ``docs/log_format.md``.
This module holds the log type, the loader and the writer; the format's rules (columns, sidecar
schema, header, time and physical checks) are in ``identification.logs._gimbal_rules``, and what both
log formats share (errors, files, the CSV table, strict JSON, the sidecar checker) in
``identification.logs._logio``.  Reading uses only NumPy and the standard library.

Every problem with a log is reported as a ``LogError`` whose message starts with the file's path,
then ``line N`` / ``column NAME`` where that applies, then what is wrong, then ``Fix: ...``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ._gimbal_rules import (
    ANGLE_MAX_RAD,
    COLUMNS,
    CONSTANT_INPUTS,
    HEADER_EXAMPLE,
    LOG_FORMAT,
    SIDECAR_KEYS,
    SIDECAR_SCHEMA,
    SIDECAR_TEMPLATE,
    check_header,
    check_time,
)
from ._gimbal_units import check_units
from ._logio import (
    LogError,
    checked_before_writing,
    csv_text,
    first,
    float_cells,
    read_bytes,
    read_table,
    readonly,
    refuse_overwrite,
    resolve,
    sha256_hex,
    write_pair,
)
from ._sidecar import check_sidecar, parse_sidecar, sidecar_text

__all__ = ["LOG_FORMAT", "COLUMNS", "CONSTANT_INPUTS", "SIDECAR_KEYS", "GimbalLog", "load_log", "write_log"]

_DRIVE = ("drive_frequency_Hz", "drive_voltage_V", "drive_phase_rad")
_DRIVE_ALIASES = {"frequency_Hz": "drive_frequency_Hz", "voltage_V": "drive_voltage_V", "phase_rad": "drive_phase_rad"}
# write_log's sidecar key order.  It is not the schema's (documented) order because the committed
# synthetic logs in data/ were written in this one, and a regenerated log must keep their bytes.
_WRITE_ORDER = (
    "format",
    "label",
    "experiment",
    "notes",
    "sample_period_s",
    "encoder_counts_per_rev",
    "constant_inputs",
    "synthetic",
    "true_params",
    "speed_loop",
)
assert set(_WRITE_ORDER) == set(SIDECAR_SCHEMA)


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class GimbalLog:
    """One loaded encoder log.  Arrays are float64, one value per sample (shape (n,)), and read-only.

    Made by ``load_log`` (or returned by ``write_log`` / ``synthesize``); not built by hand.  Inputs given
    once in the sidecar's ``constant_inputs`` are expanded to arrays.

    Attributes:
        path: the log's ``.csv`` file.
        label: the sidecar's label.
        experiment: the experiment the log records (sidecar ``experiment``), or None.
        t: sample times (s), shape (n,).
        theta: gimbal angle (rad), shape (n,); converted from counts where counts were logged (then
            ``theta_counts`` holds the integer counts).
        flywheel_speed_rpm: flywheel speed (rpm), shape (n,).
        drive_frequency_Hz: USM drive frequency (Hz), shape (n,).
        drive_voltage_V: USM drive voltage amplitude (V), shape (n,).
        drive_phase_rad: phase difference of the two drive voltages (rad), shape (n,).
        gimbal_rate: logged gimbal rate (rad/s), shape (n,), or None when not logged.
        reference_rate: gimbal-rate reference of the speed loop (rad/s), shape (n,), or None.
        sample_period_s: the sidecar's sample period (s).
        encoder_counts_per_rev: encoder counts per revolution, or None.
        encoder_resolution_rad: one count (rad), or None.
        metadata: the whole sidecar (dict, as read).
        sha256: hex SHA-256 of the ``.csv`` file's bytes.
        sidecar_sha256: hex SHA-256 of the sidecar's bytes.
        theta_counts: the logged integer encoder counts, shape (n,), or None (default) when the angle
            was logged in rad.
        columns: the CSV header as written (default empty).
        sidecar_path: the ``.json`` sidecar, or None (default).
    """

    path: Path
    label: str
    experiment: str | None
    t: np.ndarray
    theta: np.ndarray
    flywheel_speed_rpm: np.ndarray
    drive_frequency_Hz: np.ndarray
    drive_voltage_V: np.ndarray
    drive_phase_rad: np.ndarray
    gimbal_rate: np.ndarray | None
    reference_rate: np.ndarray | None
    sample_period_s: float
    encoder_counts_per_rev: int | None
    encoder_resolution_rad: float | None
    metadata: dict
    sha256: str
    sidecar_sha256: str
    theta_counts: np.ndarray | None = None
    columns: tuple[str, ...] = ()
    sidecar_path: Path | None = None

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, s."""
        return float(self.t[-1]) - float(self.t[0]) if self.t.size else 0.0

    @property
    def n_samples(self) -> int:
        return int(self.t.size)

    def __len__(self) -> int:
        return int(self.t.size)

    def __repr__(self) -> str:
        return (
            f"GimbalLog(label={self.label!r}, experiment={self.experiment!r}, n_samples={self.n_samples}, "
            f"duration={self.duration:.6g} s, sample_period_s={self.sample_period_s!r}, "
            f"path={str(self.path)!r})"
        )


# --------------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------------


def _angle(cpath: Path, table, cpr: int | None) -> tuple[np.ndarray, np.ndarray | None]:
    """(theta in rad, integer counts or None) from the angle column, with its cell-level checks."""
    values, lines = table.values, table.lines
    if "gimbal_angle_counts" not in values:
        theta = values["gimbal_angle_rad"]
        k = first(np.abs(theta) > ANGLE_MAX_RAD)
        if k is not None:
            cell = table.cells["gimbal_angle_rad"][k].strip()
            raise LogError(
                cpath,
                f"the angle {cell} rad is out of range: not a plausible gimbal angle "
                f"(|angle| > {ANGLE_MAX_RAD:g} rad, {ANGLE_MAX_RAD / (2 * math.pi):.3g} turns)",
                "fix or drop the sample (a logger fault?); log the angle in rad from a reference "
                "near the start, or raw counts as gimbal_angle_counts with encoder_counts_per_rev",
                line=int(lines[k]),
                column="gimbal_angle_rad",
            )
        return theta, None
    c = values["gimbal_angle_counts"]
    k = first(c != np.round(c))
    if k is not None:
        raise LogError(
            cpath,
            f"encoder counts must be integers; the cell reads {table.cells['gimbal_angle_counts'][k].strip()!r}",
            "write whole counts, or, if the angle is already converted, name the column gimbal_angle_rad (in rad)",
            line=int(lines[k]),
            column="gimbal_angle_counts",
        )
    k = first(np.abs(c) > 2.0**53)
    if k is not None:
        raise LogError(
            cpath,
            "encoder count beyond 2**53 cannot be represented exactly",
            "subtract the initial count (log counts relative to the start)",
            line=int(lines[k]),
            column="gimbal_angle_counts",
        )
    counts = c.astype(np.int64)
    assert cpr is not None, "the header check admits counts only with encoder_counts_per_rev"
    return counts * (2 * math.pi / cpr), counts


def _parse(
    cpath: Path, cdata: bytes, jpath: Path, jdata: bytes, *, min_samples: int, max_rate_rad_s: float
) -> GimbalLog:
    """Check and load the bytes of a log (shared by load_log and write_log's check before writing)."""
    doc = parse_sidecar(jpath, jdata, SIDECAR_TEMPLATE)
    check_sidecar(jpath, doc, SIDECAR_SCHEMA)
    table = read_table(cpath, cdata, example=HEADER_EXAMPLE, check_names=lambda names: check_header(cpath, names, doc))
    values, lines = table.values, table.lines
    n = lines.size
    sp = float(doc["sample_period_s"])
    cpr = doc.get("encoder_counts_per_rev")
    ci = doc.get("constant_inputs") or {}

    t = values["time_s"]
    theta, counts = _angle(cpath, table, cpr)
    arrays: dict[str, np.ndarray] = {}
    is_col: dict[str, bool] = {}
    for name in CONSTANT_INPUTS:
        if name in values:
            arrays[name], is_col[name] = values[name], True
        else:
            arrays[name], is_col[name] = np.full(n, float(ci[name])), False
    for name in ("gimbal_rate_rad_s", "reference_rate_rad_s"):
        if name in values:
            arrays[name] = values[name]

    check_time(cpath, t, lines, sp, jpath)
    check_units(cpath, jpath, lines, t, theta, counts is not None, cpr, arrays, is_col, float(max_rate_rad_s))
    if n < min_samples:
        raise LogError(
            cpath,
            f"the log has only {n} samples ({float(t[-1]) - float(t[0]):.6g} s); fitting "
            f"needs at least min_samples = {min_samples}",
            "record a longer log, or pass a smaller min_samples= if you know the fit can cope",
        )

    return GimbalLog(
        path=cpath,
        label=doc.get("label") or cpath.stem,
        experiment=doc.get("experiment"),
        t=readonly(t),
        theta=readonly(theta),
        flywheel_speed_rpm=readonly(arrays["flywheel_speed_rpm"]),
        drive_frequency_Hz=readonly(arrays["drive_frequency_Hz"]),
        drive_voltage_V=readonly(arrays["drive_voltage_V"]),
        drive_phase_rad=readonly(arrays["drive_phase_rad"]),
        gimbal_rate=readonly(arrays.get("gimbal_rate_rad_s")),
        reference_rate=readonly(arrays.get("reference_rate_rad_s")),
        sample_period_s=sp,
        encoder_counts_per_rev=cpr,
        encoder_resolution_rad=(2 * math.pi / cpr) if cpr else None,
        metadata=doc,
        sha256=sha256_hex(cdata),
        sidecar_sha256=sha256_hex(jdata),
        theta_counts=readonly(counts),
        columns=tuple(table.names),
        sidecar_path=jpath,
    )


def load_log(path, *, min_samples: int = 200, max_rate_rad_s: float = 100.0) -> GimbalLog:
    """Load and validate one "sgcmg-log/1" log.

    Both files are read once (never written).  Logs of either format: ``load_logs``.

    Args:
        path: the ``.csv``, the ``.json`` sidecar or the stem.
        min_samples: fewest samples accepted (default 200).
        max_rate_rad_s: largest plausible gimbal rate in rad/s (default 100), used to catch angles in
            degrees or counts labelled rad.

    Returns:
        The ``GimbalLog``.

    Raises:
        LogError: the first problem found (file, line, column, the problem and its fix).
    """
    if Path(os.fspath(path)).is_dir():
        raise LogError(
            path,
            "this is a folder, not a log",
            "pass a log's NAME.csv (or NAME.json, or the stem NAME), or load every log in the "
            "folder with load_logs(folder)",
        )
    cpath, jpath = resolve(path)
    cdata = read_bytes(cpath, "log file", "check the path; a log is NAME.csv plus its sidecar NAME.json")
    jdata = read_bytes(
        jpath, "sidecar file", f"create the sidecar {jpath.name} next to {cpath.name}, at least {SIDECAR_TEMPLATE}"
    )
    return _parse(cpath, cdata, jpath, jdata, min_samples=min_samples, max_rate_rad_s=max_rate_rad_s)


# --------------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------------


def _as_number(name: str, v) -> float | int:
    a = np.asarray(v)
    if a.ndim != 0 or not np.issubdtype(a.dtype, np.number):
        raise TypeError(f"{name} must be a number, got {v!r}")
    return int(a) if np.issubdtype(a.dtype, np.integer) else float(a)


def _columns_of_log(log: GimbalLog) -> dict[str, np.ndarray]:
    """A loaded log's columns, as it was logged (its header, else every array it has)."""
    source = {
        "time_s": log.t,
        "gimbal_angle_rad": log.theta,
        "gimbal_angle_counts": log.theta_counts,
        "flywheel_speed_rpm": log.flywheel_speed_rpm,
        "drive_frequency_Hz": log.drive_frequency_Hz,
        "drive_voltage_V": log.drive_voltage_V,
        "drive_phase_rad": log.drive_phase_rad,
        "gimbal_rate_rad_s": log.gimbal_rate,
        "reference_rate_rad_s": log.reference_rate,
    }
    constants = log.metadata.get("constant_inputs") or {}
    names = log.columns or tuple(
        n
        for n in COLUMNS
        if n not in constants
        and source[n] is not None
        and not (n == "gimbal_angle_rad" and log.theta_counts is not None)
    )
    return {name: np.asarray(source[name]) for name in names}


def _sidecar_of_log(log: GimbalLog, meta: Mapping[str, Any]) -> dict:
    """A loaded log's sidecar with the metadata keywords that were given replacing its entries."""
    sidecar = dict(log.metadata)
    sidecar.update({k: v for k, v in meta.items() if v is not None})
    sidecar["format"] = LOG_FORMAT
    return sidecar


class _ArrayColumns:
    """Builds the columns (and constant inputs) from write_log's array arguments, checking shapes."""

    def __init__(self, t):
        if t is None:
            raise TypeError("write_log needs t (the time stamps in s) or a GimbalLog")
        t = np.asarray(t, dtype=np.float64)
        if t.ndim != 1:
            raise ValueError(f"t must be one-dimensional, got shape {t.shape}")
        self.t = t
        self.columns: dict[str, np.ndarray] = {"time_s": t}
        self.consts: dict[str, float | int] = {}

    def column(self, name: str, a, dtype: type | None = np.float64) -> np.ndarray:
        a = np.asarray(a)
        if a.shape != self.t.shape:
            raise ValueError(f"{name} must have the shape of t ({self.t.size},), got {a.shape}")
        return a.astype(dtype) if dtype is not None else a

    def angle(self, theta, theta_counts, encoder_counts_per_rev) -> None:
        if (theta is None) == (theta_counts is None):
            raise TypeError("write_log needs exactly one of theta (rad) or theta_counts (integer counts)")
        if theta is not None:
            self.columns["gimbal_angle_rad"] = self.column("theta", theta)
            return
        if encoder_counts_per_rev is None:
            raise TypeError("theta_counts needs encoder_counts_per_rev")
        c = self.column("theta_counts", theta_counts, dtype=None)
        if not np.issubdtype(c.dtype, np.integer):
            cf = c.astype(np.float64)
            if not np.all(np.isfinite(cf)) or np.any(cf != np.round(cf)):
                raise ValueError("theta_counts must hold integers")
            c = cf
        self.columns["gimbal_angle_counts"] = c.astype(np.int64)

    def input(self, name: str, v) -> None:
        """An input: a number -> ``constant_inputs``, an array -> a column."""
        if np.ndim(v) == 0:
            if name in self.consts:
                raise ValueError(f"{name} is given twice (argument and constant_inputs)")
            self.consts[name] = _as_number(name, v)
        else:
            self.columns[name] = self.column(name, v)

    def drive(self, drive: Mapping[str, Any]) -> None:
        for k, v in drive.items():
            name = _DRIVE_ALIASES.get(k, k)
            if name not in _DRIVE:
                raise ValueError(
                    f"unknown drive input {k!r}; allowed: {', '.join(_DRIVE)} (or {', '.join(_DRIVE_ALIASES)})"
                )
            if v is not None:
                self.input(name, v)

    def ordered(self) -> dict[str, np.ndarray]:
        return {k: self.columns[k] for k in COLUMNS if k in self.columns}


def _columns_of_arrays(data: Mapping[str, Any], encoder_counts_per_rev) -> tuple[dict, dict, np.ndarray]:
    """(columns, constant inputs, t) from write_log's data arguments."""
    b = _ArrayColumns(data["t"])
    b.angle(data["theta"], data["theta_counts"], encoder_counts_per_rev)
    for k, v in (data["constant_inputs"] or {}).items():
        b.consts[k] = _as_number(f"constant_inputs[{k!r}]", v)
    if data["flywheel_speed_rpm"] is not None:
        b.input("flywheel_speed_rpm", data["flywheel_speed_rpm"])
    b.drive(data["drive"] or {})
    for name, arg in (("gimbal_rate_rad_s", "gimbal_rate"), ("reference_rate_rad_s", "reference_rate")):
        if data[arg] is not None:
            b.columns[name] = b.column(arg, data[arg])
    return b.ordered(), b.consts, b.t


def _new_sidecar(meta: Mapping[str, Any], consts: Mapping[str, Any], t: np.ndarray) -> dict:
    """The sidecar of a new log, keys in write order; ``sample_period_s`` defaults to t's median step."""
    entries = dict(meta, format=LOG_FORMAT, constant_inputs=dict(consts) or None)
    if entries["sample_period_s"] is None:
        if t.size < 2:
            raise TypeError("sample_period_s is needed when t has fewer than two samples")
        entries["sample_period_s"] = float(np.median(np.diff(t)))
    return {k: entries[k] for k in _WRITE_ORDER if entries[k] is not None}


def _csv_of(columns: Mapping[str, np.ndarray]) -> str:
    cells = {
        name: (
            [str(int(x)) for x in np.asarray(a, dtype=np.int64).tolist()]
            if name == "gimbal_angle_counts"
            else float_cells(a)
        )
        for name, a in columns.items()
    }
    return csv_text(cells)


def write_log(
    path,
    log: GimbalLog | None = None,
    /,
    *,
    t=None,
    theta=None,
    theta_counts=None,
    flywheel_speed_rpm=None,
    drive: Mapping[str, Any] | None = None,
    constant_inputs: Mapping[str, float] | None = None,
    gimbal_rate=None,
    reference_rate=None,
    sample_period_s: float | None = None,
    encoder_counts_per_rev: int | None = None,
    label: str | None = None,
    experiment: str | None = None,
    notes: str | None = None,
    synthetic: bool | None = None,
    true_params: Mapping[str, Any] | None = None,
    speed_loop: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    max_rate_rad_s: float = 100.0,
) -> GimbalLog:
    """Write ``NAME.csv`` + ``NAME.json`` of an "sgcmg-log/1" log and return the log.

    Either pass a loaded :class:`GimbalLog` (its columns and sidecar are reproduced; metadata keywords
    override sidecar entries), or the arrays (each shape (n,)).  Keywords left as None are omitted from
    the sidecar.

    Floats are written with ``repr`` (shortest exact round trip), counts as integers.  The content is
    validated with the loader's checks (all but ``min_samples``) before anything is written; an
    existing file is never replaced unless ``overwrite=True``.  Both files are written atomically
    (``sgcmg_jax.atomic_write_text``).

    Args:
        path: the .csv, the .json or the stem.
        log: a loaded ``GimbalLog`` to write again (positional only; then no array arguments).
        t: sample times (s), shape (n,).
        theta: gimbal angle (rad); exactly one of ``theta`` or ``theta_counts``.
        theta_counts: integer encoder counts; needs ``encoder_counts_per_rev``.
        flywheel_speed_rpm: flywheel speed (rpm): array -> column, number -> constant input.
        drive: dict of ``drive_frequency_Hz`` (Hz), ``drive_voltage_V`` (V), ``drive_phase_rad`` (rad);
            short names ``frequency_Hz``... accepted; arrays -> columns, numbers -> constant inputs.
        constant_inputs: further inputs given once (numbers).
        gimbal_rate: logged gimbal rate (rad/s).
        reference_rate: gimbal-rate reference (rad/s).
        sample_period_s: sample period (s); default the median step of ``t``.
        encoder_counts_per_rev: encoder counts per revolution.
        label: the sidecar's label.
        experiment: the experiment's name.
        notes: free text.
        synthetic: whether the log is synthetic.
        true_params: the true parameters of a synthetic log ({name: value}).
        speed_loop: the speed loop's settings (``kp``, ``ki``, ``actuator``, ``reference_rad_s``).
        extra: further sidecar keys (``x_``-prefixed).
        overwrite: replace existing files (default False).
        max_rate_rad_s: largest plausible gimbal rate (rad/s, default 100), as for ``load_log``.

    Returns:
        The ``GimbalLog`` as written.

    Raises:
        LogError: the content fails the loader's checks (nothing is written).
        FileExistsError: a file exists and ``overwrite`` is False (nothing is written).
        TypeError: ``log`` is not a ``GimbalLog``, or is given together with array arguments.
    """
    cpath, jpath = resolve(path)
    # the metadata keywords, in the order a loaded log's sidecar gains the ones it lacks
    meta = dict(
        label=label,
        experiment=experiment,
        notes=notes,
        synthetic=synthetic,
        true_params=true_params,
        speed_loop=speed_loop,
        sample_period_s=sample_period_s,
        encoder_counts_per_rev=encoder_counts_per_rev,
    )
    data = dict(
        t=t,
        theta=theta,
        theta_counts=theta_counts,
        flywheel_speed_rpm=flywheel_speed_rpm,
        drive=drive,
        constant_inputs=constant_inputs,
        gimbal_rate=gimbal_rate,
        reference_rate=reference_rate,
    )
    if log is not None:
        if not isinstance(log, GimbalLog):
            raise TypeError(f"the second positional argument must be a GimbalLog, got {type(log).__name__}")
        given = [k for k, v in data.items() if v is not None]
        if given:
            raise TypeError(f"write_log got a GimbalLog and data arguments ({', '.join(given)}); pass one or the other")
        columns, sidecar = _columns_of_log(log), _sidecar_of_log(log, meta)
    else:
        columns, consts, t_arr = _columns_of_arrays(data, encoder_counts_per_rev)
        sidecar = _new_sidecar(meta, consts, t_arr)
    sidecar.update(extra or {})
    # JSON numbers, whatever NumPy scalar was passed (the key order stays)
    if sidecar.get("sample_period_s") is not None:
        sidecar["sample_period_s"] = _as_number("sample_period_s", sidecar["sample_period_s"])
    if sidecar.get("encoder_counts_per_rev") is not None:
        sidecar["encoder_counts_per_rev"] = int(sidecar["encoder_counts_per_rev"])

    ctext, jtext = _csv_of(columns), sidecar_text(sidecar, cpath)
    refuse_overwrite((cpath, jpath), overwrite, "write_log")
    result = checked_before_writing(
        lambda: _parse(
            cpath, ctext.encode("utf-8"), jpath, jtext.encode("utf-8"), min_samples=0, max_rate_rad_s=max_rate_rad_s
        ),
        "write_log",
    )
    write_pair(cpath, ctext, jpath, jtext)
    return result
