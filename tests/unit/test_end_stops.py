"""The precession end stops, inside the motor block that integrates the gimbal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab import gyro, motor, parameters, reference
from gyrostab.errors import ParameterError


@pytest.fixture(scope="module")
def rig() -> parameters.SystemParams:
    return parameters.system("lqr_1000")


def test_stop_torque_is_the_spring_damper_of_its_frequency_and_only_pushes(rig):
    """k = J_out ω_s², c = 2 ζ_s J_out ω_s on the drive's output-side inertia J_out =
    N² η J_eff; the damping fades in over STOP_DAMPING_RAMP; a stop never pulls. Plain
    arithmetic: 1e-12."""
    p = rig.motor
    j_out = motor.effective_inertia(p) * p.gear_ratio**2 * p.gear_efficiency
    assert motor.output_inertia(p) == pytest.approx(j_out, rel=1e-12)
    angle, k, c = motor.stop_coefficients(p)
    assert angle == p.stop_angle and k == pytest.approx(j_out * p.stop_frequency**2, rel=1e-12)
    assert c == pytest.approx(2 * p.stop_damping_ratio * j_out * p.stop_frequency, rel=1e-12)
    assert motor.stop_torque(angle - 1e-9, 5.0, p) == 0.0
    # at first contact, even at 10 rad/s, the torque is tiny: continuous in the state
    assert abs(motor.stop_torque(angle + 1e-12, 10.0, p)) < 1e-3
    deep = motor.STOP_DAMPING_RAMP * 3
    assert motor.stop_torque(angle + deep, 1.0, p) == pytest.approx(-(k * deep + c), rel=1e-12)
    assert motor.stop_torque(-angle - deep, -1.0, p) == pytest.approx(k * deep + c, rel=1e-12)
    assert motor.stop_torque(angle + deep, -50.0, p) == 0.0  # a fast retreat: no pull
    free = p.replace(end_stops=False)
    assert motor.stop_torque(2.0, 5.0, free) == 0.0
    assert motor.stop_coefficients(free)[0] == math.inf


def _drive_into_the_stop(p_motor, rate_cmd: float, spin: float = 0.0, steps: int = 1500,
                         start: float | None = None):
    """Motor and gyro stepped as two FMUs at 1 ms (the gyro's torque one step late), the
    gimbal commanded at ``rate_cmd`` from ``start`` (default 5° short of the stop)."""
    pg = parameters.system("lqr_1000").gyro.replace(target_spin_speed=spin,
                                                   spin_acceleration=0.0)
    h = 1e-3
    xm = motor.initial_state(p_motor)
    xm[0] = p_motor.stop_angle - math.radians(5.0) if start is None else start
    xg = gyro.initial_state(pg)
    ym = motor.outputs(0.0, xm, np.array([rate_cmd, 0.0]), p_motor)
    angles, rates = [], []
    for k in range(steps):
        t = k * h
        yg = gyro.outputs(t, xg, np.array([0.0, ym[0], ym[1], 0.0]), pg)
        u = np.array([rate_cmd, yg[1]])
        xg = gyro.step(t, xg, np.array([0.0, ym[0], ym[1], 0.0]), pg, h)
        xm = motor.step(t, xm, u, p_motor, h)
        ym = motor.outputs(t + h, xm, u, p_motor)
        angles.append(ym[0])
        rates.append(ym[1])
    return np.array(angles), np.array(rates)


def test_an_impact_at_the_rate_limit_stays_within_a_tenth_of_a_degree(rig):
    """The gimbal driven at the controller's 5 rad/s rate limit into the stop, the drive
    pushing on at its current limit: the penetration peak must stay below 0.1° (a
    mass-spring-damper of ω_s = 2000 rad/s, ζ_s = 0.7 hit at 5 rad/s peaks at
    0.46 v/ω_s = 1.15e-3 rad = 0.066°; the motor's torque adds 6e-4°), and at rest the stop
    holds the drive's full torque N η K_t I_max at the static penetration τ/k (2 %: the
    current limit holds exactly only in steady state)."""
    p = rig.motor
    angles, rates = _drive_into_the_stop(p, 5.0)
    over = np.degrees(angles.max() - p.stop_angle)
    assert 0.0 < over < 0.1
    _, k, _ = motor.stop_coefficients(p)
    assert k * (angles[-1] - p.stop_angle) == pytest.approx(motor.max_output_torque(p),
                                                            rel=0.02)
    assert abs(rates[-1]) < 1e-3


def test_end_stops_can_be_switched_off(rig):
    """end_stops = false: a free gimbal goes through 70° and on, no stop torque anywhere."""
    p = rig.motor.replace(end_stops=False)
    angles, rates = _drive_into_the_stop(p, 2.0, steps=300)
    assert np.degrees(angles[-1]) > np.degrees(p.stop_angle) + 20.0
    assert rates[-1] == pytest.approx(2.0, rel=1e-3)  # tracking the command, unhindered
    with pytest.raises(ParameterError, match="motor.stop_frequency"):
        rig.motor.replace(stop_frequency=2e4)  # 2e4 x 5e-5 s = 1 > 0.5: RK4 would not hold


@pytest.mark.parametrize("case", ["free_decay_lqr", "free_decay_pvpi"])
def test_free_decay_into_the_stops_stays_within_a_tenth_of_a_degree(case):
    """20° free decay, controller on from 0 s: the gimbal hits the 70° stops (71.40° LQR,
    70.93° PV-PI with the soft 1000 N·m/rad stop in the gyro block; 70.04° both with the
    stop in the motor): the peak within 0.1° of the stop, in the fast reference and the
    vectorised batch (the same arithmetic)."""
    c = parameters.thesis_case(case)
    stop = math.degrees(c.params.motor.stop_angle)
    fast = reference.simulate(c.params, c.stop_time, engine="fast")
    peak = np.degrees(np.max(np.abs(fast["motor.precession"])))
    assert stop < peak < stop + 0.1
    batch = reference.simulate_batch([c.params], c.stop_time, engine="vectorised",
                                     signals=["motor.precession"])
    # the batch's controller replica rounds differently from the block's law (PV-PI: 3e-15
    # rad after the first contact, 1e-10 relative): 1e-9 rad over the 20 s
    np.testing.assert_allclose(batch["motor.precession"][0], fast["motor.precession"],
                               rtol=0, atol=1e-9)
