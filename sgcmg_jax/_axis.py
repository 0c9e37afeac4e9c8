"""A one-degree-of-freedom friction axis: inertia, viscous + Coulomb (+ Stribeck, + LuGre) friction.

This is the model class of friction-dominated drives such as the EMPS benchmark (Janot, Gautier and
Brunot 2019) and the HSM150 servo: the measurable cousin of the USM gimbal, built from the same
LuGre element (``_friction``).  The coordinate q is generic: metres for a linear axis (force in N,
inertia in kg), radians for a rotary one (torque in N m, inertia in kg m^2).

Equation of motion (the EMPS benchmark's model class, with its friction generalised)::

    M q'' = F_in(t) - F_f(q', z) - F_0

    friction="none":      F_f = 0 (the no-friction baseline: F_C, F_v and the rest unused)
    friction="coulomb":   F_f = F_C sgn(v) + F_v v
    friction="stribeck":  F_f = g(v) sgn(v) + F_v v,          g = F_C + (F_S - F_C) exp(-(v/v_s)^2)
    friction="lugre":     F_f = sigma0 z + sigma1 z' + F_v v,  z' = v - sigma0 |v| z / g(v)

(Canudas de Wit et al. 1995, Eqs. 3-5; the Stribeck curve is Eq. 28 of Pan et al.).  sgn and |.| are
smoothed with width ``eps_v`` (``smooth_sign``, ``smooth_abs``).  The input force F_in is either a
recorded signal (open loop) or the output of a known controller acting on the simulated state,
which is how a closed-loop log is simulated without drift: ``PDLoop`` evaluates the loop law
continuously on the true state, ``SampledPDLoop`` (``_sampled``) as a digital controller does, at
the samples, with its own velocity estimate and the command held between samples.

State y = (q, v, z): position (m | rad), velocity (m/s | rad/s), bristle deflection (m | rad; only
"lugre" moves it).
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._fields import Constraint, documented, f64, is_traced, param
from ._friction import lugre_force, lugre_state_rate, smooth_sign, stribeck_curve
from ._params import check_params, parameter_units, params_from_dict, params_ok, params_to_dict, set_params
from ._sampled import SampledPDLoop, simulate_sampled

AXIS_STATE_NAMES = ("q", "v", "z")
"""State of the 1-DOF friction axis: position q (m or rad), velocity v (m/s or rad/s) and the LuGre
bristle state z (unit of q)."""
AXIS_FRICTION = ("none", "coulomb", "stribeck", "lugre")
"""The friction laws of ``AxisModel(friction=...)``: none, Coulomb + viscous, Stribeck (static
curve), LuGre (dynamic, the same element as the gimbal's)."""


@documented
class AxisParams(eqx.Module):
    """Parameters of the friction axis (linear unit | rotary unit).  Names are flat (``"inertia"``).

    F_C <= F_S where the Stribeck curve is used ("stribeck", "lugre"); equality is allowed (the
    gimbal's ``FrictionParams`` needs F_C < F_S): F_S = F_C is the Coulomb limit of the Stribeck
    law (no breakaway peak), a law that a measured drive may well follow, and g(v) >= F_C > 0 keeps
    the LuGre state equation regular there.  "none" and "coulomb" do not use F_S, so it is only
    bounded there (F_S > 0: F_S / sigma0 is the solver's scale of the bristle state z).
    """

    what: ClassVar[str] = "axis parameters"

    inertia: Float[Array, ""] = param(1.0, "kg | kg m^2", gt=0, doc="moving mass M | moment of inertia J")
    viscous: Float[Array, ""] = param(0.0, "N s/m | N m s/rad", ge=0, doc="viscous coefficient F_v")
    F_C: Float[Array, ""] = param(1.0, "N | N m", gt=0, doc="Coulomb friction level")
    F_S: Float[Array, ""] = param(1.5, "N | N m", gt=0, doc='static friction level; "stribeck" and "lugre"')
    v_s: Float[Array, ""] = param(0.01, "m/s | rad/s", gt=0, doc="Stribeck velocity")
    sigma0: Float[Array, ""] = param(1e5, "N/m | N m/rad", gt=0, doc='LuGre bristle stiffness; "lugre" only')
    sigma1: Float[Array, ""] = param(0.0, "N s/m | N m s/rad", ge=0, doc='LuGre bristle damping; "lugre"')
    offset: Float[Array, ""] = param(
        0.0, "N | N m", doc="constant force F_0 opposing positive motion, any sign (gravity, cable, bias)"
    )
    eps_v: Float[Array, ""] = param(
        1e-4,
        "m/s | rad/s",
        gt=0,
        doc="smoothing width of sgn and |.|, a numerical parameter: it must be small compared with "
        "the velocities that matter (halving it must not move the result)",
    )

    constraints: ClassVar[tuple[Constraint, ...]] = (
        Constraint(
            "F_S",
            lambda g, xp: g("F_S") >= g("F_C"),
            "static friction must be >= Coulomb friction ({F_C})",
            only=("stribeck", "lugre"),
        ),
    )


AXIS_PARAMETER_UNITS: dict[str, str] = parameter_units(AxisParams)


# The axis's names for the generic functions of ``_params`` (kept so that no caller breaks).


def axis_params_to_dict(p: AxisParams) -> dict[str, float]:
    """``params_to_dict`` of an ``AxisParams``: ``{name: float}`` in SI units."""
    return params_to_dict(p)


def axis_params_from_dict(d, base: AxisParams | None = None, friction: str | None = None) -> AxisParams:
    """``params_from_dict`` for the axis: ``AxisParams`` from ``{name: value}`` (SI units), missing
    names from ``base`` (default ``AxisParams()``), validated (``check_axis_params(..., friction)``;
    ``friction=None`` applies every constraint, F_C <= F_S included).  Unknown names: ``KeyError``;
    out-of-range values: ``ParameterError``."""
    return params_from_dict(d, AxisParams() if base is None else base, friction=friction)


def set_axis_params(p: AxisParams, values) -> AxisParams:
    """Copy of ``p`` with the named leaves replaced (values may be traced); ``set_params``."""
    return set_params(p, values)


def check_axis_params(p: AxisParams, friction: str = "lugre") -> AxisParams:
    """Raise ``ParameterError`` naming every out-of-range value (concrete values only); ``check_params``."""
    return check_params(p, friction)


def axis_params_ok(p: AxisParams, friction: str | None = None) -> Array:
    """Traced boolean of every check of ``check_axis_params`` (for ``eqx.error_if``); ``params_ok``."""
    return params_ok(p, friction)


class PDLoop(eqx.Module):
    """The cascade position/velocity loop of the EMPS benchmark, in controller units.

    command u = kv (kp (r - q) - q') + d(t), force F_in = gain * clip(u, -saturation, saturation).
    kp: position gain (1/s); kv: velocity gain (controller unit s/m | s/rad); gain: drive gain
    (N per controller unit, the EMPS ``gtau`` in N/V); saturation: command limit (controller unit);
    d(t): an exogenous command added to the loop's (test pulses; ``AxisInputs.disturbance``).
    """

    kp: Float[Array, ""] = eqx.field(converter=f64)
    kv: Float[Array, ""] = eqx.field(converter=f64)
    gain: Float[Array, ""] = eqx.field(converter=f64)
    saturation: Float[Array, ""] = eqx.field(converter=f64, default=np.inf)


class AxisInputs(eqx.Module):
    """Recorded signals on a sample grid, linearly interpolated in time.

    ts: sample times (s), increasing.  force: applied force/torque (N | N m) for an open-loop axis.
    reference, disturbance: loop reference position (m | rad) and exogenous command (controller
    unit) for a closed-loop axis (``loop`` set: a continuous ``PDLoop`` or a ``SampledPDLoop``,
    whose controller reads them at the simulation's output times).  Unused signals are zeros.
    """

    ts: Float[Array, " n"]
    force: Float[Array, " n"]
    reference: Float[Array, " n"]
    disturbance: Float[Array, " n"]
    loop: PDLoop | SampledPDLoop | None = None

    @staticmethod
    def open_loop(ts, force) -> AxisInputs:
        ts = f64(ts)
        return AxisInputs(ts, f64(force), jnp.zeros_like(ts), jnp.zeros_like(ts), None)

    @staticmethod
    def closed_loop(ts, reference, loop: PDLoop | SampledPDLoop, disturbance=None) -> AxisInputs:
        ts = f64(ts)
        d = jnp.zeros_like(ts) if disturbance is None else f64(disturbance)
        return AxisInputs(ts, jnp.zeros_like(ts), f64(reference), d, loop)


class AxisModel(eqx.Module):
    """Structural choice: ``friction`` in "none" | "coulomb" | "stribeck" | "lugre" (static: it changes
    the code)."""

    friction: str = eqx.field(static=True, default="lugre")

    def __check_init__(self):
        if self.friction not in AXIS_FRICTION:
            raise ValueError(f"friction={self.friction!r}: use one of {AXIS_FRICTION}")


def axis_friction(v, z, p: AxisParams, model: AxisModel):
    """(friction force F_f, bristle rate z') at velocity v and bristle state z."""
    if model.friction == "none":
        return jnp.zeros_like(v), jnp.zeros_like(z)
    if model.friction == "coulomb":
        return p.F_C * smooth_sign(v, p.eps_v) + p.viscous * v, jnp.zeros_like(z)
    if model.friction == "stribeck":
        f_f = stribeck_curve(v, p.F_C, p.F_S, p.v_s) * smooth_sign(v, p.eps_v) + p.viscous * v
        return f_f, jnp.zeros_like(z)
    zdot = lugre_state_rate(v, z, p.sigma0, p.F_C, p.F_S, p.v_s, p.eps_v)
    return lugre_force(v, z, zdot, p.sigma0, p.sigma1, p.viscous), zdot


def axis_input_force(t, q, v, inputs: AxisInputs):
    """F_in at time t and state (q, v): the recorded force, or the continuous loop's output."""
    if isinstance(inputs.loop, SampledPDLoop):
        raise TypeError("axis_input_force: a SampledPDLoop's force depends on past samples; simulate_axis runs it")
    if inputs.loop is None:
        return jnp.interp(t, inputs.ts, inputs.force)
    lp = inputs.loop
    r, d = jnp.interp(t, inputs.ts, inputs.reference), jnp.interp(t, inputs.ts, inputs.disturbance)
    u = lp.kv * (lp.kp * (r - q) - v) + d
    return lp.gain * jnp.clip(u, -lp.saturation, lp.saturation)


def axis_rate(y: Float[Array, " 3"], force, p: AxisParams, model: AxisModel) -> Float[Array, " 3"]:
    """dy/dt of y = (q, v, z) under the input force ``force`` (N | N m)."""
    v, z = y[1], y[2]
    f_f, zdot = axis_friction(v, z, p, model)
    return jnp.stack([v, (force - f_f - p.offset) / p.inertia, zdot])


def axis_vector_field(t, y: Float[Array, " 3"], args) -> Float[Array, " 3"]:
    """dy/dt of y = (q, v, z); args = (AxisParams, AxisInputs, AxisModel)."""
    p, inputs, model = args
    return axis_rate(y, axis_input_force(t, y[0], y[1], inputs), p, model)


class AxisTrajectory(eqx.Module):
    """Solved axis trajectory at ``ts``: ys[:, (q, v, z)], the input force, and solver status."""

    ts: Float[Array, " n"]
    ys: Float[Array, "n 3"]
    force: Float[Array, " n"]
    result: diffrax.RESULTS
    num_steps: Int[Array, ""]
    finite: Array

    @property
    def q(self):
        return self.ys[..., 0]

    @property
    def v(self):
        return self.ys[..., 1]

    @property
    def z(self):
        return self.ys[..., 2]

    @property
    def ok(self):
        return (self.result == diffrax.RESULTS.successful) & self.finite


def axis_default_solver(model: AxisModel) -> diffrax.AbstractSolver:
    """Tsit5.  With LuGre the bristle relaxes at sigma0 |v| / g(v) (1e4 /s on EMPS), which bounds an
    explicit method's step; an implicit solver (``diffrax.Kvaerno5()``, pass it as ``solver``) takes
    fewer steps there, but forward-mode sensitivities through its Newton iterations failed with a
    singular linear solve (NaN) when a step was rejected, so the fits use Tsit5."""
    return diffrax.Tsit5()


@eqx.filter_jit
def _axis_solve(params, inputs, ts, y0, model, solver, rtol, atol, max_steps, adjoint):
    from ._simulate import frozen_rms_norm

    args = (params, inputs, model)
    # velocity and position scales differ by orders of magnitude: tolerances on a scaled state
    scale = jnp.stack([jnp.asarray(1.0), jnp.asarray(1.0), jax.lax.stop_gradient(params.F_S / params.sigma0)])

    def field(t, x, a):
        return axis_vector_field(t, x * scale, a) / scale

    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        solver,
        t0=ts[0],
        t1=ts[-1],
        dt0=None,
        y0=y0 / scale,
        args=args,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol, norm=frozen_rms_norm),
        max_steps=max_steps,
        adjoint=adjoint,
        throw=False,
    )
    ys = jnp.asarray(sol.ys) * scale  # SaveAt(ts) always saves: ys is never None
    force = jax.vmap(lambda t, y: axis_input_force(t, y[0], y[1], inputs))(ts, ys)
    steps = sol.stats["num_accepted_steps"]
    return AxisTrajectory(ts, ys, force, sol.result, steps, jnp.all(jnp.isfinite(ys)))


