"""Benchmark: a sweep on a dask LocalCluster of 2 workers against 1 worker (goal >= 1.8x).

Two paths, each the same tasks on a cluster of one worker and on a cluster of two:

* **FMU path** — ``cosim.studies.sweep.run_sweep`` of ``--runs`` seeds of the thesis default
  case, each task a co-simulation through the FMUs and its undamped baseline
  (``--stop-time`` s each);
* **batch path** — ``run_sweep(..., fast=True)`` of ``--batch-runs`` seeds (``--batch-stop-time``
  s each, with their baselines): the sweep cuts them into tasks of one
  ``gyrostab.reference.simulate_batch(..., engine="vectorised")`` each, of at most 64 points
  (the same tasks for 1 and 2 workers when ``--batch-runs`` is a multiple of 128).

Tasks are sized so that start-up does not dominate, and start-up is not timed: each cluster is
started and warmed first (every worker imports the modules and, on the FMU path, runs one
short task, a 2 s point with its baseline, which unpacks the SSP, loads the FMUs and imports
the summary's numerics once per process), then the tasks are
timed from submission to the last result. Workers are single-threaded and their BLAS too
(``cosim.studies.dask_client`` sets ``OPENBLAS_NUM_THREADS`` = ``OMP_NUM_THREADS`` =
``MKL_NUM_THREADS`` = 1 before the workers start; each worker reports what it has).

Measurements alternate (1 worker, 2 workers, 1, 2, ... ``--repeats`` times) so that a change of
load hits both alike; each speed-up is the 1-worker time over the 2-worker time of one pair,
the median is printed beside the goal with the load average at every measurement. Two workers
can be twice as fast only with both cores free: on a machine shared with other work (load
average above ~0.5) the figure is lower, and says so. Last, the machine's own ceiling is
measured the same way outside dask (:func:`machine_ceiling`: an interpreter-bound loop, and
one FMU-path co-simulation, in one process against two at once in two), so the sweeps'
speed-ups can be read against what two cores of this machine give at all.

Usage::

    .venv/bin/python bench/bench_sweep.py [--path fmu|batch|both] [--repeats 3]
        [--runs 8] [--stop-time 30] [--batch-runs 128] [--batch-stop-time 120]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

GOAL = 1.8  # wall time of 1 worker / wall time of 2 workers, same tasks
PARAMETER_SET = "lqr_1000"  # the thesis default case


def _load() -> float:
    return os.getloadavg()[0]


def _worker_report() -> dict[str, Any]:
    """In a worker: its BLAS thread settings and the threads its process runs."""
    import numpy as np

    a = np.ones((300, 300))
    _ = a @ a  # OpenBLAS starts its threads, if it may, at the first product
    with open("/proc/self/status") as handle:
        threads = next(int(line.split()[1]) for line in handle if line.startswith("Threads:"))
    return {"pid": os.getpid(), "threads": threads,
            **{k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                               "MKL_NUM_THREADS")}}


def _warm_fmu(ssp: str) -> int:
    """In a worker: one whole task of a short run (a 2 s point with its baseline, summarised):
    the SSP unpacked, the FMUs loaded and the summary's numerics imported once per process.

    A 0.1 s co-simulation alone left the first timed task ~1.5 s of CPU time dearer than the
    others (the baseline's parameters, the summary's imports): paid once by one worker and
    once by each of two, it took ~0.2 off the speed-up."""
    from cosim.studies import sweep

    grid = sweep.normalise_grid({"base_set": PARAMETER_SET, "stop_time": 2.0, "baseline": True,
                                 "grid": {"seed": [0]}})
    row = sweep.run_point(sweep.expand_grid(grid)[0], ssp, False)
    if row.get("status") != "ok":
        raise RuntimeError(f"warm-up run failed: {row.get('error')}")
    return os.getpid()


def _warm_batch() -> int:
    """In a worker: import the reference and run a tiny batch (its caches are made once)."""
    _batch_task([1, 2], 0.5)
    return os.getpid()


def _batch_task(seeds: list[int], stop_time: float) -> float:
    """In a worker: one vectorised batch of runs of the thesis default case, one wave and
    sensor seed each (the warm-up); returns the mean roll RMS [rad]."""
    import numpy as np

    from gyrostab import parameters, reference

    case = parameters.thesis_case(PARAMETER_SET)
    runs = [case.params.with_overrides({"wave.seed": s, "sensor.seed": s}) for s in seeds]
    batch = reference.simulate_batch(runs, stop_time, engine="vectorised",
                                     signals=("ship.roll",))
    return float(np.sqrt(np.mean(batch.signals["ship.roll"] ** 2)))


def _each_worker(client: Any, fn: Any, *args: Any) -> list[Any]:
    """``fn(*args)`` once on every worker of the client's cluster."""
    workers = list(client.scheduler_info()["workers"])
    futures = [client.submit(fn, *args, workers=[w], pure=False, allow_other_workers=False)
               for w in workers]
    return client.gather(futures)


