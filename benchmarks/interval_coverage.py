"""Monte Carlo coverage of the gimbal's reported 95 % intervals: symmetric Wald, transformed Wald and
profile likelihood, with the curvature check's flags (issue 31, items 1 and 2).

    python benchmarks/interval_coverage.py [--sets bundled designed] [--seeds 40] [--duration S]
        [--profile none|curved|all] [--max-points 12] [--workers 2] [--max-iterations 40]

For each set and seed s every log of the set is synthesized at the truth ``data/params_true.json``
(``identification.synthesize``, measurement seed 1000 s + k: noise, quantisation, speed ripple as the
descriptions say) and the six parameters (sigma0, sigma1, F_S, F_C, omega_s, preload) are fitted
from the paper's values (``sgcmg_jax.paper_params``), never from the truth, with the default
``FitOptions`` and the curvature check on.  Profiles (``identification.profile``): none, the
parameters the curvature check flags (``curved``, the default), or all six.

Sets: ``bundled`` (``data/experiments`` less the mount log: seven 1 s logs) and ``designed``
(``benchmarks/results/experiment_design/experiments``, four logs of 7 s in all).  ``--duration S``
cuts every log to S seconds (a cheaper, less informative set; the bound is computed for the same
cut logs).

Resumable and on both cores: each finished (set, seed) is one JSON line appended to
``benchmarks/results/interval_coverage_runs.jsonl`` with a single ``write`` on a file opened for
appending (and fsync), so a killed run loses at most the fits in flight; a rerun skips every
(settings, set, seed) already there.  ``--workers`` processes (default 2) each run one fit at a
time on one JAX CPU device.  The summary (coverage with its Wilson 95 % interval from scipy, RMS
relative error against the Cramer-Rao bound at the truth, curvature flags, costs) goes to
``benchmarks/results/interval_coverage.json`` (atomically), keyed by the settings.

``--combine`` writes, beside them, one summary per set of the same fit settings with the profiles
of every study (a later study can profile the parameters an earlier one left out; the same seed's
fits are bit-identical and checked): ``python benchmarks/interval_coverage.py --combine``.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import glob
import json
import multiprocessing
import os
import pathlib
import sys
import tempfile
import time
from typing import Any

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
RUNS = HERE / "results" / "interval_coverage_runs.jsonl"
OUT = HERE / "results" / "interval_coverage.json"
FREE = ["friction.sigma0", "friction.sigma1", "friction.F_S", "friction.F_C", "friction.omega_s", "bearing.preload"]
KINDS = ("wald", "transformed_wald", "profile", "reported")
sys.path[:0] = [str(REPO)]  # the worktree's packages, in the spawned workers too


def descriptions(name: str, duration: float | None) -> list[dict]:
    """The experiment descriptions of a set, cut to ``duration`` seconds where given."""
    import identification as idf

    if name == "bundled":
        files = [f for f in sorted(glob.glob(str(REPO / "data" / "experiments" / "*.json"))) if "mount" not in f]
    else:
        files = sorted(glob.glob(str(HERE / "results" / "experiment_design" / "experiments" / "*.json")))
    descs = [idf.load_experiment(f) for f in files]
    descs = [d for d in descs if d["measurement"]["mount_resonance_Hz"] is None]
    if not descs:
        raise SystemExit(f"no experiments for the {name} set")
    if duration is not None:
        descs = [idf.parse_experiment({**d, "duration_s": min(d["duration_s"], duration)}) for d in descs]
    return descs


def _worker_init() -> None:
    # one JAX CPU device per worker (the library's default; the CLI's own switch said explicitly),
    # so that two workers share the two cores one fit each
    os.environ["SGCMG_DEVICES"] = "1"
    import jax

    jax.config.update("jax_enable_x64", True)


def one_seed(set_name: str, seed: int, settings: dict) -> dict:
    """Synthesize, fit, profile; per parameter the intervals and whether each holds the truth."""
    import identification as idf
    import sgcmg_jax as sj

    truth = sj.load_params(REPO / "data" / "params_true.json")
    tv = {n: float(sj.get_param(truth, n)) for n in FREE}
    descs = descriptions(set_name, settings["duration_s"])
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        logs = []
        for k, d in enumerate(descs):
            stem = os.path.join(tmp, f"log{k}")
            idf.synthesize(truth, d, stem, seed=1000 * seed + k)
            logs.append(idf.load_log(stem + ".csv"))
        opts = idf.FitOptions(
            max_iterations=settings["max_iterations"], progress=False, devices=1, curvature_check=True
        )
        res = idf.fit(logs, FREE, base=sj.paper_params(), options=opts)
        fit_s = time.perf_counter() - t0
        curv = res.identifiability.get("curvature") or {}
        cur = curv.get("parameters", {})
        named = [n for n in settings["profile"].split(",") if n in FREE]  # "--profile NAME[,NAME]"
        todo = {"none": [], "all": list(FREE), "curved": [n for n in FREE if cur.get(n, {}).get("flagged")]}
        todo = todo.get(settings["profile"], named)
        t1 = time.perf_counter()
        prof = idf.profile(res, todo, max_points=settings["max_points"]) if todo else {}
        prof_s = time.perf_counter() - t1
        ivs = res.identifiability["intervals"]
        doc = idf.result_document(res)
    params = {}
    for i, n in enumerate(FREE):
        iv = ivs[n]
        p = prof.get(n)
        row: dict[str, Any] = dict(
            value=float(res.values[i]),
            stderr=float(res.stderr[i]),
            wald=iv["wald"],
            transformed_wald=iv["transformed_wald"],
            profile=None if p is None else list(p.interval),
            profile_status=None if p is None else p.status,
            profile_lm_iterations=None if p is None else p.lm_iterations,
            reported=iv["reported"],
            curvature_ratio=cur.get(n, {}).get("ratio"),
            curvature_flagged=bool(cur.get(n, {}).get("flagged")),
            crlb_at_fit=doc["parameters"][n].get("crlb"),
        )
        t = tv[n]
        cover = dict(
            wald=iv["wald"][0] <= t <= iv["wald"][1],
            transformed_wald=iv["transformed_wald"][0] <= t <= iv["transformed_wald"][1],
        )
        if p is not None:  # an open side holds the truth on that side
            lo, hi = p.interval
            cover["profile"] = (lo is None or lo <= t) and (hi is None or t <= hi)
        cover["reported"] = cover.get("profile", cover["transformed_wald"])
        row["covered"] = cover
        params[n] = row
    return dict(
        settings=settings,
        set=set_name,
        seed=seed,
        converged=bool(res.converged),
        iterations=res.iterations,
        cost=float(res.cost),
        status=doc["status"],
        fit_s=fit_s,
        curvature_s=curv.get("wall_s"),
        profile_s=prof_s,
        parameters=params,
        load_average=[round(x, 2) for x in os.getloadavg()],
        finished=time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
    )


def append_line(path: pathlib.Path, record: dict) -> None:
    """One JSON line, appended by a single write to a file opened O_APPEND (atomic for a line this
    size on a local file system), then flushed to disk."""
    path.parent.mkdir(parents=True, exist_ok=True)
    data = (json.dumps(record, separators=(",", ":")) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)


def read_runs(path: pathlib.Path) -> list[dict]:
    """Every complete line of the record (a torn last line, from a kill mid-write, is skipped)."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def wilson(k: int, n: int) -> list[float]:
    from scipy import stats

    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return [float(ci.low), float(ci.high)]


