"""A boat from a yard's data (gyrostab.design.boat) and the inverse sizing question."""

from __future__ import annotations

import math

import pytest
from scipy.special import gamma as gamma_function

from gyrostab import parameters, ship
from gyrostab.design import boat, sizing
from gyrostab.errors import ParameterError


def test_roll_coefficients_from_displacement_gm_roll_period_and_damping_ratio():
    """C44 = m g GM (eq 2.20); I44 + A44 = C44 (T44/2π)² (eq 2.19 solved for the inertia),
    so the period comes back; B44 = 2 ζ √(C44 (I44 + A44)) (eq 2.21), so ζ comes back.
    Plain arithmetic: 1e-12."""
    c = boat.ship_from_data(22000.0, 1.0, roll_period=4.1, damping_ratio=0.07)
    assert c["stiffness"] == pytest.approx(22000.0 * 9.80665, rel=1e-12)
    assert c["natural_period"] == pytest.approx(4.1, rel=1e-12)
    assert c["inertia"] == pytest.approx(c["stiffness"] * (4.1 / (2 * math.pi)) ** 2,
                                         rel=1e-12)
    p = ship.estimate_from_size(22000.0, 4.5, 1.0)  # beam 4.5 m: eqs 2.17-2.18
    assert boat.ship_from_data(22000.0, 1.0, beam=4.5)["inertia"] == pytest.approx(
        p["inertia"], rel=1e-12)
    sp = parameters.system("lqr_1000").ship.replace(inertia=c["inertia"],
                                                    damping=c["damping"],
                                                    stiffness=c["stiffness"])
    assert ship.damping_ratio(sp) == pytest.approx(0.07, rel=1e-12)
    given = boat.ship_from_data(22000.0, 1.0, roll_inertia=c["inertia"])
    assert given["natural_period"] == pytest.approx(4.1, rel=1e-12)


def test_bad_boat_data_name_the_input():
    with pytest.raises(ParameterError, match="roll_period"):
        boat.ship_from_data(22000.0, 1.0)  # no inertia source at all
    with pytest.raises(ParameterError, match="not both"):
        boat.ship_from_data(22000.0, 1.0, roll_period=4.0, roll_inertia=9e4)
    with pytest.raises(ParameterError, match="gm"):
        boat.ship_from_data(22000.0, -1.0, roll_period=4.0)
    with pytest.raises(ParameterError, match="block coefficient"):  # 22 t typed as 22
        boat.ship_from_data(22.0, 1.0, roll_period=4.0, length=15.0, beam=4.5, draft=1.2)


def test_sea_periods_of_the_pm_spectrum_are_its_closed_forms():
    """PM: S = A ω⁻⁵ exp(−B ω⁻⁴), B = (5/4) ωp⁴, m_n = (A/4) B^((n−4)/4) Γ((4−n)/4), so
    T1/Tp = 1/((5/4)^¼ Γ(3/4)) = 0.7718 and Tz/Tp = 1/((5/4)^¼ π^¼) = 0.7104. Tolerance
    1e-4: the moments on the 20 000-point grid (0.02-200 rad/s: the ω⁻³ tail of m2 beyond
    200 rad/s is 2e-5 of it for Tp 8 s, 1e-5 in Tz)."""
    wave = parameters.system("yacht_15m").wave.replace(spectrum="pm", tp=8.0)
    periods = boat.sea_periods(wave)
    t1 = 8.0 / (1.25**0.25 * gamma_function(0.75))
    tz = 8.0 / (1.25**0.25 * math.pi**0.25)
    assert periods["tp"] == pytest.approx(8.0, rel=1e-4)
    assert periods["t1"] == pytest.approx(t1, rel=1e-4)
    assert periods["tz"] == pytest.approx(tz, rel=1e-4)
    # the PM sea quoted by its T1 or its Tz is the same sea: Tp 8 s back
    assert boat.spectrum_period(wave, t1, "t1") == ("tp", pytest.approx(8.0, rel=1e-4))
    assert boat.spectrum_period(wave, tz, "tz") == ("tp", pytest.approx(8.0, rel=1e-4))
    ittc = wave.replace(spectrum="ittc", t1=6.5)
    key, value = boat.spectrum_period(ittc, 8.0, "tp")
    assert key == "t1" and value == pytest.approx(t1, rel=1e-4)  # ITTC is the PM form


@pytest.fixture(scope="module")
def yacht():
    p = parameters.thesis_case("yacht_15m").params
    return p.replace("controller", mode="body_state")


def test_rating_the_sized_gyro_gives_back_the_target(yacht):
    """The inverse of the sizing: rating the L that size_gyro found for 70 % gives 70 % back
    with the precession at its limit (the same loop; brentq tolerances 1e-6 in log10 L and
    log10 K₂ leave < 0.1 % in the reduction)."""
    limit = math.radians(60.0)
    sized = sizing.size_gyro(yacht, yacht.wave, 0.7, limit)
    rated = sizing.rate_gyro(yacht, yacht.wave, sized.angular_momentum, limit)
    assert rated.limited_by == "precession"
    assert rated.precession_peak == pytest.approx(limit, rel=1e-4)
    assert rated.reduction == pytest.approx(0.7, abs=0.005)
    # a catalogue: more momentum, more reduction, same precession use
    units = [(0.5 * sized.angular_momentum, sized.spin_speed),
             (sized.angular_momentum, sized.spin_speed)]
    small, big = sizing.catalogue(yacht, yacht.wave, units, limit)
    assert small.reduction < big.reduction
    assert small.precession_peak == pytest.approx(limit, rel=1e-4)


def test_a_gyro_too_big_for_the_precession_limit_is_held_by_the_margins(yacht):
    """Ten times the sized L never reaches the precession limit (the gimbal absorbs the
    wave moment, α → ∫τ/(nL)): its gain is the largest with 6 dB / 45° of margin, and the
    result says so."""
    limit = math.radians(60.0)
    sized = sizing.size_gyro(yacht, yacht.wave, 0.7, limit)
    rated = sizing.rate_gyro(yacht, yacht.wave, 10 * sized.angular_momentum, limit)
    assert rated.limited_by == "margins" and rated.precession_peak < limit
    assert rated.gain_margin_db >= sizing.RATING_MARGINS[0] - 1e-6
    assert rated.phase_margin_deg >= sizing.RATING_MARGINS[1] - 1e-6
    assert rated.reduction > 0.9


def test_the_hand_estimate_is_said_to_apply_only_where_it_does():
    """Rig in the thesis sea (moment spectrum nearly flat across the 0.82 Hz resonance):
    applies. The 15 m yacht in SS3 (resonance on the spectrum's flank): it does not (the
    docs' table: 21 220 against 37 773 N·m·s)."""
    rig = parameters.system("lqr_1000")
    rig = rig.with_overrides({"wave.omega_max": 2 * math.pi, "wave.n_components": 300})
    assert sizing.size_gyro(rig, rig.wave, 0.7, math.radians(60), peak_factor=3.0).hand_applies
    yacht = parameters.thesis_case("yacht_15m").params
    assert sizing.size_gyro(yacht, yacht.wave, 0.7, math.radians(60)).hand_applies is False
