"""What the fitter needs from a model: the plug-in interface.

The fitter (``identification.fitting._problem``, ``_fit``, ``_optimisers``) knows nothing of gimbals or
axes.  Two interfaces, one inside the other:

- ``ParameterSpace``: a named parameter space, all that the constraint layer
  (``identification.ParameterTransform``) needs: canonical names (``resolve_name``), reading and
  replacing leaves of a parameter PyTree (``get_param``, ``set_params``), which names are signed
  (fitted in linear space) and which are bounded by another (``ratio_pairs``).  A design study or a
  calibration implements these three methods and two attributes, nothing else.
- ``FitModel(ParameterSpace)``: a model plug-in.  It turns a loaded log into arrays (``LogData``),
  simulates the measured channels from a parameter PyTree, and says which nuisances each log
  carries, which solver settings it honours, what noise its channels carry and what it adds to the
  report.

Everything else (the transform layer, residual formation, Levenberg-Marquardt / optax, the
covariance, identifiability, reports, checkpoints) is shared.
"""

from __future__ import annotations

import abc
import dataclasses
import os
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

import sgcmg_jax as sj

from .._errors import FitSpecError

_EMPTY: Mapping[str, str] = MappingProxyType({})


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


class ParameterSpace(abc.ABC):
    """A named parameter space: the names of a parameter PyTree and how they are constrained.

    What ``identification.ParameterTransform`` maps unconstrained fit variables onto.  Subclasses
    implement ``resolve_name``, ``get_param`` and ``set_params`` and may override the class
    attributes (immutable: frozensets, read-only mappings).

    Attributes:
        signed: canonical names fitted in linear space (offsets, any sign); every other name is
            positive and fitted in log space (bounded: log-sigmoid between its bounds).
        ratio_pairs: {name: upper} fitted as name = upper * sigmoid(u), so 0 < name < upper
            always (the gimbal's Coulomb friction below its static friction).
    """

    signed: frozenset[str] = frozenset()
    ratio_pairs: Mapping[str, str] = _EMPTY

    @abc.abstractmethod
    def resolve_name(self, name: str) -> str:
        """The canonical name of a parameter; ``KeyError`` naming the known ones otherwise."""

    @abc.abstractmethod
    def get_param(self, base, name: str) -> Any:
        """The value of ``name`` (any accepted spelling) in the parameter PyTree ``base``."""

    @abc.abstractmethod
    def set_params(self, base, values: Mapping[str, Any]) -> Any:
        """A copy of ``base`` with the named leaves replaced (values may be traced)."""


