"""The compiled part of a sweep and its device layout: one point's solve and figures, a chunk of
points run as one jitted function (point after point or vmapped, optionally under ``shard_map``
over a 1-D mesh), and the host loop that feeds the chunks through it.

The design (why ``lax.map`` for the figures, how the chunks are padded and sharded, how several
hosts take part) is described in ``_sweep.py``'s module docstring; ``sweep`` there builds the
``_Config`` and calls ``_layout`` and ``_run_chunks``.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._model import SGCMGModel
from ._params import params_ok, set_params
from ._sweep_result import HARMONICS


class _Config(NamedTuple):
    """Static (hashable) structure of a sweep: what the compiled function depends on."""

    param_names: tuple[str, ...]  # dotted names, the columns of theta
    y0_mode: str  # "steady", "rest", "array", "callable"
    y0_fn: Any
    model: SGCMGModel
    simulate_kw: tuple  # sorted (key, value) pairs
    mesh: Any  # jax.sharding.Mesh or None
    vectorise: bool  # vmap the solves (lockstep lanes) or solve the points one after another


def _analysis():
    from . import _analysis as an  # imported on first use, not with this module

    return an


def _figures(ts, mask, omega_deg, phi, k_phi, f0):
    """The figures of one trajectory (``_analysis`` is pure JAX; traced, one point at a time)."""
    an = _analysis()
    amp = an.fluctuation_amplitude(omega_deg, mask)
    std = an.fluctuation_std(omega_deg, mask)
    harm = an.harmonic_amplitudes(ts, omega_deg, f0, harmonics=HARMONICS, mask=mask)
    k_mean, k_amp = an.stiffness_statistics(k_phi, mask)
    tl = an.transient_length(ts, phi)
    return dict(amp=amp, std=std, harm=harm, k_mean=k_mean, k_amp=k_amp, tl=tl)


def _solve_point(theta, inputs, params, ts, y0_array, cfg: _Config):
    """One point's solve (vmapped over the chunk): status and the series the figures need."""
    from ._simulate import initial_state, simulate, steady_initial_state, trajectory_outputs

    p = set_params(params, {n: theta[j] for j, n in enumerate(cfg.param_names)}) if cfg.param_names else params
    kw = dict(cfg.simulate_kw)
    t0 = kw.get("t0")
    t0 = ts[0] if t0 is None else t0
    if cfg.y0_mode == "steady":
        y0 = steady_initial_state(p, inputs, t0=t0, model=cfg.model)
    elif cfg.y0_mode == "rest":
        y0 = initial_state()
    elif cfg.y0_mode == "callable":
        y0 = cfg.y0_fn(p, inputs)
    else:
        y0 = y0_array
    traj = simulate(p, inputs, ts, y0=y0, model=cfg.model, throw=False, **kw)
    ok = traj.ok & params_ok(p)
    k_phi = trajectory_outputs(traj, p, inputs, cfg.model)["k_phi"]
    # Failed solves leave inf in the unsaved tail: analyse zeros instead, report NaN.
    return dict(
        ok=ok,
        result=jnp.asarray(traj.result._value, jnp.int32),
        num_steps=traj.num_steps,
        num_rejected_steps=traj.num_rejected_steps,
        speed_rpm=jax.vmap(inputs.flywheel_speed_rpm)(ts),
        omega_deg=jnp.where(ok, jnp.degrees(traj.omega), 0.0),
        phi=jnp.where(ok, traj.phi, 0.0),
        k_phi=jnp.where(ok, k_phi, 0.0),
    )


def _point_figures(ts, t_stable, sol):
    """One point's figures from its ``_solve_point`` output (not batched: see ``_run_chunk``)."""
    # Harmonics of the flywheel frequency: its mean over the stable period (rev/s).
    mask = _analysis().stable_window(ts, t_stable)
    w = mask.astype(ts.dtype)
    f0 = jnp.sum(w * sol["speed_rpm"]) / jnp.maximum(jnp.sum(w), 1.0) / 60.0
    out = {k: sol[k] for k in ("ok", "result", "num_steps", "num_rejected_steps")}
    out["f0"] = f0
    for key, v in _figures(ts, mask, sol["omega_deg"], sol["phi"], sol["k_phi"], f0).items():
        out[key] = jnp.where(sol["ok"], jnp.asarray(v, jnp.float64), jnp.nan)
    return out


