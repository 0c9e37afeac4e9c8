"""Input signals of a simulation: flywheel speed and the USM drive (frequency, voltage, phase).

Each input is a ``Signal``: a constant, a logged time series (linear interpolation), a piecewise
constant sequence of steps (zero-order hold, for the DSP's speed steps and reversals) or a sequence
of smooth steps (tanh transitions of a stated width, so that a design can differentiate with
respect to the step times).  Signals are PyTrees of arrays, so they can be batched with ``vmap`` and
differentiated; only the interpolation kind and a smooth step's width are static.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ._fields import f64, is_concrete
from ._params import ParameterError, SGCMGParams

Interpolation = Literal["linear", "hold", "smooth"]

PAD_SPACING_S = 1e9
"""Spacing (s) of the knots :meth:`Signal.padded` appends after a signal's last: beyond the end of any
solve (about 32 years), so that they change neither the signal's values nor a solve's steps."""


class InputError(ValueError):
    """An input series is malformed or physically implausible; the message says how to fix it."""


class Signal(eqx.Module):
    """A scalar function of time given by samples.

    ``interpolation="linear"``: piecewise linear between samples (a logged series).
    ``interpolation="hold"``: value ``values[i]`` on ``[ts[i], ts[i+1])`` (steps).
    ``interpolation="smooth"``: smooth steps of time constant ``width`` (``Signal.smooth_steps``).
    Outside ``[ts[0], ts[-1]]`` the end values are held.  One sample is a constant.
    """

    ts: Float[Array, " n"]
    values: Float[Array, " n"]
    interpolation: Interpolation = eqx.field(static=True, default="linear")
    width: float | None = eqx.field(static=True, default=None)

    @classmethod
    def constant(cls, value) -> Signal:
        return cls(jnp.zeros(1), jnp.reshape(jnp.asarray(value, jnp.float64), (1,)), "hold")

    @classmethod
    def linear(cls, ts, values) -> Signal:
        return cls(jnp.asarray(ts, jnp.float64), jnp.asarray(values, jnp.float64), "linear")

    @classmethod
    def steps(cls, ts, values) -> Signal:
        """``values[i]`` from ``ts[i]`` on (``ts[0]`` is where the first value starts)."""
        return cls(jnp.asarray(ts, jnp.float64), jnp.asarray(values, jnp.float64), "hold")

    @classmethod
    def smooth_steps(cls, ts, values, width: float) -> Signal:
        """Steps from ``values[i - 1]`` to ``values[i]`` centred on ``ts[i]``, each a tanh of time
        constant ``width`` (s):

            s(t) = values[0] + sum_{i >= 1} (values[i] - values[i-1]) (1 + tanh((t - ts[i]) / width)) / 2.

        A transition goes from 10 % to 90 % of its step in 2 atanh(0.8) width = 2.197 width; at
        ``ts[i] +- 8 width`` it is within 1.2e-7 of its step.  ``ts[0]`` only marks where the first
        value starts.  Unlike ``steps`` the signal is smooth in t and in the step times ``ts``, so
        a simulation can be differentiated with respect to them (experiment design); the solver has
        no jump to stop at and resolves each transition with its own step-size control.

        Args:
            ts: the step times (s), strictly increasing, shape (n,).
            values: the level after each step, shape (n,).
            width: the transitions' time constant (s), > 0 (static: one compiled program per width).

        Raises:
            ValueError: a width that is not a positive finite number.
        """
        w = float(width)
        if not (math.isfinite(w) and w > 0):
            raise ValueError(f"Signal.smooth_steps: width {width!r} s must be a positive number of seconds")
        return cls(jnp.asarray(ts, jnp.float64), jnp.asarray(values, jnp.float64), "smooth", w)

    def __call__(self, t) -> Float[Array, ""]:
        if self.ts.shape[-1] == 1:
            return self.values[..., 0]
        if self.interpolation == "linear":
            return jnp.interp(t, self.ts, self.values)
        if self.interpolation == "smooth":
            jumps = jnp.diff(self.values, axis=-1)
            rise = 0.5 * (1.0 + jnp.tanh((t - self.ts[..., 1:]) / self.width))
            return self.values[..., 0] + jnp.sum(jumps * rise, axis=-1)
        i = jnp.clip(jnp.searchsorted(self.ts, t, side="right") - 1, 0, self.ts.shape[-1] - 1)
        return self.values[i]

    def padded(self, n: int) -> Signal:
        """The same function of time on ``n`` knots, so that signals of different lengths stack.

        The last value is repeated at knots ``PAD_SPACING_S`` apart after the last one: the values at
        every time up to then are unchanged (bit for bit), the knots stay strictly increasing, and
        the added jump times lie beyond any solve's end.

        Raises:
            ValueError: ``n`` is smaller than the signal's knot count.
        """
        k = self.ts.shape[-1]
        if n < k:
            raise ValueError(f"Signal.padded({n}): the signal already has {k} knots; pad to n >= {k}")
        if n == k:
            return self
        extra = self.ts[..., -1:] + PAD_SPACING_S * jnp.arange(1, n - k + 1, dtype=self.ts.dtype)
        last = jnp.broadcast_to(self.values[..., -1:], extra.shape)
        return Signal(
            jnp.concatenate([self.ts, extra], axis=-1),
            jnp.concatenate([self.values, last], axis=-1),
            self.interpolation,
            self.width,
        )

    @property
    def jump_times(self):
        """Times where the signal is discontinuous (the step solver must stop there)."""
        if self.interpolation == "hold" and self.ts.shape[-1] > 1:
            return self.ts[1:]
        return None


class SpeedLoop(eqx.Module):
    """PI gimbal-rate loop acting on the USM drive, as the paper's DSP does (Section V).

    ``actuator="phase"``: alpha = clip(alpha_in + kp e + ki int(e), -pi/2, pi/2), e = r - omega.
    ``actuator="frequency"``: f = max(f_in - (kp e + ki int(e)), f_n (1 + 2 zeta)); lowering the
    frequency towards the stator resonance speeds the motor up (Eq. 29 above resonance).
    Gains: kp in rad/(rad/s) (phase) or Hz/(rad/s) (frequency); ki per second more.
    """

    reference_rad_s: Signal
    kp: Float[Array, ""] = eqx.field(converter=f64)
    ki: Float[Array, ""] = eqx.field(converter=f64)
    actuator: Literal["phase", "frequency"] = eqx.field(static=True, default="phase")


class Inputs(eqx.Module):
    """Everything that drives one experiment besides the parameters.

    flywheel_speed_rpm: Omega in rpm (the BLDC loop holds it; a log can carry it as a series).
    drive_frequency_Hz, drive_voltage_V, drive_phase_rad: f, V0 and alpha of Eq. 29 (Table 2:
    45 kHz, 400 V peak to peak, pi/2).  ``speed_loop``: optional PI loop (see ``SpeedLoop``).
    """

    flywheel_speed_rpm: Signal
    drive_frequency_Hz: Signal
    drive_voltage_V: Signal
    drive_phase_rad: Signal
    speed_loop: SpeedLoop | None = None

    @classmethod
    def constant(
        cls,
        flywheel_speed_rpm: float = 4500.0,
        drive_frequency_Hz: float = 45e3,
        drive_voltage_V: float = 400.0,
        drive_phase_rad: float = math.pi / 2,
        speed_loop: SpeedLoop | None = None,
    ) -> Inputs:
        """Constant inputs; the defaults are the paper's Table 2 at 4500 rpm (Section IV)."""
        return cls(
            Signal.constant(flywheel_speed_rpm),
            Signal.constant(drive_frequency_Hz),
            Signal.constant(drive_voltage_V),
            Signal.constant(drive_phase_rad),
            speed_loop,
        )

    def spin_rate(self, t) -> Float[Array, ""]:
        """Flywheel spin Omega in rad/s."""
        return self.flywheel_speed_rpm(t) * (2 * jnp.pi / 60.0)

    def signals(self) -> dict[str, Signal]:
        out = {
            "flywheel_speed_rpm": self.flywheel_speed_rpm,
            "drive_frequency_Hz": self.drive_frequency_Hz,
            "drive_voltage_V": self.drive_voltage_V,
            "drive_phase_rad": self.drive_phase_rad,
        }
        if self.speed_loop is not None:
            out["speed_loop.reference_rad_s"] = self.speed_loop.reference_rad_s
        return out

    def jump_times(self):
        jumps = [s.jump_times for s in self.signals().values() if s.jump_times is not None]
        if not jumps:
            return None
        return jnp.sort(jnp.concatenate(jumps))


