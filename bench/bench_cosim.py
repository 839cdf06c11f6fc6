"""Speed of the co-simulation master on the thesis system at h = 1 ms (prints, never asserts).

Two figures, each against its goal:

1. **Master overhead per step against the raw FMI-call floor, measured in the same run.**
   Two executions of the same system are set up side by side (same parameter set, same
   recorder, so the same exchange plan):

   * the *master* is stepped with :meth:`cosim.Execution.step` (algorithm, exchange copies,
     status checks, observers);
   * the *floor* is the bare sequence of FMI calls the master makes per step — for every
     instance ``fmi2SetReal`` (its connected inputs), ``fmi2DoStep``, ``fmi2GetReal`` (its
     connected / recorded outputs) — issued straight through fmpy's low-level ctypes
     functions on the second execution's instances, with the same value-reference arrays
     and buffers, and no master logic at all (no copies, no status checks).

   Blocks of N steps alternate (master, floor, master, ...) so that a change of machine load
   hits both alike; the figure is the median over the blocks (wall clock, and CPU time as a
   cross-check on a shared machine). Goal: overhead ≤ 1.15× floor.
   A per-instance breakdown of the floor shows which FMU the time goes to.

2. **Wall time and real-time factor of the 180 s default thesis case** (``python -m cosim run``
   equivalent: ``cosim.simulate(ssp, parameter_set="default")``, every signal recorded), in a
   fresh interpreter. Goal: ≥ 25× real time.

3. **What a user waits for: the whole ``python -m cosim run`` against stepping alone**, each
   in a fresh interpreter, alternated (stepping, ``cosim run``, stepping, ``make demo``'s run,
   ... ``--repeats`` times) so that a change of load hits both alike. *Stepping alone* is the
   master with no observer: ``Execution(ssp, parameter_set="default")``, set up and
   initialised, then ``simulate_until()`` timed. The commands are timed from outside (process
   start to exit): the default ``python -m cosim run`` (recording, the baseline, the CSV, the
   summary, the plots) and ``make demo``'s ``python -m cosim run build/GyroStabilizer.ssp``,
   both into a temporary ``--out``. Each command's ratio is taken against the mean of the
   stepping runs just before and after it; the median over the repeats is printed beside its
   goal (<= 1.5x), with the load average at each measurement and the CSV size. The ratio needs
   a second free core (the baseline runs beside the damped run in a child process): on a
   loaded machine it is higher.

Usage::

    python bench/bench_cosim.py [--ssp build/GyroStabilizer.ssp] [--steps 1000]
                                [--blocks 7] [--record '*'] [--skip-full] [--stop-time 180]
                                [--only {master,full,run}] [--repeats 2]

Without ``--ssp`` the project's ``build/GyroStabilizer.ssp`` is used (built if missing or stale).
The machine's load average is printed with the figures: on a shared machine they vary.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OVERHEAD_GOAL = 1.15  # master time per step / raw FMI-call floor per step
REAL_TIME_GOAL = 25.0  # simulated time / wall time of the 180 s default thesis case
RUN_OVERHEAD_GOAL = 1.5  # wall time of `python -m cosim run` / stepping alone
STEP_SIZE = 1e-3  # [s], the thesis's Simulink step and the SSP's base step
PARAMETER_SET = "default"


def _call_plan(execution) -> list[tuple]:
    """Per instance: (name, component, setters, do_step, getters) as the master binds them."""
    plan = []
    for slave in execution.slaves:
        plan.append((slave.name, slave._c, tuple(slave._setters), slave._do_step,
                     tuple(slave._getters)))
    return plan


def raw_floor(plan: list[tuple], first_step: int, n_steps: int, t0: float, h: float) -> float:
    """Issue the master's per-step FMI calls for ``n_steps`` steps; return the wall time [s].

    Statuses are ignored on purpose (the floor has no master logic); the instances are
    healthy, which the caller checks afterwards.
    """
    started = time.perf_counter()
    for n in range(first_step, first_step + n_steps):
        t = t0 + n * h
        for _name, c, setters, do_step, getters in plan:
            for fn, vr, count, buf, _fname in setters:
                fn(c, vr, count, buf)
            do_step(c, t, h, 1)
            for fn, vr, count, buf, _fname in getters:
                fn(c, vr, count, buf)
    return time.perf_counter() - started


def floor_breakdown(plan: list[tuple], first_step: int, n_steps: int, t0: float,
                    h: float) -> dict[str, float]:
    """Floor CPU time per instance [s per step], each instance stepped alone for ``n_steps``.

    CPU time (:func:`time.process_time`), not wall time: on a shared machine it is the
    figure that does not depend on what else runs.
    """
    out = {}
    for name, c, setters, do_step, getters in plan:
        started = time.process_time()
        for n in range(first_step, first_step + n_steps):
            for fn, vr, count, buf, _fname in setters:
                fn(c, vr, count, buf)
            do_step(c, t0 + n * h, h, 1)
            for fn, vr, count, buf, _fname in getters:
                fn(c, vr, count, buf)
        out[name] = (time.process_time() - started) / n_steps
    return out


def measure_overhead(ssp: Path, steps: int, blocks: int, record: tuple[str, ...]) -> dict:
    """Alternate master and floor blocks on two side-by-side executions (see module doc)."""
    from cosim.execution import Execution
    from cosim.observers import Recorder

    master = Execution(ssp, parameter_set=PARAMETER_SET, step_size=STEP_SIZE)
    floor = Execution(ssp, parameter_set=PARAMETER_SET, step_size=STEP_SIZE)
    try:
        for ex in (master, floor):
            if record:
                ex.add_observer(Recorder(record))
            ex.setup()  # both sets of instances alive side by side
        master.initialize()
        floor.initialize()
        plan = _call_plan(floor)
        t0, h = floor.start_time, floor.step_size
        warm = max(50, steps // 5)
        master.step(warm)
        next_floor_step = floor.step_count
        raw_floor(plan, next_floor_step, warm, t0, h)
        next_floor_step += warm
        master_times, floor_times, master_cpu, floor_cpu = [], [], [], []
        for _ in range(blocks):
            started, cpu = time.perf_counter(), time.process_time()
            master.step(steps)
            master_times.append((time.perf_counter() - started) / steps)
            master_cpu.append((time.process_time() - cpu) / steps)
            cpu = time.process_time()
            floor_times.append(raw_floor(plan, next_floor_step, steps, t0, h) / steps)
            floor_cpu.append((time.process_time() - cpu) / steps)
            next_floor_step += steps
        breakdown = floor_breakdown(plan, next_floor_step, max(50, steps // 5), t0, h)
        finite = all(v == v for v in (master.get("ship.roll"),))  # NaN check of the master
        calls = sum(len(s) + 1 + len(g) for _n, _c, s, _d, g in plan)
    finally:
        master.close()
        floor.close()
    master_step = statistics.median(master_times)
    floor_step = statistics.median(floor_times)
    return {
        "master_us_per_step": 1e6 * master_step,
        "floor_us_per_step": 1e6 * floor_step,
        "ratio": master_step / floor_step,
        "cpu_ratio": statistics.median(master_cpu) / statistics.median(floor_cpu),
        "master_cpu_us_per_step": 1e6 * statistics.median(master_cpu),
        "floor_cpu_us_per_step": 1e6 * statistics.median(floor_cpu),
        "master_us_spread": [1e6 * min(master_times), 1e6 * max(master_times)],
        "floor_us_spread": [1e6 * min(floor_times), 1e6 * max(floor_times)],
        "fmi_calls_per_step": calls,
        "breakdown_us_per_step": {k: 1e6 * v for k, v in breakdown.items()},
        "state_finite": finite,
    }


_FULL_RUN = """
import json, sys, time
from cosim.run import simulate
started, cpu_started = time.perf_counter(), time.process_time()
r = simulate(sys.argv[1], parameter_set=sys.argv[2], stop_time=float(sys.argv[3]))
print(json.dumps({"wall_time": time.perf_counter() - started,
                  "cpu_time": time.process_time() - cpu_started,
                  "run_time": r.meta.get("run_time"), "steps": r.steps,
                  "simulated": float(r.time[-1] - r.time[0]), "columns": len(r.names)}))
