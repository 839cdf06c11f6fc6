"""Speed of our FMUs against pass-through FMUs of the same wiring (prints only).

    python bench/bench_fmus.py [--stop 10] [--repeat 3]            # the goal, ~2-5 min
    python bench/bench_fmus.py --stop 60 --repeat 3                # the final figure
    python bench/bench_fmus.py --blocks [--block-steps 180000]     # + in-process model work
        [--ours LABEL=DIR ...] [--src LABEL=DIR ...] [--skip-engines]

All figures come from one run, side by side, with the load average printed beside them. On
this shared machine the wall clock mostly measures the scheduler, so CPU time is printed
beside it (and is what the in-process figures use).

1. **Engines, ours ÷ pass-through per step.** ``build/GyroStabilizer.ssp`` (or each
   ``--ours`` build, with ``--src`` the gyrostab sources its FMUs import) and the
   pass-through fixture built with plain pythonfmu (``bench/passthrough --plain``: no shim,
   built into a temporary directory) run in libcosim inline and in our master
   (``tests/interop/engines.py``, a fresh process per run), the systems alternating,
   ``--repeat`` times; best of the repeats, wall and CPU of the stepping alone.
   **Goal: libcosim inline ours ÷ pass-through <= 1.0**, judged on the wall clock of a quiet
   machine (the CPU column also counts OpenBLAS's worker threads, which spin for a fixed
   time after start-up: docs/performance.md; ``OPENBLAS_NUM_THREADS=1`` removes them).
   Beside it, the C host's ratio: each FMU alone in ``tests/fmus/c_host.c`` (inputs at their
   start values), CPU per cycle SetReal + DoStep + GetReal (``--time``, as
   bench/bench_shim.py), summed over the six, against the pass-through FMUs with the shim
   (which forwards their every call to pythonfmu's binary: a C host cannot load the plain
   ones).
2. **Model work in-process, per block** (``--blocks``, :func:`in_process`): ``do_step`` +
   ``get_real`` of
   all outputs (what a master reads) and, apart, ``set_real`` on the ``GyrostabSlave``
   without FMI, each block replayed alone on the inputs recorded from a coupled run of the
   default set. Against: pythonfmu's own cost for the same two calls (the C host's CPU per
   DoStep + GetReal on a pass-through FMU) and the pass-through system's libcosim step cost.
   Goals: each block <= that per-call cost; the sum of the six <= the pass-through step.
3. **Block functions**, the issue's table: the ``BLOCK`` calls the adapter makes (``step`` /
   ``update`` and ``outputs``), from a coupled pass with the functions wrapped in timers.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "interop"))
sys.path.insert(0, str(ROOT / "fmus"))
sys.path.insert(0, str(ROOT))

import engines  # noqa: E402  (the interop harness)

sys.path.insert(0, str(ROOT / "bench"))
import bench_shim  # noqa: E402  (the C host's timing mode)

FMUS = ("Wave", "Ship", "Gyro", "Motor", "Sensor", "Controller")
STEP = 1e-3  # [s]
VARIABLES = ["ship.roll", "motor.precession"]


#: The goal of issue 23: our six FMUs at most this many times the plain pythonfmu
#: pass-through FMUs, per step of libcosim inline.
GOAL = 1.0


#: The goal is judged on a machine whose 1-minute load average is below this.
QUIET_LOAD = 1.5


def load_average() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def quiet_note() -> str:
    """``""`` on a quiet machine, else a note that the figures are indicative only."""
    load = os.getloadavg()[0]
    return "" if load < QUIET_LOAD else (f" (load {load:.2f} >= {QUIET_LOAD:g}: indicative; "
                                         "the goal is judged on a quiet machine)")


def _load_module(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------------------- engines
class _PythonPath:
    """Context: ``PYTHONPATH`` of the child processes (None: unchanged).

    The FMUs import ``gyrostab`` from the first place on ``sys.path`` that has it, and the
    project's editable install comes before an FMU's ``resources/``: to time another
    checkout's FMUs, its ``src`` must come first.
    """

    def __init__(self, path: str | None) -> None:
        self.path, self.saved = path, os.environ.get("PYTHONPATH")

    def __enter__(self) -> None:
        if self.path is not None:
            os.environ["PYTHONPATH"] = self.path

    def __exit__(self, *exc) -> None:
        if self.path is not None:
            if self.saved is None:
                os.environ.pop("PYTHONPATH", None)
            else:
                os.environ["PYTHONPATH"] = self.saved


def engine_step_us(engine: str, ssp: Path, stop: float, work: Path) -> tuple[float, float]:
    """(wall, CPU) µs per step of the stepping alone (load and initialisation excluded)."""
    work.mkdir(parents=True, exist_ok=True)
    out = work / f"{engine}_{ssp.stem}.npz"
    run = engines.run(engine, str(ssp), "default", stop, STEP, VARIABLES, out)
    meta = run.get("meta", {})
    if run["returncode"] != 0:
        raise RuntimeError(f"{engine} on {ssp.name} failed: {run['stderr'][-400:]}")
    n = round(stop / STEP)
    return meta["step"] / n * 1e6, meta["step_cpu"] / n * 1e6


def host_calls(host: Path, fmu: Path, steps: int, work: Path) -> dict[str, float]:
    """CPU ns per call of the hot calls of one FMU alone in the C host (bench_shim's
    ``--time`` run: DoStep, GetReal, SetReal, ..., ``cycle`` = SetReal + DoStep + GetReal)."""
    root = work / f"host_{fmu.stem}"
    work.mkdir(parents=True, exist_ok=True)
    if not root.exists():
        root.mkdir()
    return bench_shim.time_calls(host, bench_shim.Unpacked(fmu, root), steps)


# ---------------------------------------------------------------------------- in-process
#: The clock of the in-process figures: this thread's CPU time. On a machine shared with other
#: processes the wall clock of a single call mostly measures the scheduler (seen: 16 % of a
#: CPU at load average 11); each reading costs ~0.3 µs, calibrated out (:func:`clock_cost`).
CLOCK = time.thread_time_ns


def clock_cost(samples: int = 20000) -> float:
    """Median ns between two consecutive :data:`CLOCK` readings (subtracted per interval)."""
    pairs = []
    for _ in range(samples):
        a = CLOCK()
        pairs.append(CLOCK() - a)
    return float(statistics.median(pairs))


class _Timed:
    """Wraps a callable, accumulating its CPU time [ns] (:data:`CLOCK`) and call count."""

    __slots__ = ("call", "ns", "n")

    def __init__(self, call):
        self.call, self.ns, self.n = call, 0, 0

    def __call__(self, *args):
        t0 = CLOCK()
        result = self.call(*args)
        self.ns += CLOCK() - t0
        self.n += 1
        return result

    @property
    def us(self) -> float:
        return self.ns / max(1, self.n) / 1e3


def _timed_block(block):
    """A copy of ``block`` whose functions accumulate CPU time, and its timers by name.

    ``step`` / ``update`` / ``outputs`` (the array API) are wrapped as they are; a fast-path
    factory (``stepper``, ``sampler``, ``grid_outputs``) returns the timer ``"fast"`` around
    the function it made.
    """
    import dataclasses

    timers, patched = {}, {}
    for attr in ("step", "update", "outputs"):
        if hasattr(block, attr):
            patched[attr] = timers[attr] = _Timed(getattr(block, attr))
    for attr in ("stepper", "sampler", "grid_outputs"):
        make = getattr(block, attr, None)
        if make is not None:
            timer = timers["fast"] = _Timed(None)

            def timed(*args, make=make, timer=timer):
                timer.call = make(*args)
                return timer

            patched[attr] = timed
    return dataclasses.replace(block, **patched), timers


def coupled_slaves() -> tuple[dict, list]:
    """The six slaves (default set, initialised) and, per block, its Jacobi feed plan.

    Returns ``(slaves, plan)`` with ``plan`` a list of ``(name, slave, input vrs, [(source
    name, output index), ...], output vrs)`` in signal-flow order.
    """
    import build_fmus

    try:
        from gyrostab.wiring import CONNECTIONS
    except ImportError:  # a checkout from before gyrostab.wiring (--src comparisons)
        CONNECTIONS = build_fmus.CONNECTIONS

    slaves = {}
    for model, block_name in build_fmus.FMUS:
        cls = getattr(_load_module(model, ROOT / "fmus" / f"{model}.py"), model)
        slave = cls(instance_name=block_name)
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        slaves[block_name] = slave
    vr = {(b, v.name): v.value_reference for b, s in slaves.items() for v in s.variable_info}
    plan = []
    for name, slave in slaves.items():
        feed = [(a, slaves[a].output_names.index(ca), cb)
                for a, ca, b, cb in CONNECTIONS if b == name]
        plan.append((name, slave, [vr[(name, c)] for _, _, c in feed],
                     [(a, i) for a, i, _ in feed], [vr[(name, o)] for o in slave.output_names]))
    return slaves, plan


def jacobi(slaves: dict, plan: list, steps: int, start: int = 0, spent: dict | None = None,
           clock=CLOCK) -> dict:
    """Step the coupled slaves from step ``start``.

    Returns (or adds to) ``spent``: ``{name: [do_step + get_real ns, set_real ns, steps]}``.
    """
    values = {name: slave.get_real(out) for name, slave, _, _, out in plan}
    if spent is None:
        spent = {name: [0, 0, 0] for name, *_ in plan}
    for k in range(start, start + steps):
        t = k * STEP
        new = {}
        for name, slave, in_vrs, sources, out_vrs in plan:
            src = [values[a][i] for a, i in sources]
            t0 = clock()
            if in_vrs:
                slave.set_real(in_vrs, src)
            t1 = clock()
            slave.do_step(t, STEP)
            new[name] = slave.get_real(out_vrs)
            t2 = clock()
            row = spent[name]
            row[0] += t2 - t1
            row[1] += t1 - t0
            row[2] += 1
        values = new
    for name, slave in ((name, slave) for name, slave, *_ in plan):
        if slave.failure:
            raise RuntimeError(f"{name} failed: {slave.failure}")
    return spent


def record_inputs(steps: int) -> dict[str, np.ndarray]:
    """Run the coupled slaves; per block the inputs it received at every step."""
    slaves, plan = coupled_slaves()
    rows = {name: np.empty((steps, len(in_vrs))) for name, _, in_vrs, _, _ in plan}
    values = {name: slave.get_real(out) for name, slave, _, _, out in plan}
    for k in range(steps):
        t = k * STEP
        new = {}
        for name, slave, in_vrs, sources, out_vrs in plan:
            src = [values[a][i] for a, i in sources]
            if in_vrs:
                slave.set_real(in_vrs, src)
                rows[name][k] = src
            slave.do_step(t, STEP)
            new[name] = slave.get_real(out_vrs)
        values = new
    return rows


def coupled_cpu_us(steps: int) -> float:
    """CPU µs per step of the six slaves coupled in-process (set, do_step, get; no timers).

    Includes the loop's own input gathering (~2 µs); unlike the per-block replays, the six
    blocks share the caches as they do in a host.
    """
    slaves, plan = coupled_slaves()
    values = {name: slave.get_real(out) for name, slave, _, _, out in plan}
    c0 = time.process_time()
    for k in range(steps):
        t = k * STEP
        new = {}
        for name, slave, in_vrs, sources, out_vrs in plan:
            if in_vrs:
                slave.set_real(in_vrs, [values[a][i] for a, i in sources])
            slave.do_step(t, STEP)
            new[name] = slave.get_real(out_vrs)
        values = new
    return (time.process_time() - c0) / steps * 1e6


def _replay(slave, in_vrs: list[int], out_vrs: list[int], rows: list[list[float]],
            mode: str) -> float:
    """CPU seconds of one loop over the recorded inputs: ``mode`` in {empty, set, full}."""
    set_real, do_step, get_real = slave.set_real, slave.do_step, slave.get_real
    c0 = time.process_time()
    if mode == "empty":
        for k, _u in enumerate(rows):
            _ = k * STEP
    elif mode == "set":
        for k, u in enumerate(rows):
            _ = k * STEP
            if in_vrs:
                set_real(in_vrs, u)
    else:
        for k, u in enumerate(rows):
            t = k * STEP
            if in_vrs:
                set_real(in_vrs, u)
            do_step(t, STEP)
            get_real(out_vrs)
    return time.process_time() - c0


def in_process(steps: int, repeat: int = 3) -> dict[str, dict[str, float]]:
    """Per block CPU µs per step of do_step + get_real, of set_real, and of the block calls.

    The coupled run's inputs are recorded once; each block is then replayed alone on its
    recorded inputs (the same trajectory, bit for bit), a fresh slave per loop, timing whole
    loops with the process CPU clock (no clock reading per call; on a shared machine the wall
    clock mostly measures the scheduler): ``do_step + get_real`` = loop(set + step + get) -
    loop(set), ``set_real`` = loop(set) - empty loop, best of ``repeat``. The block calls
    (``step``/``update``/``outputs``, the issue's table, and ``fast``, the block's fast path
    where the adapter calls it instead) come from a coupled pass with the block's functions
    wrapped in this thread's CPU clock, its reading cost subtracted (:func:`_timed_block`).
    """
    recorded = record_inputs(steps)
    report: dict[str, dict[str, float]] = {}
    for name in recorded:
        rows = recorded[name].tolist()
        best = {"empty": math.inf, "set": math.inf, "full": math.inf}
        for _ in range(repeat):
            for mode in best:
                slaves, plan = coupled_slaves()
                _, slave, in_vrs, _, out_vrs = next(r for r in plan if r[0] == name)
                best[mode] = min(best[mode], _replay(slave, in_vrs, out_vrs, rows, mode))
        report[name] = {"adapter": (best["full"] - best["set"]) / steps * 1e6,
                        "set": max(0.0, best["set"] - best["empty"]) / steps * 1e6}

    cost = clock_cost()
    slaves, plan = coupled_slaves()
    timers = {}
    for name, slave in slaves.items():
        block, timers[name] = _timed_block(slave.block)
        if hasattr(slave, "use_block"):
            slave.use_block(block)
        else:  # an adapter from before use_block: it reads slave.block at every call
            slave.block = block
    jacobi(slaves, plan, steps)
    for name, table in timers.items():
        for key, timer in table.items():
            report[name][key] = (timer.ns / timer.n - cost) / 1e3 if timer.n else 0.0
    report["_clock_cost_us"] = cost / 1e3
    report["_coupled_us"] = min(coupled_cpu_us(steps) for _ in range(repeat))
    return report


def _checkout_root(pythonpath: str | None) -> Path:
    """The checkout whose ``fmus/`` adapter goes with a ``--src`` PYTHONPATH (default ours)."""
    for entry in (pythonpath or "").split(os.pathsep):
        if entry and (Path(entry) / "fmus" / "gyrostab_slave.py").is_file():
            return Path(entry)
    return ROOT


def in_process_side_by_side(labels: list[str], sources: dict[str, str], steps: int,
                            repeat: int) -> dict[str, dict]:
    """:func:`in_process` of each label's checkout, a fresh process per run, the labels
    alternating ``repeat`` times; per figure the best (smallest) of the runs."""
    best: dict[str, dict] = {}
    for _ in range(repeat):
        for label in labels:
            with _PythonPath(sources.get(label)):
                run = subprocess.run(
                    [sys.executable, __file__, "--in-process-of",
                     str(_checkout_root(sources.get(label))), "--block-steps", str(steps),
                     "--repeat", "1"], capture_output=True, text=True, check=False)
            line = next((ln for ln in run.stdout.splitlines() if ln.startswith("IN_PROCESS ")),
                        None)
            if line is None:
                raise RuntimeError(f"in-process run of {label} failed: {run.stderr[-600:]}")
            report = json.loads(line.split(" ", 1)[1])
            old = best.setdefault(label, report)
            for name, row in report.items():
                if isinstance(row, dict):
                    for key, value in row.items():
                        old[name][key] = min(old[name].get(key, math.inf), value)
                else:
                    old[name] = min(old[name], row)
    return best


def _print_blocks(label: str, root: Path, blocks: dict, steps: int, per_block: float) -> float:
    """The in-process table of one checkout; returns the sum of do_step + get_real."""
    print(f"\n2. [{label}] in-process model work of {root / 'fmus'} ({steps} steps of the "
          f"default set, each block replayed alone on its recorded inputs; CPU µs per step; "
          f"block calls: clock cost {blocks['_clock_cost_us']:.2f} µs subtracted)")
    print(f"{'block':12s} {'do_step+get':>12s} {'set_real':>9s} {'fast path':>10s} "
          f"{'step/update':>12s} {'outputs':>8s}  <= DoStep+GetReal?")
    total = 0.0
    for name, row in blocks.items():
        if name.startswith("_"):
            continue
        total += row["adapter"]
        kernel = row.get("step", row.get("update", math.nan))
        print(f"{name:12s} {row['adapter']:12.2f} {row['set']:9.2f} "
              f"{row.get('fast', math.nan):10.2f} {kernel:12.2f} {row['outputs']:8.2f}  "
              f"{'yes' if row['adapter'] <= per_block else 'NO'}")
    print(f"{'sum':12s} {total:12.2f}")
    print(f"   the six coupled in one loop (shared caches, loop overhead included): "
          f"{blocks['_coupled_us']:.2f} µs CPU per step")
    return total


# ---------------------------------------------------------------------------- main
def _system(text: str) -> tuple[str, Path]:
    label, _, directory = text.rpartition("=")
    return label or Path(directory).name, Path(directory)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=10.0, help="simulated time per engine run")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--block-steps", type=int, default=180_000,
                        help="in-process steps (default: the whole 180 s default thesis case)")
    parser.add_argument("--host-steps", type=int, default=20000)
    parser.add_argument("--skip-engines", action="store_true")
    parser.add_argument("--blocks", action="store_true",
                        help="also the in-process model work per block (2. above)")
    parser.add_argument("--skip-blocks", action="store_true", help=argparse.SUPPRESS)  # default
    parser.add_argument("--ours", type=_system, action="append", default=None,
                        metavar="LABEL=DIR", help="a build dir with our six FMUs and "
                        "GyroStabilizer.ssp (repeatable; default build/)")
    parser.add_argument("--src", type=_system, action="append", default=[],
                        metavar="LABEL=DIR", help="the gyrostab sources those FMUs import "
                        "(PYTHONPATH of their runs; default the installed package)")
    parser.add_argument("--in-process-of", metavar="CHECKOUT", default=None,
                        help=argparse.SUPPRESS)  # child of in_process_side_by_side
    args = parser.parse_args(argv)
    if args.in_process_of:  # this checkout's in-process figures as one JSON line
        global ROOT
        ROOT = Path(args.in_process_of)
        sys.path[:0] = [str(ROOT / "fmus"), str(ROOT)]
        print("IN_PROCESS " + json.dumps(in_process(args.block_steps, args.repeat)))
        return 0
    systems = args.ours or [("ours", ROOT / "build")]
    print(f"bench_fmus: {time.strftime('%H:%M:%S')} {load_average()}; OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')}")
    with tempfile.TemporaryDirectory(prefix="bench_fmus_") as tmp:
        work = Path(tmp)
        passthrough = _load_module("passthrough_build", ROOT / "bench/passthrough/build.py")
        plain_ssp = passthrough.build(work / "plain", verbose=False, shim=False)
        shimmed_ssp = passthrough.build(work / "shimmed", verbose=False)
        host = bench_shim.compile_host(work)
        cases = [(label, d / "GyroStabilizer.ssp", {m: d / f"{m}.fmu" for m in FMUS})
                 for label, d in systems]
        cases.append(("pass", plain_ssp,
                      {m: shimmed_ssp.parent / f"Pass{m}.fmu" for m in FMUS}))
        best: dict[tuple[str, str], float] = {}
        host_best: dict[tuple[str, str], dict[str, float]] = {}
        sources = {label: str(d) for label, d in args.src}
        for _ in range(args.repeat):  # alternate the systems: load changes hit all alike
            for label, ssp, fmus in cases:
                with _PythonPath(sources.get(label)):
                    if not args.skip_engines:
                        for engine in ("libcosim", "master"):
                            try:
                                wall, cpu = engine_step_us(engine, ssp, args.stop,
                                                           work / label)
                            except RuntimeError as error:
                                print(f"  {label} in {engine}: {error}", file=sys.stderr)
                                wall = cpu = math.nan
                            for key, us in (((engine, label), wall),
                                            ((engine + " cpu", label), cpu)):
                                best[key] = min(best.get(key, math.inf), us)  # nan stays out
                    for model in FMUS:
                        got = host_calls(host, fmus[model], args.host_steps, work / label)
                        old = host_best.setdefault((model, label), got)
                        for call, ns in got.items():
                            old[call] = min(old[call], ns)
        print(f"after engines/host: {load_average()}")
    blocks = None if not args.blocks else in_process_side_by_side(
        [label for label, _ in systems], sources, args.block_steps, args.repeat)
    if blocks is not None:
        print(f"after in-process: {load_average()}")

    labels = [c[0] for c in cases]
    print(f"\n1. µs per step, best of {args.repeat} ({args.stop:g} s runs; pass = the "
          f"pass-through FMUs of plain pythonfmu; C host {args.host_steps} calls, CPU of "
          "SetReal + DoStep + GetReal summed over six FMUs)")
    print(f"{'host':18s} " + " ".join(f"{x:>9s}" for x in labels)
          + " " + " ".join(f"{x + '÷pass':>11s}" for x in labels[:-1]))
    rows = []
    if not args.skip_engines:
        rows += [("libcosim inline", [best[("libcosim", x)] for x in labels]),
                 ("  (CPU)", [best[("libcosim cpu", x)] for x in labels]),
                 ("our master", [best[("master", x)] for x in labels]),
                 ("  (CPU)", [best[("master cpu", x)] for x in labels])]
    host_sum = {x: sum(host_best[(m, x)]["cycle"] for m in FMUS) / 1e3 for x in labels}
    rows.append(("C host (CPU)", [host_sum[x] for x in labels]))
    for name, values in rows:
        print(f"{name:18s} " + " ".join(f"{v:9.1f}" for v in values) + " "
              + " ".join(f"{v / values[-1]:11.2f}" for v in values[:-1]))
    print(f"\n   C host per FMU, CPU ns per cycle SetReal + DoStep + GetReal, best of "
          f"{args.repeat}")
    for model in FMUS:
        print(f"   {model:11s} " + "   ".join(
            f"{x} {host_best[(model, x)]['cycle']:6.0f}" for x in labels))
    for x in labels[:-1]:
        if not args.skip_engines:
            ratio = best[("libcosim", x)] / best[("libcosim", "pass")]
            cpu = best[("libcosim cpu", x)] / best[("libcosim cpu", "pass")]
            print(f"goal [{x}] libcosim inline ÷ pass-through (plain pythonfmu) <= {GOAL:g}: "
                  f"wall {ratio:.2f} ({'met' if ratio <= GOAL else 'MISSED'}), CPU {cpu:.2f} "
                  f"({'met' if cpu <= GOAL else 'MISSED'}); C host ratio "
                  f"{host_sum[x] / host_sum['pass']:.2f}; {load_average()}"
                  f"{quiet_note()}")
        else:
            print(f"C host ratio [{x}] ÷ pass-through: {host_sum[x] / host_sum['pass']:.2f}")
    if blocks is None:
        return 0
    per_block = statistics.median((host_best[(m, "pass")]["DoStep"]
                                   + host_best[(m, "pass")]["GetReal"]) / 1e3 for m in FMUS)
    print(f"\n   pythonfmu per-call cost, C host on the pass-through FMUs (median of six): "
          f"DoStep + GetReal(outputs) {per_block:.2f} µs CPU")
    totals = {label: _print_blocks(label, _checkout_root(sources.get(label)), report,
                                   args.block_steps, per_block)
              for label, report in blocks.items()}
    names = [n for n in next(iter(blocks.values())) if not n.startswith("_")]
    if len(blocks) > 1:
        first = labels[0]
        print(f"\n   do_step + get_real side by side, CPU µs per step (best of {args.repeat})")
        print(f"{'block':12s} " + " ".join(f"{x:>9s}" for x in blocks)
              + " " + " ".join(f"{x + '÷' + first:>14s}" for x in list(blocks)[1:]))
        for name in [*names, "sum", "coupled"]:
            row = {x: (totals[x] if name == "sum" else b["_coupled_us"] if name == "coupled"
                       else b[name]["adapter"]) for x, b in blocks.items()}
            print(f"{name:12s} " + " ".join(f"{v:9.2f}" for v in row.values()) + " "
                  + " ".join(f"{row[x] / row[first]:14.2f}" for x in list(blocks)[1:]))
    if not args.skip_engines:
        floor = best[("libcosim cpu", "pass")]
        for label, total in totals.items():
            print(f"goal 2b [{label}] (sum {total:.1f} µs <= pass-through libcosim step "
                  f"{floor:.1f} µs CPU): {'met' if total <= floor else 'MISSED'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
