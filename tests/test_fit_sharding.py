"""A fit's logs dealt over several devices: the plan balances them, and the residuals and Jacobian
(what Levenberg-Marquardt and the error bars see) equal those on one device."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest

import identification as idn
from identification.fitting._problem import _plan

REPO = pathlib.Path(__file__).resolve().parents[1]


def _fake(duration):
    return SimpleNamespace(ts=np.array([0.0, duration]))


def test_the_plan_deals_every_log_once_and_balances_the_devices():
    # the bundled set's shape: four logs of one structure, three of their own
    datas = [_fake(1.0)] * 7
    groups = [[0, 1, 2, 3], [4], [5], [6]]
    shares = _plan(datas, groups, 2)
    dealt = sorted(groups[gi][k] for sh in shares for gi, members in sh for k in members)
    assert dealt == list(range(7))
    loads = [sum(len(m) for _, m in sh) for sh in shares]
    assert sorted(loads) == [3, 4]
    # unequal durations: the long log alone on one device, the short ones on the other
    shares = _plan([_fake(3.0), _fake(1.0), _fake(1.0), _fake(1.0)], [[0], [1, 2, 3]], 2)
    assert sorted(sum(len(m) for _, m in sh) for sh in shares) == [1, 3]


def test_more_devices_than_jax_has_is_refused():
    import jax

    import sgcmg_jax as sj

    with pytest.raises(idn.FitSpecError, match="devices"):
        idn.FitOptions(devices=0)

    logs_dir = REPO / "data" / "logs"
    logs = idn.load_logs([logs_dir / "constant_rate_4000.csv"])
    with pytest.raises(idn.FitSpecError, match="xla_force_host_platform_device_count"):
        idn.Problem(logs, ["sigma0"], sj.paper_params(), options=idn.FitOptions(devices=len(jax.devices()) + 1))


@pytest.mark.slow  # two compilations of a Jacobian program in a fresh process: ~1 min on 2 quiet cores
def test_residuals_and_jacobian_on_two_devices_equal_one_device(tmp_path):
    """Two virtual CPU devices in a fresh process (the device count is fixed at JAX start-up);
    three short logs of two input structures, so that the plan puts a vmapped pair on one device
    and the third log on the other.  The devices' programs are compiled apart, so the adaptive steps may round
    differently: equal to the solver's tolerance, not bitwise."""
    code = textwrap.dedent(f"""
        import json, pathlib, sys
        sys.path[:0] = [{str(REPO)!r}, {str(REPO / "tests")!r}]
        import jax, numpy as np
        import identification as idn
        import sgcmg_jax as sj
        from test_fit import _start
        assert len(jax.devices()) == 2, jax.devices()
        # any valid logs will do (the data only enter as targets): two of one input structure
        # (constant drive), one of another (a phase reversal)
        ts = np.round(np.arange(0.0, 0.2, 1e-3), 9)
        logs = []
        for name, rpm, rev in (("c4000", 4000.0, False), ("c6000", 6000.0, False), ("rev5000", 5000.0, True)):
            const = {{"drive_frequency_Hz": 45e3, "drive_voltage_V": 400.0}}
            kw = {{}}
            if rev:
                kw["drive"] = {{"drive_phase_rad": np.where(ts < 0.1, np.pi / 2, -np.pi / 2)}}
            else:
                const["drive_phase_rad"] = np.pi / 2
            lg = idn.write_log(pathlib.Path({str(tmp_path)!r}) / name, t=ts, theta=1e-3 * np.sin(30 * ts),
                flywheel_speed_rpm=rpm, constant_inputs=const, sample_period_s=1e-3, label=name,
                experiment="custom", synthetic=True, **kw)
            logs.append(idn.load_log(lg.path))
        names = ["sigma0", "F_S", "F_C"]
        out = {{}}
        for dev in (1, 2):
            pr = idn.Problem(logs, names, sj.paper_params(), options=idn.FitOptions(devices=dev))
            start = {{pr.model.resolve_name(k): v for k, v in _start().items() if k in names}}
            u = np.concatenate([pr.transform.to_unconstrained(start, pr.base), [0.3, 1.3, 2.0]])
            r, jac = pr._value_and_jac_u(jax.numpy.asarray(u))
            # a next point computed from sharded results carries the mesh's sharding (as LM's does):
            # it must evaluate too (the main job once failed there)
            g = jac.T @ r
            u2 = jax.numpy.asarray(u) - 1e-3 * g / jax.numpy.linalg.norm(g)
            r2 = pr.residuals_u(u2)
            out[dev] = dict(r=np.asarray(r).tolist(), jac=np.asarray(jac).tolist(), r2=np.asarray(r2).tolist(),
                            sharded=pr._mesh is not None)
        print(json.dumps(out))
    """)
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    one, two = out["1"], out["2"]
    assert not one["sharded"] and two["sharded"]
    r1, r2 = np.asarray(one["r"]), np.asarray(two["r"])
    j1, j2 = np.asarray(one["jac"]), np.asarray(two["jac"])
    assert r1.shape == r2.shape and j1.shape == j2.shape
    # residuals in encoder counts: the solver's tolerance is far below one count
    assert np.max(np.abs(r1 - r2)) < 1e-3 * max(1.0, np.max(np.abs(r1)))
    n1, n2 = np.asarray(one["r2"]), np.asarray(two["r2"])
    assert np.max(np.abs(n1 - n2)) < 1e-3 * max(1.0, np.max(np.abs(n1)))
    # the forward-mode Jacobian is itself accurate to ~1e-3 at the default tolerance (against
    # rtol 1e-9: benchmarks/search_tolerance.py), so two compilations agree to about that (2.2e-3
    # measured); a log's rows or a parameter's column out of place would differ by O(1)
    cols = np.linalg.norm(j1 - j2, axis=0) / np.linalg.norm(j1, axis=0)
    assert np.all(cols < 1e-2), cols
