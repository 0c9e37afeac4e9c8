"""Building blocks of the parameter PyTrees: float64 fields that declare their unit and bounds once.

``param(default, unit, gt=0, ...)`` is an ``eqx.field`` whose metadata carries the unit, the
bounds and the doc of one parameter; ``Constraint`` is a relation between fields of one module
(``F_C < F_S``), listed in the module's ``constraints`` class attribute.  ``_params`` derives the
units tables, the concrete check (``check_params``) and the traced check (``params_ok``) from
them.  ``f64`` and ``is_traced`` are the package's one float64 converter and one tracer test.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.core import Tracer


def f64(x) -> jax.Array:
    """``x`` as a float64 JAX array (the converter of every parameter and signal field)."""
    return jnp.asarray(x, dtype=jnp.float64)


def is_traced(x) -> bool:
    """True if ``x`` is a JAX tracer (inside ``jit``/``vmap``/``grad``): its value is unknown."""
    return isinstance(x, Tracer)


def is_concrete(tree) -> bool:
    """True if no leaf of the PyTree ``tree`` is traced, so its values can be inspected."""
    return not any(is_traced(x) for x in jax.tree_util.tree_leaves(tree))


class ParameterError(ValueError):
    """A parameter is outside its physical range; the message names it and says why."""


class UnknownParameterError(ParameterError, KeyError):
    """A parameter name that names no parameter; the message lists the nearest known ones.

    A ``KeyError`` (a lookup by name failed) and a ``ParameterError`` (bad user input the command
    line reports as such)."""

    __str__ = Exception.__str__  # KeyError's own quotes the message


def _num(x: float) -> str:
    if x == math.pi / 2:
        return "pi/2"
    return f"{x:g}"


class Bounds(NamedTuple):
    """Admissible interval of one parameter, in its unit: lo < x (``lo_open``) or lo <= x, and the
    same for hi; ``None`` is unbounded.  NaN and inf are never admissible (checked separately)."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def holds(self, x):
        """Elementwise: x within the bounds (works on numpy arrays and on tracers alike)."""
        ok = x == x  # True except NaN, shaped like x
        if self.lo is not None:
            ok = ok & ((x > self.lo) if self.lo_open else (x >= self.lo))
        if self.hi is not None:
            ok = ok & ((x < self.hi) if self.hi_open else (x <= self.hi))
        return ok

    def __str__(self) -> str:
        """'> 0', '>= 0', '[0, pi/2)', ... ; 'unbounded'."""
        if self.lo is not None and self.hi is not None:
            a, b = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"{a}{_num(self.lo)}, {_num(self.hi)}{b}"
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {_num(self.lo)}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {_num(self.hi)}"
        return "unbounded"

    def describe(self, unit: str) -> str:
        """The message of a violation: 'must be > 0 (N)', 'must lie in [0, pi/2) (rad)', ..."""
        u = "dimensionless" if unit == "1" else unit
        verb = "lie in" if self.lo is not None and self.hi is not None else "be"
        return f"must {verb} {self} ({u})"


def param(
    default: float,
    unit: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    why: str | None = None,
    doc: str = "",
):
    """A float64 parameter field that declares, once, its unit, its bounds and what it is.

    ``gt``/``ge``: lower bound (exclusive/inclusive), ``lt``/``le``: upper bound, in ``unit``.
    ``why``: the message of a violated bound (default: ``Bounds.describe``).  ``doc``: one line.
    """
    if gt is not None and ge is not None or lt is not None and le is not None:
        raise TypeError("give at most one lower bound (gt | ge) and one upper bound (lt | le)")
    lo, hi = (gt if gt is not None else ge), (lt if lt is not None else le)
    bounds = Bounds(lo, hi, gt is not None, lt is not None)
    meta = dict(unit=unit, bounds=bounds, why=why, doc=doc)
    return eqx.field(default=default, converter=f64, metadata=meta)


class Constraint(NamedTuple):
    """A relation between fields of one module, e.g. ``F_C < F_S``.

    name: the field a violation is reported under.  test(get, xp): elementwise boolean, where
    ``get(field)`` is the field's value and ``xp`` is ``numpy`` (concrete check) or ``jax.numpy``
    (traced check).  why: the message; ``{field}`` in it becomes "<dotted name> = <value>".
    only: the friction laws it applies to (``None``: always).
    """

    name: str
    test: Callable[[Callable[[str], Any], Any], Any]
    why: str
    only: tuple[str, ...] | None = None


def leaf_fields(cls) -> list[dataclasses.Field]:
    """The fields of module ``cls`` declared with ``param`` (the others are nested modules)."""
    return [f for f in dataclasses.fields(cls) if "unit" in f.metadata]


class _Names(dict):
    def __missing__(self, key):
        return key


def documented(cls):
    """Class decorator: append a line "name (unit; bounds): doc" per ``param`` field, and one per
    constraint, to the class docstring (so ``help()`` shows every unit and bound)."""
    lines = []
    for f in leaf_fields(cls):
        m = f.metadata
        text = f"{f.name} ({m['unit']}; {m['bounds']}): {m['doc']}"
        lines += textwrap.wrap(text, 100, initial_indent="    ", subsequent_indent="        ")
    for c in getattr(cls, "constraints", ()):
        only = f" (friction {', '.join(c.only)})" if c.only else ""
        text = f"constraint on {c.name}: {c.why.format_map(_Names())}{only}"
        lines += textwrap.wrap(text, 100, initial_indent="    ", subsequent_indent="        ")
    if lines:
        doc = (cls.__doc__ or "").rstrip()
        cls.__doc__ = doc + "\n\n    Fields (SI unit; bounds): what\n\n" + "\n".join(lines) + "\n"
    return cls
