"""Identification on real measured data (../shared/real-data): EMPS and HSM150.

Short windows keep the fits within the CI budget; the full-record figures are in
docs/real_data.md and notebooks/05_real_data.ipynb.  Each fit starts away from the inverse-model
(least-squares) guess, and each is compared with the same fit with friction switched off.
"""

from __future__ import annotations

import numpy as np
import pytest

import identification as idn

# EMPS reference model (Janot, Gautier and Brunot 2019, IDIM-LS on DATA_EMPS): an independent
# published estimate of the same Coulomb + viscous model class
EMPS_REFERENCE = {"inertia": 95.1089, "viscous": 203.5034, "F_C": 20.3935, "offset": -3.1648}
OPTS = dict(max_iterations=30, progress=False)


def _fit(logs, friction, away):
    model = idn.AxisFitModel(friction, closed_loop=logs[0].closed_loop)
    base = model.start_params(logs, idn.FitOptions())
    start = {n: float(getattr(base, n)) * away.get(n, 1.0) for n in model.default_free}
    res = idn.fit(logs, base=base, start=start, model=model, options=idn.FitOptions(**OPTS))
    return model, res, model.set_params(res.base, dict(zip(res.names, res.values)))


@pytest.fixture(scope="module")
def emps(tmp_path_factory, request):
    from conftest import REAL_DATA

    folder = REAL_DATA / "emps"
    if not folder.is_dir():
        pytest.skip(f"EMPS data absent: {folder} (see ../shared/real-data/README.md)")
    out = tmp_path_factory.mktemp("emps")
    est = idn.emps_to_log(folder / "DATA_EMPS.mat", out / "est")
    val = idn.emps_to_log(folder / "DATA_EMPS_PULSES.mat", out / "val")
    # one out-and-back stroke of the reference (0 -> 0.25 m -> 0), 6.3 s
    window = idn.cut_axis_log(est, out / "est_window", t_end=6.3)
    return window, val


def test_emps_reader_reconstructs_the_pulses_only_where_they_are(emps):
    window, val = emps
    assert window.closed_loop and window.metadata["disturbance"] == "none"
    assert val.metadata["disturbance"] == "reconstructed"
    d = idn.models.reconstructed_disturbance(val)
    # a train of ~5 V pulses, on for about half the record
    assert 0.3 < np.mean(np.abs(d) > 1.0) < 0.7 and 4.0 < np.median(d[np.abs(d) > 1.0]) < 6.0


# slow for CI's 12-minute budget: notebook 05 fits the same EMPS window in the suite (SMALL),
# tests/test_idim.py checks the published values on DATA_EMPS, and benchmarks/idim_emps.py records
# the full-record output-error fit (docs/real_data.md); run with -m slow
@pytest.mark.slow
def test_emps_coulomb_fit_validates_better_than_no_friction_and_meets_the_reference(emps):
    window, val = emps
    away = {"inertia": 1.5, "viscous": 0.6, "F_C": 1.4, "offset": 0.5}
    m_c, res_c, p_c = _fit([window], "coulomb", away)
    m_0, res_0, p_0 = _fit([window], "none", away)
    v_c = idn.validate_axis(m_c, p_c, val)
    v_0 = idn.validate_axis(m_0, p_0, val)
    assert res_c.converged, res_c.table()
    assert v_c["position_rms"] < 0.5 * v_0["position_rms"], (v_c["position_rms"], v_0["position_rms"])
    assert v_c["force_rel"] < 0.5 * v_0["force_rel"], (v_c["force_rel"], v_0["force_rel"])
    assert v_c["force_rel"] < 0.15 and v_c["position_rms"] < 1e-5  # m: 10 um over the whole record
    for i, n in enumerate(res_c.names):
        ref = EMPS_REFERENCE[n]
        assert abs(res_c.values[i] / ref - 1) < 0.1, f"{n}: {res_c.values[i]} vs the benchmark's {ref}"
    # model error dominates the residuals: the error bars must say so
    assert res_c.identifiability["autocorrelation_time"] > 10
    assert res_c.identifiability["error_bar_inflation"] > 3


