"""A profile interval against a tight profile of the same fit (the accuracy of the default settings).

    python benchmarks/profile_reference.py [--name omega_s] [--logs data/logs]

Fits the logs with the defaults (the main job's fit), then profiles ``--name`` twice from that fit:
with ``identification.profile``'s defaults (z_tol 0.03, lr_tol 0.01, 30 LM iterations per point)
and tightly (z_tol 0.003, lr_tol 1e-4, 200 iterations per point).  The tight interval is the
reference for the default's endpoints.  Writes ``benchmarks/results/profile_reference_NAME.json``
atomically and prints both intervals.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import _common as C  # noqa: E402

import identification as idn  # noqa: E402
from sgcmg_jax import atomic_write_text  # noqa: E402

TIGHT = dict(z_tol=0.003, lr_tol=1e-4, max_iterations_per_point=200)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--name", default="omega_s", help="the free parameter to profile (default omega_s)")
    ap.add_argument("--logs", default=str(C.REPO / "data" / "logs"))
    a = ap.parse_args(argv)
    logs = idn.load_logs(sorted(pathlib.Path(a.logs).glob("*.csv")))
    t0 = time.perf_counter()
    res = idn.fit(logs, options=idn.FitOptions(progress=False))
    out = dict(fit=dict(wall_s=time.perf_counter() - t0, iterations=res.iterations, cost=res.cost))
    i = res.names.index(res.rebuild_problem().model.resolve_name(a.name))
    out["estimate"], out["stderr"] = float(res.values[i]), float(res.stderr[i])
    for label, kw in (("default", {}), ("tight", TIGHT)):
        t0 = time.perf_counter()
        prof = idn.profile(res, a.name, **kw)[res.names[i]]
        out[label] = dict(
            settings=kw,
            interval=list(prof.interval),
            status=prof.status,
            points=prof.points,
            lm_iterations=prof.lm_iterations,
            wall_s=time.perf_counter() - t0,
        )
        print(f"{label}: {prof.interval} ({prof.points} points, {prof.lm_iterations} LM iterations)", flush=True)
    d, t = out["default"]["interval"], out["tight"]["interval"]
    out["default_minus_tight"] = [None if x is None or y is None else x - y for x, y in zip(d, t)]
    record = dict(
        machine=C.machine_info(), invocation="benchmarks/profile_reference.py " + " ".join(sys.argv[1:]), **out
    )
    path = C.RESULTS / f"profile_reference_{a.name}.json"
    atomic_write_text(path, json.dumps(record, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
