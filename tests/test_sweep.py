"""Batched sweeps (``sgcmg_jax._sweep``): equal to a loop of single simulations, independent of the
chunking and of the device layout, failed points kept, parameter and grid sweeps, the CLI.

Compiling a sweep costs several seconds on CPU and dominates this file, so the sweeps that share a
structure are module fixtures and the CLI test reuses the grid's compiled function (same names,
output times, model and solver settings).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_close
from helpers import read_csv as _read_csv

import sgcmg_jax as sj
from sgcmg_jax import _analysis as an
from sgcmg_jax._sweep import (
    FIGURE_COLUMNS,
    SweepResult,
    _batched_inputs,
    _resolved_settings,
    _solver_defaults,
    sweep,
    unit_suffix,
    value_column,
)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TS = np.linspace(0.0, 0.2, 201)  # 0.2 s, outputs at 1 kHz
T_STABLE = 0.1
RPMS = np.array([3000.0, 4500.0, 6000.0])
TIGHT = dict(rtol=1e-10, atol=1e-10)
# 0.2 s take ~1.6e3 attempted steps (accepted and rejected) at 3000 rpm and ~2.5e3 at 6000 rpm
# (sweep's default: Dopri8 at 7e-9): with this limit the 6000 rpm points of the grid fail and the
# 3000 rpm points succeed.
FAIL_MAX_STEPS = 2000
GRID = {"flywheel_speed_rpm": np.array([3000.0, 6000.0]), "sigma0": np.array([1e5, 2e5])}

STATUS = ["ok", "result", "num_steps", "num_rejected_steps"]


@pytest.fixture(scope="module")
def speed_sweep() -> SweepResult:
    return sweep(sj.paper_params(), None, RPMS, ts=TS, t_stable=T_STABLE, chunk_size=8, progress=False, **TIGHT)


@pytest.fixture(scope="module")
def grid_sweep() -> SweepResult:
    return sweep(sj.paper_params(), None, GRID, ts=TS, t_stable=T_STABLE, max_steps=FAIL_MAX_STEPS, progress=False)


@eqx.filter_jit
def _reference_figures(traj, inputs, rpm):
    """The _analysis calls on one trajectory, jitted (op by op they would be slower to dispatch)."""
    w = jnp.degrees(traj.omega)
    mask = an.stable_window(TS, T_STABLE)
    harm = an.harmonic_amplitudes(TS, w, rpm / 60.0, harmonics=(1, 2, 3), mask=mask)
    k = sj.trajectory_outputs(traj, sj.paper_params(), inputs)["k_phi"]
    k_mean, k_amp = an.stiffness_statistics(k, mask)
    return {
        "gimbal_rate_scale": jnp.max(jnp.abs(w)),
        "fluctuation_amplitude_deg_s": an.fluctuation_amplitude(w, mask),
        "fluctuation_std_deg_s": an.fluctuation_std(w, mask),
        "harmonic_1x_deg_s": harm[0],
        "harmonic_2x_deg_s": harm[1],
        "harmonic_3x_deg_s": harm[2],
        "k_phi_mean_N_m_per_rad": k_mean,
        "k_phi_amplitude_N_m_per_rad": k_amp,
        "phi_transient_length_s": an.transient_length(TS, traj.phi),
    }


def _reference(rpm: float) -> dict[str, float]:
    """One point by hand: a single simulate, then the same _analysis calls."""
    p = sj.paper_params()
    inputs = sj.Inputs.constant(rpm)
    traj = sj.simulate(p, inputs, TS, y0=sj.steady_initial_state(p, inputs), **TIGHT)
    out = {k: float(v) for k, v in _reference_figures(traj, inputs, jnp.asarray(rpm)).items()}
    out["num_steps"] = int(traj.num_steps)
    return out


def test_speed_sweep_equals_a_loop_of_single_simulations(speed_sweep):
    """Tolerance: solver level.  A batched solve rounds differently from a single one in the last
    bit, which can flip a step acceptance (6000 rpm: 18352 vs 18354 steps); at rtol = atol = 1e-10
    both trajectories sit on the true solution to ~1e-8 relative, so each figure is allowed 1e-8
    of its signal's scale (the gimbal-rate figures are small differences of a ~40 deg/s signal:
    scale = max |rate|; k_phi: its mean).  Measured: <= 4e-12 of the scale.  The transient length
    is a sample time and may move by one sample (1 ms) when a peak sits on the bound; the step
    count by a few steps."""
    t = speed_sweep.table
    assert list(t["flywheel_speed_rpm"]) == list(RPMS)
    assert t["ok"].all() and speed_sweep.failed.size == 0
    assert_close(t["flywheel_frequency_Hz"], RPMS / 60.0, rtol=1e-15, what="flywheel_frequency_Hz")
    for i, rpm in enumerate(RPMS):
        ref = _reference(float(rpm))
        assert abs(int(t["num_steps"][i]) - ref["num_steps"]) <= max(5, ref["num_steps"] // 1000), (
            f"rpm={rpm}: {t['num_steps'][i]} steps batched, {ref['num_steps']} single"
        )
        w_scale = ref["gimbal_rate_scale"]
        for col in (
            "fluctuation_amplitude_deg_s",
            "fluctuation_std_deg_s",
            "harmonic_1x_deg_s",
            "harmonic_2x_deg_s",
            "harmonic_3x_deg_s",
        ):
            assert_close(t[col][i], ref[col], rtol=0, atol=1e-8 * w_scale, what=f"{col} at {rpm} rpm")
        k_scale = ref["k_phi_mean_N_m_per_rad"]
        for col in ("k_phi_mean_N_m_per_rad", "k_phi_amplitude_N_m_per_rad"):
            assert_close(t[col][i], ref[col], rtol=0, atol=1e-8 * k_scale, what=f"{col} at {rpm} rpm")
        assert_close(
            t["phi_transient_length_s"][i],
            ref["phi_transient_length_s"],
            rtol=0,
            atol=1.5e-3,
            what=f"phi transient length at {rpm} rpm",
        )
    # The physics trend of Fig. 21: the fluctuation grows with the flywheel speed.
    assert np.all(np.diff(t["fluctuation_amplitude_deg_s"]) > 0)


def test_chunking_does_not_change_the_result(speed_sweep):
    """chunk_size=2 over 3 points: two chunks, the second padded with the last point; the padding
    is dropped.  Every point runs the same per-point program, so the figures agree to rounding
    (bitwise on CPU in practice)."""
    small = sweep(sj.paper_params(), None, RPMS, ts=TS, t_stable=T_STABLE, chunk_size=2, progress=False, **TIGHT)
    assert small.info["chunk_size"] == 2 and speed_sweep.info["chunk_size"] == 3
    # one device: the default (shard=None) runs unsharded
    assert len(jax.devices()) == 1 and small.info["devices"] == speed_sweep.info["devices"] == 1
    assert list(small.table) == list(speed_sweep.table)
    for col in ["point", "flywheel_speed_rpm", *STATUS]:
        np.testing.assert_array_equal(small.table[col], speed_sweep.table[col], err_msg=col)
    for col in FIGURE_COLUMNS:
        assert_close(small.table[col], speed_sweep.table[col], rtol=1e-12, what=col)


def test_vectorised_sweep_agrees_with_the_point_after_point_default(speed_sweep):
    """On a CPU the default solves point after point (``info["vectorise"]`` False); ``vectorise=True``
    vmaps the solves (lanes in lockstep).  The two round differently, so adaptive paths may differ by
    a few steps: each figure is allowed 1e-8 of its signal's scale at rtol = atol = 1e-10 (as
    against the loop of single simulations above)."""
    assert jax.default_backend() == "cpu" and speed_sweep.info["vectorise"] is False
    vec = sweep(
        sj.paper_params(), None, RPMS, ts=TS, t_stable=T_STABLE, chunk_size=8, progress=False, vectorise=True, **TIGHT
    )
    assert vec.info["vectorise"] is True and vec.table["ok"].all()
    t, v = speed_sweep.table, vec.table
    # the scale of the gimbal rate the figures are small differences of (max |rate|, deg/s): ~1e3
    w_scale = max(_reference(float(r))["gimbal_rate_scale"] for r in RPMS)
    for col in ("fluctuation_amplitude_deg_s", "fluctuation_std_deg_s", "harmonic_1x_deg_s", "harmonic_2x_deg_s"):
        assert_close(v[col], t[col], rtol=0, atol=1e-8 * w_scale, what=f"{col}, vmapped vs point after point")
    assert np.all(np.abs(v["num_steps"].astype(int) - t["num_steps"].astype(int)) <= 20)


def test_default_solver_is_dopri8_and_within_the_solver_error_of_a_tight_sweep(speed_sweep):
    """No solver and no tolerance given: Dopri8 at rtol = atol = 7e-9 in the lean loop (recorded in
    ``info``), the same program and table as passing those settings explicitly.  Against the tight
    sweep (Tsit5 at 1e-10, itself checked against single simulations above) each figure is within
    1e-7 of its column's scale, the small 2x harmonic within 5e-6 (measured: <= 7e-9 and 4.8e-7;
    Tsit5 at the tolerance 1e-8 has 5e-8 and 2.1e-5)."""
    assert speed_sweep.info["solver"] == "Tsit5" and speed_sweep.info["rtol"] == speed_sweep.info["atol"] == 1e-10
    res = sweep(sj.paper_params(), None, RPMS, ts=TS, t_stable=T_STABLE, chunk_size=8, progress=False)
    assert {k: res.info[k] for k in ("solver", "rtol", "atol", "engine")} == dict(
        solver="Dopri8", rtol=7e-9, atol=7e-9, engine="lean"
    )
    assert res.table["ok"].all(), res.describe_failures()
    explicit = sweep(
        sj.paper_params(),
        None,
        RPMS,
        ts=TS,
        t_stable=T_STABLE,
        chunk_size=8,
        progress=False,
        solver=diffrax.Dopri8(),
        rtol=7e-9,
        atol=7e-9,
        engine="lean",
    )
    assert explicit.info == res.info
    for col, v in res.table.items():
        np.testing.assert_array_equal(v, explicit.table[col], err_msg=col)
    t = speed_sweep.table
    for col in FIGURE_COLUMNS:
        scale = np.max(np.abs(t[col]))
        bound = 5e-6 if col == "harmonic_2x_deg_s" else 1e-7
        assert_close(res.table[col], t[col], rtol=0, atol=bound * scale, what=f"{col}: Dopri8 7e-9 vs tight")


def test_explicit_solver_choices_are_kept():
    """sweep fills in its default solver (Dopri8, 7e-9) only where nothing about the solve's
    accuracy is chosen; a solver, a tolerance, a tolerance scale or ``settings`` keep simulate's
    defaults for the rest.  ``info`` records what runs."""
    d8 = _solver_defaults({})
    assert isinstance(d8["solver"], diffrax.Dopri8) and (d8["rtol"], d8["atol"], d8["engine"]) == (7e-9, 7e-9, "lean")
    assert isinstance(_solver_defaults({"solver": None, "max_steps": 10})["solver"], diffrax.Dopri8)
    assert _solver_defaults({"rtol": 1e-10}) == {"rtol": 1e-10, "engine": "lean"}  # Tsit5, its atol 1e-8
    assert _solver_defaults({"atol": 1e-9}) == {"atol": 1e-9, "engine": "lean"}
    scale = sj.GIMBAL_TOLERANCE_SCALE
    assert _solver_defaults({"tolerance_scale": scale}) == {"tolerance_scale": scale, "engine": "lean"}
    kv = diffrax.Kvaerno5()
    assert _solver_defaults({"solver": kv}) == {"solver": kv}  # diffeqsolve: lean takes explicit RK only
    assert _solver_defaults({"engine": "diffrax"})["engine"] == "diffrax"
    assert isinstance(_solver_defaults({"engine": "diffrax"})["solver"], diffrax.Dopri8)
    assert _solver_defaults({"adaptive": False, "dt0": 1e-5}) == {"adaptive": False, "dt0": 1e-5}
    settings = sj.SolverSettings(solver=kv, rtol=1e-9)
    assert _solver_defaults({"settings": settings}) == {"settings": settings}
    st = _resolved_settings({"settings": settings, "atol": 1e-11})
    assert st.solver is kv and (st.rtol, st.atol, st.engine) == (1e-9, 1e-11, "diffrax")
    with pytest.raises(TypeError, match="unknown option.*rtl"):
        _resolved_settings({"rtl": 1e-9})


def test_parameter_sweep_over_sigma0_has_its_column_and_matches_the_grid(grid_sweep):
    """Fixed inputs (3000 rpm), four values of sigma0.  Same structure as the grid (one swept
    parameter, four points, same solver settings), so it reuses the grid's compiled function."""
    p = sj.paper_params()
    sigma0 = np.array([1e5, 2e5, 3e5, 4e5])
    res = sweep(
        p,
        sj.Inputs.constant(3000.0),
        sigma0,
        name="sigma0",
        ts=TS,
        t_stable=T_STABLE,
        max_steps=FAIL_MAX_STEPS,
        progress=False,
    )
    assert res.names == ("friction.sigma0",)
    assert list(res.table) == ["point", "friction.sigma0_N_per_rad", *STATUS, *FIGURE_COLUMNS]
    assert list(res.table["friction.sigma0_N_per_rad"]) == list(sigma0)
    assert res.table["ok"].all(), res.describe_failures()
    assert_close(res.table["flywheel_frequency_Hz"], 50.0, rtol=1e-15, what="fixed 3000 rpm")
    for col in FIGURE_COLUMNS:
        assert np.all(np.isfinite(res.table[col])), col
    # A stiffer contact (larger sigma0) damps the gimbal-rate fluctuation.
    assert np.all(np.diff(res.table["fluctuation_amplitude_deg_s"]) < 0)
    # sigma0 = 1e5 and 2e5 are the grid's 3000 rpm rows: the same solves.
    g = grid_sweep.table
    rows = np.flatnonzero(g["flywheel_speed_rpm"] == 3000.0)
    np.testing.assert_array_equal(g["num_steps"][rows], res.table["num_steps"][:2])
    for col in FIGURE_COLUMNS:
        assert_close(g[col][rows], res.table[col][:2], rtol=1e-12, what=col)


