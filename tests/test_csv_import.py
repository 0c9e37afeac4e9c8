"""``sgcmg import csv`` / ``identification.csv_to_log``: a DAQ's CSV export into an sgcmg-log/1 log.

The round trips export a bundled log as a made-up DAQ would (its own column names, time in ms,
the encoder as a wrapping 16-bit counter or in degrees, speed in rpm or Hz, header junk) and import
it back; the reference is the bundled log itself, read by ``load_log``.  The bad exports are
generated in tmp_path, one problem each; every one must end in exit status 2 with a message naming
the problem and a ``Fix:``, never a traceback.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import identification as idn
from sgcmg_cli.main import main

LOGS = Path(__file__).resolve().parents[1] / "data" / "logs"
# the sidecar keys the importer derives itself; every other one comes from the mapping's "sidecar"
DERIVED = ("format", "sample_period_s", "encoder_counts_per_rev", "constant_inputs")


def _user_sidecar(log: idn.GimbalLog) -> dict:
    return {k: v for k, v in log.metadata.items() if k not in DERIVED}


def _write(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_round_trip_wrapped_int16_counts_ms_and_mv_gives_the_bundled_log_back(tmp_path):
    """speed_step_4500 as a DAQ writes it: ';', 3 junk lines, a units row, ms, int16 counts, mV."""
    ref = idn.load_log(LOGS / "speed_step_4500.csv")
    c = np.asarray(ref.theta_counts, np.int64)
    wrapped = (c + 2**15) % 2**16 - 2**15  # a signed 16-bit counter register
    assert wrapped.min() < 0 < c.min() + 1, "the export must really wrap"
    rows = [
        f"{t * 1000:.3f};{w};{float(s)!r};{float(v) * 1000:.1f};21.5"
        for t, w, s, v in zip(ref.t, wrapped, ref.flywheel_speed_rpm, ref.drive_voltage_V)
    ]
    src = _write(
        tmp_path / "step.csv",
        ["DAQ-9000 export v2.1", "Operator: lab A;Date: 2024-05-01", "", "Time [ms];Enc1;Tacho [rpm];U_drive [mV];Temp"]
        + ["ms;counts;rpm;mV;degC"]
        + rows,
    )
    mapping = {
        "time": "Time [ms]:ms",
        "angle": "Enc1:counts",
        "counts_per_rev": 524288,
        "counter_bits": 16,
        "speed": "Tacho [rpm]:rpm",
        "voltage": "U_drive [mV]:mV",
        "frequency": "45kHz",
        "phase": {"value": 90, "unit": "deg"},
        "sidecar": _user_sidecar(ref),
    }
    done = idn.csv_to_log(src, tmp_path / "out" / "step", mapping)
    (lg,) = done.logs
    np.testing.assert_array_equal(lg.t, ref.t)
    np.testing.assert_array_equal(lg.theta_counts, ref.theta_counts)
    np.testing.assert_array_equal(lg.theta, ref.theta)
    np.testing.assert_array_equal(lg.flywheel_speed_rpm, ref.flywheel_speed_rpm)
    np.testing.assert_array_equal(lg.drive_voltage_V, ref.drive_voltage_V)
    np.testing.assert_array_equal(lg.drive_phase_rad, ref.drive_phase_rad)
    assert lg.columns == ref.columns
    # the sidecar: every key of the original, plus where it came from
    assert {k: v for k, v in lg.metadata.items() if k != "x_import"} == ref.metadata
    assert lg.metadata["x_import"]["source"] == "step.csv"
    # exact counts, shortest-repr floats: the CSV is the bundled file byte for byte
    assert lg.path.read_bytes() == (LOGS / "speed_step_4500.csv").read_bytes()
    rep = json.loads(done.report_path.read_text())
    assert rep == done.report
    assert rep["header_line"] == 4 and rep["lines_before_header"] == 3 and rep["delimiter"] == ";"
    assert rep["skipped_lines"] == {"units-row": [5]}
    assert rep["angle"]["wraps_unwrapped"] == int(np.count_nonzero(np.abs(np.diff(wrapped)) > 2**15))
    assert rep["ignored_columns"] == ["Temp"]
    assert rep["inputs"]["drive_phase_rad"]["value"] == math.pi / 2
    assert any("skipped 3 lines before the header" in s for s in done.assumptions)


def test_round_trip_degrees_hz_time_offset_tabs_and_comments_to_float_precision(tmp_path):
    """reversal_4500 with the angle in degrees, the speed in Hz, the phase in degrees, t from 12.5 s."""
    ref = idn.load_log(LOGS / "reversal_4500.csv")
    deg = np.degrees(ref.theta)
    rows = [
        "\t".join([repr(12.5 + float(t)), repr(float(a)), repr(float(s) / 60), repr(math.degrees(p))])
        for t, a, s, p in zip(ref.t, deg, ref.flywheel_speed_rpm, ref.drive_phase_rad)
    ]
    rows.insert(500, "# trigger: phase reversal")
    src = _write(tmp_path / "rev.txt", ["% made-up logger", "t\tangle\tf_fly\tphi", *rows, "", "END OF DATA"])
    mapping = {
        "time": "t:s",
        "angle": "angle:deg",
        "speed": "f_fly:Hz",
        "phase": "phi:deg",
        "frequency": "45 kHz",
        "voltage": "400V",
        "counts_per_rev": 524288,
        "sample_period": "1ms",
        "sidecar": _user_sidecar(ref),
    }
    done = idn.csv_to_log(src, tmp_path / "rev", mapping)
    (lg,) = done.logs
    # the time offset 12.5 s is removed in the DAQ's unit; 12.5 + t then - 12.5 rounds at 12.5's ulp
    np.testing.assert_allclose(lg.t, ref.t, rtol=0, atol=4e-15)
    np.testing.assert_allclose(lg.theta, ref.theta, rtol=1e-15, atol=1e-18)
    np.testing.assert_allclose(lg.flywheel_speed_rpm, ref.flywheel_speed_rpm, rtol=1e-15)
    np.testing.assert_allclose(lg.drive_phase_rad, ref.drive_phase_rad, rtol=1e-15)
    assert lg.theta_counts is None and "gimbal_angle_rad" in lg.columns
    assert {k: v for k, v in lg.metadata.items() if k != "x_import"} == ref.metadata
    rep = done.report
    assert rep["delimiter"] == "\t" and rep["time"]["offset_subtracted"] == 12.5
    assert rep["skipped_lines"] == {"comment": [503], "blank": [1005], "footer": [1006]}


def test_cli_with_a_map_file_and_overriding_options_writes_logs_sgcmg_fit_reads(tmp_path, capsys):
    ref = idn.load_log(LOGS / "constant_rate_6000.csv")
    c = np.asarray(ref.theta_counts, np.int64)
    raw = (c + 50000) % 2**16  # an unsigned 16-bit counter that was at 50000 when logging started
    src = _write(
        tmp_path / "run1.csv",
        ["time_ms,counter,rpm,dummy"]
        + [f"{t * 1e3:.1f},{r},{float(s)!r},x" for t, r, s in zip(ref.t, raw, ref.flywheel_speed_rpm)],
    )
    mfile = tmp_path / "daq.json"
    mfile.write_text(
        json.dumps(
            {
                "time": "time_ms:ms",
                "angle": "counter:counts",
                "counts_per_rev": 1000,  # wrong on purpose: the option below overrides it
                "counter_bits": 16,
                "zero_angle": True,
                "speed": "3000rpm",  # overridden by --speed
                "frequency": "45kHz",
                "voltage": "400V",
                "phase": "90deg",
                "sidecar": {"label": "bench run 1", "experiment": "constant_rate", "x_operator": "lab A"},
            }
        )
    )
    out = tmp_path / "out"
    argv = ["import", "csv", str(src), "--out", str(out), "--map", str(mfile)]
    code = main([*argv, "--counts-per-rev", "524288", "--speed", "rpm:rpm", "--notes", "made-up DAQ"])
    assert code == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "16 bits" in printed and "the first value 50000 subtracted" in printed and "wrote" in printed
    (lg,) = idn.load_logs(out)  # what sgcmg fit does with a folder
    np.testing.assert_array_equal(lg.theta_counts, ref.theta_counts)
    np.testing.assert_array_equal(lg.flywheel_speed_rpm, ref.flywheel_speed_rpm)
    assert lg.metadata["encoder_counts_per_rev"] == 524288
    assert lg.label == "bench run 1" and lg.metadata["notes"] == "made-up DAQ" and lg.metadata["x_operator"] == "lab A"
    assert lg.metadata["constant_inputs"] == {
        "drive_frequency_Hz": 45000.0,
        "drive_voltage_V": 400.0,
        "drive_phase_rad": math.pi / 2,
    }
    assert (out / "run1.import.json").is_file()
    # the fitter's reader builds the experiment's inputs from it
    idn.experiment_from_log(lg)
    idn.initial_state_from_log(lg)
    # a second import refuses to replace the logs, and names the fix
    assert main([*argv, "--counts-per-rev", "524288", "--speed", "rpm:rpm"]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "overwrite" in err and "Traceback" not in err


def test_jitter_is_reported_and_kept_and_gaps_split_with_split_gaps(tmp_path):
    rng = np.random.default_rng(0)
    n = 900
    t = np.arange(n) * 1.0 + rng.uniform(-0.05, 0.05, n)  # ms, +-5 % jitter
    t[0] = 0.0
    keep = np.r_[0:400, 404:n]  # 4 samples dropped
    lines = ["t,enc"] + [f"{float(t[i])!r},{i * 3}" for i in keep]
    src = _write(tmp_path / "j.csv", lines)
    m = {"time": "t:ms", "angle": "enc:counts", "counts_per_rev": 4096, "speed": "4000rpm"}
    m |= {"frequency": "45kHz", "voltage": "300V", "phase": "1.5rad"}
    with pytest.raises(idn.LogError, match=r"about 4 missing samples[\s\S]*--split-gaps") as e:
        idn.csv_to_log(src, tmp_path / "o" / "j", m)
    assert e.value.line == 402 and e.value.column == "t"  # the row after the gap (header = line 1)
    done = idn.csv_to_log(src, tmp_path / "o" / "j", {**m, "split_gaps": True})
    assert [lg.n_samples for lg in done.logs] == [400, n - 404]
    assert [lg.path.name for lg in done.logs] == ["j_1.csv", "j_2.csv"]
    steps = np.diff(t[keep])
    period = float(f"{np.median(steps):.12g}") / 1000  # the median step, gap included
    steps = steps[steps < 1.5]
    want = float(np.max(np.abs(steps / 1000 - period)) / period)
    assert done.report["jitter_max_fraction"] == pytest.approx(want, rel=1e-9)
    assert 0.04 < want < 0.1
    assert done.report["gaps"][0]["missing_samples"] == 4
    np.testing.assert_allclose(done.logs[1].t, (t[keep[400:]] - t[keep[400]]) / 1000, rtol=0, atol=1e-15)


# --------------------------------------------------------------------------------------------------
# The corpus of bad exports: (name, lines, extra options, what the message must say)
# --------------------------------------------------------------------------------------------------

BASE = ["--time", "t_ms:ms", "--angle", "enc:counts", "--counts-per-rev", "524288", "--speed", "rpm:rpm"]
BASE += ["--drive-const", "frequency=45kHz,voltage=400V,phase=90deg"]
HEAD = "t_ms,enc,rpm"


def _rows(n=300, *, t=lambda i: f"{i}.0", enc=lambda i: str(3 * i), rpm=lambda i: "4500.0"):
    return [f"{t(i)},{enc(i)},{rpm(i)}" for i in range(n)]


def _with(rows, k, text):
    rows = list(rows)
    rows[k] = text
    return rows


BAD = [
    (
        "misspelt_column",
        ["t_msec,enc,rpm", *_rows()],
        [],
        ["no header row", "missing: 't_ms' (nearest in the line: 't_msec')"],
    ),
    ("non_numeric", [HEAD, *_with(_rows(), 10, "10.0,ERR,4500.0")], [], ["line 12, column enc", "'ERR'"]),
    ("nan_cell", [HEAD, *_with(_rows(), 20, "20.0,60,NaN")], [], ["line 22, column rpm", "NaN", "--split-gaps"]),
    ("empty_cell", [HEAD, *_with(_rows(), 20, "20.0,,4500.0")], [], ["line 22, column enc", "empty cell"]),
    (
        "decimal_comma",
        ["t_ms;enc;rpm", *[r.replace(",", ";").replace(".", ",") for r in _rows()]],
        [],
        ["'0,0'", "--decimal ,"],
    ),
    ("duplicate_time", [HEAD, *_with(_rows(), 6, "5.0,15,4500.0")], [], ["line 8", "duplicate time stamp", "repeated"]),
    ("time_backwards", [HEAD, *_with(_rows(), 6, "4.5,18,4500.0")], [], ["line 8", "time runs backwards", "sort"]),
    ("extra_sample", [HEAD, *_rows(100), "99.3,297,4500.0", *_rows(300)[100:]], [], ["irregular sampling"]),
    (
        "dropped",
        [HEAD, *_rows(100), *_rows(300)[106:]],
        [],
        ["line 102", "dropped samples", "about 6 missing", "--split-gaps"],
    ),
    (
        "counter_wrap",
        [HEAD, *_rows(enc=lambda i: str((32000 + 30 * i + 2**15) % 2**16 - 2**15))],
        [],
        ["16-bit counter wrapping", "--counter-bits 16"],
    ),
    (
        "single_turn_deg",
        ["t_ms,ang,rpm", *_rows(enc=lambda i: repr((350 + 0.5 * i) % 360))],
        ["--angle", "ang:deg"],
        ["about one turn", "--wrap-turn"],
    ),
    (
        "rpm_that_is_rad_s",
        [HEAD, *_rows(rpm=lambda i: "471.24")],
        [],
        ["read as rad/s it would be 4500", "--speed rpm:rad/s", "--trust-units"],
    ),
    (
        "time_in_ms_mapped_as_s",
        [HEAD, *_rows()],
        ["--time", "t_ms:s"],
        ["median time step is 1 s, outside", "--time 't_ms:ms'"],
    ),
    ("counts_without_cpr", [HEAD, *_rows()], ["--counts-per-rev", None], ["counts_per_rev is not given"]),
    ("zero_cpr", [HEAD, *_rows()], ["--counts-per-rev", "0"], ["--counts-per-rev", ">= 1"]),
    ("unknown_unit", [HEAD, *_rows()], ["--speed", "rpm:furlongs"], ["--speed", "unknown unit 'furlongs'", "rpm"]),
    ("fractional_counts", [HEAD, *_with(_rows(), 3, "3.0,9.5,4500.0")], [], ["line 5", "whole numbers", "'9.5'"]),
    ("ragged_row", [HEAD, *_with(_rows(), 30, "30.0,90")], [], ["line 32", "the row has 2 cells"]),
    (
        "text_in_the_middle",
        [HEAD, *_rows(100), "--- pause ---", *_rows(300)[100:]],
        [],
        ["line 102", "a line of text between data rows", "'#'"],
    ),
    (
        "khz_mapped_as_hz",
        ["t_ms,enc,rpm,f", *[r + ",45.0" for r in _rows()]],
        ["--drive-const", "voltage=400V,phase=90deg", "--frequency", "f:Hz"],
        ["line 2, column f", "kHz but labelled Hz", "--frequency 'f:UNIT'"],
    ),
    ("too_short", [HEAD, *_rows(50)], [], ["only 50 samples", "at least 200"]),
    (
        "missing_speed",
        [HEAD, *_rows()],
        ["--speed", None],
        ["command line: --speed: no mapping for the flywheel speed", "--speed-const"],
    ),
]


@pytest.mark.parametrize("name,lines,extra,says", BAD, ids=[b[0] for b in BAD])
def test_a_bad_export_is_refused_with_the_problem_and_the_fix(tmp_path, capsys, name, lines, extra, says):
    src = _write(tmp_path / f"{name}.csv", lines)
    argv = list(BASE)
    for opt, val in zip(extra[::2], extra[1::2]):  # extra options replace the base ones
        if opt in argv:
            k = argv.index(opt)
            del argv[k : k + 2]
        if val is not None:
            argv += [opt, val]
    code = main(["import", "csv", str(src), "--out", str(tmp_path / "out"), *argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and "Fix:" in err, err
    for s in says:
        assert s in err, f"{s!r} not in:\n{err}"
    assert not list((tmp_path / "out").glob("*.csv")), "nothing is written for a refused export"


def test_csv_options_with_a_mat_dataset_are_refused(tmp_path, capsys):
    assert main(["import", "emps", "x.mat", "--out", str(tmp_path), "--time", "t:s"]) == 2
    assert "--time applies to 'sgcmg import csv' only" in capsys.readouterr().err


def test_a_mapping_error_names_the_option_or_the_file_key(tmp_path):
    with pytest.raises(idn.LogError, match=r"command line: --speed-const: 'fast' is neither"):
        idn.CsvMapping.from_dict(
            {"time": "t:s", "angle": "a:rad", "speed": "fast", "frequency": "1kHz", "voltage": "1V", "phase": "0rad"},
            options={"speed": "--speed-const"},
        )
    with pytest.raises(idn.LogError, match=r"m.json: key 'sped': unknown mapping key \(did you mean 'speed'\?\)"):
        idn.CsvMapping.from_dict({"sped": "x:rpm"}, source="m.json")
    with pytest.raises(idn.LogError, match=r"'sample_period_s' is set by the import"):
        idn.CsvMapping.from_dict(
            {"time": "t:s", "angle": "a:rad", "speed": "1rpm", "frequency": "1kHz", "voltage": "1V", "phase": "0rad"}
            | {"sidecar": {"sample_period_s": 1}}
        )


@pytest.mark.parametrize("encoding", ["latin-1", "utf-16"])
def test_a_european_export_latin1_or_utf16_with_decimal_commas_is_read(tmp_path, encoding):
    """';' with decimal commas, 'µs' in the header (Latin-1 byte 0xB5, or UTF-16 with its BOM)."""
    n = 250
    lines = ["Zeit [µs];Winkel [°];Drehzahl"] + [
        f"{i * 500};{i * 0.01:.2f}".replace(".", ",") + ";75,0" for i in range(n)
    ]
    src = tmp_path / "eu.csv"
    src.write_bytes(("\r\n".join(lines) + "\r\n").encode(encoding))
    m = {"time": "Zeit [µs]:us", "angle": "Winkel [°]:°", "speed": "Drehzahl:Hz", "decimal": ","}
    m |= {"frequency": "45kHz", "voltage": "400V", "phase": "90deg"}
    done = idn.csv_to_log(src, tmp_path / "o" / "eu", m)
    (lg,) = done.logs
    np.testing.assert_allclose(lg.t, np.arange(n) * 5e-4, rtol=1e-15, atol=1e-18)
    np.testing.assert_allclose(lg.theta, np.deg2rad(np.arange(n) * 0.01), rtol=1e-14, atol=1e-18)
    np.testing.assert_array_equal(lg.flywheel_speed_rpm, np.full(n, 4500.0))
    assert done.report["encoding"] == ("Latin-1 (not UTF-8)" if encoding == "latin-1" else "UTF-16")
    assert done.report["delimiter"] == ";" and lg.sample_period_s == 5e-4
