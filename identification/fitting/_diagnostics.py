"""Residual diagnostics of a fit: does the model explain the data, and can the intervals be trusted?

For every log and channel of the residuals the fit minimised (its last stage), in the channel's unit:

* **Excess over the noise floor**: the residual standard deviation s against the floor the
  measurement implies, sigma_f = sqrt(sigma_n^2 + q^2 / 12) (q the encoder resolution, sigma_n the
  log's stated white noise; a gimbal log states it in ``x_experiment.measurement.angle_noise_rad``).
  Where no noise is stated, sigma_f is estimated from the residual's high-frequency band
  (0.3 fs .. 0.5 fs), where a smooth model error has little power: the median of the Welch
  spectrum there (``scipy.signal.welch``), corrected for the median's bias (the median of
  chi-square(nu) / nu, ``scipy.stats.chi2``), sigma^2 = PSD fs / 2.  For residuals of
  increments (theta_k+1 - theta_k) the floor is sqrt(2) sigma_f and the spectrum is divided by
  the differencing filter's |1 - exp(-i 2 pi f / fs)|^2 first.
* **Whiteness**: the integrated autocorrelation time tau = 1 + 2 sum rho_k (the initial positive
  sequence; ``_uncertainty`` scales the covariance by it) and the Ljung-Box portmanteau
  statistic Q = n (n + 2) sum_{k=1}^{h} rho_k^2 / (n - k), chi-square with h degrees of freedom for
  white residuals (h = min(20, n / 5); the tail from ``scipy.stats.chi2``); for increments of
  white noise rho_1 = -1/2 by construction, so lags 2..h are used with Bartlett's variance
  (1 + 2 rho_1^2) / n.
* **Spectral peaks**: bins of the Welch spectrum (Hann, segments of 2^k <= n / 1.5 samples, at
  most 4096, half overlapping) at least ``PEAK_RATIO`` times the local background (a running
  median over +-12 bins, bias-corrected) and significant (chi-square tail below 1e-3 over all
  bins), searched from bin 12 up (where the background window fits whole); adjacent bins make
  one peak, its frequency refined by a parabola through the log power.  Broad bumps are searched
  the same way on a coarse spectrum (segments of 256, ``BUMP_RATIO`` = 3 above the background)
  where the log is long enough (n >= 1024).  A peak within max(2 bins, 2 %) of a flywheel
  harmonic n f_fly (or the alias of the first three) is labelled as one, a peak in the band of the
  encoder's count rate (a quantization tone) as that; a peak is a finding when it is neither a
  tone nor small (``LINE_VARIANCE`` of the floor's variance and ``LINE_SHARE`` of the residual's).

``residual_diagnostics(problem, u)`` returns a plain dict (fit.json's ``diagnostics`` block);
``diagnostic_lines(diag)`` the warning lines of the printed report.  The verdict: "model
mismatch" when any log's s exceeds ``RATIO_LIMIT`` sigma_f, its residuals are clearly coloured
(Ljung-Box p < ``WHITE_P`` and tau > ``TAU_LIMIT``) or it has a peak that is a finding (whether
at a flywheel harmonic or not: the report words them differently); otherwise "model explains the
data".
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from scipy import signal, stats

__all__ = [
    "BUMP_RATIO",
    "BUMP_SEGMENT",
    "LINE_SHARE",
    "LINE_VARIANCE",
    "PEAK_RATIO",
    "RATIO_LIMIT",
    "TAU_LIMIT",
    "WHITE_P",
    "autocorrelation_time",
    "diagnose_residual",
    "diagnostic_lines",
    "fit_status",
    "ljung_box",
    "noise_floor_from_spectrum",
    "residual_diagnostics",
    "spectral_peaks",
    "welch",
]

RATIO_LIMIT = 1.5  # s / sigma_f above this: the model leaves more than the measurement noise
TAU_LIMIT = 1.5  # autocorrelation time (samples) above this and ...
WHITE_P = 1e-6  # ... a Ljung-Box p-value below this: coloured residuals
PEAK_RATIO = 10.0  # a spectral peak stands this far (10 dB) above its local background
LINE_VARIANCE = 0.25  # ... and matters when it holds this fraction of the noise floor's variance
LINE_SHARE = 0.01  # ... and this fraction of the residual's
BUMP_SEGMENT = 256  # Welch segment of the coarse spectrum that finds broad bumps ...
BUMP_RATIO = 3.0  # ... standing this far (5 dB) above their background
_PEAK_ALPHA = 1e-3  # family-wise false-alarm probability of the peak search per residual
_BACKGROUND_HALF_WIDTH = 12  # bins either side in the running median
_HF_BAND = (0.3, 0.5)  # of the sampling rate: where the noise floor is estimated


# -- spectra and statistics --------------------------------------------------------------------
def _segment_length(n: int) -> int:
    return int(min(4096, 2 ** max(3, math.floor(math.log2(max(n / 1.5, 8))))))


def welch(x, fs: float, nperseg: int | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """One-sided Welch power spectral density of x (unit^2 / Hz), ``scipy.signal.welch``: Hann window
    without its zero end points, half-overlapping segments of ``nperseg`` samples (default
    ``_segment_length(n)``), each detrended by its mean, the segments' periodograms averaged.
    Returns (frequencies (Hz), PSD, nu): nu is the approximate chi-square degrees of freedom of each
    bin (2 K / (1 + 2 c^2), K segments, c = 0.167 the Hann window's overlap correlation).  White noise
    of variance sigma^2 has PSD 2 sigma^2 / fs, in every bin (the DC and Nyquist bins included)."""
    x = np.asarray(x, np.float64)
    n = x.size
    seg = min(n, nperseg or _segment_length(n))
    step = max(seg // 2, 1)
    win = np.hanning(seg + 2)[1:-1]  # strictly positive ends (scipy's "hann" has zeros): no sample lost
    # (scipy's annotation types the window as its default's str; an array is documented and works)
    f, psd = signal.welch(x, fs, window=win, nperseg=seg, noverlap=seg - step, detrend="constant")  # pyright: ignore[reportArgumentType]
    # scipy halves the DC and Nyquist bins (a density over half-width bins); the running median and
    # the noise floor read every bin as a level of the spectrum, so they are put on their neighbours'
    psd[0] *= 2.0
    if seg % 2 == 0:
        psd[-1] *= 2.0
    k = (n - seg) // step + 1
    nu = 2.0 * k / (1.0 + 2.0 * 0.167**2) if k > 1 else 2.0
    return f, psd, nu


def _median_bias(nu: float) -> float:
    """Median of chi-square(nu) / nu: a median of PSD bins under-reads the mean by it."""
    return float(stats.chi2.median(nu)) / nu


def autocorrelation(x, max_lag: int) -> np.ndarray:
    """Sample autocorrelation rho_0..rho_max_lag (biased estimator, rho_0 = 1; zeros for x = 0)."""
    # stays: numpy's FFT, zero-padded to 2n (no circular wrap); no dependency has a sample ACF
    # (statsmodels' acf is the same computation), scipy.signal.correlate would be the same three lines
    x = np.asarray(x, np.float64) - np.mean(x)
    n = x.size
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[: max_lag + 1]
    return acf / acf[0] if acf[0] > 0 else np.zeros(max_lag + 1)


def autocorrelation_time(x, max_lag: int = 2000) -> float:
    """tau = 1 + 2 sum_k rho_k, summed to the first non-positive rho_k (samples; ~1 for white)."""
    n = np.asarray(x).size
    if n < 8:
        return 1.0
    acf = autocorrelation(x, min(n // 4, max_lag))
    stop = np.flatnonzero(acf[1:] <= 0)
    k = int(stop[0]) + 1 if stop.size else acf.size
    return 1.0 + 2.0 * float(np.sum(acf[1:k]))


def ljung_box(x, lags: int | None = None, *, differenced: bool = False) -> dict:
    """Ljung-Box portmanteau test of whiteness: Q = n (n + 2) sum_k rho_k^2 / (n - k), k = 1..h,
    p = P(chi-square(h) > Q).  ``differenced``: x is a difference of white noise (rho_1 = -1/2
    expected), so k = 2..h and Q is divided by Bartlett's 1 + 2 rho_1^2 = 1.5."""
    # the statistic stays ours: scipy has none, statsmodels' acorr_ljungbox (not a dependency) has no
    # differenced variant; the tail is scipy's
    x = np.asarray(x, np.float64)
    n = x.size
    h = int(lags or max(2, min(20, n // 5)))
    h = max(1, min(h, n // 3))  # a short series: fewer lags, never n - k <= 0
    rho = autocorrelation(x, h)
    k0 = 2 if differenced else 1
    k = np.arange(k0, h + 1)
    q = n * (n + 2) * float(np.sum(rho[k] ** 2 / (n - k)))
    if differenced:
        q /= 1.5
    dof = h - k0 + 1
    return dict(lags=h, statistic=q, dof=dof, p_value=float(stats.chi2.sf(q, dof)))


def noise_floor_from_spectrum(x, fs: float, *, differenced: bool = False) -> float:
    """White-noise standard deviation estimated from the band 0.3 fs .. 0.5 fs of x's spectrum
    (the median, bias-corrected; for ``differenced`` x the differencing filter divided out first)."""
    f, psd, nu = welch(x, fs)
    band = (f >= _HF_BAND[0] * fs) & (f < _HF_BAND[1] * fs)
    if differenced:
        psd = psd / np.maximum(4.0 * np.sin(np.pi * f / fs) ** 2, 1e-300)
    if not np.any(band):
        return float(np.std(x))
    return math.sqrt(float(np.median(psd[band])) / _median_bias(nu) * fs / 2.0)


def _running_median(p: np.ndarray, half: int) -> np.ndarray:
    # stays: the window shrinks at the ends; scipy's median filters pad instead (reflect, nearest, zeros)
    out = np.empty_like(p)
    for i in range(p.size):
        lo, hi = max(0, i - half), min(p.size, i + half + 1)
        out[i] = np.median(p[lo:hi])
    return out


def _aliased(f: float, fs: float) -> float:
    return abs(((f + fs / 2.0) % fs) - fs / 2.0)


def spectral_peaks(
    x,
    fs: float,
    harmonic_of: float | None = None,
    count_rate: tuple[float, float] | None = None,
    *,
    nperseg: int | None = None,
    min_ratio: float = PEAK_RATIO,
    min_bin: int = _BACKGROUND_HALF_WIDTH,
) -> list[dict]:
    """Peaks of x's Welch spectrum (see the module docstring), strongest first: frequency (Hz),
    power over the local background, ``variance`` in the peak above the background (x's unit^2)
    and its share of x's variance; ``harmonic`` n where it sits at the n-th harmonic of
    ``harmonic_of`` (Hz; or its alias); else ``quantization`` m where it lies in the band of the
    m-th harmonic (m <= 4, aliased) of the encoder's count rate ``count_rate`` = (low, high)
    counts per second: quantizing a ramp leaves a sawtooth at the count rate, which the noise
    dithers only partly when it is below a count.  ``nperseg``, ``min_ratio``: the Welch segment
    and the ratio to the background a peak needs (a coarse spectrum with a lower ratio finds broad
    bumps, as ``diagnose_residual`` does); ``min_bin``: the first bin searched, by default where
    the background window fits whole (below it lies the slow misfit, a trend rather than a line,
    and a clipped window reads a steep slope as a peak: 23 Hz for a 0.8 s log at 1 kHz, 3 Hz for
    20 s)."""
    f, psd, nu = welch(x, fs, nperseg)
    if f.size < 8:
        return []
    df = f[1] - f[0]
    bg = _running_median(psd, _BACKGROUND_HALF_WIDTH) / _median_bias(nu)
    ratio = psd / np.maximum(bg, 1e-300)
    m = f.size - 2  # bins other than DC and Nyquist
    # the ratio whose chi-square(nu) / nu tail is alpha / m: significance across all bins
    threshold = max(min_ratio, float(stats.chi2.isf(_PEAK_ALPHA / m, nu)) / nu)
    hot = (ratio >= threshold) & (np.arange(f.size) >= min_bin) & (np.arange(f.size) < f.size - 1)
    # the search stays ours: a peak here is a run of bins above a running background with its skirt,
    # not a local maximum with a prominence (scipy.signal.find_peaks), which a broad bump has many of
    total = float(np.var(x))
    peaks = []
    i = 1
    while i < f.size - 1:
        if not hot[i]:
            i += 1
            continue
        j = i
        while j + 1 < f.size - 1 and hot[j + 1]:
            j += 1
        # the peak's skirt: neighbours still above the background by 3 dB
        a, b = i, j
        while a > 1 and ratio[a - 1] > 2.0:
            a -= 1
        while b < f.size - 2 and ratio[b + 1] > 2.0:
            b += 1
        c = i + int(np.argmax(psd[i : j + 1]))
        fc = float(f[c])
        if 0 < c < f.size - 1:
            y0, y1, y2 = np.log(psd[c - 1 : c + 2])
            den = y0 - 2 * y1 + y2
            if den < 0:
                fc += float(0.5 * (y0 - y2) / den * df)
        share = float(np.sum(psd[a : b + 1] - bg[a : b + 1]) * df / total) if total > 0 else 0.0
        share = min(max(share, 0.0), 1.0)
        peak = dict(
            frequency_Hz=fc,
            width_Hz=float((b - a + 1) * df),
            power_ratio=float(ratio[c]),
            variance=share * total,
            variance_share=share,
        )
        if harmonic_of and harmonic_of > 0:
            tol = max(2.0 * df, 0.02 * fc)
            # harmonics below Nyquist, and the aliases of the first three (a sampled 1x, 2x, 3x)
            n_max = max(3, int(0.5 * fs / harmonic_of))
            for n in range(1, n_max + 1):
                fa = n * harmonic_of if n * harmonic_of <= 0.5 * fs else _aliased(n * harmonic_of, fs)
                if abs(fa - fc) <= tol:
                    peak["harmonic"] = n
                    peak["harmonic_Hz"] = n * harmonic_of
                    break
        if "harmonic" not in peak and count_rate is not None:
            for m in range(1, 5):
                if m * (count_rate[1] - count_rate[0]) >= fs / 2:
                    continue  # the tone sweeps the whole band: no line
                # the aliases of the band [lo, hi], folded into [0, fs / 2], on a grid finer than a bin
                k = int(min(4096, math.ceil(m * (count_rate[1] - count_rate[0]) / df) + 2))
                fa = np.abs(((np.linspace(m * count_rate[0], m * count_rate[1], k) + fs / 2) % fs) - fs / 2)
                if np.min(np.abs(fa - fc)) <= 2 * df:
                    peak["quantization"] = m
                    break
        peaks.append(peak)
        i = b + 1
    return sorted(peaks, key=lambda p: -p["power_ratio"])


# -- one residual ------------------------------------------------------------------------------
def diagnose_residual(
    r,
    fs: float,
    *,
    resolution: float | None = None,
    stated_noise: float | None = None,
    differenced: bool = False,
    harmonic_of: float | None = None,
    count_rate: tuple[float, float] | None = None,
) -> dict:
    """Diagnostics of one residual series r (shape (n,), its unit) sampled at fs (Hz).

    resolution: the sensor's quantization step (q^2 / 12 enters the floor); stated_noise: the
    stated white-noise standard deviation.  Where the noise is not stated the floor is estimated
    from the high-frequency band.  ``differenced``: r is a residual of increments.  harmonic_of,
    count_rate: see ``spectral_peaks``.  A peak counts as a finding ("line") when it is neither a
    quantization tone nor small: its variance at least ``LINE_VARIANCE`` of the floor's and
    ``LINE_SHARE`` of the residual's.
    """
    r = np.asarray(r, np.float64)
    sd = float(np.std(r))
    gain = math.sqrt(2.0) if differenced else 1.0
    hf = noise_floor_from_spectrum(r, fs, differenced=differenced)
    if stated_noise is not None and (stated_noise > 0 or resolution):
        floor = gain * math.sqrt(stated_noise**2 + (resolution or 0.0) ** 2 / 12.0)
        source = "stated: encoder resolution and the log's noise" if resolution else "stated: the log's noise"
    else:
        floor = gain * hf
        source = "estimated from the residual's band 0.3-0.5 fs"  # also where the stated floor is 0
    lb = ljung_box(r, differenced=differenced)
    tau = autocorrelation_time(r)
    peaks = spectral_peaks(r, fs, harmonic_of, count_rate)
    if r.size >= 4 * BUMP_SEGMENT:
        # broad bumps (a damped mode, the EMPS record's 440 Hz) show on a coarse, well averaged
        # spectrum against a background +-12 coarse bins wide; lines already found are not repeated
        coarse_df = fs / BUMP_SEGMENT
        bumps = spectral_peaks(r, fs, harmonic_of, count_rate, nperseg=BUMP_SEGMENT, min_ratio=BUMP_RATIO)
        for b in bumps:
            if all(abs(b["frequency_Hz"] - p["frequency_Hz"]) > 2 * coarse_df for p in peaks):
                peaks.append(dict(b, kind="bump"))
    for p in peaks:
        p.setdefault("kind", "line")
    ratio = sd / floor if floor > 0 else (0.0 if sd == 0 else math.inf)
    coloured = lb["p_value"] < WHITE_P and tau > TAU_LIMIT
    findings = []
    if ratio > RATIO_LIMIT:
        findings.append("excess")
    if coloured:
        findings.append("coloured")
    for p in peaks:
        p["relevant"] = (
            "quantization" not in p and p["variance"] >= LINE_VARIANCE * floor**2 and p["variance_share"] >= LINE_SHARE
        )
    if any(p["relevant"] for p in peaks):
        findings.append("line")
    return dict(
        n=int(r.size),
        residual_std=sd,
        noise_floor=floor,
        noise_floor_source=source,
        noise_floor_high_band=gain * hf,
        quantization_floor=gain * resolution / math.sqrt(12.0) if resolution else None,
        std_over_floor=ratio,
        autocorrelation_time=tau,
        ljung_box=lb,
        white=not coloured,
        peaks=peaks,
        flywheel_Hz=harmonic_of,
        findings=findings,
    )


# -- a whole fit -------------------------------------------------------------------------------
def _stated(log, channel: str) -> tuple[float | None, float | None, float | None]:
    """(resolution, stated noise, flywheel frequency in Hz) of a log's channel, where known."""
    res = getattr(log, "encoder_resolution_rad", None) or getattr(log, "encoder_resolution", None)
    if channel not in ("angle", "position"):
        res = None
    noise = None
    meta = getattr(log, "metadata", None)
    if channel == "angle" and isinstance(meta, dict):
        meas = (meta.get("x_experiment") or {}).get("measurement") or {}
        if isinstance(meas.get("angle_noise_rad"), (int, float)):
            noise = float(meas["angle_noise_rad"])
    fly = getattr(log, "flywheel_speed_rpm", None)
    f_fly = float(np.mean(fly)) / 60.0 if fly is not None and np.size(fly) else None
    return (float(res) if res else None), noise, (f_fly if f_fly else None)


def _count_rate(signal, fs: float, resolution: float) -> tuple[float, float]:
    """The 10-90 % range of the encoder's count rate |d signal / dt| / q (counts/s), from the
    measured signal smoothed over 21 samples (its steady parts set the quantization tone)."""
    v = np.abs(np.diff(np.asarray(signal, np.float64))) * fs / resolution
    if v.size >= 21:
        v = np.convolve(v, np.ones(21) / 21, mode="valid")
    lo, hi = np.percentile(v, [10, 90])
    return float(lo), float(hi)


def residual_diagnostics(problem, u) -> dict:
    """Diagnostics of every log and channel of ``problem``'s residuals at ``u`` (see the module docstring).

    Args:
        problem: the ``Problem`` (its logs, channels and residual kind).
        u: the unconstrained variables (physical, then nuisances), e.g. ``FitResult.u``.

    Returns:
        A JSON-ready dict: ``verdict`` ("model explains the data" or "model mismatch"), ``findings``
        with their fixes, ``intervals`` (how far the intervals hold), ``logs`` (one entry per log and
        channel: residual SD against the noise floor, whiteness, spectral lines) and the
        ``thresholds`` used.
    """
    blocks = problem.residual_blocks(problem.residuals_u(jnp.asarray(u)))
    differenced = problem.kind == "increments"
    per_log = []
    for i, d in enumerate(problem.datas):
        ri = blocks[i]
        fs = 1.0 / float(np.median(np.diff(d.ts)))
        for j, (c, _) in enumerate(problem.channels):
            res, noise, f_fly = _stated(d.log, c)
            doc = diagnose_residual(
                ri[j] * problem.scales[c],
                fs,
                resolution=res,
                stated_noise=noise,
                differenced=differenced,
                harmonic_of=f_fly,
                count_rate=_count_rate(d.targets[c], fs, res) if res else None,
            )
            per_log.append(dict(log=d.label, channel=c, residual_kind=problem.kind, **doc))
    findings = _findings(per_log, problem.model.resonance_advice)
    mismatch = any(e["findings"] for e in per_log)
    return dict(
        verdict="model mismatch" if mismatch else "model explains the data",
        findings=findings,
        intervals=_interval_trust(per_log, mismatch),
        logs=per_log,
        thresholds=dict(
            std_over_floor=RATIO_LIMIT, ljung_box_p=WHITE_P, autocorrelation_time=TAU_LIMIT, peak_ratio=PEAK_RATIO
        ),
    )


def _cluster(peaks: list[tuple[float, dict, dict]], tol_hz: float) -> list[list[tuple[float, dict, dict]]]:
    groups: list[list[tuple[float, dict, dict]]] = []
    for item in sorted(peaks, key=lambda t: t[0]):
        if groups and item[0] - groups[-1][-1][0] <= tol_hz:
            groups[-1].append(item)
        else:
            groups.append([item])
    return groups


def _findings(per_log: Sequence[dict], advice) -> list[dict]:
    out = []
    for e in per_log:
        where = f"{e['log']} ({e['channel']})"
        if "excess" in e["findings"]:
            out.append(
                dict(
                    kind="excess_residual",
                    where=where,
                    message=f"residual SD {e['residual_std']:.3g} is {e['std_over_floor']:.1f}x the noise floor "
                    f"{e['noise_floor']:.3g} ({e['noise_floor_source']}): the model does not explain the data",
                    fix="look for what the model lacks (the peaks below, the fit_logs.png residuals); until then "
                    "the estimates may be biased beyond their intervals",
                )
            )
        if "coloured" in e["findings"]:
            out.append(
                dict(
                    kind="coloured_residual",
                    where=where,
                    message=f"residuals not white: autocorrelation time {e['autocorrelation_time']:.3g} samples, "
                    f"Ljung-Box p = {e['ljung_box']['p_value']:.2g} over {e['ljung_box']['lags']} lags",
                    fix="the error bars are widened by sqrt(tau) (an approximation); a bias from model error is "
                    "not in them",
                )
            )
    # peaks across logs: a line at one frequency in logs at different flywheel speeds is the stand's
    relevant = [(p["frequency_Hz"], p, e) for e in per_log for p in e["peaks"] if p["relevant"]]
    unexplained = [t for t in relevant if "harmonic" not in t[1]]
    harmonic = [t for t in relevant if "harmonic" in t[1]]
    for group in _cluster(unexplained, 3.0):
        f = float(np.average([g[0] for g in group], weights=[g[1]["power_ratio"] for g in group]))
        logs = sorted({g[2]["log"] for g in group})
        also = sorted({h[2]["log"] for h in harmonic if abs(h[0] - f) <= 3.0} - set(logs))
        share = max(g[1]["variance_share"] for g in group)
        msg = (
            f"an unmodelled resonance at {f:.1f} Hz in {len(logs)} log(s) "
            f"(up to {100 * share:.0f} % of the residual variance)"
        )
        if also:
            msg += f"; also in {', '.join(also)}, where it coincides with a flywheel harmonic"
        fix = advice(f) or "model it, or exclude the band from the fit"
        out.append(dict(kind="resonance", frequency_Hz=f, logs=logs, message=msg, fix=fix))
    for group in _cluster([h for h in harmonic if not any(abs(h[0] - x[0]) <= 3.0 for x in unexplained)], 3.0):
        p = max(group, key=lambda t: t[1]["power_ratio"])[1]
        fix = (
            "either the unbalance/rocking model is off or a stand resonance sits near this speed; a log at "
            "another flywheel speed tells them apart"
        )
        line_advice = advice(p["frequency_Hz"])
        if line_advice:
            fix += f"; if the line stays at {p['frequency_Hz']:.1f} Hz: {line_advice}"
        out.append(
            dict(
                kind="flywheel_line",
                frequency_Hz=p["frequency_Hz"],
                logs=sorted({x[2]["log"] for x in group}),
                message=f"a residual line at {p['frequency_Hz']:.1f} Hz, at flywheel harmonic {p['harmonic']} "
                f"({p['harmonic_Hz']:.1f} Hz; {100 * p['variance_share']:.0f} % of the residual variance)",
                fix=fix,
            )
        )
    return out


def _interval_trust(per_log: Sequence[dict], mismatch: bool) -> str:
    if not mismatch:
        return "white residuals at the noise floor: the Gauss-Newton intervals hold"
    if any("excess" in e["findings"] or "line" in e["findings"] for e in per_log):
        return (
            "model mismatch: the intervals measure the scatter of the misfit, not the error of the "
            "estimates (a bias from what the model lacks is not in them); do not trust their coverage"
        )
    return "coloured residuals: the intervals are widened by sqrt(tau), an approximation; their coverage is not tested"


def fit_status(converged: bool, diag: dict | None) -> tuple[str, str]:
    """(status, status_detail) of fit.json: convergence, and whether the model explains the data."""
    found = "; ".join(f["message"] for f in (diag or {}).get("findings", [])[:3])
    if not converged:
        verdict = (diag or {}).get("verdict", "")
        return "not converged (max iterations reached)", f"{verdict}: {found}" if found else verdict
    if diag is None:
        return "converged", ""
    if diag["verdict"] == "model mismatch":
        return "converged, model mismatch", found
    return "converged, model explains the data", ""


STOPPED_SHORT = (
    "WARNING: or the optimiser stopped short of the minimum (a local minimum or a plateau of the cost: "
    "2 of 50 LM fits from random starts on noise-free logs, and L-BFGS on the gimbal benchmark, end so, "
    "benchmarks/results/) -> refit from other starts (--multistart N, --start FILE) or with --method lm; "
    "a misfit that stays is the model's"
)


def diagnostic_lines(diag: dict | None) -> list[str]:
    """The printed report's lines: the verdict, each finding with its fix, and the intervals' trust.

    Args:
        diag: ``residual_diagnostics``' dict, or None.

    Returns:
        The lines (no newlines); empty for None.
    """
    if not diag:
        return []
    if diag["verdict"] != "model mismatch":
        return [f"diagnostics: {diag['verdict']} ({diag['intervals']})"] + _minor_lines(diag)
    lines = ["WARNING: converged or not, the model does not explain the data. Intervals: " + diag["intervals"]]
    # a misfit is the model's or the optimiser's: a stop short of the minimum looks the same here
    lines.append(STOPPED_SHORT)
    for f in diag["findings"]:
        where = f" [{f['where']}]" if "where" in f else ""
        lines.append(f"WARNING: {f['message']}{where} -> {f['fix']}")
    return lines + _minor_lines(diag)


def _minor_lines(diag: dict) -> list[str]:
    """A note of the spectral features too small to be findings (fit.json's diagnostics list them)."""
    out = []
    for e in diag.get("logs", []):
        minor = [p for p in e["peaks"] if not p["relevant"] and "quantization" not in p]
        if minor:
            feats = ", ".join(
                f"{p['frequency_Hz']:.1f} Hz" + (" (bump)" if p.get("kind") == "bump" else "")
                for p in sorted(minor, key=lambda p: p["frequency_Hz"])
            )
            out.append(f"note: small residual lines in {e['log']} ({e['channel']}): {feats}")
    return out
