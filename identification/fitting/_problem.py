"""The residual function of a fit: logs + free parameters + base parameters + a model plug-in.

The fit works in the unconstrained space of ``_transform.ParameterTransform``.  The model plug-in
(``identification.models``) simulates each log's measured channels; residuals are their misfits
(samples or sample-to-sample increments), each channel in its own residual unit, with a channel's
offset profiled out where the plug-in asks (the gimbal's encoder offset: its least-squares value is
the mean misfit) and per-log nuisances fitted (the gimbal's flywheel phase).  Logs whose inputs
share a structure form a group run in one program (``_over_logs``: on a CPU one after another, each
solve a fused loop; elsewhere ``jax.vmap``).

Compiled once per process, not once per fit: the programs (``_primal``, ``_value_and_jac``, the
optimisers' steps) are module-level functions of a ``_Core``, whose arrays (the logs' data, the base
parameters, the residual units, the residual kind) are traced arguments and whose static half
(``_Spec``: the model plug-in, the free names and bounds, the solver settings, the logs' grouping)
compares by value.  A second fit of logs of the same shapes, whatever their values, from any start,
and either stage of the gimbal's homotopy, runs the programs the first one compiled: the residual
kind is a traced flag, the increments padded with a leading zero to the levels' length.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import sgcmg_jax as sj

from .._errors import FitSpecError
from .._options import FitOptions
from ..models import FitModel, LogData, model_for_logs
from ._transform import ParameterTransform

KINDS = ("levels", "increments")


def _plan(datas: Sequence[LogData], groups: list[list[int]], n_dev: int) -> list[list[tuple[int, list[int]]]]:
    """Logs dealt over ``n_dev`` devices, longest first onto the least-loaded device (a log's cost:
    its simulated duration; a device that already has a log of the same group takes a tie, since
    its logs of one group run as one vmap).  Per device: (group index, member positions) pairs."""
    where = {i: (gi, k) for gi, g in enumerate(groups) for k, i in enumerate(g)}
    load = [0.0] * n_dev
    share: list[dict[int, list[int]]] = [{} for _ in range(n_dev)]
    for i in sorted(range(len(datas)), key=lambda i: -float(datas[i].ts[-1] - datas[i].ts[0])):
        gi, k = where[i]
        d = min(range(n_dev), key=lambda d: (load[d], gi not in share[d]))
        load[d] += float(datas[i].ts[-1] - datas[i].ts[0])
        share[d].setdefault(gi, []).append(k)
    return [sorted(sh.items()) for sh in share]


def _group(datas: Sequence[LogData]) -> list[list[int]]:
    """Indices of logs whose inputs (and lengths) share one PyTree structure: they can be vmapped."""
    groups: dict[tuple, list[int]] = {}
    for i, d in enumerate(datas):
        leaves, tdef = jax.tree_util.tree_flatten(d.inputs)
        key = (tdef, tuple(np.shape(x) for x in leaves), d.ts.size)
        groups.setdefault(key, []).append(i)
    return list(groups.values())


def _value_key(obj) -> tuple:
    """A hashable value of a plain object's settings: its class and the reprs of its attributes
    (floats repr exactly; an array by its bytes, since its repr may elide)."""
    items = []
    for k, v in sorted(vars(obj).items()):
        if isinstance(v, (np.ndarray, jax.Array)):
            a = np.asarray(v)
            items.append((k, a.dtype.str, a.shape, a.tobytes()))
        else:
            items.append((k, repr(v)))
    return (type(obj).__module__, type(obj).__qualname__, tuple(items))


class _Spec:
    """The static half of a problem: what shapes its programs, compared by value, so that a new
    ``Problem`` of equal settings finds the programs an earlier one compiled (its objects are used
    when tracing; an equal key guarantees equal programs)."""

    def __init__(self, model, transform, options, channels, groups, shares, mesh, forward, n_phys, n_logs, n_nuis):
        self.model, self.transform, self.options = model, transform, options
        self.channels, self.groups, self.shares, self.mesh = channels, groups, shares, mesh
        self.forward, self.n_phys, self.n_logs, self.n_nuis = forward, n_phys, n_logs, n_nuis
        # which names are bounded or scaled, not the values: those ride in the core (a fit's
        # default box is set by its start, which must not make a new program)
        tkey = (
            tuple(transform.names),
            tuple(sorted(transform.bounds)),
            tuple(sorted(transform.scales)),
            tuple(sorted(transform.ratios.items())),
        )
        self._key = (
            _value_key(model),
            tkey,
            options,
            tuple(channels),
            tuple(tuple(g) for g in groups),
            None if shares is None else tuple(tuple((gi, tuple(m)) for gi, m in sh) for sh in shares),
            mesh,
            forward,
        )

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, _Spec) and self._key == other._key


class _Core(eqx.Module):
    """A problem as JAX sees it: the static ``spec`` and the traced data.

    base: the parameters of everything not free (float leaves as arrays).  stacked: per group of
    logs, (inputs, ts, targets, init) stacked along a leading axis.  scales: channel -> residual
    unit.  increments: True for sample-to-sample increments (padded with a leading zero per
    channel, so that the residual vector has the levels' length), False for the levels.
    """

    spec: _Spec = eqx.field(static=True)
    base: Any
    stacked: tuple
    scales: dict
    increments: jax.Array
    bounds: dict  # the transform's {name: (lo, hi)}, traced
    signed_scales: dict  # the transform's {name: typical magnitude} of signed names, traced

    @property
    def transform(self):
        """The problem's ``ParameterTransform`` with its bounds and scales the traced ones."""
        tr = copy.copy(self.spec.transform)
        tr.bounds, tr.scales = self.bounds, self.signed_scales
        return tr

    # -- one log -----------------------------------------------------------------------------
    def one(self, params, inputs, ts, targets, init, nuis):
        """One log's (residuals, solve ok)."""
        r, (_, ok) = self.one_with_predictions(params, inputs, ts, targets, init, nuis)
        return r, ok

    def one_with_predictions(self, params, inputs, ts, targets, init, nuis):
        """One log's (residuals, (predictions, solve ok))."""
        s = self.spec
        pred, ok = s.model.predict(params, inputs, ts, init, nuis, options=s.options, forward=s.forward)
        return self.residuals_of(pred, targets, ok), (pred, ok)

    def residuals_of(self, pred, targets, ok):
        """One log's residual vector from its predictions (both kinds computed, the traced flag
        picks one: the cost is a subtraction, the saving a program)."""
        rs = []
        for c, profile in self.spec.channels:
            level = pred[c] - targets[c]
            if profile:
                level = level - jnp.mean(level)  # e.g. the encoder offset, profiled out
            inc = jnp.concatenate([jnp.zeros(1, level.dtype), jnp.diff(pred[c]) - jnp.diff(targets[c])])
            r = jnp.where(self.increments, inc, level)
            # a failed solve is a huge misfit, not a NaN
            rs.append(jnp.where(ok, r / self.scales[c], self.spec.model.failed_residual))
        return jnp.concatenate(rs)

    # -- all logs ----------------------------------------------------------------------------
    def nuis(self, flat):
        return jnp.reshape(flat, (self.spec.n_logs, self.spec.n_nuis))

    def per_group(self, fn, nuis):
        if self.spec.mesh is not None:
            return self.per_device(fn, nuis)
        out: list[Any] = [None] * self.spec.n_logs
        for g, (inp, ts, tg, init) in zip(self.spec.groups, self.stacked):
            r = _over_logs(fn, inp, ts, tg, init, nuis[jnp.asarray(g)])
            for k, idx in enumerate(g):
                out[idx] = jax.tree_util.tree_map(lambda x, k=k: x[k], r)
        return out

    def per_device(self, fn, nuis):
        """``per_group`` with each device running its share of the logs (``_plan``): under
        ``shard_map`` a device's index selects its branch of a ``lax.switch``, the branches'
        outputs flattened and padded to one length, then unpacked per log."""
        from jax.sharding import PartitionSpec as P

        shares, groups = self.spec.shares, self.spec.groups

        def share_out(d):
            outs = []
            for gi, members in shares[d]:
                sel = jnp.asarray(members)
                inp, ts, tg, init = jax.tree_util.tree_map(lambda x, sel=sel: x[sel], self.stacked[gi])
                idx = jnp.asarray([groups[gi][k] for k in members])
                outs.append(_over_logs(fn, inp, ts, tg, init, nuis[idx]))
            return outs

        shapes = [jax.eval_shape(lambda d=d: share_out(d)) for d in range(len(shares))]
        length = max(sum(x.size for x in jax.tree_util.tree_leaves(sh)) for sh in shapes)

        def flat(d):
            leaves = [jnp.ravel(x) for x in jax.tree_util.tree_leaves(share_out(d))]
            v = jnp.concatenate(leaves) if leaves else jnp.zeros(0)
            return jnp.pad(v, (0, length - v.size))

        def by_index(i):
            return jax.lax.switch(i, [lambda d=d: flat(d) for d in range(len(shares))])

        # every traced value the branches close over (parameters, nuisances, the logs' data)
        # enters shard_map as an explicit, replicated argument: a closed-over array that carries a
        # sharding of this mesh from an earlier sharded result cannot be indexed inside the manual
        # region
        converted, consts = jax.closure_convert(by_index, jnp.int32(0))

        def body(*c):
            return converted(jax.lax.axis_index("logs"), *c)[None]

        rows = jax.shard_map(
            body, mesh=self.spec.mesh, in_specs=tuple(P() for _ in consts), out_specs=P("logs"), check_vma=False
        )(*consts)
        out: list[Any] = [None] * self.spec.n_logs
        for d, sh in enumerate(shapes):
            leaves, tdef = jax.tree_util.tree_flatten(sh)
            offs = np.cumsum([0] + [x.size for x in leaves])
            per = jax.tree_util.tree_unflatten(
                tdef, [rows[d, offs[j] : offs[j + 1]].reshape(x.shape).astype(x.dtype) for j, x in enumerate(leaves)]
            )
            for (gi, members), r in zip(shares[d], per):
                for k_local, k in enumerate(members):
                    out[groups[gi][k]] = jax.tree_util.tree_map(lambda x, k_local=k_local: x[k_local], r)
        return out

    def params_u(self, u):
        return self.transform.apply(u[: self.spec.n_phys], self.base)

    def residuals_params(self, params, nuis_flat):
        out = self.per_group(lambda i, t, y, w, n: self.one(params, i, t, y, w, n)[0], self.nuis(nuis_flat))
        return jnp.concatenate(out)

    def residuals_u(self, u):
        return self.residuals_params(self.params_u(u), u[self.spec.n_phys :])

    def primal(self, u):
        """(residuals, per log (predictions, ok)): one solve of every log serves both."""
        params = self.params_u(u)
        res = self.per_group(
            lambda i, t, y, w, n: self.one_with_predictions(params, i, t, y, w, n), self.nuis(u[self.spec.n_phys :])
        )
        return jnp.concatenate([r for r, _ in res]), [p for _, p in res]

    def value_and_jac_u(self, u):
        """Residuals and their Jacobian in u, exploiting its block structure: each log depends on
        the shared parameters and on its own nuisances only, so each log needs p + k tangents, not
        p + k (number of logs)."""
        p, k = self.spec.n_phys, self.spec.n_nuis
        u_phys, nuis = u[:p], self.nuis(u[p:])

        tr = self.transform

        def one(up, nu, i, t, y, w):
            r, _ = self.one(tr.apply(up, self.base), i, t, y, w, nu)
            return r, r

        jac_one = jax.jacfwd(one, argnums=(0, 1), has_aux=True)
        res = self.per_group(lambda i, t, y, w, n: jac_one(u_phys, n, i, t, y, w), nuis)
        r = jnp.concatenate([x[1] for x in res])
        shared = jnp.concatenate([x[0][0] for x in res], axis=0)
        if k == 0:
            return r, shared
        block = jax.scipy.linalg.block_diag(*[x[0][1] for x in res])
        return r, jnp.concatenate([shared, block], axis=1)

    def residuals_x(self, x):
        """Residuals as a function of the physical values (reverse-mode users; the covariance takes
        ``Problem.value_and_jac_x``)."""
        s = self.spec
        params = s.model.set_params(self.base, {n: x[i] for i, n in enumerate(s.transform.names)})
        return self.residuals_params(params, x[s.n_phys :])


def _over_logs(fn, *args):
    """``fn`` over the logs of a group (the leading axis of every argument).  On a CPU one log after
    another (``lax.map``): each solve is then one fused loop (``sgcmg_jax/_runtime.py``), where XLA
    leaves a vmapped solve's loop unfused (its lanes in lockstep, kernel by kernel).  Elsewhere
    ``vmap`` (a GPU runs the lanes side by side)."""
    if jax.default_backend() == "cpu":
        return jax.lax.map(lambda a: fn(*a), args)
    return jax.vmap(fn)(*args)


# The programs, one per process for every problem of equal settings and shapes.
@eqx.filter_jit
def _primal(core: _Core, u):
    return core.primal(u)


@eqx.filter_jit
def _value_and_jac(core: _Core, u):
    return core.value_and_jac_u(u)


@eqx.filter_jit
def _residuals_x(core: _Core, x):
    return core.residuals_x(x)


@eqx.filter_custom_jvp
def _lm_residuals(u, core):
    return core.residuals_u(u)


@_lm_residuals.def_jvp
def _lm_residuals_jvp(primals, tangents):
    # Levenberg-Marquardt linearises the residuals (jax.linearize); through diffrax's while loop
    # that would re-run the solve once per Jacobian column.  The whole Jacobian comes from one
    # batched forward-mode pass instead (jacfwd), and the linear map is a matrix product.
    (u, core), (du, _) = primals, tangents
    r, jac = core.value_and_jac_u(u)
    return r, jac @ du


def lm_residuals(u, args):
    """The function optimistix's Levenberg-Marquardt minimises: args = (core, normaliser); one
    function object for every problem, so that its compiled step is reused across stages and fits."""
    core, a = args
    return _lm_residuals(u, core) * a, None


def _as_arrays(tree):
    # float leaves traced, so that a new base of equal structure reuses the programs
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x) if isinstance(x, (float, np.floating)) else x, tree)


