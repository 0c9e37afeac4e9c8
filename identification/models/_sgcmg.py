"""The coupled SGCMG model (``sgcmg_jax``) as a fit plug-in: encoder angle of gimbal logs."""

from __future__ import annotations

import diffrax
import numpy as np

import sgcmg_jax as sj

from ._base import FitModel, LogData


class SGCMGFitModel(FitModel):
    """Fits ``sgcmg_jax.SGCMGParams`` leaves (dotted or short names) to ``sgcmg-log/1`` logs.

    Channel "angle": the encoder angle, its offset profiled out (its least-squares value is the
    mean misfit).  Nuisance: the flywheel phase at the first sample (one per log), started from a
    coarse grid.  The flywheel is taken to rock on its steady unbalance orbit at the first sample
    (it has been spinning) and the gimbal to start as the sidecar's ``x_experiment.initial`` says
    (at rest with the contact relaxed otherwise).
    """

    name = "sgcmg"
    default_free = ("friction.sigma0", "friction.sigma1", "friction.F_S", "friction.F_C", "friction.omega_s",
                    "bearing.preload")
    stages = ("increments", "levels")
    n_nuisance = 1
    ratio_pairs = {"friction.F_C": "friction.F_S"}
    suggestions = {
        "friction.F_S": "slip transients: speed steps and reversals (the stick-slip start), sampled faster than 1 kHz",
        "friction.F_C": "slip transients: reversals and steps to low drive voltage, sampled faster than 1 kHz",
        "friction.omega_s": "slip transients at several drive voltages (slip speeds across omega_s)",
        "friction.sigma0": "motor-off or constant-rate logs at several flywheel speeds (the stuck-contact resonance)",
        "friction.sigma1": "constant-rate logs near the contact resonance (flywheel speed sweep)",
        "bearing.preload": "logs at several flywheel speeds and gimbal rates (the stiffness depends on the load)",
    }

    def __init__(self, model: sj.SGCMGModel | None = None):
        self.model = sj.SGCMGModel() if model is None else model

    def default_base(self):
        return sj.paper_params()

    def resolve_name(self, name):
        return sj.resolve_name(name)

    def get_param(self, base, name):
        return sj.get_param(base, name)

    def set_params(self, base, values):
        return sj.set_params(base, values)

    def check_params(self, base):
        return sj.check_params(base)

    def params_to_dict(self, base):
        return sj.params_to_dict(base)

    def unit(self, name):
        return sj.PARAMETER_UNITS[name]

    def nuisance_names(self, data):
        return [f"phase[{i}]" for i in range(len(data))]

    def prepare(self, log, options) -> LogData:
        from .._experiment import experiment_from_log, initial_state_from_log

        y0 = np.asarray(initial_state_from_log(log))
        scale = float(log.encoder_resolution_rad) if log.encoder_resolution_rad else 1e-6
        return LogData(log=log, inputs=experiment_from_log(log), ts=np.asarray(log.t, np.float64),
                       targets={"angle": np.asarray(log.theta, np.float64)}, scales={"angle": scale},
                       init=np.array([y0[5], y0[6]]), label=log.label or str(log.path))

    def check_data(self, data, base):
        sj.check_inputs(data.inputs, base)

    def channels(self, kind):
        return [("angle", True)]

    def predict(self, params, inputs, ts, init, nuisance, *, options, forward):
        y0 = sj.steady_initial_state(params, inputs, t0=ts[0], gimbal_rate=init[0], xi=init[1], theta=0.0,
                                     spin_angle=nuisance[0], model=self.model)
        step = dict(rtol=options.rtol, atol=options.atol) if options.dt is None else dict(adaptive=False, dt0=options.dt)
        tr = sj.simulate(params, inputs, ts, y0=y0, model=self.model, max_steps=options.max_steps,
                         adjoint=diffrax.ForwardMode() if forward else diffrax.RecursiveCheckpointAdjoint(),
                         throw=False, **step)
        return {"angle": tr.theta}, tr.ok

    def nuisance_grid(self, options):
        return np.linspace(0, 2 * np.pi, options.phase_grid, endpoint=False)
