"""Unit tests of the precession motor block (RE 30 + GP 32 C + ESCON speed PI)."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from gyrostab import motor
from gyrostab.errors import InputError, ParameterError
from gyrostab.integrate import rk4_step
from gyrostab.motor import MotorParams

H = 1e-3  # communication step of the thesis runs [s]


def thesis_motor() -> MotorParams:
    """Table 4.1 values, PI tuned to 13 ms (fallback if the data files are missing)."""
    p = MotorParams(
        model="dc", resistance=0.196, inductance=3.44e-5, rotor_inertia=33.9e-7,
        gearbox_inertia=0.7e-7, back_emf_constant=0.0135, torque_constant=0.0103,
        viscous_friction=0.0, gear_ratio=159.0, gear_efficiency=0.6,
        enclosure_inertia=0.06548 + 0.01177, speed_kp=0.0, speed_ki=0.0, voltage_limit=24.0,
        current_limit=5.0, time_constant=0.013 / 1.005, dc_gain=1.0 / 1.005,
        initial_precession=0.0, max_substep=5e-5,
    )
    kp, ki = motor.speed_pi_gains(p, 0.013)
    return p.replace(speed_kp=kp, speed_ki=ki)


@pytest.fixture
def params() -> MotorParams:
    try:
        from gyrostab import parameters

        return parameters.load("motor")
    except (ImportError, ParameterError):
        return thesis_motor()


def run(p: MotorParams, x: np.ndarray, u: np.ndarray, n: int, h: float = H) -> np.ndarray:
    """Outputs after each of n steps with constant inputs."""
    out = []
    for k in range(n):
        x = motor.step(k * h, x, u, p, h)
        out.append(motor.outputs((k + 1) * h, x, u, p))
    return np.array(out)


def test_default_set_has_table_4_1_values(params):
    assert params.resistance == 0.196
    assert params.inductance == 3.44e-5
    assert params.rotor_inertia + params.gearbox_inertia == pytest.approx(34.6e-7, rel=1e-12)
    assert params.gear_ratio == 159.0


def test_transfer_function_coefficients_match_table_4_1_corrected(params):
    num, den = control.tfdata(motor.transfer_function(params))
    num = np.ravel(num[0][0])
    den = np.ravel(den[0][0])
    # eq 4.8 prints 4 significant digits (1.19, 6.782, 0.000139): compare at 1e-3
    assert num[-1] == pytest.approx(0.0103, rel=1e-3)
    # s^2: J L = 34.6e-7 * 3.44e-5 = 1.190e-10 (the thesis prints 1.19e-9, a typo)
    assert den[0] == pytest.approx(1.19e-10, rel=1e-3)
    assert den[1] == pytest.approx(6.782e-7, rel=1e-3)
    assert den[2] == pytest.approx(1.39e-4, rel=1e-3)


def test_transfer_function_poles_dc_gain_and_corner(params):
    g = motor.transfer_function(params)
    poles = np.sort(control.poles(g).real)
    # physics.md section 7: -5485 and -212.9 rad/s (4 digits) -> 0.1 %
    assert poles[0] == pytest.approx(-5485.0, rel=1e-3)
    assert poles[1] == pytest.approx(-212.9, rel=1e-3)
    assert np.all(np.abs(control.poles(g).imag) < 1e-9)  # real poles
    assert float(control.dcgain(g)) == pytest.approx(74.1, rel=1e-3)
    w = np.logspace(1, 4, 4001)
    mag = np.abs(g(1j * w))
    corner = w[np.argmax(mag < mag[0] / math.sqrt(2))]
    # thesis: "approximately 200 rad/s" (Fig 4.4, read from a plot): 10 %
    assert corner == pytest.approx(200.0, rel=0.1)


def test_speed_loop_step_response_time_constant_is_13_ms(params):
    p = params.replace(model="dc")
    cmd = 0.05  # rad/s: small enough that no limit is reached
    y = run(p, motor.initial_state(p), np.array([cmd, 0.0]), 150)
    t = np.arange(1, 151) * H
    response = y[:, 1] / cmd
    t63 = np.interp(1.0 - math.exp(-1.0), response, t)
    # PI cancels the mechanical pole -> first order at 13 ms; the electrical pole (0.18 ms)
    # and the 1 ms sampling of this check leave about 1 %: 3 % tolerance
    assert t63 == pytest.approx(0.013, rel=0.03)
    assert response[-1] == pytest.approx(1.0, abs=2e-4)  # integral action: no offset


def test_exact_step_agrees_with_fine_rk4(params):
    p = params.replace(model="dc")
    x_exact = np.array([0.01, 5.0, 0.3, 0.02])
    x_rk4 = x_exact.copy()
    u = np.array([0.05, 0.2])
    for k in range(20):
        assert motor._unsaturated(x_exact, u[0], p)  # the exact branch is the one tested
        x_exact = motor.step(k * H, x_exact, u, p, H)
        x_rk4 = rk4_step(motor.derivatives, k * H, x_rk4, u, p, H, n=1000)
    # RK4 at dt = 1 us has lambda*dt = 5.5e-3 on the fastest pole: local error
    # ~ (lambda dt)^5 / 120 per step, ~1e-13 relative after 20 000 sub-steps; the exact
    # discretisation is exact up to the expm rounding (~1e-15). Agreement to 1e-9 (absolute,
    # states of order 1-10) therefore checks the algebra, with margin for rounding growth.
    np.testing.assert_allclose(x_exact, x_rk4, rtol=0.0, atol=1e-9)


def test_saturated_step_uses_rk4_and_respects_limits(params):
    # 0.4 s at 5 rad/s turns the gimbal 2 rad: a free gimbal (no end stops) for this one
    p = params.replace(model="dc", end_stops=False)
    y = run(p, motor.initial_state(p), np.array([5.0, 0.0]), 400)
    # the voltage window keeps v within the supply and the current near I_max
    assert np.all(np.abs(y[:, 3]) <= p.voltage_limit + 1e-12)
    # steady current limit; transient overshoot ~ L di/dt, limited by tau_e = 0.18 ms: 2 %
    assert np.max(np.abs(y[:, 2])) <= p.current_limit * 1.02
    # no windup: the final speed settles at the command (5 rad/s -> 795 rad/s motor speed,
    # below the 24 V no-load limit of 1778 rad/s)
    assert y[-1, 1] == pytest.approx(5.0, rel=1e-3)


def test_current_limited_exact_step_agrees_with_fine_rk4(params):
    """A drive stalled at its current limit (as against an end stop) stays in one regime."""
    p = params.replace(model="dc")
    x_exact = np.array([0.0, 100.0, p.current_limit, 50.0])
    u = np.array([3.0, -4.9])  # command far above the speed; load almost the stall torque
    x_rk4 = x_exact.copy()
    for k in range(20):
        assert motor.regime_at(x_exact[1], x_exact[3], u[0], p) == (1, "current")
        x_exact = motor.step(k * H, x_exact, u, p, H)
        x_rk4 = rk4_step(motor.derivatives, k * H, x_rk4, u, p, H, n=1000)
    # same argument as the unsaturated case: exact affine discretisation vs RK4 at 1 us
    np.testing.assert_allclose(x_exact, x_rk4, rtol=0.0, atol=1e-9)


def test_regime_change_step_falls_back_to_rk4_with_second_order_switch_error(params):
    p = params.replace(model="dc", max_substep=5e-5)
    u = np.array([5.0, 0.0])  # from rest: current limited, then the PI takes over
    x = motor.initial_state(p)
    for k in range(200):
        new = motor.step(k * H, x, u, p, H)
        if motor.regime_at(x[1], x[3], u[0], p) != motor.regime_at(new[1], new[3], u[0], p):
            break
        x = new
    else:
        pytest.fail("no regime change within 200 ms")
    # the fallback is what step used on this step
    np.testing.assert_array_equal(new, motor._rk4_dc(x, u[0], u[1], p, H))
    reference = motor._rk4_dc(x, u[0], u[1], p.replace(max_substep=5e-7), H)
    scale = np.maximum(np.abs(reference), 1.0)
    coarse = np.abs(new - reference) / scale
    finer = np.abs(motor._rk4_dc(x, u[0], u[1], p.replace(max_substep=5e-6), H)
                   - reference) / scale
    # with back-calculation the right-hand side is continuous across the switch (only its
    # derivative jumps), so RK4 converges at second order there: 10x finer sub-steps cut the
    # current's error by >= 50x (100x for order 2; margin for where the switch falls within a
    # sub-step). The conditional anti-windup it replaced jumped and gave 5..20x (order 1).
    assert coarse[2] / finer[2] > 50.0
    assert coarse[2] < 1e-5
    assert coarse[1] < 1e-6


def test_constant_load_torque_is_rejected_by_the_integral(params):
    p = params.replace(model="dc")
    y = run(p, motor.initial_state(p), np.array([0.2, 1.0]), 600)
    assert y[-1, 1] == pytest.approx(0.2, rel=1e-4)  # integral action removes the offset
    # the drive balances the 1 N.m load: N eta K_t i = -1 (steady state)
    torque = p.gear_ratio * p.gear_efficiency * p.torque_constant * y[-1, 2]
    assert torque == pytest.approx(-1.0, rel=1e-3)


def test_first_order_model_matches_table_5_2(params):
    p = params.replace(model="first_order", time_constant=0.013 / 1.005, dc_gain=1 / 1.005)
    cmd = 1.0
    n = 13
    y = run(p, motor.initial_state(p), np.array([cmd, 0.5]), n)
    tau = 0.013 / 1.005
    t = n * H
    # exact exponential solution: agreement to rounding
    expected_rate = cmd / 1.005 * (1.0 - math.exp(-t / tau))
    expected_angle = cmd / 1.005 * (t - tau * (1.0 - math.exp(-t / tau)))
    assert y[-1, 1] == pytest.approx(expected_rate, rel=1e-12)
    assert y[-1, 0] == pytest.approx(expected_angle, rel=1e-12)


def test_effective_inertia_and_max_torque(params):
    p = params
    j_eff = 34.6e-7 + p.enclosure_inertia / (159.0**2 * p.gear_efficiency)
    assert motor.effective_inertia(p) == pytest.approx(j_eff, rel=1e-12)
    assert motor.max_output_torque(p) == pytest.approx(
        159.0 * p.gear_efficiency * 0.0103 * p.current_limit, rel=1e-12)


def test_nan_input_raises_input_error(params):
    with pytest.raises(InputError, match=r"motor\.load_torque"):
        motor.step(2.0, motor.initial_state(params), np.array([0.0, math.inf]), params, H)


@pytest.mark.parametrize(
    ("field", "value"),
    [("model", "ac"), ("resistance", -0.196), ("rotor_inertia", 0.0),
     ("gear_efficiency", 1.5), ("current_limit", 0.0), ("max_substep", 0.0)],
)
def test_bad_parameters_raise_parameter_error_naming_the_field(params, field, value):
    with pytest.raises(ParameterError, match=rf"motor\.{field}"):
        params.replace(**{field: value})


def test_back_calculation_makes_the_right_hand_side_continuous_at_the_window_edge(params):
    """No jump in any derivative where v* crosses the voltage window's edge (no sliding mode).

    The state is placed where v* sits exactly on the upper current bound; 1e-9 rad of
    integral either side changes every rate by O(1e-9) relative, not by a finite jump.
    """
    p = params.replace(model="dc")
    speed, rate_cmd = 100.0, 3.0
    hi = p.back_emf_constant * speed + p.resistance * p.current_limit
    assert hi < p.voltage_limit  # the current bound is the active one
    z_edge = (hi - p.speed_kp * (p.gear_ratio * rate_cmd - speed)) / p.speed_ki
    u = np.array([rate_cmd, 0.0])
    below = motor.derivatives(0.0, np.array([0.0, speed, 1.0, z_edge - 1e-9]), u, p)
    above = motor.derivatives(0.0, np.array([0.0, speed, 1.0, z_edge + 1e-9]), u, p)
    scale = np.maximum(np.abs(below), 1.0)
    assert np.all(np.abs(above - below) / scale < 1e-6)
    # inside the window the integrator sees the plain error, clipped it tracks v
    error = p.gear_ratio * rate_cmd - speed
    assert below[3] == pytest.approx(error, rel=1e-12)
    far = motor.derivatives(0.0, np.array([0.0, speed, 1.0, z_edge + 10.0]), u, p)
    assert far[3] == pytest.approx(error - 10.0 * p.speed_ki / p.speed_kp, rel=1e-9)


def test_saturated_regime_matrices_match_the_right_hand_side(params):
    """regime_matrices (used for the exact step) equals derivatives in each clipped regime."""
    p = params.replace(model="dc")
    rng = np.random.default_rng(2)
    seen = set()
    for _ in range(4000):
        x = np.array([0.1, rng.uniform(-1500, 1500), rng.uniform(-3, 3), rng.uniform(-50, 50)])
        u = np.array([rng.uniform(-12, 12), rng.uniform(-2, 2)])
        regime = motor.regime_at(x[1], x[3], u[0], p)
        if regime is None:
            continue
        seen.add(regime)
        a, b = motor.regime_matrices(p, regime)
        affine = a @ x + b @ np.array([u[0], u[1], 1.0])
        np.testing.assert_allclose(affine, motor.derivatives(0.0, x, u, p), rtol=1e-9,
                                   atol=1e-9 * np.abs(affine).max())
    assert {(0, ""), (1, "current"), (-1, "current")} <= seen


# ------------------------------------------------------------------------- scalar fast path
def _regime_step_reference(x, u, p, h):
    """The step's specification, composed from the regime functions: the exact step of the
    start regime when the middle and the end are in it too, else RK4 (module docstring)."""
    x0, x1, x2, x3 = x
    rate_cmd, load = u
    regime = motor.regime_at(x1, x3, rate_cmd, p)
    limit = motor.stop_coefficients(p)[0]  # the exact steps leave the end stops out
    if regime is not None and -limit <= x0 <= limit:
        full, half = motor.discretised(p, h, regime)

        def row(r):
            return motor.affine_row(r, x0, x1, x2, x3, rate_cmd, load)

        end = [row(r) for r in full]
        if (motor.regime_at(end[1], end[3], rate_cmd, p) == regime
                and motor.regime_at(row(half[1]), row(half[3]), rate_cmd, p) == regime
                and -limit <= end[0] <= limit and -limit <= row(half[0]) <= limit):
            return end
    return list(motor._rk4_dc(np.array(x), rate_cmd, load, p, h))


def _bits(values):
    return np.asarray(values, dtype=float).view(np.int64).tolist()


@pytest.mark.parametrize("limits", [{}, {"voltage_limit": 6.0}, {"current_limit": 1.0},
                                    {"speed_kp": 0.0}, {"viscous_friction": 1e-5},
                                    {"stop_angle": 0.3}, {"end_stops": False}])
def test_stepper_is_bit_identical_to_the_regime_composition_and_to_step(params, limits):
    """Random replays through every regime (window, current bound, supply bound, switches).

    Large commands saturate the voltage or the current; loads near the stall torque hold the
    drive at its current limit as against an end stop; with stops at 0.3 rad the gimbal is
    often in one. Compared bit for bit (int64 views: even the sign of a zero counts).
    """
    p = params.replace(model="dc", **limits)
    advance = motor.BLOCK.stepper(p, H)
    rng = np.random.default_rng(4)
    seen = set()
    x = [float(v) for v in motor.initial_state(p)]
    for k in range(3000):
        if k % 300 == 0:
            x = list(rng.normal(0.0, 1.0, 4) * [0.5, 300.0, 3.0, 30.0])
        u = [float(rng.normal(0.0, 3.0 if k % 2 else 0.3)), float(rng.normal(0.0, 5.0))]
        seen.add(motor.regime_at(x[1], x[3], u[0], p))
        new, y = advance(k * H, x, u)
        assert _bits(new) == _bits(_regime_step_reference(x, u, p, H)), k
        assert _bits(y) == _bits(motor.outputs((k + 1) * H, np.array(new), np.array(u), p)), k
        assert _bits(motor.step(k * H, np.array(x), np.array(u), p, H)) == _bits(new), k
        x = new
    assert {(0, ""), (1, "current"), (-1, "current")} <= seen


def test_first_order_stepper_is_the_closed_form(params):
    p = params.replace(model="first_order")
    advance = motor.BLOCK.stepper(p, H)
    x, u = [0.1, 2.0, 0.0, 0.0], [0.3, -1.0]
    new, y = advance(0.0, x, u)
    target = p.gear_ratio * p.dc_gain * u[0]
    decay = math.exp(-H / p.time_constant)
    assert new[1] == pytest.approx(target + (x[1] - target) * decay, rel=1e-15)
    angle = x[0] + (target * H + (x[1] - target) * p.time_constant * (1 - decay)) / p.gear_ratio
    assert new[0] == pytest.approx(angle, rel=1e-15)
    assert _bits(y) == _bits(motor.outputs(H, np.array(new), np.array(u), p))
    assert _bits(motor.step(0.0, np.array(x), np.array(u), p, H)) == _bits(new)


@pytest.mark.parametrize("model", ["dc", "first_order"])
@pytest.mark.parametrize(("u", "name"), [([math.nan, 0.0], "rate_cmd"),
                                         ([0.0, -math.inf], "load_torque"),
                                         ([math.inf, math.nan], "rate_cmd")])
def test_stepper_bad_input_raises_input_error_naming_block_variable_and_time(params, model,
                                                                             u, name):
    advance = motor.BLOCK.stepper(params.replace(model=model), H)
    with pytest.raises(InputError, match=rf"motor\.{name} = .* at t = 1\.5 s"):
        advance(1.5, [0.0, 0.0, 0.0, 0.0], u)


def test_stepper_non_finite_state_raises_model_error(params):
    from gyrostab.errors import ModelError

    advance = motor.BLOCK.stepper(params.replace(model="dc"), H)
    with pytest.raises(ModelError, match=r"motor: non-finite state"):
        advance(0.0, [0.0, 1e308, 1e308, 0.0], [0.0, 0.0])
