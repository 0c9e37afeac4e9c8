"""The "sgcmg-log/1" encoder-log format: loader checks, error messages and the exact writer."""

from __future__ import annotations

import json
import math
import pickle
import warnings

import numpy as np
import pytest
from helpers import assert_close

from identification.logs._gimbal_rules import LOG_FORMAT
from identification.logs._gimballog import GimbalLog, load_log, write_log
from identification.logs._load import load_logs
from identification.logs._logio import LogError, LogWarning, file_sha256

N = 300
DT = 1e-3
DRIVE = {"drive_frequency_Hz": 45000.0, "drive_voltage_V": 200.0, "drive_phase_rad": 0.5}


def base_columns(n: int = N) -> dict[str, np.ndarray]:
    t = np.arange(n) * DT
    return {
        "time_s": t,
        "gimbal_angle_rad": 0.1 * t + 1e-4 * np.sin(40 * t),
        "flywheel_speed_rpm": np.full(n, 4000.0),
    }


def base_sidecar() -> dict:
    return {
        "format": LOG_FORMAT,
        "sample_period_s": DT,
        "label": "unit test",
        "experiment": "constant_rate",
        "constant_inputs": dict(DRIVE),
    }


def make(tmp_path, *, columns=None, sidecar=None, edit=None, name="log", sidecar_text=None):
    """Write NAME.csv + NAME.json by hand (not through write_log) and return the csv path.

    ``edit(lines)`` may change the list of text lines (index 0 is the header, file line 1).
    """
    columns = base_columns() if columns is None else columns
    names = list(columns)
    rows = zip(*(np.asarray(columns[k]).tolist() for k in names))
    lines = [",".join(names)] + [",".join(repr(x) for x in r) for r in rows]
    if edit is not None:
        lines = edit(lines)
    csv_path = tmp_path / f"{name}.csv"
    csv_path.write_text("".join(line + "\n" for line in lines))
    if sidecar_text is None:
        sidecar_text = json.dumps(base_sidecar() if sidecar is None else sidecar, indent=2)
    if sidecar_text is not False:
        (tmp_path / f"{name}.json").write_text(sidecar_text)
    return csv_path


def set_cell(line_no: int, col: int, text: str):
    def edit(lines):
        cells = lines[line_no - 1].split(",")
        cells[col] = text
        lines[line_no - 1] = ",".join(cells)
        return lines

    return edit


def expect(path, *, file=None, line=None, column=None, contains=(), **kwargs) -> LogError:
    with pytest.raises(LogError) as info:
        load_log(path, **kwargs)
    err = info.value
    msg = str(err)
    file = path if file is None else file
    assert msg.startswith(str(file)), msg
    assert "Fix:" in msg, msg
    if line is not None:
        assert err.line == line and f"line {line}" in msg, msg
    if column is not None:
        assert err.column == column and f"column {column}" in msg, msg
    for text in contains:
        assert text in msg, msg
    return err


# ------------------------------------------------------------------------------------------- good logs


def test_minimal_log_loads(tmp_path):
    log = load_log(make(tmp_path))
    cols = base_columns()
    assert isinstance(log, GimbalLog) and log.n_samples == N and len(log) == N
    assert_close(log.t, cols["time_s"], rtol=0, what="t")
    assert_close(log.theta, cols["gimbal_angle_rad"], rtol=0, what="theta")
    assert_close(log.duration, (N - 1) * DT, what="duration")
    assert log.label == "unit test" and log.experiment == "constant_rate"
    assert log.gimbal_rate is None and log.reference_rate is None
    assert log.encoder_counts_per_rev is None and log.encoder_resolution_rad is None
    assert log.metadata == base_sidecar()
    assert log.sha256 == file_sha256(tmp_path / "log.csv")
    assert log.sidecar_sha256 == file_sha256(tmp_path / "log.json")
    assert not log.t.flags.writeable