class Problem:
    """Logs + free parameters + base parameters + a model plug-in: the residual function of the fit.

    Args:
        logs: the loaded logs (at least one).
        free: the free parameter names.
        base: parameters for everything not free (the plug-in's parameter PyTree).
        bounds: {name: (lo, hi)} search bounds, SI units (default none).
        options: ``FitOptions`` (default ``FitOptions()``).
        kind: "levels" (the samples; default) or "increments" (sample-to-sample differences, with a
            leading zero per channel and log: every kind's residual vector has the same length).
        forward: forward-mode sensitivities (Gauss-Newton Jacobians; default True); False: reverse mode
            (the gradient-based optax path).
        model: a ``identification.models.FitModel`` (default: the plug-in the logs call for).
        scales: typical magnitudes of signed parameters.

    Raises:
        FitSpecError: an unknown residual kind, no logs, or a specification the plug-in or the
            ``ParameterTransform`` rejects.
    """

    def __init__(
        self,
        logs: Sequence,
        free: Sequence[str],
        base,
        bounds: Mapping[str, tuple[float, float]] | None = None,
        options: FitOptions | None = None,
        kind: str = "levels",
        forward: bool = True,
        *,
        model: FitModel | None = None,
        scales: Mapping[str, float] | None = None,
    ):
        # forward: forward-mode sensitivities (Gauss-Newton Jacobians); False: reverse mode (the
        # gradient-based optax path), since diffrax's ForwardMode adjoint cannot be reversed.
        self.forward = forward
        if kind not in KINDS:
            raise FitSpecError(f"residual kind {kind!r}: use one of {KINDS}")
        self.kind = kind
        if not logs:
            raise FitSpecError("no logs given: pass at least one log file")
        self.model = model_for_logs(logs) if model is None else model
        self.options = options or FitOptions()
        self.model.check_options(self.options)
        self.transform = ParameterTransform(free, bounds, space=self.model, scales=scales)
        self.base = self.model.check_params(base)
        # a LogData is taken as prepared (a planned experiment: identification.fitting._information)
        self.datas = [lg if isinstance(lg, LogData) else self.model.prepare(lg, self.options) for lg in logs]
        for d in self.datas:
            self.model.check_data(d, base)
        # drive signals padded to common knot counts (each the same function of time), so that logs
        # differing only in their number of steps share one program: fewer loops to compile
        padded = sj.stackable_inputs([d.inputs for d in self.datas])
        self.datas = [dataclasses.replace(d, inputs=x) for d, x in zip(self.datas, padded)]
        self.channels = self.model.channels(kind)
        # one residual unit per channel across logs (the finest), so that one variance serves all
        self.scales = {c: float(min(d.scales[c] for d in self.datas)) for c, _ in self.channels}
        self.scale = self.scales[self.channels[0][0]]
        self.groups = _group(self.datas)
        # the logs dealt over the devices (FitOptions.devices): each device integrates its own share
        # with its own adaptive loops, concurrently (one device runs a program's loops one after
        # another); forward mode only, the path the Jacobians take
        n_avail = len(jax.devices())
        if self.options.devices is not None and self.options.devices > n_avail:
            raise FitSpecError(
                f"FitOptions.devices = {self.options.devices}, but jax sees {n_avail} device(s). Fix: "
                "devices=None (all), or on a CPU give jax more before its first use: "
                f'jax.config.update("jax_num_cpu_devices", {self.options.devices}) (or XLA_FLAGS='
                f"--xla_force_host_platform_device_count={self.options.devices})"
            )
        n_dev = min(n_avail if self.options.devices is None else self.options.devices, len(self.datas))
        mesh, shares = None, None
        if forward and n_dev > 1:
            from jax.sharding import Mesh

            mesh = Mesh(np.asarray(jax.devices()[:n_dev]), ("logs",))
            shares = _plan(self.datas, self.groups, n_dev)
        self._mesh, self._shares = mesh, shares
        self.n_phys = len(self.transform.names)
        self.n_logs = len(self.datas)
        self.n_nuis = self.model.n_nuisance
        # rows per log (an increments vector carries one padding zero per channel: n_pad)
        self.n_per_log = [len(self.channels) * d.ts.size for d in self.datas]
        self.n_pad = len(self.channels) * self.n_logs if kind == "increments" else 0
        self.n_residuals = sum(self.n_per_log)
        self.n_profiled = sum(1 for _, prof in self.channels if prof and kind == "levels")
        # residual degrees of freedom: the data less the free parameters and nuisances, less one
        # per profiled offset and log (an increments vector's padding zeros are no data)
        n_free = self.n_phys + self.n_logs * self.n_nuis
        self.dof = max(self.n_residuals - self.n_pad - n_free - self.n_logs * self.n_profiled, 1)
        stacked = []
        for g in self.groups:
            stack = lambda *xs: jnp.stack(xs)  # noqa: E731
            inp = jax.tree_util.tree_map(stack, *[self.datas[i].inputs for i in g])
            ts = jnp.asarray(np.stack([self.datas[i].ts for i in g]))
            tg = {c: jnp.asarray(np.stack([self.datas[i].targets[c] for i in g])) for c, _ in self.channels}
            init = jnp.asarray(np.stack([self.datas[i].init for i in g]))
            stacked.append((inp, ts, tg, init))
        spec = _Spec(
            self.model,
            self.transform,
            self.options,
            self.channels,
            self.groups,
            shares,
            mesh,
            forward,
            self.n_phys,
            self.n_logs,
            self.n_nuis,
        )
        self.core = _Core(
            spec,
            _as_arrays(self.base),
            tuple(stacked),
            {c: jnp.asarray(v) for c, v in self.scales.items()},
            jnp.asarray(kind == "increments"),
            {n: (jnp.asarray(lo), jnp.asarray(hi)) for n, (lo, hi) in self.transform.bounds.items()},
            {n: jnp.asarray(v) for n, v in self.transform.scales.items()},
        )
        # Multiplies the residuals in the optimiser only: set so that the start cost is O(1), which
        # makes Levenberg-Marquardt's initial damping (lambda = 1) meaningful.
        self.normaliser = 1.0
        self.lm_fn_aux = lm_residuals
        self._jac_cache: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None

    def lm_args(self):
        """The argument of ``lm_fn_aux``: (the traced problem, the normaliser)."""
        return (self.core, jnp.asarray(self.normaliser))

    # -- model evaluation (traced: for use inside other programs) ---------------------------
    def log_residuals(self, params, inputs, ts, targets, init, nuis):
        """One log's (residuals, ok flag) at the parameter PyTree ``params``, its ``inputs``,
        sample times ``ts``, channel -> ``targets``, initial state ``init`` and nuisances ``nuis``,
        in residual units, of this problem's kind and channels (offsets profiled out where the
        plug-in asks).  Traced: for use inside other programs (jacfwd, vmap)."""
        return self.core.one(params, inputs, ts, targets, init, nuis)

    def _residuals_u(self, u):
        return self.core.residuals_u(u)

    def _value_and_jac_u(self, u):
        return self.core.value_and_jac_u(u)

    def _residuals_x(self, x):
        return self.core.residuals_x(x)

    # -- compiled evaluations ---------------------------------------------------------------
    def residuals_u(self, u):
        """The residual vector at u (compiled; traced where called inside a program)."""
        return _primal(self.core, u)[0]

    def evaluate(self, u) -> tuple[jax.Array, list]:
        """(the residual vector, per log (channel -> prediction, ok flag)) at u, one compiled
        evaluation (``residuals_u``'s)."""
        return _primal(self.core, jnp.asarray(u))

    def residuals_x(self, x):
        """The residual vector at the physical values x (then nuisances)."""
        return _residuals_x(self.core, x)

    def value_and_jac_u(self, u) -> tuple[np.ndarray, np.ndarray]:
        """(residuals, d residuals / d u) at u, by the fitter's one-pass forward-mode Jacobian;
        the last point asked for is remembered (the covariance and the bound ask for the same)."""
        u = np.asarray(u, np.float64)
        if self._jac_cache is not None and np.array_equal(self._jac_cache[0], u):
            return self._jac_cache[1]
        r, jac = _value_and_jac(self.core, jnp.asarray(u))
        out = (np.asarray(r), np.asarray(jac))
        self._jac_cache = (u.copy(), out)
        return out

    def remember_jacobian(self, u, r, jac) -> None:
        """Store a Jacobian already computed at u (the optimiser's last one)."""
        self._jac_cache = (np.asarray(u, np.float64).copy(), (np.asarray(r), np.asarray(jac)))

    def x_of_u(self, u) -> np.ndarray:
        """Physical values of the free parameters, then the nuisances, at u."""
        x_phys = self.transform.to_physical(jnp.asarray(u[: self.n_phys]), self.base)
        return np.concatenate([[float(x_phys[n]) for n in self.transform.names], np.asarray(u[self.n_phys :])])

    def value_and_jac_x(self, u) -> tuple[np.ndarray, np.ndarray]:
        """(residuals, d residuals / d x) at u, x the physical values then the nuisances: the
        Jacobian in u chained through the transform (dx/du is a small matrix; no new solve)."""
        r, jac_u = self.value_and_jac_u(u)
        up = jnp.asarray(np.asarray(u, np.float64)[: self.n_phys])

        def phys(v):
            x = self.transform.to_physical(v, self.base)
            return jnp.stack([x[n] for n in self.transform.names])

        dx_du = np.asarray(jax.jacfwd(phys)(up))
        jac_x = jac_u.copy()
        jac_x[:, : self.n_phys] = np.linalg.solve(dx_du.T, jac_u[:, : self.n_phys].T).T
        return r, jac_x

    def cost(self, u) -> float:
        r = self.residuals_u(jnp.asarray(u))
        return 0.5 * float(jnp.sum(r**2))

    def initial_nuisance(self, u_phys) -> np.ndarray:
        """Start values of the per-log nuisances: a coarse grid, log by log (the fit refines them),
        where the model offers one; zeros otherwise."""
        grid = self.model.nuisance_grid()
        if self.n_nuis == 0:
            return np.zeros(0)
        if grid is None or self.n_nuis != 1:
            return np.zeros(self.n_logs * self.n_nuis)
        costs = np.full((self.n_logs, grid.size), np.inf)
        offs = np.cumsum([0] + self.n_per_log)
        for j, ph in enumerate(grid):
            r = np.asarray(self.residuals_u(jnp.asarray(np.concatenate([u_phys, np.full(self.n_logs, ph)]))))
            for i in range(self.n_logs):
                costs[i, j] = np.sum(r[offs[i] : offs[i + 1]] ** 2)
        return grid[np.argmin(costs, axis=1)]

    def residual_blocks(self, r) -> list[np.ndarray]:
        """Per log, the residuals as (channels, samples) in residual units, an increments vector's
        padding zero dropped."""
        r = np.asarray(r)
        offs = np.cumsum([0] + self.n_per_log)
        out = []
        for i in range(self.n_logs):
            ri = r[offs[i] : offs[i + 1]].reshape(len(self.channels), -1)
            out.append(ri[:, 1:] if self.kind == "increments" else ri)
        return out

    def channel_results(self, u, predictions=None) -> list[dict[str, dict[str, np.ndarray]]]:
        """Per log, per channel: measured, fitted (offset-corrected where the offset is profiled)
        and residual = fitted - measured, in the channel's physical unit.  ``predictions``:
        ``evaluate(u)``'s, where already at hand (default: evaluated here)."""
        preds = self.evaluate(u)[1] if predictions is None else predictions
        out = []
        for d, (pred, _ok) in zip(self.datas, preds):
            chans = {}
            for c, profile in self.model.channels("levels"):
                m = np.asarray(d.targets[c])
                f = np.asarray(pred[c])
                if profile:
                    f = f - np.mean(f - m)
                chans[c] = dict(measured=m, fitted=f, residual=f - m)
            out.append(chans)
        return out
