"""The CPU devices ``import sgcmg_jax`` arranges (``sgcmg_jax/_devices.py``): one per core by
default, ``SGCMG_DEVICES`` to choose or opt out, the user's own JAX settings never overridden, and a
warning with the fix where JAX started first.

A process's device count is fixed once JAX has started, so every case runs in a fresh interpreter;
the reference is what JAX itself reports there (``jax.device_count()``, ``jax.devices("cpu")``),
not what the package says it did.  The rules on made-up environments are in test_cli_devices.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from sgcmg_jax import _devices

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_PROBE = """
import json, sys, warnings
import jax
mode = sys.argv[1]
if mode == "late":
    jax.numpy.zeros(3).block_until_ready()  # JAX's backend starts before sgcmg_jax is imported
if mode == "config_before":
    jax.config.update("jax_num_cpu_devices", 3)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    import sgcmg_jax as sj
refused = None
if mode == "config_after":
    try:  # the import has started JAX's backend (the package's constants are arrays): too late
        jax.config.update("jax_num_cpu_devices", 3)
    except RuntimeError as exc:
        refused = str(exc)
s = sj.runtime_settings()
print(json.dumps(dict(
    count=jax.device_count(), cpu=len(jax.devices("cpu")), cpu_devices=s.cpu_devices, reason=s.devices_reason,
    fused=s.fused_loop, text=str(s), warned=[str(w.message) for w in caught], refused=refused,
)))
"""


def _probe(mode: str = "first", cores: int | None = None, **env) -> dict:
    drop = ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES", "JAX_PLATFORMS", _devices.ENV)
    base = {k: v for k, v in os.environ.items() if k not in drop}
    code = _PROBE
    if cores is not None:  # the process may run on these cores only: what `auto` counts
        code = f"import os; os.sched_setaffinity(0, set(range({cores})))\n" + code
    proc = subprocess.run(
        [sys.executable, "-c", code, mode],
        env={**base, "PYTHONPATH": REPO, **env},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


needs_affinity = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity call here")


@needs_affinity
def test_the_import_gives_one_cpu_device_per_core():
    got = _probe(cores=2)
    assert got["count"] == got["cpu"] == got["cpu_devices"] == 2, got
    assert "sgcmg_jax" in got["reason"] and "SGCMG_DEVICES=1" in got["reason"] and not got["warned"]
    assert got["fused"]  # the fused loop is arranged beside it, as before
    assert "CPU devices: 2" in got["text"]
    got = _probe(cores=1)  # one core: JAX's one device, nothing set
    assert got["count"] == got["cpu_devices"] == 1 and not got["warned"], got


def test_sgcmg_devices_sets_the_count_and_1_opts_out():
    got = _probe(SGCMG_DEVICES="3")
    assert got["count"] == got["cpu_devices"] == 3 and "SGCMG_DEVICES=3" in got["reason"], got
    got = _probe(SGCMG_DEVICES="1")
    assert got["count"] == got["cpu_devices"] == 1 and "SGCMG_DEVICES=1" in got["reason"], got
    assert not got["warned"]


@pytest.mark.parametrize(
    ("mode", "env", "expected", "says"),
    [
        ("first", {"XLA_FLAGS": "--xla_force_host_platform_device_count=3"}, 3, "XLA_FLAGS"),
        ("first", {"JAX_NUM_CPU_DEVICES": "3"}, 3, "JAX_NUM_CPU_DEVICES"),
        ("config_before", {}, 3, "jax_num_cpu_devices = 3"),
        # SGCMG_DEVICES loses to JAX's own settings too
        ("first", {"SGCMG_DEVICES": "2", "XLA_FLAGS": "--xla_force_host_platform_device_count=3"}, 3, "XLA_FLAGS"),
        ("config_before", {"SGCMG_DEVICES": "2"}, 3, "user chose"),
    ],
)
def test_the_users_own_jax_settings_are_never_overridden(mode, env, expected, says):
    got = _probe(mode, **env)
    assert got["count"] == got["cpu"] == got["cpu_devices"] == expected, got
    assert says in got["reason"] and not got["warned"], got


def test_the_count_is_fixed_by_the_import():
    # the import is the one moment: it starts JAX's backend, so JAX refuses a later change, loudly
    got = _probe("config_after", SGCMG_DEVICES="2")
    assert got["count"] == 2 and "before backends are initialized" in got["refused"], got


def test_a_cpu_only_platform_still_gets_the_devices():
    got = _probe(SGCMG_DEVICES="2", JAX_PLATFORMS="cpu")
    assert got["count"] == 2, got


def test_importing_after_jax_started_warns_with_the_fix():
    got = _probe("late", SGCMG_DEVICES="2")
    assert got["count"] == got["cpu_devices"] == 1, got  # what it reports is what JAX has
    assert "import sgcmg_jax before" in got["reason"] and "SGCMG_DEVICES=1" in got["reason"]
    # one warning, naming both the unfused loop and the devices, each with its fix
    assert len(got["warned"]) == 1 and got["reason"] in got["warned"][0], got["warned"]
    assert "fused loop" in got["warned"][0]
    got = _probe("late", SGCMG_DEVICES="1")  # nothing asked of the devices: only the loop's warning
    assert len(got["warned"]) == 1 and "CPU device" not in got["warned"][0], got["warned"]


def test_a_bad_count_warns_at_import_and_keeps_jaxs_default():
    got = _probe(SGCMG_DEVICES="two")
    assert got["count"] == 1 and got["cpu_devices"] is None, got
    assert len(got["warned"]) == 1 and "SGCMG_DEVICES='two'" in got["warned"][0] and "'auto'" in got["warned"][0]


def test_configure_cpu_devices_reads_the_environment_given():
    # in this process JAX has started (one device): a request is reported as too late, never raised
    s = _devices.configure_cpu_devices({_devices.ENV: "3"})
    assert s.too_late and s.set_here is None and s.cpu_devices == 1 and "import sgcmg_jax before" in s.reason
    s = _devices.configure_cpu_devices({_devices.ENV: "1"})
    assert not s.too_late and s.cpu_devices == 1
    s = _devices.configure_cpu_devices({"JAX_PLATFORMS": "cuda"})
    assert s.cpu_devices is None and "JAX_PLATFORMS=cuda" in s.reason
    with pytest.raises(ValueError, match=r"SGCMG_DEVICES='0'.*positive number"):
        _devices.configure_cpu_devices({_devices.ENV: "0"})
