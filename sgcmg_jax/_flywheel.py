"""Flywheel rocking with gyroscopic coupling and dynamic unbalance (Eqs. 2-6, 8-9, 23-25).

Frames (Section III.B, Fig. 5): the gimbal frame O x_s y_s z_s; spin Omega about y_f; rocking
angles phi about x_w and psi about z_s (the gimbal axis); q = (phi, psi) (Eq. 3).
"""

from __future__ import annotations

from typing import Literal

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._params import FlywheelParams

TorqueModel = Literal["reaction", "euler", "paper"]


def unbalance_torque(fw: FlywheelParams, spin_rate) -> Float[Array, ""]:
    """T_u = U_d Omega^2 (Eq. 2), N m; ``spin_rate`` Omega in rad/s.

    Args:
        fw: ``FlywheelParams`` (dynamic unbalance ``U_d``, kg m^2).
        spin_rate: Omega, rad/s.

    Returns:
        T_u, N m.
    """
    return fw.U_d * spin_rate**2


def rocking_acceleration(
    fw: FlywheelParams,
    q: Float[Array, " 2"],
    dq: Float[Array, " 2"],
    k_phi,
    spin_rate,
    spin_angle,
) -> Float[Array, " 2"]:
    """q'' from Eq. 4 with Eqs. 5-6 (Eq. 23 plus the rocking damping c of MODEL_NOTES).

    I_r q'' + (c I + Omega [[0, I_p], [-I_p, 0]]) q' + k_phi q = T_u [cos(Omega t), sin(Omega t)]

    ``spin_angle`` is the flywheel angle (Omega t for constant speed; the integral of Omega for a
    logged speed) so that the unbalance phase stays right when Omega varies.  Units: rad, rad/s,
    rad/s^2; k_phi in N m/rad (Eq. 24), c in N m s/rad.

    Args:
        fw: ``FlywheelParams`` (I_r, I_p in kg m^2; U_d; c_rock in N m s/rad).
        q: (phi, psi), rad, shape (2,).
        dq: (phi', psi'), rad/s, shape (2,).
        k_phi: rocking stiffness, N m/rad.
        spin_rate: Omega, rad/s.
        spin_angle: flywheel angle, rad.

    Returns:
        q'' = (phi'', psi''), rad/s^2, shape (2,).
    """
    phi, psi = q[0], q[1]
    dphi, dpsi = dq[0], dq[1]
    t_u = unbalance_torque(fw, spin_rate)
    gyro = spin_rate * fw.I_p
    # Multiplies by reciprocals: inside a solver loop the reciprocal of a parameter is computed once
    # (loop-invariant), a division at every evaluation is not (docs/performance.md).
    inv_I_r = 1.0 / fw.I_r
    ddphi = (t_u * jnp.cos(spin_angle) - fw.c_rock * dphi - gyro * dpsi - k_phi * phi) * inv_I_r
    ddpsi = (t_u * jnp.sin(spin_angle) - fw.c_rock * dpsi + gyro * dphi - k_phi * psi) * inv_I_r
    return jnp.stack([ddphi, ddpsi])


def gimbal_disturbance_torque(
    fw: FlywheelParams,
    q: Float[Array, " 2"],
    dq: Float[Array, " 2"],
    ddq: Float[Array, " 2"],
    k_phi,
    spin_rate,
    spin_angle,
    gimbal_rate,
    variant: TorqueModel = "reaction",
) -> Float[Array, ""]:
    """T_z, the flywheel's torque about the gimbal axis z that Eq. 26 subtracts (N m).

    ``"reaction"`` (default): the torque the bearings pass to the gimbal, T_z = -(k_phi psi + c psi').
      It is what Eq. 8 gives when applied with the same sign convention as Eq. 23 and with the
      unbalance's own angular momentum (the source of Q) counted: d/dt of the flywheel's z angular
      momentum I_r psi' - I_p Omega phi (Eq. 23's gyroscopic sign) minus Q_z, which by the psi row of
      Eq. 23 equals -(k_phi psi + c psi').  For k_phi -> infinity its amplitude tends to U_d Omega^2,
      the rigid-wheel jitter model, and the gimbal + flywheel angular momentum is conserved.
    ``"euler"``: the z row of Eq. 8 evaluated as printed, H = (I_r phi', I_p Omega, I_r psi'),
      frame rate (phi', Omega, psi' + omega): T_z = I_r psi'' + (I_p - I_r) Omega phi' (MODEL_NOTES).
    ``"paper"``: Eq. 9 as printed, T_z = I_r psi'' + omega I_r phi' - I_r Omega phi'.
    See docs/model.md ("The torque on the gimbal") for the derivation and a comparison.

    Args:
        fw: ``FlywheelParams``.
        q: (phi, psi), rad, shape (2,).
        dq: (phi', psi'), rad/s, shape (2,).
        ddq: (phi'', psi''), rad/s^2, shape (2,) (``rocking_acceleration``; used by "euler", "paper").
        k_phi: rocking stiffness, N m/rad.
        spin_rate: Omega, rad/s.
        spin_angle: flywheel angle, rad.
        gimbal_rate: omega, rad/s (used by "paper").
        variant: ``"reaction"`` (default), ``"euler"`` or ``"paper"``.

    Returns:
        T_z, N m.
    """
    dphi, dpsi = dq[0], dq[1]
    if variant == "reaction":
        return -(k_phi * q[1] + fw.c_rock * dpsi)
    if variant == "euler":
        return fw.I_r * ddq[1] + (fw.I_p - fw.I_r) * spin_rate * dphi
    if variant == "paper":
        return fw.I_r * ddq[1] + gimbal_rate * fw.I_r * dphi - fw.I_r * spin_rate * dphi
    raise ValueError(f"unknown torque variant {variant!r}; use 'reaction', 'euler' or 'paper'")


