"""Wave block: spectra (Hs, periods, JONSWAP normalisation), moment spectrum, synthesis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab import parameters as gp
from gyrostab import wave
from gyrostab.errors import ParameterError
from gyrostab.units import G
from gyrostab.wave import grid as wave_grid

# A grid wide and fine enough that truncation and quadrature errors are < 1e-4 of m0 for
# Tp in 3..8 s (the spectra decay as exp(-B/w^4) below the peak and w^-5 above).
OMEGA = np.linspace(0.01, 60.0, 600_001)


@pytest.mark.parametrize(
    ("label", "spectrum"),
    [
        ("pm", wave.pierson_moskowitz(OMEGA, hs=0.5, tp=4.0)),
        ("bretschneider", wave.bretschneider(OMEGA, hs=2.0, tp=8.0)),
        ("pm_hs", wave.pierson_moskowitz_hs(OMEGA, hs=0.5)),
        ("ittc", wave.ittc(OMEGA, hs=0.5, t1=4.0)),
        ("issc", wave.issc(OMEGA, hs=0.5, mean_frequency=0.25)),
        ("jonswap", wave.jonswap(OMEGA, hs=0.5, tp=4.0, gamma=3.3)),
        ("jonswap_2", wave.jonswap(OMEGA, hs=1.0, tp=6.0, gamma=2.0)),
    ],
)
def test_significant_height_is_4_sqrt_m0_within_half_a_percent(label, spectrum):
    hs = 2.0 if label == "bretschneider" else 1.0 if label == "jonswap_2" else 0.5
    # 0.5 %: the brief's bound; the rounded ISSC (0.1107/0.4427) and DNV JONSWAP
    # (1 - 0.287 ln gamma) normalisations are the only departures (0.01 % and 0.12 %).
    assert wave.significant_height(spectrum, OMEGA) == pytest.approx(hs, rel=5e-3)


def test_pm_wind_height_and_peak_of_a_fully_developed_sea():
    u = 10.0
    s = wave.pierson_moskowitz_wind(OMEGA, wind_speed=u)
    # closed forms from A = a g^2, B = b (g/U)^4: Hs = 2 sqrt(a/b) U^2/g, wp = (4B/5)^(1/4)
    assert wave.significant_height(s, OMEGA) == pytest.approx(
        2.0 * math.sqrt(0.0081 / 0.74) * u**2 / G, rel=1e-4  # quadrature only
    )
    assert 2 * math.pi / wave.peak_period(s, OMEGA) == pytest.approx(0.877 * G / u, rel=2e-3)


def test_pm_shape_period_ratios():
    s = wave.pierson_moskowitz(OMEGA, hs=1.0, tp=5.0)
    # physics.md 3.2: T1 = 0.772 Tp, Tz = 0.711 Tp (quoted to 3 digits -> 1e-3 relative)
    assert wave.mean_period(s, OMEGA) / 5.0 == pytest.approx(0.772, rel=1e-3)
    assert wave.zero_crossing_period(s, OMEGA) / 5.0 == pytest.approx(0.711, rel=1e-3)
    # the peak is at wp = 2 pi / Tp (grid spacing 1e-4 rad/s)
    assert wave.peak_period(s, OMEGA) == pytest.approx(5.0, abs=2e-3)


def test_ittc_and_issc_reproduce_their_mean_period():
    # exact ITTC coefficients: T1 from the moments equals the input (quadrature 1e-4)
    assert wave.mean_period(wave.ittc(OMEGA, hs=1.0, t1=6.0), OMEGA) == pytest.approx(6.0,
                                                                                     rel=1e-4)
    # ISSC with the thesis's rounded coefficients: T1 = 1/f_mean within 0.1 %
    issc = wave.issc(OMEGA, hs=1.0, mean_frequency=1.0 / 6.0)
    assert wave.mean_period(issc, OMEGA) == pytest.approx(6.0, rel=1e-3)
    # and its peak is f_p = 0.772 f_mean (not the 0.722 the thesis prints)
    assert 1.0 / wave.peak_period(issc, OMEGA) == pytest.approx(0.772 / 6.0, rel=2e-3)


@pytest.mark.parametrize(
    ("gamma", "exact", "dnv"),
    [(1.0, 1.000, 1.000), (2.0, 0.803, 0.801), (3.3, 0.656, 0.657), (5.0, 0.538, 0.538),
     (7.0, 0.449, 0.442)],
)
def test_jonswap_normalisation_matches_the_physics_table(gamma, exact, dnv):
    # the table (physics.md 3.3) is printed to 3 decimals: +-0.0006 covers the rounding
    assert wave.jonswap_normalisation(gamma, exact=True) == pytest.approx(exact, abs=6e-4)
    assert wave.jonswap_normalisation(gamma) == pytest.approx(dnv, abs=6e-4)


def test_jonswap_with_gamma_1_is_pierson_moskowitz_and_peaks_at_tp():
    pm = wave.pierson_moskowitz(OMEGA, hs=0.5, tp=4.0)
    np.testing.assert_allclose(wave.jonswap(OMEGA, hs=0.5, tp=4.0, gamma=1.0), pm, rtol=1e-14)
    j = wave.jonswap(OMEGA, hs=0.5, tp=4.0, gamma=3.3)
    assert wave.peak_period(j, OMEGA) == pytest.approx(4.0, abs=1e-3)
    # physics.md 3.3: Tp = 1.199 T1 for gamma = 3.3 (quoted to 3 digits)
    assert 4.0 / wave.mean_period(j, OMEGA) == pytest.approx(1.199, rel=1e-3)


def test_roll_moment_spectrum_is_the_wave_slope_form_not_eq_2_35():
    w = np.array([0.5, 1.0, 2.0, 4.0])
    s_zeta = wave.pierson_moskowitz(w, hs=0.5, tp=4.0)
    s_tau = wave.roll_moment_spectrum(w, s_zeta, ship_mass=17.0, gm=0.15)
    k = w**2 / G
    np.testing.assert_allclose(s_tau, (17.0 * G * 0.15 * k) ** 2 * s_zeta, rtol=1e-14)
    thesis_eq_2_35 = (G * 17.0 * 0.15 * w**2) ** 2 * s_zeta
    np.testing.assert_allclose(thesis_eq_2_35 / s_tau, G**2, rtol=1e-14)
    half = wave.roll_moment_spectrum(w, s_zeta, 17.0, 0.15, slope_coefficient=0.5)
    np.testing.assert_allclose(half, 0.25 * s_tau, rtol=1e-14)


# ---------------------------------------------------------------------------- synthesis
def test_realisation_variance_matches_the_moment_spectrum_m0():
    p = gp.load("wave")
    rel = wave.realisation(p)
    band = np.linspace(p.omega_min, p.omega_max, 200_001)
    m0 = np.trapezoid(wave.moment_spectrum(band, p), band)
    # randomised midpoint quadrature of a smooth spectrum with 633 bins: error ~ 3e-4
    # (measured 7e-5 with the default 0.1-2 Hz band, 3e-4 with the former 0.1-1 Hz one)
    assert rel.variance == pytest.approx(m0, rel=5e-3)
    t = np.arange(0.0, 1800.0, 0.1)  # 0.1 s resolves the 2 Hz band edge (Nyquist 5 Hz)
    tau = wave.tau_wave(t, p)
    # time average over 30 min: the cross terms between components leave ~1 % (measured
    # 0.4 % with the 0.1-2 Hz band, 0.6 % with 0.1-1 Hz)
    assert np.mean(tau**2) == pytest.approx(rel.variance, rel=2e-2)


def test_gain_scales_the_signal():
    t = np.linspace(0.0, 50.0, 5001)
    base = wave.tau_wave(t, gp.load("wave", "tm1"))
    np.testing.assert_allclose(wave.tau_wave(t, gp.load("wave", "tm15")), 1.5 * base,
                               rtol=1e-12, atol=1e-12)


def test_frequencies_are_random_inside_their_bins_and_do_not_repeat_early():
    p = gp.load("wave")
    rel = wave.realisation(p)
    edges = p.omega_min + np.arange(p.n_components + 1) * rel.bin_width
    assert np.all(rel.frequencies >= edges[:-1]) and np.all(rel.frequencies < edges[1:])
    spacing = np.diff(rel.frequencies)
    assert np.std(spacing) > 0.2 * rel.bin_width  # uniform offsets: std of diff = dw/sqrt(6)
    # an equal grid would repeat after 2 pi / dw; the randomised one is decorrelated there
    period = 2.0 * math.pi / rel.bin_width
    t = np.arange(0.0, 200.0, 0.01)
    corr = np.corrcoef(wave.tau_wave(t, p), wave.tau_wave(t + period, p))[0, 1]
    assert abs(corr) < 0.2  # measured -0.02; an exactly periodic signal gives 1


def test_seed_controls_the_realisation():
    p = gp.load("wave")
    t = np.linspace(0.0, 20.0, 2001)
    np.testing.assert_array_equal(wave.tau_wave(t, p), wave.tau_wave(t, p.replace(seed=p.seed)))
    assert not np.allclose(wave.tau_wave(t, p), wave.tau_wave(t, p.replace(seed=p.seed + 1)))


def test_scalar_outputs_equal_the_vectorised_signal():
    p = gp.load("wave")
    t = np.array([0.0, 0.001, 12.345, 179.999])
    vec = wave.tau_wave(t, p)
    for ti, yi in zip(t, vec, strict=True):
        assert wave.outputs(float(ti), p)[0] == pytest.approx(yi, rel=1e-12, abs=1e-12)
    assert wave.BLOCK.output_names == ("tau_wave",)


def test_chirp_sine_step_none_and_start_time():
    chirp = gp.load("wave", "chirp")
    t = np.arange(0.0, chirp.chirp_duration + 5.0, 1e-3)
    y = wave.tau_wave(t, chirp)
    assert np.max(np.abs(y)) == pytest.approx(1.0, abs=1e-4)  # amplitude 1 N.m, 1 ms grid
    assert np.all(y[t > chirp.chirp_duration] == 0.0)
    # instantaneous frequency: zero crossings near t = 0 and t = 87 s
    def local_frequency(t0):
        seg = (t >= t0) & (t < t0 + 4.0)
        crossings = np.count_nonzero(np.diff(np.signbit(y[seg])))
        return crossings / 2.0 / 4.0
    # f(t) = 0.5 + 1.5 t / 435: 0.507 Hz over 0-4 s, 0.807 Hz over 87-91 s (+-1 crossing)
    assert local_frequency(0.0) == pytest.approx(0.507, abs=0.13)
    assert local_frequency(87.0) == pytest.approx(0.807, abs=0.13)

    sine = gp.load("wave", "sine").replace(start_time=2.0, gain=2.0)
    assert wave.tau_wave(1.999, sine) == 0.0
    assert wave.tau_wave(2.0 + 0.25 / 0.8, sine) == pytest.approx(2.0, rel=1e-12)
    step = gp.load("wave", "step")
    assert wave.tau_wave(0.0, step) == 1.0 and wave.tau_wave(100.0, step) == 1.0
    assert np.all(wave.tau_wave(t[:1000], gp.load("wave", "none")) == 0.0)


def test_bad_wave_parameters_are_named():
    with pytest.raises(ParameterError, match=r"wave\.omega_max"):
        gp.load("wave").replace(omega_max=0.1)
    with pytest.raises(ParameterError, match=r"wave\.spectrum = 'jonswop'"):
        gp.load("wave").replace(spectrum="jonswop")
    with pytest.raises(ParameterError, match=r"wave\.n_components"):
        gp.load("wave").replace(n_components=0)


@pytest.mark.parametrize("kind", [s for s in wave.SPECTRA if s != "pm_wind"])
def test_every_spectrum_choice_of_the_block_has_the_set_height(kind):
    p = gp.load("wave").replace(spectrum=kind, hs=0.8, tp=5.0, t1=4.5)
    s = wave.elevation_spectrum(OMEGA, p)
    # same 0.5 % bound as above (rounded ISSC / DNV JONSWAP normalisations)
    assert wave.significant_height(s, OMEGA) == pytest.approx(0.8, rel=5e-3)


def test_spectrum_signal_is_zero_before_its_start_time():
    p = gp.load("wave").replace(start_time=10.0)
    assert wave.outputs(9.999, p)[0] == 0.0
    later = wave.outputs(10.5, p)[0]
    assert later == pytest.approx(wave.tau_wave(0.5, gp.load("wave")), rel=1e-12)


# ---------------------------------------------------------------------------- grid synthesis
def _sum_of_cosines(t: float, p) -> float:
    """Eq 2.36 by its definition, one cosine per component."""
    rel = wave.realisation(p)
    tau = t - p.start_time
    if tau < 0.0:
        return 0.0
    return float(np.sum(rel.amplitudes * np.cos(rel.frequencies * tau + rel.phases)))


@pytest.mark.parametrize("h", [1e-3, 2.5e-4, 0.01])
def test_grid_synthesis_equals_the_sum_of_cosines_at_every_sample(h):
    """Chunked synthesis vs the definition: <= 1e-12 of the realisation's RMS at every sample.

    The scale is the RMS because a relative error at a zero crossing is meaningless; the
    definition itself carries ~1e-13 RMS of argument rounding at t ~ 100 s (ω t ~ 1e3 rad).
    Samples: three whole chunks from t = 0 and the chunks around 180 s and 600 s.
    """
    p = gp.load("wave").replace(start_time=0.25)
    grid = wave.GridSynthesis(p, h)
    rms = math.sqrt(wave.realisation(p).variance)
    n = wave.GRID_CHUNK
    ks = list(range(3 * n)) + [k for c in (180.0, 600.0) for k in range(round(c / h) - n,
                                                                        round(c / h) + n)]
    for k in ks:
        t = p.start_time + k * h
        assert abs(grid(t) - _sum_of_cosines(t, p)) <= 1e-12 * rms, (k, t)
    assert grid(0.1) == 0.0  # before start_time


def test_grid_synthesis_is_exact_for_any_time_not_only_the_grid():
    """Off-grid times are evaluated by the definition; near-grid ones by value + slope."""
    p = gp.load("wave")
    h = 1e-3
    grid = wave.GridSynthesis(p, h)
    rms = math.sqrt(wave.realisation(p).variance)
    rng = np.random.default_rng(4)
    for t in rng.uniform(0.0, 200.0, 300):  # arbitrary do_step end times
        assert grid(float(t)) == float(wave.outputs(float(t), p)[0])
    for t in rng.uniform(0.0, 200.0, 300):  # within the tolerance of a grid point
        on = round(t / h) * h + rng.uniform(-1.0, 1.0) * grid.tolerance
        assert abs(grid(on) - _sum_of_cosines(on, p)) <= 1e-12 * rms
    # a query order that jumps between chunks gives the same values (a pure function of t)
    times = [k * h for k in rng.integers(0, 100_000, 200)]
    forward = [grid(t) for t in times]
    assert [wave.GridSynthesis(p, h)(t) for t in reversed(times)] == forward[::-1]


@pytest.mark.parametrize("signal", ["chirp", "sine", "step", "none"])
def test_grid_outputs_of_other_signals_are_the_block_outputs(signal):
    p = gp.load("wave").replace(signal=signal, start_time=0.5)
    f = wave.BLOCK.grid_outputs(p, 1e-3)
    for t in np.arange(0.0, 3.0, 0.0137):
        assert f(float(t)) == [float(wave.outputs(float(t), p)[0])]


def _sum_of_cosines_extended(t: float, p) -> float:
    """Eq 2.36 in extended precision (x86 long double, 64-bit mantissa): the reference whose
    own argument rounding (~1e-15 of the RMS at 600 s) is far below the 1e-12 contract."""
    rel = wave.realisation(p)
    ext = np.longdouble
    tau = ext(t) - ext(p.start_time)
    phase = rel.frequencies.astype(ext) * tau + rel.phases.astype(ext)
    return float(np.sum(rel.amplitudes.astype(ext) * np.cos(phase)))


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18, reason="no extended precision")
@pytest.mark.parametrize("h", [2.5e-4, 1e-3, 0.01])
def test_grid_synthesis_near_grid_points_across_phasor_anchors(h):
    """Value + difference slope within the tolerance, in the chunks on both sides of anchors.

    Phasors are computed directly every ``_ANCHOR_SPAN`` chunks and rotated in between, and
    the slope is a five-point difference: both must keep the 1e-12 RMS contract at any
    offset up to the tolerance (which must exceed the few-ulp offsets masters produce).
    Against the extended-precision sum, since near 600 s the float64 definition itself errs
    by up to ~7e-13 of the RMS.
    """
    p = gp.load("wave")
    grid = wave.GridSynthesis(p, h)
    rms = math.sqrt(wave.realisation(p).variance)
    span, n = wave_grid._ANCHOR_SPAN, wave.GRID_CHUNK
    rng = np.random.default_rng(5)
    assert grid.tolerance > 8 * np.spacing(200.0)
    late = round(600.0 / (span * n * h)) * span  # an anchor near 600 s
    for chunk in (span - 1, span, late - 1, late):
        for k in range(chunk * n, chunk * n + n):
            t = k * h + rng.uniform(-1.0, 1.0) * grid.tolerance
            assert abs(grid(t) - _sum_of_cosines_extended(t, p)) <= 1e-12 * rms, (chunk, k)


def test_grid_outputs_of_instances_sharing_parameters_are_independent():
    """Callers with equal parameters share the synthesis and see only their own times."""
    p = gp.load("wave")
    equal = gp.load("wave")
    assert equal is not p and wave.grid_synthesis(equal, 1e-3) is wave.grid_synthesis(p, 1e-3)
    first, second = wave.grid_outputs(p, 1e-3), wave.grid_outputs(equal, 1e-3)
    assert first is second  # asking again (e.g. after another step size) keeps the chunk
    alone = wave.GridSynthesis(p, 1e-3)
    for k in range(0, 3000, 7):  # 150 s apart: the shared chunk changes at every call
        t1, t2 = k * 1e-3, 150.0 + k * 1e-3
        assert first(t1) == [alone(t1)] and second(t2) == [alone(t2)]
