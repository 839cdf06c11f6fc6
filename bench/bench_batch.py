"""A 1,000-run batch of the fast reference against ONE single fast run (prints only).

    python bench/bench_batch.py [--runs 1000] [--stop-time 180] [--repeat 3] [--processes N]
        [--before SRC [--before-runs 200]]

Goal (issue 20): ``reference.simulate_batch`` of 1,000 runs x 180 s of the default case, each
with its own wave and sensor seed (``wave.seed = sensor.seed = s``, s = 1 ... 1000), recorded
at 10 ms (roll and precession, as the seed statistics keep), in at most 10x the wall time of
ONE ``reference.simulate(p, 180, engine="fast", record_step=0.01)`` of the same case, both
in this process, on this machine, side by side; peak memory at most 4 GiB.

Printed: the single run's wall and CPU time (best of ``--repeat``), the batch's wall and CPU
time (its forked worker processes included), the ratio beside its goal (PASS/FAIL only at the
goal's 1,000 runs x 180 s), the CPU ratio (indicative: less sensitive to a loaded machine than
the wall clock), the peak resident set of this process and of the largest child
(``ru_maxrss``; with ``--before``, that child is the before-measurement's) and the load average
before and after (the machine is shared: ratios are the figures to compare; absolute times
only with the load beside them).

``--before SRC`` first runs the same measurement on another checkout's ``gyrostab`` (its
``src/`` directory, e.g. ``git archive <commit> src | tar -x -C /tmp/before``) in a fresh
interpreter with ``PYTHONPATH=SRC`` (its single run and its batch in that one process), with
``--before-runs`` runs scaled linearly to ``--runs`` (an engine whose cost grows faster than
linearly with the runs is then under-estimated; the line says it was scaled).
"""

from __future__ import annotations

import argparse
import inspect
import os
import resource
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

GOAL_RATIO = 10.0
GOAL_RUNS = 1000
GOAL_STOP_S = 180.0
GOAL_PEAK_GIB = 4.0
SIGNALS = ("ship.roll", "motor.precession")
RECORD_STEP = 0.01


def load_average() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def peak_rss_gib() -> tuple[float, float]:
    """Peak resident set [GiB] of this process and of its largest reaped child (the batch's
    forked workers; Linux reports ru_maxrss in KiB)."""
    return (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
            resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20)


def cpu_time() -> float:
    """CPU time [s] of this process and of its reaped children (the batch's workers)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    """``(fn(), wall time [s], CPU time of this process and its workers [s])``."""
    wall0, cpu0 = time.perf_counter(), cpu_time()
    out = fn()
    return out, time.perf_counter() - wall0, cpu_time() - cpu0


def measure(n_runs: int, stop: float, repeat: int, processes: int | None
            ) -> tuple[float, float, float, float, dict[str, float]]:
    """``(single wall [s], single CPU [s], batch wall [s], batch CPU [s], batch stats)`` of
    this checkout (the single run's best of ``repeat`` of each)."""
    from gyrostab import parameters, reference

    base = parameters.thesis_case("default").params
    simulate = reference.simulate
    # engine= names the fast reference since 0.2; a checkout before it takes method=
    choice = ({"engine": "fast"} if "engine" in inspect.signature(simulate).parameters
              else {"method": "fast"})
    single = single_cpu = float("inf")
    for _ in range(repeat):
        _, wall, cpu = timed(lambda: simulate(base, stop, record_step=RECORD_STEP, **choice))
        single, single_cpu = min(single, wall), min(single_cpu, cpu)
    runs = [base.with_overrides({"wave.seed": s, "sensor.seed": s}) for s in range(1, n_runs + 1)]
    options: dict[str, Any] = {}
    if processes is not None:
        options["processes"] = processes
    res, wall, cpu = timed(lambda: reference.simulate_batch(
        runs, stop, record_step=RECORD_STEP, signals=SIGNALS, engine="vectorised", **options))
    return single, single_cpu, wall, cpu, dict(res.stats)


def report(label: str, single: float, single_cpu: float, wall: float, cpu: float, n_runs: int,
           measured: int, stop: float) -> None:
    scale = n_runs / measured
    ratio = wall * scale / single
    verdict = "PASS" if ratio <= GOAL_RATIO else "FAIL"
    if (n_runs, stop) != (GOAL_RUNS, GOAL_STOP_S):
        verdict = f"not the goal's {GOAL_RUNS} runs x {GOAL_STOP_S:g} s"
    scaled = "" if measured == n_runs else f" (measured on {measured} runs, scaled x{scale:g})"
    print(f"{label}: single fast run {single:.2f} s wall / {single_cpu:.2f} s CPU; batch of "
          f"{n_runs} runs "
          f"{wall * scale:.1f} s wall / {cpu * scale:.1f} s CPU{scaled}")
    print(f"{label}: RATIO batch / single = {ratio:.1f}  (goal <= {GOAL_RATIO:g}: {verdict})",
          flush=True)
    # CPU over CPU: less sensitive to a loaded machine than the wall clock; the batch's CPU
    # is that of all its processes (the goal is on the wall time, with the cores it uses)
    print(f"{label}: CPU ratio batch / single = {cpu * scale / single_cpu:.1f} (indicative)",
          flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--stop-time", type=float, default=180.0)
    parser.add_argument("--repeat", type=int, default=3, help="single runs (best taken)")
    parser.add_argument("--processes", type=int, default=None,
                        help="processes of the batch (default: simulate_batch's)")
    parser.add_argument("--before", default=None, help="another checkout's src/ directory")
    parser.add_argument("--before-runs", type=int, default=200,
                        help="runs of the --before batch (scaled linearly to --runs)")
    parser.add_argument("--label", default="this checkout", help=argparse.SUPPRESS)
    parser.add_argument("--scale-to", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    print(f"start: {load_average()} (2 cores shared)", flush=True)
    if args.before:
        n_before = min(args.before_runs, args.runs)
        env = {**os.environ, "PYTHONPATH": os.path.abspath(args.before)}
        child = [sys.executable, os.path.abspath(__file__), "--runs", str(n_before),
                 "--stop-time", str(args.stop_time), "--repeat", str(args.repeat),
                 "--label", "before", "--scale-to", str(args.runs)]
        lines = subprocess.run(child, env=env, capture_output=True, text=True,
                               check=True).stdout.splitlines()
        print("\n".join(line for line in lines if line.startswith("before")), flush=True)
    stop = args.stop_time
    print(f"default case, {stop:g} s, recorded every {RECORD_STEP:g} s "
          f"({', '.join(SIGNALS)}); own wave and sensor seed per run", flush=True)
    label = "after" if args.before else args.label
    single, single_cpu, wall, cpu, stats = measure(args.runs, stop, args.repeat, args.processes)
    report(label, single, single_cpu, wall, cpu, args.scale_to or args.runs, args.runs, stop)
    extra = ", ".join(f"{k} {v:g}" for k, v in sorted(stats.items()) if k != "wall_time")
    if extra:
        print(f"{label}: batch stats: {extra}")
    own, worker = peak_rss_gib()
    peak = own + worker  # at most: both peaks at once
    print(f"{label}: peak resident set {own:.2f} GiB here + {worker:.2f} GiB in the largest "
          f"worker = {peak:.2f} GiB at most "
          f"(goal <= {GOAL_PEAK_GIB:g}: {'PASS' if peak <= GOAL_PEAK_GIB else 'FAIL'})")
    print(f"{label}: end {load_average()}", flush=True)


if __name__ == "__main__":
    main()
