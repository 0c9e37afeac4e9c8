"""The solver settings of a simulation, as one object: ``SolverSettings``.

``simulate(params, inputs, ts, settings=SolverSettings(rtol=1e-10))`` takes them whole; its keyword
options (``simulate(..., rtol=1e-10)``, typed by :class:`SolverOptions`) override the fields of
``settings`` (default ``SolverSettings()``).  Defaults come from the convergence study
``benchmarks/convergence.py``, recorded in ``docs/model.md`` ("Solver and convergence").
"""

from __future__ import annotations

import dataclasses
from typing import Literal, TypedDict

import diffrax
import equinox as eqx

DEFAULT_RTOL = 1e-8
"""Default relative tolerance of ``simulate``'s PID step controller (convergence study:
benchmarks/results/convergence.md)."""
DEFAULT_ATOL = 1e-8  # on the scaled state (see STATE_SCALE): 1e-14 rad on the rocking angles
"""Default absolute tolerance of ``simulate``, on the state divided by ``STATE_SCALE`` (so 1e-14 rad
on the rocking angles, 1e-8 rad on the gimbal angle)."""
DEFAULT_MAX_STEPS = 500_000
"""Default step budget of one ``simulate`` call; a solve that needs more fails (``SimulationError``)."""

Engine = Literal["diffrax", "lean"]


class SolverSettings(eqx.Module):
    """How ``simulate`` integrates: the solver, its step control, its derivatives and its failures.

    Attributes:
        solver: a diffrax solver; ``None`` (default): ``default_solver()`` (Tsit5).
        rtol: relative tolerance of the PID step controller on the scaled state (default 1e-8).
        atol: absolute tolerance on the state divided by ``tolerance_scale`` (default 1e-8).
        dt0: first step (s); default chosen by diffrax; with ``adaptive=False`` the constant step.
        dtmax: largest step (s); default none.
        max_steps: step budget (default 500000); a solve that needs more fails.
        adjoint: ``None`` (default): ``reverse_adjoint(max_steps)`` (reverse mode: ``jax.grad``);
            ``diffrax.ForwardMode()`` (for ``jax.jvp`` / ``jax.jacfwd``, the Gauss-Newton fits: the
            tangents on the state's steps) or ``ErrorControlledForward()`` (forward mode with the
            sensitivities under the step controller's error control: ``_sensitivity.py``).
        throw: raise ``SimulationError`` when the solver fails or the state turns non-finite; with
            ``throw=False`` the status is in ``Trajectory.result`` / ``Trajectory.ok`` (batched use).
        adaptive: ``False`` takes constant steps of ``dt0`` (for step-size studies and for gradients
            of the exact discrete map; the paper's setting is RK4 at 1e-4 s).
        engine: ``"diffrax"`` (default, the reference: ``diffrax.diffeqsolve``) or ``"lean"`` (the
            same solver, controller and dense output in a leaner loop, ``_stepper.py``: cheaper
            steps, equal to diffeqsolve up to rounding; adaptive steps, explicit FSAL solvers such
            as Tsit5/Dopri5/Dopri8; step inputs are clipped at their jumps as diffeqsolve does).
        tolerance_scale: per state component, the magnitude the tolerances are relative to, shape
            (9,): the solver integrates the state divided by it, so ``atol`` is absolute on that
            scaled state.  ``None`` (default): ``STATE_SCALE`` (the typical magnitudes: the rocking
            angles held to ~1e-14 rad).  ``GIMBAL_TOLERANCE_SCALE`` holds the rocking 100x looser,
            for solves whose outputs are the gimbal's angle and rate (the fits): fewer steps, the
            gimbal angle within the solver's error of the default's (docs/model.md, "Solver and
            convergence").
    """

    solver: diffrax.AbstractSolver | None = None
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    dt0: float | None = None
    dtmax: float | None = None
    max_steps: int | None = DEFAULT_MAX_STEPS
    adjoint: diffrax.AbstractAdjoint | None = None
    throw: bool = True
    adaptive: bool = True
    engine: Engine = "diffrax"
    tolerance_scale: object = None

    def replace(self, **options) -> SolverSettings:
        """A copy with the fields named in ``options`` replaced.

        Raises:
            TypeError: a name that is not a field, with the fields listed.
        """
        unknown = sorted(set(options) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise TypeError(
                f"unknown solver option(s) {', '.join(unknown)}: use the fields of sgcmg_jax.SolverSettings "
                f"({', '.join(f.name for f in dataclasses.fields(self))})"
            )
        return dataclasses.replace(self, **options) if options else self


class SolverOptions(TypedDict, total=False):
    """The keyword options of ``simulate``: the fields of ``SolverSettings``, each overriding it."""

    solver: diffrax.AbstractSolver | None
    rtol: float
    atol: float
    dt0: float | None
    dtmax: float | None
    max_steps: int | None
    adjoint: diffrax.AbstractAdjoint | None
    throw: bool
    adaptive: bool
    engine: Engine
    tolerance_scale: object


__all__ = ["SolverSettings", "SolverOptions", "DEFAULT_RTOL", "DEFAULT_ATOL", "DEFAULT_MAX_STEPS"]
