"""Tests of the monolithic reference simulation (gyrostab.reference).

The oracle costs ~1–4 ms of wall time per sample interval, so the tests use short runs and,
where the discrete blocks do not matter, a 10 ms sample period.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from gyrostab import design, parameters, reference
from gyrostab.errors import ParameterError


def _slow_sampling(p, period=0.01):
    return p.with_overrides(
        {"sensor.sample_period": period, "controller.sample_period": period}
    )


@pytest.fixture(scope="module")
def uncoupled_decay():
    """20 deg free decay, no sea, flywheel not spinning (L = 0): a pure linear oscillator."""
    p = parameters.thesis_case("free_decay_lqr").params
    p = _slow_sampling(p.with_overrides({"gyro.target_spin_speed": 0.0, "controller.mode": "off"}))
    return p, reference.simulate(p, 2.0)


def test_free_decay_matches_the_analytic_oscillator(uncoupled_decay):
    p, result = uncoupled_decay
    roll, rate = design.analytic_free_decay(
        result.time, p.ship.inertia, p.ship.damping, p.ship.stiffness,
        p.ship.initial_roll, p.ship.initial_roll_rate,
    )
    # rtol 1e-10 in solve_ivp: the global error over 2 s (~2 periods) is ~1e-10 of the
    # 0.35 rad amplitude; 1e-8 rad leaves two orders of margin.
    np.testing.assert_allclose(result["ship.roll"], roll, atol=1e-8)
    np.testing.assert_allclose(result["ship.roll_rate"], rate, atol=1e-7)
    assert result["gyro.tau_roll"] == pytest.approx(np.zeros_like(result.time))


def test_result_records_every_fmu_output_on_the_sample_grid(uncoupled_decay):
    p, result = uncoupled_decay
    assert result.names == reference.signal_names()
    for name in ("ship.roll", "motor.precession", "controller.rate_cmd", "wave.tau_wave",
                 "gyro.tau_roll", "sensor.roll_meas"):
        assert result[name].shape == result.time.shape
    np.testing.assert_allclose(result.time, np.arange(201) * 0.01, atol=1e-12)


def test_to_csv_uses_the_fmpy_layout(uncoupled_decay, tmp_path):
    _, result = uncoupled_decay
    path = tmp_path / "out.csv"
    result.to_csv(path)
    with open(path) as fh:
        rows = list(csv.reader(fh))
    assert rows[0][0] == "time" and rows[0][1:] == list(result.names)
    assert len(rows) == result.time.size + 1
    assert float(rows[5][rows[0].index("ship.roll")]) == result["ship.roll"][4]


def test_sensor_samples_the_roll_at_each_instant(uncoupled_decay):
    p, result = uncoupled_decay
    ideal = p.with_overrides({"sensor.noise": False, "sensor.gyro_quantization": 0.0,
                              "sensor.accel_quantization": 0.0, "sensor.encoder_counts": 0})
    res = reference.simulate(ideal, 0.2)
    # Noise-free gyro channel: the measured rate is the true rate sampled at t_n (exact).
    np.testing.assert_allclose(res["sensor.roll_rate_meas"][1:], res["ship.roll_rate"][1:],
                               rtol=0, atol=1e-15)


def test_oracle_converges_as_the_tolerance_tightens():
    # Coupled run: LQR on from t = 0 without ramp (free_decay scenario), gyro at 1000 rpm,
    # 0.1 deg initial roll so that the motor current stays below its 5 A limit.
    p = parameters.thesis_case("free_decay_lqr").params
    # Ideal sensor: quantisation would turn 1e-9 state differences into different discrete
    # decisions and hide the convergence.
    p = _slow_sampling(p.with_overrides({
        "ship.initial_roll": math.radians(0.1), "sensor.noise": False,
        "sensor.gyro_quantization": 0.0, "sensor.accel_quantization": 0.0,
        "sensor.encoder_counts": 0,
    }))
    ref = reference.simulate(p, 0.2, rtol=1e-12, atol=1e-14)
    errors = []
    for rtol in (1e-5, 1e-7):
        r = reference.simulate(p, 0.2, rtol=rtol, atol=rtol * 1e-2)
        assert r.stats["n_fallback_intervals"] == 0
        errors.append(np.max(np.abs(r["ship.roll"] - ref["ship.roll"])))
    # DOP853 (order 8) with error control per step: tightening rtol 100x must cut the error
    # by well over 10x; equality would mean the tolerance is not the limit.
    assert errors[1] < errors[0] / 10.0
    assert errors[1] < 1e-7


def test_oracle_continues_after_a_solver_step_that_covered_a_whole_interval(monkeypatch):
    """Regression: ``first_step`` is clamped to the next interval's own length.

    Uncoupled (L = 0) free decay at the 1 ms sample period: the solver covers intervals in
    one step, and t_next - t rounds below 1 ms on some (0.00099999999999999920 at 7 ms), so
    passing the last step on unclamped made solve_ivp raise "first_step exceeds bounds".
    """
    import scipy.integrate

    from gyrostab.reference import oracle

    calls = []
    solve = scipy.integrate.solve_ivp

    def recording(fun, t_span, y0, **kwargs):
        calls.append((kwargs.get("first_step"), t_span[1] - t_span[0]))
        return solve(fun, t_span, y0, **kwargs)

    monkeypatch.setattr(oracle.scipy.integrate, "solve_ivp", recording)
    p = parameters.thesis_case("free_decay_lqr").params
    p = p.with_overrides({"gyro.target_spin_speed": 0.0, "controller.mode": "off"})
    res = reference.simulate(p, 0.05)
    # the case this test is for happened: a step that covered an interval whole was passed
    # on to an interval that is shorter than 1 ms by rounding
    assert any(first is not None and first == span and span < 1e-3 for first, span in calls)
    roll, _ = design.analytic_free_decay(res.time, p.ship.inertia, p.ship.damping,
                                         p.ship.stiffness, p.ship.initial_roll)
    # rtol 1e-10 over 50 ms of a 0.35 rad oscillation: 1e-9 rad leaves an order of margin
    np.testing.assert_allclose(res["ship.roll"], roll, atol=1e-9)


def test_oracle_solvers_agree_on_the_coupled_system():
    p = parameters.thesis_case("free_decay_lqr").params
    p = _slow_sampling(p.with_overrides({"ship.initial_roll": math.radians(0.1)}))
    a = reference.simulate(p, 0.1, solver="Radau")
    b = reference.simulate(p, 0.1, solver="DOP853")
    # Two independent methods at rtol 1e-10: agreement to ~1e-10 relative of 0.0017 rad.
    np.testing.assert_allclose(a["ship.roll"], b["ship.roll"], atol=1e-10)
    np.testing.assert_allclose(a["motor.precession"], b["motor.precession"], atol=1e-10)
    # Same seed, same draw order: the noise sequences are identical (to the rounding of the
    # true rate they are added to).
    np.testing.assert_allclose(a["sensor.roll_rate_meas"] - a["ship.roll_rate"],
                               b["sensor.roll_rate_meas"] - b["ship.roll_rate"], atol=1e-9)


def test_bad_arguments_name_the_variable():
    p = parameters.system("default")
    with pytest.raises(ParameterError, match="reference.stop_time"):
        reference.simulate(p, -1.0)
    with pytest.raises(ParameterError, match="reference.engine"):
        reference.simulate(p, 1.0, engine="euler")
    with pytest.raises(ParameterError, match="reference.record_step"):
        reference.simulate(p, 1.0, record_step=0.0)


def _lqr_on_small_roll(period=0.001):
    """LQR on from t = 0 (free-decay scenario) from 0.1 deg, default noisy sensor, 1000 rpm."""
    p = parameters.thesis_case("free_decay_lqr").params
    return p.with_overrides({"ship.initial_roll": math.radians(0.1)})


def test_fast_method_agrees_with_the_oracle():
    p = _lqr_on_small_roll()
    oracle = reference.simulate(p, 0.3)
    fast = reference.simulate(p, 0.3, engine="fast")
    assert fast.stats["n_fallback_steps"] == 0
    # Measured: roll 8e-13 rad of 1.7e-3, precession 3e-14 rad of 6e-3, rate_cmd identical.
    # The fast step is exact for the linear part; its errors are the frozen mid-step
    # kappa = L cos(a) (O(h^2), alpha tiny here) and the kappa-table interpolation (129
    # points, O(dk^2)). 1e-8 rad bounds larger-alpha runs too and is 1e-5 of the signals.
    np.testing.assert_allclose(fast["ship.roll"], oracle["ship.roll"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(fast["motor.precession"], oracle["motor.precession"],
                               rtol=0, atol=1e-8)
    np.testing.assert_allclose(fast["controller.rate_cmd"], oracle["controller.rate_cmd"],
                               rtol=0, atol=1e-6)


def test_fast_method_reproduces_the_free_decay_closed_form():
    p = parameters.thesis_case("free_decay_lqr").params
    p = p.with_overrides({"gyro.target_spin_speed": 0.0, "controller.mode": "off"})
    res = reference.simulate(p, 5.0, engine="fast")
    roll, _ = design.analytic_free_decay(res.time, p.ship.inertia, p.ship.damping,
                                           p.ship.stiffness, p.ship.initial_roll)
    # The exact discretisation is exact for the uncoupled linear ship: only rounding remains
    # (observed ~1e-15 rad); 1e-11 allows for 5000 steps of accumulated rounding.
    np.testing.assert_allclose(res["ship.roll"], roll, atol=1e-11)


def test_batch_loop_and_vectorised_engines_agree_with_single_runs():
    base = parameters.thesis_case("free_decay_lqr").params
    runs = [base.with_overrides({"ship.initial_roll": math.radians(a), "sensor.seed": s})
            for a, s in ((0.1, 1), (0.2, 2))]
    singles = [reference.simulate(p, 0.5, engine="fast") for p in runs]
    loop = reference.simulate_batch(runs, 0.5, signals=["ship.roll", "sensor.roll_meas"])
    vec = reference.simulate_batch(runs, 0.5, signals=["ship.roll", "sensor.roll_meas"],
                                   engine="vectorised")
    assert loop["ship.roll"].shape == (2, 501)
    for i, single in enumerate(singles):
        np.testing.assert_array_equal(loop["ship.roll"][i], single["ship.roll"])
        # The vectorised engine re-implements sensor + controller with arrays: equal to the
        # blocks' scalar updates up to rounding (1e-12 rad).
        np.testing.assert_allclose(vec["ship.roll"][i], single["ship.roll"], atol=1e-12)
        np.testing.assert_allclose(vec["sensor.roll_meas"][i], single["sensor.roll_meas"],
                                   atol=1e-12)


def test_fast_method_steps_a_current_limited_motor_exactly_and_agrees_with_the_oracle():
    """The theoretical rig from 5 deg: the LQR drives the motor into its current limit at once."""
    p = parameters.thesis_case("free_decay_lqr").params
    p = p.replace(ship=parameters.load("ship", "rig_theoretical")).with_overrides(
        {"ship.initial_roll": math.radians(5.0)})
    oracle = reference.simulate(p, 0.3)
    fast = reference.simulate(p, 0.3, engine="fast")
    # measured: 130 of the 300 steps in one clipped regime from start to end, 2 switching
    assert fast.stats["n_clipped_exact_steps"] >= 100
    assert fast.stats["n_fallback_steps"] <= 5
    assert np.max(np.abs(oracle["motor.current"])) == pytest.approx(p.motor.current_limit,
                                                                    rel=1e-3)
    # Measured: roll 7e-9 rad of 0.087, precession 3e-8 rad of 0.17 (RK4 on those steps:
    # 3e-9, 8e-9). The exact clipped step keeps the fast method's frozen-kappa error, larger
    # here as the drive swings the gimbal fast; 1e-7 rad is ~1e-6 of the signals.
    np.testing.assert_allclose(fast["ship.roll"], oracle["ship.roll"], rtol=0, atol=1e-7)
    np.testing.assert_allclose(fast["motor.precession"], oracle["motor.precession"],
                               rtol=0, atol=1e-7)


def test_vectorised_batch_steps_current_limited_motors_exactly_as_single_runs_do():
    base = parameters.thesis_case("free_decay_lqr").params
    base = base.replace(ship=parameters.load("ship", "rig_theoretical"))
    runs = [base.with_overrides({"ship.initial_roll": math.radians(a), "sensor.seed": s})
            for a, s in ((5.0, 1), (10.0, 2))]
    signals = ["ship.roll", "motor.precession", "sensor.roll_meas"]
    vec = reference.simulate_batch(runs, 0.3, signals=signals, engine="vectorised")
    singles = [reference.simulate(p, 0.3, engine="fast") for p in runs]
    # measured: 364 run-steps held in a clipped regime (130 + 234 in the single runs), 5
    # fallback steps for the batch (any run switching)
    assert vec.stats["n_clipped_exact_steps"] == sum(
        s.stats["n_clipped_exact_steps"] for s in singles)
    assert vec.stats["n_fallback_steps"] <= 10
    for i, single in enumerate(singles):
        for name in signals:  # the same steps; measured 3e-17 rad (rounding), as the test above
            np.testing.assert_allclose(vec[name][i], single[name], rtol=0, atol=1e-12)
