"""Experiment design with the switch times as design variables, optimised by L-BFGS-B.

``SwitchingSchedule``: ``n_experiments`` logs of ``duration_s`` each.  Each log holds the flywheel
at one speed and drives the USM at one frequency and one voltage; the drive phase switches
``n_switches`` times between ``n_switches + 1`` levels (a sign change is a reversal).  The design
variables are, per log, the speed, frequency, voltage, the phase levels and the switch times.  A
switch is a smooth step of stated time constant ``width_s`` (``sgcmg_jax.Signal.smooth_steps``,
default 2 ms: 10-90 % in 4.4 ms), so the information is differentiable with respect to the switch
time; each switch time is bounded to its own window around an equal grid (``window`` of the grid
spacing either side), which keeps them ordered and apart.

The criterion is that of ``criterion_value`` (default D: log det F, F the relative Fisher
information of the free parameters, summed over the logs), less the rig's gimbal-rate penalty, as
``optimise_design``'s.  ``optimise_lbfgs`` maximises it with SciPy's L-BFGS-B on the variables
scaled to [0, 1] by their bounds (bounds handled by the method itself), from the exact gradient
(forward-mode Jacobian of each log's F_k with respect to its own variables), and reports whether
the stated tolerance on the projected gradient or on the objective's change was met.

For the rig, ``description`` writes the smooth drive as the staircase a DSP updating the phase once
per sample produces (the smooth signal at each sample's midpoint, held for the sample), so the
designed description is valid input for ``sgcmg synthesize`` and the fit.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

import identification as idf
import sgcmg_jax as sj

from ._experiment_design import CRITERIA, Block, ScheduleLimits, criterion_value, rate_penalty

DEFAULT_SWITCH_WIDTH_S = 0.002
"""Time constant (s) of a designed switch (``Signal.smooth_steps``): 10-90 % in 4.4 ms."""

STAIRCASE_HALF_SPAN = 2.5
"""A staircase samples each transition within this many widths of its centre; beyond, the tanh is
within 0.67 % of its step, and the staircase closes that in one sample.  Few enough changed samples
(10 per switch at w = 2 ms, 1 ms samples) that a log's phase column is still read back as steps
(``identification.experiment_from_log`` reads a column that changes in more than 5 % of its
sample intervals as a linear series, which is not the drive the rig ran)."""


@dataclasses.dataclass
class LBFGSResult:
    """What ``optimise_lbfgs`` found from one start.

    Attributes:
        values: the design variables at the end, {name: value} (SI, as the schedule names them).
        objective: the criterion less the penalty at ``values``.
        criterion: the criterion alone at ``values`` (1: a logarithm, ``criterion_value``).
        penalty: the gimbal-rate penalty at ``values``.
        fisher: F = sum_k F_k at ``values``, (p, p), relative units.
        start_objective: the objective at the start.
        iterations: L-BFGS-B iterations taken.
        evaluations: objective and gradient evaluations.
        converged: True when L-BFGS-B stopped on its tolerance (projected gradient or objective
            change), False at the iteration limit or an abnormal line search.
        message: L-BFGS-B's stopping message.
        projected_gradient: the largest |projected gradient| at the end (per unit of a variable's
            range, scaled units).
        history: the objective after each iteration.
        wall_s: wall time of the optimisation (s).
    """

    values: dict[str, float]
    objective: float
    criterion: float
    penalty: float
    fisher: np.ndarray
    start_objective: float
    iterations: int
    evaluations: int
    converged: bool
    message: str
    projected_gradient: float
    history: list[float]
    wall_s: float


class _Evaluator:
    """Objective and exact gradient of F = sum_k F_k over named, bounded variables."""

    def __init__(
        self, blocks: Sequence[Block], names: Sequence[str], bounds: Mapping[str, tuple[float, float]], criterion
    ):
        self.blocks, self.names = list(blocks), list(names)
        self.lo = np.array([bounds[n][0] for n in names])
        self.span = np.array([bounds[n][1] - bounds[n][0] for n in names])
        self.index = {n: i for i, n in enumerate(names)}
        self.criterion = criterion
        self.fixed: dict[str, float] = {}
        self._compiled: dict[tuple[int, tuple[int, ...]], Any] = {}
        self._crit = jax.jit(jax.value_and_grad(lambda f: criterion_value(f, criterion)))

    def _program(self, fn, free_pos: tuple[int, ...]):
        key = (id(fn), free_pos)
        if key not in self._compiled:
            pos = jnp.asarray(free_pos, dtype=jnp.int32)

            def on_free(vf, v):
                return fn(v.at[pos].set(vf))

            self._compiled[key] = jax.jit(lambda v: (fn(v), jax.jacfwd(on_free)(v[pos], v)))
        return self._compiled[key]

    def scaled(self, values: Mapping[str, float]) -> np.ndarray:
        """The scaled variables x of {name: value} (clipped onto [0, 1])."""
        return np.clip([(values[n] - lo) / sp for n, lo, sp in zip(self.names, self.lo, self.span)], 0.0, 1.0)

    def values(self, x: np.ndarray) -> dict[str, float]:
        out = dict(self.fixed)
        out.update(dict(zip(self.names, (self.lo + self.span * np.asarray(x)).tolist())))
        return out

    def __call__(self, x: np.ndarray):
        """(objective, d objective / d x, criterion, penalty, F) at the scaled variables x."""
        vals = self.values(x)
        parts = []
        for b in self.blocks:
            v = jnp.asarray([vals[n] for n in b.names])
            free_pos = tuple(i for i, n in enumerate(b.names) if n in self.index)
            (fk, pen), (dfk, dpen) = self._program(b.fn, free_pos)(v)
            parts.append(
                (np.asarray(fk), float(pen), np.asarray(dfk), np.asarray(dpen), [b.names[i] for i in free_pos])
            )
        fisher = sum(p[0] for p in parts)
        pen = float(sum(p[1] for p in parts))
        c, dc_df = self._crit(jnp.asarray(fisher))
        grad = np.zeros(len(self.names))
        for _f, _p, dfk, dpen, bnames in parts:
            g = np.tensordot(np.asarray(dc_df), dfk, axes=([0, 1], [0, 1])) - dpen
            for n, gi in zip(bnames, g):
                grad[self.index[n]] += gi
        return float(c) - pen, grad * self.span, float(c), pen, np.asarray(fisher)


def lbfgs_objective(
    blocks: Sequence[Block],
    bounds: Mapping[str, tuple[float, float]],
    start: Mapping[str, float],
    *,
    criterion: str = "D",
):
    """The objective ``optimise_lbfgs`` maximises, as it sees it, to inspect it (its noise, its
    curvature along a direction): ``f(x)`` returns (objective, d objective / d x, criterion,
    penalty, F) at the scaled variables x = (v - lo) / (hi - lo) of ``f.names`` (the variables with
    lo < hi, in ``bounds``' order; the others held at ``start``); ``f.scaled(values)`` and
    ``f.values(x)`` convert.  The gradient is the optimiser's: forward mode through each log's
    information.  On an adaptive solve the objective carries the tolerance's noise, which the
    gradient does not see (``benchmarks/experiment_design_switching.py ruggedness`` measures both).

    Raises:
        ValueError: an unknown criterion or no blocks.
    """
    if criterion not in CRITERIA:
        raise ValueError(f"criterion {criterion!r}: use one of {CRITERIA}")
    if not blocks:
        raise ValueError("no blocks: the design has no experiments")
    free = [n for n, (lo, hi) in bounds.items() if hi > lo]
    ev = _Evaluator(blocks, free, bounds, criterion)
    ev.fixed = {n: float(start[n]) for n, (lo, hi) in bounds.items() if hi == lo}
    return ev


def optimise_lbfgs(
    blocks: Sequence[Block],
    bounds: Mapping[str, tuple[float, float]],
    start: Mapping[str, float],
    *,
    criterion: str = "D",
    max_iterations: int = 30,
    gtol: float = 1e-3,
    ftol: float = 1e-4,
    first_step: float = 0.05,
    callback: Callable[[int, float, dict[str, float]], None] | None = None,
) -> LBFGSResult:
    """Maximise ``criterion`` of F = sum_k F_k less the blocks' penalties with L-BFGS-B.

    The variables are scaled to x = (v - lo) / (hi - lo) in [0, 1]; a variable with lo == hi is held
    at its start value.  L-BFGS-B (SciPy; memory 10) stops when the largest projected gradient in x
    is below ``gtol`` (objective per unit of a variable's range, unscaled), when the objective
    changes by less than about ``ftol`` in one iteration (SciPy's relative test with its tolerance
    set from ``ftol`` and the start's objective), or after ``max_iterations``.

    Args:
        blocks: the ``Block`` terms of F (one per log).
        bounds: {name: (lo, hi)} of every variable the blocks name, finite, lo <= hi.
        start: {name: value} inside the bounds (clipped onto them).
        criterion: "D", "A" or "E" (``criterion_value``).
        max_iterations: the iteration limit (default 30).
        gtol: the tolerance on the projected gradient (default 1e-3).
        ftol: the tolerance on the change of the objective in one iteration (default 1e-4; the
            objective is a logarithm, so 1e-4 is a 0.01 % change of det F for "D").
        first_step: the objective is divided by max|g_0| / first_step (g_0 its gradient at the
            start, scaled units) before L-BFGS-B sees it, so that its first step (along the
            gradient, unit initial Hessian) moves no variable by more than this fraction of its
            range instead of onto the bounds; ``gtol`` is scaled with it (default 0.05).
        callback: ``callback(iteration, objective, values)`` after each iteration.

    Returns:
        ``LBFGSResult``.

    Raises:
        ValueError: an unknown criterion, no blocks, bounds that are not finite with lo <= hi, a
            variable without a start value, or a start whose objective is not finite.
    """
    if criterion not in CRITERIA:
        raise ValueError(f"criterion {criterion!r}: use one of {CRITERIA}")
    if not blocks:
        raise ValueError("no blocks: the design has no experiments")
    for n, (lo, hi) in bounds.items():
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"design variable {n}: bounds ({lo}, {hi}) must be finite with lo <= hi")
        if n not in start:
            raise ValueError(f"design variable {n}: no start value")
    free = [n for n, (lo, hi) in bounds.items() if hi > lo]
    ev = _Evaluator(blocks, free, bounds, criterion)
    ev.fixed = {n: float(start[n]) for n, (lo, hi) in bounds.items() if hi == lo}
    x0 = np.clip([(start[n] - bounds[n][0]) / (bounds[n][1] - bounds[n][0]) for n in free], 0.0, 1.0)
    cache: dict[bytes, tuple] = {}
    scale = [1.0]

    def fg(x):
        key = np.asarray(x, np.float64).tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = ev(x)
        obj, g = cache[key][0], cache[key][1]
        if not (math.isfinite(obj) and np.all(np.isfinite(g))):
            return 1e10, np.zeros_like(g)  # the line search backs off
        return -obj / scale[0], -g / scale[0]

    t0 = time.perf_counter()
    first = ev(x0)
    if not math.isfinite(first[0]):
        raise ValueError("the design criterion is not finite at the start: the start design has no information")
    cache[np.asarray(x0, np.float64).tobytes()] = first
    g0 = float(np.max(np.abs(first[1]))) if first[1].size else 0.0
    scale[0] = g0 / first_step if g0 > 0 else 1.0
    # SciPy's test is (f_k - f_k+1) / max(|f_k|, |f_k+1|, 1) <= ftol on the scaled objective
    ftol_scipy = ftol / max(abs(first[0]), scale[0])
    history: list[float] = []
    n_eval = [0]

    def counted(x):
        n_eval[0] += 1
        return fg(x)

    def cb(xk):
        obj = -fg(xk)[0] * scale[0]
        history.append(obj)
        if callback is not None:
            callback(len(history), obj, ev.values(xk))

    res = scipy.optimize.minimize(
        counted,
        x0,
        jac=True,
        method="L-BFGS-B",
        bounds=[(0.0, 1.0)] * len(free),
        callback=cb,
        options=dict(maxiter=max_iterations, gtol=gtol / scale[0], ftol=ftol_scipy, maxls=20),
    )
    obj, g, c, pen, fisher = (
        ev(res.x) if np.asarray(res.x).tobytes() not in cache else cache[np.asarray(res.x).tobytes()]
    )
    x = np.asarray(res.x)
    # the projected gradient of -objective on the box, as L-BFGS-B tests it
    pg = np.where(((x <= 0.0) & (g < 0)) | ((x >= 1.0) & (g > 0)), 0.0, g)
    return LBFGSResult(
        values=ev.values(x),
        objective=float(obj),
        criterion=float(c),
        penalty=float(pen),
        fisher=fisher,
        start_objective=float(first[0]),
        iterations=int(res.nit),
        evaluations=int(n_eval[0]),
        converged=bool(res.status == 0),
        message=str(res.message),
        projected_gradient=float(np.max(np.abs(pg))) if pg.size else 0.0,
        history=history,
        wall_s=time.perf_counter() - t0,
    )


def _v(k: int, what: str, j: int | None = None) -> str:
    return f"e{k}.{what}" if j is None else f"e{k}.{what}{j}"


class SwitchingSchedule:
    """``n_experiments`` logs of ``duration_s``, each with ``n_switches`` smooth phase switches.

    Variables of log k: ``e{k}.speed_rpm``, ``e{k}.frequency_Hz``, ``e{k}.voltage_V`` (one value
    per log), ``e{k}.phase{j}`` for the levels j = 0..n_switches (rad) and ``e{k}.t{j}`` for the
    switch times j = 1..n_switches (s).  Switch j is bounded to j D +- ``window`` D, D = duration /
    (n_switches + 1).

    Args:
        n_experiments: the number of logs.
        n_switches: phase switches per log.
        duration_s: each log's duration (s).
        limits: ``ScheduleLimits`` of the speed, voltage, frequency, phase and gimbal rate.
        width_s: the switches' time constant (s; ``Signal.smooth_steps``); default 2 ms.
        window: the half-width of a switch's window, as a fraction of the grid spacing, in (0, 0.5);
            default 0.4.
        sample_period_s: the encoder's sample period (s); default 1 ms.
        measurement: the measurement block of every log; default the description defaults.

    Raises:
        ValueError: a window outside (0, 0.5), n_switches < 0 or n_experiments < 1.
    """

    def __init__(
        self,
        n_experiments: int,
        n_switches: int,
        duration_s: float,
        limits: ScheduleLimits,
        *,
        width_s: float = DEFAULT_SWITCH_WIDTH_S,
        window: float = 0.4,
        sample_period_s: float = 0.001,
        measurement: Mapping | None = None,
    ):
        if not 0.0 < window < 0.5:
            raise ValueError(f"window {window!r}: a fraction of the switch spacing in (0, 0.5)")
        if n_switches < 0 or n_experiments < 1:
            raise ValueError("need n_experiments >= 1 and n_switches >= 0")
        self.n_experiments, self.n_switches = int(n_experiments), int(n_switches)
        self.duration_s, self.width_s, self.window = float(duration_s), float(width_s), float(window)
        self.sample_period_s = float(sample_period_s)
        self.limits = limits
        self.measurement = dict(measurement or {})
        grid = self.duration_s / (self.n_switches + 1)
        self.bounds: dict[str, tuple[float, float]] = {}
        for k in range(self.n_experiments):
            self.bounds[_v(k, "speed_rpm")] = _pair(limits.flywheel_speed_rpm)
            self.bounds[_v(k, "frequency_Hz")] = _pair(limits.frequency_Hz)
            self.bounds[_v(k, "voltage_V")] = _pair(limits.voltage_V)
            for j in range(self.n_switches + 1):
                self.bounds[_v(k, "phase", j)] = _pair(limits.phase_rad)
            for j in range(1, self.n_switches + 1):
                self.bounds[_v(k, "t", j)] = (j * grid - self.window * grid, j * grid + self.window * grid)

    def block_names(self, k: int) -> list[str]:
        """Log k's variables in the order its block function takes them."""
        m = self.n_switches
        return (
            [_v(k, "speed_rpm"), _v(k, "frequency_Hz"), _v(k, "voltage_V")]
            + [_v(k, "phase", j) for j in range(m + 1)]
            + [_v(k, "t", j) for j in range(1, m + 1)]
        )

    def start(
        self, speeds_rpm: Sequence[float], frequencies_Hz: Sequence[float], voltages_V: Sequence[float], phase: float
    ) -> dict[str, float]:
        """A start design: per log its speed, frequency and voltage; the phase alternating +-phase
        (a reversal at every switch, log k starting with the sign (-1)^k), the switches on the grid."""
        out: dict[str, float] = {}
        grid = self.duration_s / (self.n_switches + 1)
        for k in range(self.n_experiments):
            out[_v(k, "speed_rpm")] = float(speeds_rpm[k])
            out[_v(k, "frequency_Hz")] = float(frequencies_Hz[k])
            out[_v(k, "voltage_V")] = float(voltages_V[k])
            for j in range(self.n_switches + 1):
                out[_v(k, "phase", j)] = float(phase * (-1) ** (j + k))
            for j in range(1, self.n_switches + 1):
                out[_v(k, "t", j)] = j * grid
        return {n: min(max(v, self.bounds[n][0]), self.bounds[n][1]) for n, v in out.items()}

    def phase_signal(self, values: Mapping[str, Any], k: int) -> sj.Signal:
        """Log k's phase as ``Signal.smooth_steps`` (traced values allowed)."""
        m = self.n_switches
        ts = jnp.stack([jnp.asarray(0.0)] + [jnp.asarray(values[_v(k, "t", j)]) for j in range(1, m + 1)])
        levels = jnp.stack([jnp.asarray(values[_v(k, "phase", j)]) for j in range(m + 1)])
        return sj.Signal.smooth_steps(ts, levels, self.width_s)

    def description(self, values: Mapping[str, float], k: int, *, seed: int | None = None) -> dict:
        """Log k of a design as an experiment description: the smooth phase as the staircase of a
        DSP updating it once per sample (the smooth value at each sample's midpoint, held for the
        sample, within ``STAIRCASE_HALF_SPAN`` widths of each switch; the level elsewhere).

        Raises:
            ValueError: a staircase that changes in more than 5 % of the sample intervals (a
                log of it would be read back as a linear series, not as the steps the rig ran):
                fewer switches per log, a narrower width or a longer log."""
        dt = self.sample_period_s
        n = round(self.duration_s / dt)
        sig = self.phase_signal(values, k)
        centres = [float(values[_v(k, "t", j)]) for j in range(1, self.n_switches + 1)]
        half = STAIRCASE_HALF_SPAN * self.width_s
        steps = [[0.0, float(values[_v(k, "phase", 0)])]]
        for i in range(1, n):
            t = round(i * dt, 9)
            if any(abs(t + 0.5 * dt - c) <= half for c in centres):
                val = float(sig(t + 0.5 * dt))
            else:
                # the level of the segment the sample lies in
                j = sum(t + 0.5 * dt > c for c in centres)
                val = float(values[_v(k, "phase", j)])
            if val != steps[-1][1]:
                steps.append([t, val])
        if len(steps) - 1 > 0.05 * (n - 1):
            raise ValueError(
                f"log {k}: its phase staircase changes in {len(steps) - 1} of {n - 1} sample intervals (> 5 %), "
                "and a log of it would be read back as a linear series. Fix: fewer switches, a narrower width "
                "or a longer log"
            )
        meas = dict(self.measurement)
        meas.setdefault("seed", 100 + k if seed is None else seed)
        doc = {
            "label": f"switching design, log {k + 1}",
            "experiment": "custom",
            "notes": (
                f"designed drive: {self.n_switches} phase switches, tanh transitions of width "
                f"{self.width_s * 1e3:g} ms as a 1-sample staircase (sgcmg_design.SwitchingSchedule)"
            ),
            "duration_s": self.duration_s,
            "sample_period_s": dt,
            "flywheel_speed_rpm": float(values[_v(k, "speed_rpm")]),
            "drive": {
                "frequency_Hz": float(values[_v(k, "frequency_Hz")]),
                "voltage_V": float(values[_v(k, "voltage_V")]),
                "phase_rad": {"steps": steps},
            },
            "initial": {"gimbal_rate_rad_s": 0.0, "xi_rad": 0.0, "spin_angle_rad": 0.0},
            "measurement": meas,
        }
        return idf.parse_experiment(doc, source=doc["label"])

    def descriptions(self, values: Mapping[str, float]) -> list[dict]:
        """Every log of a design as an experiment description (``description``)."""
        return [self.description(values, k) for k in range(self.n_experiments)]

    def blocks(
        self,
        free: Sequence[str] | None,
        params,
        *,
        options: idf.FitOptions | None = None,
        rate_weight: float = 1e3,
        spin_angles_rad: Sequence[float] = (0.0,),
    ) -> tuple[list[Block], idf.InformationModel]:
        """One ``Block`` per log (one shared function): its relative information F_k with the
        smooth phase (flywheel phase eliminated), and the rate penalty rate_weight *
        mean((|rate| / limit - 1)_+^2) on the predicted sample-to-sample gimbal rate.

        ``spin_angles_rad``: the flywheel's angle when the log starts (rad; the descriptions write
        0).  A rig that does not start its drive at a known flywheel angle cannot choose it, and a
        design tuned to one angle can lose its gain at another.  With several angles F_k is the
        mean of the log's information over them (the expected information for an angle drawn
        from those values), so the criterion rewards a design that is good whatever the angle;
        each angle costs one more solve and its Jacobian.  The penalty is the first angle's.

        Raises:
            ValueError: no spin angle, or one that is not finite."""
        angles = [float(a) for a in spin_angles_rad]
        if not angles or not all(math.isfinite(a) for a in angles):
            raise ValueError(f"spin_angles_rad {spin_angles_rad!r}: give at least one finite angle (rad)")
        mid = {n: 0.5 * (lo + hi) for n, (lo, hi) in self.bounds.items()}
        template = [self.description(mid, 0)]
        im = idf.InformationModel(template, free, params, options=options)
        ts = jnp.asarray(idf.experiment_times(template[0]))
        sigma = idf.measurement_sigma(template[0])
        limit, dt = self.limits.gimbal_rate_rad_s, self.sample_period_s
        names0 = self.block_names(0)
        failed_level = 0.5 * im.problem.model.failed_residual * im.problem.scales["angle"]

        def fn(v):
            vals = dict(zip(names0, [v[i] for i in range(v.shape[0])]))
            inputs = sj.Inputs(
                sj.Signal.constant(v[0]),
                sj.Signal.constant(v[1]),
                sj.Signal.constant(v[2]),
                self.phase_signal(vals, 0),
            )
            # one solve per angle (vmap would batch the lanes unvectorised on a CPU)
            parts = [im.log_fisher_and_residual(inputs, ts, jnp.zeros(2), a, sigma) for a in angles]
            fk = sum(f for f, _ in parts) / len(angles)
            # a failed solve returns the fitter's constant failure residual, whose derivatives are
            # no information: make the criterion NaN there, so that the line search backs off
            failed = jnp.any(jnp.stack([jnp.any(jnp.abs(r) >= failed_level) for _, r in parts]))
            fk = jnp.where(failed, jnp.nan, fk)
            return fk, rate_penalty(parts[0][1], dt, limit, rate_weight)

        return [Block(fn, self.block_names(k)) for k in range(self.n_experiments)], im


def _pair(v) -> tuple[float, float]:
    return float(v[0]), float(v[1])


__all__ = ["DEFAULT_SWITCH_WIDTH_S", "LBFGSResult", "SwitchingSchedule", "lbfgs_objective", "optimise_lbfgs"]
