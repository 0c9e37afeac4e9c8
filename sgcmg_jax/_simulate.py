"""Simulation of the coupled model with diffrax: outputs on a user time grid, failures surfaced.

Defaults (solver, tolerances) come from the convergence study ``benchmarks/convergence.py``,
recorded in ``docs/model.md`` ("Solver and convergence").
"""

from __future__ import annotations

from typing import Unpack

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ._fields import is_traced
from ._inputs import Inputs, check_inputs
from ._model import N_STATE, STATE_NAMES, STATE_SCALE, ModelArgs, SGCMGModel, derived_outputs, make_args, vector_field
from ._params import SGCMGParams, check_params, params_ok
from ._sensitivity import ErrorControlledForward, make_error_controlled_solve, result_of
from ._settings import DEFAULT_MAX_STEPS, SolverOptions, SolverSettings

REVERSE_CHECKPOINTS = 65_536
"""Checkpoints of the default reverse-mode adjoint (``reverse_adjoint``): every step of a solve
of up to this many steps is kept for the backward pass."""


def reverse_adjoint(max_steps: int | None = DEFAULT_MAX_STEPS) -> diffrax.RecursiveCheckpointAdjoint:
    """The default reverse-mode adjoint: diffrax's ``RecursiveCheckpointAdjoint`` with
    ``min(max_steps, REVERSE_CHECKPOINTS)`` checkpoints.

    diffrax's own default (``checkpoints=None``) keeps O(log max_steps) of them and recomputes the
    forward pass segment by segment.  The recomputed segments round differently from the first pass
    (another XLA program), and on adaptive steps their step sizes drift within the tolerance, so
    the backward pass linearised around a trajectory that was not the one computed; with every
    step checkpointed it linearises around the computed one (docs/model.md, "Reverse mode").  This
    is for correctness, not speed (the costs: docs/performance.md).  A checkpoint is one step's loop state (a few
    hundred bytes here), so 65 536 of them cost tens of MB; longer solves recompute only between
    checkpoints.

    Args:
        max_steps: the solve's step budget (``None``: unbounded).

    Returns:
        ``diffrax.RecursiveCheckpointAdjoint(checkpoints=min(max_steps, REVERSE_CHECKPOINTS))``.
    """
    n = REVERSE_CHECKPOINTS if max_steps is None else max(1, min(int(max_steps), REVERSE_CHECKPOINTS))
    return diffrax.RecursiveCheckpointAdjoint(checkpoints=n)


class SimulationError(RuntimeError):
    """The solver did not reach the end time (max_steps, step size collapse, non-finite state)."""


class Trajectory(eqx.Module):
    """A solved trajectory on the requested time grid.

    ys[:, i] is state ``STATE_NAMES[i]`` in SI units.  ``result`` is diffrax's status (inspect it with
    ``traj.ok`` or ``traj.message`` when ``throw=False``); ``num_steps`` counts accepted steps.
    """

    ts: Float[Array, "... n"]
    ys: Float[Array, "... n 9"]
    result: diffrax.RESULTS
    num_steps: Int[Array, ...]
    num_rejected_steps: Int[Array, ...]
    finite: Array

    @property
    def phi(self):
        return self.ys[..., 0]

    @property
    def psi(self):
        return self.ys[..., 1]

    @property
    def theta(self):
        return self.ys[..., 4]

    @property
    def omega(self):
        return self.ys[..., 5]

    @property
    def xi(self):
        return self.ys[..., 6]

    @property
    def ok(self) -> Array:
        """True where the solve succeeded and every saved state is finite."""
        return (self.result == diffrax.RESULTS.successful) & self.finite

    def state(self, name: str):
        return self.ys[..., STATE_NAMES.index(name)]