def synchronous_amplitude(fw: FlywheelParams, k_phi, spin_rate) -> Float[Array, ""]:
    """Closed-form steady unbalance response of Eq. 23 without damping (rad).

    q = A [cos(Omega t), sin(Omega t)],  A = U_d Omega^2 / (k_phi + (I_p - I_r) Omega^2).

    Args:
        fw: ``FlywheelParams``.
        k_phi: rocking stiffness, N m/rad.
        spin_rate: Omega, rad/s.

    Returns:
        A, rad.
    """
    return unbalance_torque(fw, spin_rate) / (k_phi + (fw.I_p - fw.I_r) * spin_rate**2)


def whirl_frequencies(
    fw: FlywheelParams, k_phi, spin_rate, form: Literal["corrected", "printed"] = "corrected"
) -> tuple[Float[Array, ...], Float[Array, ...]]:
    """Backward and forward whirl circular frequencies (rad/s) of Eq. 23, as positive numbers.

    Corrected Eq. 25 (the rigid gyroscopic rotor): omega_n = a +- sqrt(a^2 + k_phi/I_r),
    a = Omega I_p / (2 I_r); forward = a + sqrt(.), backward = sqrt(.) - a.
    ``form="printed"``: Eq. 25 as printed, sqrt(a^2 + k_phi), dimensionally wrong; only for redrawing
    the paper's Fig. 12 (MODEL_NOTES).

    Args:
        fw: ``FlywheelParams`` (I_r, I_p).
        k_phi: rocking stiffness, N m/rad (broadcast).
        spin_rate: Omega, rad/s (broadcast).
        form: ``"corrected"`` (default) or ``"printed"``.

    Returns:
        (backward, forward), rad/s, the broadcast shape.
    """
    a = spin_rate * fw.I_p / (2 * fw.I_r)
    if form == "corrected":
        root = jnp.sqrt(a**2 + k_phi / fw.I_r)
    elif form == "printed":
        root = jnp.sqrt(a**2 + k_phi)
    else:
        raise ValueError(f"unknown whirl form {form!r}; use 'corrected' or 'printed'")
    return root - a, root + a


def whirl_decay_rates(fw: FlywheelParams, k_phi, spin_rate) -> tuple[Float[Array, ...], Float[Array, ...]]:
    """Small-damping decay rates (1/s) of the backward and forward whirl modes of Eq. 4.

    First-order perturbation of the characteristic root: sigma = c |omega_n| / (2 I_r sqrt(a^2 + k/I_r)).
    The two add up to c / I_r (the trace of the damping).

    Args:
        fw: ``FlywheelParams`` (I_r, I_p, c_rock).
        k_phi: rocking stiffness, N m/rad.
        spin_rate: Omega, rad/s.

    Returns:
        (backward, forward) decay rates, 1/s.
    """
    back, fwd = whirl_frequencies(fw, k_phi, spin_rate)
    root = 0.5 * (back + fwd)
    return fw.c_rock * back / (2 * fw.I_r * root), fw.c_rock * fwd / (2 * fw.I_r * root)


def synchronous_state(fw: FlywheelParams, k_phi, spin_rate, spin_angle) -> Float[Array, " 4"]:
    """(phi, psi, phi', psi') on the steady unbalance orbit of Eq. 4 with damping (rad, rad/s).

    With z = phi + i psi, Eq. 4 reads I_r z'' + (c - i I_p Omega) z' + k_phi z = T_u exp(i spin), so
    z = A exp(i spin), A = T_u / (k_phi + (I_p - I_r) Omega^2 + i c Omega).  This is where a flywheel
    that has spun for a while sits: starting a simulation here avoids the artificial whirl
    transient of a rotor released from rest at full speed.

    Args:
        fw: ``FlywheelParams``.
        k_phi: rocking stiffness, N m/rad.
        spin_rate: Omega, rad/s.
        spin_angle: flywheel angle, rad.

    Returns:
        (phi, psi, phi', psi'), shape (4,).
    """
    a = unbalance_torque(fw, spin_rate) / (k_phi + (fw.I_p - fw.I_r) * spin_rate**2 + 1j * fw.c_rock * spin_rate)
    z = a * jnp.exp(1j * spin_angle)
    dz = 1j * spin_rate * z
    return jnp.stack([z.real, z.imag, dz.real, dz.imag])
