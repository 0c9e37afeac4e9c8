"""Parameter PyTrees of the SGCMG model, with the paper's Tables 1 and 2 as defaults.

Every field is a float64 JAX array (scalar for a single machine; a leading batch axis is what
``jax.vmap`` sees).  Units are in each field's comment and in ``PARAMETER_UNITS``.  Values the paper
does not give (LuGre ``sigma0``/``sigma1``, the rocking damping, the bearing preload, smoothing
widths) have defaults whose reasoning is in ``docs/model.md`` ("Parameters the paper lacks").

Groups mirror the physics components so that each can be used on its own:
``FlywheelParams`` (rocking, Eqs. 2-6, 23), ``BearingParams`` (Hertz contact, Eqs. 10-24),
``GimbalParams`` and ``USMParams`` (Eqs. 26, 29), ``FrictionParams`` (LuGre, Eqs. 27-28).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Mapping
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


def _f64(x):
    return jnp.asarray(x, dtype=jnp.float64)


def _field(default: float):
    return eqx.field(default=default, converter=_f64)


class FlywheelParams(eqx.Module):
    """Flywheel rocking (Eqs. 2-6, 23).  Frames: spin about y_f, rocking phi about x_w, psi about z_s."""

    I_r: jax.Array = _field(2.9e-3)  # kg m^2, radial moment of inertia (Table 1)
    I_p: jax.Array = _field(5.46e-3)  # kg m^2, polar moment of inertia (Table 1)
    U_d: jax.Array = _field(2e-6)  # kg m^2, dynamic unbalance m_d r h (Table 1, Eq. 2)
    # Rocking damping c_phi = c_psi (N m s/rad).  Not in the paper (Eq. 23 drops it).  Default: the
    # slowest (backward) whirl mode of the constant-stiffness model (k_phi = 1.75e4 N m/rad,
    # 4500 rpm, Fig. 15b) decays to 1 % in 0.31 s.  See docs/model.md.
    c_rock: jax.Array = _field(0.1052)
    # Constant rotational stiffness of the "normal" (uncoupled) model, N m/rad (Section IV: 1.9e5).
    k_phi_normal: jax.Array = _field(1.9e5)


class BearingParams(eqx.Module):
    """Deep-groove ball bearing pair of the flywheel (Table 1; Eqs. 10-24)."""

    d: jax.Array = _field(2e-3)  # m, ball diameter
    D_m: jax.Array = _field(9.5e-3)  # m, pitch (nominal) diameter
    alpha0: jax.Array = _field(math.radians(10.0))  # rad, initial contact angle
    Z: jax.Array = _field(8.0)  # number of balls (a float so that design studies can differentiate)
    f_i: jax.Array = _field(0.515)  # inner raceway groove curvature coefficient r_i / d
    f_o: jax.Array = _field(0.525)  # outer raceway groove curvature coefficient r_o / d
    E_r: jax.Array = _field(320e9)  # Pa, elastic modulus of the balls
    E_R: jax.Array = _field(210e9)  # Pa, elastic modulus of the raceways
    nu_r: jax.Array = _field(0.26)  # Poisson ratio of the balls
    nu_R: jax.Array = _field(0.3)  # Poisson ratio of the raceways
    l: jax.Array = _field(0.1)  # m, distance between the two bearings (Table 1, "Gimbal")
    # Bearing preload, N, added to the gyroscopic radial load in Eq. 22 so that the stiffness is
    # finite and smooth at gimbal rate 0.  Not in the paper; 5 N is a light preload for a bearing of
    # this size.  See docs/model.md.
    preload: jax.Array = _field(5.0)
    # Smoothing width of |omega| in Eq. 10, rad/s: |w| ~ sqrt(w^2 + eps^2).
    eps_rate: jax.Array = _field(1e-3)


class GimbalParams(eqx.Module):
    """Gimbal (Table 1; Eq. 26)."""

    I_gy: jax.Array = _field(0.27e-3)  # kg m^2, gimbal moment of inertia about z
    C_R: jax.Array = _field(2.46e-4)  # N m s/rad, gimbal viscous damping


class USMParams(eqx.Module):
    """Ultrasonic motor (Table 1; Eqs. 26, 29)."""

    I_R: jax.Array = _field(3.5e-6)  # kg m^2, USM rotor polar inertia
    f_n: jax.Array = _field(4.0e4)  # Hz, stator eigenfrequency
    c_mech: jax.Array = _field(1.74e-9)  # (rad/s)/(V rad/s), mechanical coefficient c of Eq. 29
    zeta: jax.Array = _field(0.01)  # stator damping ratio
    r0: jax.Array = _field(35e-3)  # m, mean radius of the rotor contact area


class FrictionParams(eqx.Module):
    """LuGre friction at the stator/rotor contact (Eqs. 26-28).

    The internal state xi has the unit of the slip integral, rad; so sigma0 is N/rad and sigma1 is
    N s/rad, and the contact torque is r0 (sigma0 xi + sigma1 xi').
    """

    # N/rad.  Not in Table 1.  Default chosen so that the contact torsional stiffness r0*sigma0 =
    # 7000 N m/rad puts the stuck-gimbal mode near 240 Hz, which gives gimbal-rate fluctuations at
    # 4000 rpm of the order of Fig. 21 (1.5 deg/s).  See docs/model.md.
    sigma0: jax.Array = _field(2.0e5)
    # N s/rad.  Not in Table 1.  Default: damping ratio ~0.1 of that contact mode.
    sigma1: jax.Array = _field(30.0)
    F_S: jax.Array = _field(16.6)  # N, Stribeck (static) friction (Table 1)
    F_C: jax.Array = _field(10.0)  # N, Coulomb friction (Table 1)
    omega_s: jax.Array = _field(2.6)  # rad/s, Stribeck velocity (Table 1)
    # Smoothing width of |slip| in Eq. 27, rad/s: |v| ~ sqrt(v^2 + eps^2).
    eps_slip: jax.Array = _field(1e-4)


class SGCMGParams(eqx.Module):
    """All physical parameters of the coupled SGCMG model.  ``SGCMGParams()`` is the paper's set."""

    flywheel: FlywheelParams = FlywheelParams()
    bearing: BearingParams = BearingParams()
    gimbal: GimbalParams = GimbalParams()
    usm: USMParams = USMParams()
    friction: FrictionParams = FrictionParams()


def paper_params() -> SGCMGParams:
    """The paper's Table 1 (and this project's documented defaults for what it lacks)."""
    return SGCMGParams()


PARAMETER_UNITS: dict[str, str] = {
    "flywheel.I_r": "kg m^2",
    "flywheel.I_p": "kg m^2",
    "flywheel.U_d": "kg m^2",
    "flywheel.c_rock": "N m s/rad",
    "flywheel.k_phi_normal": "N m/rad",
    "bearing.d": "m",
    "bearing.D_m": "m",
    "bearing.alpha0": "rad",
    "bearing.Z": "1",
    "bearing.f_i": "1",
    "bearing.f_o": "1",
    "bearing.E_r": "Pa",
    "bearing.E_R": "Pa",
    "bearing.nu_r": "1",
    "bearing.nu_R": "1",
    "bearing.l": "m",
    "bearing.preload": "N",
    "bearing.eps_rate": "rad/s",
    "gimbal.I_gy": "kg m^2",
    "gimbal.C_R": "N m s/rad",
    "usm.I_R": "kg m^2",
    "usm.f_n": "Hz",
    "usm.c_mech": "1/V",
    "usm.zeta": "1",
    "usm.r0": "m",
    "friction.sigma0": "N/rad",
    "friction.sigma1": "N s/rad",
    "friction.F_S": "N",
    "friction.F_C": "N",
    "friction.omega_s": "rad/s",
    "friction.eps_slip": "rad/s",
}


# --------------------------------------------------------------------------------------------
# Names: dotted paths ("friction.sigma0") and unique short aliases ("sigma0").


def parameter_names() -> list[str]:
    """All dotted parameter names, in PyTree order."""
    return list(PARAMETER_UNITS)


def _short_aliases() -> dict[str, str]:
    counts: dict[str, list[str]] = {}
    for full in PARAMETER_UNITS:
        counts.setdefault(full.split(".")[1], []).append(full)
    return {short: fulls[0] for short, fulls in counts.items() if len(fulls) == 1}


def resolve_name(name: str) -> str:
    """Map a short alias (``sigma0``) or a dotted name to the dotted name; clear error otherwise."""
    if name in PARAMETER_UNITS:
        return name
    aliases = _short_aliases()
    if name in aliases:
        return aliases[name]
    raise KeyError(
        f"unknown parameter {name!r}; known names are {', '.join(parameter_names())} "
        "(the part after the dot may be used alone where it is unique)"
    )


def get_param(params: SGCMGParams, name: str) -> jax.Array:
    group, leaf = resolve_name(name).split(".")
    return getattr(getattr(params, group), leaf)


def set_params(params: SGCMGParams, values: Mapping[str, Any]) -> SGCMGParams:
    """Return a copy of ``params`` with the named leaves replaced (values may be traced)."""
    names = [resolve_name(k) for k in values]
    vals = [_f64(v) for v in values.values()]

    def where(p):
        return [getattr(getattr(p, n.split(".")[0]), n.split(".")[1]) for n in names]

    return eqx.tree_at(where, params, vals)


def params_to_dict(params: SGCMGParams) -> dict[str, float]:
    """Flat ``{dotted name: float}`` of a concrete (unbatched) parameter set."""
    return {n: float(get_param(params, n)) for n in parameter_names()}


def params_from_dict(values: Mapping[str, Any], base: SGCMGParams | None = None) -> SGCMGParams:
    """Build parameters from a flat mapping of dotted (or short) names; missing names keep ``base``.

    Nested mappings ``{"friction": {"sigma0": ...}}`` are accepted too.
    """
    flat: dict[str, Any] = {}
    for k, v in values.items():
        if k.startswith("_") or k in ("units", "comment", "description"):
            continue
        if isinstance(v, Mapping):
            for kk, vv in v.items():
                flat[f"{k}.{kk}"] = vv
        elif k.startswith("_") or k in ("units", "comment", "description"):
            continue
        else:
            flat[k] = v
    for k, v in flat.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ParameterError(f"parameter {k!r} must be a number, got {v!r}")
    p = set_params(base if base is not None else paper_params(), flat)
    check_params(p)
    return p


def load_params(path: str | os.PathLike) -> SGCMGParams:
    """Read a parameter file (JSON, SI units, dotted or nested names) and validate it."""
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except json.JSONDecodeError as exc:
        raise ParameterError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}): {exc.msg}") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{path}: not a JSON text file ({exc.reason}). Fix: pass the parameter JSON file") from None
    if not isinstance(data, Mapping):
        raise ParameterError(f"{path}: expected a JSON object of parameter names to values")
    try:
        return params_from_dict(data)
    except (KeyError, ParameterError) as exc:
        raise ParameterError(f"{path}: {exc.args[0]}") from None


