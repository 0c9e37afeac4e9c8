"""The one schema layer (identification._schema): what a number is, strict JSON, Key tables and the walker.

Expectations are written out by hand (IEEE-754 facts, the JSON grammar, the documented key rules),
not taken from the code; the four inputs' own messages are covered by their tests (test_logs,
test_axis_logs, test_synthesize, test_design, test_experiment_design, test_cli_errors).
"""

from __future__ import annotations

import json
import math
import sys

import pytest

import identification as idf
import sgcmg_design as sd
from identification._schema import ABSENT, Key, Style, check_keys, number_problem, number_text, strict_loads


class _Err(ValueError):
    def __init__(self, key, problem, fix):
        super().__init__(f"{key}: {problem} | {fix}")
        self.key, self.problem, self.fix = key, problem, fix


class _Plain(Style):
    null = "error"

    def error(self, key, problem, fix):
        return _Err(key, problem, fix)


# --------------------------------------------------------------------------------------------------
# Numbers
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "x, why",
    [
        (1, None),
        (-2.5, None),
        (sys.float_info.max, None),  # the largest finite float64
        (True, "type"),  # a JSON bool is not a number, though Python's bool is an int
        (None, "type"),
        ("1", "type"),
        (math.nan, "type"),
        (math.inf, "type"),
        (10**400, "type"),  # overflows float64 (> 1.8e308)
    ],
)
def test_what_a_json_number_is(x, why):
    assert number_problem(x) == why


def test_number_ranges_open_and_closed_and_integers():
    assert number_problem(0.0, least=0.0) is None
    assert number_problem(0.0, least=0.0, least_open=True) == "least"
    assert number_problem(1e-300, least=0.0, least_open=True) is None
    assert number_problem(1.0, most=1.0) is None and number_problem(1.0 + 2**-52, most=1.0) == "most"
    assert number_problem(3, integer=True) is None
    assert number_problem(3.0, integer=True) == "type" and number_problem(False, integer=True) == "type"
    # a huge integer is compared exactly, without converting it to float
    assert number_problem(2**1100, integer=True, most=2**1100) is None
    assert number_problem(2**1100 + 1, integer=True, most=2**1100) == "most"


@pytest.mark.parametrize(
    "text, value",
    [("1.5e5", 150000.0), (" -0.0125 ", -0.0125), (".5", 0.5), ("7", 7.0), ("1E-3", 0.001)],
)
def test_number_text_reads_plain_decimals(text, value):
    assert number_text(text) == value


@pytest.mark.parametrize("text", ["nan", "inf", "-Infinity", "1e999", "1_000", "1,5", "", "0x10", "1.5 V"])
def test_number_text_refuses_what_float_would_take_or_is_not_finite(text):
    assert number_text(text) is None


# --------------------------------------------------------------------------------------------------
# Strict JSON
# --------------------------------------------------------------------------------------------------


def test_strict_json_refuses_a_repeated_key_and_non_finite_constants():
    with pytest.raises(idf.DuplicateKey) as exc:
        strict_loads('{"a": 1, "b": {"c": 1, "c": 2}}')
    assert exc.value.args[0] == "c"
    with pytest.raises(ValueError, match="NaN"):
        strict_loads('{"a": NaN}')
    assert math.isnan(strict_loads('{"a": NaN}', constants=True)["a"])  # the request reads them, then refuses
    with pytest.raises(json.JSONDecodeError):
        strict_loads('{"a": 1,}')


# --------------------------------------------------------------------------------------------------
# Keys and the walker
# --------------------------------------------------------------------------------------------------

SCHEMA = {
    "n": Key("integer", "give a count", required=True, least=1),
    "dt": Key("number", "give a period in s", least=0.0, least_open=True, most=0.1, unit="s", default=0.001),
    "mode": Key("choice", 'use "a" or "b"', choices=("a", "b"), default="a"),
    "block": Key(
        "object",
        "give the block",
        default={},
        keys={"x": Key("number", "x is a number", default=1.0), "y": Key("number", "y", null="keep", default=None)},
    ),
    "note": Key("string", "free text"),
}


def test_the_walker_fills_defaults_in_schema_order_and_keeps_extension_keys():
    out = check_keys({"x_mine": [1], "n": 3, "block": {"y": 2}}, SCHEMA, _Plain())
    assert list(out) == ["n", "dt", "mode", "block", "x_mine"]
    assert out == {"n": 3, "dt": 0.001, "mode": "a", "block": {"x": 1.0, "y": 2.0}, "x_mine": [1]}
    assert type(out["block"]["y"]) is float and type(out["n"]) is int
    assert "note" not in out  # no default: left out
    assert check_keys(out, SCHEMA, _Plain()) == out  # normalised is a fixed point


