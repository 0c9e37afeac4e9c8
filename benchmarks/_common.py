"""Shared machinery of the benchmark suite: machine record, timing statistics, the converged
reference, error measures.  The solver study's pieces (reference solution, error figures, machine
info, the RK4 tableau) are imported from ``convergence.py``, not copied."""

from __future__ import annotations

import os
import pathlib
import resource
import statistics
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
RESULTS = HERE / "results"
for _p in (str(HERE), str(REPO / "tests")):
    if _p not in sys.path:
        sys.path.insert(0, _p)

import convergence  # noqa: E402  (benchmarks/convergence.py: machine_info, errors, RK4, reference)
import numpy as np  # noqa: E402

errors = convergence.errors
RK4 = convergence.RK4
RPM = convergence.RPM
DRIVE = convergence.DRIVE
OUT_DT = convergence.OUT_DT


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def machine_info() -> dict:
    info = convergence.machine_info()
    try:
        import equinox  # noqa: E401
        import optax
        import optimistix

        info.update(equinox=equinox.__version__, optimistix=optimistix.__version__, optax=optax.__version__)
    except Exception:  # pragma: no cover
        pass
    try:
        info["git_commit"] = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO, capture_output=True, text=True
        ).stdout.strip()
        info["git_dirty"] = bool(dirty)
    except Exception:  # pragma: no cover
        info["git_commit"] = None
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            names = [ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")]
        info["cpu_model"] = names[0] if names else None
    except OSError:  # pragma: no cover
        info["cpu_model"] = None
    try:
        with open("/proc/meminfo", encoding="utf-8") as fh:
            info["mem_total_GiB"] = round(int(fh.readline().split()[1]) / 2**20, 1)
    except OSError:  # pragma: no cover
        pass
    return info


def stats(xs) -> dict:
    """min / median / max (and the raw values) of a list of measurements."""
    xs = [float(x) for x in xs]
    return dict(min=min(xs), median=statistics.median(xs), max=max(xs), n=len(xs), values=xs)


def timed(fn, repeats: int):
    """First call (compile + run) and ``repeats`` further calls (run only): wall and CPU seconds.
    ``fn`` must block until its result is ready.  Returns (last result, record)."""
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    first, first_cpu = time.perf_counter() - t, time.process_time() - c
    runs, cpus = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        runs.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    rec = dict(first_call_s=first, first_call_cpu_s=first_cpu)
    if runs:
        run = stats(runs)
        rec.update(run_s=run, cpu_s=stats(cpus), compile_s=max(first - run["median"], 0.0))
    return out, rec


def timed_plain(fn, repeats: int):
    """Repeated calls of something without a compile step (NumPy/scipy)."""
    runs, cpus, out = [], [], None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        runs.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return out, dict(run_s=stats(runs), cpu_s=stats(cpus))


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far (MiB; Linux ru_maxrss is in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def reset_peak_rss() -> bool:
    """Reset this process's peak RSS (Linux VmHWM, via /proc/self/clear_refs); True if it worked."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="utf-8") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def hwm_mib() -> float | None:
    """Peak RSS since the last ``reset_peak_rss`` (VmHWM, MiB); None where /proc lacks it."""
    try:
        with open("/proc/self/status", encoding="utf-8") as fh:
            for ln in fh:
                if ln.startswith("VmHWM:"):
                    return int(ln.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def current_rss_mib() -> float:
    with open("/proc/self/statm", encoding="utf-8") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def ratio(a, b):
    return None if (a is None or b is None or b == 0) else float(a) / float(b)


def field_evaluations(args, y0, n_iter: int):
    """The vector field alone, without a solver: ``n_iter`` x 6 evaluations (one Tsit5 step's) in
    a ``lax.fori_loop`` on the scaled state, each state depending on the last so that nothing is
    hoisted out of the loop.  ``args``: ``sj.make_args(...)``; ``y0``: a state (SI units).  Returns
    the final scaled state (traceable: call it inside ``jax.jit``)."""
    import jax
    import jax.numpy as jnp

    import sgcmg_jax as sj

    scale = jnp.asarray(sj.STATE_SCALE)

    def body(i, z):
        for k in range(6):
            z = z + 1e-9 * sj.vector_field(i * 1e-6 + k * 1e-7, z * scale, args) / scale
        return z

    return jax.lax.fori_loop(0, n_iter, body, y0 / scale)


def ts_grid(duration: float) -> np.ndarray:
    return np.linspace(0.0, duration, int(round(duration / OUT_DT)) + 1)
