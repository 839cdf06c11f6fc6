"""The master on the project's own system, build/GyroStabilizer.ssp (the six block FMUs)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim import Execution, load_system, simulate

pytestmark = pytest.mark.fmu

INSTANCES = ["wave", "ship", "gyro", "motor", "sensor", "controller"]
SCENARIOS = ["default", "lqr_1000", "lqr_1500", "lqr_2000", "pvpi_1000", "pvpi_1500",
             "pvpi_2000", "free_decay_lqr", "free_decay_pvpi", "chirp_identification",
             "undamped"]


@pytest.fixture(scope="module")
def gyro_system(built_dir):
    return load_system(built_dir / "GyroStabilizer.ssp")


def test_loads_and_validates(gyro_system):
    s = gyro_system
    assert list(s.components) == INSTANCES
    assert len(s.connections) == 16  # the 16 links of docs/ARCHITECTURE.md "Signal flow"
    assert {c.target for c in s.connections} >= {"ship.tau_gyro", "motor.load_torque",
                                                 "controller.roll_meas", "gyro.precession"}
    assert set(SCENARIOS) <= set(s.parameter_set_names)
    assert s.base_step_size == 0.001
    assert all(c.can_get_and_set_state for c in s.components.values())


@pytest.fixture(scope="module")
def two_second_runs(gyro_system):
    return {a: simulate(gyro_system, stop_time=2.0, algorithm=a,
                        record=("ship.roll", "gyro.tau_roll", "motor.precession"))
            for a in ("jacobi", "gauss-seidel")}


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_runs_two_seconds(two_second_runs, algorithm):
    r = two_second_runs[algorithm]
    assert r.completed and r.steps == 2000
    np.testing.assert_array_equal(r.time, np.arange(2001) * 0.001)  # exact grid
    assert r.meta["init_converged"]
    for name in r.names:
        assert np.all(np.isfinite(r[name])), name
    assert np.max(np.abs(r["ship.roll"])) > 0  # the sea moves the ship


def test_jacobi_and_gauss_seidel_agree_to_coupling_order(two_second_runs):
    j, g = two_second_runs["jacobi"]["ship.roll"], two_second_runs["gauss-seidel"]["ship.roll"]
    scale = np.max(np.abs(j))
    # both are first-order coupling schemes with h = 1 ms: they differ, but by far less
    # than the signal (a sign or wiring error would give O(1) relative differences)
    assert 0 < np.max(np.abs(j - g)) < 0.5 * scale


def test_iterative_runs_and_converges(gyro_system):
    # 30 steps only: every rollback re-discretises the motor (scipy expm, ~17 ms per call)
    r = simulate(gyro_system, stop_time=0.03, algorithm="iterative", record=("ship.roll",))
    it = r.meta["iterations"]
    assert r.steps == 30 and it["unconverged_steps"] == 0
    assert it["iterations"] >= 30


@pytest.mark.slow
def test_iterative_two_seconds(gyro_system):
    r = simulate(gyro_system, stop_time=2.0, step_size=0.01, algorithm="iterative",
                 record=("ship.roll",))
    assert r.completed and r.meta["iterations"]["unconverged_steps"] == 0


def test_parameter_set_reaches_the_fmus(gyro_system):
    with Execution(gyro_system, parameter_set="free_decay_lqr", stop_time=0.1) as ex:
        ex.initialize()
        # the free-decay scenario starts at 20 degrees of roll (thesis ch. 6 decay tests)
        assert ex.get("ship.roll") == pytest.approx(math.radians(20.0), rel=1e-12)
        ex.simulate_until()
        assert abs(ex.get("ship.roll")) < math.radians(20.0)


def test_sensor_fault_override(gyro_system):
    r = simulate(gyro_system, parameter_set="free_decay_lqr", stop_time=0.2,
                 scenario=["0.1:sensor.roll_meas=0"],
                 record=("sensor.roll_meas", "controller.roll_meas", "ship.roll"))
    after = r.time > 0.1 + 1e-9
    assert np.all(r["sensor.roll_meas"][after] == 0.0)
    assert np.all(r["controller.roll_meas"][r.time > 0.1015] == 0.0)
    assert np.all(r["ship.roll"][after] != 0.0)


def test_invalid_parameter_fails_at_initialisation_naming_block_and_value(gyro_system):
    from cosim import FMUError

    with pytest.raises(FMUError) as info:
        simulate(gyro_system, params={"motor.dc_gain": -1.0}, stop_time=0.01)
    e = info.value
    assert (e.instance, e.function, e.time) == ("motor", "fmi2ExitInitializationMode", 0.0)
    assert any("motor.dc_gain = -1.0: must be > 0" in line for line in e.log)