@pytest.fixture(scope="module")
def hsm(tmp_path_factory):
    from conftest import REAL_DATA

    folder = REAL_DATA / "hsm150"
    if not folder.is_dir():
        pytest.skip(f"HSM150 data absent: {folder} (see ../shared/real-data/README.md)")
    out = tmp_path_factory.mktemp("hsm")
    est, val = [], []
    for level in ("pos_0.06", "neg_0.04"):
        full = idn.hsm150_to_log(folder / f"idf_{level}_1.mat", out / f"{level}_1")
        # the spin-up from rest and the torque step at 10 s
        est.append(idn.cut_axis_log(full, out / f"{level}_1_window", t_end=12.0))
        val.append(idn.hsm150_to_log(folder / f"idf_{level}_2.mat", out / f"{level}_2"))
    return est, val


# slow for CI's 12-minute budget: notebook 05 fits the same HSM150 windows in the suite (SMALL), and
# benchmarks/idim_emps.py records the full-record fit (docs/real_data.md); run with -m slow
@pytest.mark.slow
def test_hsm150_coulomb_fit_validates_on_held_out_repeats_and_is_near_the_catalogue(hsm):
    est, val = hsm
    away = {"inertia": 1.5, "viscous": 0.6, "F_C": 1.4, "offset": 0.5}
    m_c, res_c, p_c = _fit(est, "coulomb", away)
    m_0, res_0, p_0 = _fit(est, "none", away)
    for lg in val:
        v_c = idn.validate_axis(m_c, p_c, lg)
        v_0 = idn.validate_axis(m_0, p_0, lg)
        assert v_c["velocity_rel"] < 0.2, (lg.label, v_c["velocity_rel"])
        assert v_c["velocity_rel"] < 0.25 * v_0["velocity_rel"], (lg.label, v_c["velocity_rel"], v_0["velocity_rel"])
    cat = est[0].metadata["catalogue"]
    j = dict(zip(res_c.names, res_c.values))["inertia"]
    assert 0.5 < j / cat["J"] < 2.0, f"J = {j} vs catalogue {cat['J']}"


@pytest.fixture(scope="module")
def emps_full(tmp_path_factory):
    from conftest import REAL_DATA

    folder = REAL_DATA / "emps"
    if not folder.is_dir():
        pytest.skip(f"EMPS data absent: {folder} (see ../shared/real-data/README.md)")
    out = tmp_path_factory.mktemp("emps_full")
    return idn.emps_to_log(folder / "DATA_EMPS.mat", out / "est"), idn.emps_to_log(
        folder / "DATA_EMPS_PULSES.mat", out / "val"
    )


def test_emps_output_error_with_the_sampled_loop_meets_the_published_mass_and_validates(emps_full):
    """The whole DATA_EMPS record, the loop simulated as the bench runs it (sampled at 1 kHz, command
    held, the two-sample velocity): M and the offset within 0.5 % of the published IDIM-LS values
    (measured 95.155 kg, -3.1785 N), F_v and F_C within 3 % (measured +2.5 %, -1.9 %: IDIM-LS's own
    bias on a sampled loop, benchmarks/sampled_emps.py), and the validation record tracked at least
    as well as the continuous-loop fit's 0.002437 mm (measured 0.002082 mm)."""
    est, val = emps_full
    model = idn.AxisFitModel("coulomb", closed_loop=True, loop="sampled", velocity="central2")
    base = model.start_params([est], idn.FitOptions())
    res = idn.fit([est], base=base, model=model, options=idn.FitOptions(**OPTS))
    got = dict(zip(res.names, map(float, res.values)))
    assert res.converged, res.table()
    for n, tol in (("inertia", 0.005), ("offset", 0.005), ("viscous", 0.03), ("F_C", 0.03)):
        assert abs(got[n] / EMPS_REFERENCE[n] - 1) < tol, f"{n}: {got[n]} vs the benchmark's {EMPS_REFERENCE[n]}"
    v = idn.validate_axis(model, model.set_params(base, got), val)
    assert v["position_rms"] <= 2.437e-6 and v["force_rel"] < 0.07, v["position_rms"]


def test_hsm150_idim_ls_warns_of_the_end_transient_and_drops_it_on_request(hsm):
    est, _ = hsm  # windows cut at 12 s: spinning at the end, as the whole records are
    r = idn.idim_ls(est, rank_tolerant=True)
    assert any("end transient" in w for w in r.warnings), r.warnings
    fixed = idn.idim_ls(est, idn.IdimSettings(end_border=None), rank_tolerant=True)
    assert fixed.values[0] > 1.5 * r.values[0], (fixed.values[0], r.values[0])
