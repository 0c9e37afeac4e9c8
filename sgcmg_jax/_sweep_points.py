"""The points of a sweep, on the host: swept names and their columns, the grid, the inputs and
initial state of every point, and the checks made before any solve.

Everything here is NumPy on concrete values (no compiled code): ``sweep`` (``_sweep.py``) calls
these in order, then hands the points to ``_sweep_chunks``.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from ._inputs import Inputs, check_inputs
from ._params import PARAMETER_UNITS, ParameterError, check_params, resolve_name, set_params

SPEED = "flywheel_speed_rpm"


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


def _check_times(ts, t_stable) -> tuple[np.ndarray, float]:
    """``(ts, t_stable)`` as float64 array and float; raises ValueError when ``ts`` is not a finite,
    strictly increasing grid of at least 3 times or fewer than 3 of them reach ``t_stable``."""
    ts = np.asarray(ts, dtype=np.float64)
    if ts.ndim != 1 or ts.size < 3 or not np.all(np.isfinite(ts)) or not np.all(np.diff(ts) > 0):
        raise ValueError("ts must be a finite, strictly increasing 1-D array of at least 3 output times")
    t_stable = float(t_stable)
    if np.count_nonzero(ts >= t_stable) < 3:
        raise ValueError(
            f"t_stable={t_stable:g} s leaves fewer than 3 output times in the stable period "
            f"(ts ends at {ts[-1]:g} s). Fix: lower t_stable or lengthen ts."
        )
    return ts, t_stable


def _parameter_columns(names: tuple[str, ...], theta: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """The swept parameters (every name but the speed) and their columns of ``theta``, (n, k')."""
    pcols = [j for j, m in enumerate(names) if m != SPEED]
    return tuple(names[j] for j in pcols), theta[:, pcols]


def _point_inputs(make_inputs, names: tuple[str, ...], theta: np.ndarray) -> tuple[Inputs, Inputs | None]:
    """``(inputs, fixed)``: the ``Inputs`` of every point stacked on a leading axis (numpy leaves),
    and the fixed ``Inputs`` they were broadcast from (None where the speed is swept, each point then
    has its own from ``make_inputs(rpm)``).  Raises TypeError when ``make_inputs`` does not fit the
    sweep (a function for a parameter sweep, fixed inputs for a speed sweep)."""
    n = theta.shape[0]
    if SPEED in names:
        if isinstance(make_inputs, Inputs):
            raise TypeError("sweep over flywheel_speed_rpm: make_inputs must be a function rpm -> Inputs")
        fn = make_inputs if make_inputs is not None else (lambda rpm: Inputs.constant(rpm))
        return _batched_inputs(fn, theta[:, names.index(SPEED)]), None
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
    return inputs, fixed


def _initial_state_spec(y0):
    """``(mode, function, array)`` for the ``y0`` of ``sweep``: mode ``"steady"``, ``"rest"``
    (also for None), ``"callable"`` (the function) or ``"array"`` (a (9,) state, float64).  Raises
    ValueError for anything else."""
    if isinstance(y0, str) and y0 in ("steady", "rest"):
        return y0, None, None
    if y0 is None:
        return "rest", None, None
    if callable(y0):
        return "callable", y0, None
    y0_array = jnp.asarray(y0, jnp.float64)
    if y0_array.shape != (9,):
        raise ValueError(f"y0 must be 'steady', 'rest', a state vector of shape (9,) or a function; got {y0!r}")
    return "array", None, y0_array
