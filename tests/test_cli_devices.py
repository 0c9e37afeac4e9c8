"""The CLI's CPU devices (``sgcmg_cli/_devices.py``, a thin call of ``sgcmg_jax/_devices.py``): one per
core unless the user chose otherwise.

The rules are checked on the pure decision function with made-up environments; the effect (JAX
really shows the devices after ``main()``) in a fresh process, since a process's device count is
fixed once JAX has started (this test process has one device: conftest sets ``SGCMG_DEVICES=1``).
The library's import, which runs the same rules, is tested in test_devices.py.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import pytest

from sgcmg_cli import _devices as cli_devices
from sgcmg_cli.main import main
from sgcmg_jax import _devices

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize(
    ("env", "cores", "expected"),
    [
        ({}, 2, 2),  # the default: one device per core
        ({}, 16, _devices.MAX_AUTO_DEVICES),  # capped
        ({}, 1, None),  # one core: JAX's default already
        ({"SGCMG_DEVICES": "auto"}, 4, 4),
        ({"SGCMG_DEVICES": "1"}, 4, None),  # the opt-out
        ({"SGCMG_DEVICES": " 12 "}, 2, 12),  # an explicit count is not capped
        ({"XLA_FLAGS": "--xla_force_host_platform_device_count=3"}, 4, None),  # the user's own choice
        ({"XLA_FLAGS": "--xla_cpu_enable_fast_math=false"}, 4, 4),  # other XLA flags do not count
        ({"JAX_NUM_CPU_DEVICES": "3"}, 4, None),
        ({"JAX_PLATFORMS": "cpu"}, 2, 2),
        ({"JAX_PLATFORMS": " CPU "}, 2, 2),
        ({"JAX_PLATFORMS": "cuda"}, 4, None),  # an accelerator does the work
        ({"JAX_PLATFORMS": "cuda,cpu"}, 4, None),
        ({"JAX_PLATFORMS": "tpu", "SGCMG_DEVICES": "4"}, 4, None),
    ],
)
def test_device_count_rules(env, cores, expected):
    assert _devices.cpu_device_count(env, cores) == expected


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5"])
def test_bad_count_is_refused_with_the_fix(value):
    with pytest.raises(ValueError, match=r"SGCMG_DEVICES=.*positive number.*'auto'"):
        _devices.cpu_device_count({"SGCMG_DEVICES": value}, 2)


def test_bad_count_exits_2_from_main(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("SGCMG_DEVICES", "two")
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--n", "2", "--out", str(tmp_path / "x.csv")])
    assert exc.value.code == 2
    assert "SGCMG_DEVICES='two'" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


def test_too_late_leaves_jax_alone(monkeypatch):
    """Once JAX's backend exists its device count is fixed: nothing is set and nothing raised."""
    jax.devices()  # make sure the backend has started
    monkeypatch.setenv("SGCMG_DEVICES", "3")
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.delenv("JAX_NUM_CPU_DEVICES", raising=False)
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    assert cli_devices.configure_cpu_devices() is None
    assert jax.device_count() == 1


def test_main_gives_jax_the_devices_before_it_starts(tmp_path):
    """In a fresh process, main() (here a sweep that stops at its argument check, after the devices
    are set and before any solve) leaves JAX with the requested CPU devices."""
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {REPO!r})
        from sgcmg_cli.main import main
        rc = main(["sweep", "--n", "0", "--out", {str(tmp_path / "x.csv")!r}])
        import jax
        print(rc, jax.device_count(), jax.devices()[0].platform)
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    env.update(SGCMG_DEVICES="3", JAX_PLATFORMS="cpu", SGCMG_NO_CACHE="1")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split() == ["2", "3", "cpu"], proc.stdout + proc.stderr[-2000:]
    assert "--n must be >= 1" in proc.stderr
