"""The ``sgcmg`` command line: help, the CSV/plot outputs against independent computations, errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from helpers import assert_close
from helpers import read_csv as _read_csv

import sgcmg_jax as sj
from sgcmg_cli.main import main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _header(path) -> list[str]:
    with open(path, encoding="utf-8") as fh:
        return fh.readline().rstrip("\n").split(",")


def _assert_png(path):
    assert path.is_file(), f"no plot written at {path}"
    assert path.read_bytes()[:8] == PNG_MAGIC, f"{path} is not a PNG"


# ------------------------------------------------------------------------------------------------
# --help


@pytest.mark.parametrize(
    "argv, expected",
    [
        ([], ["simulate", "campbell", "stiffness"]),
        (["simulate"], ["--params", "--rpm", "--duration", "--dt-out", "--model", "--rtol", "--out", "--plot"]),
        (["campbell"], ["--params", "--rpm-min", "--rpm-max", "--n", "--stiffness", "--form", "--out", "--plot"]),
        (["stiffness"], ["--params", "--vs", "--load-max", "--gimbal-rates-deg-s", "--n", "--out", "--plot"]),
    ],
    ids=["top", "simulate", "campbell", "stiffness"],
)
def test_help_exits_zero_and_lists_options(argv, expected, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: sgcmg")
    for opt in expected:
        assert opt in out, f"help of {argv or 'sgcmg'} does not mention {opt}"


def test_missing_command_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2
    assert "COMMAND" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------
# simulate


def test_simulate_writes_csv_with_units_equal_to_simulate(tmp_path):
    csv, png = tmp_path / "tmp" / "x.csv", tmp_path / "tmp" / "x.png"
    assert main(["simulate", "--duration", "0.05", "--out", str(csv), "--plot", str(png)]) == 0
    assert _header(csv) == [
        "time_s",
        "gimbal_angle_rad",
        "gimbal_rate_rad_s",
        "phi_rad",
        "psi_rad",
        "xi_rad",
        "k_phi_N_m_per_rad",
        "T_z_N_m",
        "w_st_rad_s",
    ]
    cols = _read_csv(csv)
    ts = np.linspace(0.0, 0.05, 51)  # --dt-out default 1e-3
    assert_close(cols["time_s"], ts, rtol=0, atol=1e-15, what="time_s")

    # The same settings through the library: paper parameters, Table 2 drive at 4500 rpm, at rest.
    # (max_steps as the CLI's default only to share its compiled solve; it does not change values.)
    traj = sj.simulate(sj.paper_params(), sj.Inputs.constant(4500.0), ts, rtol=1e-8, max_steps=2_000_000)
    assert_close(cols["gimbal_rate_rad_s"], np.asarray(traj.omega), rtol=1e-12, atol=1e-15, what="gimbal rate")
    assert_close(cols["gimbal_angle_rad"], np.asarray(traj.theta), rtol=1e-12, atol=1e-15, what="gimbal angle")
    assert_close(cols["phi_rad"], np.asarray(traj.phi), rtol=1e-12, atol=1e-20, what="phi")
    assert np.max(np.abs(cols["gimbal_rate_rad_s"])) > 0.1, "the USM should have spun the gimbal up"
    assert np.all(cols["k_phi_N_m_per_rad"] > 0)
    _assert_png(png)


# ------------------------------------------------------------------------------------------------
# campbell


def test_campbell_constant_stiffness_equals_closed_form(tmp_path):
    csv, png = tmp_path / "c.csv", tmp_path / "c.png"
    argv = ["campbell", "--n", "5", "--stiffness", "constant", "--out", str(csv), "--plot", str(png)]
    assert main(argv) == 0
    cols = _read_csv(csv)
    assert list(cols) == ["flywheel_speed_rpm", "k_phi_N_m_per_rad", "backward_Hz", "forward_Hz", "excitation_1x_Hz"]

    rpm = np.linspace(0.0, 6000.0, 5)  # --rpm-min/--rpm-max defaults
    k, i_p, i_r = 1.9e5, 5.46e-3, 2.9e-3  # k_phi_normal, Table 1
    a = rpm * 2 * math.pi / 60 * i_p / (2 * i_r)
    root = np.sqrt(a**2 + k / i_r)
    # omega = a +- sqrt(a^2 + k/I_r): forward a + root, backward |a - root| = root - a (rad/s -> Hz)
    assert_close(cols["flywheel_speed_rpm"], rpm, rtol=1e-15, what="rpm")
    assert_close(cols["k_phi_N_m_per_rad"], np.full(5, k), rtol=1e-15, what="k_phi")
    assert_close(cols["forward_Hz"], (a + root) / (2 * math.pi), rtol=1e-12, what="forward whirl")
    assert_close(cols["backward_Hz"], (root - a) / (2 * math.pi), rtol=1e-12, what="backward whirl")
    assert_close(cols["excitation_1x_Hz"], rpm / 60, rtol=1e-15, what="1x")
    _assert_png(png)


# ------------------------------------------------------------------------------------------------
# stiffness


def test_stiffness_vs_load(tmp_path):
    csv, png = tmp_path / "kl.csv", tmp_path / "kl.png"
    assert (
        main(["stiffness", "--vs", "load", "--n", "11", "--load-max", "50", "--out", str(csv), "--plot", str(png)]) == 0
    )
    cols = _read_csv(csv)
    assert list(cols) == ["radial_load_N", "k_radial_N_per_m", "k_phi_N_m_per_rad"]
    assert_close(cols["radial_load_N"], np.linspace(0.0, 50.0, 11), rtol=1e-15, what="load")
    for name in ("k_radial_N_per_m", "k_phi_N_m_per_rad"):
        v = cols[name]
        assert np.all(np.isfinite(v)) and np.all(v > 0), name
        assert np.all(np.diff(v) > 0), f"{name} should stiffen with load (Hertz, F^(1/3))"
    # k_phi = k_radial l^2 / 2 (l = 0.1 m)
    assert_close(cols["k_phi_N_m_per_rad"], cols["k_radial_N_per_m"] * 0.1**2 / 2, rtol=1e-12, what="k_phi vs k")
    _assert_png(png)


def test_stiffness_vs_speed(tmp_path):
    csv = tmp_path / "ks.csv"
    assert main(["stiffness", "--vs", "speed", "--n", "7", "--gimbal-rates-deg-s", "0,60", "--out", str(csv)]) == 0
    cols = _read_csv(csv)
    assert list(cols) == ["flywheel_speed_rpm", "k_phi_at_0_deg_s_N_m_per_rad", "k_phi_at_60_deg_s_N_m_per_rad"]
    assert_close(cols["flywheel_speed_rpm"], np.linspace(0.0, 6000.0, 7), rtol=1e-15, what="rpm")
    k0, k60 = cols["k_phi_at_0_deg_s_N_m_per_rad"], cols["k_phi_at_60_deg_s_N_m_per_rad"]
    for v in (k0, k60):
        assert np.all(np.isfinite(v)) and np.all(v > 0)
    # at a gimbal rate the gyroscopic load stiffens the bearing with speed; at rest it barely moves
    assert np.all(np.diff(k60) > 0)
    assert np.all(k60[1:] > k0[1:])


# ------------------------------------------------------------------------------------------------
# bad parameter files


@pytest.mark.parametrize("command", ["simulate", "campbell", "stiffness"])
def test_parameter_file_with_coulomb_above_static_friction_exits_2(command, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"friction.F_C": 20.0}))  # F_S = 16.6 N
    out = tmp_path / "out.csv"
    assert main([command, "--params", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"sgcmg {command}: error:" in err
    assert "friction.F_C" in err and "friction.F_S" in err
    assert not out.exists()


def test_non_json_parameter_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "params.txt"
    bad.write_text("F_C = 20\n")
    assert main(["campbell", "--params", str(bad), "--out", str(tmp_path / "c.csv")]) == 2
    err = capsys.readouterr().err
    assert "not valid JSON" in err and str(bad) in err


def test_unknown_parameter_name_exits_2(tmp_path, capsys):
    bad = tmp_path / "typo.json"
    bad.write_text(json.dumps({"friction.F_Cc": 5.0}))
    assert main(["campbell", "--params", str(bad), "--out", str(tmp_path / "c.csv")]) == 2
    assert "F_Cc" in capsys.readouterr().err


def test_missing_parameter_file_exits_2(tmp_path, capsys):
    missing = tmp_path / "nowhere.json"
    assert main(["stiffness", "--params", str(missing), "--out", str(tmp_path / "k.csv")]) == 2
    assert str(missing) in capsys.readouterr().err


# Bugs found by these tests (fixed): binary parameter file, folder for a file, non-positive times.


def test_binary_parameter_file_exits_2(tmp_path, capsys):
    # e.g. the plot passed by mistake as --params
    bad = tmp_path / "plot.png"
    bad.write_bytes(PNG_MAGIC + bytes(range(256)))
    assert main(["campbell", "--params", str(bad), "--out", str(tmp_path / "c.csv")]) == 2
    assert str(bad) in capsys.readouterr().err


@pytest.mark.parametrize("where", ["params", "out"])
def test_directory_instead_of_a_file_exits_2(where, tmp_path, capsys):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    argv = ["campbell", "--n", "3", "--out", str(tmp_path / "c.csv")]
    argv += ["--params", str(folder)] if where == "params" else ["--out", str(folder)]
    assert main(argv) == 2
    assert str(folder) in capsys.readouterr().err


@pytest.mark.parametrize("bad", [["--dt-out", "0"], ["--duration", "-1"]], ids=["dt_out_0", "negative_duration"])
def test_simulate_rejects_nonpositive_times(bad, tmp_path, capsys):
    try:
        code = main(["simulate", *bad, "--out", str(tmp_path / "s.csv")])
    except SystemExit as exc:  # parser.error is an acceptable fix too
        code = exc.code
    assert code == 2
    assert bad[0].lstrip("-").replace("-", "_") in capsys.readouterr().err.replace("-", "_")


def test_the_friction_choices_of_the_command_line_are_the_registrys():
    """The parser is built before jax is imported, so it writes the names out: they must be the
    models' own (sgcmg_jax.GIMBAL_FRICTION, AXIS_FRICTION), every one a law of FRICTION_LAWS."""
    import sgcmg_jax as sj
    from sgcmg_cli.main import build_parser

    def choices(command):
        sub = next(a for a in build_parser()._actions if a.dest == "command")
        parser = sub.choices[command]
        return tuple(next(a for a in parser._actions if a.dest == "friction").choices)

    assert choices("simulate") == sj.GIMBAL_FRICTION
    assert choices("fit") == sj.AXIS_FRICTION
    assert set(sj.GIMBAL_FRICTION) | set(sj.AXIS_FRICTION) <= set(sj.FRICTION_LAWS)
