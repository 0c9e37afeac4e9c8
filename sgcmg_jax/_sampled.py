"""Sampled-data control: a discrete controller, a zero-order hold and a continuous plant.

A digital controller (the EMPS bench's, the gimbal DSP's speed loop, both at 1 kHz) reads the plant
at the sample times t_k, computes a command from the sample and from what it kept of earlier
samples (a velocity estimate from past positions, a filter state), and holds that command constant
until the next sample.  The plant is continuous: over each interval [t_k, t_{k+1}] it is integrated
by a diffrax solver with the held input constant, so the result is exact to the solver's accuracy
whatever the controller does between samples.

The pieces are generic: ``AbstractVelocityEstimator`` (the velocity a controller computes from
sampled positions, one type per estimate, named in ``VELOCITY_ESTIMATORS``), ``SampledPDLoop``
(the EMPS cascade loop in discrete time, with an optional computation delay) and
``simulate_sampled`` (any plant field, any controller step, a ``lax.scan`` over the samples).
``sgcmg_jax.simulate_axis`` uses them when ``AxisInputs.loop`` is a ``SampledPDLoop``.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any, ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._fields import f64, is_traced


class AbstractVelocityEstimator(eqx.Module):
    """The velocity a sampled controller computes: one estimate per type.

    An estimator is called once per sample with the sampled position q_k (and the plant's true
    velocity v_k, which only ``SampledVelocity`` reads) and the sample period h; it keeps what it
    needs of earlier samples in its state, a PyTree carried from sample to sample.

    ``init(q0, v0, h)`` makes the state at the first sample as if the axis had moved at the
    constant speed v0 before it (past positions q0 - j v0 h), so that a record cut mid-motion
    starts without a spurious velocity step.  ``lag_samples`` is the estimate's delay at low
    frequency, in samples (its phase lag divided by the angular frequency, as omega -> 0).
    """

    name: ClassVar[str]
    lag_samples: ClassVar[float]

    @abc.abstractmethod
    def init(self, q0, v0, h) -> Any:
        """The state at the first sample (a PyTree of scalars)."""

    @abc.abstractmethod
    def __call__(self, state, q, v, h) -> tuple[Array, Any]:
        """(velocity estimate at this sample, the state for the next sample)."""


class SampledVelocity(AbstractVelocityEstimator):
    """The plant's true velocity, sampled: v_hat_k = v(t_k) (a tachometer; no lag)."""

    name: ClassVar[str] = "true"
    lag_samples: ClassVar[float] = 0.0

    def init(self, q0, v0, h):
        return ()

    def __call__(self, state, q, v, h):
        return v, state


class BackwardDifference(AbstractVelocityEstimator):
    """v_hat_k = (q_k - q_{k-1}) / h: the velocity of the last interval, half a sample old."""

    name: ClassVar[str] = "backward"
    lag_samples: ClassVar[float] = 0.5

    def init(self, q0, v0, h):
        return q0 - v0 * h

    def __call__(self, state, q, v, h):
        return (q - state) / h, q


class TwoSampleDifference(AbstractVelocityEstimator):
    """v_hat_k = (q_k - q_{k-2}) / (2 h): the central difference about t_{k-1}, one sample old.

    What the EMPS bench's controller computes: its logged command is explained by the loop law with
    this velocity to 0.0035 V rms, against 0.050 V with the backward difference
    (docs/real_data.md, "Where the 4.9 % in M comes from")."""

    name: ClassVar[str] = "central2"
    lag_samples: ClassVar[float] = 1.0

    def init(self, q0, v0, h):
        return (q0 - v0 * h, q0 - 2.0 * v0 * h)

    def __call__(self, state, q, v, h):
        q1, q2 = state
        return (q - q2) / (2.0 * h), (q, q1)


class FilteredDerivative(AbstractVelocityEstimator):
    """The backward difference through a first-order low-pass of cut-off ``cutoff_hz`` (Hz):

        v_hat_k = a v_hat_{k-1} + (1 - a) (q_k - q_{k-1}) / h,   a = exp(-2 pi f_c h)

    (the filter's step-invariant discretisation).  Its low-frequency lag is 1/2 + a / (1 - a)
    samples (the difference's half sample plus the filter's a / (1 - a)).

    Raises:
        ValueError: ``cutoff_hz`` is not a positive number.
    """

    name: ClassVar[str] = "filtered"
    lag_samples: ClassVar[float] = float("nan")  # depends on cutoff_hz and h: see the docstring
    cutoff_hz: Float[Array, ""] = eqx.field(converter=f64, default=100.0)

    def __check_init__(self):
        c = self.cutoff_hz
        if not is_traced(c) and not (np.isfinite(float(c)) and float(c) > 0):
            raise ValueError(
                f"FilteredDerivative(cutoff_hz={float(c)}): the cut-off must be a positive frequency in Hz"
            )

    def init(self, q0, v0, h):
        return (q0 - v0 * h, jnp.asarray(v0, jnp.float64))

    def __call__(self, state, q, v, h):
        q1, vf = state
        a = jnp.exp(-2.0 * jnp.pi * self.cutoff_hz * h)
        vf = a * vf + (1.0 - a) * (q - q1) / h
        return vf, (q, vf)


