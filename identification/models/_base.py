"""What the fitter needs from a model: the plug-in interface.

The fitter (``identification._fit``) knows nothing of gimbals or axes.  A model plug-in turns a
loaded log into arrays (``LogData``), simulates the measured channels from a parameter PyTree, and
says how its parameters are named, bounded and constrained.  Everything else (the transform
layer, residual formation, Levenberg-Marquardt / optax, the covariance, identifiability, reports,
checkpoints) is shared.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


@dataclasses.dataclass
class LogData:
    """One log, prepared for fitting.

    inputs: a PyTree of arrays (what the model's ``predict`` needs besides the parameters).
    ts: sample times (s).  targets: channel -> measured samples.  scales: channel -> residual unit
    (one encoder count, say); residuals are divided by it so that all channels are O(1) per noise
    unit.  init: the initial state (array).  label: for reports.
    """

    log: Any
    inputs: Any
    ts: np.ndarray
    targets: dict[str, np.ndarray]
    scales: dict[str, float]
    init: np.ndarray
    label: str


class FitModel:
    """Base class of model plug-ins.  Subclasses set the class attributes and implement the methods.

    name: the model's name ("sgcmg", "axis"); default_free: free parameters by default;
    stages: residual kinds in order, a homotopy ("increments": sample-to-sample differences, which
    do not accumulate a transient misfit; "levels": the samples themselves); n_nuisance: nuisance
    parameters per log (fitted, reported, not physical); ratio_pairs: {name: upper} fitted as
    name = upper * sigmoid(u), so name < upper always; signed: names fitted in linear space
    (offsets); suggestions: name -> an experiment that would determine it better.
    """

    name: str = "?"
    default_free: tuple[str, ...] = ()
    stages: tuple[str, ...] = ("levels",)
    n_nuisance: int = 0
    ratio_pairs: Mapping[str, str] = {}
    signed: frozenset[str] = frozenset()
    suggestions: Mapping[str, str] = {}
    # residuals of a failed solve: this many residual units (a huge misfit, never a NaN)
    failed_residual: float = 1e6

    # -- parameters ------------------------------------------------------------------------
    def default_base(self):
        raise NotImplementedError

    def start_params(self, logs, options):
        """The base parameters of a fit given none: ``default_base()``; a plug-in may estimate them
        from the logs instead (the axis: an inverse-model least-squares guess)."""
        return self.default_base()

    def resolve_name(self, name: str) -> str:
        raise NotImplementedError

    def get_param(self, base, name: str):
        raise NotImplementedError

    def set_params(self, base, values: Mapping[str, Any]):
        raise NotImplementedError

    def check_params(self, base):
        return base

    def params_to_dict(self, base) -> dict[str, float]:
        raise NotImplementedError

    def unit(self, name: str) -> str:
        return ""

    def nuisance_names(self, data: Sequence[LogData]) -> list[str]:
        return [f"{d.label}.nuisance[{k}]" for d in data for k in range(self.n_nuisance)]

    # -- data and simulation ---------------------------------------------------------------
    def prepare(self, log, options) -> LogData:
        raise NotImplementedError

    def check_data(self, data: LogData, base) -> None:
        """Raise a clear error if a log cannot be simulated with these parameters."""

    def channels(self, kind: str) -> list[tuple[str, bool]]:
        """(channel, profile its mean offset out) pairs entering the residuals of ``kind``."""
        raise NotImplementedError

    def predict(self, params, inputs, ts, init, nuisance, *, options, forward: bool):
        """(channel -> simulated samples, ok flag).  Traced: must work under jit/vmap/jacfwd."""
        raise NotImplementedError

    def nuisance_grid(self, options) -> np.ndarray | None:
        """Candidate start values of a scalar nuisance, tried log by log; None: start at 0."""
        return None