def initial_state(
    gimbal_rate: ArrayLike = 0.0,
    theta: ArrayLike = 0.0,
    xi: ArrayLike = 0.0,
    phi: ArrayLike = 0.0,
    psi: ArrayLike = 0.0,
    dphi: ArrayLike = 0.0,
    dpsi: ArrayLike = 0.0,
    spin_angle: ArrayLike = 0.0,
) -> Float[Array, " 9"]:
    """A state vector from named components (SI units); the default is the flywheel at rest in its
    bearings and the gimbal at rest.

    Args:
        gimbal_rate: omega, rad/s.
        theta: gimbal angle, rad.
        xi: LuGre state of the USM contact (Eq. 27), rad.
        phi: rocking angle about x_w (Eq. 3), rad.
        psi: rocking angle about z_s, rad.
        dphi: phi', rad/s.
        dpsi: psi', rad/s.
        spin_angle: flywheel angle (phase of Eq. 6), rad.

    Returns:
        The state, shape (9,), in the order of ``STATE_NAMES`` (the PI loop's integral 0).
    """
    vals = [phi, psi, dphi, dpsi, theta, gimbal_rate, xi, spin_angle, 0.0]
    if not any(is_traced(v) for v in vals) and all(np.ndim(v) == 0 for v in vals):
        return jnp.asarray(np.array([np.float64(v) for v in vals]))  # one transfer, not nine ops
    return jnp.stack([jnp.asarray(v, jnp.float64) for v in vals])


def steady_initial_state(
    params: SGCMGParams,
    inputs: Inputs,
    *,
    t0=0.0,
    gimbal_rate=0.0,
    theta=0.0,
    xi=0.0,
    spin_angle=0.0,
    model: SGCMGModel = SGCMGModel(),
) -> Float[Array, " 9"]:
    """Initial state with the flywheel rocking on its steady unbalance orbit (``synchronous_state``)
    at the stiffness of the operating point (flywheel speed at ``t0``, ``gimbal_rate``), and the
    gimbal as given.  Traceable: gradients flow to the parameters through the orbit.

    Starting on the orbit keeps the ~1 kHz whirl transient of a start at rest out of the solution.

    Args:
        params: ``SGCMGParams``.
        inputs: ``Inputs``; the flywheel speed is read at ``t0``.
        t0: the start time, s.
        gimbal_rate: omega at the start, rad/s (sets the bearing load and so the stiffness).
        theta: gimbal angle, rad.
        xi: LuGre state, rad.
        spin_angle: flywheel angle at the start, rad.
        model: structural options (the stiffness model sets k_phi of the orbit).

    Returns:
        The state, shape (9,), in the order of ``STATE_NAMES``.
    """
    from ._flywheel import synchronous_state
    from ._model import make_args, rotational_stiffness_at

    args = make_args(model, params, inputs)
    spin_rate = inputs.spin_rate(t0)
    k_phi = rotational_stiffness_at(args, jnp.asarray(gimbal_rate, jnp.float64), spin_rate)
    q = synchronous_state(params.flywheel, k_phi, spin_rate, jnp.asarray(spin_angle, jnp.float64))
    return initial_state(
        gimbal_rate=gimbal_rate, theta=theta, xi=xi, phi=q[0], psi=q[1], dphi=q[2], dpsi=q[3], spin_angle=spin_angle
    )


def default_solver() -> diffrax.AbstractSolver:
    """The solver ``simulate`` uses unless given one.

    Returns:
        ``diffrax.Tsit5()``: explicit Runge-Kutta of order 5(4); the solver and tolerance study
        behind this default is benchmarks/results/convergence.md (docs/model.md, Sec. 7).
    """
    return diffrax.Tsit5()


