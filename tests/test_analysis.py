"""Signal analysis (_analysis): signals with known answers, jit/vmap, and one real trajectory."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from helpers import assert_close

import sgcmg_jax as sj
from sgcmg_jax._analysis import (
    amplitude_spectrum,
    fluctuation_amplitude,
    fluctuation_std,
    harmonic_amplitudes,
    settling_time,
    stable_window,
    stiffness_statistics,
    transient_length,
)

F0 = 66.7  # Hz: 1x at 4000 rpm (Figs. 17, 21)
FS = 1000.0  # Hz: the paper's encoder rate
AMPS = np.array([1.6, 0.04, 0.6])
PHASES = np.array([0.3, -1.1, 2.0])
OFFSET = 0.738


def _harmonic_signal(duration=1.0, amps=AMPS, offset=OFFSET):
    ts = np.arange(int(round(duration * FS)) + 1) / FS
    x = offset + sum(a * np.sin(2 * np.pi * (h + 1) * F0 * ts + p) for h, (a, p) in enumerate(zip(amps, PHASES)))
    return ts, x


def test_stable_window_is_t_ge_t_stable():
    ts = np.arange(11) * 0.1
    assert np.array_equal(np.asarray(stable_window(ts, 0.45)), ts >= 0.45)


def test_harmonic_amplitudes_are_exact_for_a_sum_of_sinusoids():
    ts, x = _harmonic_signal()
    # 66.7 Hz is not a whole number of periods in the window: no leakage all the same.
    assert_close(harmonic_amplitudes(ts, x, F0), AMPS, rtol=1e-10, what="full record")
    mask = stable_window(ts, 0.2137)
    assert_close(harmonic_amplitudes(ts, x, F0, mask=mask), AMPS, rtol=1e-10, what="masked")
    assert_close(harmonic_amplitudes(ts, x, F0, harmonics=(3, 1, 2)), AMPS[[2, 0, 1]], rtol=1e-10, what="order")
    # Samples outside the mask do not matter.
    x_bad = np.where(np.asarray(mask), x, 1e3)
    assert_close(harmonic_amplitudes(ts, x_bad, F0, mask=mask), AMPS, rtol=1e-10, what="ignores unmasked")


def test_amplitude_spectrum_peaks_at_the_harmonics_within_hann_accuracy():
    ts, x = _harmonic_signal()
    freqs, amp = map(np.asarray, amplitude_spectrum(ts, x))
    n = ts.size
    assert freqs.shape == amp.shape == (n // 2 + 1,)
    df = FS / n
    assert_close(freqs[1], df, rtol=1e-12, what="bin spacing")
    for h, a in zip((1, 2), AMPS[:2]):
        f = h * F0
        near = np.abs(freqs - f) <= 3 * df
        k = np.flatnonzero(near)[np.argmax(amp[near])]
        assert abs(freqs[k] - f) <= df, f"{h}x peak at {freqs[k]} Hz, expected {f} Hz"
        # Hann scalloping reads low by at most 15.1 % (half a bin); leakage of the others is < 1 %.
        assert 0.84 * a <= amp[k] <= 1.01 * a, f"{h}x amplitude {amp[k]} vs {a}"
    f = 3 * F0
    near = np.abs(freqs - f) <= 3 * df
    k = np.flatnonzero(near)[np.argmax(amp[near])]
    assert abs(freqs[k] - f) <= df and 0.84 * AMPS[2] <= amp[k] <= 1.01 * AMPS[2]
    assert amp[0] < 1e-12, "the (Hann-weighted) mean is removed"
    # On a bin frequency the coherent-gain correction reads the amplitude exactly (up to leakage).
    x_bin = 2.5 * np.sin(2 * np.pi * 100.0 * ts[:-1])
    freqs_b, amp_b = map(np.asarray, amplitude_spectrum(ts[:-1], x_bin))
    k = int(np.argmax(amp_b))
    assert freqs_b[k] == 100.0
    assert_close(amp_b[k], 2.5, rtol=2e-3, what="on-bin amplitude")


def test_fluctuation_amplitude_and_std_of_a_sinusoid():
    ts = np.arange(2001) / FS  # 50 Hz: 20 samples per period, the peaks are samples
    x = 0.3 + 1.7 * np.sin(2 * np.pi * 50.0 * ts)
    mask = stable_window(ts, 0.5)
    assert_close(fluctuation_amplitude(x, mask), 1.7, rtol=1e-12, what="amplitude")
    # Whole periods (t in [0.5, 1.98], 74 periods): the discrete std is exactly A / sqrt(2).
    whole = np.asarray(mask) & (ts < 1.98 - 1e-9)
    assert_close(fluctuation_std(x, whole), 1.7 / math.sqrt(2.0), rtol=1e-12, what="std")
    mean, amp = stiffness_statistics(1e5 + 3e3 * np.sin(2 * np.pi * 50.0 * ts), whole)
    assert_close(mean, 1e5, rtol=1e-12, what="stiffness mean")
    assert_close(amp, 3e3, rtol=1e-12, what="stiffness fluctuation")
    assert np.isnan(float(fluctuation_amplitude(x, np.zeros(ts.size, bool)))), "empty mask -> NaN"


def test_settling_time_of_a_first_order_step_response():
    dt, t0, tau, band = 1e-3, 0.1, 0.05, 0.02
    ts = np.arange(2001) * dt
    x = np.where(ts >= t0, 1.0 - np.exp(-(ts - t0) / tau), 0.0)
    exact = tau * math.log(1.0 / band)
    for final in (None, 1.0):
        s = float(settling_time(ts, x, t0, final=final, band=band))
        assert exact - 1e-12 <= s <= exact + dt + 1e-12, (final, s, exact)
    # A scaled, offset step from 2 to -3 (negative step size) settles at the same time.
    s = float(settling_time(ts, 2.0 - 5.0 * x, t0, band=band))
    assert exact - 1e-12 <= s <= exact + dt + 1e-12
    # Not settled within the record: inf.
    assert np.isinf(float(settling_time(ts, x, t0, final=2.0)))


def test_transient_length_of_a_decaying_plus_steady_sinusoid():
    A, B, T, tol = 1.0, 1.0, 0.1, 0.05
    exact = T * math.log(A / (tol * B))  # 0.2996 s
    # One frequency: the envelope (A e^{-t/T} + B) is tested at the peaks, every half period.
    f = 75.0
    ts = np.arange(10001) * 1e-4
    x = 0.2 + (A * np.exp(-ts / T) + B) * np.sin(2 * np.pi * f * ts)
    t_star = float(transient_length(ts, x, tol))
    assert exact - 0.5 / f <= t_star <= exact + 1e-4, (t_star, exact)
    # Two frequencies (whirl at 400 Hz on the 75 Hz orbit): peaks repeat every 1/gcd = 40 ms.
    x2 = A * np.exp(-ts / T) * np.sin(2 * np.pi * 400.0 * ts) + B * np.sin(2 * np.pi * f * ts)
    t_star2 = float(transient_length(ts, x2, tol, window=0.2))
    assert exact - 1.0 / 25.0 <= t_star2 <= exact + 1e-4, (t_star2, exact)
    # A steady signal has no transient.
    assert float(transient_length(ts, B * np.sin(2 * np.pi * f * ts), tol)) == 0.0


def test_jit_and_vmap_equal_a_loop():
    ts, _ = _harmonic_signal(0.5)
    scales = jnp.asarray([0.5, 1.0, 2.0])
    decay = jnp.asarray([0.03, 0.05, 0.08])

    def signal(s, T):
        steady = s * jnp.sin(2 * jnp.pi * F0 * ts) + 0.3 * s * jnp.sin(2 * jnp.pi * 3 * F0 * ts + 0.4)
        return steady + jnp.exp(-ts / T) * jnp.sin(2 * jnp.pi * 400.0 * ts) + (1.0 - jnp.exp(-ts / T))

    def analyse(s, T):
        x = signal(s, T)
        mask = stable_window(ts, 0.2)
        return {
            "amp": fluctuation_amplitude(x, mask),
            "std": fluctuation_std(x, mask),
            "harm": harmonic_amplitudes(ts, x, F0, (1, 2, 3), mask),
            "spec": amplitude_spectrum(ts, x, mask)[1],
            "stiff": jnp.stack(stiffness_statistics(x, mask)),
            "trans": transient_length(ts, x, 0.05),
            "settle": settling_time(ts, 1.0 - jnp.exp(-ts / T), 0.0),
        }

    batched = jax.jit(jax.vmap(analyse))(scales, decay)
    for i in range(scales.shape[0]):
        single = analyse(float(scales[i]), float(decay[i]))
        for key in single:
            assert_close(batched[key][i], single[key], rtol=1e-9, atol=1e-12, what=key)
    # The decaying 400 Hz whirl and the slow offset leak slightly into the fit: 1x to 1e-3.
    assert_close(batched["harm"][:, 0], scales, rtol=1e-3, what="1x of the batch")


def test_on_a_short_simulation_the_1x_harmonic_of_the_gimbal_rate_dominates():
    p = sj.paper_params()
    inputs = sj.Inputs.constant(4500.0)
    ts = np.arange(601) / 2000.0  # 0.3 s at 2 kHz: 1x = 75 Hz, 3x = 225 Hz below Nyquist
    traj = sj.simulate(p, inputs, ts, y0=sj.steady_initial_state(p, inputs))
    out = sj.trajectory_outputs(traj, p, inputs)
    mask = stable_window(traj.ts, 0.1)
    harm = np.asarray(harmonic_amplitudes(traj.ts, traj.omega, 4500.0 / 60.0, (1, 2, 3), mask))
    assert np.all(np.isfinite(harm)) and harm[0] > harm[1] and harm[0] > harm[2], harm
    freqs, amp = map(np.asarray, amplitude_spectrum(traj.ts, traj.omega, mask))
    assert abs(freqs[np.argmax(amp)] - 75.0) <= 2 * (freqs[1] - freqs[0])
    ripple = float(fluctuation_amplitude(traj.omega, mask))
    # A 3x component can flatten the peaks below the 1x amplitude, never above the sum.
    assert 0.5 * harm[0] <= ripple <= harm.sum() * 1.05, (ripple, harm)
    assert 0.0 < float(fluctuation_std(traj.omega, mask)) < ripple
    k_mean, k_amp = map(float, stiffness_statistics(out["k_phi"], mask))
    assert 5e4 < k_mean < 2e5 and 0.0 < k_amp < k_mean
    assert 0.0 <= float(transient_length(traj.ts, traj.omega)) < 0.24