def test_path_forms(tmp_path):
    make(tmp_path)
    a = load_log(tmp_path / "log.csv")
    b = load_log(tmp_path / "log.json")
    c = load_log(str(tmp_path / "log"))
    assert a.sha256 == b.sha256 == c.sha256
    assert [x.label for x in load_logs([tmp_path / "log.csv", tmp_path / "log"])] == ["unit test"] * 2
    assert len(load_logs(tmp_path)) == 1


def test_constant_inputs_expansion(tmp_path):
    cols = base_columns()
    del cols["flywheel_speed_rpm"]
    cols["drive_voltage_V"] = np.linspace(100.0, 300.0, N)
    side = base_sidecar()
    side["constant_inputs"] = {"flywheel_speed_rpm": 5000, "drive_frequency_Hz": 45000.0, "drive_phase_rad": -0.25}
    log = load_log(make(tmp_path, columns=cols, sidecar=side))
    assert log.flywheel_speed_rpm.shape == (N,) and log.flywheel_speed_rpm.dtype == np.float64
    assert_close(log.flywheel_speed_rpm, 5000.0, rtol=0, what="flywheel")
    assert_close(log.drive_frequency_Hz, np.full(N, 45000.0), rtol=0, what="frequency")
    assert_close(log.drive_phase_rad, np.full(N, -0.25), rtol=0, what="phase")
    assert_close(log.drive_voltage_V, cols["drive_voltage_V"], rtol=0, what="voltage column")


def test_counts_log_converted_to_rad(tmp_path):
    cpr = 4096
    counts = np.arange(N) // 3 - 40
    cols = {"time_s": np.arange(N) * DT, "gimbal_angle_counts": counts, "flywheel_speed_rpm": np.full(N, 4000.0)}
    side = base_sidecar() | {"encoder_counts_per_rev": cpr}
    log = load_log(make(tmp_path, columns=cols, sidecar=side))
    assert log.encoder_counts_per_rev == cpr
    assert_close(log.encoder_resolution_rad, 2 * math.pi / cpr, what="resolution")
    assert_close(log.theta, counts * (2 * math.pi / cpr), rtol=1e-15, what="theta from counts")
    assert np.array_equal(log.theta_counts, counts)


def test_optional_rate_columns_and_extension_keys(tmp_path):
    cols = base_columns()
    cols["gimbal_rate_rad_s"] = np.full(N, 0.1)
    cols["reference_rate_rad_s"] = np.full(N, 0.105)
    side = base_sidecar() | {
        "x_operator": "A. N. Other",
        "speed_loop": {"kp": 0.5, "ki": 2.0, "actuator": "phase"},
        "notes": "free text",
        "synthetic": False,
    }
    log = load_log(make(tmp_path, columns=cols, sidecar=side))
    assert_close(log.gimbal_rate, 0.1, rtol=0, what="rate")
    assert_close(log.reference_rate, 0.105, rtol=0, what="reference")
    assert log.metadata["x_operator"] == "A. N. Other"