@eqx.filter_jit
def _axis_sampled_solve(params, inputs, ts, y0, model, solver, substeps, rtol, atol, max_steps, adjoint):
    from ._simulate import frozen_rms_norm

    lp = inputs.loop
    scale = jnp.stack([jnp.asarray(1.0), jnp.asarray(1.0), jax.lax.stop_gradient(params.F_S / params.sigma0)])

    def field(t, x, a):
        (p, mdl), force = a
        return axis_rate(x * scale, force, p, mdl) / scale

    def controller(state, sample, x, h):
        return lp(state, sample, x[0] * scale[0], x[1] * scale[1], h)

    # the controller reads the reference and the exogenous command at its samples, the output times
    r = jnp.interp(ts, inputs.ts, inputs.reference)
    d = jnp.interp(ts, inputs.ts, inputs.disturbance)
    state0 = lp.init(y0[0], y0[1], ts[1] - ts[0], r[0], d[0])
    xs, force, ok = simulate_sampled(
        field,
        (params, model),
        controller,
        state0,
        (r, d),
        ts,
        y0 / scale,
        solver=solver,
        substeps=substeps,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        adjoint=adjoint,
        norm=frozen_rms_norm,
    )
    ys = xs * scale
    n_steps = jnp.asarray((ts.shape[0] - 1) * (substeps or 0))  # adaptive: the steps are not counted
    result = diffrax.RESULTS.where(ok, diffrax.RESULTS.successful, diffrax.RESULTS.max_steps_reached)
    return AxisTrajectory(ts, ys, force, result, n_steps, jnp.all(jnp.isfinite(ys)))


