"""The compiled stepping core (cosim.core) against the Python stepping path.

Every comparison is exact (``assert_array_equal``): the core performs the same operations in
the same order on the same buffers, so any difference is a bug, not rounding.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from fakes import FeedthroughGain, adder, clock, gain, lag, real

from cosim import (
    Connection,
    Event,
    Execution,
    FMUError,
    InMemorySlave,
    Observer,
    Recorder,
    Scenario,
    Variable,
    in_memory_system,
    native,
    simulate,
)
from cosim import core as core_module

pytestmark = pytest.mark.skipif(core_module.load_library()[0] is None,
                                reason=core_module.load_library()[1] or "no core")


def _fake_system(hints: bool):
    """Five fake slaves: a cycle with a feed-through gain, a linear transformation, a lag,
    a clock, Integer/Boolean links; optionally multi-rate (lag every 3 h, clock every 2 h)."""
    counter_vars = [Variable("n", 0, "Integer", "output", "discrete", 0),
                    Variable("odd", 1, "Boolean", "output", "discrete", False)]

    def count(s, t, h):
        s.values["n"] += 1
        s.values["odd"] = bool(s.values["n"] % 2)

    listener_vars = [Variable("k", 0, "Integer", "input", "discrete", 0),
                     Variable("flag", 1, "Boolean", "input", "discrete", False),
                     real("u", 2, "input"), real("y", 3, "output")]

    def listen(s, t, h):
        s.values["y"] = 0.1 * s.values["k"] + (0.5 if s.values["flag"] else 0.0) + s.values["u"]

    slaves = [adder("a", 0.25), lag("x", 3.0, 0.7), FeedthroughGain("g", -0.6, 0.1),
              clock("c"), gain("k", 1.7),
              InMemorySlave("counter", counter_vars, step=count),
              InMemorySlave("listener", listener_vars, step=listen)]
    links = [Connection("a", "y", "x", "u", 1.3, -0.2), ("x.y", "g.u"), ("g.y", "a.u"),
             ("c.y", "k.u"), ("k.y", "c.u"), ("counter.n", "listener.k"),
             ("counter.odd", "listener.flag"), Connection("x.y".split(".")[0], "y", "listener",
                                                          "u", 0.5, 0.0)]
    system = in_memory_system(slaves, links, step_size_hints=(
        {"x": 0.03, "c": 0.02} if hints else None))
    return system, {s.name: s for s in slaves}


def _run(core: bool, *, hints=False, algorithm="jacobi", visibility="end", events=(),
         every=1, stop=1.2, observers=(), capacity=None, max_steps=4096, out_dir=None):
    system, slaves = _fake_system(hints)
    ex = Execution(system, slaves=slaves, step_size=0.01, stop_time=stop, algorithm=algorithm,
                   visibility=visibility, core=core, core_max_steps=max_steps, out_dir=out_dir)
    rec = ex.add_observer(Recorder(("*",), every=every, capacity=capacity))
    for o in observers:
        ex.add_observer(o)
    if events:
        ex.add_manipulator(Scenario(list(events)))
    ex.initialize()
    ex.simulate_until()
    ex.close()
    return ex.result(), slaves, rec


def _assert_same(a, b):
    assert a.names == b.names
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_array_equal(a.data, b.data)
    assert a.steps == b.steps


EVENTS = (Event(0.2, "g.y", "set", 2.5), Event(0.35, "x.u", "set", -1.0),
          Event(0.5, "g.y", "reset"), Event(0.6, "x.u", "ramp", 4.0, 0.17),
          Event(0.9, "x.u", "reset"), Event(1.0, "listener.k", "set", 7))


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("hints, visibility", [(False, "end"), (True, "end"), (True, "start")])
def test_fake_systems_bit_identical(algorithm, hints, visibility):
    runs = {core: _run(core, hints=hints, algorithm=algorithm, visibility=visibility)
            for core in (False, True)}
    assert runs[False][0].meta["stepping"] == "python"
    assert runs[True][0].meta["stepping"] == "core"
    _assert_same(runs[False][0], runs[True][0])
    # the clock saw the same (t, h) calls: decimation and exact t = t0 + n·h
    assert runs[False][1]["c"].extra_state["steps"] == runs[True][1]["c"].extra_state["steps"]


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_overrides_ramps_and_events_bit_identical(algorithm):
    a = _run(False, hints=True, algorithm=algorithm, events=EVENTS)[0]
    b = _run(True, hints=True, algorithm=algorithm, events=EVENTS)[0]
    _assert_same(a, b)
    assert a.meta["events"] == b.meta["events"] and len(b.meta["events"]) == len(EVENTS)


def test_hand_back_knob_decimated_recorder_growth_and_python_observers():
    class Times(Observer):
        def __init__(self):
            self.seen = []

        def step_complete(self, step, time):
            self.seen.append((step, time))

    base, _, _ = _run(False, every=3)
    small, _, rec = _run(True, every=3, max_steps=7, capacity=4)  # grown several times
    _assert_same(base, small)
    assert rec._time.shape[0] >= len(base.time) > 4
    class Every(Observer):  # acts every 7th step only, and says so
        def __init__(self):
            self.calls, self.seen = 0, []

        def start(self, execution):
            self.ex = execution

        def next_call_step(self, step):
            return -(-step // 7) * 7

        def step_complete(self, step, time):
            self.calls += 1
            if step % 7 == 0:
                self.seen.append((step, time, self.ex.get("x.y")))

    t_py, t_core, e_py, e_core = Times(), Times(), Every(), Every()
    _assert_same(_run(False, observers=[t_py])[0], _run(True, observers=[t_core])[0])
    assert t_py.seen == t_core.seen and len(t_core.seen) == 120
    _assert_same(_run(False, observers=[e_py])[0], _run(True, observers=[e_core])[0])
    assert e_py.seen == e_core.seen and len(e_core.seen) == 120 // 7
    assert e_core.calls == 120 // 7 + 1  # and at the end: the core called Python only there


def test_several_recorders_each_at_its_own_interval_are_filled_in_the_core(monkeypatch):
    samples_in_python = []
    sample = Recorder._sample

    def counted(self, step, time):
        samples_in_python.append(step)
        sample(self, step, time)

    monkeypatch.setattr(Recorder, "_sample", counted)  # still a plain recorder
    runs = {}
    for core in (False, True):
        every_3, every_1 = Recorder(("*",), every=3, capacity=5), Recorder(("x.y", "k.y"))
        samples_in_python.clear()
        base = _run(core, every=7, observers=[every_3, every_1], max_steps=11)[0]
        runs[core] = (base, every_3, every_1, list(samples_in_python))
    for a, b in zip(runs[False][:3], runs[True][:3], strict=True):
        np.testing.assert_array_equal(a.time, b.time)
        np.testing.assert_array_equal(a.data, b.data)
    assert len(runs[True][2].time) == 121 and len(runs[True][1].time) == 41  # 0..120 steps
    # the core fills all three (every 7, 3 and 1 steps, the first one grown): Python records
    # only the initial row of each and the off-grid last row of the every-7 one (120 % 7 != 0)
    assert sorted(runs[True][3]) == [0, 0, 0, 120]
    assert len(runs[False][3]) > 120


def test_slave_exception_reported_like_python_with_partial_results(tmp_path):
    def failing(core):
        def step(s, t, h):
            if t >= 0.3 - 1e-12:
                raise ValueError("boom")
            s.values["y"] = s.values["u"] + 1
        bad = InMemorySlave("bad", [real("u", 0, "input"), real("y", 1, "output")], step=step)
        good = adder("good")
        out = tmp_path / str(core)
        with pytest.raises(FMUError) as info:
            simulate(in_memory_system([good, bad], [("good.y", "bad.u")]),
                     slaves={"good": good, "bad": bad}, step_size=0.1, stop_time=1.0,
                     out_dir=out, core=core)
        return info.value, out
    (e_py, out_py), (e_core, out_core) = failing(False), failing(True)
    assert str(e_py) == str(e_core)
    assert (e_core.instance, e_core.function, e_core.time) == ("bad", "fmi2DoStep", 3 * 0.1)
    assert e_py.time == e_core.time
    assert (out_py / "results.csv").read_text() == (out_core / "results.csv").read_text()
    assert e_core.partial_result.steps == e_py.partial_result.steps == 3


def test_keyboard_interrupt_in_a_slave_stops_with_results_written(tmp_path):
    def step(s, t, h):
        if t >= 0.25 - 1e-12:
            raise KeyboardInterrupt
        s.values["y"] = t
    slave = InMemorySlave("s", [real("y", 0, "output")], step=step)
    with pytest.raises(KeyboardInterrupt):
        simulate(in_memory_system([slave], []), slaves={"s": slave}, step_size=0.05,
                 stop_time=1.0, out_dir=tmp_path, core=True)
    table = np.loadtxt(tmp_path / "results.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(table[:, 0], np.arange(6) * 0.05)
    assert json.loads((tmp_path / "meta.json").read_text())["meta"]["steps"] == 5


def test_stop_flag_hands_back_after_the_current_step():
    system, slaves = _fake_system(False)
    with Execution(system, slaves=slaves, step_size=0.01, stop_time=1.0, core=True) as ex:
        ex.initialize()
        ex.step(2)
        plan = ex._core_plan
        plan.stop.value = 1
        assert plan.run(ex.step_count, 50) == 3
        plan.stop.value = 0
        assert plan.run(3, 50) == 50


def test_iterative_and_python_slaves_fall_back_with_a_notice():
    system, slaves = _fake_system(False)
    r = simulate(system, slaves=slaves, step_size=0.01, stop_time=0.1, algorithm="iterative")
    assert r.meta["stepping"] == "python" and "iterative" in r.meta["stepping_notice"]
    system, slaves = _fake_system(False)
    r = simulate(system, slaves=slaves, step_size=0.01, stop_time=0.1)
    assert r.meta["stepping"] == "python" and "Python slaves" in r.meta["stepping_notice"]
    system, slaves = _fake_system(False)
    with pytest.raises(RuntimeError, match="core=True but the iterative"):
        simulate(system, slaves=slaves, step_size=0.01, stop_time=0.1, algorithm="iterative",
                 core=True)


def test_no_compiler_falls_back_without_failing(monkeypatch, tmp_path):
    monkeypatch.setattr(core_module, "_LIBRARY", None)
    monkeypatch.setattr(core_module, "_NOTICE", "")
    monkeypatch.setenv("GYROSTAB_CORE_CACHE", str(tmp_path / "empty"))
    monkeypatch.setattr(native, "compiler", lambda: None)
    lib, notice = core_module.load_library()
    assert lib is None and "no C compiler" in notice and "\n" not in notice
    system, slaves = _fake_system(False)
    ex = Execution(system, slaves={n: s for n, s in slaves.items()}, step_size=0.01,
                   stop_time=0.1)
    ex.initialize()
    ex.simulate_until()
    assert ex.meta["stepping"] == "python" and ex.meta["stepping_notice"] == notice
    ex.close()


def test_compiles_into_the_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setattr(core_module, "_LIBRARY", None)
    monkeypatch.setattr(core_module, "_NOTICE", "")
    monkeypatch.setenv("GYROSTAB_CORE_CACHE", str(tmp_path))
    lib, notice = core_module.load_library()
    assert lib is not None and notice == ""
    assert len(list(tmp_path.glob("cosim-core-*.so"))) == 1


# ----------------------------------------------------------------- FMUs
def _fmu_pair(path, **kwargs):
    out = {}
    for core in (False, True):
        try:
            out[core] = simulate(path, core=core, **kwargs)
        except FMUError as exc:
            out[core] = exc
    return out[False], out[True]


@pytest.mark.fmu
@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_thesis_system_bit_identical(built_dir, test_fmus, algorithm):
    # test_fmus first: an FMU loaded in-process puts its bundled copy of pythonfmu on sys.path,
    # and a later FmuBuilder imported from there (a temp dir, removed) writes no binaries
    py, core = _fmu_pair(built_dir / "GyroStabilizer.ssp", parameter_set="default",
                         stop_time=0.5, algorithm=algorithm)
    assert (py.meta["stepping"], core.meta["stepping"]) == ("python", "core")
    _assert_same(py, core)
    assert np.ptp(core["ship.roll"]) > 0 and math.isfinite(core["ship.roll"][-1])


@pytest.mark.fmu
def test_variables_only_a_thinned_recorder_needs_give_the_same_bits(built_dir, test_fmus):
    # Recorded every 7 steps, the unconnected variables are read by the core only at those
    # steps and at each hand-back: the rows (the off-grid last one recorded by Python at the
    # end included), a recorder added in mid-run and the values read then are the Python
    # path's, which reads every variable after every step.
    runs = {}
    for core in (False, True):
        with Execution(built_dir / "GyroStabilizer.ssp", parameter_set="default",
                       stop_time=0.5, core=core) as ex:
            thin = ex.add_observer(Recorder(("*",), every=7))
            ex.initialize()
            ex.step(123)  # off the recorder's grid
            if core:  # the unconnected variables are sampled reads of the core
                assert sum(s.n_sampled > 0 for s in ex._core_plan._slave_structs) == 5  # not wave
            late = ex.add_observer(Recorder(("motor.current", "ship.state.roll"), every=5))
            ex.simulate_until()
        runs[core] = (thin.time.copy(), thin.data.copy(), late.time.copy(), late.data.copy(),
                      ex.meta["stepping"])  # after close(): the recorders' last rows are in
    assert runs[False][4] == "python" and runs[True][4] == "core"
    for a, b in zip(runs[False][:4], runs[True][:4], strict=True):
        np.testing.assert_array_equal(a, b)
    assert len(runs[True][0]) == 500 // 7 + 2 and len(runs[True][2]) == 1 + -(-377 // 5)


def test_failing_fmu_reported_like_python(plant_pd_dir):
    e_py, e_core = _fmu_pair(plant_pd_dir, params={"plant.fail_time": 0.05})
    assert isinstance(e_core, FMUError) and str(e_py) == str(e_core)
    assert (e_core.instance, e_core.function, e_core.time) == ("plant", "fmi2DoStep", 0.05)
    assert e_core.partial_result.meta["stepping"] == "core"
    _assert_same(e_py.partial_result, e_core.partial_result)


@pytest.mark.parametrize("function, status", [("fmi2GetReal", 3), ("fmi2SetReal", 2),
                                              ("fmi2DoStep", 3)])
def test_fmi_status_inside_the_core_reported_like_python(plant_pd_dir, function, status):
    """A status > Warning from a call the core makes (not only from fmi2DoStep) gives the same
    FMUError (instance, function, time, status) as in Python: the plant's function is wrapped
    in a ctypes callback that fails from t = 0.05 s on, used by both paths. (No fmi2Fatal
    case: after Fatal the instance and its library are leaked by design, and this test FMU has
    no shim, so pythonfmu's exit-time use-after-free can abort the test process.)"""
    import ctypes

    errors = {}
    for core in (False, True):
        ex = Execution(plant_pd_dir, stop_time=0.1, core=core)
        ex.initialize()
        plant = ex.slaves[ex._index["plant"]]
        now = [0.0]  # the communication point of the plant's last fmi2DoStep
        real_step = plant._do_step
        step_proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double,
                                      ctypes.c_double, ctypes.c_int)

        def step(c, t, h, f, real_step=real_step, now=now):
            now[0] = t
            if function == "fmi2DoStep" and t >= 0.05 - 1e-12:
                return status
            return real_step(c, t, h, f)
        plant._do_step = step_cb = step_proto(step)
        if function != "fmi2DoStep":
            table = plant._getters if function == "fmi2GetReal" else plant._setters
            fn, vr, n, buf, name = table[0]
            assert name == function
            proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p,
                                     ctypes.c_size_t, ctypes.c_void_p)
            raw = proto(ctypes.cast(fn, ctypes.c_void_p).value)
            wrapped = proto(lambda c, v, k, b, raw=raw, now=now: status if now[0] >= 0.05 - 1e-12
                            else raw(c, v, k, b))
            table[0] = (wrapped, vr, n, buf, name)
        with pytest.raises(FMUError) as info:
            ex.simulate_until()
        errors[core] = (info.value, ex.result())
        del step_cb
        assert ex.meta["stepping"] == ("core" if core else "python")
    (e_py, r_py), (e_core, r_core) = errors[False], errors[True]
    assert str(e_py) == str(e_core) and e_core.function == function
    assert (e_core.instance, e_core.status) == ("plant", status)
    assert e_core.time == e_py.time and 0.049 < e_core.time < 0.051
    assert r_core.steps == r_py.steps and r_core.meta["error"] == r_py.meta["error"]


