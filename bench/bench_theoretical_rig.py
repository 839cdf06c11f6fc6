"""Cost of a 180 s run of the theoretical rig relative to the identified rig (fast reference).

The theoretical rig (ship set ``rig_theoretical``: I44 0.86 kg m², B44 = 0, C44 30.9 N m/rad)
rolls undamped before the controller starts, so the gimbal torque drives the motor into its
current limit. The fast engine steps the motor exactly in that clipped regime too; only
the steps on which the regime changes (or the gimbal is in an end stop) fall back to RK4
sub-steps of the full nonlinear right-hand side (``reference.fast._fallback_substeps``). The
goal bounds that cost as a
RATIO against the identified rig (same case otherwise), measured side by side in one process
with interleaved repetitions, best of N, as process CPU time:

* single fast run (:func:`gyrostab.reference.simulate`, ``engine="fast"``): theoretical /
  identified <= ``SINGLE_RATIO_GOAL``;
* vectorised batch of 3 seeds (:func:`gyrostab.reference.simulate_batch`): printed as a
  measured ratio without a goal. The vectorised engine falls back on every step on which ANY
  run needs it, at ~3 ms per step for the whole batch (80 right-hand sides of ~35 ufuncs);
  seeds that saturate at different times add up their fallback steps, so a small batch of
  saturating runs is cheaper with ``engine="loop"`` (the single-run path per run), which is
  also printed.

Absolute times are printed with the load average beside them. Prints, never asserts.

Usage: python bench/bench_theoretical_rig.py [--repeats N] [--case NAME] [--stop-time T]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

from gyrostab import parameters, reference
from gyrostab.reference import fast

SINGLE_RATIO_GOAL = 3.0


def _cpu(fn: Callable[[], Any]) -> tuple[Any, float]:
    cpu0 = time.process_time()
    out = fn()
    return out, time.process_time() - cpu0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=2, help="interleaved repetitions")
    parser.add_argument("--case", default="lqr_1000", help="thesis case (default lqr_1000)")
    parser.add_argument("--stop-time", type=float, default=180.0, help="[s]")
    parser.add_argument("--no-batch", action="store_true", help="single runs only")
    args = parser.parse_args()
    identified = parameters.system(args.case)
    theoretical = identified.replace(ship=parameters.load("ship", "rig_theoretical"))
    rigs = {"identified": identified, "theoretical": theoretical}
    stop = args.stop_time
    substeps = fast._fallback_substeps([identified.motor], identified.controller.sample_period)
    print(f"case {args.case}, {stop:g} s, fallback sub-steps {substeps}; "
          f"load average at start {os.getloadavg()[0]:.2f} (2 cores)")
    best: dict[tuple[str, str], float] = {}
    for rep in range(args.repeats):
        for rig, p in rigs.items():  # alternate the rigs: both see the same load drift
            res, cpu = _cpu(lambda p=p: reference.simulate(p, stop, engine="fast"))
            key = ("single", rig)
            best[key] = min(best.get(key, cpu), cpu)
            print(f"  rep {rep + 1} single {rig:<11} {cpu:7.2f} s CPU  "
                  f"{res.stats['n_fallback_steps']:6.0f} fallback steps  "
                  f"(load {os.getloadavg()[0]:.2f})", flush=True)
            if args.no_batch:
                continue
            batch = [p.with_overrides({"wave.seed": s, "sensor.seed": s}) for s in (1, 2, 3)]
            for kind, engine in (("batch3", "vectorised"), ("loop3", "loop")):
                res_b, cpu_b = _cpu(lambda batch=batch, engine=engine: reference.simulate_batch(
                    batch, stop, engine=engine, signals=("ship.roll", "motor.precession")))
                key = (kind, rig)
                best[key] = min(best.get(key, cpu_b), cpu_b)
                steps = res_b.stats.get("n_fallback_steps")
                print(f"  rep {rep + 1} {kind} {rig:<11} {cpu_b:7.2f} s CPU  "
                      + (f"{steps:6.0f} fallback steps  " if steps is not None else " " * 22)
                      + f"(load {os.getloadavg()[0]:.2f})", flush=True)
    for kind in ("single", "batch3", "loop3"):
        if (kind, "identified") not in best:
            continue
        ratio = best[(kind, "theoretical")] / best[(kind, "identified")]
        verdict = (f" (goal <= {SINGLE_RATIO_GOAL:g}: "
                   f"{'PASS' if ratio <= SINGLE_RATIO_GOAL else 'FAIL'})") if kind == "single" \
            else " (measured, no goal)"
        print(f"{'GOAL ' if kind == 'single' else ''}{kind}: theoretical "
              f"{best[(kind, 'theoretical')]:.2f} s / identified "
              f"{best[(kind, 'identified')]:.2f} s CPU (best of {args.repeats}) = "
              f"{ratio:.2f}{verdict}")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
