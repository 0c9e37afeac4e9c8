"""Validation of a fitted axis model on a held-out log: simulation errors, the benchmark's figures."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .models import AxisFitModel, FitModel


def _rel(pred, meas):
    return float(np.linalg.norm(pred - meas) / np.linalg.norm(meas))


def validate_axis(model: AxisFitModel | FitModel, params, log) -> dict:
    """Simulate ``log`` (its whole record, from its first sample) with ``params`` and compare.

    Returns the position RMS error (in the log's unit: m or rad), the relative errors
    ||y_sim - y|| / ||y|| of position, velocity (measured: the logged velocity, else the backward
    difference of the position) and, for a closed loop, force (gain x command); plus the arrays.
    The simulation is the fit's own (``model.predict``): the loop simulated for a closed-loop log,
    the logged input for an open-loop one.
    """
    if not isinstance(model, AxisFitModel):
        raise TypeError("validate_axis needs an AxisFitModel")
    from ._fit import FitOptions

    d = model.prepare(log, FitOptions())
    pred, ok = model.predict(params, d.inputs, jnp.asarray(d.ts), jnp.asarray(d.init), jnp.zeros(0),
                             options=FitOptions(), forward=False)
    if not bool(ok):
        raise RuntimeError(f"{log.path}: the validation simulation failed; check the parameters")
    t = np.asarray(d.ts)
    q = np.asarray(log.position)
    q_sim = np.asarray(pred["position"])
    v_meas = np.asarray(log.velocity) if log.velocity is not None else np.concatenate([[0.0], np.diff(q) / np.diff(t)])
    v_sim = np.concatenate([[float(d.init[1])], np.diff(q_sim) / np.diff(t)])
    out = dict(
        position_rms=float(np.sqrt(np.mean((q_sim - q) ** 2))),
        position_rel=_rel(q_sim, q),
        velocity_rel=_rel(v_sim, v_meas),
        t=t, position=q, position_sim=q_sim, velocity=v_meas, velocity_sim=v_sim,
    )
    if log.closed_loop:
        f = log.loop["gain"] * np.asarray(log.command)
        f_sim = np.asarray(pred["force"])
        out.update(force_rel=_rel(f_sim, f), force=f, force_sim=f_sim)
    return out
