"""The one tolerance helper of the test suite."""

from __future__ import annotations

import contextlib

import jax
import numpy as np


def assert_close(actual, expected, *, rtol: float = 1e-10, atol: float = 0.0, what: str = ""):
    """The project's single tolerance helper.

    Compares with ``|a - e| <= atol + rtol * |e|`` elementwise and reports the worst offender.
    """
    a = np.asarray(actual, dtype=np.float64)
    e = np.asarray(expected, dtype=np.float64)
    assert a.shape == e.shape or e.size == 1, f"{what}: shape {a.shape} != {e.shape}"
    assert np.all(np.isfinite(a)), f"{what}: non-finite values in result"
    err = np.abs(a - e)
    tol = atol + rtol * np.abs(e)
    bad = err > tol
    if np.any(bad):
        i = np.unravel_index(np.argmax(err - tol), np.broadcast(a, e).shape)
        raise AssertionError(
            f"{what}: {int(bad.sum())} of {bad.size} values out of tolerance; worst at {i}: "
            f"actual={np.broadcast_to(a, bad.shape)[i]!r} expected={np.broadcast_to(e, bad.shape)[i]!r} "
            f"(rtol={rtol}, atol={atol})"
        )


def read_csv(path) -> dict[str, np.ndarray]:
    """A CSV written by the CLI: header of column names, then numbers."""
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().rstrip("\n").split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    assert data.shape[1] == len(header), f"{path}: {data.shape[1]} columns, header has {len(header)}"
    return {name: data[:, i] for i, name in enumerate(header)}


@contextlib.contextmanager
def recorded_compiles():
    """A list that collects the XLA compilations made inside the ``with`` block (to show that a
    second call with new values but the same structure compiles nothing)."""
    compiles: list[str] = []

    def listener(event, duration, **kw):
        if "backend_compile" in event:
            compiles.append(event)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield compiles
    finally:
        jax.monitoring.clear_event_listeners()