def test_grid_is_the_outer_product_with_both_columns(grid_sweep):
    t = grid_sweep.table
    assert grid_sweep.names == ("flywheel_speed_rpm", "friction.sigma0")
    assert grid_sweep.value_columns == ("flywheel_speed_rpm", "friction.sigma0_N_per_rad")
    assert list(t) == ["point", "flywheel_speed_rpm", "friction.sigma0_N_per_rad", *STATUS, *FIGURE_COLUMNS]
    assert list(t["point"]) == [0, 1, 2, 3]
    assert list(t["flywheel_speed_rpm"]) == [3000.0, 3000.0, 6000.0, 6000.0]  # first name slowest
    assert list(t["friction.sigma0_N_per_rad"]) == [1e5, 2e5, 1e5, 2e5]
    assert_close(t["flywheel_frequency_Hz"], np.array([50.0, 50.0, 100.0, 100.0]), rtol=1e-15, what="f0")


def test_failed_points_are_kept_with_their_status(grid_sweep):
    t = grid_sweep.table
    assert len(grid_sweep) == 4, "failed points must not be dropped"
    assert list(t["ok"]) == [True, True, False, False]
    assert list(grid_sweep.failed) == [2, 3]
    assert np.all(t["result"][:2] == 0) and np.all(t["result"][2:] != 0)
    # max_steps counts accepted and rejected steps
    assert np.all(t["num_steps"][2:] + t["num_rejected_steps"][2:] == FAIL_MAX_STEPS)
    for col in FIGURE_COLUMNS[1:]:
        assert np.all(np.isnan(t[col][2:])), f"{col}: a failed point must have NaN figures"
        assert np.all(np.isfinite(t[col][:2])), f"{col}: the successful points keep their figures"
    assert "max_steps" in grid_sweep.message(2)
    text = grid_sweep.describe_failures()
    assert text.startswith("2 of 4 points failed") and "point 2" in text and "point 3" in text