VELOCITY_ESTIMATORS: dict[str, type[AbstractVelocityEstimator]] = {
    c.name: c for c in (SampledVelocity, BackwardDifference, TwoSampleDifference, FilteredDerivative)
}
"""The velocity estimators by name (the CLI's ``--velocity``): true, backward, central2, filtered."""


def velocity_estimator(name: str, **options) -> AbstractVelocityEstimator:
    """The estimator registered as ``name`` in ``VELOCITY_ESTIMATORS``, built with ``options``
    (e.g. ``velocity_estimator("filtered", cutoff_hz=200.0)``).

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    if name not in VELOCITY_ESTIMATORS:
        raise ValueError(f"velocity estimator {name!r}: use one of {sorted(VELOCITY_ESTIMATORS)}")
    return VELOCITY_ESTIMATORS[name](**options)


def estimate_velocity(estimator: AbstractVelocityEstimator, q, h, v0=0.0) -> Array:
    """Run ``estimator`` over a sampled position record ``q`` (shape (n,), period ``h`` in s):
    the velocity the controller would have computed at each sample, shape (n,).  ``v0``: the speed
    before the first sample (``AbstractVelocityEstimator.init``).  The true velocity is not known
    here: ``SampledVelocity`` is refused."""
    if isinstance(estimator, SampledVelocity):
        raise ValueError("estimate_velocity: SampledVelocity reads the plant's true velocity, not positions")
    q = jnp.asarray(q, jnp.float64)
    h = jnp.asarray(h, jnp.float64)

    def body(state, qk):
        v, state = estimator(state, qk, jnp.nan, h)
        return state, v

    return jax.lax.scan(body, estimator.init(q[0], jnp.asarray(v0, jnp.float64), h), q)[1]


class SampledPDLoop(eqx.Module):
    """The EMPS cascade position/velocity loop as the bench runs it: sampled, held, delayed.

    At each sample t_k the controller reads q_k, forms its velocity estimate v_hat_k
    (``velocity``, an ``AbstractVelocityEstimator``), and computes

        u_k = kv (kp (r_k - q_k) - v_hat_k) + d_k,   F_k = gain * clip(u_k, -saturation, saturation)

    (r, d: the reference and exogenous command at t_k); the force applied over [t_k, t_{k+1}) is
    F_{k - delay_samples}, held constant (zero-order hold).  With ``delay_samples`` > 0 the
    controller's first command is taken as already applied before the record began.
    kp: position gain (1/s); kv: velocity gain (controller unit s/m | s/rad); gain: drive gain (N or
    N m per controller unit); saturation: command limit (controller unit).  The sample period is the
    spacing of the simulation's output times (``simulate_axis``'s ``ts``).

    Raises:
        ValueError: a negative ``delay_samples``, or ``velocity`` not an ``AbstractVelocityEstimator``.
    """

    kp: Float[Array, ""] = eqx.field(converter=f64)
    kv: Float[Array, ""] = eqx.field(converter=f64)
    gain: Float[Array, ""] = eqx.field(converter=f64)
    saturation: Float[Array, ""] = eqx.field(converter=f64, default=np.inf)
    velocity: AbstractVelocityEstimator = TwoSampleDifference()
    delay_samples: int = eqx.field(static=True, default=0)

    def __check_init__(self):
        if not isinstance(self.velocity, AbstractVelocityEstimator):
            raise ValueError(
                f"SampledPDLoop(velocity={self.velocity!r}): pass an AbstractVelocityEstimator, e.g. "
                "velocity_estimator('central2')"
            )
        if int(self.delay_samples) != self.delay_samples or self.delay_samples < 0:
            raise ValueError(f"SampledPDLoop(delay_samples={self.delay_samples}): a whole number of samples >= 0")

    def force(self, u):
        """F = gain * clip(u, -saturation, saturation)."""
        return self.gain * jnp.clip(u, -self.saturation, self.saturation)

    def init(self, q0, v0, h, r0, d0):
        """The controller state at the first sample: the estimator's state and the queue of the
        ``delay_samples`` forces computed but not yet applied (each the first sample's command)."""
        est = self.velocity.init(q0, v0, h)
        v_hat, _ = self.velocity(est, q0, v0, h)
        f0 = self.force(self.kv * (self.kp * (r0 - q0) - v_hat) + d0)
        return est, jnp.full((self.delay_samples,), f0)

    def __call__(self, state, sample, q, v, h):
        """One controller sample: (force applied until the next sample, the next state).
        ``sample`` = (r_k, d_k)."""
        est, queue = state
        r, d = sample
        v_hat, est = self.velocity(est, q, v, h)
        f = self.force(self.kv * (self.kp * (r - q) - v_hat) + d)
        if self.delay_samples == 0:
            return f, (est, queue)
        return queue[0], (est, jnp.concatenate([queue[1:], f[None]]))


def simulate_sampled(
    field: Callable,
    args,
    controller: Callable,
    state0,
    samples,
    ts: Float[Array, " n"],
    y0: Float[Array, " m"],
    *,
    solver: diffrax.AbstractSolver | None = None,
    substeps: int | None = 4,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_steps: int = 4096,
    adjoint: diffrax.AbstractAdjoint | None = None,
    norm: Callable | None = None,
):
    """A continuous plant under a sampled controller with zero-order hold, sampled at ``ts``.

    At each t_k: ``u_k, state = controller(state, sample_k, y(t_k), h_k)``; then the plant
    ``dy/dt = field(t, y, (args, u_k))`` is integrated over [t_k, t_{k+1}] with u_k held constant.
    A ``lax.scan`` over the samples; differentiable in forward and reverse mode.

    Args:
        field: the plant's vector field ``field(t, y, (args, u)) -> dy/dt``.
        args: the plant's arguments (a PyTree; parameters may be traced).
        controller: ``controller(state, sample, y, h) -> (u, state)``; u is a PyTree of arrays.
        state0: the controller's state at t_0 (a PyTree).
        samples: per-sample controller inputs, a PyTree of arrays with leading axis n (references).
        ts: the sample times (s), shape (n,), strictly increasing; h_k = t_{k+1} - t_k for the last
            interval and the previous one's at the last sample.
        y0: the plant state at t_0.
        solver: a diffrax solver (default Tsit5).
        substeps: a whole number of equal solver steps per interval (fixed step: fast, its error
            the solver's at h / substeps); None for an adaptive solve over each interval
            (``rtol``, ``atol``, ``max_steps`` per interval, ``adjoint``, ``norm``).

    Returns:
        (ys, us, ok): the plant states at ``ts``, shape (n, m); the input held from each t_k,
        leading axis n; whether every interval's solve succeeded and every state is finite.
    """
    solver = diffrax.Tsit5() if solver is None else solver
    ts = jnp.asarray(ts, jnp.float64)
    term = diffrax.ODETerm(field)
    hs = jnp.diff(ts)
    # the interval after each sample; past the last sample, one more of the last length (discarded)
    h_next = jnp.concatenate([hs, hs[-1:]])
    h_ctrl = jnp.concatenate([hs[:1], hs])  # the controller's period at each sample: the last one

    if substeps is not None:
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps={substeps}: a whole number of steps per interval >= 1 (or None: adaptive)")

        step_solver = solver
        if getattr(solver, "scan_kind", "lax") is None:
            # a Runge-Kutta solver's stages loop: diffrax's default (a checkpointed loop) has no
            # forward mode outside diffeqsolve, a plain while loop no reverse; "bounded" has both
            step_solver = eqx.tree_at(lambda s: s.scan_kind, solver, "bounded", is_leaf=lambda x: x is None)

        def advance_fixed(t0, h, y, a):
            dt = h / substeps
            st = step_solver.init(term, t0, t0 + dt, y, a)
            for j in range(substeps):  # unrolled: substeps is small and static
                tj = t0 + j * dt
                y, _, _, st, _ = step_solver.step(term, tj, tj + dt, y, a, st, made_jump=False)
            return y, jnp.asarray(True)

        advance = advance_fixed
    else:
        if norm is None:
            ctrl = diffrax.PIDController(rtol=rtol, atol=atol)
        else:
            ctrl = diffrax.PIDController(rtol=rtol, atol=atol, norm=norm)

        def advance_adaptive(t0, h, y, a):
            sol = diffrax.diffeqsolve(
                term,
                solver,
                t0=t0,
                t1=t0 + h,
                dt0=None,
                y0=y,
                args=a,
                saveat=diffrax.SaveAt(t1=True),
                stepsize_controller=ctrl,
                max_steps=max_steps,
                adjoint=diffrax.RecursiveCheckpointAdjoint() if adjoint is None else adjoint,
                throw=False,
            )
            return jax.tree_util.tree_map(lambda x: x[-1], sol.ys), sol.result == diffrax.RESULTS.successful

        advance = advance_adaptive

    def body(carry, xs):
        y, state, ok = carry
        t, h, hc, sample = xs
        u, state = controller(state, sample, y, hc)
        y1, ok1 = advance(t, h, y, (args, u))
        return (y1, state, ok & ok1), (y, u)

    (_, _, ok), (ys, us) = jax.lax.scan(body, (y0, state0, jnp.asarray(True)), (ts, h_next, h_ctrl, samples))
    return ys, us, ok & jnp.all(jnp.isfinite(ys))
