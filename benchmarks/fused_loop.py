"""The fused CPU loop against XLA's default loop runtime, side by side in one run (issue 28.1).

    python benchmarks/fused_loop.py [--repeats 5]

The rows of issue 28's table, each in this process (the package's runtime: every solver loop one
kernel, ``sgcmg_jax/_runtime.py``) and in a child process with ``SGCMG_FUSED_LOOP=0`` (XLA's
default: each kernel of the loop body dispatched on every iteration):

- ``forward_1s``: ``sj.simulate`` of the coupled model, 1 s at 4500 rpm from rest, 1 kHz outputs
  (attempted steps = accepted + rejected; per step = best wall / attempted steps);
- ``forward_0.5s``: the same over 0.5 s;
- ``jacfwd``: ``jax.jacfwd`` of the 0.5 s gimbal angle over the six fitted parameters (sigma0,
  sigma1, F_S, F_C, omega_s, preload), ``diffrax.ForwardMode``;
- ``field``: the vector field alone, 100 000 x 6 evaluations in a ``lax.fori_loop`` (per
  evaluation: ``ns_per_evaluation``), the physics without the solver; ``field_traced`` the same
  with every parameter an argument (as ``sj.simulate`` and the fits take them);
- ``grad``: ``jax.grad`` of a trajectory loss (sum of squares of the 0.5 s angle) over the same
  six, the default adjoint.

Each is one ``jax.jit`` of a function of the six parameters (the other parameters and the inputs
closed over: XLA folds them in as constants, so the absolute times are lower than those of
``sj.simulate`` called with every parameter traced; the two runtimes compare like with like).
Each is compiled first (the compile time is recorded: what the fused loop costs), then run
``--repeats`` times (best and median).  Writes ``benchmarks/results/fused_loop.json`` atomically and
prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

import sgcmg_jax as sj  # noqa: E402

FIELD_ITERATIONS = 100_000
NAMES = ("friction.sigma0", "friction.sigma1", "friction.F_S", "friction.F_C", "friction.omega_s", "bearing.preload")


def _rows(repeats: int) -> dict:
    import diffrax
    import jax
    import jax.numpy as jnp

    base = sj.paper_params()
    inputs = sj.Inputs.constant(4500.0)
    x0 = jnp.array([float(sj.params_to_dict(base)[n]) for n in NAMES])

    def with_x(x):
        return sj.set_params(base, dict(zip(NAMES, x)))

    def angle(x, ts, adjoint=None):
        kw = {} if adjoint is None else dict(adjoint=adjoint)
        return sj.simulate(with_x(x), inputs, ts, **kw).ys[:, 0]

    ts1, ts05 = jnp.linspace(0.0, 1.0, 1001), jnp.linspace(0.0, 0.5, 501)
    y_field = sj.steady_initial_state(base, inputs, gimbal_rate=0.1)

    from _common import field_evaluations

    def field_of(params):
        return field_evaluations(sj.make_args(sj.SGCMGModel(), params, inputs), y_field, FIELD_ITERATIONS)

    field = jax.jit(lambda x: field_of(with_x(x)))
    field_traced = jax.jit(field_of)

    solve = jax.jit(lambda x, ts: sj.simulate(with_x(x), inputs, ts))
    cases = {
        "field": (lambda: field(x0), False),
        "field_traced": (lambda: field_traced(base), False),
        "forward_1s": (lambda: solve(x0, ts1), True),
        "forward_0.5s": (lambda: solve(x0, ts05), True),
        "jacfwd": (jax.jit(lambda: jax.jacfwd(lambda x: angle(x, ts05, diffrax.ForwardMode()))(x0)), False),
        "grad": (jax.jit(lambda: jax.grad(lambda x: jnp.sum(angle(x, ts05) ** 2))(x0)), False),
    }
    out = {}
    for name, (fn, is_solve) in cases.items():
        t0 = time.perf_counter()
        r = jax.block_until_ready(fn())
        first = time.perf_counter() - t0
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = jax.block_until_ready(fn())
            walls.append(time.perf_counter() - t0)
        row = dict(first_call_s=first, best_s=min(walls), median_s=float(np.median(walls)))
        if is_solve:
            steps = int(r.num_steps) + int(r.num_rejected_steps)
            row.update(attempted_steps=steps, us_per_step=1e6 * min(walls) / steps, end_angle=float(r.ys[-1, 0]))
        else:
            row.update(result=[float(v) for v in np.ravel(r)[:6]])
        if name.startswith("field"):
            row.update(ns_per_evaluation=1e9 * min(walls) / (6 * FIELD_ITERATIONS))
        out[name] = row
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        doc = dict(runtime=sj.runtime_settings().fused_loop, package=sj.__file__, rows=_rows(a.repeats))
        print(json.dumps(doc))
        return
    from _common import machine_info

    fused = dict(runtime=sj.runtime_settings().fused_loop, rows=_rows(a.repeats))
    env = {**os.environ, "SGCMG_FUSED_LOOP": "0"}
    child = subprocess.run(
        [sys.executable, __file__, "--child", "--repeats", str(a.repeats)],
        env=env, capture_output=True, text=True, check=True,
    )  # fmt: skip
    default = json.loads(child.stdout.strip().splitlines()[-1])
    assert fused["runtime"] and not default["runtime"], (fused["runtime"], default["runtime"])
    table = []
    print(f"{'case':<14}{'default':>24}{'fused':>24}{'speed-up':>10}{'compile d/f (s)':>18}")
    for name in fused["rows"]:
        d, f = default["rows"][name], fused["rows"][name]
        per = lambda r: f"{1e3 * r['best_s']:.1f} ms" + (f" {r['us_per_step']:.2f} us/st" if "us_per_step" in r else "")
        print(f"{name:<14}{per(d):>24}{per(f):>24}{d['best_s'] / f['best_s']:>9.2f}x"
              f"{d['first_call_s']:>9.1f}/{f['first_call_s']:.1f}")  # fmt: skip
        table.append(dict(case=name, speedup=d["best_s"] / f["best_s"]))
    doc = dict(
        command="python benchmarks/fused_loop.py " + " ".join(sys.argv[1:]),
        machine=machine_info(),
        load_average=os.getloadavg(),
        repeats=a.repeats,
        default=default,
        fused=fused,
        speedups=table,
    )
    path = HERE / "results" / "fused_loop.json"
    sj.atomic_write_text(path, json.dumps(doc, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
