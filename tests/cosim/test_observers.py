"""Recorder: glob selection, decimation, growth, CSV layout and summary statistics."""

from __future__ import annotations

import numpy as np
import pytest
from fakes import adder, clock, real

from cosim import Execution, InMemorySlave, Recorder, in_memory_system, simulate
from cosim.observers import select_variables


def system3():
    slaves = [adder("a0"), adder("a1"), adder("b")]
    return slaves, in_memory_system(slaves, [("a0.y", "a1.u"), ("a1.y", "b.u")])


def test_select_variables_patterns():
    slaves, _ = system3()
    assert select_variables(slaves, ["a*.y"]) == ["a0.y", "a1.y"]
    assert select_variables(slaves, ["*.u", "b.*"]) == ["a0.u", "a1.u", "b.u", "b.y"]
    with pytest.raises(KeyError, match="'c.*'"):
        select_variables(slaves, ["c.*"])


def test_parameters_only_when_named_exactly():
    p = InMemorySlave("p", [real("y", 0, "output"), real("gain", 1, "parameter", 2.0)])
    assert select_variables([p], ["*"]) == ["p.y"]
    assert select_variables([p], ["*", "p.gain"]) == ["p.y", "p.gain"]


def test_record_every_keeps_the_grid_and_the_last_point():
    slaves, system = system3()
    r = simulate(system, slaves={s.name: s for s in slaves}, step_size=0.1, stop_time=1.0,
                 record=("b.y",), record_every=3)
    # steps 0, 3, 6, 9 and the final step 10 (recorded at the end of the run)
    np.testing.assert_array_equal(r.time, np.array([0, 3, 6, 9, 10]) * 0.1)  # t = n*h exactly
    np.testing.assert_array_equal(r["b.y"], [0, 3, 3, 3, 3])


@pytest.mark.parametrize("every", [1, 3, 5, 10, 11])
def test_decimated_result_is_what_a_decimated_recorder_keeps(every):
    slaves, system = system3()
    thin = Recorder(("*",), every=every)
    full = simulate(system, slaves={s.name: s for s in slaves}, step_size=0.1, stop_time=1.0,
                    observers=[thin])
    kept = full.decimated(every)
    np.testing.assert_array_equal(kept.time, thin.time)  # bit for bit: the same rows
    np.testing.assert_array_equal(kept.data, thin.data)
    assert kept.names == thin.names == full.names
    with pytest.raises(ValueError, match="every must be >= 1"):
        full.decimated(0)


def test_a_recorder_keeps_recording_when_an_observer_joins_in_mid_run():
    data = {}
    for join in (False, True):
        slaves = [clock("c"), adder("a")]
        system = in_memory_system(slaves, [("c.y", "a.u")])
        with Execution(system, slaves={s.name: s for s in slaves}, step_size=0.1,
                       stop_time=2.0, core=False) as ex:
            rec = ex.add_observer(Recorder(("*",)))
            ex.initialize()
            ex.step(7)
            if join:  # the exchange is rebuilt: the recorder must read the new vectors
                ex.add_observer(Recorder(("a.u",), every=2))
            ex.simulate_until()
            data[join] = rec.data.copy()
    np.testing.assert_array_equal(data[True], data[False])
    assert rec.names[1] == "c.y" and np.all(np.diff(data[True][:, 1]) > 0)  # the clock moves


def test_recorder_grows_without_stop_time():
    slaves = [adder("a")]
    system = in_memory_system(slaves, [])
    with Execution(system, slaves={"a": slaves[0]}, step_size=0.5) as ex:
        rec = ex.add_observer(Recorder(["a.y"]))
        ex.initialize()
        ex.step(3000)  # initial capacity is 1024 rows: grows twice
        assert rec.data.shape == (3001, 1)
        np.testing.assert_array_equal(rec.time, np.arange(3001) * 0.5)


def test_csv_layout_and_summary(tmp_path):
    slaves, system = system3()
    r = simulate(system, slaves={s.name: s for s in slaves}, step_size=0.1, stop_time=0.5)
    path = r.to_csv(tmp_path / "r.csv")
    header = path.read_text().splitlines()[0]
    assert header == "time,a0.u,a0.y,a1.u,a1.y,b.u,b.y"
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    # %.17g round-trips doubles exactly
    np.testing.assert_array_equal(table[:, 0], r.time)
    np.testing.assert_array_equal(table[:, 1:], r.data)
    s = r.summary()["b.y"]
    col = r["b.y"]
    assert s == {"min": col.min(), "max": col.max(), "mean": col.mean(),
                 "rms": np.sqrt(np.mean(col ** 2))}


def test_observer_added_after_initialisation():
    slaves, system = system3()
    with Execution(system, slaves={s.name: s for s in slaves}, step_size=0.1) as ex:
        ex.initialize()
        ex.step(2)
        rec = ex.add_observer(Recorder(["b.y"]))  # the exchange is rebuilt to read b.y
        ex.step(2)
        np.testing.assert_array_equal(rec.time, np.array([2, 3, 4]) * 0.1)
        np.testing.assert_array_equal(rec["b.y"], [2, 3, 3])
