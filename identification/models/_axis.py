"""The one-degree-of-freedom friction axis (``sgcmg_jax.simulate_axis``) as a fit plug-in.

Two ways to fit an axis log, chosen by the log itself:

* **open loop** (a force/torque input was logged, e.g. HSM150's torque steps): the axis is simulated
  from the logged input and the residuals are the position *increments* (sample-to-sample
  differences, i.e. velocity times the period).  The velocity dynamics are asymptotically stable
  (viscous friction), so the simulated increments do not drift even where the integrated
  position would.
* **closed loop** (a position loop drove the axis, e.g. EMPS): the known loop is simulated with the
  axis (``sgcmg_jax.PDLoop``), driven by the logged reference (and, where the sidecar says
  ``"disturbance": "reconstructed"``, by the part of the logged command the loop law does not
  explain: EMPS's test pulses).  The loop holds the simulated position on the reference, so
  nothing drifts, and the simulated command is compared with the logged one: residuals are the
  force (gain x command) and the position, the position weighted by the loop's stiffness
  kp kv gain so that a position misfit counts as the force it would command.  The loop is
  simulated either continuously (``loop="continuous"``: ``sgcmg_jax.PDLoop``, the loop law on the
  true state) or as the bench's digital controller runs it (``loop="sampled"``:
  ``sgcmg_jax.SampledPDLoop``, sampled at the log's rate with the command held between samples,
  its velocity estimated from the sampled positions by ``velocity``, optionally delayed).
"""

from __future__ import annotations

from types import MappingProxyType

import diffrax
import jax.numpy as jnp
import numpy as np

import sgcmg_jax as sj

from .._errors import FitSpecError
from .._idim import IdimSettings, idim_force, idim_ls
from .._options import FitOptions
from ..logs._axislog import AxisLog
from ._base import FitModel, LogData

FREE = {
    "none": ("inertia", "offset"),
    "coulomb": ("inertia", "viscous", "F_C", "offset"),
    "stribeck": ("inertia", "viscous", "F_C", "F_S", "v_s", "offset"),
    "lugre": ("inertia", "viscous", "F_C", "F_S", "v_s", "sigma0", "sigma1", "offset"),
}
# the force/command quantum in which residuals are counted: 0.01 of the loop's command unit
COMMAND_SCALE = 0.01
AXIS_LOOPS = ("continuous", "sampled")