def test_slow_flywheel_is_fine_but_rad_s_warns(tmp_path):
    cols = base_columns()
    cols["flywheel_speed_rpm"] = np.full(N, 400.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_log(make(tmp_path, columns=cols, name="slow"))
    cols["flywheel_speed_rpm"] = np.full(N, 4000 * 2 * math.pi / 60)
    with pytest.warns(LogWarning, match="rad/s"):
        load_log(make(tmp_path, columns=cols, name="rads"))


def test_write_read_round_trip_is_exact_and_loading_changes_nothing(tmp_path):
    rng = np.random.default_rng(0)
    t = 12.5 + np.arange(N) * DT
    theta = np.cumsum(rng.normal(0, 1e-3, N))
    speed = 4000 + rng.normal(0, 3, N)
    phase = rng.uniform(-np.pi, np.pi, N)
    rate = rng.normal(0, 0.1, N)
    true = {"sigma0": np.float64(2e5), "F_C": 10.0, "vec": np.array([1.0, 2.0])}
    written = write_log(
        tmp_path / "rt",
        t=t,
        theta=theta,
        flywheel_speed_rpm=speed,
        drive=dict(frequency_Hz=45000.0, voltage_V=200.0, phase_rad=phase),
        gimbal_rate=rate,
        sample_period_s=DT,
        label="rt",
        experiment="reversal",
        notes="round trip",
        synthetic=True,
        true_params=true,
        speed_loop={"kp": 1.0, "ki": 3.0, "actuator": "phase"},
        extra={"x_seed": 0},
    )
    csv_path, json_path = tmp_path / "rt.csv", tmp_path / "rt.json"
    before = (file_sha256(csv_path), file_sha256(json_path))
    log = load_log(csv_path)
    assert (file_sha256(csv_path), file_sha256(json_path)) == before
    assert (log.sha256, log.sidecar_sha256) == before == (written.sha256, written.sidecar_sha256)
    for got, want in [
        (log.t, t),
        (log.theta, theta),
        (log.flywheel_speed_rpm, speed),
        (log.drive_phase_rad, phase),
        (log.gimbal_rate, rate),
    ]:
        assert np.array_equal(got, want)  # bit-exact, not just close
    assert_close(log.drive_frequency_Hz, 45000.0, rtol=0, what="constant frequency")
    assert log.metadata["true_params"] == {"sigma0": 2e5, "F_C": 10.0, "vec": [1.0, 2.0]}
    assert log.metadata["synthetic"] is True and log.experiment == "reversal"
    # A loaded log written again gives the same bytes.
    again = write_log(tmp_path / "copy.csv", log)
    assert again.sha256 == log.sha256 and again.sidecar_sha256 == log.sidecar_sha256


def test_write_counts_as_integers(tmp_path):
    counts = np.arange(N) - 7
    write_log(
        tmp_path / "c",
        t=np.arange(N) * DT,
        theta_counts=counts,
        encoder_counts_per_rev=1000,
        flywheel_speed_rpm=4000,
        drive=DRIVE,
    )
    text = (tmp_path / "c.csv").read_text().splitlines()
    assert text[0] == "time_s,gimbal_angle_counts" and text[1] == "0.0,-7"
    log = load_log(tmp_path / "c.csv")
    assert np.array_equal(log.theta_counts, counts)
    assert_close(log.theta, counts * 2 * math.pi / 1000, rtol=1e-15, what="theta")


def test_write_refuses_to_overwrite(tmp_path):
    kw = dict(t=np.arange(N) * DT, theta=np.zeros(N), flywheel_speed_rpm=4000.0, drive=DRIVE)
    write_log(tmp_path / "w", **kw)
    before = file_sha256(tmp_path / "w.csv")
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write_log(tmp_path / "w", **(kw | {"theta": np.ones(N)}))
    assert file_sha256(tmp_path / "w.csv") == before
    (tmp_path / "w.csv").unlink()
    with pytest.raises(FileExistsError, match=r"w\.json"):  # the sidecar alone also blocks
        write_log(tmp_path / "w", **kw)
    write_log(tmp_path / "w", **(kw | {"theta": np.ones(N)}), overwrite=True)
    assert_close(load_log(tmp_path / "w").theta, 1.0, rtol=0, what="overwritten")


def test_write_validates_before_writing(tmp_path):
    theta = np.zeros(N)
    theta[5] = np.nan
    with pytest.raises(LogError, match="nothing was written"):
        write_log(tmp_path / "bad", t=np.arange(N) * DT, theta=theta, flywheel_speed_rpm=4000.0, drive=DRIVE)
    assert not (tmp_path / "bad.csv").exists() and not (tmp_path / "bad.json").exists()


def test_package_reexports():
    import identification

    if getattr(identification, "__file__", None) is None:
        pytest.skip(
            "identification resolves as a namespace package: the editable install predates "
            "identification/__init__.py (re-run `pip install -e .`)"
        )
    from identification import GimbalLog as G
    from identification import LogError as E
    from identification import load_log as L
    from identification import load_logs as LL
    from identification import write_log as W

    assert (G, E, L, LL, W) == (GimbalLog, LogError, load_log, load_logs, write_log)


def test_log_error_pickles(tmp_path):
    err = expect(make(tmp_path, edit=set_cell(4, 1, "abc")), line=4)
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == str(err) and back.line == 4


# ------------------------------------------------------------------------------------------- files


def test_file_missing(tmp_path):
    expect(tmp_path / "nope.csv", contains=["log file not found"])


def test_folder_instead_of_log(tmp_path):
    expect(tmp_path, contains=["folder", "load_logs"])


def test_sidecar_missing(tmp_path):
    path = make(tmp_path, sidecar_text=False)
    expect(path, file=tmp_path / "log.json", contains=["sidecar file not found", "log.json"])


def test_sidecar_not_json(tmp_path):
    text = '{\n  "format": "sgcmg-log/1",\n  "sample_period_s": 0.001,\n}\n'
    # the position the parser reports: Python 3.11/3.12 at the closing brace (line 4), 3.13 at the
    # trailing comma (line 3); the error must carry whichever this interpreter's json reports
    with pytest.raises(json.JSONDecodeError) as parsed:
        json.loads(text)
    assert parsed.value.lineno in (3, 4)
    expect(
        make(tmp_path, sidecar_text=text),
        file=tmp_path / "log.json",
        line=parsed.value.lineno,
        column=parsed.value.colno,
        contains=["not valid JSON"],
    )


def test_sidecar_missing_format(tmp_path):
    side = base_sidecar()
    del side["format"]
    expect(make(tmp_path, sidecar=side), file=tmp_path / "log.json", contains=["no 'format'", LOG_FORMAT])


def test_sidecar_wrong_format(tmp_path):
    side = base_sidecar() | {"format": "sgcmg-log/2"}
    expect(make(tmp_path, sidecar=side), file=tmp_path / "log.json", contains=["'sgcmg-log/2'", LOG_FORMAT])


def test_sidecar_missing_sample_period(tmp_path):
    side = base_sidecar()
    del side["sample_period_s"]
    expect(make(tmp_path, sidecar=side), file=tmp_path / "log.json", contains=["sample_period_s"])


def test_sidecar_unknown_key(tmp_path):
    side = base_sidecar() | {"sample_period": 0.001}
    expect(
        make(tmp_path, sidecar=side),
        file=tmp_path / "log.json",
        contains=["unknown sidecar key 'sample_period'", "did you mean 'sample_period_s'", "x_"],
    )


def test_sidecar_bad_counts_per_rev(tmp_path):
    side = base_sidecar() | {"encoder_counts_per_rev": 4096.5}
    expect(make(tmp_path, sidecar=side), file=tmp_path / "log.json", contains=["integer > 0"])


def test_sidecar_constant_input_in_wrong_unit(tmp_path):
    side = base_sidecar()
    side["constant_inputs"]["drive_frequency_kHz"] = side["constant_inputs"].pop("drive_frequency_Hz") / 1000
    err = expect(make(tmp_path, sidecar=side), file=tmp_path / "log.json", contains=["'drive_frequency_kHz'", "Hz"])
    assert "multiply by 1000" in err.fix


def test_empty_file(tmp_path):
    expect(make(tmp_path, edit=lambda lines: []), contains=["empty"])


def test_header_only(tmp_path):
    expect(make(tmp_path, edit=lambda lines: lines[:1]), line=2, contains=["no data rows"])


# ------------------------------------------------------------------------------------------- header


def test_missing_time_column(tmp_path):
    cols = base_columns()
    del cols["time_s"]
    expect(make(tmp_path, columns=cols), line=1, contains=["time_s is missing"])


def test_missing_angle_column(tmp_path):
    cols = base_columns()
    del cols["gimbal_angle_rad"]
    expect(make(tmp_path, columns=cols), line=1, contains=["gimbal_angle_rad or gimbal_angle_counts"])


def test_missing_flywheel_speed(tmp_path):
    cols = base_columns()
    del cols["flywheel_speed_rpm"]
    expect(make(tmp_path, columns=cols), line=1, contains=["flywheel_speed_rpm", "constant_inputs"])


def test_missing_drive_input(tmp_path):
    side = base_sidecar()
    del side["constant_inputs"]["drive_voltage_V"]
    expect(make(tmp_path, sidecar=side), line=1, contains=["drive_voltage_V", "constant_inputs"])


def test_input_both_column_and_constant(tmp_path):
    cols = base_columns() | {"drive_phase_rad": np.zeros(N)}
    expect(make(tmp_path, columns=cols), line=1, column="drive_phase_rad", contains=["given twice"])


def test_both_angle_columns(tmp_path):
    cols = base_columns() | {"gimbal_angle_counts": np.arange(N)}
    side = base_sidecar() | {"encoder_counts_per_rev": 4096}
    expect(make(tmp_path, columns=cols, sidecar=side), line=1, contains=["exactly one"])


def test_counts_without_counts_per_rev(tmp_path):
    cols = base_columns()
    cols["gimbal_angle_counts"] = np.arange(N)
    del cols["gimbal_angle_rad"]
    expect(make(tmp_path, columns=cols), line=1, column="gimbal_angle_counts", contains=["encoder_counts_per_rev"])


def test_unknown_column_time_ms(tmp_path):
    cols = base_columns()
    cols = {"time_ms": cols.pop("time_s") * 1000, **cols}
    err = expect(
        make(tmp_path, columns=cols),
        line=1,
        column="time_ms",
        contains=["unknown column 'time_ms'", "time_s", "gimbal_angle_rad, gimbal_angle_counts", "ms"],
    )
    assert "divide by 1000" in err.fix


def test_unknown_column_degrees(tmp_path):
    cols = base_columns()
    cols["gimbal_angle_deg"] = np.degrees(cols.pop("gimbal_angle_rad"))
    err = expect(
        make(tmp_path, columns=cols),
        line=1,
        column="gimbal_angle_deg",
        contains=["unknown column 'gimbal_angle_deg'", "gimbal_angle_rad", "not deg"],
    )
    assert "deg2rad" in err.fix


def test_unknown_column_typo_suggests_nearest(tmp_path):
    cols = base_columns() | {"gimbal_rte_rad_s": np.zeros(N)}
    expect(
        make(tmp_path, columns=cols),
        line=1,
        column="gimbal_rte_rad_s",
        contains=["Nearest allowed name: 'gimbal_rate_rad_s'"],
    )


def test_duplicate_column(tmp_path):
    def edit(lines):
        return [line + "," + line.split(",")[1] for line in lines]

    expect(make(tmp_path, edit=edit), line=1, column="gimbal_angle_rad", contains=["duplicate column"])


# ------------------------------------------------------------------------------------------- cells


def test_wrong_number_of_cells(tmp_path):
    def edit(lines):
        lines[9] += ",1.0"
        return lines

    expect(make(tmp_path, edit=edit), line=10, contains=["4 cells", "3 columns"])


def test_non_numeric_cell(tmp_path):
    expect(
        make(tmp_path, edit=set_cell(7, 1, "0.1 rad")),
        line=7,
        column="gimbal_angle_rad",
        contains=["not a number", "'0.1 rad'"],
    )


def test_nan_cell(tmp_path):
    expect(make(tmp_path, edit=set_cell(12, 2, "nan")), line=12, column="flywheel_speed_rpm", contains=["NaN"])


def test_inf_cell(tmp_path):
    expect(make(tmp_path, edit=set_cell(13, 1, "-inf")), line=13, column="gimbal_angle_rad", contains=["infinite"])


def test_overflowing_cell(tmp_path):
    expect(make(tmp_path, edit=set_cell(14, 1, "1e999")), line=14, column="gimbal_angle_rad", contains=["overflows"])


def test_non_integer_counts(tmp_path):
    cols = {"time_s": np.arange(N) * DT, "gimbal_angle_counts": np.arange(N), "flywheel_speed_rpm": np.full(N, 4e3)}
    side = base_sidecar() | {"encoder_counts_per_rev": 4096}
    expect(
        make(tmp_path, columns=cols, sidecar=side, edit=set_cell(21, 1, "19.5")),
        line=21,
        column="gimbal_angle_counts",
        contains=["integers", "'19.5'"],
    )


# ------------------------------------------------------------------------------------------- time


def test_time_not_increasing(tmp_path):
    cols = base_columns()
    cols["time_s"][50] = cols["time_s"][48]  # row index 50 is on line 52
    expect(make(tmp_path, columns=cols), line=52, column="time_s", contains=["not strictly increasing", "line 51"])


def test_duplicate_time_stamp(tmp_path):
    cols = base_columns()
    cols["time_s"][30] = cols["time_s"][29]
    expect(make(tmp_path, columns=cols), line=32, column="time_s", contains=["duplicate time stamp"])


def test_gap(tmp_path):
    cols = base_columns()
    cols["time_s"][100:] += 5 * DT
    err = expect(make(tmp_path, columns=cols), line=102, column="time_s", contains=["gap", "line 101"])
    assert "0.006" in err.problem and "5 missing" in err.problem


def test_irregular_step(tmp_path):
    cols = base_columns()
    cols["time_s"][100] = cols["time_s"][99] + 0.3 * DT
    expect(make(tmp_path, columns=cols), line=102, column="time_s", contains=["irregular sampling"])


def test_period_disagrees_with_sidecar(tmp_path):
    side = base_sidecar() | {"sample_period_s": 0.002}
    err = expect(make(tmp_path, sidecar=side), column="time_s", contains=["0.001", "0.002"])
    assert "unit mistake" not in err.problem


def test_period_ratio_1000_suggests_units(tmp_path):
    cols = base_columns()
    cols["time_s"] = cols["time_s"] * 1000  # milliseconds labelled s
    expect(make(tmp_path, columns=cols), column="time_s", contains=["ratio 1000", "unit mistake", "ms"])


def test_sidecar_period_in_ms(tmp_path):
    side = base_sidecar() | {"sample_period_s": 1.0}
    expect(make(tmp_path, sidecar=side), column="time_s", contains=["~1/1000", "sample_period_s given in ms"])


# ------------------------------------------------------------------------------------------- units


def test_angle_in_degrees_labelled_rad(tmp_path):
    cols = base_columns()
    cols["gimbal_angle_rad"] = np.degrees(np.arange(N) * DT * 2.0)  # 2 rad/s logged in deg: 114.6 "rad/s"
    expect(make(tmp_path, columns=cols), line=3, column="gimbal_angle_rad", contains=["degrees or counts"])


def test_angle_wrap_suggests_unwrap(tmp_path):
    cols = base_columns()
    cols["gimbal_angle_rad"][150:] -= 2 * math.pi
    expect(make(tmp_path, columns=cols), line=152, column="gimbal_angle_rad", contains=["wrap"])


def test_max_rate_is_configurable(tmp_path):
    cols = base_columns()
    cols["gimbal_angle_rad"] = np.arange(N) * DT * 150.0
    path = make(tmp_path, columns=cols)
    expect(path, line=3, contains=["max_rate_rad_s = 100"])
    load_log(path, max_rate_rad_s=200.0)


def test_negative_flywheel_speed(tmp_path):
    cols = base_columns()
    cols["flywheel_speed_rpm"][40] = -4000.0
    expect(make(tmp_path, columns=cols), line=42, column="flywheel_speed_rpm", contains=["negative"])


def test_flywheel_speed_too_high(tmp_path):
    cols = base_columns()
    cols["flywheel_speed_rpm"][:] = 40000.0
    expect(make(tmp_path, columns=cols), line=2, column="flywheel_speed_rpm", contains=["30000"])


def test_negative_constant_flywheel_speed_names_sidecar(tmp_path):
    cols = base_columns()
    del cols["flywheel_speed_rpm"]
    side = base_sidecar()
    side["constant_inputs"]["flywheel_speed_rpm"] = -400.0
    expect(
        make(tmp_path, columns=cols, sidecar=side),
        file=tmp_path / "log.json",
        contains=["constant_inputs.flywheel_speed_rpm", "negative"],
    )


def test_drive_frequency_in_khz(tmp_path):
    cols = base_columns() | {"drive_frequency_Hz": np.full(N, 45.0)}
    side = base_sidecar()
    del side["constant_inputs"]["drive_frequency_Hz"]
    err = expect(make(tmp_path, columns=cols, sidecar=side), line=2, column="drive_frequency_Hz", contains=["kHz"])
    assert "1000" in err.fix


def test_drive_off_zero_frequency_is_accepted(tmp_path):
    side = base_sidecar()
    side["constant_inputs"] |= {"drive_frequency_Hz": 0.0, "drive_voltage_V": 0.0}
    side["experiment"] = "motor_off"
    log = load_log(make(tmp_path, sidecar=side))
    assert_close(log.drive_voltage_V, 0.0, what="voltage")


def test_drive_voltage_negative(tmp_path):
    side = base_sidecar()
    side["constant_inputs"]["drive_voltage_V"] = -5.0
    expect(make(tmp_path, sidecar=side), file=tmp_path / "log.json", contains=["negative drive voltage"])


def test_phase_in_degrees(tmp_path):
    cols = base_columns() | {"drive_phase_rad": np.full(N, 30.0)}
    side = base_sidecar()
    del side["constant_inputs"]["drive_phase_rad"]
    expect(
        make(tmp_path, columns=cols, sidecar=side), line=2, column="drive_phase_rad", contains=["[-pi, pi]", "degrees"]
    )


def test_rate_column_in_deg_s(tmp_path):
    cols = base_columns() | {"gimbal_rate_rad_s": np.full(N, 120.0)}
    expect(make(tmp_path, columns=cols), line=2, column="gimbal_rate_rad_s", contains=["deg/s"])


def test_too_short(tmp_path):
    path = make(tmp_path, columns=base_columns(150))
    expect(path, contains=["only 150 samples", "min_samples = 200"])
    assert load_log(path, min_samples=100).n_samples == 150


# ------------------------------------------------------------------------------------------- malformed values


def test_huge_angle_is_out_of_range_not_a_wrap_and_warns_nothing(tmp_path):
    # one corrupt row of 1e308 rad: before, a "wrap" of a 300-digit turn count plus a NumPy overflow warning
    path = make(tmp_path, edit=set_cell(120, 1, "1e308"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning would fail the test
        err = expect(path, line=120, column="gimbal_angle_rad", contains=["out of range", "not a plausible"])
    assert "wrap" not in str(err) and "1e308" in err.problem


@pytest.mark.parametrize("k", [1, -1, 3])
def test_whole_turn_jump_is_diagnosed_as_a_wrap(tmp_path, k):
    cols = base_columns()
    cols["gimbal_angle_rad"][150:] += 2 * math.pi * k
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        err = expect(make(tmp_path, columns=cols), line=152, column="gimbal_angle_rad", contains=["wrap"])
    assert f"about {k} turn" in err.problem and "unwrap" in err.fix


def test_jump_of_a_million_turns_is_no_wrap(tmp_path):
    cols = base_columns()
    cols["gimbal_angle_rad"][150:] += 2 * math.pi * 1e6  # a whole number of turns, but no encoder wraps so
    err = expect(make(tmp_path, columns=cols), line=152, column="gimbal_angle_rad", contains=["degrees or counts"])
    assert "wrap" not in err.problem


def test_huge_time_stamps_are_reported_without_a_numpy_warning(tmp_path):
    cols = base_columns(3)
    cols["time_s"][:] = [-1e308, 1e308, 1.5e308]  # increasing, but the first step overflows float64
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        expect(make(tmp_path, columns=cols), line=3, column="time_s", contains=["overflows float64"])


def test_huge_integer_in_the_sidecar_is_an_error_not_an_overflow(tmp_path):
    side = base_sidecar()
    side["constant_inputs"]["drive_voltage_V"] = 10**400  # valid JSON, no float64
    expect(
        make(tmp_path, sidecar=side),
        file=tmp_path / "log.json",
        contains=["constant_inputs.drive_voltage_V must be a finite number"],
    )


def test_empty_folder_names_the_folder_and_what_was_looked_for(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.txt").write_text("no logs here")
    for arg in (empty, [empty], str(empty)):
        with pytest.raises(LogError) as info:
            load_logs(arg)
        msg = str(info.value)
        assert msg.startswith(str(empty)) and "Fix:" in msg, msg
        assert "*.csv" in msg and "NAME.json" in msg and "readme.txt" in msg, msg


def test_a_folder_in_a_list_stands_for_its_logs(tmp_path):
    sub = tmp_path / "sub"
    sub.mkdir()
    make(sub, name="a")
    make(sub, name="b")
    make(tmp_path, name="c")
    logs = load_logs([sub, tmp_path / "c.csv"])
    assert [lg.path.name for lg in logs] == ["a.csv", "b.csv", "c.csv"]


# ------------------------------------------------------------------------------------------- module layout


LOG_MODULES = ("_logio", "_gimbal_rules", "_gimballog", "_axislog", "_load", "_readers")


def _log_imports():
    """{module: {imported sibling log module: names}}, lazy imports inside functions included."""
    import ast
    import pathlib

    import identification

    root = pathlib.Path(identification.__file__).parent / "logs"
    graph = {}
    for mod in LOG_MODULES:
        tree = ast.parse((root / f"{mod}.py").read_text())
        edges = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module in LOG_MODULES:
                edges.setdefault(node.module, []).extend(a.name for a in node.names)
        graph[mod] = edges
    return graph


def test_log_modules_import_no_circle_and_no_private_names():
    graph = _log_imports()
    for mod, edges in graph.items():
        for target, names in edges.items():
            assert not [n for n in names if n.startswith("_")], f"{mod} imports private names from {target}"
    # the shared core imports no format; the formats import no dispatcher
    assert graph["_logio"] == {}
    assert "_load" not in graph["_gimballog"] and "_load" not in graph["_axislog"]
    state = {}

    def visit(m, path):
        if state.get(m) == "open":
            raise AssertionError("import circle: " + " -> ".join(path + [m]))
        if state.get(m) == "done":
            return
        state[m] = "open"
        for target in graph.get(m, {}):
            visit(target, path + [m])
        state[m] = "done"

    for m in graph:
        visit(m, [])


def test_atomic_writes_give_results_the_umask_mode_or_keep_the_replaced_files(tmp_path):
    """A result written atomically is not left private (mkstemp's 0600): a new file gets what a
    plain open() would give it, a replaced file keeps its mode."""
    import os
    import stat

    import sgcmg_jax as sj

    mask = os.umask(0o022)
    try:
        new = tmp_path / "new.json"
        sj.atomic_write_json(new, {"a": 1})
        assert stat.S_IMODE(new.stat().st_mode) == 0o644
        old = tmp_path / "old.txt"
        old.write_text("x")
        old.chmod(0o640)
        sj.atomic_write_text(old, "y")
        assert stat.S_IMODE(old.stat().st_mode) == 0o640 and old.read_text() == "y"
    finally:
        os.umask(mask)
