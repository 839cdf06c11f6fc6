"""``python -m cosim report`` timed as a whole and by part, beside its goal (prints only).

    python bench/bench_report.py [--full] [--out DIR] [--jobs N]

Goals (issue 20): ``report --quick`` in at most 1 min and the full report in at most 10 min
wall on a 2-core machine. The report runs in this process as the command runs it
(:func:`cosim.cli.main` with ``report`` and the same options), with timers around its parts: the
co-simulations through the FMUs (``run_cases``, ``--jobs`` processes), the seed statistics
(section 9) and the rigid-body section (section 10), both on the fast reference's vectorised
batch; the rest (sections 1-8 and writing) is the whole minus these. Each part prints its wall
time, this process's CPU time (the co-simulations' CPU is spent in their worker processes)
and the load average before and after (the machine is shared: absolute times only with the
load beside them). The report goes to ``--out`` (default a temporary directory, removed).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

GOAL_QUICK_S = 60.0
GOAL_FULL_S = 600.0


def load_average() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def timed(label: str, fn: Callable[..., Any], spent: dict[str, float]) -> Callable[..., Any]:
    """``fn`` printing its wall and CPU time and the load around it (kept in ``spent``)."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        load0 = load_average()
        wall0, cpu0 = time.perf_counter(), time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            wall = time.perf_counter() - wall0
            spent[label] = spent.get(label, 0.0) + wall
            print(f"  {label}: {wall:.1f} s wall, {time.process_time() - cpu0:.1f} s CPU of "
                  f"this process (load average {load0} -> {load_average()})", flush=True)

    return wrapper


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--full", action="store_true", help="the full report (default --quick)")
    parser.add_argument("--out", type=Path, default=None, help="report directory (kept)")
    parser.add_argument("--jobs", type=int, default=None, help="report's --jobs")
    args = parser.parse_args()
    import cosim.cli
    import cosim.studies.report as report

    spent: dict[str, float] = {}
    report.run_cases = timed("co-simulations (FMUs)", report.run_cases, spent)
    report.section_seeds = timed("section 9, seed statistics (batch)", report.section_seeds,
                                 spent)
    report.section_rigid_body = timed("section 10, rigid-body gimbal (batch)",
                                      report.section_rigid_body, spent)
    goal = GOAL_FULL_S if args.full else GOAL_QUICK_S
    name = "report" if args.full else "report --quick"
    with tempfile.TemporaryDirectory(prefix="bench_report_") as scratch:
        out = args.out if args.out is not None else Path(scratch) / "report"
        argv = ["--out", str(out)] + ([] if args.full else ["--quick"])
        if args.jobs is not None:
            argv += ["--jobs", str(args.jobs)]
        print(f"{name}: start, load average {load_average()} ({os.cpu_count()} cores)",
              flush=True)
        wall0, cpu0 = time.perf_counter(), time.process_time()
        status = cosim.cli.main(["report", *argv])
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    rest = wall - sum(spent.values())
    print(f"  the rest (sections 1-8, FMU build if stale, writing): {rest:.1f} s wall; "
          f"this process's CPU in all: {cpu:.1f} s")
    verdict = "PASS" if status == 0 and wall <= goal else "FAIL"
    print(f"{name}: {wall:.1f} s wall (goal <= {goal:g} s: {verdict}), exit status {status}, "
          f"end load average {load_average()}", flush=True)
    return 0 if status == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
