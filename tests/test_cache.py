"""The CLI's persistent compilation cache: where it goes, how to turn it off, that it is written."""

from __future__ import annotations

import os
import subprocess
import sys

import jax
import pytest

from sgcmg_cli import _cache


@pytest.fixture
def restore_jax_cache_config():
    keys = (
        "jax_compilation_cache_dir",
        "jax_persistent_cache_min_compile_time_secs",
        "jax_persistent_cache_min_entry_size_bytes",
    )
    saved = {k: getattr(jax.config, k) for k in keys}
    yield
    for k, v in saved.items():
        jax.config.update(k, v)


def test_default_folder_is_the_user_cache(monkeypatch, tmp_path):
    monkeypatch.delenv(_cache.ENV_DIR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert _cache.default_cache_dir() == tmp_path / "sgcmg-jax" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert _cache.default_cache_dir() == tmp_path / "home" / ".cache" / "sgcmg-jax" / "jax"


def test_env_folder_is_configured(monkeypatch, tmp_path, restore_jax_cache_config):
    target = tmp_path / "c"
    monkeypatch.setenv(_cache.ENV_DIR, str(target))
    monkeypatch.delenv(_cache.ENV_OFF, raising=False)
    monkeypatch.delenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", raising=False)
    monkeypatch.delenv("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", raising=False)
    assert _cache.enable_compilation_cache() == str(target)
    assert target.is_dir()
    assert jax.config.jax_compilation_cache_dir == str(target)
    assert jax.config.jax_persistent_cache_min_compile_time_secs == _cache.MIN_COMPILE_TIME_S
    assert jax.config.jax_persistent_cache_min_entry_size_bytes == -1


@pytest.mark.parametrize("value", ["1", "true", "yes"])
def test_no_cache_env_disables(monkeypatch, tmp_path, restore_jax_cache_config, value):
    monkeypatch.setenv(_cache.ENV_DIR, str(tmp_path / "c"))
    monkeypatch.setenv(_cache.ENV_OFF, value)
    before = jax.config.jax_compilation_cache_dir
    assert _cache.enable_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir == before
    assert not (tmp_path / "c").exists()


def _cli(args, env):
    code = "import sys; from sgcmg_cli.main import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, timeout=300)


def test_cli_writes_the_cache_and_honours_no_cache(tmp_path):
    env = {
        **os.environ,
        _cache.ENV_DIR: str(tmp_path / "on"),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        "JAX_PLATFORMS": "cpu",
    }
    env.pop(_cache.ENV_OFF, None)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    args = ["stiffness", "--vs", "load", "--n", "5", "--out", str(tmp_path / "k.csv")]
    r = _cli(args, env)
    assert r.returncode == 0, r.stderr
    assert any((tmp_path / "on").iterdir()), "the CLI wrote nothing into its compilation cache"
    r = _cli(args, {**env, _cache.ENV_DIR: str(tmp_path / "off"), _cache.ENV_OFF: "1"})
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "off").exists()


def test_a_second_fit_process_loads_the_fit_programs_from_the_cache(tmp_path):
    """The fit's programs carry no host callbacks (``main.runtime_checks_without_callbacks``), so
    jax stores them: a second process compiles nothing new (the entry count stays) and loads the
    residual, Jacobian and Levenberg-Marquardt programs from disk."""
    import numpy as np

    import identification as idn

    ts = np.round(np.arange(0.0, 0.2, 1e-3), 9)
    idn.write_log(
        tmp_path / "c4000",
        t=ts,
        theta=1e-3 * np.sin(30 * ts),
        flywheel_speed_rpm=4000.0,
        constant_inputs={"drive_frequency_Hz": 45e3, "drive_voltage_V": 400.0, "drive_phase_rad": np.pi / 2},
        sample_period_s=1e-3,
        label="c4000",
        experiment="custom",
        synthetic=True,
    )
    cache = tmp_path / "cache"
    # every program stored, whatever its compile time (which depends on the machine's load)
    env = {
        **os.environ,
        _cache.ENV_DIR: str(cache),
        "JAX_PLATFORMS": "cpu",
        "JAX_LOG_COMPILES": "1",
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    }
    for k in (_cache.ENV_OFF, "JAX_COMPILATION_CACHE_DIR", "EQX_ON_ERROR"):
        env.pop(k, None)
    args = ["fit", str(tmp_path / "c4000.csv"), "--free", "sigma0", "--max-iterations", "1", "--no-plots"]
    r1 = _cli([*args, "--out", str(tmp_path / "out1")], env)
    assert r1.returncode == 0, r1.stderr[-3000:]
    first = sorted(p.name for p in cache.iterdir())
    r2 = _cli([*args, "--out", str(tmp_path / "out2")], env)
    assert r2.returncode == 0, r2.stderr[-3000:]
    assert sorted(p.name for p in cache.iterdir()) == first, "the second fit compiled programs the first did not store"
    hits = {ln.split("'")[1] for ln in r2.stderr.splitlines() if "Persistent compilation cache hit" in ln}
    assert {"jit__primal", "jit__lm_step"} <= hits, hits
