"""The cost of profile-likelihood intervals on the main job, before and after (issues 28.5, 31).

The main job (``sgcmg fit data/logs --profile-flagged``: the CLI's fit, then a profile of each
flagged parameter) run once; each flagged parameter is then profiled by the code at a reference
commit (``--ref``, loaded from git as a module beside the current one) and by the current
``identification.profile``, back to back in this process on the same fit, so that both see the same
machine.  Per profile: wall and CPU time, LM iterations, points, the interval and the verdict.  The
fit resumes from ``--checkpoint`` where given (e.g. a finished fit's), else runs.  The record goes to
benchmarks/results/profile_cost.json (with the load average before and after).

Run: nice -n 10 python benchmarks/profile_cost.py [--checkpoint DIR/checkpoint.json] [--ref da54ff6]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Any

import jax

jax.config.update("jax_enable_x64", True)

import identification as idn  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent


def _reference_module(ref: str):
    """identification/fitting/_profile.py at git ``ref``, imported inside the current package."""
    src = subprocess.run(
        ["git", "show", f"{ref}:identification/fitting/_profile.py"],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    path = pathlib.Path(tempfile.mkdtemp()) / "_profile_ref.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("identification.fitting._profile_ref", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _run(fn, res, name):
    c0, w0 = time.process_time(), time.perf_counter()
    p = fn(res, [name], progress=True)[name]
    return dict(
        wall_s=time.perf_counter() - w0,
        cpu_s=time.process_time() - c0,
        lm_iterations=p.lm_iterations,
        points=p.points,
        points_cut=getattr(p, "points_cut", None),
        interval=list(p.interval),
        status=p.status,
        sides=p.sides,
        curve=dict(values=p.values.tolist(), statistic=p.statistic.tolist()),
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default=None, help="a checkpoint.json of this fit to resume")
    ap.add_argument("--ref", default="da54ff6", help="the commit whose profile is the 'before' (default da54ff6)")
    ap.add_argument("--names", default=None, help="comma-separated parameters (default: the flagged)")
    ap.add_argument("--skip-ref", action="store_true", help="profile with the current code only")
    a = ap.parse_args(argv)
    out = REPO / "out" / "profile_cost"
    out.mkdir(parents=True, exist_ok=True)
    if a.checkpoint:
        shutil.copyfile(a.checkpoint, out / "checkpoint.json")
    ref = None if a.skip_ref else _reference_module(a.ref)
    # the CLI's main job: sgcmg_cli.fit.cmd_fit with its defaults
    options = idn.FitOptions(method="lm", max_iterations=60, curvature_check=False)
    logs = idn.load_logs([str(REPO / "data" / "logs")])
    model = idn.model_for_logs(logs, friction=None)
    base = model.start_params(logs, options)
    free = list(model.default_free)
    t0 = time.perf_counter()
    res = idn.fit(
        logs, free, base=base, options=options, model=model, checkpoint=str(out / "checkpoint.json"), resume=True
    )
    rec: dict[str, Any] = dict(
        load_before=os.getloadavg(),
        fit=dict(wall_s=time.perf_counter() - t0, iterations=res.iterations, cost=res.cost),
        ref=a.ref,
        profiles={},
    )
    names = a.names.split(",") if a.names else idn.flagged_parameters(res)
    for n in names:
        rec["profiles"][n] = {}
        if ref is not None:
            print(f"== {a.ref} ==", flush=True)
            rec["profiles"][n]["before"] = _run(ref.profile, res, n)
        print("== current ==", flush=True)
        rec["profiles"][n]["after"] = _run(idn.profile, res, n)
        for k, v in rec["profiles"][n].items():
            print(
                f"{n} {k}: "
                + ", ".join(
                    f"{q} {v[q]}" for q in ("wall_s", "cpu_s", "lm_iterations", "points", "interval", "status")
                ),
                flush=True,
            )
    rec["load_after"] = os.getloadavg()
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "profile_cost.json").write_text(json.dumps(rec, indent=2, default=float) + "\n")


if __name__ == "__main__":
    main()
