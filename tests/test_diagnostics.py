"""Residual diagnostics (identification.fitting._diagnostics): references are the textbook Welch estimate by
hand, closed forms (the chi-square(2) tail and median, the AR(1) autocorrelation time, white-noise
spectra) and the known truth of the synthetic logs (their residual at the true parameters is the
measurement noise, or the mount)."""

from __future__ import annotations

import dataclasses
import math
import pathlib

import jax.numpy as jnp
import numpy as np
import pytest

import sgcmg_jax as sj
from identification import load_log
from identification.fitting._diagnostics import (
    _median_bias,
    autocorrelation_time,
    diagnose_residual,
    diagnostic_lines,
    fit_status,
    ljung_box,
    noise_floor_from_spectrum,
    residual_diagnostics,
    spectral_peaks,
    welch,
)
from identification.fitting._problem import Problem
from identification.models import SGCMGFitModel

REPO = pathlib.Path(__file__).resolve().parents[1]
FS = 1000.0


def _ar1(phi: float, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0] / math.sqrt(1 - phi**2)
    for k in range(1, n):
        x[k] = phi * x[k - 1] + e[k]
    return x


def _welch_by_hand(x: np.ndarray, seg: int) -> np.ndarray:
    """The textbook Welch estimate: the mean of the half-overlapping segments' periodograms (mean
    removed, Hann window without its zero ends), one-sided (every bin doubled), per Hz."""
    win = np.hanning(seg + 2)[1:-1]
    segments = [x[s : s + seg] for s in range(0, x.size - seg + 1, seg // 2)]
    per = [np.abs(np.fft.rfft((y - y.mean()) * win)) ** 2 for y in segments]
    return 2.0 * np.mean(per, axis=0) / (FS * np.sum(win**2))


@pytest.mark.parametrize("nperseg", [None, 255])  # the default (a power of 2) and an odd segment: no Nyquist bin
def test_welch_is_the_averaged_periodogram_at_the_white_noise_level(nperseg):
    x = np.random.default_rng(0).standard_normal(4000) * 3e-6
    f, p, nu = welch(x, FS, nperseg)
    seg = nperseg or 2 * (f.size - 1)
    np.testing.assert_allclose(f, np.fft.rfftfreq(seg, 1 / FS))
    np.testing.assert_allclose(p, _welch_by_hand(x, seg), rtol=1e-10)
    assert abs(np.mean(p) / (2 * 9e-12 / FS) - 1) < 0.05  # white: PSD = 2 sigma^2 / fs
    k = (4000 - seg) // (seg // 2) + 1  # half-overlapping segments
    assert nu == pytest.approx(2 * k / (1 + 2 * 0.167**2))


def test_median_bias_is_the_chi_square_median():
    # chi-square(2) / 2 is exponential: median ln 2; large nu: 1 - 2 / (3 nu) (the Wilson-Hilferty limit)
    assert _median_bias(2.0) == pytest.approx(math.log(2.0), rel=1e-12)
    assert _median_bias(400.0) == pytest.approx(1 - 2 / 1200, rel=1e-5)


def test_ljung_box_is_the_textbook_statistic_and_its_chi_square_tail():
    x = _ar1(0.1, 600, seed=1)
    xc = x - x.mean()
    rho = [np.sum(xc[k:] * xc[:-k]) / np.sum(xc * xc) for k in range(1, 11)]
    q = 600 * 602 * sum(r * r / (600 - k) for k, r in enumerate(rho, start=1))
    assert ljung_box(x, 10)["statistic"] == pytest.approx(q, rel=1e-10)
    # two degrees of freedom: the tail is exp(-Q / 2) in closed form
    q2 = 600 * 602 * (rho[0] ** 2 / 599 + rho[1] ** 2 / 598)
    lb = ljung_box(x, 2)
    assert lb["dof"] == 2 and lb["statistic"] == pytest.approx(q2, rel=1e-10)
    assert lb["p_value"] == pytest.approx(math.exp(-q2 / 2), rel=1e-10)
    # increments: lags 2..3 (two degrees of freedom), Q over Bartlett's 1.5
    q3 = 600 * 602 * (rho[1] ** 2 / 598 + rho[2] ** 2 / 597) / 1.5
    lb = ljung_box(x, 3, differenced=True)
    assert lb["dof"] == 2 and lb["p_value"] == pytest.approx(math.exp(-q3 / 2), rel=1e-10)


def test_ljung_box_separates_white_from_coloured_and_handles_increments():
    white = [ljung_box(np.random.default_rng(s).standard_normal(1000))["p_value"] for s in range(20)]
    assert min(white) > 1e-4 and np.mean(white) > 0.3  # p uniform for white noise
    assert ljung_box(_ar1(0.3, 1000, seed=2))["p_value"] < 1e-10
    # increments of white noise: rho_1 = -1/2 by construction, which the differenced test allows for
    e = np.diff(np.random.default_rng(3).standard_normal(2001))
    assert ljung_box(e)["p_value"] < 1e-20
    assert ljung_box(e, differenced=True)["p_value"] > 1e-3


def test_autocorrelation_time_of_ar1_is_its_closed_form():
    # tau = (1 + phi) / (1 - phi) for an AR(1); white noise ~1
    assert autocorrelation_time(_ar1(0.5, 20000, seed=4)) == pytest.approx(3.0, rel=0.1)
    assert autocorrelation_time(np.random.default_rng(5).standard_normal(5000)) == pytest.approx(1.0, abs=0.1)


def test_noise_floor_from_the_high_band_ignores_a_slow_misfit():
    rng = np.random.default_rng(6)
    t = np.arange(1000) / FS
    noise = 4e-6 * rng.standard_normal(t.size)
    slow = 5e-5 * np.sin(2 * np.pi * 3.0 * t) + 3e-5 * np.sin(2 * np.pi * 40.0 * t)
    assert noise_floor_from_spectrum(noise + slow, FS) == pytest.approx(4e-6, rel=0.12)
    inc = np.diff(noise + slow)
    assert noise_floor_from_spectrum(inc, FS, differenced=True) == pytest.approx(4e-6, rel=0.12)


def test_a_line_is_found_at_its_frequency_and_told_apart_from_flywheel_harmonics():
    rng = np.random.default_rng(7)
    t = np.arange(800) / FS
    x = 4e-6 * rng.standard_normal(t.size) + 8e-6 * np.sin(2 * np.pi * 66.2 * t + 0.3)
    peaks = spectral_peaks(x, FS, harmonic_of=5000 / 60)
    assert len(peaks) == 1 and peaks[0]["frequency_Hz"] == pytest.approx(66.2, abs=0.4)
    assert "harmonic" not in peaks[0] and 0.4 < peaks[0]["variance_share"] < 0.9  # 0.67 in the sine
    (p,) = spectral_peaks(x, FS, harmonic_of=4000 / 60)  # 66.7 Hz: within a bin of the line
    assert p["harmonic"] == 1
    # the 5th harmonic of 250 Hz (1250 Hz) aliases to 250 Hz below a 1 kHz sampling rate
    y = 4e-6 * rng.standard_normal(t.size) + 8e-6 * np.sin(2 * np.pi * 250.0 * t)
    assert spectral_peaks(y, FS, harmonic_of=1250.0)[0]["harmonic"] == 1


@pytest.mark.parametrize("seed", range(6))
def test_white_noise_raises_no_finding(seed):
    rng = np.random.default_rng(100 + seed)
    q = 2 * math.pi / 2**19
    ramp = 0.73 * np.arange(1000) / FS  # a constant gimbal rate, quantized as the encoder does
    meas = np.rint((ramp + 2e-6 * rng.standard_normal(ramp.size)) / q) * q
    d = diagnose_residual(ramp - meas, FS, resolution=q, stated_noise=2e-6, harmonic_of=4000 / 60)
    assert d["findings"] == [], d
    assert d["std_over_floor"] == pytest.approx(1.0, abs=0.1)


def test_status_and_lines_name_the_finding_and_the_fix():
    assert fit_status(True, None) == ("converged", "")
    quiet = {"verdict": "model explains the data", "findings": [], "intervals": "they hold"}
    assert fit_status(True, quiet)[0] == "converged, model explains the data"
    assert fit_status(False, quiet)[0].startswith("not converged")
    loud = {
        "verdict": "model mismatch",
        "intervals": "do not trust them",
        "findings": [{"kind": "resonance", "message": "an unmodelled resonance at 66.2 Hz", "fix": "--mount 66.2"}],
    }
    status, detail = fit_status(True, loud)
    assert status == "converged, model mismatch" and "66.2 Hz" in detail
    status, detail = fit_status(False, loud)
    assert status.startswith("not converged") and detail.startswith("model mismatch") and "66.2 Hz" in detail
    lines = diagnostic_lines(loud)
    assert lines[0].startswith("WARNING") and any("66.2 Hz" in ln and "--mount 66.2" in ln for ln in lines)
    # a misfit may be the optimiser's (a stop short of the minimum): the report says so, with its fix
    assert any("stopped short of the minimum" in ln and "--method lm" in ln for ln in lines)
    assert not any("stopped short" in ln for ln in diagnostic_lines(quiet))


# -- the bundled logs at their true parameters ---------------------------------------------------
def head(log, n: int):
    """The first n samples of a gimbal log (in memory; a shorter log costs a shorter solve)."""
    cut = {
        f.name: getattr(log, f.name)[:n]
        for f in dataclasses.fields(log)
        if isinstance(getattr(log, f.name), np.ndarray) and getattr(log, f.name).shape == log.t.shape
    }
    return dataclasses.replace(log, **cut)


def at_truth(paths, model, n: int | None = None, free: str = "friction.sigma0"):
    """(problem, u_of): the logs' (first n samples') residual problem at the synthetic truth, one
    parameter ``free`` (its value given to ``u_of(value)``, None: the truth), phases from the
    sidecars."""
    truth = sj.load_params(REPO / "data" / "params_true.json", sj.paper_params())
    logs = [load_log(p) if n is None else head(load_log(p), n) for p in paths]
    pr = Problem(logs, [free], truth, None, kind="levels", model=model)
    phases = [float(lg.metadata["x_experiment"]["initial"]["spin_angle_rad"]) for lg in logs]

    def u_of(value=None):
        v = float(model.get_param(truth, free)) if value is None else value
        return jnp.asarray(np.concatenate([pr.transform.to_unconstrained({free: v}, truth), phases]))

    return pr, u_of


@pytest.mark.slow
def test_no_false_alarm_on_any_bundled_clean_log():
    paths = sorted((REPO / "data" / "logs").glob("*.csv"))
    pr, u_of = at_truth(paths, SGCMGFitModel())
    diag = residual_diagnostics(pr, u_of())
    assert diag["verdict"] == "model explains the data", [(e["log"], e["findings"]) for e in diag["logs"]]


def test_a_broad_bump_is_found_on_the_coarse_spectrum_and_white_noise_has_none():
    """A band of extra noise 16 Hz wide at 440 Hz, 6x the background (the EMPS record's kind)."""
    rng = np.random.default_rng(8)
    n = 20000
    f = np.fft.rfftfreq(n, 1 / FS)
    band = np.fft.rfft(rng.standard_normal(n)) * ((f > 432) & (f < 448))
    x = rng.standard_normal(n) + math.sqrt(5.0) * np.fft.irfft(band, n)
    (bump,) = [p for p in diagnose_residual(x, FS)["peaks"] if p["kind"] == "bump"]
    assert bump["frequency_Hz"] == pytest.approx(440.0, abs=6.0) and bump["width_Hz"] > 8.0
    assert diagnose_residual(rng.standard_normal(n), FS)["peaks"] == []


def test_a_perfect_or_short_residual_gives_numbers_not_errors():
    zero = diagnose_residual(np.zeros(300), FS, resolution=None, stated_noise=0.0)
    assert zero["findings"] == [] and zero["std_over_floor"] == 0.0 and zero["ljung_box"]["p_value"] == 1.0
    short = diagnose_residual(np.random.default_rng(9).standard_normal(12), FS)
    assert short["ljung_box"]["lags"] <= 4 and math.isfinite(short["ljung_box"]["statistic"])
