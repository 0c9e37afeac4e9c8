"""Calibration of the paper's unstated parameters to the paper's own figures.

Weighted nonlinear least squares over the targets of ``_targets`` (``PAPER_TARGETS``):

    r_i(u) = w_i (y_i(x(u)) - y_i^paper) / tol_i,     minimise 1/2 sum_i r_i^2,

y_i the model's value of target i (smooth surrogates where the analysis function returns a sample
time, see ``_targets``), tol_i the tolerance its reading allows, w_i an optional weight (default 1),
x(u) the physical unknowns from the unconstrained vector u through ``identification.ParameterTransform``
(the project's one constraint layer: log-sigmoid between the bounds).  Solved with optimistix's
Levenberg-Marquardt (forward-mode Jacobians through diffrax's ForwardMode adjoint), once per
structural choice (``Structure``: torque form, with or without the flexible mount).

Unknowns by name: the model's parameters (``sgcmg_jax.resolve_name``: sigma0, sigma1, c_rock,
preload, ...), the mount's ("mount.gain", ...: identification's mount model) and the loop gains
("loop.kp", "loop.ki"), which are inputs in ``sgcmg_jax`` rather than parameters.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Mapping, Sequence
from typing import cast

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

import identification as ident
import sgcmg_jax as sj

from ._targets import PAPER_TARGETS, CalibrationPoint, CalibrationSettings, Structure, Target, simulate_setups

__all__ = [
    "CALIBRATION_BOUNDS",
    "CalibrationResult",
    "CalibrationSpace",
    "calibrate",
    "calibration_residuals",
    "default_unknowns",
    "evaluate_targets",
    "apply_values",
]

LOOP_NAMES = ("loop.kp", "loop.ki")

CALIBRATION_BOUNDS: Mapping[str, tuple[float, float]] = {
    "friction.sigma0": (1e3, 1e9),  # N/rad: contact torsional stiffness r0 sigma0 from 35 to 3.5e7 N m/rad
    "friction.sigma1": (1e-2, 1e5),  # N s/rad
    "flywheel.c_rock": (1e-4, 10.0),  # N m s/rad
    "bearing.preload": (0.05, 500.0),  # N
    "loop.kp": (1e-3, 1e3),  # rad per rad/s
    "loop.ki": (1e-3, 1e5),  # 1/s more
    "mount.gain": (1e-3, 10.0),  # 1
    "mount.damping_ratio": (1e-3, 1.0),  # 1
    "mount.resonance_Hz": (10.0, 500.0),  # Hz
}
"""Search ranges of the calibration (wide: several decades; inside each parameter's physical range)."""


def default_unknowns(structure: Structure) -> tuple[str, ...]:
    """sigma0, sigma1, c_rock, preload, kp, ki; plus the mount's gain with the mount (its 66 Hz and
    damping 0.05 stay as identification's stand model has them).

    Args:
        structure: the ``Structure`` calibrated (only ``structure.mount`` matters here).

    Returns:
        The unknowns' full names: "friction.sigma0", "friction.sigma1", "flywheel.c_rock",
        "bearing.preload", "loop.kp", "loop.ki", then "mount.gain" when ``structure.mount``.
    """
    base = ("friction.sigma0", "friction.sigma1", "flywheel.c_rock", "bearing.preload", "loop.kp", "loop.ki")
    return base + (("mount.gain",) if structure.mount else ())


class CalibrationSpace(ident.ParameterSpace):
    """The names a calibration can free, on a ``CalibrationPoint``: the model's parameters (as
    identification's SGCMG plug-in names them, Coulomb friction paired below static friction), the
    mount's "mount.resonance_Hz", "mount.damping_ratio", "mount.gain" (identification's
    ``MountParams``; also "mount_gain", ...) and the loop gains "loop.kp", "loop.ki" (also "kp",
    "ki").  The ``ParameterSpace`` a calibration's ``ParameterTransform`` maps onto."""

    ratio_pairs = ident.SGCMGFitModel.ratio_pairs
    _physics = ident.SGCMGFitModel()  # the gimbal's names (without its mount: a point has its own)

    def resolve_name(self, name: str) -> str:
        for full in LOOP_NAMES:
            if name in (full, full.split(".")[1], full.replace(".", "_")):
                return full
        for prefix in ("mount.", "mount_"):
            if name.startswith(prefix) and name[len(prefix) :] in ident.MountParams._fields:
                return "mount." + name[len(prefix) :]
        return self._physics.resolve_name(name)

    def get_param(self, base, name: str):
        n = self.resolve_name(name)
        group, _, field = n.partition(".")
        if n in LOOP_NAMES:
            return getattr(base, field)
        if group == "mount":
            return getattr(base.mount, field)
        return self._physics.get_param(base.physics, n)

    def set_params(self, base, values):
        loop, mount, phys = {}, {}, {}
        for k, v in values.items():
            n = self.resolve_name(k)
            group, _, field = n.partition(".")
            if n in LOOP_NAMES:
                loop[field] = v
            elif group == "mount":
                mount[field] = v
            else:
                phys[n] = v
        physics = self._physics.set_params(base.physics, phys) if phys else base.physics
        return base._replace(physics=physics, mount=base.mount._replace(**mount), **loop)

    def check_unknowns(self, names: Sequence[str], bounds: Mapping[str, tuple[float, float]]) -> None:
        """FitSpecError for a name without bounds or bounds outside the parameter's physical range."""
        phys = sj.parameter_bounds(sj.paper_params())
        for n in names:
            if n not in bounds:
                raise ident.FitSpecError(f"unknown {n!r} has no bounds; give bounds={{{n!r}: (lo, hi)}}")
            lo, hi = bounds[n]
            b = phys.get(n)
            if b is not None and not (bool(b.holds(lo)) and bool(b.holds(hi))):
                raise ident.FitSpecError(f"bounds of {n} ({lo}, {hi}) leave its physical range {b}; narrow them")


@dataclasses.dataclass
class CalibrationResult:
    """One structural choice's calibration, as ``calibrate`` returns it (``to_dict()``: JSON-ready).

    Attributes:
        structure: the ``Structure`` label, e.g. "reaction" or "paper+mount".
        names: the unknowns' full names, in the order they were solved for.
        start: {name: start value (SI units)}.
        values: {name: calibrated value (SI units)}.
        table: per target key, the paper's value, the tolerance, the model's value at the start and
            at the optimum (exact analysis functions) and the residuals (value - paper) / tol, with
            ``evaluate_targets``' fields plus "model_start" and "residual_start"; empty with
            ``report=False``.
        cost_start: 1/2 sum r^2 of the minimised residuals at the start.
        cost: the same at the optimum (the last accepted point).
        steps: Levenberg-Marquardt steps taken.
        converged: whether optimistix stopped on its tolerances within ``max_steps``.
        seconds: wall time of the calibration (s).
        history: the cost after every step, ``steps`` of them.
    """

    structure: str
    names: list[str]
    start: dict[str, float]
    values: dict[str, float]
    table: dict[str, dict]
    cost_start: float
    cost: float
    steps: int
    converged: bool
    seconds: float
    history: list[float]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _apply(transform: ident.ParameterTransform, u, base: CalibrationPoint) -> CalibrationPoint:
    return cast(CalibrationPoint, transform.apply(u, base))  # CalibrationSpace.set_params keeps the type


def _point_value(space: CalibrationSpace, point: CalibrationPoint, name: str) -> float:
    return float(space.get_param(point, name))


def _residuals_from(outs, targets, settings, weights, smooth, failed, form="linear"):
    res, vals = [], {}
    for t in targets:
        o = outs[t.setup]
        y = t.compute(o, settings, smooth)
        good = o["ok"] & jnp.isfinite(y)
        y_safe = jnp.where(good, y, t.value)
        w = 1.0 if weights is None else float(weights.get(t.key, 1.0))
        if form == "log":
            # every target is a positive quantity: ln(y / paper) in units of ln(1 + tol / paper),
            # equal to (y - paper) / tol to first order at the target
            y_pos = jnp.maximum(y_safe, 1e-3 * t.value)
            r = jnp.log(y_pos / t.value) / np.log1p(t.tolerance / t.value)
        else:
            r = (y_safe - t.value) / t.tolerance
        res.append(jnp.where(good, w * r, failed))
        vals[t.key] = jnp.where(good, y, jnp.inf)
    return jnp.stack(res), vals


def calibration_residuals(
    point: CalibrationPoint,
    structure: Structure,
    targets: Sequence[Target] = PAPER_TARGETS,
    settings: CalibrationSettings | None = None,
    *,
    weights: Mapping[str, float] | None = None,
    smooth: bool = True,
    failed: float = 1e3,
    form: str = "linear",
):
    """(residual vector (len(targets),), {key: model value}): r_i = w_i (y_i - paper_i) / tol_i
    (``form="linear"``) or w_i ln(y_i / paper_i) / ln(1 + tol_i / paper_i) (``form="log"``: the
    same to first order at the target, but a factor 40 off costs ln 40 / ln 1.1 = 39 rather than
    390 tolerances, which keeps Gauss-Newton steps useful far from the paper's numbers).

    A failed or non-finite solve gives the residual ``failed`` for its targets (never a NaN) and
    the value inf.

    Args:
        point: the ``CalibrationPoint`` (physics SI, mount, loop gains) to simulate.
        structure: the ``Structure`` (torque form, mount or not).
        targets: the ``Target`` objects (default ``PAPER_TARGETS``); their set-ups are simulated.
        settings: ``CalibrationSettings`` (default ``CalibrationSettings()``).
        weights: {target key: w_i} (default 1 for every target).
        smooth: use the differentiable surrogates of the sample-time targets (default ``True``).
        failed: the residual of a target whose solve failed or whose value is non-finite (default
            1e3).
        form: "linear" or "log" (default "linear"), as above.

    Returns:
        (r, values): r, shape (len(targets),), in units of each target's tolerance, and
        {key: the model's value in the target's unit (inf where the solve failed)}.

    Raises:
        ValueError: a ``form`` other than "linear" or "log".
    """
    if form not in ("linear", "log"):
        raise ValueError(f"form = {form!r}: use 'linear' or 'log'")
    settings = settings or CalibrationSettings()
    keys = sorted({t.setup for t in targets})
    outs = simulate_setups(point, structure, settings, keys)
    return _residuals_from(outs, targets, settings, weights, smooth, failed, form)


@functools.lru_cache(maxsize=16)
def _evaluator(structure, targets, settings):
    """One jitted program per (structure, targets, settings): a second point reuses it."""
    keys = sorted({t.setup for t in targets})

    @jax.jit
    def both(p):
        outs = simulate_setups(p, structure, settings, keys)
        return (
            _residuals_from(outs, targets, settings, None, False, 1e3),
            _residuals_from(outs, targets, settings, None, True, 1e3),
        )

    return both


def evaluate_targets(point, structure, targets=PAPER_TARGETS, settings=None) -> dict[str, dict]:
    """Per target: paper value, tolerance, the model's value with the exact analysis functions
    ("model", "residual") and with the objective's surrogates ("model_smooth", "residual_smooth");
    one jitted solve of the set-ups.

    Args:
        point: the ``CalibrationPoint`` to evaluate.
        structure: the ``Structure`` (torque form, mount or not).
        targets: the ``Target`` objects (default ``PAPER_TARGETS``).
        settings: ``CalibrationSettings`` (default ``CalibrationSettings()``).

    Returns:
        {key: {"figure", "source", "unit", "paper", "tolerance", "model", "residual",
        "model_smooth", "residual_smooth"}}: values in the target's unit, residuals
        (model - paper) / tolerance (1e3 for a failed solve).
    """
    settings = settings or CalibrationSettings()
    targets = tuple(targets)
    (r_exact, v_exact), (r_smooth, v_smooth) = _evaluator(structure, targets, settings)(point)
    out = {}
    for i, t in enumerate(targets):
        out[t.key] = dict(
            figure=t.figure,
            source=t.source,
            unit=t.unit,
            paper=t.value,
            tolerance=t.tolerance,
            model=float(v_exact[t.key]),
            residual=float(r_exact[i]),
            model_smooth=float(v_smooth[t.key]),
            residual_smooth=float(r_smooth[i]),
        )
    return out


def calibrate(
    structure: Structure | str,
    targets: Sequence[Target] = PAPER_TARGETS,
    *,
    unknowns: Sequence[str] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    start: CalibrationPoint | None = None,
    settings: CalibrationSettings | None = None,
    weights: Mapping[str, float] | None = None,
    max_steps: int = 30,
    rtol: float = 1e-4,
    atol: float = 1e-6,
    progress: Callable[[int, dict[str, float], float], None] | None = None,
    report: bool = True,
    form: str = "log",
) -> CalibrationResult:
    """Calibrate ``unknowns`` (default ``default_unknowns(structure)``) to ``targets`` for one
    structural choice, from ``start`` (default ``CalibrationPoint.paper()``), by Levenberg-Marquardt
    on the transformed unknowns (at most ``max_steps`` steps; optimistix rtol/atol on the step).

    Args:
        structure: the ``Structure`` or its label ("reaction", "euler", "paper", optionally
            "+mount").
        targets: the ``Target`` objects (default ``PAPER_TARGETS``).
        unknowns: the names to calibrate (``CalibrationSpace`` names; default
            ``default_unknowns(structure)``).
        bounds: {name: (lo, hi)} in SI units over ``CALIBRATION_BOUNDS``.
        start: the start ``CalibrationPoint`` (default ``CalibrationPoint.paper()``).
        settings: ``CalibrationSettings`` (default ``CalibrationSettings()``).
        weights: {target key: w_i} (default 1 each).
        max_steps: the most Levenberg-Marquardt steps (default 30).
        rtol: optimistix's relative tolerance on the step (default 1e-4).
        atol: optimistix's absolute tolerance on the step (default 1e-6).
        progress: ``progress(step, values, cost)`` after every step (values: the current unknowns
            in SI units; cost: 1/2 sum r^2 at the last accepted point); default none.
        report: evaluate every target with the exact analysis functions at the start and at the
            optimum (two more solves of all set-ups); default ``True``.
        form: the residuals minimised (``calibration_residuals``; default "log"); the report's
            residuals are always the linear (model - paper) / tol of the exact analysis functions.

    Returns:
        ``CalibrationResult``: the calibrated values (SI), costs, steps, convergence and the
        per-target table.

    Raises:
        identification.FitSpecError: bad input (mount unknowns for a structure without the mount,
            an unknown without bounds, bounds outside the physical range or excluding the start),
            naming the problem.
        sgcmg_jax.UnknownParameterError: a name that names no unknown (a ``KeyError`` listing the
            known parameter names).
        ValueError: an unknown structure label.
    """
    t0 = time.perf_counter()
    structure = Structure.from_label(structure) if isinstance(structure, str) else structure
    settings = settings or CalibrationSettings()
    space = CalibrationSpace()
    names = [space.resolve_name(n) for n in (unknowns or default_unknowns(structure))]
    if not structure.mount and any(n.startswith("mount.") for n in names):
        raise ident.FitSpecError(f"{names}: mount parameters are free but structure {structure.label} has no mount")
    all_bounds = {**CALIBRATION_BOUNDS, **{space.resolve_name(k): v for k, v in (bounds or {}).items()}}
    space.check_unknowns(names, all_bounds)
    transform = ident.ParameterTransform(names, {n: all_bounds[n] for n in names}, space=space)
    point0 = start or CalibrationPoint.paper()
    start_values = {n: _point_value(space, point0, n) for n in names}
    u0 = jnp.asarray(transform.to_unconstrained(start_values, point0))

    def fn(u, _args):
        r, _ = calibration_residuals(
            _apply(transform, u, point0), structure, targets, settings, weights=weights, form=form
        )
        return r, None  # optimistix's (residuals, aux)

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    f_struct = jax.ShapeDtypeStruct((len(targets),), jnp.float64)
    init = eqx.filter_jit(lambda y: solver.init(fn, y, None, {}, f_struct, None, frozenset()))
    step = eqx.filter_jit(lambda y, st: solver.step(fn, y, None, {}, st, frozenset()))
    term = eqx.filter_jit(lambda y, st: solver.terminate(fn, y, None, {}, st, frozenset()))

    # Each LM step evaluates the residuals (and their Jacobian) at the previous trial point and
    # returns the last accepted point with its residuals in st.f_info: the cost comes for free.
    # The first step evaluates the start and accepts it.
    y, st = u0, init(u0)
    history: list[float] = []
    converged, done = False, 0
    for k in range(max_steps):
        y, st, _ = step(y, st)
        done = k + 1
        history.append(float(0.5 * jnp.sum(jnp.square(st.f_info.residual))))
        if progress is not None:
            now = transform.to_physical(y, point0)
            progress(done, {n: float(v) for n, v in now.items()}, history[-1])
        stop, result = term(y, st)
        if bool(stop):
            converged = bool(result == optx.RESULTS.successful)
            break
    best_u, best_cost, cost0 = np.asarray(y), history[-1], history[0]
    point = _apply(transform, jnp.asarray(best_u), point0)
    values = {n: _point_value(space, point, n) for n in names}
    table: dict[str, dict] = {}
    if report:
        before = evaluate_targets(point0, structure, targets, settings)
        after = evaluate_targets(point, structure, targets, settings)
        for key, row in after.items():
            table[key] = {**row, "model_start": before[key]["model"], "residual_start": before[key]["residual"]}
    return CalibrationResult(
        structure=structure.label,
        names=names,
        start=start_values,
        values=values,
        table=table,
        cost_start=cost0,
        cost=best_cost,
        steps=done,
        converged=converged,
        seconds=time.perf_counter() - t0,
        history=history,
    )


def apply_values(values: Mapping[str, float], base: CalibrationPoint | None = None) -> CalibrationPoint:
    """A ``CalibrationPoint`` with named unknowns set (SI units) over ``base`` (default the paper's).

    Args:
        values: {name: value (SI units)}, names as ``CalibrationSpace`` resolves them (model
            parameters, "mount.*", "loop.kp", "loop.ki").
        base: the point to start from (default ``CalibrationPoint.paper()``).

    Returns:
        A new ``CalibrationPoint``; ``base`` is not changed.

    Raises:
        sgcmg_jax.UnknownParameterError: a name that names no unknown.
    """
    return CalibrationSpace().set_params(base or CalibrationPoint.paper(), dict(values))
