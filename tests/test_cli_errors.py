"""The CLI turns the project's own errors into exit status 2 with the message, and nothing else."""

from __future__ import annotations

import pytest

from sgcmg_cli import main as cli


def test_an_empty_folder_names_the_folder_and_creates_no_output(tmp_path, capsys):
    empty = tmp_path / "logs"
    empty.mkdir()
    out = tmp_path / "out"
    assert cli.main(["fit", str(empty), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(empty) in err and "no logs" in err
    assert not out.exists(), "--out must not be created before the logs are checked"


def test_a_bad_log_creates_no_output_folder(tmp_path, capsys):
    (tmp_path / "a.csv").write_text("time_s,gimbal_angle_rad\n0,0\n")
    out = tmp_path / "out"
    assert cli.main(["fit", str(tmp_path / "a.csv"), "--out", str(out)]) == 2
    assert "a.json" in capsys.readouterr().err  # the missing sidecar is named
    assert not out.exists()


def test_a_programming_error_is_not_reported_as_bad_input(tmp_path, monkeypatch):
    """A bug (here a KeyError from inside the library) keeps its traceback: exit status 2 means
    the user's input was wrong, and a bug must not read as that."""
    import sgcmg_jax as sj

    def broken(*a, **kw):
        raise KeyError("a bug")

    monkeypatch.setattr(sj.Inputs, "constant", staticmethod(broken))
    with pytest.raises(KeyError, match="a bug"):
        cli.main(["simulate", "--duration", "0.01", "--out", str(tmp_path / "s.csv")])


@pytest.fixture(scope="module")
def motor_off_log(tmp_path_factory):
    from identification import synthesize

    desc = {"experiment": "motor_off", "duration_s": 0.25, "flywheel_speed_rpm": 4000, "drive": {"voltage_V": 0}}
    return synthesize(None, desc, tmp_path_factory.mktemp("log") / "m")


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["fit", "LOG", "--fix", "sigma0=abc"], "not a number"),
        (["fit", "LOG", "--bounds", "sigma0=1e4"], "NAME=LO:HI"),
        (["fit", "LOG", "--free", "sigma9"], "sigma9"),
    ],
)
def test_bad_fit_options_exit_2_with_the_option_named(tmp_path, capsys, argv, needle, motor_off_log):
    argv = [str(motor_off_log.path) if x == "LOG" else x for x in argv] + ["--out", str(tmp_path / "o"), "--no-plots"]
    assert cli.main(argv) == 2
    assert needle in capsys.readouterr().err
