"""Scenario events (set / ramp / reset of inputs, output links and parameters) and their
file and command-line formats, with in-memory slaves."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fakes import adder, real

from cosim import (
    Event,
    Execution,
    InMemorySlave,
    Scenario,
    ScenarioError,
    in_memory_system,
    load_scenario,
    parse_event,
    simulate,
)


def two_adders():
    slaves = [adder("a0"), adder("a1")]
    return slaves, in_memory_system(slaves, [("a0.y", "a1.u")])


def run(events, slaves, system, **kw):
    kw.setdefault("step_size", 0.1)
    kw.setdefault("stop_time", 1.0)
    return simulate(system, slaves={s.name: s for s in slaves}, scenario=events, **kw)


def test_parse_event_forms():
    assert parse_event("40:sensor.roll_meas=0") == Event(40.0, "sensor.roll_meas", "set", 0)
    assert parse_event(" 1.5 : wave.gain = 2.5 ") == Event(1.5, "wave.gain", "set", 2.5)
    assert parse_event("10:wave.gain=ramp(2, 5)") == Event(10.0, "wave.gain", "ramp", 2.0, 5.0)
    assert parse_event("60:sensor.roll_meas=reset") == Event(60.0, "sensor.roll_meas", "reset")
    assert parse_event("0:controller.enabled=true").value is True
    assert parse_event("0:controller.mode=lqr").value == "lqr"


@pytest.mark.parametrize("text", ["sensor.roll=1", "x:a.b=1", "1:ab=2", "1:a.b=ramp(1)"])
def test_parse_event_rejects_malformed(text):
    with pytest.raises(ScenarioError):
        parse_event(text)


def test_event_validation():
    with pytest.raises(ScenarioError, match="needs a value"):
        Event(1.0, "a.b", "set")
    with pytest.raises(ScenarioError, match="duration > 0"):
        Event(1.0, "a.b", "ramp", 1.0)
    with pytest.raises(ScenarioError, match="action 'toggle'"):
        Event(1.0, "a.b", "toggle", 1.0)


def test_load_scenario_json_and_toml(tmp_path):
    events = [{"time": 0.3, "target": "a1.u", "value": 10.0},
              {"time": 0.6, "target": "a1.u", "action": "reset"}]
    js = tmp_path / "s.json"
    js.write_text(json.dumps({"name": "fault", "events": events}))
    toml = tmp_path / "s.toml"
    toml.write_text('[[events]]\ntime = 0.3\ntarget = "a1.u"\nvalue = 10.0\n\n'
                    '[[events]]\ntime = 0.6\ntarget = "a1.u"\naction = "reset"\n')
    a, b = load_scenario(js), load_scenario(toml)
    assert a.events == b.events
    assert a.name == "fault" and len(a.events) == 2
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(events))
    assert load_scenario(bare).events == a.events
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"time": 1, "target": "a.b", "valu": 3}]))
    with pytest.raises(ScenarioError, match="event 0: unknown keys"):
        load_scenario(bad)


def test_input_override_and_reset():
    slaves, system = two_adders()
    r = run(["0.3:a1.u=10", "0.6:a1.u=reset"], slaves, system)
    # a1.y(t_{n+1}) = u_n + 1: u = 1 (from a0) except over steps n = 3, 4, 5 where u = 10
    expected = [0, 1, 2, 2, 11, 11, 11, 2, 2, 2, 2]
    np.testing.assert_array_equal(r["a1.y"], expected)
    assert [e["target"] for e in r.meta["events"]] == ["a1.u", "a1.u"]


def test_output_override_is_seen_by_consumers_and_recorder():
    slaves, system = two_adders()
    r = run([Event(0.3, "a0.y", "set", 5.0), Event(0.6, "a0.y", "reset")], slaves, system)
    # the recorder shows the override from the step after the event (row t=0.4)...
    np.testing.assert_array_equal(r["a0.y"], [0, 1, 1, 1, 5, 5, 5, 1, 1, 1, 1])
    # ...and a1 holds it over [0.3, 0.6): a1.y = 6 at t = 0.4, 0.5, 0.6
    np.testing.assert_array_equal(r["a1.y"], [0, 1, 2, 2, 6, 6, 6, 2, 2, 2, 2])


def test_ramp_of_an_input():
    slaves, system = two_adders()
    r = run([Event(0.2, "a1.u", "ramp", 3.0, 0.4)], slaves, system)
    # u goes 1 -> 3 linearly over [0.2, 0.6] sampled at the step starts, then holds 3
    t = np.arange(11) * 0.1
    u_used = np.interp(t[:-1], [0.2, 0.6], [1.0, 3.0])
    u_used[:2] = [0.0, 1.0]  # before the ramp: the connected value (0 at t=0, then 1)
    # interpolation in float arithmetic: 1e-12 covers the rounding of (t - t_a)/(t_b - t_a)
    np.testing.assert_allclose(r["a1.y"][1:], u_used + 1.0, rtol=0, atol=1e-12)


def tunable_adder():
    vs = [real("u", 0, "input"), real("y", 1, "output"),
          real("increment", 2, "parameter", 1.0, "tunable"),
          real("offset", 3, "parameter", 0.0, "fixed")]

    def step(s, t, h):
        s.values["y"] = s.values["u"] + s.values["increment"] + s.values["offset"]
    return InMemorySlave("p", vs, step=step)


def test_parameter_events_set_and_reset():
    p = tunable_adder()
    system = in_memory_system([p], [])
    r = run(["0:p.offset=100", "0.5:p.increment=3", "0.8:p.increment=reset"], [p], system,
            record=("p.y", "p.increment"))
    np.testing.assert_array_equal(r["p.y"][1:], [101] * 5 + [103] * 3 + [101] * 2)
    # the parameter read back after each step: changed before the steps from 0.5 and 0.8
    np.testing.assert_array_equal(r["p.increment"][1:], [1] * 5 + [3] * 3 + [1] * 2)


def test_fixed_parameter_after_start_is_rejected():
    p = tunable_adder()
    system = in_memory_system([p], [])
    with pytest.raises(ScenarioError, match=r"p\.offset: fixed parameter can only be changed"):
        run(["0.5:p.offset=1"], [p], system)
    assert p.closed


def test_unknown_targets_are_all_reported():
    slaves, system = two_adders()
    with pytest.raises(ScenarioError) as info:
        run(["0.1:a9.u=1", "0.2:a0.nope=1", "0.3:a0.y=abc"], slaves, system)
    msg = str(info.value)
    assert "no instance 'a9'" in msg and "no variable 'nope'" in msg
    assert "a0.y = 'abc': must be a Real value" in msg


def test_stepwise_override_of_unconnected_input():
    slaves = [adder("a0")]
    system = in_memory_system(slaves, [])
    with Execution(system, slaves={"a0": slaves[0]}, step_size=0.1) as ex:
        ex.initialize()
        ex.override("a0.u", 4.0)  # not connected: the exchange is rebuilt to include it
        ex.step(2)
        assert ex.get("a0.y") == 5.0
        ex.reset("a0.u")
        ex.set("a0.u", 1.0)
        ex.step(1)
        assert ex.get("a0.y") == 2.0


def test_scenario_merge():
    s = Scenario([Event(2.0, "a.b", "set", 1)], "x") + Scenario([Event(1.0, "a.b", "set", 2)])
    assert [e.time for e in s.events] == [1.0, 2.0]
