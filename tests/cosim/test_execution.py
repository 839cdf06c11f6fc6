"""Execution details with in-memory slaves: Integer/Boolean exchange, progress, a slave that
ends the run, partial results on failure, argument checks."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fakes import adder, real

from cosim import (
    Execution,
    FMUError,
    FMUTerminated,
    InMemorySlave,
    Variable,
    in_memory_system,
    simulate,
)


def counter():
    """Integer output n (steps taken) and Boolean output odd."""
    vs = [Variable("n", 0, "Integer", "output", "discrete", 0),
          Variable("odd", 1, "Boolean", "output", "discrete", False)]

    def step(s, t, h):
        s.values["n"] += 1
        s.values["odd"] = bool(s.values["n"] % 2)
    return InMemorySlave("counter", vs, step=step)


def listener():
    vs = [Variable("k", 0, "Integer", "input", "discrete", 0),
          Variable("flag", 1, "Boolean", "input", "discrete", False),
          real("y", 2, "output")]

    def step(s, t, h):
        s.values["y"] = float(s.values["k"]) + (0.5 if s.values["flag"] else 0.0)
    return InMemorySlave("listener", vs, step=step)


def test_integer_and_boolean_connections():
    c, l_ = counter(), listener()
    system = in_memory_system([c, l_], [("counter.n", "listener.k"),
                                        ("counter.odd", "listener.flag")])
    r = simulate(system, slaves={"counter": c, "listener": l_}, step_size=1.0, stop_time=5.0)
    np.testing.assert_array_equal(r["counter.n"], [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(r["counter.odd"], [0, 1, 0, 1, 0, 1])
    # Jacobi: listener sees the counter of the previous communication point
    np.testing.assert_array_equal(r["listener.y"], [0, 0, 1.5, 2, 3.5, 4])


def test_type_mismatch_is_a_validation_error():
    from cosim import SystemValidationError

    with pytest.raises(SystemValidationError, match="type Integer fed into Real"):
        in_memory_system([counter(), adder("a")], [("counter.n", "a.u")])


def test_progress_is_reported_monotonically():
    slaves = [adder("a")]
    seen = []
    with Execution(in_memory_system(slaves, []), slaves={"a": slaves[0]}, step_size=0.01,
                   stop_time=10.0) as ex:
        ex.initialize()
        ex.simulate_until(progress=lambda f, t: seen.append((f, t)))
    fractions = [f for f, _ in seen]
    assert 95 <= len(seen) <= 101 and fractions == sorted(fractions) and fractions[-1] == 1.0
    assert seen[-1][1] == pytest.approx(10.0, abs=1e-12)


def test_slave_requesting_the_end_stops_the_run_cleanly(tmp_path):
    def step(s, t, h):
        if t >= 0.5 - 1e-12:
            raise FMUTerminated("stopper", "fmi2DoStep", t, 2, [], "done")
        s.values["y"] = t + h
    stopper = InMemorySlave("stopper", [real("y", 0, "output")], step=step)
    r = simulate(in_memory_system([stopper], []), slaves={"stopper": stopper}, step_size=0.1,
                 stop_time=1.0, out_dir=tmp_path)
    assert not r.completed and r.steps == 5
    assert r.meta["terminated_by"] == {"instance": "stopper", "time": 0.5}
    assert r.time[-1] == pytest.approx(0.5)
    assert stopper.closed
    assert json.loads((tmp_path / "meta.json").read_text())["meta"]["steps"] == 5


def test_exception_in_a_slave_writes_partial_results_and_closes_everything(tmp_path):
    def step(s, t, h):
        if t >= 0.3 - 1e-12:
            raise ValueError("boom")
        s.values["y"] = s.values["u"] + 1
    bad = InMemorySlave("bad", [real("u", 0, "input"), real("y", 1, "output")], step=step)
    good = adder("good")
    system = in_memory_system([good, bad], [("good.y", "bad.u")])
    with pytest.raises(FMUError, match=r"bad: fmi2DoStep returned Error at t = 0.3 s: boom"):
        simulate(system, slaves={"good": good, "bad": bad}, step_size=0.1, stop_time=1.0,
                 out_dir=tmp_path)
    assert good.closed and bad.closed
    table = np.loadtxt(tmp_path / "results.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(table[:, 0], np.arange(4) * 0.1)  # t = 0 ... 0.3


@pytest.mark.parametrize("kwargs, message", [
    ({"step_size": -1.0}, "step_size must be a positive number"),
    ({"step_size": 0.1, "stop_time": -1.0}, "must be > start_time"),
    ({}, "gives no step size"),
])
def test_bad_run_arguments(kwargs, message):
    slaves = [adder("a")]
    with pytest.raises(ValueError, match=message):
        Execution(in_memory_system(slaves, []), slaves={"a": slaves[0]}, **kwargs)


def test_simulate_needs_a_stop_time():
    slaves = [adder("a")]
    with pytest.raises(ValueError, match="no stop time"):
        simulate(in_memory_system(slaves, []), slaves={"a": slaves[0]}, step_size=0.1)