@eqx.filter_jit
def _solve(params, inputs, ts, y0, t0, model, settings: SolverSettings, scale):
    # simulate resolved the defaults: a solver and an adjoint are set
    solver, adjoint = settings.solver, settings.adjoint
    assert solver is not None and adjoint is not None
    rtol, atol, dt0, dtmax = settings.rtol, settings.atol, settings.dt0, settings.dtmax
    max_steps, adaptive, engine = settings.max_steps, settings.adaptive, settings.engine
    args = make_args(model, params, inputs)
    scale_np = np.asarray(scale, dtype=np.float64)  # a constant of the program, never a tracer
    scale = jnp.asarray(scale)  # a static tuple: folded into the program

    def scaled_field(t, z, a):
        return vector_field(t, z * scale, a) / scale

    if adaptive:
        controller = _controller(rtol, atol, dtmax, frozen_rms_norm, inputs.jump_times())
    else:
        controller = diffrax.ConstantStepSize()
    if isinstance(adjoint, ErrorControlledForward):
        return _solve_error_controlled(
            params, inputs, ts, y0, t0, model, solver, rtol, atol, dt0, max_steps, dtmax, scale_np
        ), params_ok(params)
    if engine == "lean":
        return _solve_lean(
            scaled_field, solver, controller, ts, y0 / scale, t0, dt0, args, max_steps, adjoint, scale
        ), params_ok(params)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(scaled_field),
        solver,
        t0=t0,
        t1=ts[-1],
        dt0=dt0,
        y0=y0 / scale,
        args=args,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller,
        max_steps=max_steps,
        adjoint=adjoint,
        throw=False,
    )
    ys = jnp.asarray(sol.ys) * scale  # SaveAt(ts) always saves: ys is never None
    finite = jnp.all(jnp.isfinite(ys))
    # Failed solves leave inf in the unsaved tail; keep them visible (not zero) for inspection.
    return Trajectory(
        ts=ts,
        ys=ys,
        result=sol.result,
        num_steps=sol.stats["num_accepted_steps"],
        num_rejected_steps=sol.stats["num_rejected_steps"],
        finite=finite,
    ), params_ok(params)


def _controller(rtol, atol, dtmax, norm, jump_ts):
    """The PID step-size controller of the adaptive solves, clipped to the inputs' jump times."""
    c = diffrax.PIDController(rtol=rtol, atol=atol, dtmax=dtmax, norm=norm)
    return c if jump_ts is None else diffrax.ClipStepSizeController(c, jump_ts=jump_ts)


def _solve_error_controlled(params, inputs, ts, y0, t0, model, solver, rtol, atol, dt0, max_steps, dtmax, scale):
    # adjoint=ErrorControlledForward(): state and sensitivities as one system (_sensitivity.py)
    dyn, static = eqx.partition((params, inputs), eqx.is_inexact_array)
    jumps = inputs.jump_times()

    def field_of(d):
        p, i = eqx.combine(d, static)
        args = make_args(model, p, i)
        return lambda t, z: vector_field(t, z * scale, args) / scale

    def controller(norm, jump_ts):
        return _controller(rtol, atol, dtmax, frozen_rms_norm if norm is None else norm, jump_ts)

    solve = make_error_controlled_solve(field_of, controller, solver, max_steps, scale, dt0)
    ys, stats = solve(dyn, y0, ts, t0, jumps)
    return Trajectory(
        ts=ts,
        ys=ys,
        result=result_of(stats[0]),
        num_steps=stats[1].astype(jnp.int32),
        num_rejected_steps=stats[2].astype(jnp.int32),
        finite=jnp.all(jnp.isfinite(ys)),
    )


def _solve_lean(field, solver, controller, ts, z0, t0, dt0, args, max_steps, adjoint, scale):
    # engine="lean": the same method, controller and dense output as diffeqsolve, in the lean loop
    # of _stepper.py (equal to diffeqsolve up to rounding; see its docstring and docs/model.md).
    from ._stepper import lean_solve

    reverse = not isinstance(adjoint, diffrax.ForwardMode)
    ys, result, n_acc, n_rej = lean_solve(
        field, solver, controller, ts, z0, args, max_steps=max_steps, reverse=reverse, t0=t0, dt0=dt0
    )
    ys = ys * scale
    return Trajectory(
        ts=ts, ys=ys, result=result, num_steps=n_acc, num_rejected_steps=n_rej, finite=jnp.all(jnp.isfinite(ys))
    )


