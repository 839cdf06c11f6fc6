"""The master with real pythonfmu FMUs (Plant/PD built into a temporary directory)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim import Execution, FMUError, load_system, simulate
from cosim.fmu_slave import FMUSlave
from gyrostab.errors import ParameterError


def test_parameter_sets_are_applied(plant_pd_dir):
    system = load_system(plant_pd_dir)
    with Execution(system, stop_time=0.01) as ex:
        ex.initialize()
        values = [ex.get(n) for n in ("plant.k", "plant.x0", "pd.kp", "pd.kd")]
        assert values == [20.0, 0.5, 8.0, 3.0]
        assert ex.get("plant.x") == 0.5  # x0 applied at exit_initialization_mode
    with Execution(system, parameter_set="stiff", stop_time=0.01,
                   params={"pd.kd": 4.5}) as ex:
        ex.initialize()
        # named set: only its own bindings (libcosim); x0 keeps the FMU start value 1.0
        assert [ex.get(n) for n in ("plant.k", "plant.x0", "pd.kp", "pd.kd")] == [
            80.0, 1.0, 40.0, 4.5]


def test_bad_params_name_instance_and_variable(plant_pd_dir):
    system = load_system(plant_pd_dir)
    with pytest.raises(ParameterError, match=r"plant\.kk = 1: instance 'plant' has no such"):
        Execution(system, params={"plant.kk": 1})
    with pytest.raises(ParameterError, match=r"plant\.x = 1: causality 'output' cannot"):
        Execution(system, params={"plant.x": 1})
    with pytest.raises(ParameterError, match=r"plant\.k = 'soft': must be a Real value"):
        Execution(system, params={"plant.k": "soft"})
    with pytest.raises(ParameterError, match=r"boat\.k"):
        Execution(system, params={"boat.k": 1.0})


def test_linear_transformation_and_steady_state(plant_pd_dir):
    system = load_system(plant_pd_dir)
    r = simulate(system, stop_time=12.0, step_size=0.002, record=("plant.F", "pd.F", "plant.x"))
    # plant.F read after step n is what was set before it: 0.5 * pd.F(t_n) + 1 (exact in
    # float: the same two operations)
    np.testing.assert_array_equal(r["plant.F"][1:], 0.5 * r["pd.F"][:-1] + 1.0)
    # steady state k x = 0.5 (-kp x) + 1  ->  x = 1 / (k + kp/2) = 1/24; the transient
    # decays like exp(-1.25 t) (c_eff = c + kd/2 = 2.5): < 1e-6 of 0.5 at t = 12 s
    assert r["plant.x"][-1] == pytest.approx(1.0 / 24.0, abs=1e-6)
    assert r.time[-1] == 12.0 and r.steps == 6000
    assert r.meta["decimation"] == {"plant": 1, "pd": 5}


def test_algorithms_agree_to_first_order(plant_pd_dir):
    system = load_system(plant_pd_dir)
    runs = {a: simulate(system, algorithm=a, stop_time=1.0, record=("plant.x",))
            for a in ("jacobi", "gauss-seidel", "iterative")}
    x = {a: r["plant.x"] for a, r in runs.items()}
    # all are O(h_pd = 10 ms) accurate coupling schemes of the same system: they differ by a
    # few 1e-3 of the 0.5 m amplitude, but not by more than 2e-2
    for a in ("gauss-seidel", "iterative"):
        diff = np.max(np.abs(x[a] - x["jacobi"]))
        assert 1e-6 < diff < 2e-2, (a, diff)
    it = runs["iterative"].meta["iterations"]
    assert it["unconverged_steps"] == 0 and it["iterations"] > 1000


def test_failing_fmu_raises_with_instance_function_time_and_writes_partial(plant_pd_dir,
                                                                            tmp_path):
    out = tmp_path / "out"
    with pytest.raises(FMUError) as info:
        simulate(plant_pd_dir, params={"plant.fail_time": 0.5}, out_dir=out)
    exc = info.value
    assert (exc.instance, exc.function, exc.time) == ("plant", "fmi2DoStep", 0.5)
    assert any("blew up at t = 0.5 s" in line for line in exc.log)
    assert "plant: fmi2DoStep returned Discard at t = 0.5 s" in str(exc)
    data = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    # rows t = 0, 0.001, ..., 0.5: every completed step was recorded
    assert data.shape[0] == 501 and data[-1, 0] == 0.5
    meta = json.loads((out / "meta.json").read_text())
    assert meta["meta"]["error_detail"]["function"] == "fmi2DoStep"
    assert exc.partial_result.steps == 500


def test_every_fmu_is_freed_after_a_failure(plant_pd_dir):
    ex = Execution(plant_pd_dir, params={"plant.fail_time": 0.01})
    ex.initialize()
    with pytest.raises(FMUError):
        ex.simulate_until(1.0)
    assert all(isinstance(s, FMUSlave) and s._phase == "closed" and s._fmu is None
               for s in ex.slaves)
    with pytest.raises(RuntimeError, match="failed"):
        ex.step()


def test_two_instances_of_one_fmu(tmp_path, test_fmus):
    from ssp_helpers import SSD_HEAD, write_ssp_dir

    ssd = SSD_HEAD + """  <ssd:System name="Root"><ssd:Elements>
      <ssd:Component name="p1" source="resources/Plant.fmu"/>
      <ssd:Component name="p2" source="resources/Plant.fmu"/>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="p1" startConnector="x" endElement="p2" endConnector="F"/>
    </ssd:Connections></ssd:System>
</ssd:SystemStructureDescription>"""
    root = write_ssp_dir(tmp_path / "two", test_fmus, ssd)
    r = simulate(root, step_size=0.01, stop_time=0.5, params={"p2.x0": 0.0})
    assert r["p1.x"][0] == 1.0 and r["p2.x"][0] == 0.0
    assert r["p2.x"][-1] != 0.0  # driven by p1 through the connection


def test_errors_survive_pickling():
    import pickle

    from cosim import SystemValidationError

    e = pickle.loads(pickle.dumps(FMUError("gyro", "fmi2DoStep", 1.5, 3, ["[Error] boom"])))
    assert (e.instance, e.function, e.time, e.status, e.log) == (
        "gyro", "fmi2DoStep", 1.5, 3, ["[Error] boom"])
    assert "gyro: fmi2DoStep returned Error at t = 1.5 s" in str(e)
    v = pickle.loads(pickle.dumps(SystemValidationError(["a", "b"], "x.ssp")))
    assert v.problems == ["a", "b"] and v.source == "x.ssp"