def stackable_inputs(inputs: Sequence[PyTree]) -> list[PyTree]:
    """The same inputs with every ``Signal`` padded (:meth:`Signal.padded`) to the largest knot count
    at its place among the inputs of the same structure, so that they stack into one batch.

    Experiments that differ only in how many steps a drive signal has (a constant drive, one
    reversal, one voltage step) then share one program under ``jax.vmap`` or ``lax.map``, instead of
    one program per knot count.  Each input stays the same function of time.  Inputs of different
    structure (a speed loop present or not, other interpolation kinds) are left in their own
    families.  Any PyTree whose leaves include ``Signal`` nodes is accepted (the gimbal's
    ``Inputs``, the axis model's inputs).
    """

    def is_signal(x) -> bool:
        return isinstance(x, Signal)

    flat = [jax.tree_util.tree_flatten(x, is_leaf=is_signal) for x in inputs]
    longest: dict[tuple, int] = {}
    for leaves, tdef in flat:
        for j, leaf in enumerate(leaves):
            if is_signal(leaf):
                key = (tdef, j)
                longest[key] = max(longest.get(key, 0), leaf.ts.shape[-1])
    out = []
    for leaves, tdef in flat:
        new = [leaf.padded(longest[(tdef, j)]) if is_signal(leaf) else leaf for j, leaf in enumerate(leaves)]
        out.append(jax.tree_util.tree_unflatten(tdef, new))
    return out


