"""Optimal experiment design: the drive schedule whose logs determine the free parameters best.

A design is a set of ``n_experiments`` logs of fixed duration each (so the total log time is
fixed).  Each log holds the flywheel at one speed and drives the USM through ``n_segments``
equal segments, each with its own phase, voltage and frequency (zero-order hold: a step at each
segment boundary; a sign change of the phase between segments is a reversal).  The design
variables are those speeds and segment values, bounded by the request's physical limits (phase
within [-pi/2, pi/2], voltage and frequency within the USM's range, flywheel speed); the predicted
gimbal rate is held within the rig's limit by a penalty.

The criterion is computed from the Fisher information in relative units (per unit ln x),
``identification.InformationModel`` (the fitter's residuals, differentiated in forward mode), F =
sum_k F_k over the logs:

* "D": maximise log det F (the volume of the confidence ellipsoid of ln x shrinks);
* "A": minimise log trace F^-1 (the sum of the relative variances);
* "E": maximise log lambda_min(F) (the worst-determined combination).

The optimiser is optax's Adam on the unconstrained variables of
``identification.ParameterTransform`` (the project's one constraint layer: a bounded variable is
lo' < w < hi' with w an affine image of the variable, fitted as a log-sigmoid), with the gradient
of the criterion by forward-mode differentiation of each log's F_k with respect to its own
variables (jacfwd over jacfwd through diffrax), chained through dcriterion/dF_k.  The best design
seen is returned (the criterion of an adaptive solve is not smooth to better than ~1e-3, so the
last iterate need not be the best).

In this ``Schedule`` the step times are not design variables: the derivative of a
zero-order-hold input with respect to its step time is zero almost everywhere under automatic
differentiation, so its segment boundaries are a fixed grid (``n_segments`` sets its
resolution).  ``sgcmg_design.SwitchingSchedule`` (``_switching``) makes the switch times design
variables: each switch of its phase is a smooth step (``sgcmg_jax.Signal.smooth_steps``, a tanh
of stated time constant), whose simulation is differentiable with respect to the switch time.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

import identification as idf
import sgcmg_jax as sj

CRITERIA = ("D", "A", "E")
"""The design criteria of ``criterion_value``: log det F (D), -log trace F^-1 (A), log lambda_min F (E)."""


def criterion_value(fisher, criterion: str = "D"):
    """The design criterion to maximise (traced): log det F (D), -log trace F^-1 (A),
    log lambda_min F (E), for a symmetric positive-definite F (p, p).

    Args:
        fisher: the Fisher information F in relative units (per unit ln x), shape (p, p),
            symmetric positive-definite.
        criterion: "D", "A" or "E" (default "D").

    Returns:
        The criterion's value, a scalar (1: a logarithm), traced when ``fisher`` is.

    Raises:
        ValueError: a ``criterion`` other than "D", "A" or "E".
    """
    if criterion == "D":
        return jnp.linalg.slogdet(fisher)[1]
    if criterion == "A":
        return -jnp.log(jnp.trace(jnp.linalg.inv(fisher)))
    if criterion == "E":
        return jnp.log(jnp.linalg.eigvalsh(fisher)[0])
    raise ValueError(f"criterion {criterion!r}: use one of {CRITERIA}")


class _Variables(idf.ParameterSpace):
    """The design variables as a ``ParameterTransform`` sees them: names over a {name: value} dict,
    all positive (``DesignSpace`` shifts each into a positive range), none paired."""

    def __init__(self, names: Sequence[str]):
        self._names = list(names)

    def resolve_name(self, name: str) -> str:
        if name not in self._names:
            raise KeyError(f"design variable {name!r}: unknown; known: {self._names}")
        return name

    def get_param(self, base, name: str):
        return base[name]

    def set_params(self, base, values):
        return {**base, **values}


class DesignSpace:
    """Bounded design variables: {name: (lo, hi)} and start values strictly inside.

    Each variable v in (lo, hi) is handed to ``identification.ParameterTransform`` as the positive
    w = v - lo + (hi - lo) in (hi - lo, 2 (hi - lo)) (log-sigmoid: a nearly linear map, and signed
    variables such as the phase are covered too).  A variable with lo == hi is fixed.

    Args:
        bounds: {name: (lo, hi)}, finite, lo <= hi, in the variable's unit.
        start: {name: start value}, one per variable of ``bounds``, strictly inside (lo, hi) unless
            lo == hi (then the value it is fixed at).

    Raises:
        ValueError: bounds that are not finite or have lo > hi, a variable without a start value,
            or a start value not strictly inside its bounds.
    """

    def __init__(self, bounds: Mapping[str, tuple[float, float]], start: Mapping[str, float]):
        self.bounds = {k: (float(lo), float(hi)) for k, (lo, hi) in bounds.items()}
        for k, (lo, hi) in self.bounds.items():
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"design variable {k}: bounds ({lo}, {hi}) must be finite with lo <= hi")
            if k not in start:
                raise ValueError(f"design variable {k}: no start value")
        self.fixed = {k: float(start[k]) for k, (lo, hi) in self.bounds.items() if lo == hi}
        self.names = [k for k in self.bounds if k not in self.fixed]
        self.width = {k: self.bounds[k][1] - self.bounds[k][0] for k in self.names}
        wb = {k: (self.width[k], 2 * self.width[k]) for k in self.names}
        self.transform = idf.ParameterTransform(self.names, wb, space=_Variables(self.names))
        w0 = {}
        for k in self.names:
            lo, hi = self.bounds[k]
            v = float(start[k])
            if not lo < v < hi:
                raise ValueError(f"design variable {k}: start {v} must lie strictly inside ({lo}, {hi})")
            w0[k] = v - lo + self.width[k]
        self.u0 = self.transform.to_unconstrained(w0, {})

    def values(self, u) -> dict[str, Any]:
        """{name: value} (traced) of the unconstrained vector u, fixed variables included."""
        w = self.transform.to_physical(u, {})
        out: dict[str, Any] = {k: w[k] - self.width[k] + self.bounds[k][0] for k in self.names}
        out.update({k: jnp.asarray(v) for k, v in self.fixed.items()})
        return out


@dataclasses.dataclass
class Block:
    """One additive term of the information.  Blocks that share one ``fn`` object share one
    compiled program.

    Attributes:
        fn: ``fn(v) -> (F_k (p, p), penalty_k)``, traced, with ``v`` shape (len(names),) the values
            of the variables ``names`` in that order (its own log's); F_k in relative units,
            penalty_k a scalar subtracted from the criterion.
        names: the design variables (names of the ``DesignSpace``) that ``fn`` takes.
    """

    fn: Callable[[Any], tuple[Any, Any]]
    names: list[str]


@dataclasses.dataclass
class DesignResult:
    """What ``optimise_design`` found.

    Attributes:
        values: the design variables at the best iterate, ``{name: value}`` (SI units, as the
            ``DesignSpace`` names them).
        criterion: the criterion at ``values`` (1: a logarithm, see ``criterion_value``), less the
            blocks' penalties.
        fisher: F = sum_k F_k at ``values``, shape (p, p), relative units (per unit ln x).
        penalty: the blocks' summed penalty at ``values``.
        history: the criterion less the penalty at each iteration.
        iterations: the number of optimiser iterations taken.
        start_criterion: the criterion less the penalty at the start.
    """

    values: dict[str, float]
    criterion: float
    fisher: np.ndarray
    penalty: float
    history: list[float]
    iterations: int
    start_criterion: float


def optimise_design(
    blocks: Sequence[Block],
    space: DesignSpace,
    *,
    criterion: str = "D",
    iterations: int = 50,
    learning_rate: float = 0.05,
    callback: Callable[[int, float, dict], None] | None = None,
) -> DesignResult:
    """Maximise ``criterion`` of F = sum_k F_k over the design space, minus the blocks' penalties.

    Adam (optax) on the unconstrained variables u; per iteration each block's F_k, its penalty and
    their forward-mode Jacobians with respect to the block's own variables are computed once (one
    compiled program per distinct block function), and the gradient is chained through
    d criterion / d F_k and the (diagonal) d v / d u of the transform.

    Args:
        blocks: the ``Block`` terms of F (one per log, at least one).
        space: the ``DesignSpace`` of the variables the blocks name.
        criterion: "D", "A" or "E" (``criterion_value``; default "D").
        iterations: Adam steps (default 50); the start is evaluated too.
        learning_rate: Adam's learning rate on the unconstrained variables (default 0.05).
        callback: ``callback(iteration, objective, values)`` after every evaluation (values:
            {name: value}); default none.

    Returns:
        The best design seen, ``DesignResult``: values {name: value}, criterion (without the
        penalty), F (p, p), penalty, objective history (criterion - penalty per iteration),
        iterations, start criterion.

    Raises:
        ValueError: an unknown ``criterion``, no blocks, or a criterion never finite (a start
            design without information).
    """
    if criterion not in CRITERIA:
        raise ValueError(f"criterion {criterion!r}: use one of {CRITERIA}")
    if not blocks:
        raise ValueError("no blocks: the design has no experiments")
    names = space.names
    compiled: dict[tuple[int, tuple[int, ...]], Any] = {}

    def evaluate(fn, free_pos: tuple[int, ...]):
        """(F_k, pen_k) and their Jacobians with respect to the free entries of v only (a fixed
        variable costs no tangent)."""
        key = (id(fn), free_pos)
        if key not in compiled:
            pos = jnp.asarray(free_pos, dtype=jnp.int32)

            def on_free(vf, v):
                return fn(v.at[pos].set(vf))

            compiled[key] = jax.jit(lambda v: (fn(v), jax.jacfwd(on_free)(v[pos], v)))
        return compiled[key]

    free_values = jax.jit(lambda u: jnp.stack([space.values(u)[n] for n in names]))
    dv_du = jax.jit(lambda u: jnp.diagonal(jax.jacfwd(lambda w: jnp.stack([space.values(w)[n] for n in names]))(u)))
    crit_grad = jax.jit(jax.value_and_grad(lambda f: criterion_value(f, criterion)))
    opt = optax.adam(learning_rate)
    u = jnp.asarray(space.u0)
    state = opt.init(u)
    best: tuple[float, Any, np.ndarray, float] | None = None
    history: list[float] = []
    start_crit = math.nan
    for it in range(iterations + 1):
        vals = dict(space.fixed)
        vals.update(dict(zip(names, np.asarray(free_values(u)).tolist())))
        evals = []
        for b in blocks:
            v = jnp.asarray([vals[n] for n in b.names])
            free_pos = tuple(i for i, n in enumerate(b.names) if n in space.width)
            (fk, pen), (dfk, dpen) = evaluate(b.fn, free_pos)(v)
            bfree = [b.names[i] for i in free_pos]
            evals.append((np.asarray(fk), float(pen), np.asarray(dfk), np.asarray(dpen), bfree))
        fisher = sum(e[0] for e in evals)
        pen = float(sum(e[1] for e in evals))
        c, dc_df = crit_grad(jnp.asarray(fisher))
        c = float(c)
        objective = c - pen
        if it == 0:
            start_crit = c
        history.append(objective)
        if math.isfinite(objective) and (best is None or objective > best[0]):
            best = (objective, u, np.asarray(fisher), pen)
        if callback is not None:
            callback(it, objective, vals)
        if it == iterations:
            break
        grad_v = dict.fromkeys(names, 0.0)
        for _fk, _pk, dfk, dpen, bnames in evals:
            g = np.tensordot(np.asarray(dc_df), dfk, axes=([0, 1], [0, 1])) - dpen
            for n, gi in zip(bnames, g):
                if n in grad_v:
                    grad_v[n] += float(gi)
        grad = np.array([grad_v[n] for n in names]) * np.asarray(dv_du(u))
        if not np.all(np.isfinite(grad)):
            break
        updates, state = opt.update(jnp.asarray(-grad), state, u)  # maximise: descend on -objective
        u = optax.apply_updates(u, updates)
    if best is None:
        raise ValueError("the design criterion was never finite: the start design has no information")
    obj, ub, fb, pb = best
    vals = dict(space.fixed)
    vals.update(dict(zip(names, np.asarray(free_values(ub)).tolist())))
    return DesignResult(
        values=vals,
        criterion=float(obj + pb),
        fisher=fb,
        penalty=float(pb),
        history=history,
        iterations=len(history) - 1,
        start_criterion=start_crit,
    )


# ------------------------------------------------------------------------------------------------
# The gimbal's drive schedule
# ------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ScheduleLimits:
    """Physical limits of a schedule (SI; speeds in rpm): (lo, hi) ranges and the rig's gimbal
    rate limit (rad/s, absolute value).  A range with lo == hi fixes that quantity.

    Attributes:
        flywheel_speed_rpm: (lo, hi) of each log's flywheel speed (rpm); default (3000, 6000).
        voltage_V: (lo, hi) of the USM's drive voltage (V); default (100, 400).
        frequency_Hz: (lo, hi) of the drive frequency (Hz); default fixed at 45 kHz.
        phase_rad: (lo, hi) of the drive phase (rad); default (-pi/2, pi/2).
        gimbal_rate_rad_s: the rig's limit on |gimbal rate| (rad/s), held by a penalty; default 1.
    """

    flywheel_speed_rpm: tuple[float, float] = (3000.0, 6000.0)
    voltage_V: tuple[float, float] = (100.0, 400.0)
    frequency_Hz: tuple[float, float] = (45000.0, 45000.0)
    phase_rad: tuple[float, float] = (-math.pi / 2, math.pi / 2)
    gimbal_rate_rad_s: float = 1.0


def rate_penalty(angle, dt: float, limit: float, weight: float):
    """weight * mean((|rate| / limit - 1)_+^2), rate the sample-to-sample gimbal rate of ``angle``
    (rad, sampled every ``dt`` s) against the rig's limit (rad/s): zero inside the limit."""
    rate = jnp.diff(angle) / dt
    return weight * jnp.mean(jax.nn.relu(jnp.abs(rate) / limit - 1.0) ** 2)


