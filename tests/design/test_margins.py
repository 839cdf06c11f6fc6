"""Stability margins of the linearised loop (gyrostab.design.margins) and the noise model of
the screen (gyrostab.design.spectral.noise_rms)."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from gyrostab import parameters
from gyrostab.design import margins, spectral


@pytest.fixture(scope="module")
def lqr() -> parameters.SystemParams:
    return parameters.system("lqr_1000")


def test_margins_of_a_textbook_loop_match_their_closed_forms():
    """L(s) = k / (s (s + 1) (s + 2)): phase crossover at ω = √2 where |L| = k/6, so the
    gain margin is 20 log10(6/k); the gain crossover solves ω²(ω² + 1)(ω² + 4) = k².
    Tolerance: linear interpolation between grid points 0.9 % apart errs by
    O(spacing²) ≈ 1e-4 relative (0.001 dB, 0.01 deg)."""
    k = 1.5
    omega = np.geomspace(1e-2, 1e2, 1000)
    s = 1j * omega
    m = margins.loop_margins(k / (s * (s + 1) * (s + 2)), omega, stable=True)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(6 / k), abs=2e-3)
    assert m.phase_crossover_frequency == pytest.approx(math.sqrt(2), rel=1e-3)
    roots = np.roots([1, 5, 4, -k**2])  # in ω²
    wc = math.sqrt(max(r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0))
    pm = 180 - math.degrees(math.pi / 2 + math.atan(wc) + math.atan(wc / 2))
    assert m.gain_crossover_frequency == pytest.approx(wc, rel=1e-3)
    assert m.phase_margin_deg == pytest.approx(pm, abs=0.01)
    # disk margin: 2 / max |(1 − L)/(1 + L)| on a grid 20 times finer
    fine = np.geomspace(1e-2, 1e2, 20000)
    lf = k / (1j * fine * (1j * fine + 1) * (1j * fine + 2))
    assert m.disk_margin == pytest.approx(2 / np.max(np.abs((1 - lf) / (1 + lf))), rel=1e-3)
    assert m.disk_gain_margin_db < m.gain_margin_db and m.disk_phase_margin_deg < m.phase_margin_deg


def test_loop_transfer_is_the_loop_python_control_builds_from_the_same_matrices(lqr):
    """The plant (ship, gyro, motor linearised from the blocks), the controller and the Padé
    delay connected by python-control's own interconnection: its stability_margins must be
    ours. Tolerance 0.05 dB / 0.05 deg: python-control finds crossings exactly on the
    rational function, ours interpolate on the 800-point grid (0.01 dB measured)."""
    for case in ("lqr_1000", "pvpi_1000"):
        p = parameters.system(case)
        plant = spectral.plant_model(p)
        ac, bc, cc, dc = spectral.controller_realisation(p.controller)
        g = control.ss(plant.a, plant.b[:, [0]], plant.measure, np.zeros((3, 1)))
        k = control.ss(ac, bc, cc, dc) if ac.size else control.ss([], [], [], dc)
        num, den = control.pade(p.controller.sample_period, 1)
        loop = -control.series(control.tf(num, den), g, k)  # u_c -> D -> P -> K
        gm, pm, _, _, _, _ = control.stability_margins(loop)
        ours = margins.margins(p)
        assert ours.gain_margin_db == pytest.approx(20 * math.log10(gm), abs=0.05), case
        assert ours.phase_margin_deg == pytest.approx(pm, abs=0.05), case
        assert ours.stable


def test_the_gain_margin_is_where_the_closed_loop_loses_stability(lqr):
    """LQR is a static gain: scaling K by g scales L by g. The closed loop (eigenvalues of the
    closed-loop state matrix, not the frequency response) must be stable at 0.98 × the gain
    margin and unstable at 1.02 × (the margin found on the grid is within 0.01 dB)."""
    m = margins.margins(lqr)
    g = 10 ** (m.gain_margin_db / 20)
    plant = spectral.plant_model(lqr)
    c = lqr.controller

    def scaled(factor: float) -> bool:
        k = c.replace(k_roll=factor * c.k_roll, k_roll_rate=factor * c.k_roll_rate,
                      k_precession=factor * c.k_precession)
        return spectral.closed_loop(plant, k).stable

    assert scaled(0.98 * g) and not scaled(1.02 * g)


def test_ship_variations_are_the_nominal_ship_its_six_faces_and_eight_corners(lqr):
    ships = margins.ship_variations(lqr, 0.2)
    assert len(ships) == 15 and ships[0] == ("nominal", lqr)
    inertias = sorted({p.ship.inertia for _, p in ships})
    assert inertias == pytest.approx([0.8 * lqr.ship.inertia, lqr.ship.inertia,
                                      1.2 * lqr.ship.inertia])
    # the design stays the nominal ship's
    assert all(p.controller.replace(design_plant_from_ship=lqr.controller.design_plant_from_ship)
               == lqr.controller for _, p in ships)
    assert margins.ship_variations(lqr, 0.0) == [("nominal", lqr)]
    screen = margins.MarginScreen(lqr, 0.2)
    one = screen.evaluate(lqr.controller)
    for (label, p), m in zip(ships, one, strict=True):
        single = margins.margins(p)
        assert m.gain_margin_db == pytest.approx(single.gain_margin_db, rel=1e-9), label
        assert m.phase_margin_deg == pytest.approx(single.phase_margin_deg, rel=1e-9), label
        assert m.stable == single.stable


def test_noise_rms_of_a_static_gain_is_the_sensor_sigma_times_the_gain(lqr):
    """With the flywheel at rest and no precession feedback nothing closes the loop, and the
    LQR's rate command from the noise is k_roll n_roll + k_rate n_rate: the rate noise is the
    block's per-sample σ (density √bandwidth), the roll noise the accelerometer angle σ_a/g
    through the complementary filter, whose discrete variance gain is (1 − K)/(1 + K).
    Tolerance 2 %: the screen's continuous first-order filter against the discrete one
    (K = 0.98: variance gain 0.0101 against T/(2τ) = 0.0102) and its 400-line quadrature."""
    from gyrostab import sensor
    from gyrostab.units import G

    gyro_sigma, accel_sigma = sensor.noise_sigmas(lqr.sensor)
    k_c = lqr.sensor.comp_gain
    roll_sigma = accel_sigma / G * math.sqrt((1 - k_c) / (1 + k_c))
    c = lqr.controller.replace(k_precession=0.0)
    expected = math.hypot(c.k_roll * roll_sigma, c.k_roll_rate * gyro_sigma)
    still = lqr.replace("gyro", target_spin_speed=0.0, spin_acceleration=0.0)
    loop = spectral.closed_loop(spectral.plant_model(still), c)
    assert spectral.noise_rms(loop, lqr.sensor)["rate_cmd"] == pytest.approx(expected,
                                                                           rel=0.02)
    ideal = lqr.replace("sensor", noise=False)
    assert spectral.noise_rms(loop, ideal.sensor)["rate_cmd"] == 0.0