class AxisFitModel(FitModel):
    """Fits ``sgcmg_jax.AxisParams`` (names: inertia, viscous, F_C, F_S, v_s, sigma0, sigma1, offset)
    to "axis-log/1" logs.

    Args:
        friction: "none" (the no-friction baseline), "coulomb" (default: the EMPS benchmark's class),
            "stribeck" or "lugre".
        closed_loop: the logs are closed-loop records (the loop is simulated; default False).
        loop: how a closed loop is simulated: "continuous" (default; the loop law evaluated on the
            true state) or "sampled" (the controller samples at the log's times, holds its command
            over the period and uses ``velocity``'s estimate; ``sgcmg_jax.SampledPDLoop``).
        velocity: the sampled controller's velocity estimate, a name of
            ``sgcmg_jax.VELOCITY_ESTIMATORS`` ("central2", default: (q_k - q_{k-2}) / 2h, the EMPS
            bench's; "backward", "filtered", "true") or an ``sgcmg_jax.AbstractVelocityEstimator``.
        delay_samples: the sampled controller's computation delay in samples (default 0).
        substeps: the sampled loop's integration of each sample interval: None (default: adaptive
            to ``rtol``/``atol``) or a whole number of fixed Tsit5 steps.
        rtol: the solver's relative tolerance where ``FitOptions.rtol`` is None (default 1e-7).
        atol: its absolute tolerance where ``FitOptions.atol`` is None (default 1e-9).
        max_steps: its step budget where ``FitOptions.max_steps`` is None (default 1 000 000).

    Raises:
        ValueError: an unknown friction law, loop or velocity estimator; a sampled loop for
            open-loop logs; a negative ``delay_samples``.
    """

    name = "axis"
    signed = frozenset({"offset"})
    validates = True
    suggestions = MappingProxyType(
        {
            "inertia": "accelerations: steps or reversals of the input with fast transients",
            "viscous": "runs at several constant speeds (the steady force-speed line)",
            "F_C": "runs at several speeds in both directions (the line's intercept and its jump at v = 0)",
            "offset": "runs in both directions (Coulomb friction is odd in v, the offset is not)",
            "F_S": "starts from rest and slow reversals (breakaway)",
            "v_s": "slow motion across the Stribeck range, |v| ~ v_s",
            "sigma0": "presliding: small oscillations below breakaway, sampled fast",
            "sigma1": "presliding damping: small oscillations below breakaway",
        }
    )

    def __init__(
        self,
        friction: str = "coulomb",
        closed_loop: bool = False,
        rtol: float = 1e-7,
        atol: float = 1e-9,
        max_steps: int = 1_000_000,
        *,
        loop: str = "continuous",
        velocity: str | sj.AbstractVelocityEstimator = "central2",
        delay_samples: int = 0,
        substeps: int | None = None,
    ):
        if friction not in sj.AXIS_FRICTION:
            raise ValueError(f"friction={friction!r}: use one of {sj.AXIS_FRICTION}")
        if loop not in AXIS_LOOPS:
            raise ValueError(f"loop={loop!r}: use one of {AXIS_LOOPS}")
        if loop == "sampled" and not closed_loop:
            raise ValueError("loop='sampled' simulates a control loop: the logs are open-loop. Fix: drop it")
        est = sj.velocity_estimator(velocity) if isinstance(velocity, str) else velocity
        # built once here so that a bad estimator or delay fails before any log is read
        sj.SampledPDLoop(kp=1.0, kv=1.0, gain=1.0, velocity=est, delay_samples=delay_samples)
        if substeps is not None and (int(substeps) != substeps or substeps < 1):
            raise ValueError(f"substeps={substeps}: a whole number of solver steps per sample >= 1, or None")
        self.friction = friction
        self.closed_loop = closed_loop
        self.loop = loop
        self.velocity = est
        self.delay_samples = int(delay_samples)
        self.substeps = substeps
        self.model = sj.AxisModel(friction)
        self.default_free = FREE[friction]
        self.stages = ("levels",) if closed_loop else ("increments",)
        self.ratio_pairs = MappingProxyType({"F_C": "F_S"} if friction in ("stribeck", "lugre") else {})
        # used where FitOptions leaves them None (simulate_axis's own defaults)
        self.solver_defaults = MappingProxyType(dict(rtol=rtol, atol=atol, max_steps=max_steps))

    # -- parameters ------------------------------------------------------------------------
    def default_base(self):
        return sj.AxisParams()

    def check_params(self, base):
        return sj.check_params(base, self.model.friction.name)

    def base_from_file(self, path):
        # checked with this plug-in's friction law: F_S matters only with a Stribeck term
        return sj.load_params(path, sj.AxisParams(), friction=self.friction)

    def value_source(self, name: str, *, start: bool = True) -> str:
        # initial_guess sets every leaf of AxisParams
        return "the IDIM-LS start from the logs (start_params)" if start else "AxisParams' default"

    def start_params(self, logs, options):
        return self.initial_guess([self.prepare(lg, options) for lg in logs])

    def initial_guess(self, datas) -> sj.AxisParams:
        """A start from the EMPS benchmark's own estimator, IDIM-LS (``identification._idim``:
        F = M a + F_v v + F_C sgn(v) + F_0 by least squares on Butterworth-filtered, differentiated,
        decimated data); logs too short for its filters fall back to unfiltered central differences.
        Only the start: the fit proper is output error, which needs no derivative of noisy data."""
        logs = [d.log for d in datas]
        # end_border=None: records that end moving (HSM150) lose the filter's end transient, which
        # pulls the inertia down (docs/real_data.md, "HSM150's inertia"); the benchmark's EMPS M moves 0.007 kg
        try:  # one direction only (HSM150's single records): F_C and F_0 shared, minimum norm
            m, fv, fc, f0 = idim_ls(logs, IdimSettings(end_border=None), rank_tolerant=True, check_cutoff=False).values
        except FitSpecError:  # a log shorter than the filters' edges
            short = IdimSettings(decimation=1, border=2)
            m, fv, fc, f0 = idim_ls(logs, short, rank_tolerant=True, check_cutoff=False).values
        b = np.concatenate([idim_force(lg) for lg in logs])
        # the fastest speed sets the sgn smoothing width eps_v (1e-3 of it): measured as it always was
        k = np.ones(5) / 5
        vmax = max(float(np.max(np.abs(np.convolve(np.gradient(lg.position, lg.t), k, "same")))) for lg in logs)
        m = abs(m) if abs(m) > 0 else 1.0
        fc = max(abs(fc), 1e-3 * np.max(np.abs(b)))
        fv = max(fv, 1e-6 * np.max(np.abs(b)) / max(vmax, 1e-12))
        # presliding deflection of the bristles: ~10 um on a linear axis, ~1 mrad on a rotary one
        defl = 1e-5 if datas[0].log.axis == "linear" else 1e-3
        sigma0 = 1.2 * fc / defl
        guess = dict(
            inertia=m,
            viscous=fv,
            F_C=fc,
            F_S=1.2 * fc,
            v_s=0.05 * vmax,
            sigma0=sigma0,
            sigma1=0.2 * np.sqrt(sigma0 * m),
            offset=f0,
            eps_v=1e-3 * vmax,
        )
        return sj.set_params(sj.AxisParams(), guess)

    # -- data and simulation ---------------------------------------------------------------
    def prepare(self, log, options) -> LogData:
        if not isinstance(log, AxisLog):
            raise ValueError(
                f"{getattr(log, 'path', log)}: not an axis (axis-log/1) log. Fix: fit gimbal logs "
                "with SGCMGFitModel (identification.model_for_logs picks it)"
            )
        t = np.asarray(log.t, np.float64)
        q = np.asarray(log.position, np.float64)
        init = (log.metadata.get("initial") or {}).get("velocity")
        v0 = float(init) if init is not None else (float(log.velocity[0]) if log.velocity is not None else 0.0)
        res = float(log.encoder_resolution) if log.encoder_resolution else 1e-6
        if log.loop is None:
            inputs = sj.AxisInputs.open_loop(t, np.asarray(log.force))
            targets, scales = {"position": q}, {"position": res}
        else:
            lp = log.loop
            gains = dict(kp=lp["kp"], kv=lp["kv"], gain=lp["gain"], saturation=lp.get("saturation") or np.inf)
            if self.loop == "sampled":
                loop = sj.SampledPDLoop(**gains, velocity=self.velocity, delay_samples=self.delay_samples)
            else:
                loop = sj.PDLoop(**gains)
            r, u = np.asarray(log.reference), np.asarray(log.command)
            d = None
            if log.metadata.get("disturbance") == "reconstructed":
                # with the velocity the simulated controller computes, so that d is what it adds
                d = reconstructed_disturbance(log, self.velocity if self.loop == "sampled" else None)
            inputs = sj.AxisInputs.closed_loop(t, r, loop, d)
            f_scale = COMMAND_SCALE * lp["gain"]
            targets = {"position": q, "force": lp["gain"] * u}
            scales = {"position": f_scale / (lp["kp"] * lp["kv"] * lp["gain"]), "force": f_scale}
        return LogData(
            log=log, inputs=inputs, ts=t, targets=targets, scales=scales, init=np.array([q[0], v0]), label=log.label
        )

    def check_data(self, data, base):
        if data.log.closed_loop != self.closed_loop:
            raise ValueError(
                f"{data.log.path}: {'closed' if data.log.closed_loop else 'open'}-loop log in a "
                f"{'closed' if self.closed_loop else 'open'}-loop fit. Fix: fit open-loop and "
                "closed-loop logs separately"
            )

    def channels(self, kind):
        return [("position", False), ("force", False)] if self.closed_loop else [("position", False)]

    def channel_unit(self, channel, data):
        return data.log.unit if channel == "position" else data.log.force_unit  # m or rad; N or N m

    def predict(self, params, inputs, ts, init, nuisance, *, options, forward):
        v0 = init[1]
        z0 = jnp.where(
            v0 == 0, 0.0, sj.stribeck_curve(v0, params.F_C, params.F_S, params.v_s) * jnp.sign(v0) / params.sigma0
        )
        y0 = jnp.stack([init[0], v0, z0])
        s = self.solver_settings(options)
        tr = sj.simulate_axis(
            params,
            inputs,
            ts,
            y0=y0,
            model=self.model,
            rtol=s["rtol"],
            atol=s["atol"],
            max_steps=s["max_steps"],
            adjoint=diffrax.ForwardMode() if forward else None,  # None: simulate's reverse_adjoint
            throw=False,
            substeps=self.substeps,
        )
        return {"position": tr.q, "force": tr.force}, tr.ok

    def validate(self, params, log) -> dict:
        return validate_axis(self, params, log)


