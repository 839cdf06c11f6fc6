"""Where the time of one ``python -m cosim run`` goes: its phases, both processes (prints,
never asserts).

Each repeat runs the command in a fresh interpreter (``python bench/profile_run.py --inner
...``, which runs ``cosim/__main__.py`` as ``python -m cosim`` does) whose functions at the
phase boundaries are wrapped to write a time stamp (wall clock and the process's CPU time)
when they return; the baseline's child, a fork of the command, inherits the wrappers and
writes its own. The command is timed from here, process start to exit. Printed: each phase's
wall time per repeat and the median, the CPU of each process, the load average before and
after each repeat, and stepping alone (the master with no observer, as
``bench/bench_cosim.py`` figure 3 times it) before and after the repeats.

Usage::

    python bench/profile_run.py [--repeats 3] [--timeline] [-- RUN ARGS ...]

``RUN ARGS`` are ``run``'s (default none: the default case; ``-- build/GyroStabilizer.ssp``
is ``make demo``'s run, ``-- --no-baseline`` the run without its child). Each repeat writes
into a temporary ``--out``.
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (module, attribute[.method], mark): the mark is written when the function returns.
_MARKS = (
    ("cosim.cli.run", "plan_run", "plan"),
    ("cosim.cli.run", "_start_baseline", "fork"),
    ("cosim.execution", "Execution.setup", "setup"),
    ("cosim.execution", "Execution.initialize", "initialize"),
    ("cosim.execution", "Execution.simulate_until", "stepping"),
    ("cosim.cli.baseline", "_baseline_worker", "baseline run"),
    ("cosim.cli.run", "_preload_figures", "preload"),
    ("cosim.cli.baseline", "BaselineJob.result", "baseline received"),
    ("cosim.cli.run", "_figures", "summary"),
    ("cosim.cli.run", "_plots", "plots"),
    ("cosim.cli.run", "_summary_and_plots", "summary and plots"),
    ("cosim.cli.run", "write_summary", "summary.json"),
)


def _inner(marks_path: str, argv: list[str]) -> None:
    """In the measured interpreter: wrap the phase boundaries, then run ``python -m cosim``."""
    import runpy

    import cosim.cli.baseline
    import cosim.cli.run
    import cosim.execution

    modules = {"cosim.cli.run": cosim.cli.run, "cosim.cli.baseline": cosim.cli.baseline,
               "cosim.execution": cosim.execution}
    marks = os.open(marks_path, os.O_WRONLY | os.O_APPEND)

    def mark(label: str) -> None:
        os.write(marks, f"{os.getpid()} {time.time():.6f} {time.process_time():.6f} "
                        f"{label}\n".encode())

    mark("imports")  # the interpreter is up; the command's own imports come next
    for module_name, attribute, label in _MARKS:
        owner: object = modules[module_name]
        *path, name = attribute.split(".")
        for part in path:
            owner = getattr(owner, part)
        function = getattr(owner, name, None)
        if function is None:  # an older checkout: that mark is left out
            continue

        def wrapped(*args, __function=function, __label=label, **kwargs):
            try:
                return __function(*args, **kwargs)
            finally:
                mark(__label)

        setattr(owner, name, functools.wraps(function)(wrapped))
    mark("start")
    sys.argv = [str(ROOT / "cosim" / "__main__.py"), "run", *argv]
    runpy.run_module("cosim", run_name="__main__", alter_sys=True)


def _stepping_alone() -> float:
    """Wall time of ``simulate_until()`` of the default case, no observer (fresh process)."""
    sys.path.insert(0, str(ROOT / "bench"))
    from bench_cosim import measure_stepping_alone

    from cosim.cli import ensure_default_system

    return float(measure_stepping_alone(ensure_default_system())["wall_time"])


def _one(argv: list[str]) -> dict:
    """One measured command: its marks (time from process start [s], pid, CPU [s], label)."""
    out = Path(tempfile.mkdtemp(prefix="profile-run-"))
    marks_path = out / "marks"
    marks_path.touch()
    load = os.getloadavg()[0]
    started = time.time()
    proc = subprocess.run([sys.executable, __file__, "--inner", str(marks_path), "--",
                           *argv, "--out", str(out / "run")], capture_output=True, text=True,
                          cwd=ROOT)
    ended = time.time()
    try:
        if proc.returncode != 0:
            raise SystemExit(f"profile_run: the command failed: "
                             f"{(proc.stderr.strip().splitlines() or ['?'])[-1]}")
        rows = []
        for line in marks_path.read_text().splitlines():
            pid, wall, cpu, label = line.split(" ", 3)
            rows.append((float(wall) - started, int(pid), float(cpu), label))
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return {"rows": rows, "exit": ended - started, "load": (load, os.getloadavg()[0])}


def _phases(run: dict) -> dict[str, float]:
    """Wall time of each phase [s] from the marks of one run."""
    rows = run["rows"]
    parent = rows[0][1]
    at = {}
    for t, pid, cpu, label in rows:
        at[("P" if pid == parent else "C", label)] = (t, cpu)

    def t(who: str, label: str) -> float:
        return at[(who, label)][0]

    phases = {
        "interpreter start-up": t("P", "imports"),
        "imports of the command": t("P", "start") - t("P", "imports"),
        "plan (load, unpack, checks)": t("P", "plan") - t("P", "start"),
        "this process: set-up and initialisation": t("P", "initialize") - t("P", "plan"),
        "this process: stepping": t("P", "stepping") - t("P", "initialize"),
    }
    if ("C", "initialize") in at:
        phases["child: fork to its first step"] = t("C", "initialize") - t("P", "fork")
        phases["child: stepping (the baseline)"] = t("C", "stepping") - t("C", "initialize")
        phases["child: stepping ends before this one's by"] = (t("P", "stepping")
                                                                - t("C", "stepping"))
    phases["after the stepping: the summary and the plots"] = (t("P", "summary and plots")
                                                               - t("P", "stepping"))
    phases["baseline.csv, summary.json, exit"] = run["exit"] - t("P", "summary and plots")
    phases["the whole command"] = run["exit"]
    phases["CPU of this process"] = max(c for _t, pid, c, _l in rows if pid == parent)
    children = [c for _t, pid, c, _l in rows if pid != parent]
    if children:
        phases["CPU of the child"] = max(children)
    return phases


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--inner"]:
        _inner(argv[1], argv[3:])
        return 0
    run_args: list[str] = []
    if "--" in argv:
        run_args = argv[argv.index("--") + 1:]
        argv = argv[:argv.index("--")]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="commands measured (default 3)")
    parser.add_argument("--timeline", action="store_true", help="print every mark as well")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))

    alone = [_stepping_alone()]
    runs = [_one(run_args) for _ in range(args.repeats)]
    alone.append(_stepping_alone())
    print(f"profile_run: python -m cosim run {' '.join(run_args)} ({args.repeats} repeats), "
          f"{os.cpu_count()} CPUs")
    for k, run in enumerate(runs):
        print(f"   repeat {k + 1}: load average {run['load'][0]:.2f} before, "
              f"{run['load'][1]:.2f} after")
        if args.timeline:
            for t, pid, cpu, label in run["rows"]:
                print(f"      {t:7.3f} s  pid {pid}  CPU {cpu:6.3f} s  {label}")
            print(f"      {run['exit']:7.3f} s  exit")
    table = [_phases(run) for run in runs]
    print(f"   {'phase [s]':<48}" + "".join(f"{f'#{k + 1}':>8}" for k in range(len(runs)))
          + f"{'median':>9}")
    for name in table[0]:
        values = [p.get(name, float("nan")) for p in table]
        print(f"   {name:<48}" + "".join(f"{v:8.2f}" for v in values)
              + f"{statistics.median(values):9.2f}")
    mean_alone = statistics.mean(alone)
    whole = statistics.median(p["the whole command"] for p in table)
    print(f"   stepping alone {alone[0]:.2f} s before, {alone[1]:.2f} s after: the command "
          f"{whole / mean_alone:.2f}x (goal <= 1.5x, bench/bench_cosim.py --only run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
