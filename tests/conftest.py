"""Strict test configuration: float64 everywhere, real-data paths. Tolerances: tests/helpers.py."""

from __future__ import annotations

import os
import pathlib

import jax

# `import sgcmg_jax` (and the CLI's main()) gives JAX one CPU device per core (sgcmg_jax/_devices.py):
# the tests keep JAX's one device, as they were written for, and so do the processes they start (they
# inherit it); the tests of the devices themselves set SGCMG_DEVICES in fresh processes.
os.environ.setdefault("SGCMG_DEVICES", "1")

# the package's runtime before any array exists: XLA reads XLA_FLAGS once, when JAX's backend starts,
# and sgcmg_jax's import adds the fused CPU loop to it (sgcmg_jax/_runtime.py)
import sgcmg_jax  # noqa: E402, F401

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[1]
REAL_DATA = REPO.parent / "shared" / "real-data"


@pytest.fixture(autouse=True)
def _x64_guard():
    assert jax.config.jax_enable_x64, "tests must run in float64"
    yield


@pytest.fixture
def real_data_dir():
    if not REAL_DATA.is_dir():
        pytest.skip(f"real data folder {REAL_DATA} is absent (it ships in ../shared/real-data)")
    return REAL_DATA


os.environ.setdefault("MPLBACKEND", "Agg")
# The CLI turns on JAX's persistent compilation cache in the user's cache folder; tests that call
# main() in-process must not write there (tests/test_cache.py sets and clears this itself).
os.environ.setdefault("SGCMG_NO_CACHE", "1")


# The modules whose tests take longest (notebooks, fits, subprocesses), in the order they should
# start: pytest-xdist hands tests out in collection order, and alphabetical order put the notebooks
# and the real-data fits last, where one worker finished them alone while the other sat idle.
_LONG_FIRST = (
    "test_notebooks.py",
    "test_fit.py",
    "test_real_data.py",
    "test_cache.py",
    "test_axis_fit.py",
    "test_lbfgs.py",
    "test_multihost.py",
    "test_design.py",
    "test_experiment_design.py",
    "test_calibration.py",
)


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(_LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: file order otherwise kept