def summarise(runs: list[dict], crlb: dict[str, list[float]]) -> dict:
    """Per set and parameter: coverage of each interval kind (hits / n with its Wilson 95 %
    interval), RMS relative error against the CRLB at the truth, how often the curvature check
    flagged it; and the costs per seed."""
    import numpy as np

    import sgcmg_jax as sj

    truth = sj.load_params(REPO / "data" / "params_true.json")
    tv = {n: float(sj.get_param(truth, n)) for n in FREE}
    out = {}
    for s in sorted({r["set"] for r in runs}):
        rs = sorted((r for r in runs if r["set"] == s), key=lambda r: r["seed"])
        rows = {}
        for i, n in enumerate(FREE):
            ps = [r["parameters"][n] for r in rs]
            rel = np.array([p["value"] / tv[n] - 1 for p in ps])
            rms = float(np.sqrt(np.mean(rel**2)))
            cov = {}
            for kind in KINDS:
                hits = [p["covered"][kind] for p in ps if kind in p["covered"]]
                if hits:
                    k = int(sum(hits))
                    cov[kind] = dict(covered=k, n=len(hits), coverage=k / len(hits), wilson95=wilson(k, len(hits)))
            ratios = [p["curvature_ratio"] for p in ps if p["curvature_ratio"] is not None]
            rows[n] = dict(
                coverage=cov,
                rms_relative_error=rms,
                crlb_relative_at_truth=crlb[s][i],
                rms_over_crlb=rms / crlb[s][i],
                mean_relative_error=float(np.mean(rel)),
                curvature_flagged=int(sum(p["curvature_flagged"] for p in ps)),
                curvature_ratio_median=float(np.median(ratios)) if ratios else None,
                curvature_ratio_max=float(np.max(ratios)) if ratios else None,
            )
        out[s] = dict(
            n_seeds=len(rs),
            seeds=[r["seed"] for r in rs],
            statuses={st: sum(r["status"] == st for r in rs) for st in sorted({r["status"] for r in rs})},
            fit_s_median=float(np.median([r["fit_s"] for r in rs])),
            curvature_s_median=float(np.median([r["curvature_s"] or 0.0 for r in rs])),
            profile_s_median=float(np.median([r["profile_s"] for r in rs])),
            profiles_per_seed=float(
                np.mean([sum(p["profile"] is not None for p in r["parameters"].values()) for r in rs])
            ),
            profile_lm_iterations_per_profile=_per_profile(rs),
            parameters=rows,
        )
    return out


