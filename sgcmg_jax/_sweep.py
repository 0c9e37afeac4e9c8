"""Batched parameter studies: many simulations, one table of figures per point.

``sweep`` runs one simulation per point of a 1-D set of values (the flywheel speed, or any parameter)
or of the outer product of several (a grid), and reduces every trajectory to the figures of the
paper's Section IV: gimbal-rate fluctuation (amplitude, standard deviation and the 1x/2x/3x
flywheel harmonics, deg/s) in the stable period, the mean and fluctuation of the bearing stiffness
k_phi, and the transient length of the rocking angle phi.  The analysis functions are those of
``sgcmg_jax._analysis``.

How it runs
-----------
The per-point solve (build parameters and inputs, steady initial state, ``simulate`` with
``throw=False``; by default Dopri8 at rtol = atol = 7e-9 with ``engine="lean"``, diffeqsolve's
steps and dense output in a leaner loop, cheaper per point, every figure as close to a converged
solve as diffeqsolve's (docs/sweeps.md); pass ``engine="diffrax"`` for the reference loop) runs point after
point on a CPU (``lax.map``, each solve one fused loop with its own adaptive steps, ``_runtime.py``)
and is ``vmap``-ped elsewhere (a GPU's lanes run in lockstep, the batch its hardware vectorises);
``vectorise=`` chooses. On a CPU the vmapped lanes gain nothing from the batch (XLA's CPU code does
not vectorise across them) and every lane waits for the slowest (``benchmarks/sweep_batching.py``;
docs/performance.md). The figures are taken one point at a time (``lax.map``: a batched
least-squares call can hang jaxlib 0.10.2 on several CPU devices, see ``_sweep_chunks._run_chunk``), and the whole
is jitted once; the points go through it in chunks of ``chunk_size`` (the last chunk is padded by
repeating its last point and the padding is dropped), so memory stays bounded for thousands of
points: only the figures of a chunk leave the device, and a chunk's trajectories live only inside
the compiled function. A second sweep with the same structure (names, number of output times, model,
solver settings, chunk size) reuses the compiled function. Failed solves (max_steps, step-size
collapse, non-finite state) are kept: ``ok`` is False, ``result`` is diffrax's status code
(``SweepResult.message(i)`` says it in words) and the figures are NaN. Parameter values out of their
physical range are rejected before any solve (``ParameterError`` naming the point), as are
implausible inputs (``InputError``).

Several devices, several hosts
------------------------------
``shard=True`` lays every chunk out over all devices of ``jax.devices()``; the default
``shard=None`` does so whenever there are several (``len(jax.devices()) > 1``: several CPU devices,
as the ``sgcmg`` command line makes one per core, GPUs, or several processes) and runs unsharded
on a single device; ``shard=False`` never shards.  Sharding means a 1-D
``jax.sharding.Mesh`` with axis ``"points"``, the batch axis placed with
``NamedSharding(mesh, P("points"))`` (the chunk is padded to a multiple of the device count), and
the per-point function run under ``jax.shard_map`` so that each device integrates its own points
with its own adaptive loop (no cross-device synchronisation per step).  Point after point (the CPU
default) a solve does not depend on the batch it sits in, and sharded and unsharded tables agree to
rounding (``tests/test_multihost.py``).  Vectorised, the figures equal those of the unsharded sweep
up to how XLA rounds the vectorised solve, which depends on the batch it sees: with small batches
the tables agree to rounding (2 points per device vs unsharded chunks of 3 or 4: equal step counts,
~1e-16 relative with ``engine="diffrax"``; the lean loop's vectorised steps round differently in a
batch of 2 than of 4: figures within ~1e-8 relative, the sensitive 2x harmonic's); a single-device
batch of 32 rounds differently from one of 4 or from a device's 32 (14 of 64 points moved by up to 8
steps; the figures by up to 1.7e-5 of the 2x harmonic's scale and 5.5e-7 of the others': the
solver's tolerance), as tables of different chunk sizes do.

The same code spans several hosts.  Start every process with ``jax.distributed.initialize()``
(coordinator address, number of processes and process id from the arguments or the cluster's
environment, e.g. SLURM) *before* any other JAX call, then call ``sweep(...)`` with the same
arguments in every process (SPMD).  ``jax.devices()`` then lists the global devices (so the
default shards), the mesh spans all hosts, each chunk is assembled with
``jax.make_array_from_callback`` (every process supplies the shards of its own devices from the
identical host values) and the figures are gathered back to every process with
``multihost_utils.process_allgather``.  Each process then holds the whole table; write it from one
(``if jax.process_index() == 0: res.to_csv(...)``).  Choose ``chunk_size`` as a multiple of the
global device count, so that no device idles on padding.  On CPU
the processes' collectives (the gather) go over gloo, jax's default
``jax_cpu_collectives_implementation``.  Tested: ``tests/test_multihost.py`` runs two processes on
one machine (coordinator on localhost, one CPU device each) and compares the table with a
single-process unsharded sweep; ``tests/test_sweep.py`` checks two virtual CPU devices in one
process.

Where things are
----------------
``_sweep.py`` (this module): ``sweep``, the front: it checks the arguments and assembles the
table.  ``_sweep_points.py``: the points on the host (swept names and their columns, the grid, the
inputs and initial state of every point, the range checks before any solve).
``_sweep_chunks.py``: the compiled per-point solve and figures, the chunk loop and the device
layout (mesh, sharding, gathering across hosts).  ``_sweep_result.py``: ``SweepResult`` and the
column names.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import diffrax
import numpy as np

from ._inputs import Inputs
from ._model import SGCMGModel
from ._settings import SolverSettings
from ._simulate import default_solver
from ._sweep_chunks import _Config, _layout, _run_chunks
from ._sweep_points import (
    SPEED,
    _batched_inputs,  # noqa: F401  (importable from here, where tests/test_sweep.py reaches it)
    _check_points,
    _check_times,
    _grid,
    _initial_state_spec,
    _parameter_columns,
    _point_inputs,
    unit_suffix,
    value_column,
)
from ._sweep_result import FIGURE_COLUMNS, HARMONICS, STATUS_COLUMNS, SweepResult


def sweep(
    params,
    make_inputs: Callable[[float], Inputs] | Inputs | None = None,
    values=None,
    *,
    name: str = SPEED,
    ts,
    t_stable: float,
    y0="steady",
    model: SGCMGModel = SGCMGModel(),
    chunk_size: int = 64,
    progress: bool = True,
    shard: bool | None = None,
    vectorise: bool | None = None,
    **simulate_kw,
) -> SweepResult:
    """Simulate one point per value and return the table of figures (``SweepResult``).

    Figures (deg/s for the gimbal rate, N m/rad for k_phi, s for lengths) are NaN where the solve
    failed; failed points stay in the table (``ok`` False, ``result`` the solver status).

    Args:
        params: base ``SGCMGParams``.
        make_inputs: where the flywheel speed is swept, ``rpm -> Inputs`` (default
            ``Inputs.constant(rpm)``: Table 2 drive); otherwise the fixed ``Inputs`` of every point
            (default ``Inputs.constant()``, 4500 rpm).
        values: a 1-D array of values of ``name`` (shape (n,), its unit), or a dict
            ``{name1: array1, name2: array2}`` for the outer product (flattened, ``name1`` varying
            slowest; both columns in the table).
        name: ``"flywheel_speed_rpm"`` (default) or a parameter (dotted or short name, e.g.
            ``"sigma0"``: each point is ``set_params(params, {name: value})``).
        ts: output times (s), shape (m,), at least 3, strictly increasing.
        t_stable: start of the stable period (s) where the fluctuation figures are taken
            (``stable_window``); at least 3 output times must follow it.
        y0: ``"steady"`` (default: flywheel on its steady rocking orbit, ``steady_initial_state``),
            ``"rest"`` or None (everything at rest), a state vector (9,), or a function
            ``(params, inputs) -> y0``.
        model: ``SGCMGModel`` (coupled, or ``normal_model()``).
        chunk_size: points per compiled batch (default 64); bounds memory.
        progress: a tqdm bar over chunks (default on).
        shard: lay each chunk out over ``jax.devices()`` (module docstring; also multi-host).  None
            (default): shard when ``len(jax.devices()) > 1``; True/False: always/never.  The chunk
            is rounded up to a multiple of the device count when sharded (``info["chunk_size"]``,
            ``info["devices"]``).
        vectorise: ``True``: the points of a device's share of a chunk are ``vmap``-ped (lanes in
            lockstep, the batch the hardware vectorises: a GPU); ``False``: solved one after
            another (``lax.map``), each with its own adaptive steps in one fused loop (a CPU, whose
            compiled code does not vectorise across lanes).  None (default): ``False`` on a CPU
            backend, ``True`` on any other (``info["vectorise"]``).
        **simulate_kw: passed to ``simulate`` (the fields of ``SolverSettings``: rtol, atol,
            max_steps, solver, dt0, engine, tolerance_scale, ...; ``settings``; ``t0``; not
            ``throw``).  Sweep's defaults differ from ``simulate``'s: where none of ``solver``,
            ``rtol``, ``atol``, ``tolerance_scale`` and ``settings`` is given (and the steps are
            adaptive), the solver is ``diffrax.Dopri8()`` at rtol = atol = 7e-9 (no figure's error
            worse than Tsit5's at 1e-8, for less work: docs/sweeps.md); given any of them, the
            rest are ``simulate``'s (Tsit5, 1e-8).  ``engine`` defaults to ``"lean"`` where the
            solve is adaptive with sweep's default solver or ``simulate``'s, else (a ``solver``
            given, or ``settings``) to the settings' (``"diffrax"`` unless set).

    Returns:
        ``SweepResult``: one row per point in the order of the values (``table``, ``to_csv``,
        ``describe_failures``), ``info`` with the time grid, the model, the chunk size, the device
        count, and the solve's ``solver`` (class name), ``rtol``, ``atol`` and ``engine``.

    Raises:
        ValueError: bad ``ts``, ``t_stable`` or ``chunk_size`` (the message says which and how to fix it).
        TypeError: ``values`` missing, ``throw`` given, or an option ``simulate`` does not take.
    """
    if values is None:
        raise TypeError("sweep: values is required (a 1-D array, or a dict of name -> 1-D array for a grid)")
    if "throw" in simulate_kw:
        raise TypeError("sweep: throw is not an option (failed points are always kept, with ok=False)")
    if not (isinstance(chunk_size, (int, np.integer)) and chunk_size >= 1):
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    names, theta = _grid(values, name)
    simulate_kw = _solver_defaults(simulate_kw)
    settings = _resolved_settings(simulate_kw)
    ts, t_stable = _check_times(ts, t_stable)

    # Inputs, one per point (leading axis): from the speed where it is swept, else the fixed ones
    # broadcast.  theta_p keeps the parameter columns only.
    pnames, theta_p = _parameter_columns(names, theta)
    inputs, fixed = _point_inputs(make_inputs, names, theta)
    _check_points(params, pnames, theta_p, inputs, fixed)
    y0_mode, y0_fn, y0_array = _initial_state_spec(y0)

    mesh, n_dev, chunk, vectorise = _layout(shard, chunk_size, theta.shape[0], vectorise)
    cfg = _Config(
        param_names=pnames,
        y0_mode=y0_mode,
        y0_fn=y0_fn,
        model=model,
        simulate_kw=tuple(sorted(simulate_kw.items())),
        mesh=mesh,
        vectorise=vectorise,
    )
    figures = _run_chunks(theta_p, inputs, params, ts, t_stable, y0_array, cfg, chunk, progress)
    table, value_columns = _table(names, theta, figures)
    info = dict(
        t_start=float(ts[0]),
        t_end=float(ts[-1]),
        n_times=int(ts.size),
        t_stable=t_stable,
        model=repr(model),
        chunk_size=chunk,
        devices=n_dev,
        engine=settings.engine,
        solver=type(default_solver() if settings.solver is None else settings.solver).__name__,
        rtol=float(settings.rtol),
        atol=float(settings.atol),
        vectorise=vectorise,
    )
    return SweepResult(table, names, value_columns, info)


_DEFAULT_SOLVER = diffrax.Dopri8
_DEFAULT_TOLERANCE = 7e-9  # rtol = atol: no figure's error worse than Tsit5's at 1e-8 (sweep's docstring)
_SOLVER_CHOICES = ("solver", "rtol", "atol", "tolerance_scale", "settings")


def _solver_defaults(simulate_kw: dict) -> dict:
    """``simulate_kw`` with sweep's defaults filled in where the user chose nothing.

    No solver, tolerance, tolerance scale or ``settings`` given, adaptive steps: Dopri8 at rtol =
    atol = ``_DEFAULT_TOLERANCE`` (the choice: ``benchmarks/sweep_solver.py``, docs/sweeps.md).
    No ``engine`` (nor ``settings``) given, adaptive steps with sweep's default solver or none:
    ``engine="lean"``.  Anything the user passed is kept.
    """
    kw = dict(simulate_kw)
    if "settings" in kw or not kw.get("adaptive", True):
        return kw
    if all(kw.get(k) is None for k in _SOLVER_CHOICES):
        kw.update(solver=_DEFAULT_SOLVER(), rtol=_DEFAULT_TOLERANCE, atol=_DEFAULT_TOLERANCE)
        if "engine" not in kw:
            kw["engine"] = "lean"  # the module docstring: the same steps in a leaner loop
    elif "engine" not in kw and kw.get("solver") is None:
        kw["engine"] = "lean"
    return kw


def _resolved_settings(simulate_kw: dict) -> SolverSettings:
    """The ``SolverSettings`` every point's ``simulate`` runs with (``settings`` given or the default,
    the keyword options on top); raises TypeError for an option ``simulate`` does not take."""
    base = simulate_kw.get("settings")
    base = SolverSettings() if base is None else base
    fields = {f.name for f in dataclasses.fields(SolverSettings)}
    unknown = sorted(set(simulate_kw) - fields - {"settings", "t0"})
    if unknown:
        raise TypeError(
            f"sweep: unknown option(s) {', '.join(unknown)}; the options of simulate are the fields of "
            f"sgcmg_jax.SolverSettings ({', '.join(sorted(fields - {'throw'}))}) and t0"
        )
    return base.replace(**{k: v for k, v in simulate_kw.items() if k in fields})


def _table(names: tuple[str, ...], theta: np.ndarray, o: dict[str, np.ndarray]):
    """``(table, value_columns)`` of ``SweepResult``: the point index, the swept values, the status
    columns and the figures (``o``: ``_run_chunks``'s output) under their column names."""
    table: dict[str, np.ndarray] = {"point": np.arange(theta.shape[0])}
    value_columns = tuple(value_column(m) for m in names)
    for m, col in zip(names, value_columns):
        table[col] = theta[:, names.index(m)].copy()
    table["ok"] = o["ok"].astype(bool)
    table["result"] = o["result"].astype(np.int64)
    table["num_steps"] = o["num_steps"].astype(np.int64)
    table["num_rejected_steps"] = o["num_rejected_steps"].astype(np.int64)
    table["flywheel_frequency_Hz"] = o["f0"].astype(np.float64)
    table["fluctuation_amplitude_deg_s"] = o["amp"]
    table["fluctuation_std_deg_s"] = o["std"]
    for j, h in enumerate(HARMONICS):
        table[f"harmonic_{h}x_deg_s"] = o["harm"][:, j]
    table["k_phi_mean_N_m_per_rad"] = o["k_mean"]
    table["k_phi_amplitude_N_m_per_rad"] = o["k_amp"]
    table["phi_transient_length_s"] = o["tl"]
    return table, value_columns


__all__ = ["SweepResult", "sweep", "unit_suffix", "value_column", "FIGURE_COLUMNS", "STATUS_COLUMNS"]