def test_csv_round_trip_and_parquet(grid_sweep, tmp_path):
    path = tmp_path / "sub" / "grid.csv"
    grid_sweep.to_csv(path)
    cols = _read_csv(path)
    assert list(cols) == list(grid_sweep.table)
    for k, v in grid_sweep.table.items():
        np.testing.assert_array_equal(cols[k], np.asarray(v, dtype=np.float64), err_msg=k)  # NaN == NaN here
    assert not [f for f in os.listdir(path.parent) if f.startswith(".tmp-")], "temporary file left behind"
    try:
        import pandas  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pandas and pyarrow"):
            grid_sweep.to_parquet(tmp_path / "grid.parquet")
    else:
        grid_sweep.to_parquet(tmp_path / "grid.parquet")
        df = pandas.read_parquet(tmp_path / "grid.parquet")
        assert list(df.columns) == list(grid_sweep.table)


def test_bad_sweeps_fail_before_any_solve():
    p = sj.paper_params()
    with pytest.raises(KeyError, match="flywheel_speed_rpm"):
        sweep(p, None, [1.0], name="sigma_zero", ts=TS, t_stable=T_STABLE)
    with pytest.raises(sj.ParameterError, match=r"sweep point 1 \(friction.sigma0=-1\)"):
        sweep(p, None, [1e5, -1.0], name="sigma0", ts=TS, t_stable=T_STABLE)
    with pytest.raises(sj.InputError, match="sweep point 1"):
        sweep(p, None, [3000.0, -5.0], ts=TS, t_stable=T_STABLE)
    with pytest.raises(ValueError, match="t_stable"):
        sweep(p, None, [3000.0], ts=TS, t_stable=0.2)
    with pytest.raises(TypeError, match="fixed sgcmg_jax.Inputs"):
        sweep(p, lambda v: sj.Inputs.constant(), [1e5], name="sigma0", ts=TS, t_stable=T_STABLE)
    assert unit_suffix("N m s/rad") == "N_m_s_per_rad" and unit_suffix("rad/s") == "rad_s"
    assert unit_suffix("kg m^2") == "kg_m2" and unit_suffix("1") == ""
    assert value_column("bearing.preload") == "bearing.preload_N" and value_column("bearing.Z") == "bearing.Z"