def measure(path: str, workers: int, args: argparse.Namespace, ssp: str | None) -> dict:
    """Start and warm a cluster of ``workers``, then time the path's tasks on it."""
    from cosim.studies import sweep
    from cosim.studies.dask_client import dask_client

    with dask_client(workers) as client:
        client.wait_for_workers(workers)
        reports = _each_worker(client, _worker_report)
        if path == "fmu":
            _each_worker(client, _warm_fmu, ssp)
        else:
            _each_worker(client, _warm_batch)
        load = _load()
        address = client.scheduler.address
        started = time.perf_counter()
        fast = path == "batch"
        runs, stop = (args.batch_runs, args.batch_stop_time) if fast else (args.runs,
                                                                           args.stop_time)
        grid = sweep.normalise_grid({
            "base_set": PARAMETER_SET, "stop_time": stop, "baseline": True,
            "grid": {"seed": list(range(1, runs + 1))}})
        with tempfile.TemporaryDirectory() as tmp:
            rows = sweep.run_sweep(sweep.expand_grid(grid), Path(tmp) / "sweep.csv",
                                   ssp=ssp, fast=fast, workers=workers, scheduler=address,
                                   stream=open(os.devnull, "w"))
        wall = time.perf_counter() - started
        failed = [r.get("error") for r in rows if r.get("status") != "ok"]
        if failed:
            raise RuntimeError(f"sweep run failed: {failed[0]}")
        task_time = float("nan") if fast else sum(
            float(r["wall_time"]) + float(r["baseline_wall_time"] or 0.0) for r in rows)
    return {"wall": wall, "load": load, "load_after": _load(), "task_time": task_time,
            "workers": reports}


def _spin(n: int) -> float:
    """In a process: an interpreter-bound loop of ``n`` additions; its wall time [s]."""
    started = time.perf_counter()
    total = 0
    for i in range(n):
        total += i
    return time.perf_counter() - started


def _cosim(ssp: str, stop_time: float) -> float:
    """In a process: one co-simulation of the FMU path's task (no baseline); its wall [s]."""
    from cosim.run import simulate

    started = time.perf_counter()
    simulate(ssp, parameter_set=PARAMETER_SET, stop_time=stop_time, record=("ship.roll",))
    return time.perf_counter() - started


