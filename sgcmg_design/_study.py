"""Hardware design studies: bounded design variables by name, one compiled objective, L-BFGS.

A ``Study`` holds the base parameters, the drive, the operating points (flywheel speed, gimbal
rate held by the PI speed loop, or open loop), the simulation settings, an ``Objective`` and the
design variables.  A design variable is either a parameter of ``sgcmg_jax.SGCMGParams`` by name
(``"D_m"``, ``"bearing.preload"``, ``"c_rock"``, ...: ``sgcmg_jax.resolve_name``) or one of the
drive's settings ``DRIVE_VARIABLES`` (USM drive frequency and voltage, speed-loop gains).  Every
variable has bounds ``0 < lo < hi`` inside the parameter's physical range
(``sgcmg_jax.parameter_bounds``); they are enforced by ``identification.ParameterTransform`` (the
project's one constraint layer): the optimiser works on ``u`` with
``log x = log lo + (log hi - log lo) sigmoid(u)``, so every trial design lies inside the bounds.
The number of balls ``Z`` may be a variable: a float while optimising (the continuous relaxation),
then ``round_integers`` re-simulates the neighbouring whole numbers and keeps the better.

Operating point i, with flywheel speed ``Omega_i`` (rpm) and gimbal-rate reference ``r_i``
(deg/s): the drive phase is ``alpha = clip(kp e + ki int e, -pi/2, pi/2)``, ``e = r_i - omega``
(``sgcmg_jax.SpeedLoop``, phase actuator); the flywheel starts on its steady unbalance orbit and
the gimbal at ``r_i`` (``steady_initial_state``).  An open-loop point (``r_i = None``) runs the
drive at the fixed phase ``open_loop_phase_rad`` (Table 2: pi/2) from rest: the same compiled
program with the loop gains multiplied by 0.

All points share one compiled program (``vmap`` over the points), built once per structure
(design variable names, objective, output grid, solver settings) and reused by every study of
that structure in the process: the value, the gradient ``dJ/dx`` (forward or reverse mode
through diffrax, ``Simulation.gradient``) and the gimbal rates of all points come out of one call.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import identification as idn
import sgcmg_jax as sj

from ._objective import DesignError, Objective, aggregate, point_figure, report_figures

DRIVE_VARIABLES: dict[str, tuple[str, str]] = {
    "drive.frequency_Hz": ("Hz", "USM drive frequency f of Eq. 29 (Table 2: 45 kHz)"),
    "drive.voltage_V": ("V", "USM drive voltage V0 of Eq. 29 (Table 2: 400 V)"),
    "loop.kp": ("rad/(rad/s)", "proportional gain of the PI speed loop on the drive phase"),
    "loop.ki": ("rad/(rad/s)/s", "integral gain of the PI speed loop on the drive phase"),
}
"""Design variables that are settings of the drive, not parameters: name -> (unit, meaning)."""

INTEGER_VARIABLES = ("bearing.Z",)
"""Variables that may be declared integer (relaxed to a float, rounded at the end)."""


@dataclasses.dataclass(frozen=True)
class Drive:
    """The drive settings of the study's base design (Table 2; the speed loop of notebook 01).

    Args:
        frequency_Hz: USM drive frequency f of Eq. 29 (Hz; default 45 kHz).
        voltage_V: USM drive voltage V0 of Eq. 29 (V; default 400).
        kp: proportional gain of the PI speed loop on the drive phase (rad/(rad/s); default 5).
        ki: integral gain of the PI speed loop (rad/(rad/s)/s; default 200).
        open_loop_phase_rad: the drive phase of open-loop points (rad; default pi/2, Table 2).
    """

    frequency_Hz: float = 45e3
    voltage_V: float = 400.0
    kp: float = 5.0
    ki: float = 200.0
    open_loop_phase_rad: float = math.pi / 2

    def value(self, name: str) -> float:
        return {
            "drive.frequency_Hz": self.frequency_Hz,
            "drive.voltage_V": self.voltage_V,
            "loop.kp": self.kp,
            "loop.ki": self.ki,
        }[name]

    def array(self) -> np.ndarray:
        return np.array([self.frequency_Hz, self.voltage_V, self.kp, self.ki, self.open_loop_phase_rad])


@dataclasses.dataclass(frozen=True)
class OperatingPoint:
    """One operating point of a study.

    Args:
        rpm: flywheel speed (rpm), in (0, 30000].
        gimbal_rate_deg_s: gimbal-rate reference held by the speed loop (deg/s; default 8); ``None``:
            open loop.
        weight: its weight in the aggregate (dimensionless, > 0; default 1).
    """

    rpm: float
    gimbal_rate_deg_s: float | None = 8.0
    weight: float = 1.0

    @property
    def label(self) -> str:
        how = "open loop" if self.gimbal_rate_deg_s is None else f"{self.gimbal_rate_deg_s:g} deg/s"
        return f"{self.rpm:g} rpm, {how}"


@dataclasses.dataclass(frozen=True)
class Simulation:
    """Per point: simulate ``duration`` s sampled every ``dt`` s; figures over ``t >= t_stable``.

    Args:
        duration: simulated time per point (s; default 0.25).
        dt: sample step of the output (s; default 5e-4).
        t_stable: start of the window the figures are taken over (s; default 0.1).
        rtol: solver relative tolerance, as ``sgcmg_jax.simulate``'s (scaled state; default 1e-8).
        atol: solver absolute tolerance, as ``sgcmg_jax.simulate``'s (default 1e-8).
        max_steps: step budget per solve (default 200 000).
        stiffness: ``sgcmg_jax.SGCMGModel``'s stiffness option (default ``"coupled"``).
        torque: ``sgcmg_jax.SGCMGModel``'s torque option (default ``"reaction"``).
        gradient: ``"forward"`` (default: one tangent per design variable through
            ``diffrax.ForwardMode``; cheaper to compile and, for up to about ten variables, to run) or
            ``"reverse"`` (one backward pass, ``sj.reverse_adjoint``).
    """

    duration: float = 0.25
    dt: float = 5e-4
    t_stable: float = 0.1
    rtol: float = sj.DEFAULT_RTOL
    atol: float = sj.DEFAULT_ATOL
    max_steps: int = 200_000
    stiffness: str = "coupled"
    torque: str = "reaction"
    gradient: str = "forward"

    @property
    def n_t(self) -> int:
        return int(round(self.duration / self.dt)) + 1

    def times(self) -> np.ndarray:
        return np.arange(self.n_t) * self.dt

    def model(self) -> sj.SGCMGModel:
        return sj.SGCMGModel(stiffness=self.stiffness, torque=self.torque)  # type: ignore[arg-type]


@dataclasses.dataclass(frozen=True)
class Variable:
    """A design variable (relaxed, rounded at the end where it is a whole number).

    Args:
        name: canonical name (or a name ``sgcmg_jax.resolve_name`` knows, or one of
            ``DRIVE_VARIABLES``).
        lo: lower bound, in its SI unit (0 < lo < hi).
        hi: upper bound, in its SI unit.
        start: start value (default None: the base design's).
        integer: whether it is a whole number (default False; only ``bearing.Z``).
    """

    name: str
    lo: float
    hi: float
    start: float | None = None
    integer: bool = False


# the drive settings a study may vary, as ``Drive``'s fields
_DRIVE_FIELDS = {"drive.frequency_Hz": "frequency_Hz", "drive.voltage_V": "voltage_V", "loop.kp": "kp", "loop.ki": "ki"}


class _DesignNames(idn.ParameterSpace):
    """The names ``ParameterTransform`` sees in a study: the parameters and ``DRIVE_VARIABLES``,
    on a ``(SGCMGParams, Drive)`` pair; all positive, none paired."""

    def resolve_name(self, name: str) -> str:
        return name if name in DRIVE_VARIABLES else sj.resolve_name(name)

    def get_param(self, base, name: str):
        params, drive = base
        return drive.value(name) if name in DRIVE_VARIABLES else sj.get_param(params, name)

    def set_params(self, base, values):
        params, drive = base
        phys = {k: v for k, v in values.items() if k not in DRIVE_VARIABLES}
        settings = {_DRIVE_FIELDS[k]: v for k, v in values.items() if k in DRIVE_VARIABLES}
        return (sj.set_params(params, phys) if phys else params), dataclasses.replace(drive, **settings)


def resolve_variable(name: str) -> str:
    """Canonical name of a design variable; ``DesignError`` naming the nearest known names."""
    if name in DRIVE_VARIABLES:
        return name
    try:
        return sj.resolve_name(name)
    except sj.UnknownParameterError as exc:
        raise DesignError(
            f"unknown design variable {name!r}: {exc.args[0]}; drive settings are {', '.join(DRIVE_VARIABLES)}"
        ) from None


def variable_unit(name: str) -> str:
    """The SI unit of a design variable (a drive setting or a parameter of ``sj.SGCMGParams``).

    Args:
        name: a canonical design-variable name (``resolve_variable``'s answer).

    Returns:
        Its unit as text, e.g. ``"N"`` for ``bearing.preload`` or ``"V"`` for ``drive.voltage_V``.
    """
    return DRIVE_VARIABLES[name][0] if name in DRIVE_VARIABLES else sj.parameter_units()[name]


# ---------------------------------------------------------------------------------------------
# The compiled objective: a function of the physical design values x (static plan, dynamic arrays)


@dataclasses.dataclass(frozen=True)
class _Plan:
    names: tuple[str, ...]
    objective: Objective
    sim: Simulation


def _rates(x, plan: _Plan, params, drive, points):
    """Gimbal rates (deg/s, shape (m, n_t)) and solver status of every point at design x."""
    vals = dict(zip(plan.names, x))
    phys = {n: v for n, v in vals.items() if n not in DRIVE_VARIABLES}
    p = sj.set_params(params, phys) if phys else params
    freq = vals.get("drive.frequency_Hz", drive[0])
    volt = vals.get("drive.voltage_V", drive[1])
    kp = vals.get("loop.kp", drive[2])
    ki = vals.get("loop.ki", drive[3])
    sim = plan.sim
    ts = jnp.arange(sim.n_t) * sim.dt
    model = sim.model()

    def one(pt):
        rpm, ref, closed = pt[0], pt[1], pt[2]
        loop = sj.SpeedLoop(sj.Signal.constant(ref), kp * closed, ki * closed, "phase")
        phase = jnp.where(closed > 0, 0.0, drive[4])
        inputs = sj.Inputs(
            sj.Signal.constant(rpm), sj.Signal.constant(freq), sj.Signal.constant(volt), sj.Signal.constant(phase), loop
        )
        y0 = sj.steady_initial_state(p, inputs, gimbal_rate=ref * closed, model=model)
        adjoint = diffrax.ForwardMode() if sim.gradient == "forward" else None  # None: sj.reverse_adjoint
        tr = sj.simulate(
            p,
            inputs,
            ts,
            y0=y0,
            model=model,
            rtol=sim.rtol,
            atol=sim.atol,
            max_steps=sim.max_steps,
            adjoint=adjoint,
            throw=False,
        )
        return jnp.degrees(tr.omega), tr.ok

    return jax.vmap(one)(points)


def _objective_x(x, plan: _Plan, params, drive, points):
    rates, ok = _rates(x, plan, params, drive, points)
    ts = jnp.arange(plan.sim.n_t) * plan.sim.dt
    mask = ts >= plan.sim.t_stable
    # one point at a time: a batched least-squares call can hang jaxlib 0.10.2 on several CPU devices
    figs = jax.lax.map(lambda a: point_figure(plan.objective, ts, a[0], mask, a[1]), (rates, points[:, 0]))
    j = aggregate(plan.objective, figs, points[:, 3])
    # a failed solve is an infinitely bad design: the line search backs off from it
    j = jnp.where(jnp.all(ok), j, jnp.inf)
    return j, (figs, rates, ok)


def _value_and_grad_x(x, plan: _Plan, params, drive, points):
    """((J, aux), dJ/dx), by forward or reverse mode as ``plan.sim.gradient`` says."""
    if plan.sim.gradient == "reverse":
        return jax.value_and_grad(_objective_x, has_aux=True)(x, plan, params, drive, points)

    def f(v):
        j, aux = _objective_x(v, plan, params, drive, points)
        return j, (j, aux)

    g, out = jax.jacfwd(f, has_aux=True)(x)
    return out, g


_value_and_grad = eqx.filter_jit(_value_and_grad_x)


@functools.partial(jax.jit, static_argnums=0)
def _objective_of_rates(objective: Objective, ts, rates, mask, rpm, weights):
    # the figures and the aggregate of _objective_x, from given rates (Study.objective_of)
    figs = jax.lax.map(lambda a: point_figure(objective, ts, a[0], mask, a[1]), (rates, rpm))
    return aggregate(objective, figs, weights)


@dataclasses.dataclass
class Evaluation:
    """One simulated design (m operating points, n_t output samples).

    Attributes:
        values: the design, {variable name: value} (SI units).
        objective: objective J (deg/s).
        gradient: dJ/dx (deg/s per unit of each variable), shape (number of variables,).
        figures: the figure of each point (deg/s), shape (m,).
        rates: the gimbal rates (deg/s), shape (m, n_t).
        ok: whether every solve succeeded.
    """

    values: dict[str, float]
    objective: float
    gradient: np.ndarray
    figures: np.ndarray
    rates: np.ndarray
    ok: bool


class Study:
    """A design study (module docstring): operating points, design variables and an objective.

    Args:
        objective: the ``Objective``.
        points: the ``OperatingPoint`` s (at least one).
        variables: the ``Variable`` s (at least one; parameter names or ``DRIVE_VARIABLES``).
        params: the base design (default ``sgcmg_jax.paper_params()``).
        drive: the base design's ``Drive`` (default ``Drive()``: Table 2).
        simulation: the per-point ``Simulation`` settings (default ``Simulation()``).

    Raises:
        DesignError: what cannot be run: no points or variables, unknown names, bounds outside the
            physical range or excluding the start, a stable window the analysis cannot use, harmonics
            above the Nyquist frequency, an integer variable other than ``Z``.
    """

    def __init__(
        self,
        objective: Objective,
        points: Sequence[OperatingPoint],
        variables: Sequence[Variable],
        *,
        params: sj.SGCMGParams | None = None,
        drive: Drive = Drive(),
        simulation: Simulation = Simulation(),
    ):
        self.objective = objective
        self.points = list(points)
        self.params = sj.paper_params() if params is None else params
        self.drive = drive
        self.sim = simulation
        self.variables = [dataclasses.replace(v, name=resolve_variable(v.name)) for v in variables]
        self._check()
        self.names = [v.name for v in self.variables]
        self.transform = idn.ParameterTransform(
            self.names, {v.name: (v.lo, v.hi) for v in self.variables}, space=_DesignNames()
        )
        self._plan = _Plan(tuple(self.names), objective, simulation)
        self.evaluations = 0

    # -- validation ----------------------------------------------------------------------
    def _check(self) -> None:
        sim = self.sim
        if not self.points:
            raise DesignError("no operating points. Fix: give at least one {rpm, gimbal_rate_deg_s}")
        if not self.variables:
            raise DesignError("no design variables. Fix: give at least one name with its bounds")
        if not (sim.dt > 0 and sim.duration > sim.dt):
            raise DesignError(f"simulation: need 0 < dt ({sim.dt}) < duration ({sim.duration}) seconds")
        if not 0 <= sim.t_stable < sim.duration:
            raise DesignError(
                f"simulation: t_stable = {sim.t_stable} s must lie in [0, duration = {sim.duration}) s: "
                "the analysis needs a stable window inside the record"
            )
        if sim.gradient not in ("forward", "reverse"):
            raise DesignError(f"simulation.gradient = {sim.gradient!r}: use 'forward' or 'reverse'")
        for i, pt in enumerate(self.points):
            if not (np.isfinite(pt.rpm) and 0 < pt.rpm <= 30000):
                raise DesignError(f"operating point {i}: rpm = {pt.rpm!r} must lie in (0, 30000]")
            if pt.gimbal_rate_deg_s is not None and not np.isfinite(pt.gimbal_rate_deg_s):
                raise DesignError(f"operating point {i}: gimbal_rate_deg_s = {pt.gimbal_rate_deg_s!r} is not finite")
            if not (np.isfinite(pt.weight) and pt.weight > 0):
                raise DesignError(f"operating point {i}: weight = {pt.weight!r} must be > 0")
            window = sim.duration - sim.t_stable
            rev = 60.0 / pt.rpm
            if window < rev:
                raise DesignError(
                    f"operating point {i} ({pt.label}): the stable window {window:.4g} s holds less than one "
                    f"flywheel revolution ({rev:.4g} s), so the fluctuation cannot be computed. Fix: lengthen "
                    "duration or lower t_stable"
                )
            f_h = self.objective.harmonic * pt.rpm / 60.0 if self.objective.metric == "harmonic" else 3 * pt.rpm / 60.0
            if f_h >= 0.5 / sim.dt:
                raise DesignError(
                    f"operating point {i} ({pt.label}): the {f_h:.4g} Hz line lies at or above the Nyquist frequency "
                    f"{0.5 / sim.dt:.4g} Hz of dt = {sim.dt} s. Fix: lower dt"
                )
        phys = sj.parameter_bounds()
        seen = set()
        for v in self.variables:
            if v.name in seen:
                raise DesignError(f"design variable {v.name} is given twice")
            seen.add(v.name)
            if v.name == "friction.F_C":
                raise DesignError(
                    "friction.F_C cannot be a design variable: it is tied to F_S (F_C < F_S). Fix: design F_S"
                )
            if v.integer and v.name not in INTEGER_VARIABLES:
                raise DesignError(f"{v.name} cannot be integer; only {', '.join(INTEGER_VARIABLES)} can")
            if not (np.isfinite(v.lo) and np.isfinite(v.hi) and 0 < v.lo < v.hi):
                raise DesignError(f"bounds of {v.name} must satisfy 0 < lo < hi, got ({v.lo}, {v.hi})")
            if v.name in phys:
                b = phys[v.name]
                out = (b.lo is not None and (v.lo < b.lo or (b.lo_open and v.lo == b.lo))) or (
                    b.hi is not None and (v.hi > b.hi or (b.hi_open and v.hi == b.hi))
                )
                if out:
                    raise DesignError(
                        f"bounds ({v.lo:g}, {v.hi:g}) of {v.name} leave its physical range "
                        f"{b.describe(variable_unit(v.name))}. Fix: narrow them"
                    )
            start = self._base_value(v.name) if v.start is None else v.start
            if not v.lo < start < v.hi:
                raise DesignError(
                    f"bounds ({v.lo:g}, {v.hi:g}) {variable_unit(v.name)} of {v.name} exclude its start "
                    f"{start:g}{' (the base design)' if v.start is None else ''}. Fix: widen the bounds or give "
                    "a start inside them"
                )
        try:
            sj.check_params(self._with(self.start_values())[0])
            sj.check_inputs(sj.Inputs.constant(drive_frequency_Hz=self.drive.frequency_Hz), self.params)
            if "drive.frequency_Hz" in seen:
                v = next(v for v in self.variables if v.name == "drive.frequency_Hz")
                fn, zeta = float(self.params.usm.f_n), float(self.params.usm.zeta)
                if v.lo <= fn * (1 + zeta) and v.hi >= fn * (1 - zeta):
                    raise DesignError(
                        f"bounds ({v.lo:g}, {v.hi:g}) Hz of drive.frequency_Hz reach the stator resonance band "
                        f"f_n (1 +- zeta) = {fn:g} Hz (1 +- {zeta:g}), where Eq. 29 breaks down. Fix: keep "
                        "the drive frequency above it (the paper drives at 45 kHz)"
                    )
        except (sj.ParameterError, sj.InputError) as exc:
            raise DesignError(f"the start design or the bounds are not physical: {exc}") from None

    def _base_value(self, name: str) -> float:
        return self.drive.value(name) if name in DRIVE_VARIABLES else float(sj.get_param(self.params, name))

    def _with(self, values: Mapping[str, float]) -> tuple[sj.SGCMGParams, Drive]:
        phys = {k: v for k, v in values.items() if k not in DRIVE_VARIABLES}
        params = sj.set_params(self.params, phys) if phys else self.params
        key = {"drive.frequency_Hz": "frequency_Hz", "drive.voltage_V": "voltage_V", "loop.kp": "kp", "loop.ki": "ki"}
        drive = dataclasses.replace(self.drive, **{key[k]: float(v) for k, v in values.items() if k in DRIVE_VARIABLES})
        return params, drive

    # -- evaluation ----------------------------------------------------------------------
    def start_values(self) -> dict[str, float]:
        return {v.name: float(self._base_value(v.name) if v.start is None else v.start) for v in self.variables}

    def points_array(self) -> np.ndarray:
        return np.array(
            [
                [
                    p.rpm,
                    0.0 if p.gimbal_rate_deg_s is None else math.radians(p.gimbal_rate_deg_s),
                    0.0 if p.gimbal_rate_deg_s is None else 1.0,
                    p.weight,
                ]
                for p in self.points
            ]
        )

    def evaluate(self, values: Mapping[str, float]) -> Evaluation:
        """Simulate every point at the design ``values`` (the variables' names; others at the base)."""
        x = jnp.asarray([float(values[n]) for n in self.names])
        (j, (figs, rates, ok)), g = _value_and_grad(
            x, self._plan, self.params, jnp.asarray(self.drive.array()), jnp.asarray(self.points_array())
        )
        self.evaluations += 1
        return Evaluation(
            {n: float(v) for n, v in zip(self.names, np.asarray(x))},
            float(j),
            np.asarray(g),
            np.asarray(figs),
            np.asarray(rates),
            bool(np.all(np.asarray(ok))),
        )

    def values_of(self, u) -> dict[str, float]:
        base = (self.params, self.drive)
        return {k: float(v) for k, v in self.transform.to_physical(jnp.asarray(u), base).items()}

    def u_of(self, values: Mapping[str, float]) -> np.ndarray:
        return self.transform.to_unconstrained(values, (self.params, self.drive))

    def evaluate_u(self, u) -> tuple[Evaluation, np.ndarray]:
        """The evaluation at ``values_of(u)`` and dJ/du (chain rule through the transform)."""
        if getattr(self, "_x_of_u", None) is None:
            base = (self.params, self.drive)
            x_of_u = lambda v: jnp.stack([self.transform.to_physical(v, base)[n] for n in self.names])  # noqa: E731
            self._x_of_u = jax.jit(lambda v: (x_of_u(v), jax.jacfwd(x_of_u)(v)))
        x, dxdu = (np.asarray(a) for a in self._x_of_u(jnp.asarray(u, jnp.float64)))
        ev = self.evaluate(dict(zip(self.names, x)))
        return ev, dxdu.T @ ev.gradient

    def objective_of(self, ev: Evaluation, objective: Objective | None = None) -> float:
        """J (deg/s) of an evaluation's gimbal rates under ``objective`` (default the study's own), the
        points, weights and stable window being the study's: another metric or temperature compared
        on the same simulations, with no new simulation program (no derivative either).

        Args:
            ev: an ``Evaluation`` of this study (its ``rates``, shape (m, n_t), and ``ok``).
            objective: the ``Objective`` to apply (default ``self.objective``).

        Returns:
            J in deg/s (``inf`` where a solve of ``ev`` failed, as in the optimiser).
        """
        obj = self.objective if objective is None else objective
        ts = self.sim.times()
        pts = self.points_array()
        j = float(
            _objective_of_rates(
                obj,
                jnp.asarray(ts),
                jnp.asarray(ev.rates),
                jnp.asarray(ts >= self.sim.t_stable),
                jnp.asarray(pts[:, 0]),
                jnp.asarray(pts[:, 3]),
            )
        )
        return j if ev.ok else math.inf

    def figures_table(self, ev: Evaluation) -> list[dict[str, Any]]:
        """Per point: its label and every figure of ``report_figures``."""
        ts = self.sim.times()
        mask = ts >= self.sim.t_stable
        rows = []
        for pt, w in zip(self.points, ev.rates):
            figs = report_figures(ts, w, mask, pt.rpm, self.objective.amplitude_temperature)
            rows.append({"point": pt.label, "rpm": pt.rpm, **figs})
        return rows
