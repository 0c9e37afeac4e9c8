"""Where the main job's time goes: tracing, lowering and XLA compile per program and per phase
(issue 28.4).

    python benchmarks/compile_breakdown.py [--no-profile] [--warm]

Runs the README's main job, ``sgcmg fit data/logs --no-plots``, in a child process with
``JAX_LOG_COMPILES=1`` and the persistent cache off (as on a fresh clone; ``--warm``: a second run
against the cache the first one filled, as a user's second fit).  Every line the child writes is
read as it comes and stamped, so that each compile is charged to the phase it happened in:

- ``fit``: from the start to the first profile (the fit, its error bars and its report);
- ``profile NAME``: each profile of a flagged parameter (``profiling the flagged ...``);
- ``after``: what follows the last profile (the table and fit.json written).

From jax's own log lines (``Finished tracing ... for jit``, ``Finished jaxpr to MLIR module
conversion``, ``Finished XLA compilation``; a persistent-cache load is counted by the last too):
the number of programs, their seconds, and the largest programs by name.  Writes
``benchmarks/results/compile_breakdown[_no_profile][_warm].json`` atomically and prints the table.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import _common as C  # noqa: E402

from sgcmg_jax import atomic_write_text  # noqa: E402

_EVENTS = (
    ("trace", re.compile(r"Finished tracing (\S+) for jit in ([0-9.]+) sec")),
    ("lower", re.compile(r"Finished jaxpr to MLIR module conversion (\S+) in ([0-9.]+) sec")),
    ("compile", re.compile(r"Finished XLA compilation of (\S+) in ([0-9.]+) sec")),
)
_PROFILE = re.compile(r"^profile (\S+) \.\.\.")
_CACHE_HIT = "Persistent compilation cache hit"


def _run(out: pathlib.Path, env: dict, no_profile: bool) -> dict:
    """One main job in a child process: its lines, stamped (seconds from the start), and its wall."""
    exe = shutil.which("sgcmg") or os.path.join(os.path.dirname(sys.executable), "sgcmg")
    cmd = [exe, "fit", "data/logs", "--out", str(out), "--no-plots"] + (["--no-profile"] if no_profile else [])
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd, cwd=HERE.parent, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
    )
    assert proc.stdout is not None
    lines = [(time.perf_counter() - t0, ln.rstrip("\n")) for ln in proc.stdout]
    rc = proc.wait()
    wall = time.perf_counter() - t0
    if rc != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (rc {rc}):\n" + "\n".join(ln for _, ln in lines[-40:]))
    return dict(command=" ".join(["sgcmg", *cmd[1:]]), wall_s=wall, lines=lines)


def breakdown(lines: list[tuple[float, str]]) -> dict:
    """Per phase: its span (s), and per event kind the number of programs and their seconds; the
    largest compiles by name.  Pure: the lines of ``_run``."""
    phase = "fit"
    phases: dict[str, dict] = collections.OrderedDict()
    programs: list[dict] = []
    said: list[tuple[float, str]] = []

    def open_phase(name, t):
        phases[name] = dict(start_s=t, end_s=t, cache_hits=0, **{k: dict(n=0, s=0.0) for k, _ in _EVENTS})

    open_phase(phase, 0.0)
    last = 0.0
    for t, ln in lines:
        last = t
        m = _PROFILE.match(ln)
        if m:
            phases[phase]["end_s"] = t
            phase = f"profile {m.group(1)}"
            open_phase(phase, t)
            said.append((round(t, 2), ln))
            continue
        if phase.startswith("profile") and ln.startswith("parameter "):
            # the result's table (FitResult.table's header): the profiles are done
            phases[phase]["end_s"] = t
            phase = "after"
            open_phase(phase, t)
        if _CACHE_HIT in ln:
            phases[phase]["cache_hits"] += 1
            continue
        jax_line = False
        for kind, rx in _EVENTS:
            m = rx.search(ln)
            if m:
                jax_line = True
                s = float(m.group(2))
                phases[phase][kind]["n"] += 1
                phases[phase][kind]["s"] += s
                if kind == "compile":
                    programs.append(dict(name=m.group(1), seconds=s, phase=phase, at_s=t))
        if ln and not jax_line:
            said.append((round(t, 2), ln))  # what the command itself printed (progress, report)
    phases[phase]["end_s"] = last
    for p in phases.values():
        p["span_s"] = p["end_s"] - p["start_s"]
    top = sorted(programs, key=lambda d: -d["seconds"])[:15]
    totals = {
        k: dict(n=sum(p[k]["n"] for p in phases.values()), s=sum(p[k]["s"] for p in phases.values()))
        for k, _ in _EVENTS
    }
    return dict(phases=phases, totals=totals, largest_compiles=top, output=said)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-profile", action="store_true", help="the fit alone (sgcmg fit --no-profile)")
    ap.add_argument("--warm", action="store_true", help="also a second run against the cache the first filled")
    a = ap.parse_args(argv)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="sgcmg-compile-"))
    base = {k: v for k, v in os.environ.items() if k not in ("SGCMG_NO_CACHE", "JAX_COMPILATION_CACHE_DIR")}
    base.update(JAX_LOG_COMPILES="1", PYTHONUNBUFFERED="1")
    runs = {}
    plan = [("no_cache", {"SGCMG_NO_CACHE": "1"})]
    if a.warm:
        plan = [
            ("empty_cache", {"SGCMG_CACHE_DIR": str(tmp / "cache")}),
            ("warm_cache", {"SGCMG_CACHE_DIR": str(tmp / "cache")}),
        ]
    for label, extra in plan:
        r = _run(tmp / label, {**base, **extra}, a.no_profile)
        doc = json.loads((tmp / label / "fit.json").read_text())
        runs[label] = dict(
            command=r["command"],
            wall_s=r["wall_s"],
            fit_s=doc["wall_time_s"],
            iterations=doc["iterations"],
            cost=doc["cost"],
            **breakdown(r["lines"]),
        )
        b = runs[label]
        print(f"{label}: wall {b['wall_s']:.1f} s, fit {b['fit_s']:.1f} s, {b['iterations']} iterations")
        print(f"  {'phase':26s} {'span s':>7s} {'trace n/s':>12s} {'lower n/s':>12s} {'XLA n/s':>12s} {'hits':>5s}")
        for name, p in b["phases"].items():
            cells = "".join(f" {p[k]['n']:5d}/{p[k]['s']:6.1f}" for k, _ in _EVENTS)
            print(f"  {name:26s} {p['span_s']:7.1f}{cells} {p['cache_hits']:5d}")
        for d in b["largest_compiles"][:8]:
            print(f"    {d['seconds']:6.2f} s  {d['name']}  ({d['phase']})")
    suffix = ("_no_profile" if a.no_profile else "") + ("_warm" if a.warm else "")
    path = C.RESULTS / f"compile_breakdown{suffix}.json"
    record = dict(
        machine=C.machine_info(),
        invocation="benchmarks/compile_breakdown.py " + " ".join(argv or sys.argv[1:]),
        runs=runs,
    )
    atomic_write_text(path, json.dumps(record, indent=1))
    print(f"wrote {path}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