def machine_ceiling(repeats: int, ssp: str | None, stop_time: float,
                    n: int = 20_000_000) -> None:
    """The machine's own 2-process speed-ups, outside dask: the same work once in one process,
    then twice at once in two (two fresh ``spawn`` processes, alternated ``repeats`` times);
    each figure the median of (2 x one's time) / (the slower of the pair's). The work is an
    interpreter-bound loop, and (with ``ssp``) one co-simulation of the FMU path's tasks.

    Two cores rarely give two single cores' speed (shared caches, a lower clock with both
    busy): this is what two workers can reach at best, measured side by side."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    works: list[tuple[str, Any, tuple[Any, ...]]] = [("an interpreter-bound loop", _spin, (n,))]
    if ssp is not None:
        works.append((f"a {stop_time:g} s co-simulation through the FMUs", _cosim,
                      (ssp, stop_time)))
    with context.Pool(2) as pool:
        pool.map(_spin, [1000, 1000])  # both processes started
        if ssp is not None:
            pool.starmap(_cosim, [(ssp, 0.1), (ssp, 0.1)], chunksize=1)  # FMUs loaded in both
        for label, fn, args in works:
            ratios = []
            for _ in range(repeats):
                one = pool.apply(fn, args)
                pair = max(pool.starmap(fn, [args, args], chunksize=1))
                ratios.append(2 * one / pair)
            print(f"\nmachine ceiling: {label}, two processes at once "
                  f"{statistics.median(ratios):.2f}x one "
                  f"[{', '.join(f'{r:.2f}' for r in ratios)}] (load average now {_load():.2f})")


def run_path(path: str, args: argparse.Namespace, ssp: str | None) -> float:
    """Alternate 1 and 2 workers ``--repeats`` times; print and return the median speed-up."""
    if path == "fmu":
        what = (f"{args.runs} co-simulations through the FMUs (+ baseline) of {args.stop_time:g}"
                f" s, one task each")
    else:
        what = (f"{args.batch_runs} runs of {args.batch_stop_time:g} s (+ baseline) through the "
                f"vectorised batch, tasks of one batch each (run_sweep(fast=True))")
    print(f"\n{path} path: {what}")
    ratios = []
    for repeat in range(args.repeats):
        pair = {}
        for workers in (1, 2):
            pair[workers] = m = measure(path, workers, args, ssp)
            blas = sorted({(r["OPENBLAS_NUM_THREADS"], r["OMP_NUM_THREADS"],
                            r["MKL_NUM_THREADS"]) for r in m["workers"]})
            threads = ", ".join(str(r["threads"]) for r in m["workers"])
            summed = "" if m["task_time"] != m["task_time"] else (
                f", {m['task_time']:.1f} s summed run time")
            print(f"  [{repeat + 1}] {workers} worker(s): {m['wall']:7.2f} s wall{summed}; "
                  f"load {m['load']:.2f} -> {m['load_after']:.2f}; worker BLAS threads "
                  f"(OPENBLAS, OMP, MKL) {blas}, threads per worker {threads}")
        ratios.append(pair[1]["wall"] / pair[2]["wall"])
    ratio = statistics.median(ratios)
    verdict = "meets" if ratio >= GOAL else "MISSES"
    print(f"  speed-up 2 vs 1 worker: {ratio:.2f}x [{', '.join(f'{r:.2f}' for r in ratios)}] "
          f"(goal >= {GOAL:g}x: {verdict} goal; load average now {_load():.2f})")
    return ratio


def main(argv: list[str] | None = None) -> int:
    """Print the 1-worker and 2-worker wall times and the speed-up of each path."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--path", choices=("fmu", "batch", "both"), default="both")
    parser.add_argument("--repeats", type=int, default=3, help="alternations (default 3)")
    parser.add_argument("--runs", type=int, default=8, help="FMU path: runs (default 8)")
    parser.add_argument("--stop-time", type=float, default=30.0,
                        help="FMU path: run length [s] (default 30)")
    parser.add_argument("--batch-runs", type=int, default=128,
                        help="batch path: runs (default 128)")
    parser.add_argument("--batch-stop-time", type=float, default=120.0,
                        help="batch path: run length [s] (default 120)")
    args = parser.parse_args(argv)
    # the scheduler's HTTP server takes another port when 8787 is in use: not this figure's
    warnings.filterwarnings("ignore", message="Port 8787 is already in use")
    ssp = None
    if args.path in ("fmu", "both"):
        from cosim.cli import ensure_default_system

        ssp = str(Path(ensure_default_system()).resolve())
    print(f"bench_sweep: LocalCluster of 1 and 2 single-threaded workers, {os.cpu_count()} "
          f"CPUs, load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    for path in ("fmu", "batch") if args.path == "both" else (args.path,):
        run_path(path, args, ssp)
    machine_ceiling(max(5, args.repeats), ssp, args.stop_time)
    return 0


if __name__ == "__main__":
    sys.exit(main())