def test_signal_inside_a_slave_stops_after_that_step_like_python(tmp_path):
    """SIGINT arriving while the core is in C (here: in a slave's step) sets the stop flag;
    the core returns after that step and the run ends with StopRequested there, the rows so
    far in results.csv — the same step and rows as the Python path."""
    import os
    import signal

    from cosim import interrupt

    def run(core):
        def step(s, t, h):
            if abs(t - 0.37) < 1e-9:
                os.kill(os.getpid(), signal.SIGINT)
            s.values["y"] = t + h
        slave = InMemorySlave("s", [real("y", 0, "output")], step=step)
        out = tmp_path / str(core)
        interrupt.reset()
        with interrupt.catch_signals(), pytest.raises(interrupt.StopRequested) as info:
            simulate(in_memory_system([slave], []), slaves={"s": slave}, step_size=0.01,
                     stop_time=50.0, out_dir=out, core=core, flush_interval=10.0)
        interrupt.reset()
        return info.value, out
    (e_py, out_py), (e_core, out_core) = run(False), run(True)
    assert e_core.time == e_py.time == pytest.approx(0.38)
    assert (out_core / "results.csv").read_text() == (out_py / "results.csv").read_text()
    meta = json.loads((out_core / "meta.json").read_text())["meta"]
    assert meta["steps"] == 38 and meta["interrupted"]["signal"] == "SIGINT"


