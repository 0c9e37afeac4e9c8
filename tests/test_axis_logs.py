"""The axis-log/1 format: round trip, and one clear error per malformed case (never a deep traceback)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import identification as idn


def _write(tmp_path, name="a", **kw):
    t = np.arange(0.0, 0.5, 1e-3)
    args = dict(t=t, axis="linear", position=0.01 * np.sin(3 * t), force=np.cos(3 * t), sample_period_s=1e-3)
    args.update(kw)
    return idn.write_axis_log(tmp_path / name, **args)


def test_round_trip_keeps_every_value_exactly(tmp_path):
    t = np.arange(0.0, 0.5, 1e-3)
    lg = _write(
        tmp_path,
        velocity=0.03 * np.cos(3 * t),
        extras={"x_current_A": np.sin(t)},
        sidecar={"label": "demo", "catalogue": {"M": 1.0}},
    )
    back = idn.load_axis_log(tmp_path / "a.json")
    assert back.label == "demo" and back.axis == "linear" and not back.closed_loop
    np.testing.assert_array_equal(back.position, lg.position)
    np.testing.assert_array_equal(back.force, np.cos(3 * t))
    np.testing.assert_array_equal(back.extras["x_current_A"], np.sin(t))
    assert idn.load_logs([tmp_path / "a.csv"])[0].metadata["catalogue"] == {"M": 1.0}
    assert idn.is_axis_log(tmp_path / "a") and len(back.sha256) == 64


def test_writer_never_replaces_an_existing_log(tmp_path):
    _write(tmp_path)
    before = (tmp_path / "a.csv").read_bytes()
    with pytest.raises(FileExistsError):
        _write(tmp_path, force=np.zeros(500))
    assert (tmp_path / "a.csv").read_bytes() == before


def _corrupt(tmp_path, edit_csv=None, edit_json=None):
    _write(tmp_path)
    c, j = tmp_path / "a.csv", tmp_path / "a.json"
    if edit_csv:
        c.write_text(edit_csv(c.read_text()))
    if edit_json:
        doc = json.loads(j.read_text())
        edit_json(doc)
        j.write_text(json.dumps(doc))
    with pytest.raises(idn.LogError) as e:
        idn.load_axis_log(c)
    assert "Fix:" in str(e.value)
    return str(e.value)


def _replace_line(k, new):
    def f(text):
        lines = text.splitlines()
        lines[k] = new(lines[k])
        return "\n".join(lines) + "\n"

    return f


def test_nan_cell_names_line_and_column(tmp_path):
    msg = _corrupt(tmp_path, _replace_line(5, lambda s: s.split(",")[0] + ",nan," + s.split(",")[2]))
    assert "line 6" in msg and "position_m" in msg and "NaN" in msg


def test_time_going_backwards_is_reported_with_its_line(tmp_path):
    def swap(text):
        lines = text.splitlines()
        lines[10], lines[11] = lines[11], lines[10]
        return "\n".join(lines) + "\n"

    msg = _corrupt(tmp_path, swap)
    assert "time does not increase" in msg and "line" in msg


def test_position_in_millimetres_labelled_metres_is_caught(tmp_path):
    def to_mm(text):
        lines = text.splitlines()
        out = [lines[0]]
        for ln in lines[1:]:
            t, q, f = ln.split(",")
            out.append(f"{t},{float(q) * 1e5},{f}")
        return "\n".join(out) + "\n"

    msg = _corrupt(tmp_path, to_mm)
    assert "unit cannot be right" in msg and "mm" in msg


def test_unknown_column_with_a_unit_suffix_is_explained(tmp_path):
    msg = _corrupt(tmp_path, lambda s: s.replace("position_m", "position_mm", 1))
    assert "position_mm" in msg and "did you mean 'position_m'" in msg


def test_rotary_column_in_a_linear_log(tmp_path):
    msg = _corrupt(tmp_path, lambda s: s.replace("force_N", "torque_Nm", 1))
    assert "rotary" in msg and "force_N" in msg


def test_open_loop_log_without_an_input(tmp_path):
    msg = _corrupt(tmp_path, lambda s: "\n".join(",".join(r.split(",")[:2]) for r in s.splitlines()) + "\n")
    assert "needs the input column 'force_N'" in msg


def test_loop_without_reference_or_gain(tmp_path):
    msg = _corrupt(tmp_path, edit_json=lambda d: d.update(loop={"kp": 1.0, "kv": 2.0, "gain": 3.0}))
    assert "reference_m" in msg
    tmp2 = tmp_path / "b"
    tmp2.mkdir()
    msg = _corrupt(tmp2, edit_json=lambda d: d.update(loop={"kp": 1.0, "kv": 2.0}))
    assert "loop.gain" in msg


def test_sample_period_that_disagrees_with_the_time_column(tmp_path):
    msg = _corrupt(tmp_path, edit_json=lambda d: d.update(sample_period_s=0.01))
    assert "sample_period_s" in msg and "median time step" in msg


def test_unknown_sidecar_key_and_wrong_format(tmp_path):
    assert "did you mean 'label'" in _corrupt(tmp_path, edit_json=lambda d: d.update(lable="x"))
    tmp2 = tmp_path / "b"
    tmp2.mkdir()
    assert "axis-log/1" in _corrupt(tmp2, edit_json=lambda d: d.update(format="sgcmg-log/1"))


def test_a_gap_in_time(tmp_path):
    def drop(text):
        lines = text.splitlines()
        del lines[100:110]
        return "\n".join(lines) + "\n"

    assert "gap" in _corrupt(tmp_path, drop)


def test_cut_window_restarts_time_and_records_the_velocity_at_the_cut(tmp_path):
    t = np.arange(0.0, 0.5, 1e-3)
    lg = _write(tmp_path)
    win = idn.cut_axis_log(lg, tmp_path / "w", t_start=0.1, t_end=0.3)
    k = int(np.searchsorted(t, 0.1))
    assert win.t[0] == 0.0 and win.n_samples == int(np.searchsorted(t, 0.3, side="right")) - k
    np.testing.assert_array_equal(win.position, lg.position[k : k + win.n_samples])
    v_cut = (lg.position[k] - lg.position[k - 1]) / (t[k] - t[k - 1])
    assert win.metadata["initial"]["velocity"] == pytest.approx(v_cut, rel=1e-12)
    assert (tmp_path / "a.csv").exists()  # the original is untouched


def test_reader_rejects_a_file_that_is_not_the_data_set(tmp_path):
    bad = tmp_path / "x.mat"
    bad.write_bytes(b"not a mat file")
    with pytest.raises(idn.LogError, match="Fix:"):
        idn.emps_to_log(bad, tmp_path / "out")
    from scipy.io import savemat

    savemat(tmp_path / "y.mat", {"t": np.zeros(3)})
    with pytest.raises(idn.LogError, match="lacks the variable"):
        idn.emps_to_log(tmp_path / "y.mat", tmp_path / "out")
    with pytest.raises(idn.LogError, match="'data'"):
        idn.hsm150_to_log(tmp_path / "y.mat", tmp_path / "out")


def test_huge_position_is_a_unit_error_with_its_line_and_no_numpy_warning(tmp_path):
    import warnings

    def corrupt(text):
        lines = text.splitlines()
        t, _, f = lines[30].split(",")
        lines[30] = f"{t},1e308,{f}"
        lines[31] = f"{lines[31].split(',')[0]},-1e308,{f}"  # the step between them overflows float64
        return "\n".join(lines) + "\n"

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        msg = _corrupt(tmp_path, corrupt)
    assert "unit cannot be right" in msg and "line 31" in msg and "position_m" in msg


def test_overflowing_cell_and_repeated_sidecar_key_are_errors(tmp_path):
    msg = _corrupt(tmp_path, _replace_line(7, lambda s: s.split(",")[0] + ",1e999," + s.split(",")[2]))
    assert "overflows" in msg and "line 8" in msg
    tmp2 = tmp_path / "b"
    tmp2.mkdir()
    _write(tmp2)
    j = tmp2 / "a.json"
    j.write_text(j.read_text().replace('"axis": "linear"', '"axis": "linear", "axis": "rotary"'))
    with pytest.raises(idn.LogError, match="gives the key 'axis' twice"):
        idn.load_axis_log(tmp2 / "a.csv")


def test_sidecar_values_are_checked_by_the_schema(tmp_path):
    assert "loop has an unknown key 'kq'" in _corrupt(
        tmp_path, edit_json=lambda d: d.update(loop={"kp": 1.0, "kv": 2.0, "gain": 3.0, "kq": 1.0})
    )
    for i, (edit, text) in enumerate(
        [
            (dict(axis="linar"), "axis must be 'linear' or 'rotary'"),
            (dict(sample_period_s=-1.0), "sample_period_s must be a number > 0 (s)"),
            (dict(initial={"velocity": "fast"}), "initial.velocity must be a finite number"),
            (dict(label=3), "label must be a string"),
        ]
    ):
        sub = tmp_path / f"s{i}"
        sub.mkdir()
        assert text in _corrupt(sub, edit_json=lambda d, e=edit: d.update(e))


def test_writer_returns_a_short_log_without_reading_it_back(tmp_path):
    t = np.arange(0.0, 0.05, 1e-3)  # 50 samples: fewer than load_axis_log's default min_samples
    lg = idn.write_axis_log(
        tmp_path / "short", t=t, axis="rotary", position=0.1 * t, force=np.ones_like(t), sample_period_s=1e-3
    )
    assert lg.n_samples == 50 and lg.sha256 == idn.file_sha256(tmp_path / "short.csv")
