"""The settings of a fit (``FitOptions``), checked when they are made, before any work is done."""

from __future__ import annotations

import dataclasses
import math

from ._errors import FitSpecError

METHODS = ("lm", "lbfgs", "adam")


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Settings of a fit, generic to every model plug-in.

    Args:
        method: "lm" (optimistix Levenberg-Marquardt, forward-mode Jacobian through diffrax; the
            default), "lbfgs" (optax L-BFGS with its zoom line search, reverse-mode gradient; see
            ``identification.fitting._optimisers.LBFGSRunner``) or "adam" (optax, reverse-mode gradient: for
            stochastic or mini-batched use; on a deterministic fit it is far slower than either).
        max_iterations: optimiser iterations over all stages together (default 60).
        checkpoint_every: iterations per chunk (default 5); a checkpoint is written after each chunk,
            so a killed fit resumes on the same path to the same answer.
        dt: ``None`` (default) simulates with adaptive steps at ``rtol``/``atol``; a number (s) takes
            constant steps of that size, whose Jacobian is exactly that of the discrete map.  Explicit
            steps go unstable in fast slip (the bristle relaxation rate sigma0 |v| / g reaches ~1e5 /s),
            so only for logs without large slip, and only where the plug-in offers it.
        rtol: the solver's relative tolerance; ``None`` (default) takes the plug-in's own
            (``FitModel.solver_defaults``: the gimbal 1e-8, the axis 1e-7).
        atol: the solver's absolute tolerance; ``None`` (default): the plug-in's (the gimbal 1e-8, the
            axis 1e-9).
        max_steps: the solver's step budget; ``None`` (default): the plug-in's (the gimbal 400 000, the
            axis 1 000 000).
        lm_rtol: Levenberg-Marquardt's relative step-size convergence test (optimistix's; default 1e-7).
        lm_atol: its absolute step-size convergence test (default 1e-9).
        lbfgs_memory: the number of past steps L-BFGS keeps for its inverse-Hessian estimate (default 10).
        lbfgs_rtol: L-BFGS converges when the decrease its quadratic model still predicts,
            g^T H^-1 g / 2 (g the gradient, H^-1 the L-BFGS inverse Hessian), is below lbfgs_rtol
            times the cost: near the minimum the cost is then within that fraction of its floor
            (default 1e-10).
        adam_learning_rate: the Adam step size in the unconstrained (mostly log) parameters (default
            0.05).
        adam_final_learning_rate: ``None`` (default) keeps the step size constant; a number decays it
            exponentially from ``adam_learning_rate`` to this value over ``max_iterations`` steps of a
            stage, then holds it.  Adam is a first-order method with a diagonal scaling: where the
            Gauss-Newton Hessian stays ill-conditioned after diagonal scaling, as on a deterministic
            fit of the gimbal, it needs thousands of steps whatever the schedule (the conditioning
            and the runs: docs/identification.md, "Optimiser"; docs/performance.md).  Adam is kept
            for stochastic or mini-batched objectives, where a line search does not apply.
        stagnation_rtol: the last stage also ends when a whole chunk lowers the cost by less than
            this fraction (default 1e-6; with noisy data that is far below one unit of the noise
            variance in the sum of squares).
        homotopy_stagnation_rtol: the same for the stages before the last (the gimbal's increments;
            default 1e-3).  They only bring the start into the basin of the last stage, which makes the
            answer and the error bars, so they stop at a coarser test (docs/identification.md,
            "Optimiser").
        converged_se: a stage also ends when the Gauss-Newton step from the current point, the
            distance to the minimum of the linearised model, is shorter than this many standard
            errors (its Mahalanobis length under the covariance s^2 (J^T J)^-1, s^2 the residual
            variance; every parameter is then within that many of its own standard errors of the
            minimum).  Default 0.05 for the last stage: the statistical form of "converged", in the
            spirit of Bates and Watts' relative-offset criterion; on the bundled logs the crawl along
            the F_C-omega_s ridge changed the cost by 1e-4 % per chunk for 25 iterations that moved
            no value by a tenth of its error bar.
        homotopy_converged_se: the same for the stages before the last (default 1.0: they only
            bring the start into the last stage's basin).
        devices: how many of jax's devices the logs are dealt over (``None``, default: all of them; 1:
            one).  Each device integrates its share concurrently: on a CPU started with several host
            devices (``import sgcmg_jax`` starts one per core unless ``SGCMG_DEVICES=1`` or a device
            count of the user's own was set before it) a fit uses every core, where one device
            runs the logs' solves one after another.  Forward-mode problems only (Levenberg-Marquardt
            and the error bars); the answers equal the one-device ones to the solver's tolerance.
        progress: a tqdm progress bar on stderr (default True).
        coloured_residuals: widen the error bars by the residuals' autocorrelation time
            (``identification.fitting._uncertainty``; default True).
        curvature_check: after the fit, check whether each free parameter's standard error changes
            by more than a factor 1.2 (``CURVATURE_FACTOR``) within +-1 SE
            (``identification.fitting._curvature``): the slope of its logarithm from 2 residual
            evaluations per parameter, the standard error at +-1 SE from 2 Jacobians for a parameter
            whose slope lies near the threshold.  A flagged
            parameter is named in the report and profiled by ``identification.profile``'s default.
            Default True; False skips it (its cost: docs/identification.md, "Curvature warning").

    Raises:
        FitSpecError: an unknown method, or a setting out of its range (the error names it).
    """

    method: str = "lm"
    max_iterations: int = 60
    checkpoint_every: int = 5
    dt: float | None = None
    rtol: float | None = None
    atol: float | None = None
    max_steps: int | None = None
    lm_rtol: float = 1e-7
    lm_atol: float = 1e-9
    lbfgs_memory: int = 10
    lbfgs_rtol: float = 1e-10
    adam_learning_rate: float = 0.05
    adam_final_learning_rate: float | None = None
    stagnation_rtol: float = 1e-6
    homotopy_stagnation_rtol: float = 1e-3
    converged_se: float = 0.05
    homotopy_converged_se: float = 1.0
    devices: int | None = None
    progress: bool = True
    coloured_residuals: bool = True
    curvature_check: bool = True

    def __post_init__(self):
        if self.method not in METHODS:
            raise FitSpecError(f"unknown method {self.method!r}: use one of {', '.join(map(repr, METHODS))}")
        for name in ("max_iterations", "checkpoint_every", "lbfgs_memory"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise FitSpecError(f"FitOptions.{name} = {v!r}: must be a whole number >= 1")
        if self.max_steps is not None and (not isinstance(self.max_steps, int) or self.max_steps < 1):
            raise FitSpecError(f"FitOptions.max_steps = {self.max_steps!r}: must be a whole number >= 1 or None")
        if self.devices is not None and (not isinstance(self.devices, int) or self.devices < 1):
            raise FitSpecError(f"FitOptions.devices = {self.devices!r}: must be a whole number >= 1 or None")
        for name in ("dt", "rtol", "atol"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FitSpecError(f"FitOptions.{name} = {v!r}: must be a positive number (or None)")
        for name in ("lm_rtol", "lm_atol", "lbfgs_rtol", "adam_learning_rate"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FitSpecError(f"FitOptions.{name} = {v!r}: must be a positive number")
        v = self.adam_final_learning_rate
        ok = isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= self.adam_learning_rate
        if v is not None and not ok:
            raise FitSpecError(
                f"FitOptions.adam_final_learning_rate = {v!r}: must be a positive number no larger than "
                f"adam_learning_rate ({self.adam_learning_rate!r}), or None for a constant step size"
            )
        for name in ("stagnation_rtol", "homotopy_stagnation_rtol", "converged_se", "homotopy_converged_se"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0):
                raise FitSpecError(f"FitOptions.{name} = {v!r}: must be >= 0")

    def replace(self, **changes) -> FitOptions:
        """A copy with ``changes`` (checked again)."""
        return dataclasses.replace(self, **changes)
