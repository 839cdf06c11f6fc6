"""Scalar fast paths (``stepper`` / ``sampler``) against the array API, bit for bit.

Random replays: inputs drawn wide enough to reach the nonlinear ship's large angles, the gyro's
spin ramp, and the controller's rate limit, braking and anti-windup clamps; the
state chained from step to step with occasional random jumps. Equality is of the IEEE bit
patterns (so -0.0 and 0.0 differ), since the contract is bit-identity, not closeness.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab import controller, gyro, ship
from gyrostab import parameters as gp
from gyrostab.errors import InputError, ModelError


def bits(values) -> list[int]:
    return np.asarray(values, dtype=float).view(np.uint64).tolist()


def replay_continuous(module, p, h: float, inputs: np.ndarray, jumps: dict[int, list[float]]):
    """Step the array API and the stepper side by side; assert equal bits at every step."""
    block = module.BLOCK
    advance = block.stepper(p, h)
    x_array = block.initial_state(p)
    x_fast = x_array.tolist()
    for k, u in enumerate(inputs):
        if k in jumps:
            x_array, x_fast = np.array(jumps[k]), list(jumps[k])
        t = k * h
        u_list = u.tolist()
        x_array = block.step(t, x_array, u, p, h)
        y_array = block.outputs(t + h, x_array, u, p)
        previous = x_fast
        x_fast, y_fast = advance(t, x_fast, u_list)
        assert x_fast is not previous
        assert bits(x_fast) == bits(x_array), (k, x_fast, x_array)
        assert bits(y_fast) == bits(y_array), (k, y_fast, y_array)
        assert all(type(v) is float for v in x_fast + y_fast)
    return x_fast


@pytest.mark.parametrize("set_name, h", [
    ("default", 1e-3), ("default", 0.01), ("rig_pendulum", 1e-3), ("rig_nonlinear", 1e-3),
    ("rig_nonlinear", 0.0123),
])
def test_ship_stepper_equals_step_and_outputs(set_name, h):
    p = gp.load("ship", set_name)
    rng = np.random.default_rng(1)
    n = 3000
    inputs = rng.normal(0.0, 4.0, (n, 3))  # N.m: heel angles up to ~0.5 rad and beyond
    # added roll inertia (the rigid-body gyro's): 0 on half the steps (the cached exact step),
    # up to +-0.1 kg.m2 on the others (the closed-form step of the linear model)
    inputs[:, 2] = np.where(rng.uniform(size=n) < 0.5, 0.0, rng.uniform(-0.1, 0.1, n))
    jumps = {k: [rng.uniform(-0.9, 0.9), rng.normal(0.0, 1.0)] for k in range(0, n, 100)}
    replay_continuous(ship, p, h, inputs, jumps)


@pytest.mark.parametrize("set_name", ["default", "rpm1000_at_speed", "rpm2000", "rigid_body"])
def test_gyro_stepper_equals_step_and_outputs(set_name):
    p = gp.load("gyro", set_name)
    rng = np.random.default_rng(2)
    n = 4000
    limit = 1.25  # rad: precession out to and beyond the rig's 70 deg
    inputs = np.column_stack([
        rng.normal(0.0, 1.0, n),                      # roll rate [rad/s]
        rng.uniform(-limit, limit, n),                # precession [rad]
        rng.normal(0.0, 3.0, n),                      # precession rate [rad/s]
        rng.normal(0.0, 5.0, n),                      # roll acceleration [rad/s2]
    ])
    target = p.target_spin_speed
    # the ramp from rest, at the target, past it (a target change starts a new ramp)
    jumps = {0: [0.0], 1000: [target], 2000: [target + 1.0], 3000: [target - 1e-4]}
    replay_continuous(gyro, p, 1e-3, inputs, jumps)


def test_gyro_stepper_follows_a_new_target():
    p = gp.load("gyro")
    lower = p.replace(target_spin_speed=0.5 * p.target_spin_speed)
    x = [p.target_spin_speed]
    u = [0.1, 0.2, 0.3, 0.4]
    advance = gyro.stepper(lower, 1e-3)
    x_array = np.array(x)
    for k in range(2000):
        x_array = gyro.step(k * 1e-3, x_array, np.array(u), lower, 1e-3)
        x, _ = advance(k * 1e-3, x, u)
        assert bits(x) == bits(x_array)
    assert x[0] < p.target_spin_speed


def controller_sets():
    base = gp.load("controller").replace(enable_time=0.2, ramp_time=0.3, rate_limit=0.8,
                                         integrator_limit=0.05)
    return {
        "lqr": base,
        "lqr_no_ramp": base.replace(ramp_time=0.0),
        "pvpi": base.replace(mode="pvpi"),
        "pvpi_unclamped": base.replace(mode="pvpi", integrator_limit=100.0, kei=0.0),
        "body_state": base.replace(mode="body_state", k_body=2.0),
        "precession_state": base.replace(mode="precession_state", precession_damping_gain=0.2,
                                         precession_stiffness_gain=0.5),
        "passive": base.replace(mode="passive"),
        "passive_damped": base.replace(mode="passive", gimbal_damping=0.05),
        "off": base.replace(mode="off"),
    }


@pytest.mark.parametrize("name", list(controller_sets()))
def test_controller_sampler_equals_update_and_outputs(name):
    p = controller_sets()[name]
    sample = controller.BLOCK.sampler(p)
    h = p.sample_period
    rng = np.random.default_rng(3)
    n = 2000
    limit = p.precession_limit
    inputs = np.column_stack([
        rng.normal(0.0, 0.3, n), rng.normal(0.0, 1.0, n),
        rng.uniform(-limit - 0.1, limit + 0.1, n),  # braking beyond the limit
    ])
    x_array = controller.initial_state(p)
    x_fast = x_array.tolist()
    saturated = 0
    for k, u in enumerate(inputs):
        t = k * h
        x_array = controller.update(t, x_array, u, p, None)
        y_array = controller.outputs(t, x_array, p)
        x_fast, y_fast = sample(t, x_fast, u.tolist(), None)
        assert bits(x_fast) == bits(x_array), (k, x_fast, x_array)
        assert bits(y_fast) == bits(y_array)
        saturated += abs(y_fast[0]) == p.rate_limit
    if name.startswith(("lqr", "pvpi")):
        assert saturated > 50  # the rate limit was exercised


@pytest.mark.parametrize("module, p, x, u, names", [
    (ship, gp.load("ship"), [0.1, 0.0], [1.0, 2.0, 0.0], ship.BLOCK.input_names),
    (ship, gp.load("ship"), [0.1, 0.0], [1.0, 2.0, -0.04], ship.BLOCK.input_names),
    (gyro, gp.load("gyro"), [10.0], [0.1, 0.2, 0.3, 0.4], gyro.BLOCK.input_names),
])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_stepper_errors_name_the_variable(module, p, x, u, names, bad):
    advance = module.BLOCK.stepper(p, 1e-3)
    for i, name in enumerate(names):
        v = list(u)
        v[i] = bad
        with pytest.raises(InputError) as fast:
            advance(2.5, x, v)
        with pytest.raises(InputError) as array:
            module.BLOCK.step(2.5, np.array(x), np.array(v), p, 1e-3)
        assert fast.value.name == name and str(fast.value) == str(array.value)
        assert f"{module.BLOCK.name}.{name}" in str(fast.value) and "t = 2.5 s" in str(fast.value)


def test_ship_rejects_an_added_inertia_that_leaves_no_positive_roll_inertia():
    p = gp.load("ship")
    advance = ship.stepper(p, 1e-3)
    for u in ([0.0, 0.0, -p.inertia], [0.0, 0.0, -2.0 * p.inertia]):
        with pytest.raises(InputError, match=r"ship\.added_inertia .* must be > 0") as fast:
            advance(3.0, [0.1, 0.0], u)
        with pytest.raises(InputError) as array:
            ship.step(3.0, np.array([0.1, 0.0]), np.array(u), p, 1e-3)
        assert str(fast.value) == str(array.value)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_sampler_errors_name_the_variable(bad):
    p = gp.load("controller")
    sample = controller.BLOCK.sampler(p)
    for i, name in enumerate(controller.BLOCK.input_names):
        u = [0.1, 0.2, 0.3]
        u[i] = bad
        with pytest.raises(InputError) as fast:
            sample(41.0, [0.0] * 4, u, None)
        with pytest.raises(InputError) as array:
            controller.update(41.0, np.zeros(4), np.array(u), p)
        assert fast.value.name == name and str(fast.value) == str(array.value)
        assert f"controller.{name}" in str(fast.value)


def test_ship_stepper_raises_model_error_when_the_state_diverges():
    p = gp.load("ship", "rig_nonlinear")
    advance = ship.stepper(p, 1e-3)
    with pytest.raises(ModelError, match=r"ship: state became non-finite at t = 1\.001 s"):
        advance(1.0, [1e200, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ModelError, match=r"at t = 1\.001 s"):
        ship.step(1.0, np.array([1e200, 0.0]), np.zeros(2), p, 1e-3)


def test_finite_inputs_whose_sum_overflows_are_not_input_errors():
    # the one-test-per-step check sums the inputs; a finite overflow must not be blamed
    p = gp.load("gyro")
    u = [1e308, 1e308, 0.0, 0.0]
    _, y = gyro.stepper(p, 1e-3)(0.0, [10.0], u)
    assert bits(y) == bits(gyro.outputs(1e-3, gyro.step(0.0, np.array([10.0]), u, p, 1e-3), u, p))
    sample = controller.sampler(gp.load("controller"))
    x, _ = sample(0.0, [0.0] * 4, [1e308, 1e308, 0.0], None)
    assert x == [0.0, 0.0, 0.0, 0.0]  # before enable_time
