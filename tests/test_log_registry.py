"""A new log format plugs into load_logs (and so sgcmg fit) through one registry."""

from __future__ import annotations

import json
import pathlib

import pytest

import identification as idn
from identification.logs import _load


def test_a_registered_format_is_loaded_by_its_loader_and_others_are_untouched(tmp_path, monkeypatch):
    monkeypatch.setattr(_load, "LOG_LOADERS", dict(_load.LOG_LOADERS))
    seen = []

    def loader(path):
        seen.append(path)
        return ("mybench", path)

    idn.register_log_format("mybench-log/1", loader)
    (tmp_path / "a.csv").write_text("t,x\n0,1\n")
    (tmp_path / "a.json").write_text(json.dumps({"format": "mybench-log/1"}))
    out = idn.load_logs(tmp_path / "a.csv")
    assert out == [("mybench", tmp_path / "a.csv")] and seen == [tmp_path / "a.csv"]
    with pytest.raises(ValueError, match="registered already; pass replace=True"):
        idn.register_log_format("mybench-log/1", loader)
    idn.register_log_format("mybench-log/1", lambda p: "v2", replace=True)
    assert idn.load_logs(tmp_path / "a.csv") == ["v2"]


def test_the_bundled_formats_are_registered():
    assert set(idn.LOG_LOADERS) >= {"sgcmg-log/1", "axis-log/1"}
    log = pathlib.Path(__file__).resolve().parents[1] / "data" / "logs" / "reversal_4500.csv"
    assert isinstance(idn.load_logs(log)[0], idn.GimbalLog)