def check_inputs(inputs: Inputs, params: SGCMGParams | None = None) -> Inputs:
    """Raise ``InputError`` for a malformed or implausible input series; return ``inputs``.

    Checks: times strictly increasing and finite, values finite, flywheel speed in 0..30000 rpm,
    voltage >= 0, phase within [-pi, pi] (degrees given as radians are caught), drive frequency
    in Hz (not kHz) and, with ``params``, not inside the stator resonance band
    |f/f_n - 1| <= zeta where Eq. 29 is singular in all but damping.  Skipped for traced values.

    Args:
        inputs: ``Inputs``.
        params: ``SGCMGParams`` for the resonance-band check; default none.

    Returns:
        ``inputs``, unchanged.

    Raises:
        InputError: the first implausible input, named, with the fix.
    """
    leaves = jax.tree_util.tree_leaves(inputs)
    if not is_concrete(leaves):
        return inputs
    for name, s in inputs.signals().items():
        ts, vs = np.asarray(s.ts), np.asarray(s.values)
        if ts.ndim != 1 or vs.shape != ts.shape:
            raise InputError(f"input {name}: ts and values must be 1-D of equal length, got {ts.shape} and {vs.shape}")
        if not np.all(np.isfinite(ts)):
            raise InputError(f"input {name}: time stamps contain NaN/inf. Fix: remove or repair those samples.")
        if ts.size > 1 and not np.all(np.diff(ts) > 0):
            i = int(np.argmax(~(np.diff(ts) > 0))) + 1
            kind = "duplicate" if ts[i] == ts[i - 1] else "decreasing"
            raise InputError(
                f"input {name}: time stamps must be strictly increasing; sample {i} ({ts[i]!r} s) is {kind}. "
                "Fix: sort the series and drop duplicate stamps."
            )
        if not np.all(np.isfinite(vs)):
            i = int(np.argmax(~np.isfinite(vs)))
            raise InputError(f"input {name}: value {i} is {vs[i]!r}. Fix: interpolate or drop that sample.")
    rpm = np.asarray(inputs.flywheel_speed_rpm.values)
    if np.any(rpm < 0) or np.any(rpm > 30000):
        raise InputError(
            f"input flywheel_speed_rpm: values {rpm.min():.6g}..{rpm.max():.6g} outside 0..30000 rpm. "
            "Fix: give the speed in rpm (rad/s * 60/(2 pi)), as a magnitude."
        )
    volts = np.asarray(inputs.drive_voltage_V.values)
    if np.any(volts < 0):
        raise InputError(
            "input drive_voltage_V: negative voltage. Fix: give the amplitude (>= 0); reverse with the phase."
        )
    phase = np.asarray(inputs.drive_phase_rad.values)
    if np.any(np.abs(phase) > np.pi + 1e-9):
        raise InputError(
            f"input drive_phase_rad: |alpha| up to {np.abs(phase).max():.6g} > pi. Fix: is it in degrees? "
            "Convert with alpha_rad = alpha_deg * pi/180."
        )
    freq = np.asarray(inputs.drive_frequency_Hz.values)
    if np.any(freq < 1000):
        raise InputError(
            f"input drive_frequency_Hz: {freq.min():.6g} Hz is far below an ultrasonic drive. Fix: is it in kHz? "
            "Multiply by 1000."
        )
    if params is not None and is_concrete(params):
        fn, zeta = float(params.usm.f_n), float(params.usm.zeta)
        near = np.abs(freq / fn - 1.0) <= zeta
        if np.any(near):
            raise InputError(
                f"input drive_frequency_Hz: {freq[near][0]:.6g} Hz lies within the stator resonance band "
                f"f_n (1 +- zeta) = {fn:.6g} Hz (1 +- {zeta:g}), where the Eq. 29 speed model breaks down. "
                "Fix: drive above resonance (the paper uses 45 kHz for f_n = 40 kHz)."
            )
    loop = inputs.speed_loop
    if loop is not None and (float(loop.kp) < 0 or float(loop.ki) < 0):
        raise InputError("speed_loop: kp and ki must be >= 0 (the sign of the actuator is built in).")
    return inputs


__all__ = ["Signal", "SpeedLoop", "Inputs", "InputError", "check_inputs", "stackable_inputs", "ParameterError"]