@pytest.mark.parametrize(
    "doc, key, why",
    [
        ({}, "n", "is missing"),
        ({"n": 0}, "n", "must be an integer >= 1"),
        ({"n": 2, "dt": 0}, "dt", "must be a number > 0 and <= 0.1 (s)"),
        ({"n": 2, "dt": 0.5}, "dt", "and <= 0.1"),
        ({"n": 2, "dt": None}, "dt", "not None"),  # this style: null is a value, not absence
        ({"n": 2, "mode": "c"}, "mode", "must be 'a' or 'b'"),
        ({"n": 2, "block": []}, "block", "must be a JSON object, not an array"),
        ({"n": 2, "block": {"x": "1"}}, "block.x", "must be a finite number, not '1'"),
        ({"n": 2, "block": {"z": 1}}, "block.z", "unknown key"),
        ({"n": 2, "nn": 1}, "nn", "unknown key"),
    ],
)
def test_the_walker_names_the_dotted_key_and_quotes_its_fix(doc, key, why):
    with pytest.raises(_Err) as exc:
        check_keys(doc, SCHEMA, _Plain())
    assert exc.value.key == key and why in exc.value.problem, str(exc.value)
    nested = {"block.x": "x is a number"}
    expected_fix = "rename or remove it" if why == "unknown key" else nested.get(key) or SCHEMA[key].fix
    assert exc.value.fix == expected_fix


def test_null_rules_absent_keep_and_error():
    class Lenient(_Plain):
        null = "absent"

    assert check_keys({"n": 1, "dt": None}, SCHEMA, Lenient())["dt"] == 0.001  # null: the default
    assert check_keys({"n": 1, "block": {"y": None}}, SCHEMA, _Plain())["block"]["y"] is None  # kept
    with pytest.raises(_Err, match="dt"):
        check_keys({"n": 1, "dt": None}, SCHEMA, _Plain())


def test_parse_and_after_hooks_see_the_keys_checked_before():
    seen = []

    def parse(v, dotted, ctx):
        seen.append((dotted, dict(ctx.out)))
        return v * 2

    def after(v, dotted, ctx):
        if v > ctx.out["n"]:
            raise ctx.style.error(dotted, f"{v} exceeds n", "lower it")

    schema = {"n": Key("integer"), "m": Key("any", parse=parse, after=after)}
    assert check_keys({"n": 5, "m": 2}, schema, _Plain()) == {"n": 5, "m": 4}
    assert seen == [("m", {"n": 5})]
    with pytest.raises(_Err, match="6 exceeds n"):
        check_keys({"n": 5, "m": 3}, schema, _Plain())


def test_required_first_and_check_first_order_the_checks_not_the_result():
    block = Key(
        "object",
        keys={"a": Key("number"), "b": Key("number", required=True), "c": Key("number")},
        required_first=True,
        check_first=("c",),
    )
    with pytest.raises(_Err) as exc:  # 'a' is wrong too, but a missing 'b' is reported first
        check_keys({"o": {"a": "x", "c": 1}}, {"o": block}, _Plain())
    assert exc.value.key == "o.b"
    with pytest.raises(_Err) as exc:  # 'c' is checked before 'a'
        check_keys({"o": {"a": "x", "b": 1, "c": "y"}}, {"o": block}, _Plain())
    assert exc.value.key == "o.c"
    assert list(check_keys({"o": {"c": 3, "b": 2, "a": 1}}, {"o": block}, _Plain())["o"]) == ["a", "b", "c"]


def test_a_key_refuses_an_unknown_type_or_null_rule():
    with pytest.raises(ValueError, match="unknown schema key type"):
        Key("float")
    with pytest.raises(ValueError, match="null rule"):
        Key("number", null="maybe")
    assert repr(ABSENT) == "ABSENT"


# --------------------------------------------------------------------------------------------------
# The four inputs speak through it in their own voices
# --------------------------------------------------------------------------------------------------


def test_each_input_keeps_its_voice(tmp_path):
    bad = {"experiment": "custom", "duration_s": 1.0, "flywheel_speed_rpm": 4000, "drive": {"phase_rad": 4.0}}
    with pytest.raises(idf.ExperimentError) as e1:
        idf.parse_experiment(bad, source="exp.json")
    assert str(e1.value).startswith("exp.json: key 'drive.phase_rad': 4.0 is out of range: must be <= ")
    assert "\n  Fix: " in str(e1.value)

    p = tmp_path / "req.json"
    p.write_text('{"total_duration_s": 1.0, "criterion": "Q"}')
    with pytest.raises(sd.DesignError) as e2:
        sd.load_design_request(p)
    assert str(e2.value) == f'{p}: criterion: \'Q\' is not a criterion. Fix: use "D", "A" or "E"'

    p.write_text('{"total_duration_s": 1.0, "total_duration_s": 2.0}')
    with pytest.raises(sd.DesignError, match="given twice"):
        sd.load_design_request(p)


def test_the_design_request_is_a_frozen_typed_record():
    req = sd.load_design_request("data/design_request.json")
    assert isinstance(req, sd.DesignRequest) and isinstance(req.limits, sd.ScheduleLimits)
    assert req.duration_s == req.total_duration_s / req.experiments
    assert all(isinstance(f, str) for f in req.baseline) and isinstance(req.baseline, tuple)
    with pytest.raises(AttributeError):
        req.iterations = 3  # type: ignore[misc]


def test_a_study_file_given_a_key_twice_is_refused(tmp_path):
    p = tmp_path / "study.json"
    p.write_text('{"variables": {}, "variables": {}}')
    with pytest.raises(sd.DesignError, match="'variables' is given twice"):
        sd.load_study(p)
