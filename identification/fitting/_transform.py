"""The one constraint layer: unconstrained fit variables <-> physical parameters.

Every free physical parameter is positive unless the space lists it as signed; a positive one is
fitted as u = log(x) (or, with bounds (lo, hi), as log x = log lo + (log hi - log lo) sigmoid(u)); a
signed one (an offset) as u = x / s, s a fixed typical magnitude.  A parameter the space pairs with
an upper one (Coulomb below static friction, F_C < F_S) is fitted as the ratio x / upper =
sigmoid(u), so the constraint holds whatever the optimiser does.  Which names exist, which are
signed or paired and how they map onto a parameter PyTree is the business of a
``ParameterSpace`` (``identification.models``): a fit's model plug-in, a design study's variables.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import FitSpecError
from ..models import ParameterSpace

__all__ = ["ParameterTransform"]


class ParameterTransform:
    """Maps a vector u (unconstrained, float64) to {name: physical value} and back.

    Args:
        free: the free parameter names.
        bounds: {name: (lo, hi)} bounds, SI units, 0 < lo < hi (default none).
        space: the ``ParameterSpace`` whose names these are (a fit's model plug-in, a design
            study's variables).
        scales: typical magnitudes of signed parameters (default 1).

    Raises:
        FitSpecError: a parameter freed twice, bad bounds, bounds on a signed parameter, or a start
            outside its bounds.
    """

    def __init__(
        self,
        free: Sequence[str],
        bounds: Mapping[str, tuple[float, float]] | None = None,
        *,
        space: ParameterSpace,
        scales: Mapping[str, float] | None = None,
    ):
        if not isinstance(space, ParameterSpace):
            raise FitSpecError(
                f"space = {space!r}: not a ParameterSpace. Fix: pass the fit's model plug-in "
                "(identification.models) or a ParameterSpace of your own names"
            )
        self.space = space
        self.names = [space.resolve_name(n) for n in free]  # KeyError naming the known ones
        if len(set(self.names)) != len(self.names):
            raise FitSpecError(f"a parameter is freed twice: {self.names}")
        self.bounds = {space.resolve_name(k): (float(v[0]), float(v[1])) for k, v in (bounds or {}).items()}
        for n, (lo, hi) in self.bounds.items():
            if not (0 < lo < hi):
                raise FitSpecError(f"bounds for {n} must satisfy 0 < lo < hi, got ({lo}, {hi})")
            if n in space.signed:
                raise FitSpecError(f"{n} is signed and fitted without bounds; drop its bounds")
        self.scales = {n: float((scales or {}).get(n) or 1.0) for n in self.names if n in space.signed}
        self.ratios = {n: up for n, up in space.ratio_pairs.items() if n in self.names}

    def to_physical(self, u, base) -> dict[str, jax.Array]:
        out: dict[str, jax.Array] = {}
        for i, n in enumerate(self.names):
            if n in self.ratios:
                continue
            out[n] = u[i] * self.scales[n] if n in self.scales else self._pos(n, u[i])
        for n, up in self.ratios.items():
            i = self.names.index(n)
            upper = out[up] if up in out else self.space.get_param(base, up)
            out[n] = upper * jax.nn.sigmoid(u[i])
        return out

    def _pos(self, n, ui):
        if n in self.bounds:
            lo, hi = self.bounds[n]
            return jnp.exp(jnp.log(lo) + (jnp.log(hi) - jnp.log(lo)) * jax.nn.sigmoid(ui))
        return jnp.exp(ui)

    def to_unconstrained(self, values: Mapping[str, float], base) -> np.ndarray:
        u = np.zeros(len(self.names))
        for i, n in enumerate(self.names):
            x = float(values[n])
            if n in self.ratios:
                up = self.ratios[n]
                upper = float(values.get(up, self.space.get_param(base, up)))
                r = x / upper
                if not 0 < r < 1:
                    raise FitSpecError(f"start {n} = {x} must lie in (0, {up} = {upper})")
                u[i] = np.log(r / (1 - r))
                continue
            if n in self.scales:
                u[i] = x / self.scales[n]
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

    def apply(self, u, base):
        return self.space.set_params(base, self.to_physical(u, base))
