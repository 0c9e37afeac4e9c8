"""Random-start study: how often does the fit reach the global minimum from +-50 % starts?

    python benchmarks/random_starts.py [--n 50] [--duration 2.0] [--seed 0] [--max-iterations 60] [--devices 1]

The 3-log problem of the benchmark record (``tests/test_fit.py``'s scenarios: 4000 and 6000 rpm at
45 kHz, a drive reversal at 5000 rpm and 41 kHz; noise-free synthetic logs of ``--duration`` s;
sigma0, sigma1, F_S, F_C, omega_s free, the preload fixed at its true 6.0).  Start k draws every
free parameter as truth x U(0.5, 1.5) (seeded; F_C kept below F_S).  Noise-free logs have their
global minimum at the truth (cost 0), so a start "reaches the global minimum" when every fitted
value is within 1e-2 relative of the truth.  Failures are listed with their start factors, final
cost and worst parameter, so that what they have in common shows.

Resumable: the record ``benchmarks/results/random_starts.json`` (``random_starts_{D}s.json`` for
another ``--duration``) is rewritten atomically after every start and the starts already in it (for
the same settings) are skipped; a record of other settings is started afresh.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "tests")]

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
from _devices import cpu_devices_from_argv  # noqa: E402

cpu_devices_from_argv()  # before jax's first use

import numpy as np  # noqa: E402
import test_fit  # noqa: E402  (tests/: the fit tests' scenarios)
from _common import RESULTS, load, machine_info  # noqa: E402

import identification as idn  # noqa: E402
import sgcmg_jax as sj  # noqa: E402

FREE = ("sigma0", "sigma1", "F_S", "F_C", "omega_s")
OUT = RESULTS / "random_starts.json"


def starts(n: int, seed: int) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        f = {k: float(rng.uniform(0.5, 1.5)) for k in FREE}
        s = {k: test_fit.TRUTH[k] * f[k] for k in FREE}
        if s["F_C"] >= 0.95 * s["F_S"]:
            s["F_C"] = 0.6 * s["F_S"]
        out.append(s)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-iterations", type=int, default=60)
    ap.add_argument("--devices", type=int, default=1, help="CPU devices the logs are dealt over (default 1)")
    a = ap.parse_args()
    settings = dict(n=a.n, duration=a.duration, seed=a.seed, max_iterations=a.max_iterations)
    # one record per log duration, so that a study at other settings never overwrites another's
    out = OUT if a.duration == 2.0 else OUT.with_name(f"random_starts_{a.duration:g}s.json")
    doc = json.loads(out.read_text()) if out.exists() else {}
    if doc.get("settings") != settings:
        doc = dict(settings=settings, runs={})
    doc["machine"] = machine_info()
    base = sj.set_params(sj.paper_params(), {"preload": 6.0})
    with tempfile.TemporaryDirectory() as tmp:
        logs = test_fit._make_logs(pathlib.Path(tmp), a.duration)
        for k, s in enumerate(starts(a.n, a.seed)):
            if str(k) in doc["runs"]:
                continue
            t0, load0 = time.perf_counter(), load()
            res = idn.fit(
                logs,
                list(FREE),
                start=s,
                base=base,
                options=idn.FitOptions(max_iterations=a.max_iterations, progress=False),
            )
            rel = {
                n.split(".")[1]: float(v / test_fit.TRUTH[n.split(".")[1]] - 1) for n, v in zip(res.names, res.values)
            }
            worst = max(rel, key=lambda n: abs(rel[n]))
            doc["runs"][str(k)] = dict(
                start_factors={n: s[n] / test_fit.TRUTH[n] for n in FREE},
                cost=res.cost,
                iterations=res.iterations,
                converged=res.converged,
                relative_error=rel,
                worst_parameter=worst,
                worst_relative_error=abs(rel[worst]),
                global_minimum=abs(rel[worst]) < 1e-2,
                wall_s=time.perf_counter() - t0,
                load=[load0, load()],
            )
            runs = doc["runs"].values()
            doc["summary"] = dict(
                done=len(doc["runs"]),
                reached_global_minimum=sum(r["global_minimum"] for r in runs),
                fraction=sum(r["global_minimum"] for r in runs) / len(doc["runs"]),
                failures={i: r for i, r in doc["runs"].items() if not r["global_minimum"]},
            )
            RESULTS.mkdir(exist_ok=True)
            sj.atomic_write_text(out, json.dumps(doc, indent=2) + "\n")
            r = doc["runs"][str(k)]
            print(
                f"start {k}: cost {r['cost']:.3g}, {r['iterations']} it, worst {worst} {r['worst_relative_error']:.2e}, "
                f"{r['wall_s']:.0f} s; {doc['summary']['reached_global_minimum']}/{doc['summary']['done']} at the global minimum",
                flush=True,
            )


if __name__ == "__main__":
    main()
