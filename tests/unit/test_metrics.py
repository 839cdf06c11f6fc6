"""Metrics: RMS/MAX windows, roll reduction, power ratio and the thesis's FFT area."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab.design import metrics
from gyrostab.errors import ParameterError

DT = 1e-3
T = np.arange(0.0, 180.0 + DT / 2, DT)


def _irregular_roll(seed: int = 3) -> np.ndarray:
    """A roll-like signal: 0.4 Hz and 0.8 Hz lines plus seeded white noise [rad]."""
    rng = np.random.default_rng(seed)
    return (
        0.02 * np.sin(2 * math.pi * 0.4 * T)
        + 0.01 * np.sin(2 * math.pi * 0.8 * T + 1.0)
        + 0.003 * rng.standard_normal(T.size)
    )


@pytest.mark.parametrize("method", ["welch", "periodogram"])
def test_psd_area_ratio_of_a_signal_with_itself_and_with_half_of_it(method):
    y = _irregular_roll()
    # both areas are computed by the same linear-in-y^2 operator: rounding only
    assert metrics.psd_area_ratio(T, y, y, (70, 180), method=method) == pytest.approx(1.0,
                                                                                  rel=1e-12)
    assert metrics.psd_area_ratio(T, 0.5 * y, y, (70, 180), method=method) == pytest.approx(
        0.25, rel=1e-12
    )


def test_power_area_is_the_variance():
    y = _irregular_roll()
    variance = np.var(y[(T >= 70) & (T <= 180)])
    # periodogram + Parseval: exact but for the trapezoid's half-weight end lines (~1e-5)
    assert metrics.power_area(T, y, (70, 180), method="periodogram") == pytest.approx(
        variance, rel=1e-3
    )
    # Welch with Hann segments: leakage and segment averaging, a few per cent
    assert metrics.power_area(T, y, (70, 180)) == pytest.approx(variance, rel=3e-2)


def test_power_area_band_limit_drops_the_upper_line():
    y = 0.02 * np.sin(2 * math.pi * 0.4 * T) + 0.01 * np.sin(2 * math.pi * 0.8 * T)
    below = metrics.power_area(T, y, (70, 180), method="periodogram", f_max=0.6)
    # only the 0.4 Hz line survives: a^2/2 = 2e-4 (periodogram leakage of a non-bin line <1%)
    assert below == pytest.approx(0.02**2 / 2, rel=1e-2)


def test_rms_and_peak_of_a_sine_over_whole_periods():
    a = 0.3
    y = a * np.sin(2 * math.pi * 0.5 * T)
    # 110 s = 55 periods sampled at 1 kHz, inclusive end adds one sample: error ~ 1/110000
    assert metrics.rms(T, y, (70, 180)) == pytest.approx(a / math.sqrt(2), rel=1e-4)
    assert metrics.peak(T, y, (70, 180)) == pytest.approx(a, rel=1e-6)


def test_rms_is_about_zero_not_the_standard_deviation():
    y = 0.1 + 0.0 * T  # a pure offset (precession drift) has RMS 0.1, standard deviation 0
    assert metrics.rms(T, y) == pytest.approx(0.1, rel=1e-12)


def test_window_is_inclusive_and_selects_samples():
    t = np.arange(0.0, 10.0, 1.0)
    y = np.arange(10.0)
    tw, yw = metrics.select_window(t, y, (2.0, 4.0))
    np.testing.assert_array_equal(yw, [2.0, 3.0, 4.0])
    assert metrics.peak(t, y, (2.0, 4.0)) == 4.0


def test_window_stats_in_degrees():
    roll = np.radians(1.0) * np.sin(2 * math.pi * 0.5 * T)
    precession = np.full(T.shape, np.radians(10.0))
    stats = metrics.window_stats(T, roll, precession, (70, 180))
    assert stats["roll_rms_deg"] == pytest.approx(1 / math.sqrt(2), rel=1e-4)  # as above
    assert stats["roll_max_deg"] == pytest.approx(1.0, rel=1e-6)
    assert stats["precession_rms_deg"] == pytest.approx(10.0, rel=1e-12)
    assert stats["precession_max_deg"] == pytest.approx(10.0, rel=1e-12)


def test_roll_reduction_and_variance_reduction():
    assert metrics.roll_reduction(0.5, 1.0) == pytest.approx(50.0, rel=1e-15)
    assert metrics.variance_reduction(0.5, 1.0) == pytest.approx(75.0, rel=1e-15)
    # power ratio = (1 - RR)^2 (physics.md 5)
    y = _irregular_roll()
    ratio = metrics.psd_area_ratio(T, 0.3 * y, y, (70, 180))
    rr = metrics.roll_reduction(metrics.rms(T, 0.3 * y), metrics.rms(T, y))
    assert ratio == pytest.approx((1 - rr / 100) ** 2, rel=1e-9)


def test_fft_amplitude_spectrum_and_area():
    a, f0 = 0.02, 0.5  # 0.5 Hz is an FFT bin of the 110 s window (df = 1/110.001 Hz)
    window = (70.0, 180.0 - DT)  # exactly 110 000 samples -> 0.5 Hz is bin 55
    y = a * np.sin(2 * math.pi * f0 * T)
    f, amp = metrics.fft_amplitude_spectrum(T, y, window)
    line = int(np.argmax(amp))
    assert f[line] == pytest.approx(f0, abs=1e-9)
    assert amp[line] == pytest.approx(a, rel=1e-9)  # on-bin sine: exact amplitude
    df = f[1] - f[0]
    # area under a single line of height a with the trapezoid rule: a * df
    assert metrics.fft_area(T, y, window) == pytest.approx(a * df, rel=1e-6)
    # linear in the amplitude (unlike the power ratio)
    assert metrics.fft_area_ratio(T, 0.5 * y, y, window) == pytest.approx(0.5, rel=1e-12)


def test_bad_inputs_are_named():
    with pytest.raises(ParameterError, match=r"metrics\.y"):
        metrics.rms(T, T[:-1])
    with pytest.raises(ParameterError, match=r"metrics\.window"):
        metrics.rms(T, T, (200.0, 300.0))
    with pytest.raises(ParameterError, match=r"metrics\.window"):
        metrics.peak(T, T, (5.0, 1.0))
    uneven = np.cumsum(np.r_[0.0, np.full(99, 0.01), np.full(100, 0.02)])
    with pytest.raises(ParameterError, match=r"metrics\.t .*uniformly spaced"):
        metrics.power_area(uneven, np.sin(uneven))
    with pytest.raises(ParameterError, match=r"metrics\.method"):
        metrics.power_area(T, T, method="fft")
    with pytest.raises(ParameterError, match=r"metrics\.undamped"):
        metrics.psd_area_ratio(T, T, np.zeros_like(T))


def test_fft_area_ratio_is_integrated_over_the_verdict_band_only():
    window = (70.0, 180.0 - DT)  # 110 000 samples: 0.5 Hz and 50 Hz are FFT bins
    roll = 0.02 * np.sin(2 * math.pi * 0.5 * T)
    noise = 0.002 * np.sin(2 * math.pi * 50.0 * T)  # a line far above the roll band
    damped = 0.1 * roll + noise
    assert metrics.FFT_AREA_BAND_HZ == 2.0 and metrics.GOAL_FFT_AREA_RATIO == 0.15
    # in 0..2 Hz only the 0.5 Hz line counts: exactly 0.1 up to rounding
    in_band = metrics.fft_area_ratio(T, damped, roll, window)
    assert in_band == pytest.approx(0.1, rel=1e-9)
    assert metrics.meets_goal(in_band) is True
    # up to Nyquist the 50 Hz line (height 0.002 = the damped 0.5 Hz line) doubles the area
    full = metrics.fft_area_ratio(T, damped, roll, window, f_max=None)
    assert full == pytest.approx(0.2, rel=1e-6)  # on-bin lines: trapezoid areas a * df each
    assert metrics.meets_goal(full) is False


def test_fft_area_ratio_needs_equal_records_and_a_valid_ratio():
    y = _irregular_roll()
    short = T[: T.size // 2]
    with pytest.raises(ParameterError, match=r"metrics\.undamped_t"):
        metrics.fft_area_ratio(T, y, y[: short.size], undamped_t=short)
    # the same record on another time axis (a shifted window of equal length) is fine
    shifted = metrics.fft_area_ratio(T, 0.5 * y, y, (70.0, 180.0),
                                     undamped_t=T + 10.0, undamped_window=(80.0, 190.0))
    assert shifted == pytest.approx(0.5, rel=1e-12)
    with pytest.raises(ParameterError, match=r"metrics\.ratio"):
        metrics.meets_goal(float("nan"))
