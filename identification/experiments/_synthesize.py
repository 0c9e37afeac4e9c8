"""Synthetic encoder logs: simulate an experiment with ``sgcmg_jax`` and measure it like the bench does.

``synthesize(params, experiment, out_stem)`` simulates the experiment description
(``identification.experiments._experiment``) with ``sgcmg_jax.simulate`` at the sample times and writes a
"sgcmg-log/1" log (``write_log``) whose sidecar says ``"synthetic": true`` and carries the true
parameters, the full description (``x_experiment``) and the seed.  The measurement model:

* encoder reading = theta + mount_gain * m + angle noise, quantized to the nearest count
  (``round``, so that counts * 2 pi / counts_per_rev is within half a count of the reading);
* m: the flexible mount (optional), m'' + 2 zeta w_m m' + w_m^2 m = theta'' (the gimbal angular
  acceleration), w_m = 2 pi mount_resonance_Hz, m(0) = m'(0) = 0; see ``mount_response``;
* the flywheel speed column is the rippled speed as the hall sensor reports it, rounded to 0.1 rpm.

Everything is seeded (``numpy.random.default_rng(seed)``) and deterministic: the same call writes the
same bytes (on the same platform and package versions).  Uses only ``sgcmg_jax``'s public API.
"""

from __future__ import annotations

import importlib.metadata
import math
import os
from typing import Any

import numpy as np

import sgcmg_jax as sj

from ..logs._gimballog import GimbalLog, write_log
from ._experiment import (
    _as_desc,
    _inputs,
    _spec_at,
    experiment_initial_state,
    experiment_times,
    parse_experiment,
    true_flywheel_speed,
)
from ._mount import MOUNT_OVERSAMPLE, MountParams, check_uniform, mount_reading, oversampled_times
from ._mount import mount_response as _mount_response_jax

__all__ = ["synthesize", "mount_response", "MOUNT_OVERSAMPLE", "HALL_RESOLUTION_RPM"]

HALL_RESOLUTION_RPM = 0.1
# Solver budget: the rocking modes near 1 kHz take ~35k steps per simulated second.
STEPS_PER_SECOND = 200_000


def mount_response(t, theta, omega, resonance_Hz: float, damping_ratio: float) -> np.ndarray:
    """Response m(t_k) (rad) of the flexible mount to the gimbal motion, exact for a cubic-Hermite theta.

    m'' + 2 zeta w m' + w^2 m = theta'', w = 2 pi ``resonance_Hz``, zeta = ``damping_ratio``,
    m(t_0) = 0: ``identification.experiments._mount.mount_response`` (the fit's mount model) on NumPy arrays, with
    the time stamps checked to be uniform.

    Args:
        t: uniformly spaced sample times (s), shape (n,).
        theta: the gimbal angle (rad) at ``t``, shape (n,).
        omega: the gimbal rate (rad/s) at ``t``, shape (n,).
        resonance_Hz: the mount's resonance frequency (Hz).
        damping_ratio: its damping ratio (dimensionless).

    Returns:
        m (rad), shape (n,).

    Raises:
        ValueError: the time stamps are not uniform.
    """
    check_uniform(t, "mount_response")
    return np.asarray(_mount_response_jax(t, theta, omega, float(resonance_Hz), float(damping_ratio)))


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover
        return "unknown"


def _varies(a: np.ndarray) -> bool:
    return bool(np.any(a != a[0]))


def synthesize(
    params: sj.SGCMGParams | None,
    experiment_desc: Any,
    out_stem,
    *,
    overwrite: bool = False,
    seed: int | None = None,
) -> GimbalLog:
    """Simulate an experiment and write its synthetic log ``out_stem.csv`` + ``out_stem.json``.

    Args:
        params: the true parameters (``None``: ``sgcmg_jax.paper_params()``).
        experiment_desc: an experiment description (dict, see ``docs/experiments.md``) or its file path.
        out_stem: the path stem of the log to write.
        overwrite: replace existing files (default False: ``FileExistsError``, nothing written).
        seed: overrides ``measurement.seed`` (and is what the sidecar records); default None.

    Returns:
        The written ``GimbalLog``.

    Raises:
        ExperimentError: a bad description.
        sgcmg_jax.SimulationError: the simulation fails (with the solver's message).
        FileExistsError: a file exists and ``overwrite`` is False.
    """
    params = sj.paper_params() if params is None else params
    desc = _as_desc(experiment_desc)
    if seed is not None:
        desc["measurement"]["seed"] = seed
        desc = parse_experiment(desc)
    meas = desc["measurement"]
    seed = meas["seed"]
    rng = np.random.default_rng(seed)

    t = experiment_times(desc)
    speed = true_flywheel_speed(desc, rng)  # first draws of rng (None without ripple)
    inputs = _inputs(desc, speed)
    # The flywheel has been spinning long before the log starts: its rocking sits on the steady
    # unbalance orbit (no artificial whirl transient); the gimbal starts as the description says.
    y_rest = np.asarray(experiment_initial_state(desc))
    y0 = sj.steady_initial_state(params, inputs, gimbal_rate=y_rest[5], xi=y_rest[6], spin_angle=y_rest[7])

    mount = meas["mount_resonance_Hz"] is not None and meas["mount_gain"] > 0.0
    k = MOUNT_OVERSAMPLE if mount else 1
    ts_sim = oversampled_times(t, k) if mount else t
    max_steps = max(sj.DEFAULT_MAX_STEPS, int(math.ceil(STEPS_PER_SECOND * desc["duration_s"])))
    try:
        traj = sj.simulate(params, inputs, ts_sim, y0=y0, max_steps=max_steps)
    except sj.SimulationError as exc:
        raise sj.SimulationError(f"synthesize {desc['label']!r}: the simulation failed: {exc}") from exc
    counts = _encoder_counts(traj, ts_sim, t.size, k, meas, mount, rng)
    fly, drive, speed_loop, reference = _logged_inputs(desc, t, speed)
    out_stem = os.fspath(out_stem)
    return write_log(
        out_stem,
        t=t,
        theta_counts=counts,
        encoder_counts_per_rev=meas["encoder_counts_per_rev"],
        flywheel_speed_rpm=fly,
        drive=drive,
        reference_rate=reference,
        sample_period_s=desc["sample_period_s"],
        label=desc["label"],
        experiment=desc["experiment"],
        notes=_notes(mount),
        synthetic=True,
        true_params=sj.params_to_dict(params),
        speed_loop=speed_loop,
        extra={"x_experiment": desc, "x_seed": seed, "x_generator": _generator(traj, max_steps, k)},
        overwrite=overwrite,
    )


