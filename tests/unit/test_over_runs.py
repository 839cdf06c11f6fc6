"""The blocks' laws over a batch of runs against their scalar laws, run by run (replays).

Each ``*_over_runs`` law does the arithmetic of the block's float law in the same order, so
the two agree bit for bit wherever numpy's sin/cos/arctan2 are the C library's (checked
by the ``libm_numpy`` fixture); elsewhere to an ulp of the transcendental functions.
``np.array_equal`` treats -0.0 and +0.0 as equal: the array laws may differ in the sign of a
zero.
"""

from __future__ import annotations

import numpy as np
import pytest

from gyrostab import controller, gyro, motor, parameters, ship


@pytest.fixture
def assert_same(libm_numpy):
    """Bit for bit with the C library's transcendentals; else to a few ulp (1e-14)."""
    def check(got, want):
        if libm_numpy:
            np.testing.assert_array_equal(np.asarray(got, dtype=float), want)
        else:
            np.testing.assert_allclose(np.asarray(got, dtype=float), want, rtol=1e-14,
                                       atol=1e-300)

    return check


@pytest.mark.parametrize("model", ["linear", "rig", "nonlinear"])
def test_ship_acceleration_over_runs_is_each_runs_law(model, assert_same):
    base = parameters.load("ship").replace(model=model)
    runs = [base, base.replace(inertia=2.5, damping=0.3), base.replace(stiffness=12.0,
                                                                         damping_cubic=0.4)]
    law = ship.acceleration_over_runs(runs)
    restoring = ship.restoring_over_runs(runs)
    rng = np.random.default_rng(1)
    for _ in range(200):
        roll, rate, torque = rng.normal(0.0, [[0.4], [1.0], [20.0]], (3, len(runs)))
        got, got_m = law(roll, rate, torque), restoring(roll)
        for r, p in enumerate(runs):
            assert_same(got[r], ship.acceleration_law(p)(float(roll[r]), float(rate[r]),
                                                         float(torque[r])))
            assert_same(got_m[r], ship.restoring_law(p)(float(roll[r])))


def test_ship_runs_of_a_batch_share_one_model():
    base = parameters.load("ship")
    with pytest.raises(Exception, match=r"ship\.model"):
        ship.acceleration_over_runs([base, base.replace(model="rig")])


def test_gyro_outputs_over_runs_with_a_pendulum(assert_same):
    base = parameters.load("gyro")
    runs = [base, base.replace(pendulum_stiffness=0.7, precession_damping=0.05),
            base.replace(spin_inertia=0.5), base.replace(n_gyros=3),
            base.replace(model="rigid_body"), base.replace(model="rigid_body", n_gyros=2,
                                                           spin_direction=-1),
            base.replace(spin_direction=-1, spin_acceleration=0.0)]
    law = gyro.outputs_over_runs(runs)
    rng = np.random.default_rng(2)
    for _ in range(400):
        spin = rng.uniform(0.0, 120.0, len(runs))
        spin[rng.uniform(size=len(runs)) < 0.2] = base.target_spin_speed  # at the target
        rate, prec_rate, acc = rng.normal(0.0, 1.0, (3, len(runs)))
        prec = rng.uniform(-1.6, 1.6, len(runs))  # out to and beyond the 70 deg stops
        got = law(spin, rate, prec, prec_rate, acc)
        for r, p in enumerate(runs):
            want = gyro.output_law(p)(float(spin[r]), float(rate[r]), float(prec[r]),
                                      float(prec_rate[r]), float(acc[r]))
            assert_same([g[r] for g in got], want)


def test_gyro_outputs_over_runs_take_one_spin_for_all_runs(assert_same):
    runs = [parameters.load("gyro")] * 3
    prec = np.array([0.1, 1.3, -1.4])
    got = gyro.outputs_over_runs(runs)(100.0, np.ones(3), prec, np.full(3, 0.2))
    want = [gyro.output_law(runs[0])(100.0, 1.0, float(a), 0.2, 0.0)[:2] for a in prec]
    assert_same(np.array(got[:2]).T, want)


