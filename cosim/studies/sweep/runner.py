"""Running a sweep on dask: one task per grid point, each row appended to the CSV as it completes.

:func:`run_point` runs one point (and its undamped baseline) through the FMUs or, with
``fast``, the monolithic reference, and never raises: a failure is a row with
``status = "error"``. :func:`run_sweep` submits every point to a ``distributed`` cluster.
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

__all__ = ["run_point", "run_sweep"]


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
    from cosim.studies import summary
    from gyrostab import parameters

    row: dict[str, Any] = {k: v for k, v in point.items()
                           if k not in ("base_set", "stop_time", "step_size", "window",
                                        "baseline")}
    row["engine"] = "reference-fast" if fast else "fmu"
    row["worker"] = f"{os.uname().nodename}:{os.getpid()}"
    started = _time.perf_counter()
    try:
        overrides = point_overrides(point)
        damped = _simulate_one(point, overrides, ssp, fast)
        baseline = None
        if point.get("baseline", True):
            baseline = _simulate_one(point, {**overrides, "controller.mode": "off"}, ssp, fast)
        window = tuple(point["window"]) if point.get("window") else None
        s = summary.summarize(damped, baseline=baseline, window=window,
                              thesis_case=parameters.thesis_case(point["base_set"]))
    except Exception as exc:  # the row records it; the sweep goes on
        row.update(status="error", error=failure_text(exc),
                   wall_time=round(_time.perf_counter() - started, 3))
        return row
    row.update(status="ok", error="")
    for key in ("fft_area_ratio", "passed", "psd_area_ratio", "roll_rms_deg", "roll_max_deg",
                "precession_rms_deg", "precession_max_deg", "baseline_roll_rms_deg",
                "roll_reduction_percent", "baseline_wall_time"):
        row[key] = s.get(key)
    row["window"] = "{:g}-{:g}".format(*s["window"])
    row["wall_time"] = round(damped.wall_time, 3)
    if baseline is not None:
        row["baseline_wall_time"] = round(baseline.wall_time, 3)
    return row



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
    """Run every point as one dask task; append each row to ``out_csv`` when it completes.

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
        The rows, in completion order.
    """
    from distributed import as_completed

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
        futures = [client.submit(run_point, dict(p), ssp_text, fast, pure=False,
                                 key=f"sweep-run-{p['run']}-{os.getpid()}-{id(points)}")
                   for p in points]
        by_key = {f.key: p for f, p in zip(futures, points, strict=True)}
        with out_csv.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=header, extrasaction="ignore")
            writer.writeheader()
            fh.flush()
            failed = 0
            _progress(0, len(points), 0, started, stream)
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except Exception as exc:  # the worker itself died / the task was lost
                    point = by_key[fut.key]
                    row = {k: v for k, v in point.items() if k in header}
                    row.update(status="error", error=failure_text(exc))
                failed += row.get("status") != "ok"
                writer.writerow({k: csv_cell(row.get(k)) for k in header})
                fh.flush()
                rows.append(row)
                _progress(len(rows), len(points), failed, started, stream)
    return rows
