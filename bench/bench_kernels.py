"""Per-step cost of the pure blocks' calls: array API against the scalar fast paths (prints only).

    python bench/bench_kernels.py [--steps 180000] [--repeat 5] [--before /work/before/src]
        [--replay 20000]

Each block is replayed alone on the inputs it receives in a coupled run of the default set
(``bench_fmus.record_inputs``), at the 1 ms step, in one process:

* ``array``: the array API the adapter called before the fast paths, ``step`` + ``outputs``
  (continuous), ``update`` + ``outputs`` (discrete), ``grid_outputs(p, h)(t)`` (wave);
* ``fast``: ``stepper(p, h)`` / ``sampler(p)`` / ``grid_outputs(p, h)`` of this checkout;
* ``before`` (with ``--before``): the array API of another checkout's ``gyrostab`` (e.g. the
  session's start), imported side by side under its own module objects. Its trajectory is
  compared with ``fast`` bit for bit (states and outputs); the wave's, whose contract is
  accuracy, by its largest difference relative to the realisation's RMS.

With ``--before`` and ``--replay N``, the random replays of tests/unit/test_fast_paths.py
(nonlinear and rig ship, gyro ramp, every controller mode with its limits),
``N`` steps each, are also compared bit for bit: the other checkout's array API against this
checkout's fast paths.

Whole loops are timed with the process CPU clock, the variants interleaved, best of
``--repeat``; the empty loop's cost is subtracted. Figures are CPU µs per step, with the load
average printed beside them.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

STEP = 1e-3  # [s]
BLOCKS = ("wave", "ship", "gyro", "controller")


def load_average() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def import_other(src: str) -> dict[str, ModuleType]:
    """The block modules and ``parameters`` of the ``gyrostab`` package under ``src``.

    The current ``gyrostab`` modules are set aside while the other copy imports and put back
    afterwards, so both live in one process with their own module objects.
    """
    def ours() -> list[str]:
        return [k for k in sys.modules if k == "gyrostab" or k.startswith("gyrostab.")]

    saved = {k: sys.modules.pop(k) for k in ours()}
    sys.path.insert(0, src)
    try:
        modules = {name: importlib.import_module(f"gyrostab.{name}")
                   for name in (*BLOCKS, "parameters")}
    finally:
        sys.path.remove(src)
        for k in ours():
            del sys.modules[k]
        sys.modules.update(saved)
    return modules


def array_loop(module: ModuleType, p: Any, rows: list[list[float]]) -> tuple[list, list]:
    """Replay ``rows`` through the block's array API; returns (states, outputs) per step."""
    block = module.BLOCK
    states, outs = [], []
    if module.__name__.endswith("wave"):
        grid = block.grid_outputs(p, STEP)
        for k in range(len(rows)):
            outs.append(grid(k * STEP + STEP))
        return states, outs
    x = block.initial_state(p)
    if hasattr(block, "update"):
        update, outputs = block.update, block.outputs
        for k, u in enumerate(rows):
            x = update(k * STEP, x, u, p, None)
            states.append(x.tolist())
            outs.append(outputs(k * STEP, x, p).tolist())
        return states, outs
    step, outputs = block.step, block.outputs
    for k, u in enumerate(rows):
        t = k * STEP
        x = step(t, x, u, p, STEP)
        states.append(x.tolist())
        outs.append(outputs(t + STEP, x, u, p).tolist())
    return states, outs


def fast_loop(module: ModuleType, p: Any, rows: list[list[float]]) -> tuple[list, list]:
    """Replay ``rows`` through the block's scalar fast path."""
    block = module.BLOCK
    states, outs = [], []
    if module.__name__.endswith("wave"):
        return array_loop(module, p, rows)
    x = block.initial_state(p).tolist()
    if hasattr(block, "update"):
        sample = block.sampler(p)
        for k, u in enumerate(rows):
            x, y = sample(k * STEP, x, u, None)
            states.append(x)
            outs.append(y)
        return states, outs
    advance = block.stepper(p, STEP)
    for k, u in enumerate(rows):
        x, y = advance(k * STEP, x, u)
        states.append(x)
        outs.append(y)
    return states, outs


