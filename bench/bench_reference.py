"""Speed of the monolithic reference (prints figures; goals are checked here, not in tests).

Goals (issue text): the default thesis case (180 s of sea, controller at 1 kHz) in <= 5 s with
the fast engine, and a batch of 100 parameter sets x 180 s vectorised over numpy arrays in
<= 30 s, on this 2-core machine. Each figure is printed as wall time and the process's own
CPU time (the machine is shared; CPU time is the figure that does not depend on the load),
with PASS/FAIL against its goal.

By default the fast single run and the vectorised batch simulate the full 180 s (about 5 s
and 30 s); the oracle and the ``loop`` batch engine are measured on short runs and
extrapolated linearly (their cost per sample interval is constant). ``--quick`` also
extrapolates the two goal figures from short runs (20 s single, 10 s batch).

Usage: python bench/bench_reference.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from gyrostab import parameters, reference


def _timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    """Run ``fn``; return (result, wall time [s], CPU time of this process [s])."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall0, time.process_time() - cpu0


def _verdict(value: float, goal: float) -> str:
    return "PASS" if value <= goal else "FAIL"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true",
                        help="extrapolate the goal figures from short runs")
    args = parser.parse_args()
    sc = parameters.thesis_case("default")
    p = sc.params
    stop = sc.stop_time
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores)")

    # --- goal 1: one run of the default thesis case
    t_fast = 20.0 if args.quick else stop
    for rec in (None, 0.01):
        res, wall, cpu = _timed(
            lambda rec=rec: reference.simulate(p, t_fast, engine="fast", record_step=rec))
        scale = stop / t_fast
        print(f"GOAL 1 fast, 1 run, record every {rec or 0.001:g} s: {t_fast:g} s simulated in "
              f"{wall:.2f} s wall / {cpu:.2f} s CPU -> {wall * scale:.2f} s wall for {stop:g} s "
              f"(goal <= 5 s: {_verdict(wall * scale, 5.0)}); "
              f"{res.stats['n_fallback_steps']:.0f} RK4 fallback steps")

    # --- the oracle, for scale
    t_or = 2.0
    res, wall, _ = _timed(lambda: reference.simulate(p, t_or, engine="oracle"))
    print(f"oracle (DOP853, rtol 1e-10), 1 run: {t_or:g} s simulated in {wall:.2f} s "
          f"({res.stats['n_rhs'] / res.stats['n_intervals']:.1f} RHS calls per 1 ms interval)"
          f" -> {wall * stop / t_or:.0f} s for {stop:g} s")

    # --- goal 2: a batch of 100 parameter sets (LQR roll gain x U(0.8, 1.2), own noise seed)
    n_runs = 100
    rng = np.random.default_rng(1)
    batch = [
        p.with_overrides({"controller.k_roll": float(p.controller.k_roll * f),
                          "sensor.seed": int(i)})
        for i, f in enumerate(rng.uniform(0.8, 1.2, n_runs))
    ]
    keep = ["ship.roll", "motor.precession"]
    t_vec = 10.0 if args.quick else stop
    out, wall, cpu = _timed(lambda: reference.simulate_batch(
        batch, t_vec, record_step=0.01, engine="vectorised", signals=keep))
    scale = stop / t_vec
    print(f"GOAL 2 fast batch (vectorised, 1 process), {n_runs} runs: {t_vec:g} s simulated in "
          f"{wall:.2f} s wall / {cpu:.2f} s CPU -> {wall * scale:.1f} s wall, "
          f"{cpu * scale:.1f} s CPU for {stop:g} s (goal <= 30 s: {_verdict(wall * scale, 30.0)} "
          f"wall, {_verdict(cpu * scale, 30.0)} CPU); "
          f"{out.stats['n_fallback_steps']:.0f} steps with an RK4 fallback")
    t_loop = 3.0
    _, wall, _ = _timed(lambda: reference.simulate_batch(
        batch, t_loop, record_step=0.01, engine="loop", processes=2, signals=keep))
    print(f"fast batch (loop, 2 processes), {n_runs} runs: {t_loop:g} s simulated in "
          f"{wall:.2f} s -> {wall * stop / t_loop:.0f} s for {stop:g} s (for comparison; "
          "includes process start-up)")


if __name__ == "__main__":
    main()
