"""Gyro sizing, the size-based ship, Froude scaling and the full-size yacht set."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab import parameters, wave
from gyrostab.design import sizing, spectral
from gyrostab.errors import ParameterError


def test_sizing_on_the_rig_agrees_with_the_hand_calculation():
    """Rig, thesis sea, 70 % roll reduction, 60° precession at 3 σ.

    Hand calculation (independent of the tool's closed loop): σ_φ,0² = ∫|1/(C − Iω² + jBω)|²
    S_τ dω on the wave band; K₂ = α_max / (3 (1 − RR) σ_φ,0); n L = B ((1 − RR)⁻² − 1) / K₂
    (flat-spectrum law, sizing module docstring). Tolerance 3 %: the moment spectrum varies
    by ~±10 % across the roll resonance's half-power band (0.78 rad/s wide) and the DC drive
    lags by 13 ms; the flat law is exact for neither (measured agreement 0.6 %). The check
    pins the 0.1-1 Hz sea the law's tolerance was set on: on the default 0.1-2 Hz sea the
    sized loop sees more excitation where the drive lag counts (measured 3.9 %)."""
    p = parameters.system("lqr_1000", **{"wave.omega_max": 2 * math.pi,
                                          "wave.n_components": 300})
    result = sizing.size_gyro(p, p.wave, 0.7, math.radians(60.0), peak_factor=3.0)
    omega = np.linspace(p.wave.omega_min, p.wave.omega_max, 20001)
    s_tau = wave.moment_spectrum(omega, p.wave) * p.wave.gain**2
    i, b, c = p.ship.inertia, p.ship.damping, p.ship.stiffness
    sigma0 = math.sqrt(np.trapezoid(s_tau / np.abs(c - i * omega**2 + 1j * b * omega) ** 2,
                                    omega))
    gain = math.radians(60.0) / (3.0 * 0.3 * sigma0)
    momentum = b * (0.3**-2 - 1.0) / gain
    assert result.undamped_roll_rms == pytest.approx(sigma0, rel=0.01)  # drive holds α ≈ 0
    assert result.gain == pytest.approx(gain, rel=0.01)
    assert result.angular_momentum == pytest.approx(momentum, rel=0.03)
    assert result.reduction == pytest.approx(0.7, abs=1e-6)
    # the drive's mean braking power is the roll power removed, n L K₂ σ_φ'²
    assert result.power_mean > 0 and result.torque_peak > 0
    assert result.spin_inertia * result.spin_speed == pytest.approx(result.angular_momentum)


def test_bad_sizing_targets_are_rejected():
    p = parameters.system("lqr_1000")
    with pytest.raises(ParameterError, match="reduction"):
        sizing.size_gyro(p, p.wave, 1.2, math.radians(60.0))
    with pytest.raises(ParameterError, match="precession_limit"):
        sizing.size_gyro(p, p.wave, 0.5, 2.0)


def test_ship_from_size_is_eqs_2_17_to_2_21_and_checks_the_block_coefficient():
    c = sizing.ship_from_size(length=15.0, beam=4.5, draft=1.2, displacement=22000.0, gm=1.0)
    assert c["inertia"] == pytest.approx(1.3 * 22000.0 * (0.4 * 4.5) ** 2)
    assert c["stiffness"] == pytest.approx(22000.0 * 9.80665 * 1.0)
    assert c["damping"] == pytest.approx(0.2 * math.sqrt(c["stiffness"] * c["inertia"]))
    with pytest.raises(ParameterError, match="block coefficient"):
        sizing.ship_from_size(length=15.0, beam=4.5, draft=1.2, displacement=2000.0, gm=1.0)


def test_froude_factors():
    f = sizing.froude_factors(4.0)
    assert (f["time"], f["torque"], f["angular_momentum"], f["power"]) == (2.0, 256.0,
                                                                         512.0, 128.0)
    assert f["torque"] * f["time"] == f["angular_momentum"]


def test_scaled_drive_keeps_its_time_constants_and_reaches_the_torque():
    from gyrostab import motor

    """Torque × 2000 and rate × 0.5 (power × 1000); a gimbal 2000 / 0.5 times heavier keeps
    the reflected inertia's share, so the motor's two poles must stay where they were."""
    rig = parameters.load("motor", "dc")
    big = sizing.scale_drive(rig.replace(enclosure_inertia=rig.enclosure_inertia * 4000.0),
                             torque_ratio=2000.0, rate_ratio=0.5, voltage_ratio=10.0,
                             time_constant=0.013)
    assert motor.max_output_torque(big) == pytest.approx(2000.0 * motor.max_output_torque(rig))
    assert big.inductance / big.resistance == pytest.approx(rig.inductance / rig.resistance)
    tf = motor.transfer_function(big, include_load=True)
    poles = np.sort(np.real(np.roots(np.squeeze(tf.den[0][0]))))
    tf_rig = motor.transfer_function(rig, include_load=True)
    poles_rig = np.sort(np.real(np.roots(np.squeeze(tf_rig.den[0][0]))))
    np.testing.assert_allclose(poles, poles_rig, rtol=1e-9)


def test_yacht_set_is_sized_by_the_tool_and_reaches_its_target():
    """The scenario yacht_15m carries the gyro of size_gyro (70 % in its design sea SS3):
    the data file's L must be the tool's within 1 % (the set records rounded values)."""
    sc = parameters.thesis_case("yacht_15m")
    p = sc.params
    result = sizing.size_gyro(p.replace("controller", mode="body_state"), p.wave, 0.7,
                              math.radians(60.0))
    momentum = p.gyro.spin_inertia * p.gyro.target_spin_speed
    assert momentum == pytest.approx(result.angular_momentum, rel=0.01)
    loop = spectral.closed_loop(spectral.plant_model(p), p.controller)
    assert loop.stable