def _var(k: int, what: str, j: int | None = None) -> str:
    return f"e{k}.{what}" if j is None else f"e{k}.s{j}.{what}"


class Schedule:
    """``n_experiments`` logs of ``duration_s`` each, ``n_segments`` drive segments per log.

    Args:
        n_experiments: the number of logs.
        n_segments: equal drive segments per log (zero-order hold).
        duration_s: each log's duration (s); it must split into ``n_segments`` segments of whole
            samples.
        limits: the ``ScheduleLimits`` that bound the variables.
        sample_period_s: the encoder's sample period (s); default 0.001.
        measurement: the descriptions' measurement block (encoder, noise) for every log; default
            the description defaults.
        start: a list of per-log dicts {flywheel_speed_rpm, phase_rad: [..], voltage_V: [..],
            frequency_Hz: [..]} (default: alternating reversals at the top voltage across the speed
            range), clipped 2 % inside the limits.

    Raises:
        ValueError: a duration that does not split into whole-sample segments, a ``start`` with
            another number of logs than ``n_experiments``, or bad bounds (``DesignSpace``).
    """

    def __init__(
        self,
        n_experiments: int,
        n_segments: int,
        duration_s: float,
        limits: ScheduleLimits,
        *,
        sample_period_s: float = 0.001,
        measurement: Mapping | None = None,
        start: Sequence[Mapping] | None = None,
    ):
        self.n_experiments, self.n_segments = int(n_experiments), int(n_segments)
        self.duration_s, self.sample_period_s = float(duration_s), float(sample_period_s)
        self.limits = limits
        self.measurement = dict(measurement or {})
        n_samples = round(self.duration_s / self.sample_period_s)
        if n_samples % self.n_segments:
            raise ValueError(
                f"duration {self.duration_s} s = {n_samples} samples does not split into {self.n_segments} "
                "equal segments of whole samples"
            )
        self.step_times = [round(j * self.duration_s / self.n_segments, 9) for j in range(self.n_segments)]
        bounds: dict[str, tuple[float, float]] = {}
        st: dict[str, float] = {}
        starts = list(start) if start is not None else [self._default_start(k) for k in range(self.n_experiments)]
        if len(starts) != self.n_experiments:
            raise ValueError(f"start: {len(starts)} experiments given, {self.n_experiments} planned")
        for k in range(self.n_experiments):
            s0 = starts[k]
            bounds[_var(k, "speed_rpm")] = limits.flywheel_speed_rpm
            st[_var(k, "speed_rpm")] = _inside(float(s0["flywheel_speed_rpm"]), limits.flywheel_speed_rpm)
            for j in range(self.n_segments):
                for what, lim in (
                    ("phase", limits.phase_rad),
                    ("voltage", limits.voltage_V),
                    ("frequency", limits.frequency_Hz),
                ):
                    key = {"phase": "phase_rad", "voltage": "voltage_V", "frequency": "frequency_Hz"}[what]
                    bounds[_var(k, what, j)] = lim
                    st[_var(k, what, j)] = _inside(float(s0[key][j]), lim)
        self.space = DesignSpace(bounds, st)

    def _default_start(self, k: int) -> dict:
        lo, hi = self.limits.flywheel_speed_rpm
        speed = lo + (hi - lo) * (k + 0.5) / self.n_experiments
        ph = self.limits.phase_rad[1]
        return dict(
            flywheel_speed_rpm=speed,
            phase_rad=[
                ph * (1 if (j + k) % 2 == 0 else -1) * (0.9 if j % 2 == 0 else 0.6) for j in range(self.n_segments)
            ],
            voltage_V=[self.limits.voltage_V[1] * (1.0 if j % 2 == 0 else 0.6) for j in range(self.n_segments)],
            frequency_Hz=[0.5 * sum(self.limits.frequency_Hz)] * self.n_segments,
        )

    def start_values(self) -> dict[str, float]:
        """The start design {variable: value}."""
        return {k: float(v) for k, v in self.space.values(jnp.asarray(self.space.u0)).items()}

    # -- descriptions ----------------------------------------------------------------------
    def description(
        self, values: Mapping[str, float], k: int, *, label: str | None = None, seed: int | None = None
    ) -> dict:
        """Experiment ``k`` of the design ``values`` as a validated experiment description."""

        def steps(what):
            return {"steps": [[t, float(values[_var(k, what, j)])] for j, t in enumerate(self.step_times)]}

        meas = dict(self.measurement)
        meas.setdefault("seed", 100 + k if seed is None else seed)
        doc = {
            "label": label or f"designed experiment {k + 1}",
            "experiment": "custom",
            "notes": "optimised drive schedule (sgcmg design-experiment)",
            "duration_s": self.duration_s,
            "sample_period_s": self.sample_period_s,
            "flywheel_speed_rpm": float(values[_var(k, "speed_rpm")]),
            "drive": {"frequency_Hz": steps("frequency"), "voltage_V": steps("voltage"), "phase_rad": steps("phase")},
            "initial": {"gimbal_rate_rad_s": 0.0, "xi_rad": 0.0, "spin_angle_rad": 0.0},
            "measurement": meas,
        }
        return idf.parse_experiment(doc, source=doc["label"])

    def descriptions(self, values: Mapping[str, float]) -> list[dict]:
        return [self.description(values, k) for k in range(self.n_experiments)]

    # -- information ---------------------------------------------------------------------------
    def block_names(self, k: int) -> list[str]:
        """The variables of log ``k`` in the order its block function takes them: the speed, then
        per segment phase, voltage, frequency."""
        out = [_var(k, "speed_rpm")]
        for j in range(self.n_segments):
            out += [_var(k, "phase", j), _var(k, "voltage", j), _var(k, "frequency", j)]
        return out

    def blocks(
        self,
        free: Sequence[str] | None,
        params,
        *,
        options: idf.FitOptions | None = None,
        rate_weight: float = 1e3,
    ) -> tuple[list[Block], idf.InformationModel]:
        """One ``Block`` per log (one shared function): its relative information F_k (flywheel
        phase eliminated) and the rate penalty rate_weight * mean((|rate| / limit - 1)_+^2), rate
        the predicted sample-to-sample gimbal rate."""
        template = [self.description(self.start_values(), 0)]
        im = idf.InformationModel(template, free, params, options=options)
        ts = jnp.asarray(idf.experiment_times(template[0]))
        init = jnp.zeros(2)
        sigma = idf.measurement_sigma(template[0])
        times = jnp.asarray(self.step_times)
        limit = self.limits.gimbal_rate_rad_s
        dt = self.sample_period_s
        m = self.n_segments

        def fn(v):
            seg = v[1:].reshape(m, 3)
            inputs = sj.Inputs(
                sj.Signal.constant(v[0]),
                sj.Signal.steps(times, seg[:, 2]),
                sj.Signal.steps(times, seg[:, 1]),
                sj.Signal.steps(times, seg[:, 0]),
            )
            fk, r = im.log_fisher_and_residual(inputs, ts, init, 0.0, sigma)
            return fk, rate_penalty(r, dt, limit, rate_weight)

        return [Block(fn, self.block_names(k)) for k in range(self.n_experiments)], im

    def predicted_rates(self, values: Mapping[str, float], params) -> list[np.ndarray]:
        """``predicted_rates`` of this design's descriptions."""
        return predicted_rates(self.descriptions(values), params)