# the curvature check's default threshold (identification's CURVATURE_FACTOR): the combined record
# reports the profile where a seed's recorded ratio exceeds it, as `sgcmg fit` does today
FLAG_FACTOR = 1.2


def combine(runs: list[dict]) -> dict[tuple, list[dict]]:
    """Per (set, duration, max_points, max_iterations): one record per seed with every profile any
    study of those fit settings made (the same seed's fits are bit-identical across studies: checked,
    a seed whose fits differ is left out and named), and ``reported`` recomputed: the profile where
    the recorded curvature ratio exceeds ``FLAG_FACTOR`` and a profile exists, else the
    transformed Wald interval."""
    groups: dict[tuple, dict[int, list[dict]]] = {}
    for r in runs:
        st = r["settings"]
        key = (r["set"], st["duration_s"], st["max_points"], st["max_iterations"])
        groups.setdefault(key, {}).setdefault(r["seed"], []).append(r)
    out: dict[tuple, list[dict]] = {}
    for key, seeds in groups.items():
        merged = []
        for seed, recs in sorted(seeds.items()):
            base = recs[0]
            if any(r["parameters"][n]["value"] != base["parameters"][n]["value"] for r in recs for n in FREE):
                print(f"{key} seed {seed}: the studies' fits differ; left out of the combined record", flush=True)
                continue
            params = {}
            for n in FREE:
                row = json.loads(json.dumps(base["parameters"][n]))
                prof = next((r["parameters"][n] for r in recs if r["parameters"][n]["profile"] is not None), None)
                if prof is not None:
                    for k in ("profile", "profile_status", "profile_lm_iterations"):
                        row[k] = prof[k]
                    row["covered"]["profile"] = prof["covered"]["profile"]
                else:
                    row["covered"].pop("profile", None)
                flag = (row["curvature_ratio"] or 0.0) > FLAG_FACTOR
                row["curvature_flagged"] = flag
                use = "profile" if flag and "profile" in row["covered"] else "transformed_wald"
                row["covered"]["reported"] = row["covered"][use]
                params[n] = row
            merged.append({**base, "parameters": params, "profile_s": sum(r["profile_s"] for r in recs)})
        out[key] = merged
    return out


def write_combined(sets) -> dict:
    import identification as idf
    import sgcmg_jax as sj

    truth = sj.load_params(REPO / "data" / "params_true.json")
    doc = json.loads(OUT.read_text()) if OUT.exists() else {}
    comb = doc.setdefault("combined", {})
    for (set_name, duration, max_points, max_iterations), rs in combine(read_runs(RUNS)).items():
        if set_name not in sets or not rs:
            continue
        crlb = {set_name: idf.information_matrix(descriptions(set_name, duration), FREE, truth).crlb_relative.tolist()}
        comb[f"{set_name}, duration {duration}, max_points {max_points}, max_iterations {max_iterations}"] = dict(
            what=combine.__doc__,
            flag_factor=FLAG_FACTOR,
            summary=summarise(rs, crlb),
            updated=time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
            record=str(RUNS.relative_to(REPO)),
        )
    sj.atomic_write_json(OUT, doc)
    return doc


