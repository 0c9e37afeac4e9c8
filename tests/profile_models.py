"""Tiny closed-form model plug-ins for the interval tests and the coverage study: no ODE, so a fit
and its profiles cost milliseconds, yet they run through the fitter's own Problem, transform, LM
runner, covariance and profile code (``identification.fit`` / ``identification.profile``).

* ``LinearModel``: y = F_S g1(t) + F_C g2(t) + offset, linear in its parameters, with F_C fitted
  as a ratio below F_S (as the gimbal's), F_S in log space and the offset signed.  Its profile
  likelihood is exactly quadratic: profile and Wald intervals coincide.
* ``RiseModel``: y = A (1 - exp(-k t)), nonlinear in k; for fixed k it is linear in A, so the
  profile of k has a closed form (``rise_profile_ssr``), the independent reference.
"""

from __future__ import annotations

import dataclasses
import types

import jax.numpy as jnp
import numpy as np

import identification as idn


@dataclasses.dataclass
class ToyLog:
    t: np.ndarray
    y: np.ndarray
    label: str = "toy"
    path: str = "toy.csv"
    sha256: str = "-"
    sidecar_sha256: str = "-"
    metadata: dict = dataclasses.field(default_factory=dict)


class _Toy(idn.FitModel):
    name = "toy"
    params: dict[str, float] = {}

    def default_base(self):
        return dict(self.params)

    def resolve_name(self, name):
        if name not in self.params:
            raise KeyError(f"{name!r}: known parameters {sorted(self.params)}")
        return name

    def get_param(self, base, name):
        return base[self.resolve_name(name)]

    def set_params(self, base, values):
        return {**base, **dict(values)}

    def check_params(self, base):
        return dict(base)

    def params_to_dict(self, base):
        return {k: float(v) for k, v in base.items()}

    def unit(self, name):
        return "1"

    def prepare(self, log, options):
        return idn.models.LogData(
            log=log,
            inputs=jnp.asarray(log.t),
            ts=np.asarray(log.t),
            targets={"y": np.asarray(log.y)},
            scales={"y": 1.0},
            init=np.zeros(1),
            label=log.label,
        )

    def channels(self, kind):
        return [("y", False)]


class LinearModel(_Toy):
    params = dict(F_S=2.0, F_C=1.0, offset=0.5)
    default_free = ("F_S", "F_C", "offset")
    ratio_pairs = types.MappingProxyType({"F_C": "F_S"})
    signed = frozenset({"offset"})

    @staticmethod
    def basis(t):
        return np.sin(3.0 * t) + 1.5, np.cos(2.0 * t) * t

    def predict(self, params, inputs, ts, init, nuisance, *, options, forward):
        t = inputs
        y = params["F_S"] * (jnp.sin(3.0 * t) + 1.5) + params["F_C"] * jnp.cos(2.0 * t) * t + params["offset"]
        return {"y": y}, jnp.asarray(True)


class RiseModel(_Toy):
    params = dict(A=1.0, k=2.0)
    default_free = ("A", "k")

    def predict(self, params, inputs, ts, init, nuisance, *, options, forward):
        return {"y": params["A"] * (1.0 - jnp.exp(-params["k"] * inputs))}, jnp.asarray(True)


def toy_log(model, truth, t, noise, seed) -> ToyLog:
    rng = np.random.default_rng(seed)
    y, _ = model.predict(truth, jnp.asarray(t), t, None, None, options=None, forward=True)
    return ToyLog(t=np.asarray(t), y=np.asarray(y["y"]) + noise * rng.normal(size=np.size(t)))


def rise_profile_ssr(k, t, y) -> float:
    """min over A of sum (y - A (1 - e^{-k t}))^2: A = y.g / g.g (linear least squares)."""
    g = 1.0 - np.exp(-k * t)
    a = (y @ g) / (g @ g)
    r = y - a * g
    return float(r @ r)
