"""Strict test configuration: float64 everywhere, real-data paths. Tolerances: tests/helpers.py."""

from __future__ import annotations

import os
import pathlib
import shutil
import tempfile

import jax

# `import sgcmg_jax` (and the CLI's main()) gives JAX one CPU device per core (sgcmg_jax/_devices.py):
# the tests keep JAX's one device, as they were written for, and so do the processes they start (they
# inherit it); the tests of the devices themselves set SGCMG_DEVICES in fresh processes.
os.environ.setdefault("SGCMG_DEVICES", "1")

# One persistent compilation cache for the whole run, shared by the xdist workers and every process a
# test starts: most programs (a fit's, the notebooks') are compiled by more than one of them, and a
# compile costs seconds where loading it costs milliseconds.  The controller (or a run without xdist)
# makes a fresh folder, which its children inherit through the environment, and removes it at the
# end (pytest_unconfigure); a user's own JAX_COMPILATION_CACHE_DIR is left as it is.  Jax reads the
# environment variables as its options' defaults, in this process and in the children.
_RUN_CACHE = "SGCMG_TEST_RUN_CACHE"
if "JAX_COMPILATION_CACHE_DIR" not in os.environ and _RUN_CACHE not in os.environ:
    os.environ[_RUN_CACHE] = tempfile.mkdtemp(prefix="sgcmg-test-jax-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ[_RUN_CACHE]
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.3")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "-1")
    _OWNS_RUN_CACHE = True
else:
    _OWNS_RUN_CACHE = False
if os.environ.get(_RUN_CACHE) and os.environ.get(_RUN_CACHE) == os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    # jax read its options' defaults at `import jax`, above: set them in this process too
    jax.config.update("jax_compilation_cache_dir", os.environ[_RUN_CACHE])
    for _opt, _type in (("min_compile_time_secs", float), ("min_entry_size_bytes", int)):
        jax.config.update(f"jax_persistent_cache_{_opt}", _type(os.environ[f"JAX_PERSISTENT_CACHE_{_opt.upper()}"]))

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


def pytest_unconfigure(config):
    if _OWNS_RUN_CACHE:
        shutil.rmtree(os.environ[_RUN_CACHE], ignore_errors=True)