def _per_profile(rs) -> float | None:
    its = [p["profile_lm_iterations"] for r in rs for p in r["parameters"].values() if p["profile_lm_iterations"]]
    return float(sum(its) / len(its)) if its else None


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", nargs="+", default=["bundled", "designed"], choices=["bundled", "designed"])
    ap.add_argument("--seeds", type=int, default=40, help="seeds 0 .. N-1 per set (default 40)")
    ap.add_argument("--duration", type=float, default=None, help="cut every log to this many seconds")
    ap.add_argument(
        "--profile",
        default="curved",
        help="none, curved (those the curvature check flags, default), all, or NAME[,NAME] (these, every seed)",
    )
    ap.add_argument("--max-points", type=int, default=12, help="profile points per side (default 12)")
    ap.add_argument("--max-iterations", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed-list", help="comma-separated seeds to run instead of 0 .. N-1 (e.g. to fill in)")
    ap.add_argument("--summarise-only", action="store_true", help="rewrite the summary from the record")
    ap.add_argument(
        "--combine",
        action="store_true",
        help="only rewrite the combined summary: per set, every study's profiles of the same fits (see combine)",
    )
    a = ap.parse_args(argv)
    if a.profile not in ("none", "curved", "all") and not all(n in FREE for n in a.profile.split(",")):
        ap.error(f"--profile {a.profile!r}: none, curved, all or names among {FREE}")
    settings = dict(
        free=FREE,
        duration_s=a.duration,
        profile=a.profile,
        max_points=a.max_points,
        max_iterations=a.max_iterations,
        start="sgcmg_jax.paper_params()",
        truth="data/params_true.json",
    )
    if a.combine:
        doc = write_combined(a.sets)
        for k, v in doc["combined"].items():
            print(
                k,
                json.dumps(
                    {s: {n: p["coverage"] for n, p in x["parameters"].items()} for s, x in v["summary"].items()}
                )[:3000],
            )
        return
    key = json.dumps(settings, sort_keys=True)
    done = {(r["set"], r["seed"]) for r in read_runs(RUNS) if json.dumps(r["settings"], sort_keys=True) == key}
    seeds = [int(k) for k in a.seed_list.split(",")] if a.seed_list else range(a.seeds)
    todo = [(s, k) for k in seeds for s in a.sets if (s, k) not in done]
    print(f"{len(done)} done, {len(todo)} to do", flush=True)
    if todo and not a.summarise_only:
        ctx = multiprocessing.get_context("spawn")  # a fresh JAX per worker (one CPU device each)
        with cf.ProcessPoolExecutor(a.workers, mp_context=ctx, initializer=_worker_init) as ex:
            futs = {ex.submit(one_seed, s, k, settings): (s, k) for s, k in todo}
            for f in cf.as_completed(futs):
                s, k = futs[f]
                try:
                    rec = f.result()
                except Exception as exc:  # recorded, not fatal: the other seeds go on
                    print(f"{s} seed {k} failed: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
                    continue
                append_line(RUNS, rec)
                print(
                    f"{s} seed {k}: fit {rec['fit_s']:.0f} s (curvature {rec['curvature_s'] or 0:.1f} s), "
                    f"profiles {rec['profile_s']:.0f} s, {rec['status']}",
                    flush=True,
                )
    write_summary(settings, a.sets)


def write_summary(settings: dict, sets) -> dict:
    import identification as idf
    import sgcmg_jax as sj

    key = json.dumps(settings, sort_keys=True)
    runs = [r for r in read_runs(RUNS) if json.dumps(r["settings"], sort_keys=True) == key]
    truth = sj.load_params(REPO / "data" / "params_true.json")
    names = sorted({r["set"] for r in runs} | set(sets))
    crlb = {
        s: idf.information_matrix(descriptions(s, settings["duration_s"]), FREE, truth).crlb_relative.tolist()
        for s in names
    }
    doc = json.loads(OUT.read_text()) if OUT.exists() else {}
    studies = doc.setdefault("studies", {})
    studies[key] = dict(
        settings=settings,
        summary=summarise(runs, crlb) if runs else {},
        updated=time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        machine=f"{os.cpu_count()} CPU cores, shared; load average {[round(x, 2) for x in os.getloadavg()]}",
        record=str(RUNS.relative_to(REPO)),
    )
    sj.atomic_write_json(OUT, doc)
    print(json.dumps(studies[key]["summary"], indent=1)[:6000])
    return doc


if __name__ == "__main__":
    main()