@eqx.filter_jit
def _run_chunk(theta, inputs, params, ts, t_stable, y0_array, cfg: _Config):
    # theta: (chunk, number of swept parameters), inputs: leaves with a leading chunk axis.  The
    # inputs are batched even where they are fixed, so that a parameter sweep and a grid over the
    # speed and that parameter share one compiled function.
    #
    # The solves are vmapped (one adaptive loop in lockstep); the figures are computed one point
    # at a time (lax.map).  Why: the harmonic fit is a least-squares solve (LAPACK gesdd), and
    # jaxlib 0.10.2 runs a *batched* LAPACK call by scheduling chunks of the batch on the CPU
    # client's intra-op thread pool and blocking a pool thread until they finish.  With several
    # CPU devices the devices' programs can occupy every pool thread that way at once, and the
    # sweep hangs for good (seen with 2 devices on 2 cores: both pool threads in
    # ParallelBatchMap -> BlockingCounter::Wait).  An unbatched call runs inline.
    #
    # With ``vectorise=False`` each point is solved on its own (lax.map): on a CPU every solve is
    # then one fused loop (_runtime.py) taking its own steps, where a vmapped loop runs every lane
    # in lockstep until the slowest finishes and XLA's CPU code does not vectorise across lanes.
    def batch(th, inp, prm, ts_, t_stable_, y0a):
        if not cfg.vectorise:
            return jax.lax.map(
                lambda ab: _point_figures(ts_, t_stable_, _solve_point(ab[0], ab[1], prm, ts_, y0a, cfg)), (th, inp)
            )
        sol = jax.vmap(lambda a, b: _solve_point(a, b, prm, ts_, y0a, cfg))(th, inp)
        return jax.lax.map(lambda s: _point_figures(ts_, t_stable_, s), sol)

    if cfg.mesh is None:
        return batch(theta, inputs, params, ts, t_stable, y0_array)
    from jax.sharding import PartitionSpec as P

    pts, rep = P("points"), P()
    in_specs = (pts, pts, rep, rep, rep, rep)
    f = jax.shard_map(batch, mesh=cfg.mesh, in_specs=in_specs, out_specs=pts, check_vma=False)
    return f(theta, inputs, params, ts, t_stable, y0_array)


def _mesh():
    from jax.sharding import Mesh

    return Mesh(np.asarray(jax.devices()), ("points",))


def _put(x: np.ndarray, mesh):
    """A host array as a global array sharded on its first axis (works across processes)."""
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    sharding = NamedSharding(mesh, P("points"))
    return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])


def _to_host(tree):
    def get(a):
        if isinstance(a, jax.Array) and not a.is_fully_addressable:
            from jax.experimental import multihost_utils

            return np.asarray(multihost_utils.process_allgather(a, tiled=True))
        return np.asarray(a)

    return jax.tree_util.tree_map(get, tree)


def _layout(shard: bool | None, chunk_size: int, n: int, vectorise: bool | None):
    """``(mesh, devices, chunk, vectorise)`` of a sweep of ``n`` points: the 1-D mesh over
    ``jax.devices()`` (None unsharded; ``shard=None`` shards when there are several devices), their
    count (1 unsharded), the points per chunk (at most ``n``, rounded up to a multiple of the
    devices) and whether to vmap the solves (``vectorise=None``: on any backend but the CPU)."""
    if shard is None:
        shard = len(jax.devices()) > 1  # several devices: use them all (_sweep.py's docstring)
    mesh = _mesh() if shard else None
    n_dev = len(jax.devices()) if shard else 1
    chunk = min(int(chunk_size), n)
    chunk = int(math.ceil(chunk / n_dev) * n_dev)
    if vectorise is None:
        vectorise = jax.default_backend() != "cpu"
    return mesh, n_dev, chunk, bool(vectorise)


def _run_chunks(theta, inputs, params, ts, t_stable, y0_array, cfg: _Config, chunk: int, progress: bool):
    """Every point through ``_run_chunk``, ``chunk`` at a time (the last chunk padded by repeating
    the last point, the padding dropped); the figures of all ``n`` points, concatenated on the host.

    ``theta`` (n, k) and ``inputs`` (leading axis n) are host arrays; each chunk is laid out on
    ``cfg.mesh`` where there is one, and gathered back to every process (``_to_host``).
    """
    from tqdm.auto import tqdm

    n = theta.shape[0]
    ts_dev, t_stable_dev = jnp.asarray(ts), jnp.asarray(t_stable, jnp.float64)
    n_chunks = int(math.ceil(n / chunk))
    parts: list[dict[str, np.ndarray]] = []
    with tqdm(total=n_chunks, desc="sweep", unit="chunk", disable=not progress, leave=False) as bar:
        for c in range(n_chunks):
            start = c * chunk
            idx = np.minimum(np.arange(start, start + chunk), n - 1)  # pad with the last point
            th = theta[idx]
            inp = jax.tree_util.tree_map(lambda x: np.ascontiguousarray(x[idx]), inputs)
            if cfg.mesh is not None:
                th = _put(th, cfg.mesh)
                inp = jax.tree_util.tree_map(lambda x: _put(x, cfg.mesh), inp)
            out = _to_host(_run_chunk(th, inp, params, ts_dev, t_stable_dev, y0_array, cfg))
            keep = min(chunk, n - start)
            parts.append({k: v[:keep] for k, v in out.items()})
            bar.update(1)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
