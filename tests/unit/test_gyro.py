"""Unit tests of the gyro block: torque signs and values, spin ramp, end stops, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab import gyro, motor
from gyrostab.errors import InputError, ParameterError
from gyrostab.gyro import GyroParams

RPM = math.pi / 30.0


def thesis_gyro() -> GyroParams:
    """Thesis values (Table 3.1 J3_33, 1000 rpm) with the suggested design choices."""
    return GyroParams(
        n_gyros=1,
        spin_inertia=0.01834,
        target_spin_speed=1000.0 * RPM,
        spin_acceleration=25.0 * RPM,
        pendulum_stiffness=0.0,
        precession_damping=0.0,
        model="thesis",
        spin_direction=1,
        gimbal_inertia_x=0.10932,
        gimbal_inertia_z=0.05093,
        flywheel_transverse_inertia=0.01177,
    )


def thesis_motor() -> motor.MotorParams:
    """Table 4.1 motor with the speed PI tuned for 13 ms (see test_motor)."""
    p = motor.MotorParams(
        model="dc", resistance=0.196, inductance=3.44e-5, rotor_inertia=33.9e-7,
        gearbox_inertia=0.7e-7, back_emf_constant=0.0135, torque_constant=0.0103,
        viscous_friction=0.0, gear_ratio=159.0, gear_efficiency=0.6,
        enclosure_inertia=0.06548 + 0.01177, speed_kp=0.0, speed_ki=0.0, voltage_limit=24.0,
        current_limit=5.0, time_constant=0.013, dc_gain=1.0 / 1.005, initial_precession=0.0,
        max_substep=5e-5,
    )
    kp, ki = motor.speed_pi_gains(p, 0.013)
    return p.replace(speed_kp=kp, speed_ki=ki)


@pytest.fixture
def params() -> GyroParams:
    """The packaged default set when it exists, else the thesis values built here."""
    try:
        from gyrostab import parameters

        return parameters.load("gyro")
    except (ImportError, ParameterError):
        return thesis_gyro()


def test_default_set_is_valid_and_uses_thesis_inertia(params):
    # Table 3.1 J3_33; the data file must carry the spin-axis inertia, not J3_11 = 0.01177.
    assert params.spin_inertia == pytest.approx(0.01834, rel=1e-12)
    assert params.n_gyros >= 1


def test_torques_match_hand_formulas_and_signs():
    p = thesis_gyro().replace(n_gyros=2, pendulum_stiffness=3.0, precession_damping=0.4)
    rng = np.random.default_rng(12345)
    for _ in range(50):
        spin = rng.uniform(0.0, 250.0)
        roll_rate = rng.uniform(-1.0, 1.0)
        alpha = rng.uniform(-1.2, 1.2)  # inside the 70 deg stops: no contact torque
        alpha_rate = rng.uniform(-3.0, 3.0)
        y = gyro.outputs(0.0, np.array([spin]), np.array([roll_rate, alpha, alpha_rate, 0.3]),
                         p)
        momentum = 0.01834 * spin
        expected_roll = -2 * momentum * alpha_rate * math.cos(alpha)
        expected_prec = (momentum * roll_rate * math.cos(alpha) - 3.0 * math.sin(alpha)
                         - 0.4 * alpha_rate)
        # identical arithmetic up to operation order: a few ulps
        np.testing.assert_allclose(y, [expected_roll, expected_prec, spin, momentum, 0.0,
                                       0.01834 * gyro.spin_rate(spin, p)],
                                   rtol=1e-12, atol=1e-12)


def test_sign_conventions_at_zero_precession():
    p = thesis_gyro()
    x = np.array([p.target_spin_speed])
    # positive precession rate -> roll torque opposes positive roll (eq 2.37: -n L alpha')
    tau_roll, _, _, momentum, _, _ = gyro.outputs(0.0, x, np.array([0.0, 0.0, 1.0, 0.0]), p)
    assert tau_roll == pytest.approx(-momentum)
    # positive roll rate drives the gimbal positive (eq 2.38: +L phi' cos alpha)
    _, tau_prec, *_ = gyro.outputs(0.0, x, np.array([1.0, 0.0, 0.0, 0.0]), p)
    assert tau_prec == pytest.approx(momentum)
    # 1000 rpm: L = 0.01834 * 104.7198 = 1.92056 N.m.s (hand value to 6 digits)
    assert momentum == pytest.approx(1.92056, abs=5e-6)


def test_spin_up_reaches_target_after_speed_over_acceleration():
    p = thesis_gyro()
    h = 1e-3
    x = gyro.initial_state(p)
    assert x[0] == 0.0
    u = np.zeros(4)
    target = p.target_spin_speed
    reach_step = None
    for k in range(45_000):
        x = gyro.step(k * h, x, u, p, h)
        if reach_step is None and x[0] >= target * (1.0 - 1e-9):
            reach_step = k + 1
    # 1000 rpm / 25 rpm/s = 40 s; the last a*tau of the ramp is exponential with
    # tau = 1 ms, reaching 1e-9 relative in about 0.02 s more
    assert reach_step * h == pytest.approx(40.0, abs=0.03)
    assert x[0] == pytest.approx(target, rel=1e-12)


def test_spin_ramp_step_agrees_with_rk4_of_derivatives():
    p = thesis_gyro()
    x_exact = np.array([p.target_spin_speed - 0.001])  # inside the exponential band
    x_rk4 = x_exact.copy()
    from gyrostab.integrate import rk4_step

    u = np.zeros(4)
    for _ in range(5):
        x_exact = gyro.step(0.0, x_exact, u, p, 1e-3)
        x_rk4 = rk4_step(gyro.derivatives, 0.0, x_rk4, u, p, 1e-3, n=100)
    # RK4 at dt/tau = 0.01 has relative error ~1e-11 on a 1e-3 rad/s deviation
    np.testing.assert_allclose(x_exact, x_rk4, rtol=0.0, atol=1e-12)


def test_flywheel_speed_step_during_run_ramps_to_new_target():
    p = thesis_gyro().replace(spin_acceleration=0.0)
    x = gyro.initial_state(p)
    assert x[0] == p.target_spin_speed  # no ramp: spinning from t = 0
    p2 = thesis_gyro().replace(target_spin_speed=2000.0 * RPM)
    h = 1e-3
    for k in range(20_000):  # 20 s at 25 rpm/s: +500 rpm
        x = gyro.step(k * h, x, np.zeros(4), p2, h)
    # constant acceleration, exact up to rounding accumulated over 20 000 additions
    assert x[0] == pytest.approx(1500.0 * RPM, rel=1e-9)
    # and a step down ramps down
    x = gyro.step(0.0, x, np.zeros(4), thesis_gyro(), 1.0)
    assert x[0] == pytest.approx(1475.0 * RPM, rel=1e-12)


def test_nan_input_raises_input_error_naming_the_input():
    p = thesis_gyro()
    with pytest.raises(InputError, match=r"gyro\.precession_rate"):
        gyro.step(1.0, np.array([1.0]), np.array([0.0, 0.0, math.nan, 0.0]), p, 1e-3)


@pytest.mark.parametrize(
    ("field", "value"),
    [("spin_inertia", -0.01834), ("n_gyros", 0), ("spin_acceleration", -1.0),
     ("n_gyros", 1.5),
     ("spin_direction", 0), ("spin_direction", 2), ("model", "rigid"),
     ("gimbal_inertia_x", -0.1)],
)
def test_bad_parameters_raise_parameter_error_naming_the_field(field, value):
    with pytest.raises(ParameterError, match=rf"gyro\.{field}"):
        thesis_gyro().replace(**{field: value})
