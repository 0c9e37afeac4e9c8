"""Forward sensitivities under the step-size controller's error control (``ErrorControlledForward``).

Differentiating through an adaptive solve (``diffrax.ForwardMode``) carries the tangents on the
primal's steps: the step sizes are chosen for the state alone, and a sensitivity that varies
faster than the state (or grows through a near-resonance) is integrated with no error control at
all.  At a loose tolerance its error is then unbounded (the measured column errors:
docs/performance.md, "Error-controlled forward sensitivities").

Here the state y and its sensitivities S = dy/dp (one column per tangent direction) are one
system, integrated together with one step size (CVODES's simultaneous corrector with ``errconS``;
SciML's DiffEqBase PR 529 for the same failure):

    y' = f(t, y, p),        s_j' = f_y(t, y, p) s_j + f_p(t, y, p) dp_j,     s_j(t0) = dy0_j,

and the local error test takes the largest of the RMS norms of the state's and of each column's
error estimate, so every column is held to the tolerance the state is (rtol on its own size, atol
on the scaled state, ``tolerance_scale``).  The columns need no further scaling when the tangent
directions are relative, as the fit's are (it differentiates in log-parameters: s_j = p_j dy/dp_j,
the parameter scaling of CVODES's ``pbar``).

How it plugs in: the solve is a ``custom_jvp`` function of the parameters, inputs and initial
state; its JVP rule integrates the joint system.  Under ``jax.jacfwd`` (a ``vmap`` of the JVP over
the tangent basis) a ``custom_vmap`` rule sees every direction at once and integrates one system
with all the columns (the vector field once per stage, its JVP batched over the columns), not one
solve per column.  Forward mode only: ``jax.grad`` through it fails (the JVP rule holds a
``while_loop``, which JAX cannot transpose).
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

__all__ = ["ErrorControlledForward"]


class ErrorControlledForward(diffrax.ForwardMode):
    """``simulate``'s ``adjoint`` for forward-mode sensitivities under error control.

    Pass ``adjoint=sj.ErrorControlledForward()`` and differentiate with ``jax.jvp`` or
    ``jax.jacfwd``: the tangents are integrated with the state as one system whose step sizes the
    tangents' error estimates limit too (module docstring of ``sgcmg_jax._sensitivity``).  The
    primal solve alone (no differentiation) is the plain ``diffeqsolve``.  The differentiated solve
    takes more steps than the primal (as many as its most demanding column needs) and each costs
    the vector field and its JVP per column.  Forward mode only; ``engine`` is ignored (diffrax's
    loop).
    """


def joint_norm(err) -> jax.Array:
    """The joint system's error norm: the largest of the RMS norm of the state's error and of each
    sensitivity column's (CVODES ``errconS``); gradient stopped, as ``frozen_rms_norm``.

    Args:
        err: ``(e_y, e_S)``, shapes (9,) and (B, 9), already divided by the tolerances.

    Returns:
        Scalar norm.
    """
    e_y, e_s = err
    rms_y = jnp.sqrt(jnp.mean(jnp.square(e_y)))
    rms_cols = jnp.sqrt(jnp.mean(jnp.square(e_s), axis=-1))
    return jax.lax.stop_gradient(jnp.maximum(rms_y, jnp.max(rms_cols, initial=0.0)))


def make_error_controlled_solve(field_of, controller, solver, max_steps, scale, dt0=None):
    """The solve ``(dyn, y0, ts, t0) -> (ys, stats)`` with error-controlled forward derivatives.

    Args:
        field_of: ``dyn -> (t, z) -> z'``: the scaled vector field (state divided by ``scale``) for
            the differentiable leaves ``dyn`` (parameters and inputs, ``eqx.partition``-ed).
        controller: ``(norm, jump_ts) -> step-size controller`` (the caller's PID settings, its norm
            replaced; ``jump_ts`` the inputs' jump times or None: an argument, never closed over,
            since it may be traced).
        solver: the diffrax solver.
        max_steps: the step budget.
        scale: the state scale (array (9,)): ``z = y / scale``.
        dt0: the first step (s), or None (diffrax's choice).

    Returns:
        A function of ``(dyn, y0, ts, t0, jump_ts)`` returning ``ys`` (n, 9, SI units) and ``stats`` (float
        (3,): diffrax's result code, accepted and rejected steps), differentiable in ``dyn`` and
        ``y0`` by ``jax.jvp``/``jax.jacfwd`` under error control.
    """

    def run(field, z0, norm, ts, t0, jumps):
        # the one diffeqsolve of both solves: the scaled state (or the state and its columns) on ts
        return diffrax.diffeqsolve(
            diffrax.ODETerm(field),
            solver,
            t0=t0,
            t1=ts[-1],
            dt0=dt0,
            y0=z0,
            saveat=diffrax.SaveAt(ts=ts),
            stepsize_controller=controller(norm, jumps),
            max_steps=max_steps,
            adjoint=diffrax.ForwardMode(),
            throw=False,
        )

    def solve_primal(dyn, y0, ts, t0, jumps):
        sol = run(lambda t, z, _: field_of(dyn)(t, z), y0 / scale, None, ts, t0, jumps)
        return jnp.asarray(sol.ys) * scale, _stats(sol)

    def solve_joint(dyn, y0, tdyn, ty0, ts, t0, jumps):
        # every leaf of tdyn and ty0 carries a leading axis of B tangent directions
        def aug(t, z, _):
            y, s = z

            def g(y_, d_):
                return field_of(d_)(t, y_)

            sdot = jax.vmap(lambda s_j, td_j: jax.jvp(g, (y, dyn), (s_j, td_j))[1])(s, tdyn)
            return g(y, dyn), sdot

        sol = run(aug, (y0 / scale, ty0 / scale), joint_norm, ts, t0, jumps)
        ys, ss = sol.ys  # pyright: ignore[reportGeneralTypeIssues]  (SaveAt(ts) always saves)
        # (n, B, 9) -> (B, n, 9), SI units
        return jnp.asarray(ys) * scale, _stats(sol), jnp.moveaxis(jnp.asarray(ss) * scale, 1, 0)

    @jax.custom_batching.custom_vmap
    def tangent_solve(dyn, y0, tdyn, ty0, ts, t0, jumps):
        ys, stats, ss = solve_joint(dyn, y0, jax.tree.map(lambda x: x[None], tdyn), ty0[None], ts, t0, jumps)
        return ys, stats, ss[0]

    @tangent_solve.def_vmap
    def _tangent_solve_batched(axis_size, in_batched, dyn, y0, tdyn, ty0, ts, t0, jumps):
        b_dyn, b_y0, b_tdyn, b_ty0, b_ts, b_t0, b_jumps = in_batched
        if any(jax.tree.leaves(b_dyn)) or b_y0 or b_ts or b_t0 or any(jax.tree.leaves(b_jumps)):
            # the primal itself is batched at this level (a vmap inside jacfwd): one joint solve per
            # lane, each with its own column.  The primal comes from the plain solve: under an outer
            # vmap over the tangents (jacfwd) it must not depend on them, and the joint solve's
            # steps do
            def lane(d, y, td, t, tt, t0_, j):
                ys, stats = solve_primal(d, y, tt, t0_, j)
                _, _, ss = solve_joint(d, y, jax.tree.map(lambda x: x[None], td), t[None], tt, t0_, j)
                return ys, stats, ss[0]

            axes = (b_dyn, b_y0, b_tdyn, b_ty0, b_ts, b_t0, b_jumps)
            in_axes = jax.tree.map(lambda b: 0 if b else None, axes)
            out = jax.vmap(lane, in_axes=in_axes)(dyn, y0, tdyn, ty0, ts, t0, jumps)
            return out, (True, True, True)
        tdyn = jax.tree.map(lambda x, b: x if b else jnp.broadcast_to(x, (axis_size, *x.shape)), tdyn, b_tdyn)
        ty0 = ty0 if b_ty0 else jnp.broadcast_to(ty0, (axis_size, *ty0.shape))
        ys, stats, ss = solve_joint(dyn, y0, tdyn, ty0, ts, t0, jumps)
        return (ys, stats, ss), (False, False, True)

    # one output array (the samples, then the statistics): a tuple of outputs came back with the
    # statistics mis-batched under jvp(vmap(...)) of the jitted solve
    def pack(ys, stats):
        return jnp.concatenate([jnp.ravel(ys), stats])

    @eqx.filter_custom_jvp
    def packed(dyn, y0, ts, t0, jumps):
        return pack(*solve_primal(dyn, y0, ts, t0, jumps))

    def solve(dyn, y0, ts, t0, jumps):
        out = packed(dyn, y0, ts, t0, jumps)
        n = ts.shape[0] * y0.shape[0]
        return jnp.reshape(out[:n], (ts.shape[0], y0.shape[0])), out[n:]

    @packed.def_jvp
    def _solve_jvp(primals, tangents):
        dyn, y0, ts, t0, jumps = primals
        tdyn, ty0, _, _, _ = tangents
        # symbolic zeros (None) become zeros: the rule's function takes arrays only
        tdyn = jax.tree.map(
            lambda t, x: None if x is None else (jnp.zeros_like(x) if t is None else t),
            tdyn,
            dyn,
            is_leaf=lambda t: t is None,
        )
        ty0 = jnp.zeros_like(y0) if ty0 is None else ty0
        ys, stats, ys_dot = tangent_solve(dyn, y0, tdyn, ty0, ts, t0, jumps)
        return pack(ys, stats), pack(ys_dot, jnp.zeros_like(stats))

    return solve


def _stats(sol) -> jax.Array:
    return jnp.stack(
        [
            jnp.asarray(sol.result._value, jnp.float64),
            jnp.asarray(sol.stats["num_accepted_steps"], jnp.float64),
            jnp.asarray(sol.stats["num_rejected_steps"], jnp.float64),
        ]
    )


def result_of(code) -> diffrax.RESULTS:
    """diffrax's result item from the float code of ``_stats``."""
    return eqx.tree_at(lambda r: r._value, diffrax.RESULTS.successful, jnp.asarray(code).astype(jnp.int32))