def frozen_rms_norm(x):
    """RMS error norm with its gradient stopped.

    The step sizes then depend on the parameters only through values, not derivatives: AD gives
    the derivative of the solution on the chosen grid, which converges to the true sensitivity at
    the method's order.  Letting AD see the controller adds the derivative of the step choices,
    which can be far off for weakly sensitive parameters such as the rocking damping (diffrax
    issue #499; docs/model.md, Sec. 7).

    Args:
        x: the error estimate (a PyTree of arrays, on the scaled state).

    Returns:
        Scalar RMS of ``x``, with ``jax.lax.stop_gradient`` applied.
    """
    return jax.lax.stop_gradient(_rms(x))


def _rms(x):
    leaves = jax.tree_util.tree_leaves(x)
    sq = sum(jnp.sum(jnp.square(jnp.abs(v))) for v in leaves)
    n = sum(v.size for v in leaves)
    return jnp.sqrt(sq / n)


def check_tolerance_scale(tolerance_scale) -> tuple[float, ...]:
    """A ``tolerance_scale`` of ``simulate`` checked, as a tuple of 9 floats.

    A tuple because it is static in the compiled solve: folded into the program as the default
    ``STATE_SCALE`` always was (a traced scale rounds differently).

    Args:
        tolerance_scale: 9 positive numbers in the order of ``STATE_NAMES``, or None for
            ``STATE_SCALE``.

    Returns:
        The scale as a tuple of floats.

    Raises:
        ValueError: not 9 numbers, not all finite and positive, or traced.
    """
    if tolerance_scale is None:
        return tuple(float(v) for v in STATE_SCALE)
    if is_traced(tolerance_scale):
        raise ValueError("tolerance_scale must be concrete (numbers, not traced values): it selects the program")
    a = np.asarray(tolerance_scale, dtype=np.float64)
    if a.shape != (N_STATE,):
        raise ValueError(f"tolerance_scale must have shape ({N_STATE},) (order {STATE_NAMES}), got {a.shape}")
    if not bool(np.all(np.isfinite(a) & (a > 0))):
        raise ValueError(f"tolerance_scale must be finite and positive, got {a.tolist()}")
    return tuple(float(v) for v in a)


