"""Ship roll block: closed forms (free decay, static heel), GZ curve, rig values, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gyrostab import parameters as gp
from gyrostab import ship
from gyrostab.errors import InputError, ParameterError
from gyrostab.units import G


def _ship(**changes):
    return gp.load("ship").replace(**changes)


def _run(p, u, h, n, x0=None):
    x = ship.initial_state(p) if x0 is None else np.asarray(x0, dtype=float)
    out = np.empty((n + 1, 2))
    out[0] = x
    for k in range(n):
        x = ship.step(k * h, x, u, p, h)
        out[k + 1] = x
    return out


def test_linear_free_decay_matches_the_damped_oscillator():
    roll0, rate0 = math.radians(20.0), 0.1
    p = _ship(initial_roll=roll0, initial_roll_rate=rate0)
    h, n = 1e-3, 10_000
    states = _run(p, np.zeros(2), h, n)
    t = np.arange(n + 1) * h
    wn = math.sqrt(p.stiffness / p.inertia)
    zeta = p.damping / (2.0 * math.sqrt(p.stiffness * p.inertia))
    wd = wn * math.sqrt(1.0 - zeta**2)
    envelope = np.exp(-zeta * wn * t)
    exact = envelope * (
        roll0 * np.cos(wd * t) + (rate0 + zeta * wn * roll0) / wd * np.sin(wd * t)
    )
    # ZOH discretisation is exact for zero input: only rounding over 1e4 steps remains.
    assert np.max(np.abs(states[:, 0] - exact)) < 1e-11


def test_linear_step_is_exact_for_a_constant_torque():
    p = _ship()
    torque = 0.7
    states = _run(p, np.array([torque, 0.0]), 0.01, 4000)  # 40 s, ~150 time constants
    # static heel tau/C44; after 40 s the transient has decayed by exp(-0.387*40) ~ 2e-7
    assert states[-1, 0] == pytest.approx(torque / p.stiffness, rel=1e-6)
    # and any step size gives the same trajectory at common times (exact ZOH)
    coarse = _run(p, np.array([torque, 0.0]), 0.05, 100)
    fine = _run(p, np.array([torque, 0.0]), 0.001, 5000)
    assert np.max(np.abs(coarse[-1] - fine[-1])) < 1e-12  # rounding only


def test_undamped_linear_step_conserves_energy():
    p = gp.load("ship", "rig_theoretical").replace(initial_roll=0.2)
    states = _run(p, np.zeros(2), 1e-3, 20_000)
    energy = 0.5 * p.inertia * states[:, 1] ** 2 + 0.5 * p.stiffness * states[:, 0] ** 2
    # exact discretisation of a conservative system: relative drift at rounding level
    assert np.ptp(energy) / energy[0] < 1e-10


@pytest.mark.parametrize("set_name", ["rig_pendulum", "rig_nonlinear"])
def test_rk4_step_matches_a_tight_ode_solution(set_name):
    p = gp.load("ship", set_name).replace(initial_roll=math.radians(30.0))
    u = np.array([0.3, -0.1])
    h, n = 0.01, 500  # 5 s in 10 ms communication steps, 1 ms RK4 sub-steps
    states = _run(p, u, h, n)
    sol = solve_ivp(
        lambda t, x: ship.derivatives(t, x, u, p), (0.0, n * h), ship.initial_state(p),
        rtol=1e-12, atol=1e-12, t_eval=[n * h],
    )
    # RK4 global error ~ C dt^4 with dt = 1 ms and w ~ 5 rad/s: (w dt)^4 ~ 6e-10, x 100s
    assert np.max(np.abs(states[-1] - sol.y[:, -1])) < 1e-8


def test_rk4_error_falls_with_the_fourth_power_of_the_substep():
    base = gp.load("ship", "rig_nonlinear").replace(initial_roll=math.radians(40.0))
    u = np.zeros(2)
    reference = _run(base.replace(max_substep=1e-4), u, 0.02, 100)[-1]
    errors = [
        np.max(np.abs(_run(base.replace(max_substep=d), u, 0.02, 100)[-1] - reference))
        for d in (0.02, 0.01)
    ]
    # halving the sub-step divides the error by 2^4 = 16; 10..22 allows the higher orders
    assert 10.0 < errors[0] / errors[1] < 22.0


def test_rig_model_reduces_to_linear_at_small_angles():
    lin = _ship(initial_roll=1e-3)
    rig = lin.replace(model="rig")
    a = _run(lin, np.zeros(2), 0.01, 300)
    b = _run(rig, np.zeros(2), 0.01, 300)
    # sin(x) - x ~ x^3/6 = 1.7e-10 rad at 1 mrad: relative difference ~ x^2/6 ~ 1e-7
    assert np.max(np.abs(a[:, 0] - b[:, 0])) < 1e-9


def test_rig_restoring_moment_is_a_pendulum():
    p = _ship(model="rig")
    for angle in (0.1, 0.5, 1.2):
        assert ship.restoring_moment(angle, p) == pytest.approx(
            p.stiffness * math.sin(angle), rel=1e-15
        )


def test_gz_curve_vanishes_at_theta_v_encloses_the_area_and_has_slope_gm():
    p = gp.load("ship", "rig_nonlinear")
    c3, c5 = ship.gz_coefficients(p.gm, p.vanishing_angle, p.gz_area)
    theta = np.linspace(0.0, p.vanishing_angle, 20001)
    gz = p.gm * theta + c3 * theta**3 + c5 * theta**5
    assert gz[-1] == pytest.approx(0.0, abs=1e-14)  # exact polynomial identity
    assert np.trapezoid(gz, theta) == pytest.approx(p.gz_area, rel=1e-8)  # fine grid
    # restoring moment is C44 GZ/GM: small-angle slope = stiffness
    small = 1e-6
    assert ship.restoring_moment(small, p) / small == pytest.approx(p.stiffness, rel=1e-9)
    # and at a large angle it follows the quintic
    big = 0.8
    gz_big = p.gm * big + c3 * big**3 + c5 * big**5
    assert ship.restoring_moment(big, p) == pytest.approx(p.stiffness * gz_big / p.gm, rel=1e-12)


def test_gz_area_inconsistent_with_gm_is_rejected():
    with pytest.raises(ParameterError, match=r"ship\.gz_area") as err:
        _ship(gz_area=0.01)  # far below gm*theta_v^2/4 = 0.056: GZ turns negative early
    assert err.value.name == "gz_area"


def test_cubic_damping_only_in_the_nonlinear_model():
    p = gp.load("ship", "rig_nonlinear")
    rate = 2.0
    expected = -(p.damping * rate + p.damping_cubic * rate**3) / p.inertia
    assert ship.roll_acceleration(0.0, rate, 0.0, p) == pytest.approx(expected, rel=1e-15)
    lin = p.replace(model="linear")
    assert ship.roll_acceleration(0.0, rate, 0.0, lin) == pytest.approx(
        -p.damping * rate / p.inertia, rel=1e-15
    )


def test_outputs_are_roll_rate_and_acceleration_with_feedthrough():
    p = _ship()
    x = np.array([0.05, -0.2])
    u = np.array([0.4, -0.15])
    y = ship.outputs(0.0, x, u, p)
    acc = (0.25 - p.damping * -0.2 - p.stiffness * 0.05) / p.inertia
    np.testing.assert_allclose(y, [0.05, -0.2, acc], rtol=1e-15)
    np.testing.assert_allclose(ship.derivatives(0.0, x, u, p), [-0.2, acc], rtol=1e-15)
    assert ship.BLOCK.output_names == ("roll", "roll_rate", "roll_acc")
    assert ship.BLOCK.input_names == ("tau_wave", "tau_gyro", "added_inertia")
    # the gyros' added roll inertia (gyro.added_roll_inertia) adds to I44
    y = ship.outputs(0.0, x, np.array([0.4, -0.15, -0.05]), p)
    assert y[2] == pytest.approx((0.25 - p.damping * -0.2 - p.stiffness * 0.05)
                                 / (p.inertia - 0.05), rel=1e-15)


def test_rig_inertia_and_stiffness_eqs_4_11_4_13():
    rig = gp.rig()
    # 0.1 %: the agreement the brief asks for with the thesis's Table 5.5
    assert ship.rig_inertia(rig) == pytest.approx(0.8615, rel=1e-3)
    assert ship.rig_stiffness(rig) == pytest.approx(30.94, rel=1e-3)
    # g = 9.81 instead of 9.80665 changes C44 by 9.81/9.80665 - 1 = 0.034 %
    ratio = ship.rig_stiffness(rig, g=9.81) / ship.rig_stiffness(rig)
    assert ratio == pytest.approx(9.81 / G, rel=1e-15)


def test_estimate_from_size_eqs_2_17_to_2_21():
    est = ship.estimate_from_size(mass=17.0, beam=0.4, gm=0.15)
    inertia = 1.3 * 17.0 * (0.4 * 0.4) ** 2
    stiffness = 17.0 * G * 0.15
    assert est["inertia"] == pytest.approx(inertia, rel=1e-15)
    assert est["stiffness"] == pytest.approx(stiffness, rel=1e-15)
    assert est["damping"] == pytest.approx(0.2 * math.sqrt(stiffness * inertia), rel=1e-15)
    with_w = ship.estimate_from_size(17.0, 0.4, 0.15, natural_frequency=5.0, damping_ratio=0.05)
    assert with_w["stiffness"] == pytest.approx(25.0 * inertia, rel=1e-15)
    p = _ship().replace(**with_w)
    assert ship.natural_frequency(p) == pytest.approx(5.0, rel=1e-14)
    assert ship.damping_ratio(p) == pytest.approx(0.05, rel=1e-14)
    with pytest.raises(ParameterError, match=r"ship\.beam"):
        ship.estimate_from_size(17.0, 0.0, 0.15)


def test_bad_parameters_and_inputs_are_named():
    with pytest.raises(ParameterError, match=r"ship\.inertia = 0\.0: must be > 0"):
        _ship(inertia=0.0)
    with pytest.raises(ParameterError, match=r"ship\.max_substep"):
        _ship(max_substep=-1e-3)
    p = _ship()
    with pytest.raises(InputError, match=r"ship\.tau_wave = nan at t = 1\.5 s"):
        ship.step(1.5, np.zeros(2), np.array([math.nan, 0.0]), p, 0.01)
    with pytest.raises(InputError, match=r"ship\.tau_gyro"):
        ship.derivatives(0.0, np.zeros(2), np.array([0.0, math.inf]), p)
