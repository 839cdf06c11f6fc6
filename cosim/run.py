"""One call runs a system: :func:`simulate` (load, set up, initialise, run, record, return).

It drives a :class:`~cosim.execution.Execution` with a :class:`~cosim.observers.Recorder` (and,
with ``out_dir``, a :class:`~cosim.observers.RecorderStream`) and an optional scenario, and
returns its :class:`~cosim.result.SimulationResult`; the error contract is the execution's.
"""

from __future__ import annotations

import pathlib
import time as _time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from .execution import Execution
from .manipulators import Event, Scenario, load_scenario, parse_event
from .observers import Recorder
from .result import SimulationResult
from .ssp.system import System

__all__ = ["simulate"]


def simulate(
    system_or_path: System | str | pathlib.Path,
    *,
    scenario: Scenario | str | pathlib.Path | Sequence[Event | str] | None = None,
    record: Iterable[str] = ("*",),
    record_every: int = 1,
    progress: Callable[[float, float], None] | None = None,
    out_dir: str | pathlib.Path | None = None,
    flush_interval: float = 1.0,
    **options: Any,
) -> SimulationResult:
    """Run a system from start to stop time and return what was recorded.

    Parameters
    ----------
    system_or_path : System, str or pathlib.Path
        ``.ssp``, SSP directory, ``.ssd`` or a loaded :class:`System`.
    scenario : Scenario, path, or sequence of Event / ``"T:inst.var=value"`` strings
    record : iterable of str
        Glob patterns of variables to record (default every signal).
    record_every : int
        Record every k-th step.
    progress : callable, optional
        ``progress(fraction, time)`` about every 1 %.
    out_dir : path, optional
        Write ``results.csv`` and ``meta.json`` there (also, partially, on failure or a stop
        request). ``results.csv`` is streamed while the run goes on (see
        :mod:`cosim.results_file`).
    flush_interval : float
        With ``out_dir``: simulated seconds [s] between two appends to the results file.
    **options
        The parameters of :class:`~cosim.execution.Execution` (``parameter_set``,
        ``params``, ``start_time``, ``stop_time``, ``step_size``, ``algorithm``,
        ``tolerance``, ``max_iterations``, ``visibility``, ``order``, ``init_tolerance``,
        ``strict_init``, ``slaves``, ``logging_on``, ...), documented there once.

    Returns
    -------
    SimulationResult

    Raises
    ------
    FMUError
        An FMU failed (after the partial results were written and all FMUs freed); the
        partial result is attached as ``exc.partial_result``.
    """
    t_start = _time.perf_counter()
    execution = Execution(system_or_path, out_dir=out_dir, **options)
    if execution.stop_time is None:
        execution.close()
        raise ValueError("no stop time: pass stop_time= or set DefaultExperiment stopTime")
    recorder = Recorder(record, every=record_every)
    try:
        execution.add_observer(recorder)
        if out_dir is not None:  # after the recorder: it streams the recorder's rows
            from .observers import RecorderStream

            execution.add_observer(RecorderStream(recorder, pathlib.Path(out_dir) /
                                                  "results.csv", flush_interval=flush_interval))
        sc = _as_scenario(scenario)
        if sc is not None:
            execution.add_manipulator(sc)
        execution.setup()
        execution.initialize()
        execution.simulate_until(None, progress=progress)
    except BaseException as exc:
        if execution.slaves_alive:
            execution._fail(exc)
        partial = execution.result()
        partial.meta["wall_time"] = _time.perf_counter() - t_start
        try:
            exc.partial_result = partial  # type: ignore[attr-defined]
        except Exception:  # pragma: no cover
            pass
        raise
    execution.close()
    result = execution.result()
    result.meta["wall_time"] = _time.perf_counter() - t_start
    if out_dir is not None:
        result.write(out_dir, csv=False)  # results.csv: streamed and closed by RecorderStream
    return result


def _as_scenario(scenario: Any) -> Scenario | None:
    if scenario is None:
        return None
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (str, pathlib.Path)):
        return load_scenario(scenario)
    events = [parse_event(e) if isinstance(e, str) else e for e in scenario]
    return Scenario(events, name="events")
