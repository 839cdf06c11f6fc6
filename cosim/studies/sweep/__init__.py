"""Parameter sweeps on dask: ``python -m cosim sweep GRID [options]``.

GRID is a small TOML or JSON file of lists; their Cartesian product is the set of runs::

    base_set = "lqr_1000"     # SSP parameter set / thesis case every run starts from
    stop_time = 180.0         # [s] (default: the base thesis case's)
    baseline = true           # also run controller.mode = "off" (needed for the FFT-area ratio)

    [grid]
    sea_state  = [1, 2, 3]            # Table 2.1 -> wave.hs and the period T
    spectrum   = ["ittc", "pm"]       # ittc: T is the mean period T1; pm/jonswap: T is Tp
    rpm        = [1000, 2000]         # gyro.target_spin_speed
    controller = ["lqr_1000", "pvpi"] # controller parameter sets (gyrostab/data/controller.toml)
    tm         = [1.0, 1.5]           # wave.gain (the thesis's disturbance gain T_M)
    seed       = [2024, 7]            # wave.seed = sensor.seed (or seeds = N at the top)

    [params]                          # any "instance.variable", also lists, also in the product
    "ship.inertia" = [1.82]

By default each run is one dask task, a co-simulation through the six FMUs (loaded inside
the worker process from ``--ssp``, default ``build/GyroStabilizer.ssp``); with ``--fast`` a
task holds up to ``runner.FAST_TASK_POINTS`` runs of the monolithic fast reference, simulated
with their baselines as one vectorised batch (:func:`gyrostab.reference.simulate_batch`; each
run is its single fast run :func:`gyrostab.reference.simulate` bit for bit, same parameters).
Results go to ``DIR/sweep.csv``, one row per run, **appended as each task completes**; a
failed run writes its row with the ``error`` column set and never stops the others. The
default cluster is a :class:`distributed.LocalCluster` of ``--workers`` processes
(one thread each); ``--scheduler ADDRESS`` uses a running scheduler instead (its workers must
see the SSP path and have this package installed).

Seeds: ``seeds = N`` (top level) or ``--seeds N`` (default 11 when the grid has no ``seed``
axis) adds a seed axis: the base set's seed, then 1, 2, ...; a seed sets ``wave.seed`` and
``sensor.seed``. ``DIR/sweep_stats.csv`` then holds, for every combination of the other axes,
mean ± sd over the seeds of each metric, the share of seeds that pass, and the base case's
thesis figures with their distance in sd; the CLI prints it. Which engine produced the
figures (FMUs, or ``--fast``) is in the ``engine`` column and the printed header.

Summary metrics per row (:func:`cosim.studies.summary.summarize`, window = the base thesis case's
operation window, or the last 60 % of a shorter run): roll and precession RMS/MAX [deg],
undamped roll RMS, roll reduction [%], the FFT-area ratio up to
``gyrostab.design.metrics.FFT_AREA_BAND_HZ`` and its pass/fail against 0.15 (the thesis's figure of
merit), the PSD-area ratio ``psd_area_ratio`` (a second figure), wall times [s].
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from .. import DefaultSystem, system_to_run
from .grid import (
    GRID_AXES,
    MAX_SEEDS,
    GridError,
    expand_grid,
    load_grid,
    normalise_grid,
    point_overrides,
    with_seeds,
)
from .runner import run_point, run_sweep
from .table import (
    METRIC_COLUMNS,
    STAT_METRICS,
    format_statistics,
    seed_statistics,
    write_statistics,
)

__all__ = [
    "GRID_AXES",
    "normalise_grid",
    "GridError",
    "load_grid",
    "expand_grid",
    "point_overrides",
    "run_point",
    "run_sweep",
    "METRIC_COLUMNS",
    "with_seeds",
    "seed_statistics",
    "write_statistics",
    "format_statistics",
    "STAT_METRICS",
    "main",
]


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of ``python -m cosim sweep`` (one-line usage errors, exit 2)."""
    from ...command_options import OneLineParser, count, scheduler_address

    parser = OneLineParser(
        prog="python -m cosim sweep",
        description="Run the product of a grid of parameter lists on dask; write sweep.csv.")
    parser.add_argument("grid", type=Path, metavar="GRID", help="grid file (.toml or .json)")
    parser.add_argument("--scheduler", metavar="ADDRESS", type=scheduler_address,
                        help="running dask scheduler, tcp://HOST:PORT (default: a "
                             "LocalCluster)")
    parser.add_argument("--workers", type=count(1, MAX_WORKERS),
                        default=min(2, os.cpu_count() or 1), metavar="N",
                        help="LocalCluster worker processes (default 2)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output directory (default results/sweep-<grid>-<digest> of the "
                             "grid and the options; locked while the sweep lasts, an earlier "
                             "sweep's files moved to DIR/previous-<time>/)")
    parser.add_argument("--fast", action="store_true",
                        help="monolithic reference model instead of the FMUs")
    parser.add_argument("--ssp", type=Path, default=None,
                        help="system (default build/GyroStabilizer.ssp, built when stale)")
    parser.add_argument("--seeds", type=count(1, MAX_SEEDS), default=None, metavar="N",
                        help="seeds per grid point when the grid has no seed axis "
                             "(default 11: the base set's seed, 1, ..., 10)")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the expanded runs and exit")
    return parser


