"""Running a sweep on dask: tasks of grid points, each row appended to the CSV as it completes.

:func:`run_point` runs one point (and its undamped baseline) through the FMUs or, with
``fast``, the monolithic reference, and never raises: a failure is a row with
``status = "error"``. :func:`run_points_fast` runs several points of the fast reference as one
vectorised batch (:func:`gyrostab.reference.simulate_batch`, each run bit for bit its single
fast run, so the rows are those of :func:`run_point`). :func:`run_sweep` submits the points to
a ``distributed`` cluster: one task per point through the FMUs, tasks of up to
:data:`FAST_TASK_POINTS` points with ``fast``.
"""

from __future__ import annotations

import csv
import math
import os
import sys
import time as _time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gyrostab.recorded import RecordedRun

from ..dask_client import dask_client
from ..run_errors import failure_text
from .grid import GridError, point_overrides
from .table import csv_cell, csv_header

__all__ = ["FAST_TASK_POINTS", "run_point", "run_points_fast", "run_sweep"]

#: Most grid points per task of a fast sweep (one batch of twice as many runs with their
#: baselines); a shorter sweep is cut into one task per worker. A batch's step costs nearly
#: as much for 64 runs as for 128 (numpy's per-call cost dominates), so cutting it finer than
#: the workers need only adds work (128 points cut into 4 tasks for 2 workers ran 1.17x as
#: fast as 2 tasks on 1 worker; docs/performance.md).
FAST_TASK_POINTS = 64


_SIGNALS = ("ship.roll", "motor.precession")


def _simulate_one(point: Mapping[str, Any], overrides: Mapping[str, Any], ssp: str | None,
                  fast: bool) -> RecordedRun:
    """One run of the point: the reference's :class:`~gyrostab.reference.Result` (``fast``)
    or the master's :class:`~cosim.SimulationResult` of the two signals the row needs."""
    from gyrostab import parameters

    set_name = point["base_set"]
    case = parameters.thesis_case(set_name)
    stop = point["stop_time"] if point["stop_time"] is not None else case.stop_time
    # the point's parameters as assembled (the controller's design plant follows the ship)
    params = case.params.with_overrides(dict(overrides))
    if fast:
        from gyrostab import reference

        try:
            return reference.simulate(params, float(stop), engine="fast")
        except ImportError:  # the vectorised fast path is not installed: exact oracle
            return reference.simulate(params, float(stop), engine="oracle")
    from cosim.run import simulate

    if ssp is None:
        raise GridError("sweep: an SSP is required for co-simulation (or use --fast)")
    # the FMUs see the point's overrides and what they move with them (the design plant)
    fmu_overrides = {**overrides, **params.differences(case.params)}
    return simulate(ssp, parameter_set=set_name, params=fmu_overrides, stop_time=float(stop),
                    step_size=point.get("step_size"), record=_SIGNALS)



def _row_of(point: Mapping[str, Any], fast: bool) -> dict[str, Any]:
    """The identifying columns of a point's row (axis values, engine, worker)."""
    row: dict[str, Any] = {k: v for k, v in point.items()
                           if k not in ("base_set", "stop_time", "step_size", "window",
                                        "baseline")}
    row["engine"] = "reference-fast" if fast else "fmu"
    row["worker"] = f"{os.uname().nodename}:{os.getpid()}"
    return row


def _summarised(row: dict[str, Any], point: Mapping[str, Any], damped: Any, baseline: Any,
                wall: float, baseline_wall: float | None) -> dict[str, Any]:
    """``row`` with the summary figures of the point's runs (status ok)."""
    from cosim.studies import summary
    from gyrostab import parameters

    window = tuple(point["window"]) if point.get("window") else None
    s = summary.summarize(damped, baseline=baseline, window=window,
                          thesis_case=parameters.thesis_case(point["base_set"]))
    row.update(status="ok", error="")
    for key in ("fft_area_ratio", "passed", "psd_area_ratio", "roll_rms_deg", "roll_max_deg",
                "precession_rms_deg", "precession_max_deg", "baseline_roll_rms_deg",
                "roll_reduction_percent", "baseline_wall_time"):
        row[key] = s.get(key)
    row["window"] = "{:g}-{:g}".format(*s["window"])
    row["wall_time"] = round(wall, 3)
    if baseline_wall is not None:
        row["baseline_wall_time"] = round(baseline_wall, 3)
    return row


