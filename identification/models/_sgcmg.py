"""The coupled SGCMG model (``sgcmg_jax``) as a fit plug-in: encoder angle of gimbal logs."""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Any

import diffrax
import numpy as np

import sgcmg_jax as sj

from .._experiment import experiment_from_log, initial_state_from_log
from .._logs import GimbalLog
from ._base import FitModel, LogData


class SGCMGFitModel(FitModel):
    """Fits ``sgcmg_jax.SGCMGParams`` leaves (dotted or short names) to ``sgcmg-log/1`` logs.

    Channel "angle": the encoder angle (rad), its offset profiled out (its least-squares value is
    the mean misfit).  Nuisance: the flywheel phase at the first sample (rad, one per log), started
    from the best of ``phase_grid`` equally spaced values.  The flywheel is taken to rock on its
    steady unbalance orbit at the first sample (it has been spinning) and the gimbal to start as the
    sidecar's ``x_experiment.initial`` says (at rest with the contact relaxed otherwise).
    ``model``: the coupled model's options (``sgcmg_jax.SGCMGModel``).
    """

    name = "sgcmg"
    default_free = (
        "friction.sigma0",
        "friction.sigma1",
        "friction.F_S",
        "friction.F_C",
        "friction.omega_s",
        "bearing.preload",
    )
    stages = ("increments", "levels")
    n_nuisance = 1
    ratio_pairs = MappingProxyType({"friction.F_C": "friction.F_S"})
    constant_steps = True
    suggestions = MappingProxyType(
        {
            "friction.F_S": "slip transients: speed steps and reversals (the stick-slip start), "
            "sampled faster than 1 kHz",
            "friction.F_C": "slip transients: reversals and steps to low drive voltage, sampled faster than 1 kHz",
            "friction.omega_s": "slip transients at several drive voltages (slip speeds across omega_s)",
            "friction.sigma0": "motor-off or constant-rate logs at several flywheel speeds "
            "(the stuck-contact resonance)",
            "friction.sigma1": "constant-rate logs near the contact resonance (flywheel speed sweep)",
            "bearing.preload": "logs at several flywheel speeds and gimbal rates (the stiffness depends on the load)",
        }
    )

    def __init__(self, model: sj.SGCMGModel | None = None, *, phase_grid: int = 8):
        if not isinstance(phase_grid, int) or phase_grid < 1:
            raise ValueError(f"phase_grid = {phase_grid!r}: must be a whole number >= 1")
        self.model = sj.SGCMGModel() if model is None else model
        self.phase_grid = phase_grid

    def default_base(self):
        return sj.paper_params()

    def nuisance_names(self, data):
        return [f"phase[{i}]" for i in range(len(data))]

    def nuisance_document(self, data, values):
        return {
            d.log.label or str(d.log.path): dict(flywheel_phase_rad=float(values[i] % (2 * np.pi)))
            for i, d in enumerate(data)
        }

    def report_entries(self, residual_std, scales):
        return {"residual_std_rad": residual_std * scales["angle"]}  # its one channel is the angle

    def prepare(self, log, options) -> LogData:
        if not isinstance(log, GimbalLog):
            raise ValueError(
                f"{getattr(log, 'path', log)}: not a gimbal (sgcmg-log/1) log. Fix: fit axis logs "
                "with AxisFitModel (identification.model_for_logs picks it)"
            )
        y0 = np.asarray(initial_state_from_log(log))
        scale = float(log.encoder_resolution_rad) if log.encoder_resolution_rad else 1e-6
        return LogData(
            log=log,
            inputs=experiment_from_log(log),
            ts=np.asarray(log.t, np.float64),
            targets={"angle": np.asarray(log.theta, np.float64)},
            scales={"angle": scale},
            init=np.array([y0[5], y0[6]]),
            label=log.label or str(log.path),
        )

    def check_data(self, data, base):
        sj.check_inputs(data.inputs, base)

    def channels(self, kind):
        return [("angle", True)]

    def predict(self, params, inputs, ts, init, nuisance, *, options, forward):
        y0 = sj.steady_initial_state(
            params,
            inputs,
            t0=ts[0],
            gimbal_rate=init[0],
            xi=init[1],
            theta=0.0,
            spin_angle=nuisance[0],
            model=self.model,
        )
        s = self.solver_settings(options)
        step: dict[str, Any] = (
            dict(rtol=s["rtol"], atol=s["atol"]) if s["dt"] is None else dict(adaptive=False, dt0=s["dt"])
        )
        tr = sj.simulate(
            params,
            inputs,
            ts,
            y0=y0,
            model=self.model,
            max_steps=s["max_steps"],
            adjoint=diffrax.ForwardMode() if forward else diffrax.RecursiveCheckpointAdjoint(),
            throw=False,
            **step,
        )
        return {"angle": tr.theta}, tr.ok

    def nuisance_grid(self):
        return np.linspace(0, 2 * math.pi, self.phase_grid, endpoint=False)