def save_params(params: SGCMGParams, path: str | os.PathLike) -> None:
    """Write parameters as JSON with a units table (atomically)."""
    from ._io import atomic_write_text

    doc = {"units": PARAMETER_UNITS, **params_to_dict(params)}
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")


# --------------------------------------------------------------------------------------------
# Validation of physical ranges.


class ParameterError(ValueError):
    """A parameter is outside its physical range; the message names it and says why."""


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _violations(p: SGCMGParams) -> Iterator[tuple[str, str]]:
    """Yield (name, reason) for each violated constraint; works on concrete values (numpy)."""

    def v(name):
        return np.asarray(get_param(p, name))

    positive = [
        "flywheel.I_r", "flywheel.I_p", "flywheel.k_phi_normal", "bearing.d", "bearing.D_m",
        "bearing.Z", "bearing.E_r", "bearing.E_R", "bearing.l", "bearing.eps_rate", "gimbal.I_gy",
        "usm.I_R", "usm.f_n", "usm.c_mech", "usm.zeta", "usm.r0", "friction.sigma0",
        "friction.F_C", "friction.F_S", "friction.omega_s", "friction.eps_slip",
    ]
    for n in positive:
        if not np.all(v(n) > 0):
            yield n, f"must be > 0 ({PARAMETER_UNITS[n]})"
    nonneg = ["flywheel.U_d", "flywheel.c_rock", "bearing.preload", "gimbal.C_R", "friction.sigma1"]
    for n in nonneg:
        if not np.all(v(n) >= 0):
            yield n, f"must be >= 0 ({PARAMETER_UNITS[n]})"
    for n in parameter_names():
        if not np.all(np.isfinite(v(n))):
            yield n, "must be finite (got NaN or inf)"
    if not np.all(v("friction.F_C") < v("friction.F_S")):
        yield "friction.F_C", "must be below friction.F_S (Coulomb < static friction, Eq. 28)"
    for n in ("bearing.f_i", "bearing.f_o"):
        if not np.all(v(n) > 0.5):
            yield n, "groove curvature coefficient must exceed 0.5 (a groove tighter than the ball cannot conform)"
    for n in ("bearing.nu_r", "bearing.nu_R"):
        if not np.all((v(n) > -1) & (v(n) < 0.5)):
            yield n, "Poisson ratio must lie in (-1, 0.5)"
    if not np.all((v("bearing.alpha0") >= 0) & (v("bearing.alpha0") < np.pi / 2)):
        yield "bearing.alpha0", "contact angle must lie in [0, pi/2) rad (is it given in degrees?)"
    if not np.all(v("bearing.d") * np.cos(v("bearing.alpha0")) < v("bearing.D_m")):
        yield "bearing.d", "ball diameter must be smaller than the pitch diameter D_m"
    if not np.all(v("usm.zeta") < 1):
        yield "usm.zeta", "stator damping ratio must be < 1 (a travelling-wave stator is lightly damped)"
    # A flywheel whose polar inertia exceeds twice its radial inertia violates the triangle
    # inequality of principal moments (I_p <= 2 I_r for a body symmetric about its spin axis).
    if not np.all(v("flywheel.I_p") <= 2 * v("flywheel.I_r") + 1e-15):
        yield "flywheel.I_p", "polar inertia cannot exceed twice the radial inertia (I_p <= 2 I_r)"


