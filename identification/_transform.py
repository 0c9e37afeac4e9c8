"""The one constraint layer: unconstrained fit variables <-> physical parameters.

Every free physical parameter is positive; it is fitted as u = log(x) (or, with bounds (lo, hi), as
log x = log lo + (log hi - log lo) sigmoid(u)).  When the Coulomb friction F_C is free, it is fitted
as the ratio F_C / F_S = sigmoid(u), so F_C < F_S holds by construction whatever the optimiser does.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

import sgcmg_jax as sj

RATIO_NAME = "friction.F_C"
STATIC_NAME = "friction.F_S"


class FitSpecError(ValueError):
    """A free/fixed/bounds specification cannot be used; the message says how to fix it."""


class ParameterTransform:
    """Maps a vector u (unconstrained, float64) to {dotted name: physical value} and back."""

    def __init__(self, free: Sequence[str], bounds: Mapping[str, tuple[float, float]] | None = None):
        self.names = [sj.resolve_name(n) for n in free]
        if len(set(self.names)) != len(self.names):
            raise FitSpecError(f"a parameter is freed twice: {self.names}")
        self.bounds = {sj.resolve_name(k): (float(v[0]), float(v[1])) for k, v in (bounds or {}).items()}
        for n, (lo, hi) in self.bounds.items():
            if not (0 < lo < hi):
                raise FitSpecError(f"bounds for {n} must satisfy 0 < lo < hi, got ({lo}, {hi})")
        nonpositive_ok = {"flywheel.c_rock", "bearing.preload", "gimbal.C_R", "friction.sigma1", "flywheel.U_d"}
        self._allow_zero = nonpositive_ok

    def to_physical(self, u, base: sj.SGCMGParams) -> dict[str, jax.Array]:
        out: dict[str, jax.Array] = {}
        for i, n in enumerate(self.names):
            if n == RATIO_NAME:
                continue
            out[n] = self._pos(n, u[i])
        if RATIO_NAME in self.names:
            i = self.names.index(RATIO_NAME)
            f_s = out.get(STATIC_NAME, sj.get_param(base, STATIC_NAME))
            out[RATIO_NAME] = f_s * jax.nn.sigmoid(u[i])
        return out

    def _pos(self, n, ui):
        if n in self.bounds:
            lo, hi = self.bounds[n]
            return jnp.exp(jnp.log(lo) + (jnp.log(hi) - jnp.log(lo)) * jax.nn.sigmoid(ui))
        return jnp.exp(ui)

    def to_unconstrained(self, values: Mapping[str, float], base: sj.SGCMGParams) -> np.ndarray:
        u = np.zeros(len(self.names))
        for i, n in enumerate(self.names):
            x = float(values[n])
            if n == RATIO_NAME:
                f_s = float(values.get(STATIC_NAME, sj.get_param(base, STATIC_NAME)))
                r = x / f_s
                if not 0 < r < 1:
                    raise FitSpecError(f"start F_C = {x} must lie in (0, F_S = {f_s})")
                u[i] = np.log(r / (1 - r))
                continue
            if x <= 0:
                raise FitSpecError(
                    f"start value of {n} = {x} must be > 0 (free parameters are fitted in log space); "
                    "fix it with --fix if it should be 0"
                )
            if n in self.bounds:
                lo, hi = self.bounds[n]
                if not lo < x < hi:
                    raise FitSpecError(f"start value of {n} = {x} lies outside its bounds ({lo}, {hi})")
                s = (np.log(x) - np.log(lo)) / (np.log(hi) - np.log(lo))
                u[i] = np.log(s / (1 - s))
            else:
                u[i] = np.log(x)
        return u

    def apply(self, u, base: sj.SGCMGParams) -> sj.SGCMGParams:
        return sj.set_params(base, self.to_physical(u, base))
