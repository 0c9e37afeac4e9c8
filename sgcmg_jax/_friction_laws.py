"""Friction laws as types: one interface for the USM contact of the gimbal and for a friction axis.

Each law is a small ``eqx.Module`` with no fields (what it computes is its type, as diffrax's
solvers are), carrying its name, the friction parameters it reads, whether it has an internal state
and the equation it implements.  A model holds one (``SGCMGModel.friction``, ``AxisModel.friction``)
as a static field, so the law picks the code at trace time; names are resolved by one registry,
:data:`FRICTION_LAWS`, which the command line's choices come from too.

The parameters reach a law as a :class:`ContactCoefficients`, in the contact's own units (see
``_friction.py``'s table): the gimbal builds it from ``FrictionParams`` (v_s = omega_s, eps =
eps_slip, no viscous term), an axis from ``AxisParams`` (v_s, eps_v, viscous).  Adding a law: a
subclass with ``name``, ``parameters``, ``stateful``, ``equation`` and ``__call__``, and one line
in :data:`FRICTION_LAWS`.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from types import MappingProxyType
from typing import ClassVar, NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._friction import lugre_force, lugre_state_rate, smooth_sign, stribeck_curve, taylor_force
from ._params import FrictionParams

Scalarish = Float[ArrayLike, "*shape"]


class ContactCoefficients(NamedTuple):
    """The friction coefficients of one contact, in its units (N, and m/s or rad/s of slip).

    sigma0: bristle stiffness (N/m or N/rad); sigma1: bristle damping (N s/m or N s/rad);
    sigma2: viscous coefficient (N s/m or N s/rad; 0 at the paper's USM contact); F_C, F_S:
    Coulomb and static levels (N); v_s: Stribeck velocity; eps: smoothing width of |v| and sgn v.
    """

    sigma0: Scalarish
    sigma1: Scalarish
    sigma2: Scalarish
    F_C: Scalarish
    F_S: Scalarish
    v_s: Scalarish
    eps: Scalarish


def contact_coefficients(p: FrictionParams) -> ContactCoefficients:
    """The USM contact's coefficients from the gimbal's ``FrictionParams`` (N/rad, N s/rad, N, rad/s):
    v_s = omega_s, eps = eps_slip, no viscous term (sigma2 = 0, as in Eq. 26)."""
    return ContactCoefficients(p.sigma0, p.sigma1, 0.0, p.F_C, p.F_S, p.omega_s, p.eps_slip)


class FrictionLaw(eqx.Module):
    """A friction law: the force a sliding contact transmits and the rate of its internal state.

    Class attributes:
        name: the registry's name (``FRICTION_LAWS``).
        parameters: the coefficients the law reads (fields of ``ContactCoefficients``), the ones a
            fit can identify through it.
        stateful: whether the law has an internal state z (LuGre's bristles); a stateless law
            returns dz/dt = 0 and ignores z.
        equation: where the law is written down.
    """

    name: ClassVar[str]
    parameters: ClassVar[tuple[str, ...]]
    stateful: ClassVar[bool] = False
    equation: ClassVar[str]

    @abc.abstractmethod
    def __call__(
        self, v: Scalarish, z: Scalarish, c: ContactCoefficients
    ) -> tuple[Float[Array, "*shape"], Float[Array, "*shape"]]:
        """(F, dz/dt) at slip velocity ``v`` and internal state ``z``: F in N in the direction of
        positive slip, dz/dt in the unit of ``v``."""


class NoFriction(FrictionLaw):
    """No friction at all: the baseline a friction law must beat."""

    name: ClassVar[str] = "none"
    parameters: ClassVar[tuple[str, ...]] = ()
    equation: ClassVar[str] = "F = 0"

    def __call__(self, v, z, c):
        return jnp.zeros_like(jnp.asarray(v)), jnp.zeros_like(jnp.asarray(z))


class Coulomb(FrictionLaw):
    """Coulomb friction with a viscous term, F = F_C sgn(v) + sigma2 v (sgn smoothed by eps)."""

    name: ClassVar[str] = "coulomb"
    parameters: ClassVar[tuple[str, ...]] = ("F_C", "sigma2")
    equation: ClassVar[str] = "F = F_C sgn v + sigma2 v (Canudas de Wit et al. 1995, Eq. 5 with F_S = F_C)"

    def __call__(self, v, z, c):
        return c.F_C * smooth_sign(v, c.eps) + c.sigma2 * v, jnp.zeros_like(jnp.asarray(z))


class Stribeck(FrictionLaw):
    """The static Stribeck law, F = g(v) sgn(v) + sigma2 v, g of Eq. 28 (LuGre's steady state)."""

    name: ClassVar[str] = "stribeck"
    parameters: ClassVar[tuple[str, ...]] = ("F_C", "F_S", "v_s", "sigma2")
    equation: ClassVar[str] = "F = g(v) sgn v + sigma2 v, g of Eq. 28 (Canudas de Wit et al. 1995, Eq. 5)"

    def __call__(self, v, z, c):
        return stribeck_curve(v, c.F_C, c.F_S, c.v_s) * smooth_sign(v, c.eps) + c.sigma2 * v, jnp.zeros_like(
            jnp.asarray(z)
        )


class QuasiStatic(FrictionLaw):
    """The paper's quasi-static LuGre force, F = g(v) sgn(v) (Eqs. 30-32: dz/dt = 0).

    The Stribeck law without its viscous term; sigma0 and sigma1 drop out, so a fit through it
    cannot identify them.
    """

    name: ClassVar[str] = "quasistatic"
    parameters: ClassVar[tuple[str, ...]] = ("F_C", "F_S", "v_s")
    equation: ClassVar[str] = "Eq. 32: F = g(v) sgn v"

    def __call__(self, v, z, c):
        return stribeck_curve(v, c.F_C, c.F_S, c.v_s) * smooth_sign(v, c.eps), jnp.zeros_like(jnp.asarray(z))


class Taylor(FrictionLaw):
    """The paper's Taylor-expanded quasi-static force, [F_S - (F_S - F_C) v^2 / v_s^2] sgn(v) (Eq. 33).

    Valid only for |v| well below v_s sqrt(F_S / (F_S - F_C)), where its bracket changes sign (see
    ``taylor_force``).
    """

    name: ClassVar[str] = "taylor"
    parameters: ClassVar[tuple[str, ...]] = ("F_C", "F_S", "v_s")
    equation: ClassVar[str] = "Eq. 33: F = [F_S - (F_S - F_C) v^2 / v_s^2] sgn v"

    def __call__(self, v, z, c):
        return taylor_force(v, c.F_C, c.F_S, c.v_s, c.eps), jnp.zeros_like(jnp.asarray(z))


class LuGre(FrictionLaw):
    """The LuGre law: dz/dt = v - sigma0 |v| z / g(v), F = sigma0 z + sigma1 dz/dt + sigma2 v.

    Eqs. 26-28 at the USM contact (sigma2 = 0 there); Canudas de Wit et al. 1995, Eqs. 3-4.
    """

    name: ClassVar[str] = "lugre"
    parameters: ClassVar[tuple[str, ...]] = ("sigma0", "sigma1", "F_C", "F_S", "v_s", "sigma2")
    stateful: ClassVar[bool] = True
    equation: ClassVar[str] = "Eqs. 26-28 (Canudas de Wit et al. 1995, Eqs. 3-4)"

    def __call__(self, v, z, c):
        zdot = lugre_state_rate(v, z, c.sigma0, c.F_C, c.F_S, c.v_s, c.eps)
        return lugre_force(v, z, zdot, c.sigma0, c.sigma1, c.sigma2), zdot


FRICTION_LAWS: Mapping[str, type[FrictionLaw]] = MappingProxyType(
    {law.name: law for law in (NoFriction, Coulomb, Stribeck, QuasiStatic, Taylor, LuGre)}
)
"""Every friction law by name: the one registry that models, plug-ins and the command line use."""


def friction_law(law: FrictionLaw | str, allowed: tuple[str, ...] | None = None) -> FrictionLaw:
    """The law ``law`` names (or ``law`` itself), checked against the names a model accepts.

    Args:
        law: a ``FrictionLaw`` instance or a name of ``FRICTION_LAWS``.
        allowed: the names the caller's model supports (default: all).

    Raises:
        ValueError: an unknown name, or a law the model does not support; the message lists the
            choices.
    """
    choices = tuple(FRICTION_LAWS) if allowed is None else allowed
    if isinstance(law, FrictionLaw):
        name = law.name
    elif isinstance(law, str) and law in FRICTION_LAWS:
        name = law
        law = FRICTION_LAWS[law]()
    else:
        raise ValueError(f"friction={law!r}: use one of {choices} (a name, or a sgcmg_jax.FrictionLaw)")
    if name not in choices:
        raise ValueError(f"friction={name!r}: use one of {choices}")
    return law


__all__ = [
    "ContactCoefficients",
    "FrictionLaw",
    "NoFriction",
    "Coulomb",
    "Stribeck",
    "QuasiStatic",
    "Taylor",
    "LuGre",
    "FRICTION_LAWS",
    "friction_law",
    "contact_coefficients",
]
