"""The wave torque made ahead (nonuniform FFT + interpolation) against the sum of cosines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab import parameters as gp
from gyrostab import wave
from gyrostab.wave import ahead


def _extended_sum(t: np.ndarray, p) -> np.ndarray:
    """Eq 2.36 by its definition in extended precision (x86 long double): the reference, whose
    own argument rounding (~1e-15 of the RMS at 180 s) is far below the 1e-12 contract."""
    rel = wave.realisation(p)
    ext = np.longdouble
    tau = t.astype(ext) - ext(p.start_time)
    phase = np.multiply.outer(tau, rel.frequencies.astype(ext)) + rel.phases.astype(ext)
    values = (np.cos(phase) @ rel.amplitudes.astype(ext)).astype(float)
    return np.where(tau >= 0.0, values, 0.0)


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18, reason="no extended precision")
@pytest.mark.parametrize(("h", "seed", "start"), [(1e-3, 2024, 0.0), (1e-3, 7, 0.0123),
                                                  (2.5e-4, 3, 1.0), (0.01, 11, 0.0)])
def test_wave_ahead_equals_the_sum_of_cosines_within_1e_12_of_the_rms(h, seed, start):
    """The wave FMU's contract (1e-12 of the realisation's RMS), at the first samples, around
    two chunk boundaries and at random samples over 180 s. Measured on the 1 ms grid: 1e-14
    RMS, 6e-14 at worst (float64 rounding of the gridding and the FFT)."""
    p = gp.load("wave").replace(seed=seed, start_time=start)
    n = round(180.0 / h) + 1
    made = ahead.WaveAhead(p, h, n)
    values = made.block(0, n)
    size = ahead.AHEAD_CHUNK * made.m
    rng = np.random.default_rng(seed)
    ks = np.unique(np.concatenate([np.arange(300), np.arange(size - 50, size + 50),
                                   np.arange(5 * size - 50, 5 * size + 50),
                                   rng.integers(0, n, 1500), [n - 1]]))
    error = values[ks] - _extended_sum(ks * h, p)
    rms = math.sqrt(wave.realisation(p).variance)
    assert np.sqrt(np.mean(error**2)) <= 1e-12 * rms
    assert np.max(np.abs(error)) <= 1e-12 * rms
    assert np.all(values[np.arange(n) * h < start] == 0.0)


def test_wave_ahead_blocks_do_not_depend_on_what_was_asked_before():
    p = gp.load("wave")
    n = 20_001
    whole = ahead.WaveAhead(p, 1e-3, n).block(0, n)
    pieces = ahead.WaveAhead(p, 1e-3, n)
    rng = np.random.default_rng(1)
    for _ in range(30):
        a, b = sorted(rng.integers(0, n + 1, 2).tolist())
        np.testing.assert_array_equal(pieces.block(a, b), whole[a:b])
    with pytest.raises(ValueError, match="outside"):
        pieces.block(0, n + 1)


@pytest.mark.parametrize("signal", ["chirp", "sine", "step", "none"])
def test_wave_ahead_of_other_signals_is_the_block_signal_on_the_grid(signal):
    p = gp.load("wave").replace(signal=signal, start_time=0.5)
    n = 9001
    np.testing.assert_array_equal(ahead.WaveAhead(p, 1e-3, n).block(0, n),
                                  wave.tau_wave(np.arange(n) * 1e-3, p))


def test_wave_ahead_with_no_gain_is_zero_and_the_error_bound_is_below_the_contract():
    p = gp.load("wave").replace(gain=0.0)
    assert not ahead.WaveAhead(p, 1e-3, 5000).block(0, 5000).any()
    # Lagrange interpolation of the highest component at the coarse spacing: 1.3e-15 of its
    # amplitude, so far below 1e-12 of the RMS even if all amplitudes added up (sum |a| is
    # ~20 RMS for the shipped spectra)
    assert ahead.interpolation_error_bound(ahead.COARSE_PHASE) < 2e-15
    assert ahead.coarse_steps(gp.load("wave"), 1e-3) == 20