def timed_array(module: ModuleType, p: Any, rows: list[list[float]]) -> float:
    """CPU seconds of the array-API loop (no recording)."""
    block = module.BLOCK
    c0 = time.process_time()
    if module.__name__.endswith("wave"):
        grid = block.grid_outputs(p, STEP)
        for k in range(len(rows)):
            grid(k * STEP + STEP)
    elif hasattr(block, "update"):
        update, outputs = block.update, block.outputs
        x = block.initial_state(p)
        for k, u in enumerate(rows):
            x = update(k * STEP, x, u, p, None)
            outputs(k * STEP, x, p)
    else:
        step, outputs = block.step, block.outputs
        x = block.initial_state(p)
        for k, u in enumerate(rows):
            t = k * STEP
            x = step(t, x, u, p, STEP)
            outputs(t + STEP, x, u, p)
    return time.process_time() - c0


def timed_fast(module: ModuleType, p: Any, rows: list[list[float]]) -> float:
    """CPU seconds of the fast-path loop."""
    block = module.BLOCK
    if module.__name__.endswith("wave"):
        return timed_array(module, p, rows)
    x = block.initial_state(p).tolist()
    c0 = time.process_time()
    if hasattr(block, "update"):
        sample = block.sampler(p)
        for k, u in enumerate(rows):
            x, _ = sample(k * STEP, x, u, None)
    else:
        advance = block.stepper(p, STEP)
        for k, u in enumerate(rows):
            x, _ = advance(k * STEP, x, u)
    return time.process_time() - c0


def timed_empty(rows: list[list[float]]) -> float:
    c0 = time.process_time()
    for k, _u in enumerate(rows):
        _ = k * STEP
    return time.process_time() - c0


def bits(table: list) -> np.ndarray:
    return np.asarray(table, dtype=float).view(np.uint64)


def as_other(module: ModuleType, p: Any) -> Any:
    """``p`` as a record of ``module``'s (another revision's) class: the fields it knows."""
    import dataclasses

    known = {f.name for f in dataclasses.fields(module.BLOCK.params)}
    fields = {f.name: getattr(p, f.name) for f in dataclasses.fields(p) if f.name in known}
    return module.BLOCK.params(**fields)