def predicted_rates(descriptions: Sequence[Mapping[str, Any]], params) -> list[np.ndarray]:
    """The gimbal rate (rad/s) of each experiment description, simulated at ``params`` from the
    steady rocking orbit: the angle's increments per sample over the sample period, as the rate
    penalty sees it (the descriptions' speed ripple included).

    Args:
        descriptions: experiment descriptions (``docs/experiments.md``, parsed).
        params: the ``SGCMGParams`` (SI).

    Returns:
        Per description, the rate between successive samples, shape (n_samples - 1,).

    Raises:
        sgcmg_jax.SimulationError: a description that cannot be simulated.
    """
    out = []
    for d in descriptions:
        inputs = idf.experiment_inputs(d)
        # the rocking on its steady orbit, as the synthesizer and the fit start it
        y0 = sj.steady_initial_state(params, inputs)
        tr = sj.simulate(params, inputs, idf.experiment_times(d), y0=y0)
        out.append(np.diff(np.asarray(tr.theta, dtype=np.float64)) / float(d["sample_period_s"]))
    return out


def _inside(v: float, lim: tuple[float, float]) -> float:
    lo, hi = lim
    if lo == hi:
        return lo
    m = 0.02 * (hi - lo)
    return min(max(v, lo + m), hi - m)
