"""The coupled SGCMG vector field (Section III.F, Fig. 9) and its "normal" constant-stiffness twin.

State y (9,), SI units:
  0 phi, 1 psi           flywheel rocking angles (rad)                      Eq. 3
  2 phi', 3 psi'         their rates (rad/s)
  4 theta                gimbal angle (rad), what the encoder measures
  5 omega                gimbal rate (rad/s)
  6 xi                   LuGre internal state of the USM contact (rad)     Eq. 27
  7 spin angle           flywheel angle, integral of Omega (rad)            phase of Eq. 6
  8 rate-error integral  of the optional PI speed loop (rad)

The coupling: the gimbal rate sets the bearing load (Eq. 10) and so the stiffness (Eqs. 22, 24) of
the rocking equations (Eq. 23); the rocking motion passes the torque T_z to the gimbal (Eq. 26).
"""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._bearing import deflection_coefficient, gyroscopic_radial_load, rotational_stiffness
from ._flywheel import TorqueModel, gimbal_disturbance_torque, rocking_acceleration
from ._friction_laws import FrictionLaw, LuGre, contact_coefficients, friction_law
from ._inputs import Inputs
from ._params import SGCMGParams
from ._usm import stator_wave_speed

STATE_NAMES = ("phi", "psi", "dphi", "dpsi", "theta", "omega", "xi", "spin_angle", "rate_error_integral")
"""Names of the 9 state components, in the order of the state vector ``y`` (docs/model.md, Sec. 1):
rocking angles phi, psi (Eq. 3) and their rates, gimbal angle theta and rate omega, the LuGre state
xi (Eq. 27), the flywheel angle (phase of Eq. 6) and the integral of the PI loop's rate error."""
STATE_UNITS = ("rad", "rad", "rad/s", "rad/s", "rad", "rad/s", "rad", "rad", "rad")
"""SI unit of each state component, aligned with ``STATE_NAMES``."""
N_STATE = len(STATE_NAMES)
# Typical magnitudes, used to scale the state so one absolute tolerance fits all components
# (the rocking angles are ~1e-6 rad while the gimbal angle is ~1 rad).
STATE_SCALE = (1e-6, 1e-6, 1e-3, 1e-3, 1.0, 1e-2, 1e-5, 1.0, 1.0)
"""Typical magnitude of each state component (units of ``STATE_UNITS``): the solver's error norm
divides the state by it, so that one ``atol`` fits the ~1e-6 rad rocking and the ~1 rad gimbal angle."""
# The rocking (components 0-3) 100x coarser: what the gimbal sees of it is the torque T_z, and a
# rocking error of 1e-6 of its amplitude moves the gimbal angle by less than the solver's own error.
GIMBAL_TOLERANCE_SCALE = (1e-4, 1e-4, 1e-1, 1e-1, 1.0, 1e-2, 1e-5, 1.0, 1.0)
"""``STATE_SCALE`` with the rocking angles and rates (components 0-3) 100x coarser, for solves whose
outputs are the gimbal's angle and rate (``simulate(..., tolerance_scale=GIMBAL_TOLERANCE_SCALE)``;
the gimbal fits use it).

Components 4-8 (the gimbal angle and rate, the LuGre state, the spin angle, the PI integral) keep
``STATE_SCALE``'s magnitudes, so the error norm measures them as the default does; the rocking is
controlled only to ~1e-6 of its amplitude (not 1e-8), so a solve takes fewer steps.  What the
gimbal sees of the rocking is the torque T_z, so its angle stays within the solver's own error;
its rate carries the rocking's ripple and is held less tightly.  Keep ``STATE_SCALE`` for studies
of the rocking (Campbell maps, transients, the sweep's figures).  Step counts and errors at both
scales: docs/model.md ("Solver and convergence") and docs/performance.md."""