"""


def measure_full_run(ssp: Path, stop_time: float) -> dict:
    """The default thesis case in a fresh interpreter; wall time and real-time factor."""
    proc = subprocess.run([sys.executable, "-c", _FULL_RUN, str(ssp), PARAMETER_SET,
                           str(stop_time)], capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1]}
    figures = json.loads(proc.stdout.strip().splitlines()[-1])
    figures["real_time_factor"] = figures["simulated"] / figures["wall_time"]
    figures["cpu_real_time_factor"] = figures["simulated"] / figures["cpu_time"]
    if figures.get("run_time"):
        figures["stepping_real_time_factor"] = figures["simulated"] / figures["run_time"]
    return figures


_STEPPING_ALONE = """
import json, sys, time
from cosim.execution import Execution
ex = Execution(sys.argv[1], parameter_set=sys.argv[2])
try:
    ex.setup()
    ex.initialize()
    started, cpu_started = time.perf_counter(), time.process_time()
    ex.simulate_until()
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu_started
finally:
    ex.close()
print(json.dumps({"wall_time": wall, "cpu_time": cpu, "stepping": ex.meta.get("stepping")}))
"""


def _loadavg() -> float:
    return os.getloadavg()[0]


def measure_stepping_alone(ssp: Path) -> dict:
    """The master with no observer on the default case (fresh interpreter): stepping time."""
    load = _loadavg()
    proc = subprocess.run([sys.executable, "-c", _STEPPING_ALONE, str(ssp), PARAMETER_SET],
                          capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1], "load": load}
    figures = json.loads(proc.stdout.strip().splitlines()[-1])
    figures["load"] = load
    return figures


def measure_command(argv: list[str], out_dir: Path) -> dict:
    """Wall time of ``python -m cosim ARGV --out OUT_DIR`` from process start to exit, the
    children's CPU time (this process's and the baseline child's) and the CSV size."""
    load = _loadavg()
    before = os.times()
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "cosim", *argv, "--out", str(out_dir)],
                          capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - started
    after = os.times()
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["?"])[-1], "load": load}
    csv = out_dir / "results.csv"
    with open(csv, "rb") as handle:
        rows = sum(block.count(b"\n") for block in iter(lambda: handle.read(1 << 20), b"")) - 1
    return {"wall_time": wall, "load": load,
            "cpu_time": (after.children_user - before.children_user)
            + (after.children_system - before.children_system),
            "csv_bytes": csv.stat().st_size, "csv_rows": rows}


