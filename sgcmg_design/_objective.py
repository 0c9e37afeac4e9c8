"""Scalar design objectives from simulations of the gimbal over operating points.

An objective is built in two steps:

1. a **figure** per operating point, from the gimbal rate ``w`` (deg/s) over the stable window
   ``t >= t_stable`` with ``sgcmg_jax``'s analysis functions:

   - ``"smooth_amplitude"`` (the default): ``smooth_fluctuation_amplitude`` at temperature
     ``T_a = amplitude_temperature`` (deg/s; default ``SMOOTH_AMPLITUDE_TEMPERATURE`` = 0.1): over the
     ``n`` window samples the soft extremes ``M = T_a log((1/n) sum exp(w / T_a))`` and
     ``m = -T_a log((1/n) sum exp(-w / T_a))``, and the amplitude ``a`` of the sinusoid with that soft
     half range, ``T_a log I0(a / T_a) = (M - m) / 2``, so a sinusoidal rate reads its own amplitude
     at any ``T_a``; infinitely differentiable in the design; the hard amplitude as ``T_a -> 0``,
     ``sqrt(2)`` times the std as ``T_a -> inf``;
   - ``"amplitude"``: ``fluctuation_amplitude`` (half the peak-to-peak, deg/s; Fig. 21), exact but
     only piecewise smooth: a kink wherever another sample becomes the extreme;
   - ``"std"``: ``fluctuation_std`` (deg/s; Fig. 21), smooth in the design;
   - ``"harmonic"``: ``harmonic_amplitudes`` at ``h`` times the flywheel frequency (deg/s;
     Figs. 17, 23), a linear projection of the rate, smooth in the design where the line is not 0;

2. an **aggregate** of the figures ``f_i`` weighted by ``w_i`` (dimensionless weights):

   - ``"weighted_sum"``: ``J = sum_i w_i f_i``;
   - ``"worst_case"``: the smooth maximum ``J = T log sum_i exp(w_i f_i / T)`` (log-sum-exp with
     temperature ``T``, deg/s): ``max_i w_i f_i <= J <= max_i w_i f_i + T log(m)`` for ``m``
     points, differentiable everywhere, tending to the (kinked) maximum as ``T -> 0``: points whose
     figures cross within ~``T`` of each other are blended, not switched.

Smoothness: ``"amplitude"`` has a kink wherever another sample becomes the extreme, and a
gradient method follows its wiggles (L-BFGS stalls at a kink); ``"smooth_amplitude"``, ``"std"``
and ``"harmonic"`` are smooth.  ``T_a`` should be a few times the differences between competing
extremes, and of the order of the signal's drift where an extreme sits at the window's edge; the
default 0.1 deg/s reads close to the hard amplitude where the worst case lives (several deg/s).
The scans behind these choices (``benchmarks/design_smoothness.py``): docs/design.md.

``transient_length`` and ``settling_time`` are sample times: piecewise constant in the design, so
their gradient is zero almost everywhere and a gradient-based optimiser cannot use them; they are
reported (``transient_length`` of the rate, in ``figures``) but refused as objectives, with that
reason (``DesignError``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import sgcmg_jax as sj

METRICS = ("smooth_amplitude", "amplitude", "std", "harmonic")
"""The figures an objective can be built from, the default first (``"amplitude"`` is only piecewise
smooth in the design; the others are smooth)."""

SMOOTH_AMPLITUDE_TEMPERATURE = 0.1
"""Default temperature of the ``"smooth_amplitude"`` metric, deg/s (measured: module docstring)."""

REPORT_ONLY = {
    "transient_length": "a sample time: piecewise constant in the design, its gradient is zero almost "
    "everywhere (it is reported in design.json's figures)",
    "settling_time": "a sample time after a step: piecewise constant in the design, its gradient is zero "
    "almost everywhere",
}
AGGREGATES = ("worst_case", "weighted_sum")
"""How an objective combines the operating points' figures (module docstring): smooth maximum or weighted sum."""


class DesignError(ValueError):
    """A design study that cannot be run as given; the message names the problem and the fix."""


