"""Speed of the monolithic reference (prints figures; goals are checked here, not in tests).

Goals (engineer C brief): the default scenario (180 s, controller at 1 kHz) in <= 5 s with
the fast method; a batch of 100 parameter sets x 180 s in <= 30 s on 2 cores. The full
runs take minutes, so by default each figure is measured on a shorter run and extrapolated
linearly (the cost per sample interval is constant); ``--full`` runs the real lengths.

Usage: python bench/bench_reference.py [--full]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gyrostab import parameters, reference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--full", action="store_true", help="simulate the full 180 s")
    args = parser.parse_args()
    sc = parameters.scenario("default")
    p = sc.params
    stop = sc.stop_time

    t_fast = stop if args.full else 60.0
    for rec in (None, 0.01):
        t0 = time.perf_counter()
        reference.simulate(p, t_fast, method="fast", record_step=rec)
        wall = time.perf_counter() - t0
        print(f"fast, 1 run, record every {rec or 0.001:g} s: {t_fast:g} s simulated in "
              f"{wall:.2f} s -> {wall * stop / t_fast:.1f} s for {stop:g} s (goal <= 5 s)")

    t_or = 2.0 if not args.full else stop
    t0 = time.perf_counter()
    res = reference.simulate(p, t_or, method="oracle")
    wall = time.perf_counter() - t0
    print(f"oracle (DOP853, rtol 1e-10), 1 run: {t_or:g} s simulated in {wall:.2f} s "
          f"({res.stats['n_rhs'] / res.stats['n_intervals']:.1f} RHS calls per 1 ms interval)"
          f" -> {wall * stop / t_or:.0f} s for {stop:g} s")

    n_runs = 100
    rng = np.random.default_rng(1)
    batch = [
        p.with_overrides({"controller.k_roll": float(p.controller.k_roll * f),
                          "sensor.seed": int(i)})
        for i, f in enumerate(rng.uniform(0.8, 1.2, n_runs))
    ]
    t_b = stop if args.full else 3.0
    for engine, procs in (("loop", 2), ("vectorised", 1)):
        t0 = time.perf_counter()
        reference.simulate_batch(batch, t_b, record_step=0.01, engine=engine, processes=procs,
                                 signals=["ship.roll", "motor.precession"])
        wall = time.perf_counter() - t0
        print(f"fast batch ({engine}, {procs} process(es)), {n_runs} runs: {t_b:g} s simulated "
              f"in {wall:.2f} s -> {wall * stop / t_b:.0f} s for {stop:g} s (goal <= 30 s)")


if __name__ == "__main__":
    main()
