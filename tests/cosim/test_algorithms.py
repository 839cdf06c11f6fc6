"""Algorithm semantics with in-memory slaves (no FMUs): delays, order, decimation grid,
initialisation fixed point, iterative coupling with rollback."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from fakes import FeedthroughGain, adder, clock, gain, lag

import cosim
from cosim import ConvergenceWarning, Execution, in_memory_system, simulate
from cosim.schedule import Schedule, decimation_factors, gauss_seidel_order


def chain(n: int):
    slaves = [adder(f"a{i}") for i in range(n)]
    conns = [(f"a{i}.y", f"a{i + 1}.u") for i in range(n - 1)]
    return slaves, in_memory_system(slaves, conns)


def run(system, slaves, **kw):
    kw.setdefault("step_size", 0.1)
    kw.setdefault("stop_time", 1.0)
    return simulate(system, slaves={s.name: s for s in slaves}, **kw)


def test_jacobi_chain_one_step_delay_per_link():
    slaves, system = chain(4)
    r = run(system, slaves, stop_time=0.6)
    # a_i.y(t_k) = min(k, i + 1): the value crosses one link per step (exact integers)
    for i in range(4):
        expected = np.minimum(np.arange(7), i + 1).astype(float)
        np.testing.assert_array_equal(r[f"a{i}.y"], expected)


def test_gauss_seidel_forward_chain_has_no_delay():
    slaves, system = chain(4)
    r = run(system, slaves, stop_time=0.3, algorithm="gauss-seidel")
    assert r.meta["order"] == ["a0", "a1", "a2", "a3"]
    for i in range(4):
        np.testing.assert_array_equal(r[f"a{i}.y"][1:], np.full(3, i + 1.0))


def test_gauss_seidel_reverse_order_equals_jacobi():
    slaves, system = chain(3)
    r = run(system, slaves, stop_time=0.5, algorithm="gauss-seidel", order=["a2", "a1", "a0"])
    slaves2, system2 = chain(3)
    j = run(system2, slaves2, stop_time=0.5)
    np.testing.assert_array_equal(r.data, j.data)


def test_gauss_seidel_order_is_topological_and_deterministic():
    slaves = [adder(n) for n in ("c", "a", "d", "b")]
    system = in_memory_system(slaves, [("a.y", "b.u"), ("b.y", "c.u"), ("c.y", "d.u")])
    comps = list(system.components.values())
    assert gauss_seidel_order(comps, system.connections) == ["a", "b", "c", "d"]


def test_gauss_seidel_cycle_cut_prefers_consumer_without_feedthrough():
    # loop p -> q -> p; q's output does not depend on its input (a state), p's does:
    # p must be stepped after q, i.e. the cycle is cut at q's input.
    slaves = [adder("p"), adder("q")]
    system = in_memory_system(slaves, [("p.y", "q.u"), ("q.y", "p.u")],
                              feedthrough={"p": {"y": ["u"]}, "q": {"y": []}})
    assert gauss_seidel_order(list(system.components.values()), system.connections) == ["q", "p"]
    # without information, declaration order decides
    system2 = in_memory_system(slaves, [("p.y", "q.u"), ("q.y", "p.u")])
    assert gauss_seidel_order(list(system2.components.values()), system2.connections) == [
        "p", "q"]


def test_time_grid_is_exact_integer_multiples():
    h = 0.001
    slaves = [adder("a")]
    r = run(in_memory_system(slaves, []), slaves, step_size=h, stop_time=1.0, start_time=0.3)
    # t_n = t0 + n*h computed from the integer n: bit-identical to this expression
    np.testing.assert_array_equal(r.time, 0.3 + np.arange(701) * h)
    assert r.steps == 700


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel", "iterative"])
def test_decimated_slave_steps_on_its_grid_with_its_step(algorithm):
    h = 0.01
    fast, slow = adder("fast"), clock("slow")
    system = in_memory_system([fast, slow], [("slow.y", "fast.u")],
                              step_size_hints={"slow": 3 * h})
    run(system, [fast, slow], step_size=h, stop_time=0.12, algorithm=algorithm)
    # (iterative: the step log lives in the slave state, so rolled-back attempts vanish)
    steps = slow.extra_state["steps"]
    assert [t for t, _ in steps] == [0.0 + (3 * k) * h for k in range(4)]
    assert all(s == 3 * h for _, s in steps)
    fast_steps = sum(1 for c, _ in fast.calls if c == "do_step")
    # the call log is not part of the state: iterative retries count extra attempts
    assert fast_steps == 12 if algorithm != "iterative" else fast_steps >= 12


@pytest.mark.parametrize("visibility", ["end", "start"])
def test_decimated_output_visibility(visibility):
    h = 0.5
    fast, slow = adder("fast", 0.0), clock("slow")
    system = in_memory_system([fast, slow], [("slow.y", "fast.u")],
                              step_size_hints={"slow": 3 * h})
    r = run(system, [fast, slow], step_size=h, stop_time=3.0, visibility=visibility)
    if visibility == "end":  # libcosim: new value seen from the end of the slow step on
        expected = [0, 0, 0, 1.5, 1.5, 1.5, 3.0]
    else:  # ecos: the value at the end of the slow step is seen from its first base step
        expected = [0, 1.5, 1.5, 1.5, 3.0, 3.0, 3.0]
    np.testing.assert_array_equal(r["slow.y"], expected)


def test_non_multiple_step_size_hint_is_rejected_naming_the_instance():
    with pytest.raises(ValueError, match="slow: step size hint 0.025 s is not an integer"):
        decimation_factors(0.01, {"fast": None, "slow": 0.025})
    with pytest.raises(ValueError, match="slow"):
        decimation_factors(0.01, {"slow": 0.005})


def test_schedule_period_and_tables():
    sched = Schedule([1, 2, 3])
    assert sched.period == 6
    assert sched.at(0) == ([0, 1, 2], [0])
    assert sched.at(5) == ([0], [0, 1, 2])
    assert sched.at(6) == sched.at(0)


def test_initialisation_converges_to_the_algebraic_fixed_point():
    # a = 0.5 b + 1, b = 0.5 a  ->  a = 4/3, b = 2/3 ; Jacobi passes contract the error by
    # 0.5 per pass
    a, b = FeedthroughGain("a", 0.5, 1.0), FeedthroughGain("b", 0.5)
    system = in_memory_system([a, b], [("a.y", "b.u"), ("b.y", "a.u")])
    with Execution(system, slaves={"a": a, "b": b}, step_size=0.1,
                   init_tolerance=1e-12) as ex:
        ex.initialize()
        assert ex.meta["init_converged"]
        assert ex.meta["init_residual"] <= 1e-12
        # 0.5**k < 1e-12 needs k ~ 40 passes (+-3 for the scaling max(1, |u|))
        assert 37 <= ex.meta["init_iterations"] <= 45
        # tolerance 1e-11: the fixed point iteration stops at a change <= 1e-12
        assert ex.get("a.y") == pytest.approx(4 / 3, abs=1e-11)
        assert ex.get("b.y") == pytest.approx(2 / 3, abs=1e-11)


def test_initialisation_divergence_is_reported():
    a, b = FeedthroughGain("a", 2.0, 1.0), FeedthroughGain("b", 2.0)
    system = in_memory_system([a, b], [("a.y", "b.u"), ("b.y", "a.u")])
    with pytest.warns(ConvergenceWarning, match="initialisation did not converge"):
        r = run(system, [a, b], stop_time=0.2, init_max_iterations=10)
    assert r.meta["init_converged"] is False
    assert r.meta["init_iterations"] == 10
    a, b = FeedthroughGain("a", 2.0, 1.0), FeedthroughGain("b", 2.0)
    with pytest.raises(RuntimeError, match="did not converge"):
        run(system, [a, b], stop_time=0.2, init_max_iterations=10, strict_init=True)
    assert a.closed and b.closed


def loop(k=2.0, rate=1.0, x0=1.0):
    a, b = lag("a", rate, x0), gain("b", -k)
    system = in_memory_system([a, b], [("a.y", "b.u"), ("b.y", "a.u")])
    return [a, b], system


def test_iterative_coupling_converges_to_the_implicit_solution():
    h, k, rate, x0 = 0.1, 2.0, 1.0, 1.0
    slaves, system = loop(k, rate, x0)
    r = run(system, slaves, step_size=h, stop_time=2.0, algorithm="iterative",
            tolerance=1e-13, max_iterations=50)
    phi = math.exp(-rate * h)
    gamma = (1 - phi) / rate
    # implicit coupling: y_{n+1} = phi*y_n + gamma*u_n with u_n = -k*y_{n+1}
    expected = x0 * (phi / (1 + gamma * k)) ** np.arange(21)
    # iteration stops at a relative input change <= 1e-13; contraction k*gamma = 0.19
    np.testing.assert_allclose(r["a.y"], expected, rtol=1e-11, atol=1e-14)
    it = r.meta["iterations"]
    assert it["unconverged_steps"] == 0
    assert it["iterations"] > 20 * 2  # every step needed several attempts
    # Jacobi on the same loop differs at the 1e-2 level (shows the test can fail)
    slaves2, system2 = loop(k, rate, x0)
    j = run(system2, slaves2, step_size=h, stop_time=2.0)
    assert np.max(np.abs(j["a.y"] - expected)) > 1e-3


def test_iterative_cap_is_counted_and_warned():
    slaves, system = loop(k=30.0)  # k*gamma = 2.85 > 1: the fixed point iteration diverges
    with pytest.warns(ConvergenceWarning, match="iterative coupling did not converge"):
        r = run(system, slaves, step_size=0.1, stop_time=0.3, algorithm="iterative",
                max_iterations=5)
    assert r.meta["iterations"]["unconverged_steps"] == 3
    assert r.meta["iterations"]["max_iterations_per_step"] == 5


def test_iterative_needs_state_support():
    slaves, system = loop()
    slaves[1].can_get_and_set_state = False
    with pytest.raises(ValueError, match="cannot save their state: b"):
        run(system, slaves, algorithm="iterative")
    assert all(s.closed for s in slaves)


def test_unknown_algorithm():
    slaves, system = chain(2)
    with pytest.raises(ValueError, match="unknown algorithm 'newton'"):
        Execution(system, slaves={s.name: s for s in slaves}, step_size=0.1,
                  algorithm="newton")


def test_stepwise_execution_and_time():
    slaves, system = chain(2)
    with Execution(system, slaves={s.name: s for s in slaves}, step_size=0.25) as ex:
        rec = ex.add_observer(cosim.Recorder(["a1.y"]))
        ex.initialize()
        ex.step(3)
        assert ex.step_count == 3 and ex.current_time == 0.75
        ex.simulate_until(2.0)
        assert ex.step_count == 8
        np.testing.assert_array_equal(rec["a1.y"], [0, 1, 2, 2, 2, 2, 2, 2, 2])
    assert all(s.closed for s in slaves)


def test_no_warning_on_clean_run():
    slaves, system = chain(2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run(system, slaves)