GIMBAL_FRICTION = ("lugre", "quasistatic", "taylor")
"""The laws of ``FRICTION_LAWS`` the paper writes for the USM contact (Eqs. 26-28, 32, 33): the
choices of ``SGCMGModel(friction=...)``."""


def _gimbal_law(law) -> FrictionLaw:
    return friction_law(law, GIMBAL_FRICTION)


class SGCMGModel(eqx.Module):
    """Structural choices of the model (static: they change control flow, not values).

    stiffness: ``"coupled"`` (Hertz stiffness fed by the gimbal rate, Eqs. 10, 22, 24) or
        ``"constant"`` (the paper's "normal" model, k_phi = flywheel.k_phi_normal).
    torque: how T_z is formed (``"reaction"`` default, ``"euler"``, ``"paper"``; see
        ``gimbal_disturbance_torque``).
    friction: the law at the stator/rotor contact, a ``FrictionLaw`` or its name: ``"lugre"``
        (``LuGre``, Eqs. 26-28, default), ``"quasistatic"`` (``QuasiStatic``, Eq. 32) or
        ``"taylor"`` (``Taylor``, Eq. 33); held as the law (``SGCMGModel().friction == LuGre()``).
    """

    stiffness: Literal["coupled", "constant"] = eqx.field(static=True, default="coupled")
    torque: TorqueModel = eqx.field(static=True, default="reaction")
    friction: FrictionLaw = eqx.field(static=True, default=LuGre(), converter=_gimbal_law)

    def __check_init__(self):
        if self.stiffness not in ("coupled", "constant"):
            raise ValueError(f"stiffness={self.stiffness!r}: use 'coupled' or 'constant'")
        if self.torque not in ("reaction", "euler", "paper"):
            raise ValueError(f"torque={self.torque!r}: use 'reaction', 'euler' or 'paper'")


def normal_model(**kw) -> SGCMGModel:
    """The paper's "normal" model: constant bearing stiffness, otherwise as the coupled one.

    Args:
        **kw: other ``SGCMGModel`` fields (``torque``, ``friction``).

    Returns:
        ``SGCMGModel(stiffness="constant", **kw)`` (k_phi = ``flywheel.k_phi_normal``).
    """
    return SGCMGModel(stiffness="constant", **kw)


class ModelArgs(eqx.Module):
    """Everything the vector field reads besides (t, y).  ``bearing_coefficient`` is A + B of Eq. 21,
    computed once per solve (it depends on the geometry only, not on the load)."""

    model: SGCMGModel
    params: SGCMGParams
    inputs: Inputs
    bearing_coefficient: Float[Array, ""]


def make_args(model: SGCMGModel, params: SGCMGParams, inputs: Inputs) -> ModelArgs:
    """The argument PyTree of ``vector_field`` (for integrating the model with one's own solver).

    Computes once what depends on the geometry only: the bearing's deflection coefficient A + B
    (Eqs. 19-21), so that the vector field does not recompute it at every call.

    Args:
        model: structural options (``SGCMGModel``).
        params: the parameters (``SGCMGParams``, SI units).
        inputs: the inputs (``Inputs``): flywheel speed and USM drive, constant or as signals.

    Returns:
        ``ModelArgs``, to pass as ``args`` of ``vector_field(t, y, args)`` (e.g. in a
        ``diffrax.ODETerm``).
    """
    return ModelArgs(model, params, inputs, deflection_coefficient(params.bearing))


def _drive(args: ModelArgs, t, y):
    """USM drive (f, V0, alpha) after the optional PI speed loop; returns (f, V0, alpha, e)."""
    inp, p = args.inputs, args.params
    f = inp.drive_frequency_Hz(t)
    v0 = inp.drive_voltage_V(t)
    alpha = inp.drive_phase_rad(t)
    loop = inp.speed_loop
    if loop is None:
        return f, v0, alpha, jnp.zeros_like(y[5])
    e = loop.reference_rad_s(t) - y[5]
    u = loop.kp * e + loop.ki * y[8]
    if loop.actuator == "phase":
        alpha = jnp.clip(alpha + u, -jnp.pi / 2, jnp.pi / 2)
    else:
        f = jnp.maximum(f - u, p.usm.f_n * (1 + 2 * p.usm.zeta))
    return f, v0, alpha, e


