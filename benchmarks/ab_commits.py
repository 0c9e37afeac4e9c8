"""The rows of ``fused_loop.py`` at two commits, side by side in one run: what a change bought.

    python benchmarks/ab_commits.py --ref f2c231d~1 [--rounds 3] [--repeats 5] [--name cube_root]

The package at ``--ref`` is exported (``git archive``) to a temporary folder and put first on the
child's ``PYTHONPATH``; the current tree is the other side.  Each round runs
``fused_loop.py --child`` (the package's runtime: the fused loop) once per side, the sides
alternating, so that both see the same machine; per row and side the figure is the best over
rounds of each child's best wall.  The end angle of the forward rows is recorded per side: a
change of rounding moves it by the solver's own error, a change of physics by more.  Writes
``benchmarks/results/ab_NAME.json`` atomically and prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import sgcmg_jax as sj  # noqa: E402


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()


def _export(ref: str, into: pathlib.Path) -> None:
    archive = subprocess.run(["git", "archive", ref], cwd=REPO, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)


def _child(pythonpath: str | None, repeats: int) -> dict:
    """``fused_loop.py --child`` with the package at ``pythonpath`` (None: the current tree's)."""
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(
        [sys.executable, str(HERE / "fused_loop.py"), "--child", "--repeats", str(repeats)],
        env=env, capture_output=True, text=True, check=True,
    )  # fmt: skip
    doc = json.loads(proc.stdout.strip().splitlines()[-1])
    expected = pathlib.Path(pythonpath or REPO).resolve()
    if expected not in pathlib.Path(doc["package"]).resolve().parents:
        raise RuntimeError(f"the child imported {doc['package']}, not the package under {expected}")
    return doc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", required=True, help="the commit to compare the current tree with")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--name", default=None, help="record name (default: the ref's short hash)")
    a = ap.parse_args()
    from _common import machine_info

    ref = _git("rev-parse", "--short", a.ref)
    runs: dict[str, list] = {"ref": [], "tree": []}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        _export(ref, pathlib.Path(tmp))
        for r in range(a.rounds):
            for side, path in (("ref", tmp), ("tree", None)):
                runs[side].append(_child(path, a.repeats)["rows"])
                print(f"round {r + 1}/{a.rounds} {side} done", flush=True)
    rows = {}
    print(f"{'case':<14}{ref:>14}{'tree':>14}{'speed-up':>10}  end angle ref / tree")
    for case in runs["tree"][0]:

        def best_of(key, case=case):
            # per side, the best over rounds of each child's figure
            return {s: min(run[case][key] for run in runs[s]) for s in runs}

        best = best_of("best_s")
        rows[case] = dict(best_s=best, first_call_s=best_of("first_call_s"), speedup=best["ref"] / best["tree"])
        extra = ""
        if "end_angle" in runs["tree"][0][case]:
            angles = {s: runs[s][0][case]["end_angle"] for s in runs}
            steps = {s: runs[s][0][case]["attempted_steps"] for s in runs}
            rows[case].update(end_angle=angles, attempted_steps=steps,
                              us_per_step={s: 1e6 * best[s] / steps[s] for s in runs})  # fmt: skip
            extra = f"  {angles['ref']:.12f} / {angles['tree']:.12f}"
        if "ns_per_evaluation" in runs["tree"][0][case]:
            per = best_of("ns_per_evaluation")
            rows[case].update(ns_per_evaluation=per)
            extra = f"  {per['ref']:.1f} / {per['tree']:.1f} ns per evaluation"
        print(f"{case:<14}{1e3 * best['ref']:>11.1f} ms{1e3 * best['tree']:>11.1f} ms"
              f"{rows[case]['speedup']:>9.2f}x{extra}")  # fmt: skip
    doc = dict(
        command="python benchmarks/ab_commits.py " + " ".join(sys.argv[1:]),
        ref=ref,
        machine=machine_info(),  # the tree's side: its git_commit and git_dirty
        load_before=load_before,
        load_after=os.getloadavg(),
        rounds=a.rounds,
        repeats=a.repeats,
        rows=rows,
        runs=runs,
    )
    path = HERE / "results" / f"ab_{a.name or ref}.json"
    sj.atomic_write_text(path, json.dumps(doc, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