def simulate(
    params: SGCMGParams,
    inputs: Inputs,
    ts: Float[ArrayLike, " n"],
    *,
    y0: Float[Array, " 9"] | None = None,
    t0=None,
    model: SGCMGModel = SGCMGModel(),
    settings: SolverSettings | None = None,
    **options: Unpack[SolverOptions],
) -> Trajectory:
    """Integrate the coupled SGCMG model and return the state at the times ``ts`` (s).

    Works under ``jit``, ``vmap``, ``grad`` and ``jacfwd``; concrete parameters and inputs are
    validated first (``check_params``, ``check_inputs``) with errors that name the bad value.

    Args:
        params: ``SGCMGParams``, SI units (``paper_params()`` is the paper's set).
        inputs: ``Inputs`` (constants, logged series or steps; optional PI speed loop).
        ts: output times (s), shape (n,), strictly increasing; the solve runs from ``t0`` to
            ``ts[-1]``.
        y0: initial state, shape (9,) in the order of ``STATE_NAMES`` (``initial_state(...)``,
            ``steady_initial_state(...)``); default: everything at rest.
        t0: start time (s); default ``ts[0]``.
        model: structural choices (coupled or constant stiffness, torque variant, friction law).
        settings: the solver settings (``SolverSettings``: solver, tolerances, steps, adjoint,
            failures, engine, tolerance scale); default ``SolverSettings()``.
        **options: fields of ``SolverSettings`` (``rtol=1e-10``, ``adjoint=diffrax.ForwardMode()``,
            ``throw=False``, ...), each replacing the one of ``settings``.

    Returns:
        ``Trajectory``: ``ts`` (n,), ``ys`` (n, 9) in SI units, the solver's ``result``, ``ok`` and
        step counts.

    Raises:
        SimulationError: with ``throw=True``, when the solver fails (with ``describe_failure``'s
            account of why).
        ParameterError: a concrete parameter out of its physical range.
        InputError: a concrete input out of range.
        ValueError: ``ts`` not 1-D, not finite or not strictly increasing; ``y0`` not of shape
            (9,); ``t0`` after ``ts[0]``; ``adaptive=False`` without ``dt0`` or with
            ``ErrorControlledForward``; an unknown ``engine``, or ``engine="lean"`` with constant
            steps or ``max_steps=None``; a bad ``tolerance_scale`` (``check_tolerance_scale``).
    """
    st = (SolverSettings() if settings is None else settings).replace(**options)
    check_params(params)
    check_inputs(inputs, params)
    ts = _checked_times(ts)
    y0, t0 = _checked_start(y0, t0, ts)
    st = st.replace(
        solver=default_solver() if st.solver is None else st.solver,
        adjoint=reverse_adjoint(st.max_steps) if st.adjoint is None else st.adjoint,
    )
    _check_solve_options(st.adjoint, st.adaptive, st.dt0, st.engine, st.max_steps)
    scale = check_tolerance_scale(st.tolerance_scale)
    traj, ok_params = _solve(params, inputs, ts, y0, t0, model, st, scale)
    if not st.throw:
        return traj
    return _thrown_on_failure(traj, ok_params, st.max_steps)


def _checked_times(ts) -> Array:
    """``ts`` as a float64 array; ValueError unless 1-D and non-empty, and (where concrete) finite
    and strictly increasing."""
    ts = jnp.asarray(ts, jnp.float64)
    if ts.ndim != 1 or ts.shape[0] < 1:
        raise ValueError(f"ts must be a 1-D array of output times, got shape {ts.shape}")
    if not is_traced(ts):
        tsn = np.asarray(ts)
        if not np.all(np.isfinite(tsn)):
            raise ValueError("ts contains NaN/inf. Fix: pass finite output times.")
        if tsn.size > 1 and not np.all(np.diff(tsn) > 0):
            raise ValueError("ts must be strictly increasing. Fix: sort the output times and drop duplicates.")
    return ts


def _checked_start(y0, t0, ts: Array) -> tuple[Array, Array]:
    """``(y0, t0)`` as float64: the state (default at rest; ValueError unless of shape (9,)) and the
    start time (default ``ts[0]``; ValueError where a concrete ``t0`` lies after ``ts[0]``)."""
    if y0 is None:
        y0 = initial_state()
    y0 = jnp.asarray(y0, jnp.float64)
    if y0.shape != (N_STATE,):
        raise ValueError(f"y0 must have shape ({N_STATE},) (order {STATE_NAMES}), got {y0.shape}")
    t0 = ts[0] if t0 is None else jnp.asarray(t0, jnp.float64)
    if not (is_traced(ts) or is_traced(t0)) and float(t0) > float(ts[0]):
        raise ValueError(f"t0 = {float(t0)} lies after the first output time {float(ts[0])}. Fix: t0 <= ts[0].")
    return y0, t0