def rotational_stiffness_at(args: ModelArgs, gimbal_rate, spin_rate) -> Float[Array, ""]:
    """k_phi (N m/rad) at the current operating point: Eqs. 10, 22, 24 (coupled) or the constant."""
    p = args.params
    if args.model.stiffness == "constant":
        return p.flywheel.k_phi_normal + 0.0 * gimbal_rate
    f_r = gyroscopic_radial_load(p.bearing, p.flywheel.I_p, gimbal_rate, spin_rate)
    return rotational_stiffness(p.bearing, f_r, coefficient=args.bearing_coefficient)


def _terms(t, y: Float[Array, " 9"], args: ModelArgs) -> dict:
    p, model = args.params, args.model
    fw, usm, fr = p.flywheel, p.usm, p.friction
    q, dq = y[0:2], y[2:4]
    omega, xi, spin_angle = y[5], y[6], y[7]
    spin_rate = args.inputs.spin_rate(t)

    k_phi = rotational_stiffness_at(args, omega, spin_rate)
    ddq = rocking_acceleration(fw, q, dq, k_phi, spin_rate, spin_angle)
    t_z = gimbal_disturbance_torque(fw, q, dq, ddq, k_phi, spin_rate, spin_angle, omega, model.torque)

    f, v0, alpha, e = _drive(args, t, y)
    w_st = stator_wave_speed(usm, f, v0, alpha)
    slip = w_st - omega
    force, dxi = model.friction(slip, xi, contact_coefficients(fr))
    drive_torque = usm.r0 * force
    inertia = usm.I_R + fw.I_r + p.gimbal.I_gy
    domega = (drive_torque - p.gimbal.C_R * omega - t_z) * (1.0 / inertia)  # Eq. 26
    dy = jnp.stack([dq[0], dq[1], ddq[0], ddq[1], omega, domega, dxi, spin_rate, e])
    return dict(dy=dy, k_phi=k_phi, T_z=t_z, w_st=w_st, drive_torque=drive_torque, spin_rate=spin_rate)


def vector_field(t, y: Float[Array, " 9"], args: ModelArgs) -> Float[Array, " 9"]:
    """dy/dt of the coupled model (pure: no globals, no hidden state), Eqs. 4, 10, 22, 24, 26-29.

    Args:
        t: time, s.
        y: state, shape (9,), in the order of ``STATE_NAMES`` (SI units).
        args: ``make_args(model, params, inputs)``.

    Returns:
        dy/dt, shape (9,), in the units of ``STATE_UNITS`` per second.
    """
    return _terms(t, y, args)["dy"]


def derived_outputs(t, y: Float[Array, " 9"], args: ModelArgs) -> dict[str, Float[Array, ""]]:
    """Quantities of the model at one time and state (``trajectory_outputs`` maps it over a trajectory).

    Args:
        t: time, s.
        y: state, shape (9,).
        args: ``make_args(model, params, inputs)``.

    Returns:
        Scalars: ``k_phi`` (N m/rad), ``k_radial`` = 2 k_phi / l^2 (N/m), ``T_z`` (N m, the torque
        of the flywheel on the gimbal), ``w_st`` (rad/s, Eq. 29), ``drive_torque`` (N m, the USM
        contact's), ``gimbal_acceleration`` (rad/s^2).
    """
    d = _terms(t, y, args)
    l = args.params.bearing.l
    return dict(
        k_phi=d["k_phi"],
        k_radial=2 * d["k_phi"] / l**2,
        T_z=d["T_z"],
        w_st=d["w_st"],
        drive_torque=d["drive_torque"],
        gimbal_acceleration=d["dy"][5],
    )