def measure_run_overhead(ssp: Path, repeats: int) -> dict:
    """Alternate stepping alone with the two commands (see module doc, figure 3)."""
    import shutil
    import tempfile

    commands = {"cosim run": ["run"], "make demo": ["run", str(ssp)]}
    stepping: list[dict] = []
    runs: dict[str, list[dict]] = {name: [] for name in commands}
    tmp = Path(tempfile.mkdtemp(prefix="bench-run-"))
    try:
        stepping.append(measure_stepping_alone(ssp))
        for _ in range(repeats):
            for name, argv in commands.items():
                out = tmp / name.replace(" ", "-")
                runs[name].append(measure_command(argv, out))
                shutil.rmtree(out, ignore_errors=True)
                stepping.append(measure_stepping_alone(ssp))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    errors = [f["error"] for f in [*stepping, *(f for v in runs.values() for f in v)]
              if "error" in f]
    if errors:
        return {"error": errors[0]}
    ratios: dict[str, list[float]] = {name: [] for name in commands}
    k = 0
    for _ in range(repeats):
        for name in commands:
            alone = 0.5 * (stepping[k]["wall_time"] + stepping[k + 1]["wall_time"])
            ratios[name].append(runs[name][len(ratios[name])]["wall_time"] / alone)
            k += 1
    return {"stepping": stepping, "runs": runs, "ratios": ratios}


def _print_run_overhead(figures: dict) -> None:
    stepping = figures["stepping"]
    walls = [f["wall_time"] for f in stepping]
    print(f"   stepping alone  {statistics.median(walls):6.2f} s wall (median of "
          f"{len(walls)}: " + ", ".join(f"{f['wall_time']:.2f} s ({f['cpu_time']:.2f} s CPU) at "
                                        f"load {f['load']:.2f}" for f in stepping)
          + f"); stepping: {stepping[0]['stepping']}")
    for name, runs in figures["runs"].items():
        ratios = figures["ratios"][name]
        ratio = statistics.median(ratios)
        print(f"   {name:<15} " + ", ".join(
            f"{f['wall_time']:.2f} s wall ({f['cpu_time']:.2f} s CPU) at load {f['load']:.2f}"
            for f in runs))
        print(f"   {'':<15} results.csv {runs[0]['csv_bytes'] / 1e6:.1f} MB, "
              f"{runs[0]['csv_rows']} rows")
        print(f"   {'':<15} ratio to stepping alone {ratio:.2f}x [" + ", ".join(
            f"{r:.2f}" for r in ratios) + f"] (goal <= {RUN_OVERHEAD_GOAL:g}x: "
              f"{_verdict(ratio <= RUN_OVERHEAD_GOAL)})")