def _check_solve_options(adjoint, adaptive: bool, dt0, engine: str, max_steps) -> None:
    """ValueError for option combinations ``simulate`` cannot run: ``ErrorControlledForward`` or no
    ``dt0`` with constant steps; an unknown ``engine``; ``engine="lean"`` with constant steps or
    without a finite ``max_steps``."""
    if isinstance(adjoint, ErrorControlledForward) and not adaptive:
        raise ValueError("adjoint=ErrorControlledForward() controls adaptive steps: drop adaptive=False")
    if not adaptive and dt0 is None:
        raise ValueError("adaptive=False needs a step size dt0 (s), e.g. dt0=1e-5")
    if engine not in ("diffrax", "lean"):
        raise ValueError(f"engine={engine!r}: use 'diffrax' (default) or 'lean'")
    if engine == "lean":
        if not adaptive:
            raise ValueError("engine='lean' takes adaptive steps only; use engine='diffrax' for adaptive=False")
        if max_steps is None:
            raise ValueError("engine='lean' needs a finite max_steps")


def _thrown_on_failure(traj: Trajectory, ok_params, max_steps) -> Trajectory:
    """``traj`` where the solve succeeded with parameters in range; else ``SimulationError``
    (concrete), or, traced, ``traj`` with ``eqx.error_if`` checks on its states (they raise when the
    compiled program runs)."""
    if is_traced(traj.ys):
        ys = eqx.error_if(
            traj.ys,
            ~ok_params,
            "sgcmg_jax.simulate: parameters out of their physical range (positive inertias, "
            "0 < F_C < F_S, ...). Call sgcmg_jax.check_params on concrete values to see which.",
        )
        ys = eqx.error_if(
            ys,
            ~traj.ok,
            "sgcmg_jax.simulate: the solver did not reach the end time or the state became "
            "non-finite (max_steps too small, step size collapse, or unphysical parameters). "
            "Raise max_steps, loosen rtol, or pass throw=False and inspect Trajectory.result.",
        )
        return eqx.tree_at(lambda tr: tr.ys, traj, ys)
    if not bool(np.all(np.asarray(traj.ok))):
        raise SimulationError(describe_failure(traj, max_steps))
    return traj


def describe_failure(traj: Trajectory, max_steps: int | None = None) -> str:
    """A human-readable account of why a (concrete) solve failed.

    Args:
        traj: the failed ``Trajectory`` (``throw=False``), concrete (not traced).
        max_steps: the step budget it ran with, named in the message.

    Returns:
        One or two sentences: what failed (step budget, solver error, non-finite state), where,
        and what to change.
    """
    res = traj.result
    if res == diffrax.RESULTS.max_steps_reached:
        good = np.isfinite(np.asarray(traj.ys)).all(axis=-1)
        last = float(np.asarray(traj.ts)[good][-1]) if good.any() else float(np.asarray(traj.ts)[0])
        return (
            f"the solver hit max_steps={max_steps} before the end time (reached about t = {last:.6g} s "
            f"of {float(np.asarray(traj.ts)[-1]):.6g} s). The rocking modes near 1 kHz need many steps "
            "per simulated second: raise max_steps, shorten the span, or loosen rtol."
        )
    if res != diffrax.RESULTS.successful:
        return f"the solver failed: {res}. Check the parameters and the step-size settings."
    return (
        "the state became non-finite (NaN/inf) during the solve: the parameters or inputs are "
        "probably unphysical (check_params/check_inputs), or the step size is far too large."
    )


def trajectory_outputs(
    traj: Trajectory, params: SGCMGParams, inputs: Inputs, model: SGCMGModel = SGCMGModel()
) -> dict[str, Float[Array, " n"]]:
    """Derived quantities at the saved times of a trajectory (``derived_outputs`` at each).

    Args:
        traj: a ``Trajectory`` of ``simulate``.
        params: the parameters it was simulated with.
        inputs: its inputs.
        model: its structural options.

    Returns:
        ``{name: array (n,)}``: ``k_phi`` (N m/rad), ``k_radial`` (N/m), ``T_z`` (N m), ``w_st``
        (rad/s), ``drive_torque`` (N m), ``gimbal_acceleration`` (rad/s^2).
    """
    args: ModelArgs = make_args(model, params, inputs)
    return jax.vmap(lambda t, y: derived_outputs(t, y, args))(traj.ts, traj.ys)
