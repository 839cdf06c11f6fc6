"""The rigid-body gyro option (``gyro.model = "rigid_body"``) and the spin direction, through
the block laws, the reference engines and the linear design model.

The multibody cross-check of the equations themselves is tests/multibody (MuJoCo).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab import design, gyro, parameters, reference, ship
from gyrostab.reference.coupled_plant import _Plant


def _rigid(p: gyro.GyroParams, **changes) -> gyro.GyroParams:
    return p.replace(model="rigid_body", **changes)


def test_rigid_body_terms_match_the_hand_formulas():
    p = _rigid(parameters.load("gyro"), n_gyros=2, spin_direction=-1)
    delta = 0.05093 + 0.01834 - 0.10932 - 0.01177  # G_z + C - G_x - A, Table 3.1
    law = gyro.output_law(p)
    rng = np.random.default_rng(7)
    for _ in range(50):
        spin = rng.uniform(1.0, 100.0)  # on the ramp: Omega' = 3.49 rad/s2
        phi_d, alpha, alpha_d, phi_dd = rng.normal(0, 1), rng.uniform(-1.2, 1.2), \
            rng.normal(0, 3), rng.normal(0, 5)
        y = law(spin, phi_d, alpha, alpha_d, phi_dd)
        big_l, c = 0.01834 * spin, 0.01834
        rate = p.spin_acceleration
        s, co = math.sin(alpha), math.cos(alpha)
        expected = [
            -2 * (-big_l * alpha_d * co + delta * math.sin(2 * alpha) * alpha_d * phi_d
                  - c * rate * s),
            -big_l * phi_d * co + delta * phi_d**2 * s * co,
            spin, big_l,
            2 * delta * s * s,
            c * (rate - (phi_dd * s + phi_d * alpha_d * co)),
        ]
        # same terms, other operation order: a few ulps
        np.testing.assert_allclose(y, expected, rtol=1e-12, atol=1e-12)
    assert gyro.roll_inertia_change(0.7, p) == pytest.approx(2 * delta * math.sin(0.7) ** 2)
    assert gyro.roll_inertia_change(0.7, parameters.load("gyro")) == 0.0


def test_with_no_inertia_difference_at_constant_speed_the_option_is_the_thesis_model():
    base = parameters.load("gyro", "rpm1000_at_speed")
    p = _rigid(base, gimbal_inertia_x=base.gimbal_inertia_z + base.spin_inertia
               - base.flywheel_transverse_inertia)
    thesis, rigid = gyro.output_law(base), gyro.output_law(p)
    rng = np.random.default_rng(8)
    for _ in range(200):
        u = (rng.normal(0, 1), rng.uniform(-1.3, 1.3), rng.normal(0, 3), rng.normal(0, 5))
        a, b = thesis(base.target_spin_speed, *u), rigid(base.target_spin_speed, *u)
        # G_z + C - G_x - A of inertias set so is 0 up to the rounding of the sums (3e-18
        # kg.m2 here): the torques agree to an ulp, the added inertia is that rounding (the
        # spin torque differs: the ideal speed loop's, 0 in the thesis's model at speed)
        np.testing.assert_allclose(b[:4], a[:4], rtol=1e-15, atol=1e-300)
        assert abs(b[4]) < 1e-16


def _short_case(model: str, **overrides):
    """The LQR free decay from 20 deg (LQR from t = 0, flywheel at speed), 0.3 s."""
    p = parameters.thesis_case("free_decay_lqr").params
    return p.with_overrides({"gyro.model": model, **overrides})


def test_reference_engines_give_the_default_trajectories_without_inertia_difference():
    g = parameters.load("gyro")
    equal = {"gyro.gimbal_inertia_x": g.gimbal_inertia_z + g.spin_inertia
             - g.flywheel_transverse_inertia}
    for engine in ("fast", "oracle"):
        a = reference.simulate(_short_case("thesis"), 0.3, engine=engine)
        b = reference.simulate(_short_case("rigid_body", **equal), 0.3, engine=engine)
        for name in ("ship.roll", "motor.precession", "controller.rate_cmd"):
            # to rounding: ΔI is 0 up to the rounding of the inertia sums (3e-18 kg.m2)
            np.testing.assert_allclose(b[name], a[name], rtol=0, atol=1e-14)


def test_fast_engine_agrees_with_the_oracle_on_the_rigid_body_option():
    p = _short_case("rigid_body")
    oracle = reference.simulate(p, 0.3)
    fast = reference.simulate(p, 0.3, engine="fast")
    thesis = reference.simulate(_short_case("thesis"), 0.3)
    # the motor runs at its current limit here (261 of 300 steps): the fast engine's exact
    # clipped steps take the rigid-body terms as held torques (trapezoid over the step);
    # measured roll 6.9e-8 rad, precession 6.7e-7 rad, spin torque 2e-7 N.m, the order of the
    # thesis model's clipped steps (tests/unit/test_reference.py), against a rigid-body effect
    # of 5.7e-4 rad on the roll within these 0.3 s
    assert fast.stats["n_clipped_exact_steps"] > 100
    np.testing.assert_allclose(fast["ship.roll"], oracle["ship.roll"], rtol=0, atol=2e-7)
    np.testing.assert_allclose(fast["motor.precession"], oracle["motor.precession"], rtol=0,
                               atol=2e-6)
    assert np.max(np.abs(oracle["ship.roll"] - thesis["ship.roll"])) > 2e-4
    # the recorded rigid-body outputs are the block's
    assert np.min(oracle["gyro.added_roll_inertia"]) < 0.0
    np.testing.assert_allclose(fast["gyro.spin_torque"], oracle["gyro.spin_torque"], rtol=0,
                               atol=1e-5)


@pytest.mark.parametrize("model", ["thesis", "rigid_body"])
@pytest.mark.parametrize("direction", [1, -1])
def test_the_linear_design_model_is_the_linearisation_of_the_block_laws(model, direction):
    p = parameters.system("default").with_overrides(
        {"gyro.model": model, "gyro.spin_direction": direction, "gyro.spin_acceleration": 0.0})
    a, b, _ = design.lqr_plant(design.plant_from_params(p))
    acc = ship.acceleration_law(p.ship)
    law = gyro.output_law(p.gyro)
    spin = p.gyro.target_spin_speed

    def roll_acc(z: np.ndarray) -> float:  # z = [phi, phi', alpha, alpha']
        y = law(spin, z[1], z[2], z[3], 0.0)
        return acc(z[0], z[1], y[0], y[4])

    eps = 1e-6
    jac = [(roll_acc(eps * e) - roll_acc(-eps * e)) / (2 * eps) for e in np.eye(4)]
    # central differences of smooth laws: error ~eps^2 times the third derivatives
    np.testing.assert_allclose(jac[:3], a[1], rtol=1e-8, atol=1e-9)
    assert jac[3] == pytest.approx(b[1, 0], rel=1e-8)


def test_reversed_spin_mirrors_the_precession_and_keeps_the_roll():
    """spin_direction = -1 with the LQR's roll gains negated (the mirrored controller):
    roll unchanged, precession and rate command mirrored (exact sensor: no noise)."""
    base = _short_case("rigid_body", **{"sensor.noise": False, "sensor.gyro_quantization": 0.0,
                                        "sensor.accel_quantization": 0.0,
                                        "sensor.encoder_counts": 0})
    c = base.controller
    mirrored = base.with_overrides({"gyro.spin_direction": -1, "controller.k_roll": -c.k_roll,
                                    "controller.k_roll_rate": -c.k_roll_rate})
    for engine in ("fast", "oracle"):
        a = reference.simulate(base, 0.3, engine=engine)
        b = reference.simulate(mirrored, 0.3, engine=engine)
        # the mirror is exact in the equations; the engines' arithmetic differs by rounding
        # and (fast) by the kappa table's nodes, mirrored about 0: measured 1e-15 rad
        np.testing.assert_allclose(b["ship.roll"], a["ship.roll"], rtol=0, atol=1e-10)
        np.testing.assert_allclose(b["motor.precession"], -a["motor.precession"], rtol=0,
                                   atol=1e-9)
        np.testing.assert_allclose(b["gyro.tau_roll"], a["gyro.tau_roll"], rtol=0, atol=1e-8)


def test_the_lqr_designed_from_the_design_plant_flips_its_roll_gains_with_the_spin():
    from gyrostab import controller

    p = parameters.system("default").with_overrides({"controller.lqr_from_design": True})
    q = p.with_overrides({"gyro.spin_direction": -1})
    k = controller.state_feedback_gain(p.controller)
    k_reversed = controller.state_feedback_gain(q.controller)
    np.testing.assert_allclose(k_reversed, [-k[0], -k[1], k[2]], rtol=1e-9)


def test_the_coupled_plant_refuses_a_gyro_whose_torques_depend_on_the_roll_acceleration(
        monkeypatch):
    from gyrostab.errors import ModelError

    p = parameters.system("default")
    real = gyro.BLOCK.outputs

    def leaky(t, x, u, params):
        y = real(t, x, u, params)
        y[0] += 1e-3 * u[3]  # a tau_roll that would see phi'': an algebraic loop
        return y

    import dataclasses

    monkeypatch.setattr(gyro, "BLOCK", dataclasses.replace(gyro.BLOCK, outputs=leaky))
    with pytest.raises(ModelError, match="roll acceleration"):
        _Plant(p)