def test_make_inputs_need_not_be_traceable():
    """A make_inputs that calls float() on its value is called point by point and stacked."""
    speeds = np.array([3000.0, 4500.0])
    traced = _batched_inputs(lambda rpm: sj.Inputs.constant(rpm), speeds)
    by_point = _batched_inputs(lambda rpm: sj.Inputs.constant(float(rpm)), speeds)
    for x, y in zip(jax.tree_util.tree_leaves(traced), jax.tree_util.tree_leaves(by_point)):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(traced.flywheel_speed_rpm.values[:, 0], speeds)


# slow for CI's 12-minute budget (140 s of CPU under load): test_multihost's two-process sweep runs
# the sharded path over two devices in CI and compares it with the unsharded sweep
@pytest.mark.slow
def test_sharded_sweep_equals_unsharded_on_two_devices(tmp_path):
    """Two virtual CPU devices in a fresh process (the device count is fixed at JAX start-up).
    chunk_size=3: the sharded chunk is padded to 4 (a multiple of the devices), the unsharded sweep
    runs 3 + 1 padded.  The integration is identical (equal step counts, bitwise equal extrema);
    the per-device batch makes XLA round the analysis' sums differently (~1e-16 relative), so
    floats are compared at 1e-12.  The default (shard=None) must shard here, as there are two
    devices: the same program as shard=True (bitwise equal table), and equal to the unsharded one.

    Then a regression test for a hang, with 32 points per device: jaxlib 0.10.2 runs a batched
    LAPACK call (the harmonic fit's least squares) by blocking a thread of the CPU client's pool
    until the chunks of its batch finish; with two devices on a 2-thread pool both threads could
    block at once and the sweep never returned (4 of 4 tries hung, 3 of them in the first call,
    before the figures were taken one point at a time).  The hang depends on timing, so that sweep
    runs three times; a hang fails at the subprocess timeout.  (Against the unsharded sweep in
    chunks of 32 this one is not compared at rounding level: a single-device batch of 32 is
    vectorised differently from one of 4 or a device's 32, which moves 14 of 64 points by up to 8
    steps, so the figures then agree to the solver tolerance only.)"""
    a, b, c = tmp_path / "sharded.csv", tmp_path / "plain.csv", tmp_path / "default.csv"
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {REPO!r})
        import jax, numpy as np
        import sgcmg_jax as sj
        from sgcmg_jax._sweep import sweep
        assert len(jax.devices()) == 2, jax.devices()
        p, ts, rpm = sj.paper_params(), np.linspace(0.0, 0.1, 101), np.array([3000.0, 4000.0, 5000.0, 6000.0])
        for shard, path in ((True, {str(a)!r}), (False, {str(b)!r}), (None, {str(c)!r})):
            kw = {{}} if shard is None else dict(shard=shard)
            res = sweep(p, None, rpm, ts=ts, t_stable=0.05, chunk_size=3, progress=False, **kw)
            sharded = shard is not False
            assert res.info["devices"] == (2 if sharded else 1), (shard, res.info)
            assert res.info["chunk_size"] == (4 if sharded else 3), (shard, res.info)
            res.to_csv(path)
        many = np.linspace(1000.0, 6000.0, 64)
        first = None
        for _ in range(3):
            res = sweep(p, None, many, ts=ts, t_stable=0.05, chunk_size=64, progress=False)
            assert res.info["devices"] == 2 and res.table["ok"].all(), res.info
            first = first or res
            for k, v in res.table.items():
                assert np.array_equal(v, first.table[k], equal_nan=True), k  # same program, same values
        print("ok")
    """)
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    try:
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"the two-device sweeps hung (no result after {exc.timeout} s)") from None
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-3000:]
    sa, sb, sc = _read_csv(a), _read_csv(b), _read_csv(c)
    assert list(sa) == list(sb) == list(sc)
    assert sa["ok"].all() and len(sa["ok"]) == 4
    for col in sa:
        np.testing.assert_array_equal(sc[col], sa[col], err_msg=f"default vs shard=True: {col}")
        if col in ("point", "flywheel_speed_rpm", *STATUS):
            np.testing.assert_array_equal(sa[col], sb[col], err_msg=col)
        else:
            assert_close(sa[col], sb[col], rtol=1e-12, what=f"sharded vs unsharded {col}")


def test_cli_writes_csv_with_units_and_reports_failures(grid_sweep, tmp_path, capsys):
    from sgcmg_cli.main import main

    out = tmp_path / "cli.csv"
    argv = [
        "sweep",
        "--rpm-min",
        "3000",
        "--rpm-max",
        "6000",
        "--n",
        "2",
        "--param",
        "sigma0",
        "--values",
        "1e5,2e5",
        "--duration",
        "0.2",
        "--t-stable",
        "0.1",
        "--max-steps",
        str(FAIL_MAX_STEPS),
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    stdout = capsys.readouterr().out
    assert f"wrote {out} (4 rows" in stdout
    assert "2 of 4 points failed" in stdout and "point 2 (flywheel_speed_rpm=6000" in stdout
    with open(out, encoding="utf-8") as fh:
        header = fh.readline().rstrip("\n").split(",")
    assert header == [
        "point",
        "flywheel_speed_rpm",
        "friction.sigma0_N_per_rad",
        "ok",
        "result",
        "num_steps",
        "num_rejected_steps",
        "flywheel_frequency_Hz",
        "fluctuation_amplitude_deg_s",
        "fluctuation_std_deg_s",
        "harmonic_1x_deg_s",
        "harmonic_2x_deg_s",
        "harmonic_3x_deg_s",
        "k_phi_mean_N_m_per_rad",
        "k_phi_amplitude_N_m_per_rad",
        "phi_transient_length_s",
    ]
    cols = _read_csv(out)
    for k, v in grid_sweep.table.items():
        np.testing.assert_array_equal(cols[k], np.asarray(v, dtype=np.float64), err_msg=k)
    # Argument errors are reported, not raised.
    assert main(["sweep", "--values", "1,2", "--out", str(out)]) == 2
    assert "need --param" in capsys.readouterr().err