@pytest.mark.fmu
def test_sigint_during_a_long_core_run_of_fmus_stops_promptly(plant_pd_dir, tmp_path):
    """A real SIGINT from another thread while the core steps FMUs (hand-backs only every
    10^9 steps): the run stops at the end of the step in which Python saw the signal, with
    the rows so far written."""
    import os
    import signal
    import threading

    from cosim import interrupt

    interrupt.reset()
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    with interrupt.catch_signals(), pytest.raises(interrupt.StopRequested) as info:
        timer.start()
        simulate(plant_pd_dir, stop_time=1e5, out_dir=tmp_path, core=True,
                 core_max_steps=10**9, flush_interval=1e4)
    interrupt.reset()
    timer.join()
    meta = json.loads((tmp_path / "meta.json").read_text())["meta"]
    steps = meta["steps"]
    # stopped by the flag, long before the results stream's first hand-back (1e4 s)
    first_flush = round(1e4 / meta["step_size"])
    assert meta["stepping"] == "core" and 0 < steps < first_flush / 10
    table = np.loadtxt(tmp_path / "results.csv", delimiter=",", skiprows=1)
    assert table.shape[0] == steps + 1 and table[-1, 0] == pytest.approx(info.value.time)


@pytest.mark.fmu
def test_fatal_from_an_fmu_inside_the_core_reported_like_python(built_dir, test_fmus):
    """fmi2Fatal from the ship's fmi2DoStep (wrapped: Fatal from t = 0.05 s on) inside the
    core: the same FMUError as in Python, and no further call to that instance (its library
    is leaked by design; the shim keeps that safe at exit)."""
    import ctypes

    errors = {}
    for core in (False, True):
        ex = Execution(built_dir / "GyroStabilizer.ssp", parameter_set="default",
                       stop_time=0.1, core=core)
        ex.initialize()
        ship = ex.slaves[ex._index["ship"]]
        real_step = ship._do_step
        proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double,
                                 ctypes.c_double, ctypes.c_int)
        ship._do_step = wrapped = proto(
            lambda c, t, h, f, real_step=real_step: 4 if t >= 0.05 - 1e-12
            else real_step(c, t, h, f))
        with pytest.raises(FMUError) as info:
            ex.simulate_until()
        errors[core] = (info.value, ex.result(), ship._phase)
        del wrapped
    (e_py, r_py, phase_py), (e_core, r_core, phase_core) = errors[False], errors[True]
    assert str(e_py) == str(e_core) and "ship: fmi2DoStep returned Fatal" in str(e_core)
    assert e_core.time == e_py.time and e_core.status == 4
    assert r_core.meta["stepping"] == "core" and r_core.steps == r_py.steps == 50
    assert phase_py == phase_core == "closed"
