"""A lean adaptive explicit Runge-Kutta loop: diffrax's method, without diffrax's generic loop.

Why: on CPU a diffrax step of this model costs about 7x the six vector-field evaluations it needs
(``benchmarks/step_cost.py``).  The time goes to the generic machinery: the Runge-Kutta stages run
in a nested while loop over the stages (dynamic slices of the tableau, a (stages, 9) buffer
written stage by stage), and ``SaveAt(ts=...)`` runs a second nested while loop on every step.
Here the stages are straight-line code (the tableau is static), and the output grid is written
only on the steps that cover an output time.

What is reused from diffrax, so that the step sequence is diffrax's: the solver's Butcher tableau
(``solver.tableau``), its dense interpolation (``solver.interpolation_cls``, evaluated at the
requested ``ts``), the step-size controller itself (``PIDController.init`` for the initial step,
``adapt_step_size`` for accept/reject and the next step), and diffeqsolve's end-point clipping
(tnext within 100 ULP of t1 snaps to t1).  NaN in the error estimate counts as an infinite error,
as in diffeqsolve.

Supported: explicit FSAL Runge-Kutta solvers whose tableau diffrax exposes (``Tsit5``,
``Dopri5``, ``Dopri8``), a ``PIDController``, or a ``ClipStepSizeController`` around one with
``jump_ts`` (the input steps of ``Signal.steps``: a step ends just before each jump, the next
starts just after it, and the FSAL stage is evaluated afresh there, as diffeqsolve does on
``made_jump``), outputs at ``ts`` with ``ts[0] == t0 < ts[-1]``.

Differentiation: ``reverse=True`` runs the loops as ``equinox.internal.while_loop(kind=
"checkpointed")`` (what ``RecursiveCheckpointAdjoint`` does: ``jax.grad`` works, memory O(log n)
checkpoints); ``reverse=False`` runs ``lax.while_loop`` (forward mode only: ``jax.jvp``,
``jax.jacfwd``; the ``ForwardMode`` adjoint).  Step sizes carry no derivative (diffrax stops the
gradient through the controller's factor and the initial step), so AD differentiates the
discrete map on the chosen grid, as diffeqsolve does.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import diffrax
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
from jax import lax


class _Tab(NamedTuple):
    a: tuple  # rows of the lower triangle, python floats
    c: tuple
    b_sol: tuple
    b_err: tuple
    ssal: bool
    fsal: bool


def _tableau(solver) -> _Tab:
    tab = getattr(solver, "tableau", None)
    if tab is None or tab.implicit or not tab.fsal:
        raise ValueError(
            f"engine='lean' supports explicit FSAL Runge-Kutta solvers (Tsit5, Dopri5, Dopri8); "
            f"got {type(solver).__name__}. Use engine='diffrax'."
        )
    return _Tab(
        a=tuple(tuple(float(x) for x in row) for row in tab.a_lower),
        c=tuple(float(x) for x in tab.c),
        b_sol=tuple(float(x) for x in tab.b_sol),
        b_err=tuple(float(x) for x in tab.b_error),
        ssal=bool(tab.ssal),
        fsal=bool(tab.fsal),
    )


_COMBINE = "sum"
_WRITE = "cond"


def _combine(coeffs, ks):
    """sum_j coeffs[j] * ks[j]: elementwise multiply-adds over the non-zero coefficients (these
    fuse with the vector field's own elementwise code; ``tensordot``, diffrax's form, is a
    separate matrix-product call per stage on CPU)."""
    if _COMBINE == "dot":
        n = len(coeffs)
        return jnp.tensordot(
            jnp.asarray(coeffs, ks[0].dtype), jnp.stack(ks[:n]), axes=1, precision=lax.Precision.HIGHEST
        )
    out = None
    for a, k in zip(coeffs, ks):
        if a != 0.0:
            out = a * k if out is None else out + a * k
    return jnp.zeros_like(ks[0]) if out is None else out


def _rk_step(field, tab: _Tab, t0, t1, y0, f0, args):
    """One explicit RK step, stages unrolled.  Returns y1, error estimate, [k_i = f_i dt], f(t1, y1)."""
    dt = t1 - t0
    ks = [f0 * dt]
    yi = y0
    fi = f0
    for a_row, c in zip(tab.a, tab.c):
        yi = y0 + _combine(a_row, ks)
        ti = t1 if c == 1 else t0 + c * dt
        fi = field(ti, yi, args)
        ks.append(fi * dt)
    y1 = yi if tab.ssal else y0 + _combine(tab.b_sol, ks)
    y_err = _combine(tab.b_err, ks)
    return y1, y_err, ks, fi


class _State(NamedTuple):
    tprev: Any
    tnext: Any
    y: Any
    f0: Any
    jump: Any  # the step starts just after an input jump: f0 (FSAL) is stale and evaluated afresh
    cstate: Any
    idx: Any  # next output index
    ys: Any  # (n_ts + 1, n) output buffer, inf where not (yet) written; the last row is scratch
    n_acc: Any
    n_rej: Any
    result: Any  # diffrax.RESULTS


def _clip_to_end(tprev, tnext, t1, t1_clip_floor, keep_step):
    # diffrax._integrate._clip_to_end: within ~100 ULP of t1, snap to t1
    clip = tnext > t1_clip_floor
    tclip = jnp.where(keep_step, t1, tprev + 0.5 * (t1 - tprev))
    return jnp.where(clip, tclip, tnext)


def lean_solve(
    field,
    solver,
    controller: diffrax.PIDController,
    ts,
    y0,
    args,
    *,
    max_steps: int,
    reverse: bool = True,
    t0=None,
    dt0=None,
):
    """Integrate ``y' = field(t, y, args)`` from ``t0`` (default ``ts[0]``; ``t0 <= ts[0]``) to
    ``ts[-1]``; ``y`` at every ``ts``.

    Returns ``(ys, result, num_accepted_steps, num_rejected_steps)`` like diffeqsolve's ``sol.ys``,
    ``sol.result`` and ``sol.stats`` (with ``throw=False``: rows not reached are inf).
    """
    _check_controller(controller, max_steps)
    tab = _tableau(solver)
    ts = jnp.asarray(ts)
    n_ts = ts.shape[0]
    t0 = ts[0] if t0 is None else jnp.asarray(t0, ts.dtype)
    t1 = ts[-1]
    term = diffrax.ODETerm(field)
    error_order = solver.error_order(term)

    t1_clip_floor = _clip_floor(t1)

    # diffeqsolve hands the controller its terms wrapped (WrapTerm, for the time direction); the
    # initial-step heuristic then sees no ODETerm and starts from dt0 = 0.01 s.  Same here.
    tnext, cstate = controller.init(_wrapped(term), t0, t1, y0, dt0, args, solver.func, error_order)
    tnext = jnp.minimum(tnext, t1)
    f0 = field(t0, y0, args)

    # Output writing: an accepted step writes the first output time it covers, ``ts[idx]``, from
    # its dense interpolation.  If it covers more than one, the step is not taken yet: the next
    # iteration repeats it (same inputs, so bitwise the same step and the same acceptance) and
    # writes the next output, until the last one it covers; only then does the state advance and
    # the step count.  With steps shorter than the output spacing (this model: ~30 us steps, 1 ms
    # outputs) nothing is repeated, and no nested loop runs per step.  The write
    # (``_write_output``) is skipped on the steps that cover no output time.
    outer = _outer_loop(reverse, max_steps + n_ts)

    def cond(s: _State):
        return (s.tprev < t1) & (s.n_acc + s.n_rej < max_steps) & (s.result == diffrax.RESULTS.successful)

    def body(s: _State) -> _State:
        # after a jump the stored FSAL stage is f just before it: evaluate f afresh (diffrax's
        # made_jump); unvmap_any keeps the cond a branch under vmap, as diffrax's own does
        f0 = lax.cond(
            eqxi.unvmap_any(s.jump),
            lambda: jnp.where(s.jump, field(s.tprev, s.y, args), s.f0),
            lambda: s.f0,
        )
        y1, y_err, ks, f1 = _rk_step(field, tab, s.tprev, s.tnext, s.y, f0, args)
        y_err = jnp.where(jnp.isnan(y_err), jnp.inf, y_err)
        keep, tprev, tnext, made_jump, cstate, cres = controller.adapt_step_size(
            s.tprev, s.tnext, s.y, y1, args, y_err, error_order, s.cstate
        )
        tprev = jnp.minimum(tprev, t1)
        tnext = _clip_to_end(tprev, tnext, t1, t1_clip_floor, keep)

        i = jnp.minimum(s.idx, n_ts - 1)
        write = keep & (s.idx < n_ts) & (ts[i] <= s.tnext)
        more = write & (s.idx + 1 < n_ts) & (ts[jnp.minimum(s.idx + 1, n_ts - 1)] <= s.tnext)
        advance = ~more

        def value():
            interp = solver.interpolation_cls(t0=s.tprev, t1=s.tnext, y0=s.y, y1=y1, k=jnp.stack(ks))
            return interp.evaluate(ts[i])

        ys = _write_output(s.ys, write, i, value, scratch_row=n_ts if reverse or _WRITE == "scratch" else None)

        acc = keep & advance
        adv = lambda a, b: jnp.where(advance, a, b)
        result = diffrax.RESULTS.where(advance & (s.result == diffrax.RESULTS.successful), cres, s.result)
        return _State(
            tprev=adv(tprev, s.tprev),
            tnext=adv(tnext, s.tnext),
            y=jnp.where(acc, y1, s.y),
            f0=jnp.where(acc, f1, f0),
            jump=jnp.where(acc, made_jump, s.jump),
            cstate=jax.tree_util.tree_map(adv, cstate, s.cstate),
            idx=s.idx + jnp.where(write, 1, 0),
            ys=ys,
            n_acc=s.n_acc + jnp.where(acc, 1, 0),
            n_rej=s.n_rej + jnp.where(advance & ~keep, 1, 0),
            result=result,
        )

    final = outer(cond, body, _initial_state(t0, tnext, y0, f0, cstate, n_ts))
    result = diffrax.RESULTS.where(
        (final.tprev < t1) & (final.result == diffrax.RESULTS.successful),
        diffrax.RESULTS.max_steps_reached,
        final.result,
    )
    return final.ys[:n_ts], result, final.n_acc, final.n_rej


def _check_controller(controller, max_steps) -> None:
    """Raise ValueError unless ``controller`` is a ``PIDController``, or a ``ClipStepSizeController``
    around one with ``jump_ts`` only, and ``max_steps`` is finite: what the loop supports."""
    inner = controller.controller if isinstance(controller, diffrax.ClipStepSizeController) else controller
    if not isinstance(inner, diffrax.PIDController) or (
        isinstance(controller, diffrax.ClipStepSizeController) and controller.step_ts is not None
    ):
        raise ValueError(
            "engine='lean' needs a diffrax.PIDController, or a ClipStepSizeController(PIDController, "
            f"jump_ts=...) without step_ts; got {controller!r}"
        )
    if max_steps is None:
        raise ValueError("engine='lean' needs a finite max_steps")


def _clip_floor(t1):
    """The time 100 ULP below ``t1``: a step ending beyond it is clipped to ``t1`` (``_clip_to_end``)."""
    t1_clip_floor = t1
    for _ in range(100):
        t1_clip_floor = eqxi.prevbefore(t1_clip_floor)
    return t1_clip_floor


def _outer_loop(reverse: bool, max_iterations: int):
    """The loop ``(cond, body, init) -> final``: with ``reverse``, equinox's checkpointed while loop
    (``jax.grad`` works; the output buffer ``ys`` is declared as such), else ``lax.while_loop``
    (forward mode only)."""
    if reverse:

        def outer(cond, body, init):
            return eqxi.while_loop(
                cond, body, init, max_steps=max_iterations, buffers=lambda s: s.ys, kind="checkpointed"
            )
    else:

        def outer(cond, body, init):
            return lax.while_loop(cond, body, init)

    return outer


def _write_output(ys, write, i, value, *, scratch_row: int | None):
    """``ys`` with row ``i`` set to ``value()`` where ``write``.

    ``scratch_row`` given: write on every iteration, to that row when there is nothing to write
    (equinox's checkpointed-loop buffers support only ``.at[].set()``; the scratch row is never
    read back, so it carries no cotangent).  None: a ``lax.cond`` that skips the write (and the
    interpolation) on the steps that cover no output time.
    """
    if scratch_row is not None:
        return ys.at[jnp.where(write, i, scratch_row)].set(value())
    return lax.cond(write, lambda ys: lax.dynamic_update_index_in_dim(ys, value(), i, 0), lambda ys: ys, ys)


def _initial_state(t0, tnext, y0, f0, cstate, n_ts: int) -> _State:
    """The loop's first state: at ``t0`` with the first step to ``tnext``, nothing written (the
    output buffer, ``n_ts`` rows and the scratch row, all inf), no steps counted."""
    zero = jnp.asarray(0)
    dtype = jnp.result_type(y0)
    return _State(
        tprev=t0,
        tnext=tnext,
        y=y0,
        f0=f0,
        jump=jnp.asarray(False),
        cstate=_concrete_cstate(cstate),
        idx=zero,
        ys=jnp.full((n_ts + 1, *jnp.shape(y0)), jnp.inf, dtype=dtype),
        n_acc=zero,
        n_rej=zero,
        result=diffrax.RESULTS.successful,
    )


def _wrapped(term):
    try:
        from diffrax._term import WrapTerm
    except ImportError:  # pragma: no cover  (private diffrax name)
        return term
    return WrapTerm(term, jnp.asarray(1.0))


def _concrete_cstate(cstate):
    # PIDController's state has a Python bool (at_dtmin) when dtmin is None: keep it static-shaped
    # as an array so the loop carry has a fixed type.
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x), cstate)


__all__ = ["lean_solve"]