def run_point(point: Mapping[str, Any], ssp: str | None = None, fast: bool = False
              ) -> dict[str, Any]:
    """Run one grid point (and its undamped baseline) and return its CSV row.

    Never raises: any failure (bad parameter, FMU error, non-finite state) is returned as a
    row with ``status = "error"`` and the one-line ``error``.

    Parameters
    ----------
    point : dict
        One element of :func:`expand_grid`.
    ssp : str, optional
        System file for co-simulation (required unless ``fast``).
    fast : bool
        Use the monolithic :mod:`gyrostab.reference` model instead of the FMUs.
    """
    row = _row_of(point, fast)
    started = _time.perf_counter()
    try:
        overrides = point_overrides(point)
        damped = _simulate_one(point, overrides, ssp, fast)
        baseline = None
        if point.get("baseline", True):
            baseline = _simulate_one(point, {**overrides, "controller.mode": "off"}, ssp, fast)
        return _summarised(row, point, damped, baseline, damped.wall_time,
                           None if baseline is None else baseline.wall_time)
    except Exception as exc:  # the row records it; the sweep goes on
        row.update(status="error", error=failure_text(exc),
                   wall_time=round(_time.perf_counter() - started, 3))
        return row


def run_points_fast(points: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The rows of several grid points by the fast reference, one vectorised batch per stop
    time: the points' runs and their baselines together (rows as :func:`run_point`'s).

    Never raises: a point whose parameters are bad gets its error row; a batch that fails (a
    run's state became non-finite) is run again point by point, so that only the failing
    points get error rows. ``wall_time`` and ``baseline_wall_time`` are the batch's wall time
    shared equally among its runs.
    """
    from gyrostab import parameters, reference

    rows: list[dict[str, Any]] = []
    groups: dict[tuple[float, float], list[tuple[Mapping[str, Any], Any, Any]]] = {}
    for point in points:
        try:
            overrides = point_overrides(point)
            case = parameters.thesis_case(point["base_set"])
            stop = float(point["stop_time"] if point["stop_time"] is not None
                         else case.stop_time)
            # the point's parameters as assembled (the design plant follows the ship)
            damped = case.params.with_overrides(dict(overrides))
            baseline = (case.params.with_overrides({**overrides, "controller.mode": "off"})
                        if point.get("baseline", True) else None)
        except Exception as exc:  # the row records it; the sweep goes on
            rows.append({**_row_of(point, True), "status": "error", "error": failure_text(exc)})
            continue
        key = (stop, damped.controller.sample_period)
        groups.setdefault(key, []).append((point, damped, baseline))
    for (stop, _), jobs in groups.items():
        runs = [d for _, d, _ in jobs] + [b for _, _, b in jobs if b is not None]
        started = _time.perf_counter()
        try:
            batch = reference.simulate_batch(runs, stop, engine="vectorised", signals=_SIGNALS,
                                             processes=1)
        except Exception:  # one failing run fails the batch: run the points one by one
            rows += [run_point(point, None, True) for point, _, _ in jobs]
            continue
        share = (_time.perf_counter() - started) / len(runs)
        n_base = len(jobs)
        for i, (point, _, baseline) in enumerate(jobs):
            row = _row_of(point, True)
            try:
                base_run = None
                if baseline is not None:
                    base_run = batch.run(n_base)
                    n_base += 1
                rows.append(_summarised(row, point, batch.run(i), base_run, share,
                                        None if baseline is None else share))
            except Exception as exc:
                row.update(status="error", error=failure_text(exc), wall_time=round(share, 3))
                rows.append(row)
    return rows


def _progress(done: int, total: int, failed: int, started: float, stream: Any) -> None:
    elapsed = _time.perf_counter() - started
    width = 30
    filled = int(width * done / total) if total else width
    eta = elapsed / done * (total - done) if done else float("nan")
    eta_text = f"ETA {eta:.0f} s" if math.isfinite(eta) else "ETA ?"
    end = "\n" if done == total or not getattr(stream, "isatty", lambda: False)() else "\r"
    print(f"sweep [{'#' * filled}{'.' * (width - filled)}] {done}/{total} "
          f"({failed} failed) {elapsed:.0f} s, {eta_text}", end=end, file=stream, flush=True)


def run_sweep(
    points: Sequence[Mapping[str, Any]],
    out_csv: str | Path,
    *,
    ssp: str | Path | None = None,
    fast: bool = False,
    workers: int = 2,
    scheduler: str | None = None,
    stream: Any = None,
) -> list[dict[str, Any]]:
    """Run the points as dask tasks; append each row to ``out_csv`` when its task completes.

    Through the FMUs each point is one task (:func:`run_point`); with ``fast`` a task holds
    up to :data:`FAST_TASK_POINTS` points, one task per worker when the sweep is shorter
    (:func:`run_points_fast`).

    Parameters
    ----------
    points : sequence of dict
        From :func:`expand_grid`.
    out_csv : path
        CSV file (created with its header; rows appended in completion order).
    ssp : path, optional
        System for co-simulation (required unless ``fast``).
    fast : bool
        Monolithic reference model instead of the FMUs.
    workers : int
        Worker processes of the LocalCluster (ignored with ``scheduler``).
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:8786``).
    stream : text stream, optional
        Progress output (default stderr).

    Returns
    -------
    list of dict
        The rows, in completion order; after a stop request (:mod:`cosim.interrupt`) the rows
        of the runs done until then, the others cancelled.

    Raises
    ------
    WriteError
        ``out_csv`` could not be written.
    """
    from distributed import as_completed

    from ...errors import WriteError
    from ...interrupt import requested

    stream = stream if stream is not None else sys.stderr
    if not fast and ssp is None:
        raise GridError("sweep: an SSP is required for co-simulation (or use --fast)")
    out_csv = Path(out_csv)
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    header = csv_header(points)
    rows: list[dict[str, Any]] = []
    started = _time.perf_counter()
    with dask_client(workers, scheduler) as client:
        ssp_text = None if ssp is None else str(Path(ssp).resolve())
        tag = f"{os.getpid()}-{id(points)}"
        if fast:  # tasks of several points, each one vectorised batch
            workers_now = max(1, len(client.scheduler_info().get("workers", {})) or workers)
            size = max(1, min(FAST_TASK_POINTS, math.ceil(len(points) / workers_now)))
            tasks = [[dict(p) for p in points[i:i + size]]
                     for i in range(0, len(points), size)]
            futures = [client.submit(run_points_fast, task, pure=False,
                                     key=f"sweep-fast-{task[0]['run']}-{tag}")
                       for task in tasks]
            by_key = {f.key: task for f, task in zip(futures, tasks, strict=True)}
        else:
            futures = [client.submit(run_point, dict(p), ssp_text, fast, pure=False,
                                     key=f"sweep-run-{p['run']}-{tag}")
                       for p in points]
            by_key = {f.key: [dict(p)] for f, p in zip(futures, points, strict=True)}
        try:
            with out_csv.open("w", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=header, extrasaction="ignore")
                writer.writeheader()
                fh.flush()
                failed = 0
                _progress(0, len(points), 0, started, stream)
                pending = as_completed(futures)
                while not pending.is_empty():
                    if requested() is not None:  # a stop request: the rows so far are kept
                        client.cancel([f for f in futures if not f.done()])
                        break
                    if not pending.has_ready():
                        _time.sleep(0.1)
                        continue
                    for fut in pending.next_batch(block=False):
                        try:
                            result = fut.result()
                            done = result if isinstance(result, list) else [result]
                        except Exception as exc:  # the worker itself died / the task was lost
                            done = [{**{k: v for k, v in point.items() if k in header},
                                     "status": "error", "error": failure_text(exc)}
                                    for point in by_key[fut.key]]
                        for row in done:
                            failed += row.get("status") != "ok"
                            writer.writerow({k: csv_cell(row.get(k)) for k in header})
                            rows.append(row)
                        fh.flush()
                        _progress(len(rows), len(points), failed, started, stream)
        except OSError as exc:  # a full disk: named, never reported as written
            raise WriteError.wrap(exc, out_csv) from exc
    return rows