def _verdict(ok: bool) -> str:
    return "meets goal" if ok else "MISSES goal"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ssp", type=Path, help="system (default build/GyroStabilizer.ssp)")
    parser.add_argument("--steps", type=int, default=1000, help="steps per timed block")
    parser.add_argument("--blocks", type=int, default=7, help="alternating blocks per side")
    parser.add_argument("--record", action="append", default=None,
                        help="recorder pattern in both executions (repeatable; default: "
                             "measure twice, with '*' as `run` records and with no recorder)")
    parser.add_argument("--skip-full", action="store_true",
                        help="skip the 180 s default-case run")
    parser.add_argument("--stop-time", type=float, default=180.0,
                        help="length of the default-case run [s]")
    parser.add_argument("--only", choices=("master", "full", "run"),
                        help="measure one figure only (1 master, 2 full, 3 run)")
    parser.add_argument("--repeats", type=int, default=2,
                        help="alternations of figure 3 (default 2)")
    args = parser.parse_args(argv)

    sys.path.insert(0, str(ROOT))
    from cosim.cli import ensure_default_system

    ssp = args.ssp if args.ssp is not None else ensure_default_system()
    configs = [tuple(args.record)] if args.record else [("*",), ()]
    load = os.getloadavg()
    print(f"bench_cosim: {ssp}, set {PARAMETER_SET!r}, h = {STEP_SIZE * 1e3:g} ms, "
          f"{os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")

    for record in configs if args.only in (None, "master") else ():
        over = measure_overhead(ssp, args.steps, args.blocks, record)
        what = f"recorder {', '.join(record)}" if record else "no recorder"
        print(f"\n1. master overhead vs raw FMI-call floor ({what}; {args.blocks} alternating "
              f"blocks of {args.steps} steps; median [min..max])")
        print(f"   master   {over['master_us_per_step']:9.1f} us/step  "
              f"[{over['master_us_spread'][0]:.1f}..{over['master_us_spread'][1]:.1f}]")
        print(f"   floor    {over['floor_us_per_step']:9.1f} us/step  "
              f"[{over['floor_us_spread'][0]:.1f}..{over['floor_us_spread'][1]:.1f}]  "
              f"({over['fmi_calls_per_step']} FMI calls per step)")
        print(f"   overhead {over['master_us_per_step'] - over['floor_us_per_step']:9.1f} "
              f"us/step; ratio {over['ratio']:.3f} (goal <= {OVERHEAD_GOAL}: "
              f"{_verdict(over['ratio'] <= OVERHEAD_GOAL)})")
        print(f"   CPU time: master {over['master_cpu_us_per_step']:.1f}, floor "
              f"{over['floor_cpu_us_per_step']:.1f} us/step; ratio {over['cpu_ratio']:.3f} "
              f"(less sensitive to other load)")
        floor_rtf = 1.0 / (over["floor_us_per_step"] * 1e-6 / STEP_SIZE)
        print(f"   the floor alone allows at most {floor_rtf:.1f}x real time at h = 1 ms")
        print("   floor per instance (set + doStep + get, CPU us/step): " + ", ".join(
            f"{k} {v:.1f}" for k, v in over["breakdown_us_per_step"].items()))

    if not args.skip_full and args.only in (None, "full"):
        _print_full_run(ssp, args.stop_time)
    if args.only in (None, "run"):
        print(f"\n3. `python -m cosim run` (default case, {PARAMETER_SET!r}, 180 s) against "
              f"stepping alone, fresh interpreters, alternated x{args.repeats}")
        overhead = measure_run_overhead(ssp, args.repeats)
        if "error" in overhead:
            print(f"   FAILED: {overhead['error']}")
        else:
            _print_run_overhead(overhead)
    return 0


def _print_full_run(ssp: Path, stop_time: float) -> None:
    print(f"\n2. {stop_time:g} s default thesis case (cosim.simulate, fresh interpreter, "
          f"every signal recorded)")
    full = measure_full_run(ssp, stop_time)
    if "error" in full:
        print(f"   FAILED: {full['error']}")
        return
    print(f"   wall time {full['wall_time']:.2f} s for {full['steps']} steps "
          f"({full['columns']} recorded columns); stepping alone {full.get('run_time', 0):.2f} s")
    print(f"   real-time factor {full['real_time_factor']:.2f}x (goal >= {REAL_TIME_GOAL:g}x: "
          f"{_verdict(full['real_time_factor'] >= REAL_TIME_GOAL)}); stepping only "
          f"{full.get('stepping_real_time_factor', float('nan')):.2f}x")
    print(f"   CPU time {full['cpu_time']:.2f} s: {full['cpu_real_time_factor']:.2f}x real time "
          f"per CPU second (what an idle machine would give)")


if __name__ == "__main__":
    sys.exit(main())
