"""System identification (thesis Tables 5.1 / 5.2): known plants recovered, errors named."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from gyrostab.design import identification as an
from gyrostab.errors import InputError, ParameterError


def _chirp(t, f0=0.5, f1=2.0, amplitude=1.0):
    duration = t[-1]
    return amplitude * np.sin(2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / duration * t**2))


def test_fit_second_order_recovers_a_known_plant_exactly_from_noise_free_data():
    t = np.arange(0.0, 60.0, 1e-3)
    torque = _chirp(t)
    roll = ct.forced_response(ct.tf([1], [1.82, 1.41, 48.85]), t, torque).outputs
    fit = an.fit_second_order(t, torque, roll)
    # Same input interpolation (linear) in data and model: recovery is to solver precision.
    np.testing.assert_allclose(fit.den, [1.82, 1.41, 48.85], rtol=1e-6)
    assert fit.fit_percent > 99.99
    assert fit.natural_frequency == pytest.approx(math.sqrt(48.85 / 1.82), rel=1e-6)


def test_fit_second_order_with_measurement_noise_stays_within_one_percent():
    rng = np.random.default_rng(20240601)
    t = np.arange(0.0, 60.0, 1e-3)
    torque = _chirp(t)
    roll = ct.forced_response(ct.tf([1], [1.74, 0.53, 42.10]), t, torque).outputs
    noisy = roll + 1e-3 * np.std(roll) * rng.standard_normal(t.size)
    fit = an.fit_second_order(t, torque, noisy)
    # 0.1 % white noise over 60 000 samples averages out to ~1e-5 parameter error; the
    # small damping term (b = 0.53, 3 % of critical) is the least well determined, so the
    # tolerance is 1 %.
    np.testing.assert_allclose(fit.den, [1.74, 0.53, 42.10], rtol=1e-2)
    assert 99.0 < fit.fit_percent < 100.0


def test_fit_first_order_table_5_2_layout():
    t = np.arange(0.0, 4.0, 1e-3)
    command = np.where(np.sin(2 * np.pi * 0.5 * t) >= 0, 1.0, -1.0)
    response = ct.forced_response(ct.tf([1], [0.013, 1.005]), t, command).outputs
    fit = an.fit_first_order(t, command, response)
    np.testing.assert_allclose(fit.den, [0.013, 1.005], rtol=1e-6)  # solver precision
    assert fit.fit_percent > 99.99


def test_fit_percent_definition():
    y = np.array([0.0, 1.0, 0.0, -1.0])
    assert an.fit_percent(y, y) == 100.0
    assert an.fit_percent(y, np.zeros(4)) == pytest.approx(0.0)
    assert an.fit_percent(y, 0.5 * y) == pytest.approx(50.0)


def test_fit_rejects_non_uniform_or_non_finite_data():
    t = np.arange(0.0, 1.0, 0.01)
    u = np.sin(t)
    y = np.cos(t)
    with pytest.raises(ParameterError, match="uniformly"):
        an.fit_second_order(t**2, u, y)
    y_bad = y.copy()
    y_bad[5] = np.nan
    with pytest.raises(InputError, match="output"):
        an.fit_second_order(t, u, y_bad)


def test_fit_second_order_on_the_reference_chirp_response():
    from gyrostab import parameters, reference

    sc = parameters.thesis_case("chirp_identification")
    res = reference.simulate(sc.params, 30.0, engine="fast")
    fit = an.fit_second_order(res.time, res["wave.tau_wave"], res["ship.roll"])
    ship = sc.params.ship
    # The reference is a continuous-time chirp integrated with a first-order-hold step; the
    # fitter simulates the model with the same linear interpolation of the 1 ms samples, so
    # the only mismatch is the chirp's curvature between samples (O((h w)^2) ~ 1e-5). 1 %
    # (Table 5.1 quotes 2-3 digits) is the brief's bound; observed agreement is ~2e-10.
    np.testing.assert_allclose(fit.den, [ship.inertia, ship.damping, ship.stiffness], rtol=1e-2)
    assert fit.fit_percent > 99.9