def reconstructed_disturbance(log, velocity: sj.AbstractVelocityEstimator | None = None) -> np.ndarray:
    """The part of the logged command that the loop law does not explain, d = u - kv (kp (r - q) - v),
    with v the velocity the controller computes from the logged positions: ``velocity`` (an
    ``sgcmg_jax.AbstractVelocityEstimator``, as the sampled loop's) or, if None, the backward
    difference.  On EMPS's estimation record it is +-0.13 V of noise (1 and 99 % quantiles); on the
    validation record it is the applied train of ~5 V test pulses."""
    lp = log.loop
    q, t = np.asarray(log.position), np.asarray(log.t)
    v0 = float((log.metadata.get("initial") or {}).get("velocity", 0.0))  # a window cut mid-motion
    if velocity is None or isinstance(velocity, sj.SampledVelocity):
        v = np.concatenate([[v0], np.diff(q) / np.diff(t)])
    else:
        v = np.asarray(sj.estimate_velocity(velocity, q, float(log.sample_period_s), v0))
    return np.asarray(log.command) - lp["kv"] * (lp["kp"] * (np.asarray(log.reference) - q) - v)


def _rel(pred, meas):
    return float(np.linalg.norm(pred - meas) / np.linalg.norm(meas))


def validate_axis(model: AxisFitModel, params, log) -> dict:
    """Simulate ``log`` (its whole record, from its first sample) with ``params`` and compare.

    The simulation is the fit's own (``model.predict``): the loop simulated for a closed-loop log, the
    logged input for an open-loop one.

    Args:
        model: the ``AxisFitModel`` (its friction law and loop).
        params: the ``sgcmg_jax.AxisParams`` to validate (e.g. a fit's, or IDIM-LS's).
        log: the ``AxisLog`` to simulate.

    Returns:
        A dict: ``position_rms`` (the position RMS error, in the log's unit: m or rad); the relative
        errors ||y_sim - y|| / ||y|| ``position_rel``, ``velocity_rel`` (measured: the logged
        velocity, else the backward difference of the position) and, for a closed loop, ``force_rel``
        (gain x command); plus the arrays, shape (n,): ``t``, ``position``, ``position_sim``,
        ``velocity``, ``velocity_sim`` (and ``force``, ``force_sim``).

    Raises:
        TypeError: ``model`` is not an ``AxisFitModel``.
        RuntimeError: the simulation fails.
    """
    if not isinstance(model, AxisFitModel):
        raise TypeError("validate_axis needs an AxisFitModel")
    d = model.prepare(log, FitOptions())
    pred, ok = model.predict(
        params, d.inputs, jnp.asarray(d.ts), jnp.asarray(d.init), jnp.zeros(0), options=FitOptions(), forward=False
    )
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
        t=t,
        position=q,
        position_sim=q_sim,
        velocity=v_meas,
        velocity_sim=v_sim,
    )
    if log.closed_loop:
        f = log.loop["gain"] * np.asarray(log.command)
        f_sim = np.asarray(pred["force"])
        out.update(force_rel=_rel(f_sim, f), force=f, force_sim=f_sim)
    return out