class FitModel(ParameterSpace):
    """Base class of model plug-ins: a ``ParameterSpace`` (its names by default those of
    ``default_base()``'s ``sgcmg_jax`` PyTree) that can also simulate logs.  Subclasses implement
    the abstract methods and may override the class attributes (immutable here: tuples,
    frozensets, read-only mappings).

    name: the model's name ("sgcmg", "axis"), recorded in fit.json.  default_free: free parameters
    by default.  stages: residual kinds in order, a homotopy ("increments": sample-to-sample
    differences, which do not accumulate a transient misfit; "levels": the samples themselves).
    n_nuisance: nuisance parameters per log (fitted, reported, not physical).  ratio_pairs, signed:
    as ``ParameterSpace``.  suggestions: name -> an experiment that would determine it
    better.  solver_defaults: rtol, atol, max_steps used where ``FitOptions`` leaves them ``None``.
    constant_steps: whether ``FitOptions.dt`` (constant solver steps) is offered.  validates:
    whether ``validate`` (held-out logs) is offered.
    """

    name: ClassVar[str] = "?"
    default_free: tuple[str, ...] = ()
    stages: tuple[str, ...] = ("levels",)
    n_nuisance: int = 0
    suggestions: Mapping[str, str] = _EMPTY
    solver_defaults: Mapping[str, Any] = MappingProxyType(dict(rtol=1e-8, atol=1e-8, max_steps=400_000))
    constant_steps: bool = False
    validates: bool = False
    # residuals of a failed solve: this many residual units (a huge misfit, never a NaN)
    failed_residual: float = 1e6

    # -- parameters ------------------------------------------------------------------------
    @abc.abstractmethod
    def default_base(self):
        """The parameter PyTree a fit starts from when given none and the logs say nothing."""

    def start_params(self, logs, options):
        """The base parameters of a fit given none: ``default_base()``; a plug-in may estimate them
        from the logs instead (the axis: an inverse-model least-squares guess)."""
        return self.default_base()

    def base_from_file(self, path: str | os.PathLike):
        """Base parameters from a JSON file of {name: value} (SI units) over ``default_base()``,
        checked (``sgcmg_jax.load_params``)."""
        return sj.load_params(path, self.default_base())

    def value_source(self, name: str, *, start: bool = True) -> str:
        """Where the value of ``name`` (a canonical name) comes from, as the fit report names a
        held parameter's source: in ``start_params`` (``start=True``) or in ``default_base``
        (``start=False``)."""
        return "the model's start (start_params)" if start else "the model's default (default_base)"

    def resolve_name(self, name: str) -> str:
        """The canonical name of a parameter (KeyError naming the known ones)."""
        return sj.resolve_name(name, self.default_base())

    def get_param(self, base, name: str):
        """The value of ``name`` in ``base`` (``sgcmg_jax.get_param``)."""
        return sj.get_param(base, self.resolve_name(name))

    def set_params(self, base, values: Mapping[str, Any]):
        """A copy of ``base`` with named leaves replaced (values may be traced)."""
        return sj.set_params(base, values)

    def check_params(self, base):
        """Raise ``sgcmg_jax.ParameterError`` for values outside their physical range."""
        return sj.check_params(base)

    def params_to_dict(self, base) -> dict[str, float]:
        return sj.params_to_dict(base)

    def unit(self, name: str) -> str:
        return sj.parameter_units(self.default_base())[self.resolve_name(name)]

    def nuisance_names(self, data: Sequence[LogData]) -> list[str]:
        return [f"{d.label}.nuisance[{k}]" for d in data for k in range(self.n_nuisance)]

    def nuisance_document(self, data: Sequence[LogData], values: np.ndarray) -> dict:
        """The fitted nuisances as they go into fit.json."""
        return {n: float(v) for n, v in zip(self.nuisance_names(data), values)}

    def report_entries(self, residual_std: float, scales: Mapping[str, float]) -> dict:
        """Model-specific entries of the identifiability report, from the residual standard
        deviation (in residual units) and the channels' residual units."""
        return {}

    # -- options ---------------------------------------------------------------------------
    def check_options(self, options) -> None:
        """Raise ``FitSpecError`` for settings this plug-in cannot honour."""
        if options.dt is not None and not self.constant_steps:
            raise FitSpecError(
                f"FitOptions.dt = {options.dt}: the {self.name} model is simulated with adaptive "
                "steps only. Fix: leave dt at None and set rtol/atol instead"
            )

    def solver_settings(self, options) -> dict[str, Any]:
        """rtol, atol, max_steps and dt: ``options`` where set, else this plug-in's defaults."""
        out = {
            k: (getattr(options, k) if getattr(options, k) is not None else v) for k, v in self.solver_defaults.items()
        }
        out["dt"] = options.dt
        return out

    # -- data and simulation ---------------------------------------------------------------
    @abc.abstractmethod
    def prepare(self, log, options) -> LogData:
        """The arrays of one log (raise a clear error for a log of another kind)."""

    def check_data(self, data: LogData, base) -> None:  # noqa: B027 (optional hook, no-op by default)
        """Raise a clear error if a log cannot be simulated with these parameters."""

    @abc.abstractmethod
    def channels(self, kind: str) -> list[tuple[str, bool]]:
        """(channel, profile its mean offset out) pairs entering the residuals of ``kind``."""

    def channel_unit(self, channel: str, data: LogData) -> str:
        """The physical unit of ``channel``'s samples in the log of ``data`` ("rad", "m", "N m"),
        for the plots' axis labels; "" where a plug-in does not say (the default)."""
        return ""

    @abc.abstractmethod
    def predict(self, params, inputs, ts, init, nuisance, *, options, forward: bool) -> tuple[dict[str, Any], Any]:
        """(channel -> simulated samples, ok flag).  Traced: must work under jit/vmap/jacfwd.
        ``forward``: forward-mode sensitivities (diffrax.ForwardMode) rather than reverse mode."""

    def measurement_noise(self, data: LogData) -> float | None:
        """The white-noise standard deviation of one sample of the fit's one channel in ``data``'s
        log, in the channel's unit, as the experiment was planned (the Cramer-Rao bound of a fit,
        ``FitResult.identifiability["crlb"]``, uses it); None (the default): not known, no bound."""
        return None

    def resonance_advice(self, frequency_Hz: float) -> str | None:
        """What to do about a residual line at ``frequency_Hz`` that the model does not explain
        (the fit's diagnostics print it); None (the default): the generic advice."""
        return None

    def nuisance_grid(self) -> np.ndarray | None:
        """Candidate start values of a scalar nuisance, tried log by log; None: start at 0."""
        return None

    def validate(self, params, log) -> dict:
        """Simulate a held-out log with fitted parameters and compare (where ``validates``)."""
        raise FitSpecError(
            f"validation on held-out logs is not offered for the {self.name} model. Fix: drop "
            "--validate and compare fits on held-out logs by hand"
        )
