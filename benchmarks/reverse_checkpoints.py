"""Reverse-mode cost against the checkpoint count: three 2 s logs, jax.grad of the summed squared angle.

    python benchmarks/reverse_checkpoints.py 16384 65536

Prints the steps per log, the jitted forward time and, per checkpoint count, the gradient time and its
ratio to the forward (mean of 3 calls after the first).
"""

from __future__ import annotations

import math
import sys
import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import sgcmg_jax as sj

P = sj.paper_params()
TS = np.linspace(0.0, 2.0, 2001)
INPUTS = [sj.Inputs.constant(rpm, drive_phase_rad=math.pi / 2) for rpm in (4000.0, 5000.0, 6000.0)]
Y0S = [sj.steady_initial_state(P, i) for i in INPUTS]


def loss(p, adjoint):
    total = 0.0
    for inputs, y0 in zip(INPUTS, Y0S):
        tr = sj.simulate(p, inputs, TS, y0=y0, adjoint=adjoint, throw=False)
        total = total + jnp.sum(tr.theta**2)
    return total


def timed(f, x, repeats: int = 3) -> tuple[float, float]:
    """(first call, mean of ``repeats`` later calls), s."""
    t = time.perf_counter()
    jax.block_until_ready(f(x))
    first = time.perf_counter() - t
    t = time.perf_counter()
    for _ in range(repeats):
        jax.block_until_ready(f(x))
    return first, (time.perf_counter() - t) / repeats


def main(counts: list[int]) -> None:
    print("steps per log", int(sj.simulate(P, INPUTS[0], TS, y0=Y0S[0]).num_steps))
    dyn, static = eqx.partition(P, eqx.is_inexact_array)
    adjoint = diffrax.RecursiveCheckpointAdjoint(checkpoints=counts[0])
    _, fwd = timed(jax.jit(lambda d: loss(eqx.combine(d, static), adjoint)), dyn)
    print(f"forward {fwd * 1e3:.1f} ms")
    for n in counts:
        adj = diffrax.RecursiveCheckpointAdjoint(checkpoints=n)
        first, run = timed(jax.jit(jax.grad(lambda d, adj=adj: loss(eqx.combine(d, static), adj))), dyn)
        print(f"checkpoints {n}: grad {run * 1e3:.1f} ms = {run / fwd:.2f}x forward (first call {first:.1f} s)")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [16384, 65536])
