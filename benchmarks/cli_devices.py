"""``sgcmg sweep`` on one CPU device vs one per core (the CLI's default, ``sgcmg_cli/_devices.py``).

    python benchmarks/cli_devices.py [--rounds 2] [--sizes 64x0.2,256x0.5]

Each size (points x simulated seconds, flywheel speeds 1000..6000 rpm, steady start, chunks of
64) runs as ``python -m sgcmg_cli.main sweep ...`` in a fresh process, three ways: one device
(``SGCMG_DEVICES=1``: JAX's default), the default (one device per core, sharded), and the default
devices with ``--no-shard`` (does having extra devices cost an unsharded run anything?).  The
ways alternate within each round (the machine is shared: interleaving keeps drifting load out of
the ratios); the record keeps every run: process wall and CPU seconds (user + sys of the child),
the sweep's own time as the CLI prints it (compile included, imports not), devices, and the
1-minute load average before and after.  The persistent compilation cache is off
(``SGCMG_NO_CACHE=1``), so every run compiles.

Writes ``benchmarks/results/cli_devices.json`` atomically after every run; a killed run resumes
from there (runs already recorded for this commit are kept).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
OUT = HERE / "results" / "cli_devices.json"
WAYS = {
    "one_device": ({"SGCMG_DEVICES": "1"}, []),
    "default": ({}, []),
    "default_devices_no_shard": ({}, ["--no-shard"]),
}


def _commit() -> str:
    return subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()


def _write(record: dict) -> None:
    from sgcmg_jax import atomic_write_json  # lazy: the parent process needs jax for nothing else

    atomic_write_json(OUT, record)


def _run(n: int, duration: float, way: str) -> dict:
    extra_env, extra_args = WAYS[way]
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES", "SGCMG_DEVICES")}
    env.update(SGCMG_NO_CACHE="1", JAX_PLATFORMS="cpu", **extra_env)
    with tempfile.TemporaryDirectory() as tmp:
        args = [sys.executable, "-m", "sgcmg_cli.main", "sweep", "--rpm-min", "1000", "--rpm-max", "6000"]
        args += ["--n", str(n), "--duration", str(duration), "--t-stable", str(duration / 2), "--no-progress"]
        args += ["--out", os.path.join(tmp, "s.csv"), *extra_args]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        load0, t0 = os.getloadavg()[0], time.perf_counter()
        proc = subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=3600)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{way}: sgcmg sweep failed:\n{proc.stderr[-3000:]}")
    m = re.search(r"simulated (\d+) points in ([0-9.]+) s .*; (\d+) devices?\)", proc.stdout)
    if m is None:
        raise RuntimeError(f"{way}: unexpected output:\n{proc.stdout}")
    return dict(
        way=way,
        points=n,
        duration_s=duration,
        devices=int(m.group(3)),
        process_wall_s=round(wall, 3),
        process_cpu_s=round(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, 3),
        sweep_s=float(m.group(2)),
        nice=os.nice(0),  # this script's niceness, inherited by the sweep (a shared machine)
        load_before=round(load0, 2),
        load_after=round(os.getloadavg()[0], 2),
        stdout=proc.stdout.strip().splitlines()[-2],
    )


def summary(runs: list[dict]) -> dict:
    out: dict = {}
    for r in runs:
        key = f"{r['points']}x{r['duration_s']:g}s"
        out.setdefault(key, {}).setdefault(r["way"], []).append(r)
    table = {}
    for key, ways in out.items():
        row = {}
        for way, rs in ways.items():
            row[way] = dict(
                devices=rs[0]["devices"],
                median_process_wall_s=statistics.median(r["process_wall_s"] for r in rs),
                median_sweep_s=statistics.median(r["sweep_s"] for r in rs),
                median_process_cpu_s=statistics.median(r["process_cpu_s"] for r in rs),
                n=len(rs),
            )
        if "one_device" in row and "default" in row:
            row["speedup_process_wall"] = round(
                row["one_device"]["median_process_wall_s"] / row["default"]["median_process_wall_s"], 3
            )
            row["speedup_sweep"] = round(row["one_device"]["median_sweep_s"] / row["default"]["median_sweep_s"], 3)
        table[key] = row
    return table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--sizes", default="64x0.2,256x0.5", help="POINTSxSECONDS,...")
    a = ap.parse_args()
    sizes = [(int(s.split("x")[0]), float(s.split("x")[1])) for s in a.sizes.split(",")]
    commit = _commit()
    record = {"runs": []}
    if OUT.exists():
        old = json.loads(OUT.read_text(encoding="utf-8"))
        if old.get("git_commit") == commit:
            record = old
    record.update(
        git_commit=commit,
        cores=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        python=sys.version.split()[0],
    )
    done = {(r["points"], r["duration_s"], r["way"], r["round"]) for r in record["runs"]}
    for n, duration in sizes:
        for rnd in range(a.rounds):
            for way in WAYS:
                if (n, duration, way, rnd) in done:
                    continue
                r = _run(n, duration, way)
                r["round"] = rnd
                r["date_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
                record["runs"].append(r)
                record["summary"] = summary(record["runs"])
                _write(record)
                print(json.dumps(r), flush=True)
    print(json.dumps(record["summary"], indent=2))


if __name__ == "__main__":
    main()