def simulate_axis(
    params: AxisParams,
    inputs: AxisInputs,
    ts: Float[Array, " n"],
    *,
    y0: Float[Array, " 3"] | None = None,
    model: AxisModel = AxisModel(),
    solver: diffrax.AbstractSolver | None = None,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    max_steps: int = 1_000_000,
    adjoint: diffrax.AbstractAdjoint | None = None,
    throw: bool = True,
    substeps: int | None = None,
) -> AxisTrajectory:
    """Integrate the friction axis from ``y0`` = (q, v, z) at ``ts[0]`` and return it at ``ts``.

    Works under jit/vmap/grad/jacfwd (``adjoint=diffrax.ForwardMode()`` for jacfwd).

    Args:
        params: ``AxisParams`` (SI units).
        inputs: ``AxisInputs``: the force (open loop) or the reference of a ``PDLoop``.
        ts: output times (s), shape (n,), strictly increasing.
        y0: initial state (q, v, z), shape (3,) (``AXIS_STATE_NAMES``); default at rest.
        model: ``AxisModel`` (the friction law, ``AXIS_FRICTION``).
        solver: a diffrax solver; default Tsit5.
        rtol: relative tolerance (default 1e-7).
        atol: absolute tolerance on (q, v) in SI units and on z in units of F_S / sigma0 (the
            bristle's presliding deflection); default 1e-9.
        max_steps: step budget (default 1e6).
        adjoint: diffrax adjoint; ``diffrax.ForwardMode()`` for ``jax.jacfwd``.
        throw: raise ``SimulationError`` on a failed solve (default); ``False`` returns failures
            in ``AxisTrajectory.ok`` (batched use).
        substeps: a ``SampledPDLoop`` only (``inputs.loop``): the controller samples at ``ts``
            and the axis is integrated over each interval with the held force, by ``substeps``
            equal steps of ``solver`` (fixed step), or adaptively to ``rtol``/``atol`` (None,
            default; ``max_steps`` then bounds each interval's solve).

    Returns:
        ``AxisTrajectory``: the states at ``ts``, shape (n, 3), the input force (for a
        ``SampledPDLoop`` the force held over [t_k, t_{k+1})), and the solver's status.

    Raises:
        ValueError: ``ts`` is not 1-D with at least 2 times, or ``substeps`` not a whole number >= 1.
        SimulationError: the solve failed (``throw=True``).
    """
    from ._simulate import SimulationError, reverse_adjoint

    check_axis_params(params, model.friction)
    ts = jnp.asarray(ts, jnp.float64)
    if ts.ndim != 1 or ts.shape[0] < 2:
        raise ValueError(f"ts must be a 1-D array of at least 2 output times, got shape {ts.shape}")
    y0 = jnp.zeros(3) if y0 is None else jnp.asarray(y0, jnp.float64)
    solver = axis_default_solver(model) if solver is None else solver
    if isinstance(inputs.loop, SampledPDLoop):
        if substeps is not None and (int(substeps) != substeps or substeps < 1):
            raise ValueError(f"substeps={substeps}: a whole number of solver steps per sample >= 1, or None (adaptive)")
        per_interval = min(max_steps, 4096)  # one sample interval's budget
        adjoint = reverse_adjoint(per_interval) if adjoint is None else adjoint
        tr = _axis_sampled_solve(params, inputs, ts, y0, model, solver, substeps, rtol, atol, per_interval, adjoint)
    else:
        adjoint = reverse_adjoint(max_steps) if adjoint is None else adjoint
        tr = _axis_solve(params, inputs, ts, y0, model, solver, rtol, atol, max_steps, adjoint)
    if throw and not is_traced(tr.ys) and not bool(tr.ok):
        raise SimulationError(
            f"simulate_axis: the solver failed ({tr.result}) or the state became non-finite. "
            "Raise max_steps, loosen rtol, or check the parameters (check_axis_params)."
        )
    return tr