def test_motor_window_voltage_and_outputs_over_runs(assert_same):
    dc = parameters.load("motor")
    runs = [dc, dc.replace(current_limit=1.0), dc.replace(voltage_limit=3.0, speed_kp=0.05),
            dc.replace(model="first_order")]
    inside = motor.window_over_runs(runs)
    voltages = motor.voltage_over_runs(runs)
    outputs = motor.outputs_over_runs(runs)
    rng = np.random.default_rng(3)
    n_inside = 0
    for _ in range(500):
        x = rng.normal(0.0, [[0.5], [150.0], [3.0], [2.0]], (4, len(runs)))
        rate_cmd, load = rng.normal(0.0, [[1.0], [2.0]], (2, len(runs)))
        got_in = inside(x[1], x[3], rate_cmd)
        got_v = voltages(x[1], x[3], rate_cmd)
        got_y = outputs(*x, rate_cmd, load)
        for r, p in enumerate(runs):
            args = [float(v) for v in x[:, r]]
            assert got_in[r] == motor.window_law(p)(args[1], args[3], float(rate_cmd[r]))
            assert got_in[r] == (motor.regimes.regime_at(args[1], args[3], float(rate_cmd[r]),
                                                         p) == motor.UNSATURATED)
            assert_same([v[r] for v in got_v],
                        motor.regimes.voltage_at(args[1], args[3], float(rate_cmd[r]), p))
            assert_same([v[r] for v in got_y],
                        motor.outputs(0.0, x[:, r], np.array([rate_cmd[r], load[r]]), p))
        n_inside += int(got_in.sum())
    assert 0 < n_inside < 500 * len(runs)  # both sides of the window were replayed


def test_controller_command_over_runs_every_mode_enable_ramp_and_limits(assert_same):
    base = parameters.load("controller")
    runs = [
        base,  # lqr
        base.replace(mode="pvpi", integrator_limit=0.05),
        base.replace(mode="body_state", k_body=3.0, enable_time=0.02),
        base.replace(mode="precession_state", precession_damping_gain=0.4,
                     precession_stiffness_gain=0.3),
        base.replace(mode="passive", gimbal_damping=0.0),
        base.replace(mode="off"),
        base.replace(mode="lqr", ramp_time=0.0, enable_time=0.031, rate_limit=0.2),
        base.replace(mode="pvpi", ramp_time=0.05, precession_limit=0.3),
    ]
    runs = [p.replace(enable_time=min(p.enable_time, 0.01), ramp_time=min(p.ramp_time, 0.04))
            if p.mode != "off" else p for p in runs]
    law = controller.command_over_runs(runs)
    singles = [controller.command_law(p) for p in runs]  # each closure kept: cache holds one
    rng = np.random.default_rng(4)
    states = np.zeros((3, len(runs)))
    for n in range(300):
        t = n * 1e-3
        u = rng.normal(0.0, [[0.1], [0.5], [0.4]], (3, len(runs)))
        got = law(t, *u, *states)
        for r in range(len(runs)):
            want = singles[r](t, *(float(v) for v in u[:, r]),
                              *(float(v) for v in states[:, r]))
            assert_same([g[r] for g in got], want)
        states = np.array(got[1:])
    assert np.any(states != 0.0)  # the integrators and the virtual gimbal moved


def test_controller_command_over_runs_before_any_run_is_enabled_is_zero():
    runs = [parameters.load("controller")] * 2
    command, e, p, v = controller.command_over_runs(runs)(0.0, np.ones(2), np.ones(2),
                                                          np.ones(2), np.full(2, 0.1),
                                                          np.full(2, 0.2), np.full(2, 0.3))
    assert command.tolist() == [0.0, 0.0]
    assert e.tolist() == [0.1, 0.1] and p.tolist() == [0.2, 0.2] and v.tolist() == [0.3, 0.3]