def check_params(params: SGCMGParams) -> SGCMGParams:
    """Raise ``ParameterError`` naming every out-of-range value; return ``params`` unchanged.

    Inside ``jit``/``vmap``/``grad`` the values are traced and cannot be inspected here; use
    ``params_ok`` (a traced boolean) together with ``eqx.error_if`` there.
    """
    leaves = jax.tree_util.tree_leaves(params)
    if not all(_is_concrete(x) for x in leaves):
        return params
    problems = list(_violations(params))
    if problems:
        lines = [f"  {n} = {np.asarray(get_param(params, n))!r}: {why}" for n, why in problems]
        raise ParameterError("parameters out of their physical range:\n" + "\n".join(lines))
    return params


def params_ok(p: SGCMGParams) -> jax.Array:
    """Traced boolean: True where the main physical constraints hold (for ``eqx.error_if``)."""
    f, b, g, u, fr = p.flywheel, p.bearing, p.gimbal, p.usm, p.friction
    pos = [f.I_r, f.I_p, b.d, b.D_m, b.Z, b.E_r, b.E_R, b.l, g.I_gy, u.I_R, u.f_n, u.r0,
           fr.sigma0, fr.F_C, fr.omega_s]
    ok = jnp.all(jnp.stack([jnp.all(x > 0) for x in pos]))
    ok = ok & jnp.all(fr.F_C < fr.F_S) & jnp.all(b.preload >= 0) & jnp.all(fr.sigma1 >= 0)
    ok = ok & jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(p)]))
    return ok
