"""Probe of the report's parallel runs: a stop request while a worker sends its run.

``python report_stop_probe.py N [CASE]`` runs the report's 28 cases in 2 processes, each
case's "run" a 32 MiB array sent back at once (so a worker is nearly always in the middle of
sending one), and requests a stop (SIGINT to itself) when the ``N``-th run has come back.
It prints the number of runs kept (then the failed ones) and exits 0 once
:func:`cosim.studies.report.cases.run_cases` has returned.
Run as a script: the spawned workers import this file as their main module, so they run
the replaced ``_run_case`` too. ``CASE`` names a case whose process dies (``os._exit``)
instead of sending its run; ``N`` = 0 requests no stop.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import numpy as np

import cosim.studies.report.cases as cases


def _large_run(ssp: str, case: cases.Case) -> cases.Run:
    if case.name == os.environ.get("PROBE_DIES"):
        os._exit(9)
    return cases.Run(case, np.zeros(4 << 20), {}, 0.0)  # 32 MiB to send


cases._run_case = _large_run

if __name__ == "__main__":
    from cosim.interrupt import catch_signals

    stop_after = int(sys.argv[1])
    if len(sys.argv) > 2:
        os.environ["PROBE_DIES"] = sys.argv[2]  # the workers inherit it
    kept = []

    def done(run: cases.Run) -> None:
        kept.append(run)
        if len(kept) == stop_after:
            os.kill(os.getpid(), signal.SIGINT)

    with catch_signals():
        runs = cases.run_cases(Path("unused.ssp"), cases.build_cases(False), jobs=2,
                               stream=open(os.devnull, "w"), done=done)
    print(len(runs), *(f"{r.case.name}: {r.error}" for r in runs.values() if r.error),
          sep="\n")