def _encoder_counts(traj, ts_sim, n: int, k: int, meas: dict, mount: bool, rng) -> np.ndarray:
    """The encoder's integer counts at the ``n`` sample times (every ``k``-th of the simulated
    times ``ts_sim``): the gimbal angle, plus with ``mount`` the flexible mount's response (the
    fit's mount model, ``SGCMGFitModel(mount=True)``, calls the same function), plus white angle
    noise (the next ``n`` draws of ``rng``), rounded to the nearest count of
    ``meas["encoder_counts_per_rev"]``."""
    theta_sim = np.asarray(traj.theta, np.float64)
    theta = theta_sim[::k]
    reading = theta.copy()
    if mount:
        mp = MountParams(meas["mount_resonance_Hz"], meas["mount_damping_ratio"], meas["mount_gain"])
        reading = np.asarray(mount_reading(ts_sim, theta_sim, np.asarray(traj.omega, np.float64), mp, k))
    reading = reading + meas["angle_noise_rad"] * rng.standard_normal(n)
    cpr = meas["encoder_counts_per_rev"]
    return np.rint(reading / (2 * math.pi / cpr)).astype(np.int64)


def _logged_inputs(desc: dict, t: np.ndarray, speed: np.ndarray | None):
    """``(flywheel speed, drive, speed_loop, reference)`` as logged: what varies is a column, what is
    constant a float (it goes to ``constant_inputs``); the speed as the hall sensor reports it,
    rounded to ``HALL_RESOLUTION_RPM``; the reference rate only where it varies."""
    if speed is None:
        nominal = _spec_at(desc["flywheel_speed_rpm"], t)
        fly = np.round(nominal, 1) if _varies(nominal) else float(nominal[0])
    else:
        fly = np.round(speed, 1)
    drive = {}
    for key, spec in desc["drive"].items():
        v = _spec_at(spec, t)
        drive[key] = v if _varies(v) else float(v[0])
    speed_loop = None
    reference = None
    if desc["speed_loop"] is not None:
        sl = desc["speed_loop"]
        speed_loop = dict(sl)
        ref = _spec_at(sl["reference_rad_s"], t)
        if _varies(ref):
            reference = ref
    return fly, drive, speed_loop, reference


def _generator(traj, max_steps: int, k: int) -> dict[str, Any]:
    """The sidecar's ``x_generator``: program, package versions, solver settings and steps taken,
    quantization, hall resolution and the mount's oversampling ``k``."""
    return {
        "program": "identification.synthesize",
        "versions": {
            "sgcmg_jax": sj.__version__,
            "jax": _version("jax"),
            "diffrax": _version("diffrax"),
            "numpy": np.__version__,
        },
        "solver": {
            "name": type(sj.default_solver()).__name__,
            "rtol": sj.DEFAULT_RTOL,
            "atol": sj.DEFAULT_ATOL,
            "max_steps": max_steps,
            "num_steps": int(traj.num_steps),
        },
        "quantization": "round (nearest count)",
        "hall_resolution_rpm": HALL_RESOLUTION_RPM,
        "mount_oversample": k,
    }


def _notes(mount: bool) -> str:
    """The sidecar's ``notes``: that the log is synthetic, and its measurement model."""
    return (
        "SYNTHETIC: simulated with sgcmg_jax and measured by identification.synthesize "
        "(encoder quantization, white angle noise, BLDC speed ripple"
        + (", flexible mount" if mount else "")
        + "); not a bench measurement."
    )
