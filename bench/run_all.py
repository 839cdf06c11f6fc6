"""Run every ``bench/bench_*.py`` in turn and print their output (``make bench``).

Each benchmark runs in its own interpreter (FMUs built with pythonfmu cannot be instantiated
twice in one process) with the repository root as working directory. Benchmarks print and
never assert; this script exits with status 1 only if one of them crashed.

Usage::

    python bench/run_all.py [NAME ...]     # e.g. ``cosim`` runs only bench_cosim.py
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent
ROOT = BENCH_DIR.parent


def discover(names: list[str] | None = None) -> list[Path]:
    """The benchmark scripts, sorted; ``names`` filters by ``bench_<name>.py``."""
    scripts = sorted(BENCH_DIR.glob("bench_*.py"))
    if names:
        wanted = {n.removeprefix("bench_").removesuffix(".py") for n in names}
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in wanted]
    return scripts


def main(argv: list[str] | None = None) -> int:
    names = list(sys.argv[1:] if argv is None else argv)
    scripts = discover(names)
    if not scripts:
        print(f"no benchmark matches {names} in {BENCH_DIR}", file=sys.stderr)
        return 1
    failed = []
    for script in scripts:
        rel = script.relative_to(ROOT)
        print(f"===== {rel} " + "=" * max(0, 70 - len(str(rel))), flush=True)
        started = time.perf_counter()
        rc = subprocess.run([sys.executable, str(script)], cwd=ROOT).returncode
        elapsed = time.perf_counter() - started
        print(f"----- {rel}: exit {rc} after {elapsed:.1f} s\n", flush=True)
        if rc != 0:
            failed.append(str(rel))
    if failed:
        print("crashed: " + ", ".join(failed), file=sys.stderr)
        return 1
    print(f"{len(scripts)} benchmark(s) run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
