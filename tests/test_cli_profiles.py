"""`sgcmg fit`'s profile default (issue 31): the flagged parameters are profiled after a converged
fit, skipped with the fix after one that did not converge, every parameter with ``--profile``, none
with ``--no-profile``.  The profile itself is replaced by a recorder: only the choice is under test
(the profiles' own tests are in test_profile.py)."""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import pytest

import identification
from sgcmg_cli import fit as cli_fit

NAMES = ["friction.sigma0", "friction.F_C", "friction.omega_s"]
# F_C and omega_s in a correlated pair, sigma0 curved: all three flagged, in the fit's order
IDF = {
    "correlated": [{"pair": ["friction.F_C", "friction.omega_s"], "correlation": -0.9997}],
    "curvature": {"parameters": {"friction.sigma0": {"flagged": True}}},
}


def _run(monkeypatch, *, converged=True, idf=IDF, **flags):
    calls = []
    monkeypatch.setattr(identification, "profile", lambda res, names, **kw: calls.append(names))
    res = SimpleNamespace(identifiability=idf, names=NAMES, converged=converged)
    a = argparse.Namespace(**{"profile": False, "profile_flagged": False, "no_profile": False, **flags})
    cli_fit._profiles(res, a)
    return calls


def test_default_profiles_the_flagged_after_a_converged_fit(monkeypatch, capsys):
    assert _run(monkeypatch) == [NAMES]
    assert "--no-profile skips" in capsys.readouterr().out


def test_default_skips_after_an_unconverged_fit_and_names_the_fix(monkeypatch, capsys):
    assert _run(monkeypatch, converged=False) == []
    out = capsys.readouterr().out
    assert "did not converge" in out and "--profile-flagged" in out and "--resume" in out
    assert _run(monkeypatch, converged=False, profile_flagged=True) == [NAMES]


def test_nothing_flagged_profiles_nothing_and_the_flags_choose(monkeypatch):
    assert _run(monkeypatch, idf={}) == []
    assert _run(monkeypatch, no_profile=True) == []
    assert _run(monkeypatch, profile=True, converged=False) == ["all"]


def test_the_profile_flags_exclude_each_other():
    p = argparse.ArgumentParser()
    cli_fit.add_parser(p.add_subparsers())
    with pytest.raises(SystemExit):
        p.parse_args(["fit", "LOG", "--profile", "--no-profile"])
