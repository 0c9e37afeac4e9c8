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
``throw=False``; by default with ``engine="lean"``, the same Tsit5 steps and dense output as
``diffeqsolve`` in a leaner loop, cheaper per point, every figure as close to a converged solve as
diffeqsolve's (docs/sweeps.md); pass ``engine="diffrax"`` for the reference loop) runs point after
point on a CPU (``lax.map``, each solve one fused loop with its own adaptive steps, ``_runtime.py``)
and is ``vmap``-ped elsewhere (a GPU's lanes run in lockstep, the batch its hardware vectorises);
``vectorise=`` chooses. On a CPU the vmapped lanes gain nothing from the batch (XLA's CPU code does
not vectorise across them) and every lane waits for the slowest (``benchmarks/sweep_batching.py``;
docs/performance.md). The figures are taken one point at a time (``lax.map``: a batched
least-squares call can hang jaxlib 0.10.2 on several CPU devices, see ``_run_chunk``), and the whole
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
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._inputs import Inputs, check_inputs
from ._model import SGCMGModel
from ._params import PARAMETER_UNITS, ParameterError, check_params, params_ok, resolve_name, set_params

SPEED = "flywheel_speed_rpm"
HARMONICS = (1, 2, 3)

FIGURE_COLUMNS = (
    "flywheel_frequency_Hz",
    "fluctuation_amplitude_deg_s",
    "fluctuation_std_deg_s",
    *(f"harmonic_{h}x_deg_s" for h in HARMONICS),
    "k_phi_mean_N_m_per_rad",
    "k_phi_amplitude_N_m_per_rad",
    "phi_transient_length_s",
)
STATUS_COLUMNS = ("ok", "result", "num_steps", "num_rejected_steps")


# ------------------------------------------------------------------------------------------------
# Result


def _status_message(code: int) -> str:
    try:
        return str(diffrax.RESULTS._index_to_message[int(code)]) or "successful"
    except (AttributeError, KeyError, IndexError, TypeError):  # private diffrax table; be tolerant
        return f"diffrax result code {int(code)}"


class SweepResult:
    """The figures of a sweep, one row per point, in the order of the values given.

    ``table``: column name -> numpy array (units in the names).  Columns: ``point`` (index), the
    swept values (``flywheel_speed_rpm`` or ``<dotted name>_<unit>``, e.g.
    ``friction.sigma0_N_per_rad``), ``ok``, ``result`` (diffrax status code, 0 = successful),
    ``num_steps`` and ``num_rejected_steps`` (solver steps), then the figures ``FIGURE_COLUMNS``
    (NaN where ``ok`` is False).  ``names``: the swept names (dotted for parameters);
    ``value_columns``: their columns.

    Args:
        table: column name -> numpy array, one entry per point.
        names: the swept names.
        value_columns: their columns of ``table``.
        info: what the sweep recorded (time grid, model, chunk size, devices).
    """

    def __init__(
        self,
        table: dict[str, np.ndarray],
        names: tuple[str, ...],
        value_columns: tuple[str, ...],
        info: dict[str, Any] | None = None,
    ):
        self.table = table
        self.names = names
        self.value_columns = value_columns
        self.info = dict(info or {})

    def __len__(self) -> int:
        return int(self.table["point"].shape[0])

    def __repr__(self) -> str:
        return f"SweepResult({len(self)} points over {', '.join(self.names)}; {self.failed.size} failed)"

    @property
    def ok(self) -> np.ndarray:
        return self.table["ok"]

    @property
    def failed(self) -> np.ndarray:
        """Indices of the points whose solve failed (kept in the table with NaN figures)."""
        return np.flatnonzero(~self.table["ok"])

    def message(self, i: int) -> str:
        """Why point ``i`` failed (or ``"successful"``)."""
        if bool(self.table["ok"][i]):
            return "successful"
        code = int(self.table["result"][i])
        if code == 0:
            return "the state became non-finite (NaN/inf) or the parameters are out of range"
        return _status_message(code)

    def point_values(self, i: int) -> dict[str, float]:
        return {c: float(self.table[c][i]) for c in self.value_columns}

    def describe_failures(self, limit: int = 20) -> str:
        """One line per failed point (at most ``limit``), or an empty string."""
        idx = self.failed
        if idx.size == 0:
            return ""
        lines = [f"{idx.size} of {len(self)} points failed:"]
        for i in idx[:limit]:
            vals = ", ".join(f"{k}={v:.6g}" for k, v in self.point_values(int(i)).items())
            lines.append(f"  point {int(i)} ({vals}): result {int(self.table['result'][i])}: {self.message(int(i))}")
        if idx.size > limit:
            lines.append(f"  ... and {idx.size - limit} more (see the ok/result columns)")
        return "\n".join(lines)

    def to_csv(self, path) -> None:
        """Write the table as CSV (header with units; ok as 0/1; floats round-trip), atomically."""
        from ._io import atomic_write_text

        names = list(self.table)
        cols = []
        for n in names:
            a = np.asarray(self.table[n])
            if a.dtype == bool or np.issubdtype(a.dtype, np.integer):
                cols.append([str(int(v)) for v in a])
            else:
                cols.append([repr(float(v)) if np.isfinite(v) else str(float(v)) for v in a])
        buf = io.StringIO()
        buf.write(",".join(names) + "\n")
        for row in zip(*cols):
            buf.write(",".join(row) + "\n")
        atomic_write_text(path, buf.getvalue())

    def to_dataframe(self):
        try:
            import pandas as pd  # pyright: ignore[reportMissingImports]  (optional)
        except ImportError:
            raise ImportError(
                "SweepResult.to_dataframe/to_parquet need pandas (and pyarrow for parquet): "
                "pip install pandas pyarrow; or use SweepResult.to_csv / .table"
            ) from None
        return pd.DataFrame({k: np.asarray(v) for k, v in self.table.items()})

    def to_parquet(self, path) -> None:
        """Write the table as Parquet (atomically); needs pandas and pyarrow."""
        try:
            import pandas  # noqa: F401  # pyright: ignore[reportMissingImports]
            import pyarrow  # noqa: F401  # pyright: ignore[reportMissingImports]
        except ImportError:
            raise ImportError(
                "SweepResult.to_parquet needs pandas and pyarrow, which are not installed: "
                "pip install pandas pyarrow; or use SweepResult.to_csv"
            ) from None
        from ._io import atomic_write_bytes

        buf = io.BytesIO()
        self.to_dataframe().to_parquet(buf, engine="pyarrow", index=False)
        atomic_write_bytes(path, buf.getvalue())


# ------------------------------------------------------------------------------------------------
# Names, units and the grid of points


def unit_suffix(unit: str) -> str:
    """Column-name form of a unit: ``N/rad`` -> ``N_per_rad``, ``rad/s`` -> ``rad_s``,
    ``kg m^2`` -> ``kg_m2``, ``1`` -> ``""``."""
    unit = unit.strip()
    if unit in ("", "1"):
        return ""
    num, _, den = unit.partition("/")
    num = "_".join(num.replace("^", "").split())
    if not den:
        return num
    den = "_".join(den.replace("^", "").split())
    if num == "1":
        return f"per_{den}"
    return f"{num}_{den}" if den == "s" else f"{num}_per_{den}"


def value_column(name: str) -> str:
    """Table column of a swept name: ``flywheel_speed_rpm`` or ``<dotted>_<unit>``."""
    if name == SPEED:
        return SPEED
    suffix = unit_suffix(PARAMETER_UNITS[name])
    return f"{name}_{suffix}" if suffix else name


def _resolve(name: str) -> str:
    if name == SPEED:
        return SPEED
    try:
        return resolve_name(name)
    except KeyError as exc:
        raise type(exc)(f"{exc.args[0]}; or {SPEED!r} for the flywheel speed") from None


def _grid(values, name: str) -> tuple[tuple[str, ...], np.ndarray]:
    """(resolved names, points (n, k)) from a 1-D array or a dict of 1-D arrays (outer product,
    the first name varying slowest)."""
    if isinstance(values, Mapping):
        if not values:
            raise ValueError("values: an empty dict; give {name: 1-D array, ...}")
        names = tuple(_resolve(str(k)) for k in values)
        axes = [np.asarray(v, dtype=np.float64) for v in values.values()]
    else:
        names = (_resolve(name),)
        axes = [np.asarray(values, dtype=np.float64)]
    if len(set(names)) != len(names):
        raise ValueError(f"values: names {list(values)} name the same quantity twice")
    for n, a in zip(names, axes):
        if a.ndim != 1 or a.size == 0:
            raise ValueError(f"values of {n}: expected a non-empty 1-D array, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"values of {n}: contain NaN/inf")
    mesh = np.meshgrid(*axes, indexing="ij")
    return names, np.stack([m.ravel() for m in mesh], axis=1)


# ------------------------------------------------------------------------------------------------
# The per-point function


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


# ------------------------------------------------------------------------------------------------
# Host side: validation, chunks, devices


def _slice_tree(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i] if np.ndim(x) > 0 else x, tree)


def _batched_inputs(make_inputs, speeds: np.ndarray):
    """Inputs for every speed, stacked on a leading axis (numpy leaves)."""
    try:
        batched = jax.vmap(make_inputs)(jnp.asarray(speeds))
        if not isinstance(batched, Inputs):
            raise TypeError(f"make_inputs must return sgcmg_jax.Inputs, got {type(batched).__name__}")
        return jax.tree_util.tree_map(np.asarray, batched)
    except (
        jax.errors.ConcretizationTypeError,
        jax.errors.TracerArrayConversionError,
        jax.errors.TracerBoolConversionError,
        jax.errors.TracerIntegerConversionError,
    ):
        # make_inputs is not traceable: call it point by point and stack.
        each = [jax.tree_util.tree_map(np.asarray, make_inputs(float(v))) for v in speeds]
        return jax.tree_util.tree_map(lambda *xs: np.stack(xs), *each)


def _check_points(params, pnames, theta, inputs, inputs_fixed):
    """Reject out-of-range parameter values and implausible inputs before any solve."""
    cols = {n: theta[:, j] for j, n in enumerate(pnames)}
    batched_params = set_params(params, cols) if pnames else params
    try:
        check_params(batched_params)
    except ParameterError:
        bad = []
        for i in range(theta.shape[0]):
            try:
                check_params(set_params(params, {n: float(c[i]) for n, c in cols.items()}))
            except ParameterError as exc:
                vals = ", ".join(f"{n}={float(c[i]):.6g}" for n, c in cols.items())
                bad.append(f"sweep point {i} ({vals}): {exc}")
                if len(bad) >= 5:
                    break
        raise ParameterError("\n".join(bad)) from None
    if inputs_fixed is not None and not any(n.startswith("usm.") for n in pnames):
        check_inputs(inputs_fixed, params)
        return
    np_params = jax.tree_util.tree_map(np.asarray, batched_params)
    for i in range(theta.shape[0]):
        try:
            check_inputs(_slice_tree(inputs, i), _slice_tree(np_params, i))
        except ValueError as exc:
            speed = np.asarray(inputs.flywheel_speed_rpm.values)[i]
            vals = ", ".join([f"{SPEED}={speed.ravel()[0]:.6g}"] + [f"{n}={float(c[i]):.6g}" for n, c in cols.items()])
            raise type(exc)(f"sweep point {i} ({vals}): {exc}") from None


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
        **simulate_kw: passed to ``simulate`` (rtol, atol, max_steps, solver, dt0, engine,
            tolerance_scale, ...; not ``throw``).  ``engine`` defaults to ``"lean"`` where the solve
            is adaptive with the default solver, else to ``simulate``'s ``"diffrax"``.

    Returns:
        ``SweepResult``: one row per point in the order of the values (``table``, ``to_csv``,
        ``describe_failures``), ``info`` with the time grid, the model, the chunk size and the device
        count.

    Raises:
        ValueError: bad ``ts``, ``t_stable`` or ``chunk_size`` (the message says which and how to fix it).
        TypeError: ``values`` missing, or ``throw`` given.
    """
    if values is None:
        raise TypeError("sweep: values is required (a 1-D array, or a dict of name -> 1-D array for a grid)")
    if "throw" in simulate_kw:
        raise TypeError("sweep: throw is not an option (failed points are always kept, with ok=False)")
    if not (isinstance(chunk_size, (int, np.integer)) and chunk_size >= 1):
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    names, theta = _grid(values, name)
    n = theta.shape[0]
    if "engine" not in simulate_kw and simulate_kw.get("adaptive", True) and simulate_kw.get("solver") is None:
        simulate_kw = dict(simulate_kw, engine="lean")  # the module docstring: same steps, leaner loop

    ts = np.asarray(ts, dtype=np.float64)
    if ts.ndim != 1 or ts.size < 3 or not np.all(np.isfinite(ts)) or not np.all(np.diff(ts) > 0):
        raise ValueError("ts must be a finite, strictly increasing 1-D array of at least 3 output times")
    t_stable = float(t_stable)
    if np.count_nonzero(ts >= t_stable) < 3:
        raise ValueError(
            f"t_stable={t_stable:g} s leaves fewer than 3 output times in the stable period "
            f"(ts ends at {ts[-1]:g} s). Fix: lower t_stable or lengthen ts."
        )

    # Inputs, one per point (leading axis): from the speed where it is swept, else the fixed ones
    # broadcast.  theta keeps the parameter columns only.
    pcols = [j for j, m in enumerate(names) if m != SPEED]
    pnames = tuple(names[j] for j in pcols)
    theta_p = theta[:, pcols]
    if SPEED in names:
        if isinstance(make_inputs, Inputs):
            raise TypeError("sweep over flywheel_speed_rpm: make_inputs must be a function rpm -> Inputs")
        fn = make_inputs if make_inputs is not None else (lambda rpm: Inputs.constant(rpm))
        inputs = _batched_inputs(fn, theta[:, names.index(SPEED)])
        fixed = None
    else:
        if make_inputs is None:
            fixed = Inputs.constant()
        elif isinstance(make_inputs, Inputs):
            fixed = make_inputs
        else:
            raise TypeError(
                "sweep over a parameter: make_inputs must be the fixed sgcmg_jax.Inputs of every point "
                "(or None for Inputs.constant()); a function of the value is only used for flywheel_speed_rpm"
            )
        inputs = jax.tree_util.tree_map(lambda x: np.broadcast_to(np.asarray(x), (n, *np.shape(x))), fixed)
    _check_points(params, pnames, theta_p, inputs, fixed)

    if isinstance(y0, str) and y0 in ("steady", "rest"):
        y0_mode, y0_fn, y0_array = y0, None, None
    elif y0 is None:
        y0_mode, y0_fn, y0_array = "rest", None, None
    elif callable(y0):
        y0_mode, y0_fn, y0_array = "callable", y0, None
    else:
        y0_mode, y0_fn = "array", None
        y0_array = jnp.asarray(y0, jnp.float64)
        if y0_array.shape != (9,):
            raise ValueError(f"y0 must be 'steady', 'rest', a state vector of shape (9,) or a function; got {y0!r}")

    if shard is None:
        shard = len(jax.devices()) > 1  # several devices: use them all (module docstring)
    mesh = _mesh() if shard else None
    n_dev = len(jax.devices()) if shard else 1
    chunk = min(int(chunk_size), n)
    chunk = int(math.ceil(chunk / n_dev) * n_dev)
    if vectorise is None:
        vectorise = jax.default_backend() != "cpu"
    cfg = _Config(
        param_names=pnames,
        y0_mode=y0_mode,
        y0_fn=y0_fn,
        model=model,
        simulate_kw=tuple(sorted(simulate_kw.items())),
        mesh=mesh,
        vectorise=bool(vectorise),
    )

    from tqdm.auto import tqdm

    ts_dev, t_stable_dev = jnp.asarray(ts), jnp.asarray(t_stable, jnp.float64)
    n_chunks = int(math.ceil(n / chunk))
    parts: list[dict[str, np.ndarray]] = []
    with tqdm(total=n_chunks, desc="sweep", unit="chunk", disable=not progress, leave=False) as bar:
        for c in range(n_chunks):
            start = c * chunk
            idx = np.minimum(np.arange(start, start + chunk), n - 1)  # pad with the last point
            th = theta_p[idx]
            inp = jax.tree_util.tree_map(lambda x: np.ascontiguousarray(x[idx]), inputs)
            if mesh is not None:
                th = _put(th, mesh)
                inp = jax.tree_util.tree_map(lambda x: _put(x, mesh), inp)
            out = _to_host(_run_chunk(th, inp, params, ts_dev, t_stable_dev, y0_array, cfg))
            keep = min(chunk, n - start)
            parts.append({k: v[:keep] for k, v in out.items()})
            bar.update(1)
    o = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    table: dict[str, np.ndarray] = {"point": np.arange(n)}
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
    info = dict(
        t_start=float(ts[0]),
        t_end=float(ts[-1]),
        n_times=int(ts.size),
        t_stable=t_stable,
        model=repr(model),
        chunk_size=chunk,
        devices=n_dev,
        engine=simulate_kw.get("engine", "diffrax"),
        vectorise=bool(vectorise),
    )
    return SweepResult(table, names, value_columns, info)


__all__ = ["SweepResult", "sweep", "unit_suffix", "value_column", "FIGURE_COLUMNS", "STATUS_COLUMNS"]
