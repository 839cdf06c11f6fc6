"""Where the FMU time goes (prints only; docs/performance.md records what it showed).

    python bench/profile_fmus.py [--steps 20000] [--top 30]
    python bench/profile_fmus.py --floors [--stop 10] [--repeat 3]

Default: cProfile of the six coupled ``GyrostabSlave`` instances in-process, the same minimal
Jacobi loop as ``bench/bench_fmus.py`` (default set, no FMI), the functions with the most own
time.

``--floors``: libcosim inline on ``build/GyroStabilizer.ssp`` and on the pass-through fixture
(plain pythonfmu, no shim), a fresh process per run, alternating, best of ``--repeat``, CPU µs
per step of the stepping, in three variants of our system:

* ``ours``: as built;
* ``null kernels``: every block's fast path replaced by a function returning constant lists
  (the adapter, the shim and libcosim without the model code: the floor the adapter sets);
* ``kernels timed``: the fast paths wrapped in this thread's CPU clock (reading cost
  subtracted), giving each block's model work per call *inside* libcosim.

The FMUs take ``gyrostab_slave`` from this process's ``sys.modules`` (imported first from
``fmus/``), so the variants patch it before libcosim instantiates them.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_fmus  # noqa: E402


def _patch(variant: str) -> dict:
    """Patch the adapter's fast-path makers for ``variant``; returns the timers (ns, calls)."""
    import gyrostab_slave

    timers: dict = {}
    made = (gyrostab_slave.stepper_for, gyrostab_slave.sampler_for, gyrostab_slave.grid_for)
    if variant == "null kernels":
        def stepper_for(block, p, h):
            result = ([0.0] * len(block.state_names), [0.0] * len(block.output_names))
            return lambda t, x, u: result

        def sampler_for(block, p):
            result = ([0.0] * len(block.state_names), [0.0] * len(block.output_names))
            return lambda t, x, u, rng: result

        def grid_for(block, p, h):
            y = [0.0] * len(block.output_names)
            return lambda t: y
    elif variant == "kernels timed":
        clock = time.thread_time_ns

        def timed(name, call):
            row = timers.setdefault(name, [0, 0])

            def wrapped(*args):
                t0 = clock()
                result = call(*args)
                row[0] += clock() - t0
                row[1] += 1
                return result
            return wrapped

        def stepper_for(block, p, h):
            return timed(block.name, made[0](block, p, h))

        def sampler_for(block, p):
            return timed(block.name, made[1](block, p))

        def grid_for(block, p, h):
            return timed(block.name, made[2](block, p, h))
    else:
        return timers
    gyrostab_slave.stepper_for = stepper_for
    gyrostab_slave.sampler_for = sampler_for
    gyrostab_slave.grid_for = grid_for
    return timers


def _child(variant: str, ssp: str, stop: float) -> None:
    """One libcosim run in this process; prints one JSON line."""
    sys.path[:0] = [str(ROOT / "fmus"), str(ROOT / "tests" / "interop"), str(ROOT)]
    timers = _patch(variant)
    import engines

    clock = time.thread_time_ns
    cost = sorted(clock() - clock() for _ in range(10001))[5000] * -1  # one reading pair
    _, meta = engines.run_libcosim(ssp, "default", stop, bench_fmus.STEP, ["ship.roll"])
    n = round(stop / bench_fmus.STEP)
    per_call = {name: (ns / calls - cost) / 1e3 for name, (ns, calls) in timers.items()}
    print("FLOORS " + json.dumps({"cpu": meta["step_cpu"] / n * 1e6,
                                  "wall": meta["step"] / n * 1e6, "kernels": per_call}))


def floors(stop: float, repeat: int) -> int:
    """The ``--floors`` table (see the module docstring)."""
    print(f"profile_fmus --floors: {time.strftime('%H:%M:%S')} {bench_fmus.load_average()}")
    ours = str(ROOT / "build" / "GyroStabilizer.ssp")
    with tempfile.TemporaryDirectory(prefix="floors_") as tmp:
        passthrough = bench_fmus._load_module("passthrough_build",
                                              ROOT / "bench/passthrough/build.py")
        pass_ssp = str(passthrough.build(Path(tmp) / "passthrough", verbose=False,
                                         shim=False))  # plain pythonfmu, as bench_fmus
        cases = [("ours", ours), ("null kernels", ours), ("kernels timed", ours),
                 ("pass-through", pass_ssp)]
        best: dict[str, dict] = {}
        env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
        for _ in range(repeat):
            for variant, ssp in cases:
                run = subprocess.run([sys.executable, __file__, "--child", variant, ssp,
                                      "--stop", repr(stop)],
                                     capture_output=True, text=True, env=env, check=False)
                line = next((ln for ln in run.stdout.splitlines()
                             if ln.startswith("FLOORS ")), None)
                if line is None:
                    raise RuntimeError(f"{variant}: {run.stderr[-600:]}")
                got = json.loads(line.split(" ", 1)[1])
                old = best.setdefault(variant, got)
                for key in ("cpu", "wall"):
                    old[key] = min(old[key], got[key])
                for name, us in got["kernels"].items():
                    old["kernels"][name] = min(old["kernels"][name], us)
    print(f"after: {bench_fmus.load_average()}")
    floor = best["pass-through"]
    print(f"\nlibcosim inline, {stop:g} s runs, best of {repeat}, µs per step of the stepping")
    print(f"{'variant':15s} {'CPU':>7s} {'÷ pass':>7s} {'wall':>7s} {'÷ pass':>7s}")
    for variant, row in best.items():
        print(f"{variant:15s} {row['cpu']:7.1f} {row['cpu'] / floor['cpu']:7.2f} "
              f"{row['wall']:7.1f} {row['wall'] / floor['wall']:7.2f}")
    kernels = best["kernels timed"]["kernels"]
    print("\nmodel work per call inside libcosim (CPU µs, clock reading cost subtracted): "
          + ", ".join(f"{name} {us:.2f}" for name, us in kernels.items())
          + f"; sum {sum(kernels.values()):.2f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--start", type=float, default=40.0,
                        help="profile from this time [s] on (after the controller's ramp)")
    parser.add_argument("--top", type=int, default=30)
    parser.add_argument("--sort", default="tottime")
    parser.add_argument("--floors", action="store_true", help="the libcosim floors table")
    parser.add_argument("--stop", type=float, default=10.0, help="--floors: simulated time")
    parser.add_argument("--repeat", type=int, default=3, help="--floors: runs per variant")
    parser.add_argument("--child", nargs=2, metavar=("VARIANT", "SSP"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        _child(*args.child, args.stop)
        return 0
    if args.floors:
        return floors(args.stop, args.repeat)
    slaves, plan = bench_fmus.coupled_slaves()
    first = round(args.start / bench_fmus.STEP)
    bench_fmus.jacobi(slaves, plan, first)
    profile = cProfile.Profile()
    profile.enable()
    bench_fmus.jacobi(slaves, plan, args.steps, start=first, clock=time.perf_counter_ns)
    profile.disable()
    pstats.Stats(profile).strip_dirs().sort_stats(args.sort).print_stats(args.top)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