def replay_against(other: dict[str, ModuleType], n: int) -> tuple[int, int]:
    """(steps compared, steps differing): random replays, ``other``'s array API vs ours."""
    sys.path.insert(0, str(ROOT / "tests" / "unit"))
    import test_fast_paths as cases

    from gyrostab import controller, gyro, parameters, ship

    theirs = as_other

    compared = differing = 0

    def compare(x_old, y_old, x_new, y_new) -> None:
        nonlocal compared, differing
        compared += 1
        same = np.array_equal(bits(x_old), bits(x_new)) and np.array_equal(bits(y_old),
                                                                            bits(y_new))
        differing += not same

    def continuous(name: str, module: ModuleType, p: Any, h: float, inputs, jumps) -> None:
        old, po = other[name].BLOCK, theirs(other[name], p)
        advance = module.BLOCK.stepper(p, h)
        # inputs and outputs a revision added (appended, 0 when absent) are left out
        n_in = len(old.input_names)
        n_new = len(module.BLOCK.input_names)
        n_out = len(old.output_names)
        x_old = old.initial_state(po)
        x_new = x_old.tolist()
        for k, u in enumerate(inputs.tolist()):
            if k in jumps:
                x_old, x_new = np.array(jumps[k]), list(jumps[k])
            u_old = (u + [0.0] * n_in)[:n_in]
            x_old = old.step(k * h, x_old, u_old, po, h)
            y_old = old.outputs(k * h + h, x_old, u_old, po)
            x_new, y_new = advance(k * h, x_new, (u + [0.0] * n_new)[:n_new])
            compare(x_old, y_old[:n_out], x_new, y_new[:n_out])

    rng = np.random.default_rng(1)
    for set_name, h in (("default", 1e-3), ("default", 0.01), ("rig_pendulum", 1e-3),
                        ("rig_nonlinear", 1e-3), ("rig_nonlinear", 0.0123)):
        jumps = {k: [rng.uniform(-0.9, 0.9), rng.normal(0.0, 1.0)] for k in range(0, n, 100)}
        continuous("ship", ship, parameters.load("ship", set_name), h,
                   rng.normal(0.0, 4.0, (n, 2)), jumps)
    for set_name in ("default", "rpm1000_at_speed", "rpm2000"):
        p = parameters.load("gyro", set_name)
        limit, target = 1.2, p.target_spin_speed  # rad: inside the motor's 70 deg stops
        inputs = np.column_stack([rng.normal(0.0, 1.0, n),
                                  rng.uniform(-limit, limit, n),
                                  rng.normal(0.0, 3.0, n)])
        jumps = {0: [0.0], n // 4: [target], n // 2: [target + 1.0], 3 * n // 4: [target - 1e-4]}
        continuous("gyro", gyro, p, 1e-3, inputs, jumps)
    for p in cases.controller_sets().values():
        old, po = other["controller"], theirs(other["controller"], p)
        sample = controller.sampler(p)
        limit = p.precession_limit
        inputs = np.column_stack([rng.normal(0.0, 0.3, n), rng.normal(0.0, 1.0, n),
                                  rng.uniform(-limit - 0.1, limit + 0.1, n)])
        x_old = old.initial_state(po)
        x_new = x_old.tolist()
        for k, u in enumerate(inputs.tolist()):
            t = k * p.sample_period
            x_old = old.update(t, x_old, u, po, None)
            x_new, y_new = sample(t, x_new, u, None)
            compare(x_old, old.outputs(t, x_old, po), x_new, y_new)
    return compared, differing


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=180_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--before", default=None, help="another checkout's src/ directory")
    parser.add_argument("--replay", type=int, default=0,
                        help="steps per random replay against --before (0: none)")
    args = parser.parse_args(argv)
    other = import_other(args.before) if args.before else None
    import bench_fmus  # noqa: E402 - after the other copy: it imports this checkout's fmus

    import gyrostab
    from gyrostab import parameters

    print(f"bench_kernels: {time.strftime('%H:%M:%S')} {load_average()}, {args.steps} steps")
    recorded = bench_fmus.record_inputs(args.steps)
    print(f"  inputs recorded; {load_average()}")
    if other is not None and args.replay:
        compared, differing = replay_against(other, args.replay)
        print(f"  random replays, before array API vs fast paths: {compared} steps, "
              f"{differing} differing")
    ours = {name: gyrostab.block_module(name) for name in BLOCKS}
    variants: dict[str, tuple] = {}
    for name in BLOCKS:
        rows = recorded[name].tolist() if name in recorded else [[]] * args.steps
        p = parameters.load(name)
        entry = {"array": (timed_array, ours[name], p), "fast": (timed_fast, ours[name], p)}
        if other is not None:
            # ours in the other's class (its own data files resolve to ours in this process);
            # inputs and outputs a revision appended are left out of the comparison
            entry["before"] = (timed_array, other[name], as_other(other[name], p))
            n_in = len(getattr(other[name].BLOCK, "input_names", ()))
            old = array_loop(other[name], entry["before"][2], [r[:n_in] for r in rows])
            new = fast_loop(ours[name], p, rows)
            n_out = len(other[name].BLOCK.output_names)
            same = all(np.array_equal(bits([v[:n_out] for v in a] if i else a),
                                      bits([v[:n_out] for v in b] if i else b))
                       for i, (a, b) in enumerate(zip(old, new, strict=True)))
            verdict = "bit-identical" if same else "DIFFERENT"
            if name == "wave" and not same:  # its contract is accuracy, not bit-identity
                rms = math.sqrt(ours[name].realisation(p).variance)
                worst = float(np.max(np.abs(np.subtract(old[1], new[1])))) / rms
                verdict = f"max |fast - before| = {worst:.1e} of the RMS"
            print(f"  {name}: before array API vs fast path over {len(rows)} steps: {verdict}")
        variants[name] = (rows, entry)
    best: dict[tuple[str, str], float] = {}
    for _ in range(args.repeat):  # interleaved: a load change hits every variant alike
        for name, (rows, entry) in variants.items():
            empty = timed_empty(rows)
            for label, (function, module, p) in entry.items():
                us = (function(module, p, rows) - empty) / len(rows) * 1e6
                best[(name, label)] = min(best.get((name, label), math.inf), us)
    labels = [label for label in ("before", "array", "fast")
              if any((name, label) in best for name in BLOCKS)]
    print(f"\nCPU µs per 1 ms step, best of {args.repeat} ({load_average()})")
    print("| block | " + " | ".join(labels) + " | " +
          " | ".join(f"{a} ÷ fast" for a in labels if a != "fast") + " |")
    print("|---" * (1 + len(labels) + len(labels) - 1) + "|")
    for name in BLOCKS:
        cells = [f"{best[(name, a)]:.2f}" for a in labels]
        ratios = [f"{best[(name, a)] / best[(name, 'fast')]:.2f}" for a in labels if a != "fast"]
        print(f"| {name} | " + " | ".join(cells + ratios) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