@dataclasses.dataclass(frozen=True)
class Objective:
    """How the operating points' gimbal rates become one number (see the module docstring).

    Frozen and hashable: it is a static argument of the compiled objective.

    Args:
        metric: ``"smooth_amplitude"`` (default; temperature ``amplitude_temperature``),
            ``"amplitude"`` (exact, kinks), ``"std"`` or ``"harmonic"`` (with ``harmonic`` = h).
        aggregate: ``"worst_case"`` (default: log-sum-exp, temperature ``temperature``) or
            ``"weighted_sum"``.
        harmonic: h, the multiple of the flywheel frequency of the ``"harmonic"`` metric (default 1 =
            the 1x line).
        temperature: T of the worst case's log-sum-exp (deg/s; default 0.1).
        amplitude_temperature: T of the ``"smooth_amplitude"`` soft maximum and minimum over the
            samples (deg/s; default ``SMOOTH_AMPLITUDE_TEMPERATURE``); unused by other metrics.

    Raises:
        DesignError: a report-only metric (``transient_length``, ``settling_time``: their gradient is
            zero almost everywhere), an unknown metric or aggregate, a harmonic that is not a whole
            number >= 1, or a temperature that is not > 0.
    """

    metric: str = "smooth_amplitude"
    aggregate: str = "worst_case"
    harmonic: int = 1
    temperature: float = 0.1
    amplitude_temperature: float = SMOOTH_AMPLITUDE_TEMPERATURE

    def __post_init__(self):
        if self.metric in REPORT_ONLY:
            raise DesignError(
                f"objective metric {self.metric!r} cannot be optimised by gradient: {REPORT_ONLY[self.metric]}. "
                f"Fix: use one of {', '.join(METRICS)}"
            )
        if self.metric not in METRICS:
            raise DesignError(f"unknown objective metric {self.metric!r}. Fix: use one of {', '.join(METRICS)}")
        if self.aggregate not in AGGREGATES:
            raise DesignError(f"unknown aggregate {self.aggregate!r}. Fix: use one of {', '.join(AGGREGATES)}")
        if not (isinstance(self.harmonic, int) and self.harmonic >= 1):
            raise DesignError(f"harmonic = {self.harmonic!r}: must be a whole number >= 1 (1 = the 1x line)")
        if not (np.isfinite(self.temperature) and self.temperature > 0):
            raise DesignError(
                f"temperature = {self.temperature!r} deg/s: must be > 0 (the smoothing of the worst case)"
            )
        if not (np.isfinite(self.amplitude_temperature) and self.amplitude_temperature > 0):
            raise DesignError(
                f"amplitude_temperature = {self.amplitude_temperature!r} deg/s: must be > 0 (the smoothing of "
                "the smooth amplitude's maximum and minimum over the samples)"
            )

    @property
    def label(self) -> str:
        what = {
            "smooth_amplitude": f"smooth fluctuation amplitude (T = {self.amplitude_temperature:g})",
            "amplitude": "fluctuation amplitude",
            "std": "fluctuation std",
            "harmonic": f"{self.harmonic}x harmonic",
        }
        how = "smooth worst case" if self.aggregate == "worst_case" else "weighted sum"
        return f"{how} of the gimbal-rate {what[self.metric]} (deg/s)"


def point_figure(objective: Objective, ts, rate_deg_s, mask, rpm):
    """The figure of one operating point (deg/s) from its gimbal rate over ``mask``."""
    if objective.metric == "smooth_amplitude":
        return sj.smooth_fluctuation_amplitude(rate_deg_s, mask, objective.amplitude_temperature)
    if objective.metric == "amplitude":
        return sj.fluctuation_amplitude(rate_deg_s, mask)
    if objective.metric == "std":
        return sj.fluctuation_std(rate_deg_s, mask)
    return sj.harmonic_amplitudes(ts, rate_deg_s, rpm / 60.0, (objective.harmonic,), mask)[0]


def aggregate(objective: Objective, figures, weights):
    """``J`` from the figures ``f_i`` and weights ``w_i`` (module docstring)."""
    v = jnp.asarray(weights) * jnp.asarray(figures)
    if objective.aggregate == "weighted_sum":
        return jnp.sum(v)
    t = objective.temperature
    return t * jax.nn.logsumexp(v / t)


@jax.jit
def _figures(ts, rate_deg_s, mask, rpm, amplitude_temperature):
    # one compiled program: eagerly, each analysis call compiles its own small programs
    h = sj.harmonic_amplitudes(ts, rate_deg_s, rpm / 60.0, (1, 2, 3), mask)
    return jnp.stack(
        [
            sj.fluctuation_amplitude(rate_deg_s, mask),
            sj.smooth_fluctuation_amplitude(rate_deg_s, mask, amplitude_temperature),
            sj.fluctuation_std(rate_deg_s, mask),
            h[0],
            h[1],
            h[2],
            jnp.sum(jnp.where(mask, rate_deg_s, 0.0)) / jnp.sum(mask),
            sj.transient_length(ts, rate_deg_s, 0.05, atol=0.05),
        ]
    )


FIGURE_NAMES = (
    "amplitude_deg_s",
    "smooth_amplitude_deg_s",
    "std_deg_s",
    "harmonic_1x_deg_s",
    "harmonic_2x_deg_s",
    "harmonic_3x_deg_s",
    "mean_rate_deg_s",
    "transient_length_s",
)


def report_figures(
    ts, rate_deg_s, mask, rpm, amplitude_temperature: float = SMOOTH_AMPLITUDE_TEMPERATURE
) -> dict[str, float]:
    """Every figure of one point for design.json (``FIGURE_NAMES``: deg/s, the transient in s):
    fluctuation amplitude, smooth amplitude (at ``amplitude_temperature``, deg/s) and std, 1x/2x/3x
    harmonics and the mean rate over the stable window, and the rate's transient length
    (``transient_length``, tol 0.05, a 0.05 deg/s floor)."""
    v = np.asarray(
        _figures(
            jnp.asarray(ts),
            jnp.asarray(rate_deg_s),
            jnp.asarray(mask),
            jnp.asarray(float(rpm)),
            jnp.asarray(float(amplitude_temperature)),
        )
    )
    return {n: float(x) for n, x in zip(FIGURE_NAMES, v)}
