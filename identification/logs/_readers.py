"""Readers that turn public measured data sets into "axis-log/1" logs (docs/log_format.md).

* EMPS (Janot, Gautier and Brunot 2019, "Data set and reference models of EMPS", Nonlinear System
  Identification Benchmarks): a linear axis in a PD cascade position loop; ``DATA_EMPS.mat`` for
  estimation, ``DATA_EMPS_PULSES.mat`` for validation.
* HSM150 (GitHub malik-robert/HSM150-data, Data/Identification): a rotary servo driven open loop by
  torque steps, ``idf_<sign>_<torque>_<n>.mat``.

The ``.mat`` files are read with ``scipy.io.loadmat`` and never modified; the logs are written
atomically and an existing log is never replaced unless asked.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ._axislog import AxisLog, write_axis_log
from ._logio import LogError

EMPS_SOURCE = (
    "EMPS benchmark: A. Janot, M. Gautier, M. Brunot, 'Data set and reference models of EMPS', "
    "Nonlinear System Identification Benchmarks, 2019"
)
HSM150_SOURCE = "HSM150 servo, GitHub malik-robert/HSM150-data, folder Data/Identification"
EMPS_SATURATION_V = 10.0
# the loop law leaves this much of the command unexplained (rms, V) before we call it a disturbance
DISTURBANCE_RMS_V = 1.0


def _loadmat(path, needed):
    from scipy.io import loadmat  # lazy: only a .mat log needs scipy.io

    path = Path(path)
    if not path.is_file():
        raise LogError(path, "no such file", "pass the path of the .mat file of the data set")
    try:
        d = loadmat(path)
    except Exception as e:  # noqa: BLE001 - scipy raises several types for a bad file
        raise LogError(
            path, f"not a readable MATLAB file ({e})", "pass an original .mat file of the data set"
        ) from None
    missing = [k for k in needed if k not in d]
    if missing:
        raise LogError(
            path,
            f"the file lacks the variable(s) {missing}",
            f"pass a file of this data set (variables {', '.join(needed)})",
        )
    return d


def emps_to_log(
    mat_path, out_stem, *, role: str | None = None, disturbance: str | None = None, overwrite: bool = False
) -> AxisLog:
    """Convert an EMPS ``.mat`` file to an axis log ``out_stem.csv`` + ``.json``.

    Columns: time_s, position_m (qm), reference_m (qg), command_V (vir).  Sidecar: the loop
    (kp, kv, gain = gtau N/V, saturation 10 V).

    Args:
        mat_path: the EMPS ``.mat`` file.
        out_stem: the path stem of the log to write.
        role: the sidecar's ``role``; default "validation" for a file whose name holds "PULSES", else
            "estimation".
        disturbance: the sidecar's ``disturbance`` (default: decided from the data): "reconstructed"
            when the loop law u = kv (kp (qg - qm) - v) leaves more than 1 V rms of the logged command
            unexplained (the validation file's force pulses, which are in the logged command: they are
            not added again), else "none" (the estimation file: 0.05 V rms left).
        overwrite: replace existing files (default False).

    Returns:
        The written ``AxisLog`` (closed loop, linear axis).

    Raises:
        LogError: the file is missing or not a readable ``.mat`` file of the data set.
        FileExistsError: a file exists and ``overwrite`` is False.
    """
    d = _loadmat(mat_path, ("t", "qm", "qg", "vir", "gtau", "kp", "kv"))
    t = np.asarray(d["t"], np.float64).ravel()
    qm, qg, vir = (np.asarray(d[k], np.float64).ravel() for k in ("qm", "qg", "vir"))
    kp, kv, gtau = (float(np.asarray(d[k]).ravel()[0]) for k in ("kp", "kv", "gtau"))
    v = np.concatenate([[0.0], np.diff(qm) / np.diff(t)])
    unexplained = float(np.sqrt(np.mean((vir - kv * (kp * (qg - qm) - v)) ** 2)))
    if disturbance is None:
        disturbance = "reconstructed" if unexplained > DISTURBANCE_RMS_V else "none"
    name = Path(mat_path).stem
    dq = np.abs(np.diff(qm))
    res = float(np.min(dq[dq > 0])) if np.any(dq > 0) else None
    sidecar = dict(
        label=name,
        source=EMPS_SOURCE,
        role=role or ("validation" if "PULSES" in name.upper() else "estimation"),
        encoder_resolution=res,
        disturbance=disturbance,
        notes=(
            f"converted from {Path(mat_path).name}; force = gain * command; the loop law leaves "
            f"{unexplained:.3g} V rms of the logged command unexplained"
        ),
        initial={"velocity": 0.0},
    )
    return write_axis_log(
        out_stem,
        t=t - t[0],
        axis="linear",
        position=qm,
        reference=qg,
        command=vir,
        loop=dict(kp=kp, kv=kv, gain=gtau, saturation=EMPS_SATURATION_V),
        sample_period_s=float(np.median(np.diff(t))),
        sidecar=sidecar,
        overwrite=overwrite,
    )


HSM150_COLUMNS = (
    "time_s",
    "reference_rad",
    "position_rad",
    "velocity_rad_s",
    "input_torque_Nm",
    "measured_torque_Nm",
    "current_A",
)
HSM150_COUNTS_PER_REV = 10000


def hsm150_to_log(mat_path, out_stem, *, overwrite: bool = False) -> AxisLog:
    """Convert an HSM150 ``idf_*.mat`` file to an open-loop rotary axis log.

    Columns: time_s, position_rad, velocity_rad_s, torque_Nm (the *input* torque, the clean
    step the drive was commanded: the model input), and as extras x_measured_torque_Nm, x_current_A,
    x_reference_rad.  The catalogue values stored in the file (J, B, ...) go to the sidecar's
    ``catalogue``; they are a starting point, not the truth.

    Args:
        mat_path: the HSM150 ``idf_*.mat`` file.
        out_stem: the path stem of the log to write.
        overwrite: replace existing files (default False).

    Returns:
        The written ``AxisLog``.

    Raises:
        LogError: the file is missing, unreadable, or its ``data`` is not of shape (n, 7).
        FileExistsError: a file exists and ``overwrite`` is False.
    """
    d = _loadmat(mat_path, ("data",))
    data = np.asarray(d["data"], np.float64)
    if data.ndim != 2 or data.shape[1] != 7:
        raise LogError(
            mat_path,
            f"'data' has shape {data.shape}, expected (n, 7)",
            f"pass an HSM150 identification file (columns {', '.join(HSM150_COLUMNS)})",
        )
    t, ref, pos, vel, tin, tmeas, cur = data.T
    cat = {}
    for k, v in d.items():
        a = np.asarray(v) if not k.startswith("__") else None
        if a is not None and a.size == 1 and np.issubdtype(a.dtype, np.number):
            cat[k] = float(a.ravel()[0])
    name = Path(mat_path).stem
    sidecar = dict(
        label=name,
        source=HSM150_SOURCE,
        role="identification",
        encoder_resolution=2 * math.pi / HSM150_COUNTS_PER_REV,
        catalogue=cat,
        initial={"velocity": float(vel[0])},
        notes=f"converted from {Path(mat_path).name}; catalogue J in kg m^2, B in N m s/rad",
    )
    return write_axis_log(
        out_stem,
        t=t - t[0],
        axis="rotary",
        position=pos,
        velocity=vel,
        force=tin,
        extras=dict(x_measured_torque_Nm=tmeas, x_current_A=cur, x_reference_rad=ref),
        sample_period_s=float(np.median(np.diff(t))),
        sidecar=sidecar,
        overwrite=overwrite,
    )


def convert(kind: str, mat_path, out_stem, **kw) -> AxisLog:
    """``kind`` "emps" or "hsm150"."""
    if kind == "emps":
        return emps_to_log(mat_path, out_stem, **kw)
    if kind == "hsm150":
        return hsm150_to_log(mat_path, out_stem, **kw)
    raise ValueError(f"unknown data set {kind!r}: use 'emps' or 'hsm150'")


def default_stem(out_dir, mat_path) -> str:
    return os.path.join(out_dir, Path(mat_path).stem)
