"""The coupled SGCMG model (``sgcmg_jax``) as a fit plug-in: encoder angle of gimbal logs."""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import MappingProxyType
from typing import Any, NamedTuple

import diffrax
import numpy as np

import sgcmg_jax as sj

from .._errors import FitSpecError
from ..experiments._experiment import _as_desc, experiment_from_log, initial_state_from_log
from ..experiments._mount import MOUNT_OVERSAMPLE, MountParams, check_uniform, mount_reading, oversampled_times
from ..logs._gimballog import GimbalLog
from ._base import FitModel, LogData

# the mount's parameters as the fit names them (SI units: Hz, 1, 1); also accepted: the experiment
# description's measurement names (mount_resonance_Hz, ...)
MOUNT_NAMES = MappingProxyType({"mount.resonance_Hz": "Hz", "mount.damping_ratio": "1", "mount.gain": "1"})


class MountedParams(NamedTuple):
    """The parameters of a fit with the mount model: the gimbal's and the stand's."""

    physics: sj.SGCMGParams
    mount: MountParams


class SGCMGFitModel(FitModel):
    """Fits ``sgcmg_jax.SGCMGParams`` leaves (dotted or short names) to ``sgcmg-log/1`` logs.

    Channel "angle": the encoder angle (rad), its offset profiled out (its least-squares value is
    the mean misfit).  Nuisance: the flywheel phase at the first sample (rad, one per log), started
    from the best of ``phase_grid`` equally spaced values.  The flywheel is taken to rock on its
    steady unbalance orbit at the first sample (it has been spinning) and the gimbal to start as the
    sidecar's ``x_experiment.initial`` says (at rest with the contact relaxed otherwise).

    With ``mount=True`` the encoder reads the gimbal through the stand's flexible mount
    (``identification.experiments._mount``: reading = theta + g m, m'' + 2 zeta w m' + w^2 m = theta''), the
    synthesizer's measurement model, simulated on a grid ``mount_oversample`` times finer than the
    samples.  Its parameters ``mount.resonance_Hz``, ``mount.damping_ratio``, ``mount.gain`` (the
    attribute ``mount_names``; ``()`` without the mount) are shared by all logs, freed by default
    next to the gimbal's and started at ``mount_start``.  A parameter PyTree of this model is then a
    ``MountedParams``; a plain ``SGCMGParams`` given as base gets ``mount_start``.

    Args:
        model: the coupled model's options (``sgcmg_jax.SGCMGModel``; default ``SGCMGModel()``).
        phase_grid: the number of equally spaced start values of each log's flywheel phase (default 8).
        mount: fit the flexible mount too (default False).
        mount_start: the mount's start, a ``MountParams`` or a dict of its fields (default the paper's
            stand: 66 Hz, 0.05, 0.1; a start near the resonance the diagnostics found avoids the local
            minima of a frequency fit).
        mount_oversample: the mount's simulation grid is this many times finer than the samples
            (default 10).
        tolerance_scale: the solver's per-component tolerance scale (``sgcmg_jax.simulate``'s
            ``tolerance_scale``; default ``sgcmg_jax.GIMBAL_TOLERANCE_SCALE``: the rocking held 100x
            looser than ``STATE_SCALE``, half the steps of every solve, the simulated angle and the
            Jacobian as accurate; ``sgcmg_jax.STATE_SCALE`` restores the simulation default).
        forward_adjoint: how the forward-mode Jacobian differentiates each solve: ``None`` (default)
            ``diffrax.ForwardMode()``, the tangents on the state's steps; or
            ``sgcmg_jax.ErrorControlledForward()``, the state and the columns as one system under
            one error norm (columns within 1e-3 of converged from rtol 1e-7,
            ``benchmarks/results/sensitivity_tolerance.json``).

    Raises:
        ValueError: ``phase_grid`` or ``mount_oversample`` not a whole number >= 1, a
            ``tolerance_scale`` that is not 9 positive numbers, or a ``forward_adjoint`` that is not
            forward mode.
        FitSpecError: unknown ``mount_start`` fields, or a ``mount_start`` out of range.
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

    def __init__(
        self,
        model: sj.SGCMGModel | None = None,
        *,
        phase_grid: int = 8,
        mount: bool = False,
        mount_start: MountParams | dict | None = None,
        mount_oversample: int = MOUNT_OVERSAMPLE,
        tolerance_scale: Sequence[float] = sj.GIMBAL_TOLERANCE_SCALE,
        forward_adjoint: diffrax.AbstractAdjoint | None = None,
    ):
        if not isinstance(phase_grid, int) or phase_grid < 1:
            raise ValueError(f"phase_grid = {phase_grid!r}: must be a whole number >= 1")
        if not isinstance(mount_oversample, int) or mount_oversample < 1:
            raise ValueError(f"mount_oversample = {mount_oversample!r}: must be a whole number >= 1")
        self.tolerance_scale = sj.check_tolerance_scale(tolerance_scale)
        # how the forward-mode Jacobian differentiates the solve (issue 28.3)
        self.forward_adjoint = diffrax.ForwardMode() if forward_adjoint is None else forward_adjoint
        if not isinstance(self.forward_adjoint, diffrax.ForwardMode):
            raise ValueError(
                f"forward_adjoint = {forward_adjoint!r}: must be forward mode "
                "(diffrax.ForwardMode() or sgcmg_jax.ErrorControlledForward())"
            )
        self.model = sj.SGCMGModel() if model is None else model
        self.phase_grid = phase_grid
        self.mount = bool(mount)
        self.mount_oversample = mount_oversample
        start = mount_start._asdict() if isinstance(mount_start, MountParams) else dict(mount_start or {})
        unknown = set(start) - set(MountParams._fields)
        if unknown:
            raise FitSpecError(f"mount_start {sorted(unknown)}: unknown; use {list(MountParams._fields)}")
        self.mount_start = _checked_mount(MountParams(**{k: float(v) for k, v in start.items()}))
        # the mount's parameter names, () without the mount (a caller frees or holds them by name)
        self.mount_names: tuple[str, ...] = tuple(MOUNT_NAMES) if self.mount else ()
        if self.mount:
            self.default_free = type(self).default_free + self.mount_names

    def default_base(self):
        return sj.paper_params()

    def value_source(self, name: str, *, start: bool = True) -> str:
        # start_params is default_base here: both are the paper's set, the mount's start beside it
        if self._mount_name(name) is not None:
            return "the mount's start (mount_start)"
        return "the paper's Table 1 (paper_params)"

    # -- the mount's parameters beside the gimbal's (mount=True) ------------------------------
    def _split(self, base) -> tuple[Any, MountParams]:
        if isinstance(base, MountedParams):
            return base.physics, base.mount
        return base, self.mount_start

    def _mount_name(self, name: str) -> str | None:
        """The canonical mount name of ``name`` ("mount.gain" for "mount.gain" or "mount_gain"),
        or None when it names no mount parameter (or the mount is off)."""
        if self.mount:
            for prefix in ("mount.", "mount_"):
                if name.startswith(prefix) and name[len(prefix) :] in MountParams._fields:
                    return "mount." + name[len(prefix) :]
        return None

    def resolve_name(self, name: str) -> str:
        return self._mount_name(name) or super().resolve_name(name)

    def get_param(self, base, name: str):
        m = self._mount_name(name)
        if m is None:
            return super().get_param(self._split(base)[0], name)
        return getattr(self._split(base)[1], m[len("mount.") :])

    def set_params(self, base, values):
        physics, mount = self._split(base)
        phys, mnt = {}, {}
        for k, v in values.items():
            m = self._mount_name(k)
            if m is None:
                phys[k] = v
            else:
                mnt[m[len("mount.") :]] = v
        physics = sj.set_params(physics, phys) if phys else physics
        return MountedParams(physics, mount._replace(**mnt)) if self.mount else physics

    def check_params(self, base):
        physics, mount = self._split(base)
        physics = sj.check_params(physics)
        return MountedParams(physics, _checked_mount(mount)) if self.mount else physics

    def params_to_dict(self, base) -> dict[str, float]:
        physics, mount = self._split(base)
        out = sj.params_to_dict(physics)
        if self.mount:
            out.update({f"mount.{k}": float(v) for k, v in mount._asdict().items()})
        return out

    def unit(self, name: str) -> str:
        m = self._mount_name(name)
        return MOUNT_NAMES[m] if m is not None else super().unit(name)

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
        physics, mount = self._split(base)
        sj.check_inputs(data.inputs, physics)
        if self.mount:
            try:
                check_uniform(data.ts, str(data.log.path))
            except ValueError as exc:
                raise FitSpecError(str(exc)) from None
            nyquist = 0.5 / float(data.ts[1] - data.ts[0])
            if not float(mount.resonance_Hz) < nyquist:
                raise FitSpecError(
                    f"mount.resonance_Hz = {float(mount.resonance_Hz)} Hz is not below the Nyquist frequency "
                    f"{nyquist:g} Hz of {data.log.path}. Fix: start the mount below it (--mount HZ)"
                )

    def channels(self, kind):
        return [("angle", True)]

    def channel_unit(self, channel, data):
        return "rad"  # the gimbal angle (GimbalLog.theta), whatever the encoder

    def predict(self, params, inputs, ts, init, nuisance, *, options, forward):
        params, mount = self._split(params)
        k = self.mount_oversample if self.mount else 1
        ts_sim = oversampled_times(ts, k) if k > 1 else ts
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
            dict(rtol=s["rtol"], atol=s["atol"], tolerance_scale=self.tolerance_scale)
            if s["dt"] is None
            else dict(adaptive=False, dt0=s["dt"])
        )
        tr = sj.simulate(
            params,
            inputs,
            ts_sim,
            y0=y0,
            model=self.model,
            max_steps=s["max_steps"],
            adjoint=self.forward_adjoint if forward else None,  # None: simulate's reverse_adjoint
            throw=False,
            **step,
        )
        if not self.mount:
            return {"angle": tr.theta}, tr.ok
        return {"angle": mount_reading(ts_sim, tr.theta, tr.omega, mount, k)}, tr.ok

    def resonance_advice(self, frequency_Hz: float) -> str:
        """What to do about an unexplained residual line (the fit's diagnostics print it)."""
        if self.mount:
            return (
                "the mount model does not explain it: start the mount there (--mount "
                f"{frequency_Hz:.1f}), or exclude the band"
            )
        return f"fit with the mount model (sgcmg fit --mount {frequency_Hz:.1f}), or exclude the band"

    def measurement_noise(self, data):
        """The encoder angle's white-noise SD (rad) of ``data``'s log: ``log_sigma``."""
        return log_sigma(data.log)

    def nuisance_grid(self):
        return np.linspace(0, 2 * math.pi, self.phase_grid, endpoint=False)


def measurement_sigma(desc) -> float:
    """The white-noise standard deviation (rad) of one encoder sample of an experiment:
    sqrt(angle_noise_rad^2 + q^2 / 12), q = 2 pi / encoder_counts_per_rev (quantisation as uniform
    noise, see the module docstring).

    Args:
        desc: an experiment description (``docs/experiments.md``): a dict or the path of its JSON
            file.

    Returns:
        s (rad), the standard deviation of one sample's measurement error.

    Raises:
        ExperimentError: a description that is not valid (naming the key and the fix).
    """
    m = _as_desc(desc)["measurement"]
    q = 2 * math.pi / m["encoder_counts_per_rev"]
    return math.sqrt(m["angle_noise_rad"] ** 2 + q * q / 12.0)


def log_sigma(log) -> float:
    """The white-noise SD (rad) of a gimbal log's samples: ``measurement_sigma`` of its
    ``x_experiment`` when it is synthetic (of the description itself for ``planned_data``), else
    its encoder's quantisation alone (q / sqrt(12), a lower bound: a real encoder has noise
    besides)."""
    if isinstance(log, dict) and "measurement" in log:  # a planned experiment (planned_data)
        return measurement_sigma(log)
    meta = getattr(log, "metadata", None)
    desc = meta.get("x_experiment") if isinstance(meta, dict) else None
    if isinstance(desc, dict):
        return measurement_sigma(desc)
    q = float(getattr(log, "encoder_resolution_rad", None) or 0.0)
    return q / math.sqrt(12.0)


def _checked_mount(m: MountParams) -> MountParams:
    """The mount's values, checked where they are concrete (a traced value passes)."""
    for name, v in m._asdict().items():
        if isinstance(v, (int, float, np.floating)) and not (math.isfinite(v) and v > 0):
            raise FitSpecError(f"mount.{name} = {v!r}: must be a positive number")
    return m
