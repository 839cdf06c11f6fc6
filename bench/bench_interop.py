"""Time the same SSP in every engine and in our master; print per-step wall times and ratios.

    python bench/bench_interop.py [SSP] [--stop 10] [--set default] [--repeat 1]

Each engine runs in a fresh child process, one after the other (never two at once), through
the interop harness ``tests/interop/engines.py``, recording roll and precession at every step
as the interop tests do. Printed per engine:

* ``step µs``: wall time of the stepping alone, per macro step (load and initialisation
  excluded; our master reports its own ``run_time``; fmpy's ``simulate_ssp`` and the ecos CLI
  are timed as one call, so their figure includes loading);
* ``cpu µs``: CPU time (user + system, children included) of the same span per step, the
  better figure on a shared machine;
* ``total µs``: the whole child process per macro step (interpreter start, imports, FMU
  loading, stepping, teardown);
* ``÷ libcosim``: ``step µs`` relative to libcosim inline (``numWorkerThreads="0"``).

Goal: our master at least as fast per step as libcosim inline (ratio <= 1). The script only
prints figures; it never asserts.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "interop"))

import engines  # noqa: E402  (the interop harness)

#: (label, engine, options) in the order printed.
CASES = (
    ("master (jacobi)", "master", {}),
    ("libcosim inline", "libcosim", {}),
    ("libcosim thread pool", "libcosim", {"worker_pool": True}),
    ("ecospy, 1 CPU", "ecospy", {}),
    ("ecospy, all CPUs", "ecospy", {"pin": False}),
    ("ecos CLI", "ecos_cli", {"stop_margin": 0.0005}),
    ("fmpy simulate_ssp", "fmpy", {}),
)
VARIABLES = ["ship.roll", "motor.precession"]


def main(argv: list[str] | None = None) -> int:
    """Run every case, print the table; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ssp", nargs="?", default=str(ROOT / "build" / "GyroStabilizer.ssp"))
    parser.add_argument("--stop", type=float, default=10.0, help="simulated time [s]")
    parser.add_argument("--step", type=float, default=1e-3, help="communication step [s]")
    parser.add_argument("--set", default="default", dest="set_name")
    parser.add_argument("--repeat", type=int, default=1, help="runs per case (median shown)")
    parser.add_argument("--only", action="append", default=None,
                        help="run only cases whose label contains this text")
    args = parser.parse_args(argv)
    n_steps = round(args.stop / args.step)
    print(f"{args.ssp}: set {args.set_name!r}, {args.stop:g} s at {args.step:g} s "
          f"({n_steps} steps), median of {args.repeat}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_interop_") as work:
        for label, engine, options in CASES:
            if args.only and not any(text in label for text in args.only):
                continue
            steps, cpus, totals, note = [], [], [], ""
            for k in range(args.repeat):
                out = pathlib.Path(work, f"{engine}_{k}.npz")
                run = engines.run(engine, args.ssp, args.set_name, args.stop, args.step,
                                  VARIABLES, out, **options)
                meta = run.get("meta", {})
                if run["returncode"] != 0 or meta.get("returncode", 0) != 0:
                    note = (f"FAILED rc {run['returncode']}/{meta.get('returncode')}: "
                            f"{(meta.get('stderr') or run['stderr']).strip()[-120:]}")
                    break
                steps.append(meta["step"] / n_steps * 1e6)
                cpus.append(meta.get("step_cpu", float("nan")) / n_steps * 1e6)
                totals.append(run["wall"] / n_steps * 1e6)
            rows.append((label, statistics.median(steps) if steps else None,
                         statistics.median(cpus) if cpus else None,
                         statistics.median(totals) if totals else None, note))
            print(f"  ran {label}", file=sys.stderr)
    reference = next((r[1] for r in rows if r[0] == "libcosim inline" and r[1]), None)
    cpu_reference = next((r[2] for r in rows if r[0] == "libcosim inline" and r[2]), None)
    print(f"{'engine':24s} {'step µs':>9s} {'cpu µs':>9s} {'total µs':>9s} {'÷ libcosim':>10s}"
          f" {'cpu ÷':>6s}")
    for label, step, cpu, total, note in rows:
        if step is None:
            print(f"{label:24s} {note}")
            continue
        ratio = f"{step / reference:10.2f}" if reference else f"{'-':>10s}"
        cpu_ratio = f"{cpu / cpu_reference:6.2f}" if cpu_reference else f"{'-':>6s}"
        print(f"{label:24s} {step:9.1f} {cpu:9.1f} {total:9.1f} {ratio} {cpu_ratio}")
    master = next((r for r in rows if r[0].startswith("master") and r[1]), None)
    if master and reference:
        verdict = "meets" if master[1] <= reference else "misses"
        print(f"our master / libcosim inline = {master[1] / reference:.2f} per step wall, "
              f"{master[2] / cpu_reference:.2f} CPU ({verdict} the goal <= 1)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
