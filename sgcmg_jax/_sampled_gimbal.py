"""The gimbal's speed loop as the paper's DSP runs it: sampled at 1 kHz, the phase held between samples.

``SpeedLoop`` (``_inputs``) is the continuous PI loop on the drive phase.  ``SampledSpeedLoop`` is
the same law in discrete time: at each sample t_k the controller reads the encoder angle theta_k,
forms its rate estimate omega_hat_k with a velocity estimator of ``_sampled`` (a backward difference
by default, what an encoder-fed DSP has), and computes

    e_k = r_k - omega_hat_k,   I_k = I_{k-1} + h e_k,   alpha_k = clip(alpha_in,k + kp e_k + ki I_k, -pi/2, pi/2)

(rectangle-rule integral, r the reference, alpha_in the logged phase offset); alpha_k is held over
[t_k, t_{k+1}).  ``simulate_sampled_speed_loop`` integrates the coupled model between the samples
with ``simulate_sampled`` (each interval one diffrax solve on the scaled state), so the rocking's
micro-vibrations keep the tolerance ``simulate`` holds them to.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._fields import f64, is_traced
from ._inputs import Inputs, Signal, check_inputs
from ._model import STATE_SCALE, SGCMGModel, make_args, vector_field
from ._params import SGCMGParams, check_params
from ._sampled import AbstractVelocityEstimator, BackwardDifference, simulate_sampled
from ._simulate import Trajectory, default_solver, frozen_rms_norm, initial_state


class SampledSpeedLoop(eqx.Module):
    """The PI gimbal-rate loop on the drive phase, sampled and held (the paper's DSP, Section V).

    reference_rad_s: the rate reference r(t) (rad/s), read at the samples.
    kp: proportional gain, rad/(rad/s); ki: integral gain, rad/(rad/s)/s (as ``SpeedLoop``'s).
    velocity: how the controller estimates the rate from the sampled encoder angle (an
        ``AbstractVelocityEstimator``; default ``BackwardDifference()``).

    Raises:
        ValueError: negative gains, or ``velocity`` not an ``AbstractVelocityEstimator``.
    """

    reference_rad_s: Signal
    kp: Float[Array, ""] = eqx.field(converter=f64)
    ki: Float[Array, ""] = eqx.field(converter=f64)
    velocity: AbstractVelocityEstimator = BackwardDifference()

    def __check_init__(self):
        if not isinstance(self.velocity, AbstractVelocityEstimator):
            raise ValueError(
                f"SampledSpeedLoop(velocity={self.velocity!r}): pass an AbstractVelocityEstimator, e.g. "
                "velocity_estimator('backward')"
            )
        for name in ("kp", "ki"):
            v = getattr(self, name)
            if not is_traced(v) and float(v) < 0:
                raise ValueError(
                    f"SampledSpeedLoop: {name} = {float(v)} must be >= 0 (the actuator's sign is built in)"
                )


def simulate_sampled_speed_loop(
    params: SGCMGParams,
    inputs: Inputs,
    loop: SampledSpeedLoop,
    ts: Float[ArrayLike, " n"],
    *,
    y0: Float[Array, " 9"] | None = None,
    model: SGCMGModel = SGCMGModel(),
    solver: diffrax.AbstractSolver | None = None,
    rtol: float = 1e-8,
    atol: float = 1e-8,
    max_steps: int = 4096,
    adjoint: diffrax.AbstractAdjoint | None = None,
) -> Trajectory:
    """The coupled model under the sampled speed loop, sampled at ``ts`` (the controller's period).

    Args:
        params: ``SGCMGParams`` (SI units).
        inputs: the drive (frequency, voltage, and the phase offset alpha_in the loop adds to) and
            the flywheel speed; ``inputs.speed_loop`` must be None (the loop is ``loop``).
        loop: the ``SampledSpeedLoop``.
        ts: the sample times (s), shape (n,), strictly increasing (1 ms apart for the paper's DSP).
        y0: the initial state (default at rest); the estimator starts as if the gimbal had turned at
            the initial rate before t_0.
        model: structural choices, as for ``simulate``.
        solver: the diffrax solver of each interval (default ``default_solver()``, Tsit5).
        rtol: each interval's relative tolerance, on the state scaled by ``STATE_SCALE``.
        atol: each interval's absolute tolerance on the scaled state.
        max_steps: the step budget of each interval.
        adjoint: the adjoint of each interval's solve (default reverse mode, checkpointed).

    Returns:
        ``Trajectory`` at ``ts``; its ``num_steps`` is 0 (the intervals' steps are not counted) and
        its ``result`` says whether every interval's solve succeeded (no exception: inspect
        ``traj.ok``).

    Raises:
        ValueError: ``inputs.speed_loop`` is set, or ``ts`` has fewer than 2 samples.
        ParameterError, InputError: as ``simulate``.
    """
    if inputs.speed_loop is not None:
        raise ValueError(
            "simulate_sampled_speed_loop: inputs.speed_loop is set; the sampled loop replaces it. "
            "Fix: build the inputs without speed_loop and pass the loop as SampledSpeedLoop"
        )
    check_params(params)
    check_inputs(inputs, params)
    ts = jnp.asarray(ts, jnp.float64)
    if ts.ndim != 1 or ts.shape[0] < 2:
        raise ValueError(f"ts: at least 2 sample times are needed, got shape {ts.shape}")
    y0 = initial_state() if y0 is None else jnp.asarray(y0, jnp.float64)
    scale = jnp.asarray(np.asarray(STATE_SCALE, np.float64))
    args = make_args(model, params, inputs)

    def field(t, z, a):
        base, alpha = a
        held = eqx.tree_at(lambda m: m.inputs.drive_phase_rad, base, Signal.constant(alpha))
        return vector_field(t, z * scale, held) / scale

    def controller(state, sample, z, h):
        est, integral = state
        r, alpha_in = sample
        y = z * scale
        w_hat, est = loop.velocity(est, y[4], y[5], h)
        e = r - w_hat
        integral = integral + h * e
        alpha = jnp.clip(alpha_in + loop.kp * e + loop.ki * integral, -jnp.pi / 2, jnp.pi / 2)
        return alpha, (est, integral)

    h0 = ts[1] - ts[0]
    state0 = (loop.velocity.init(y0[4], y0[5], h0), jnp.asarray(0.0))
    samples = (jax.vmap(loop.reference_rad_s)(ts), jax.vmap(inputs.drive_phase_rad)(ts))
    zs, _, ok = simulate_sampled(
        field,
        args,
        controller,
        state0,
        samples,
        ts,
        y0 / scale,
        solver=default_solver() if solver is None else solver,
        substeps=None,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        adjoint=adjoint,
        norm=frozen_rms_norm,
    )
    ys = zs * scale
    result = diffrax.RESULTS.where(ok, diffrax.RESULTS.successful, diffrax.RESULTS.max_steps_reached)
    zero = jnp.asarray(0)
    return Trajectory(
        ts=ts, ys=ys, result=result, num_steps=zero, num_rejected_steps=zero, finite=jnp.all(jnp.isfinite(ys))
    )


__all__ = ["SampledSpeedLoop", "simulate_sampled_speed_loop"]