#: Most worker processes of the LocalCluster.
MAX_WORKERS = 256
#: Files ``sweep`` writes into its output directory.
SWEEP_OUTPUTS = ("sweep.csv", "sweep_stats.csv")


def _default_out(args: argparse.Namespace) -> Path:
    """``results/sweep-<grid>-<digest>``: the grid file's content and the options."""
    from ...out_dir import default_out_dir

    try:
        grid_text = args.grid.read_text()
    except (OSError, UnicodeDecodeError):
        grid_text = str(args.grid)
    return default_out_dir(f"sweep-{args.grid.stem}", {
        "grid": grid_text, "fast": args.fast, "seeds": args.seeds,
        "ssp": None if args.ssp is None else str(args.ssp)})


def _iter_lines(points: Sequence[Mapping[str, Any]]) -> Iterator[str]:
    for p in points:
        yield json.dumps({k: v for k, v in p.items()
                          if k not in ("base_set", "step_size", "window", "baseline")})


def main(argv: Sequence[str] | None = None, *, default_ssp: DefaultSystem | None = None
         ) -> int:
    """Entry point of ``python -m cosim sweep``; returns the exit status.

    0: every run succeeded; 1: some runs failed (their rows say why); 2: usage error.
    ``default_ssp`` finds the project's system when neither ``--ssp`` nor ``--fast`` is given
    (the command line passes it; :func:`cosim.studies.system_to_run`).
    """
    args = build_parser().parse_args(argv)
    try:
        grid = load_grid(args.grid)
        if args.seeds is not None and "seed" in grid["grid"] and not grid.get("seeds"):
            raise GridError("--seeds: the grid has its own seed axis")
        from cosim.studies.seeds import DEFAULT_SEED_COUNT

        grid = with_seeds(grid, args.seeds or DEFAULT_SEED_COUNT)
        points = expand_grid(grid)
    except GridError as exc:
        print(f"usage error: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        for line in _iter_lines(points):
            print(line)
        seeds = len(grid["grid"].get("seed", [None]))
        print(f"{len(points)} runs: {len(points) // seeds} grid points x {seeds} seeds",
              file=sys.stderr)
        return 0
    from ...command_options import interrupted
    from ...interrupt import catch_signals, requested
    from ...out_dir import owned_out_dir

    out = args.out if args.out is not None else _default_out(args)
    # stop requests as a flag: the runs done so far and their statistics are kept
    with catch_signals(), owned_out_dir(out, SWEEP_OUTPUTS, command="sweep"):
        ssp = args.ssp
        if not args.fast:
            ssp = system_to_run(ssp, default_ssp)
            _unpack_for_workers(ssp)
        out_csv = out / "sweep.csv"
        print(f"sweep: {len(points)} runs "
              f"({'reference fast' if args.fast else 'FMU co-simulation'}) on "
              f"{args.scheduler or f'a LocalCluster of {args.workers} worker(s)'} -> {out_csv}",
              file=sys.stderr, flush=True)
        rows = run_sweep(points, out_csv, ssp=ssp, fast=args.fast, workers=args.workers,
                         scheduler=args.scheduler)
        failed = [r for r in rows if r.get("status") != "ok"]
        stats = seed_statistics(rows, points)
        stats_csv = write_statistics(stats, out / "sweep_stats.csv")
        signum = requested()
        if signum is not None:
            return interrupted(signum, f"{len(rows)} of {len(points)} runs kept in {out_csv} "
                               f"({len(failed)} failed), their statistics in {stats_csv}")
        for r in failed:
            print(f"run {r.get('run')}: {r.get('error')}", file=sys.stderr)
        engine = "fast monolithic reference" if args.fast else "co-simulation through the FMUs"
        print(f"mean ± sd over the seeds of each point ({engine}):\n"
              + format_statistics(stats))
        print(f"wrote {out_csv} ({len(rows) - len(failed)} ok, {len(failed)} failed) and "
              f"{stats_csv}")
    return 1 if failed else 0


def _unpack_for_workers(ssp: Any) -> None:
    """Load the system here and unpack its archives once: the workers reuse the copies
    (:mod:`cosim.studies.dask_client`), and a bad system is exit 2 before any worker starts."""
    from ...ssp.reader import load_system, unpack_fmus

    unpack_fmus(load_system(ssp))
