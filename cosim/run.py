"""One call runs a system: :func:`simulate` (load, set up, initialise, run, record, return).

It drives a :class:`~cosim.execution.Execution` with a :class:`~cosim.observers.Recorder` (and,
with ``out_dir``, a :class:`~cosim.observers.RecorderStream`) and an optional scenario, and
returns its :class:`~cosim.result.SimulationResult`; the error contract is the execution's.
"""

from __future__ import annotations

import pathlib
import time as _time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from .algorithms import Algorithm
from .core import DEFAULT_MAX_STEPS
from .execution import Execution
from .manipulators import Event, Scenario, load_scenario, parse_event
from .observers import Observer, Recorder
from .result import SimulationResult
from .slave import Slave
from .ssp.parameter_values import ParamValue
from .ssp.system import System

__all__ = ["simulate"]


def simulate(
    system_or_path: System | str | pathlib.Path,
    *,
    parameter_set: str | None = None,
    params: Mapping[str, ParamValue] | None = None,
    start_time: float | None = None,
    stop_time: float | None = None,
    step_size: float | None = None,
    algorithm: str | Algorithm = "jacobi",
    scenario: Scenario | str | pathlib.Path | Sequence[Event | str] | None = None,
    record: Iterable[str] = ("*",),
    record_every: int = 1,
    progress: Callable[[float, float], None] | None = None,
    out_dir: str | pathlib.Path | None = None,
    flush_interval: float = 1.0,
    real_time: float | None = None,
    observers: Sequence[Observer] = (),
    tolerance: float = 1e-10,
    max_iterations: int = 20,
    init_tolerance: float = 1e-10,
    init_max_iterations: int = 50,
    strict_init: bool = False,
    visibility: str = "end",
    order: Sequence[str] | None = None,
    slaves: Mapping[str, Slave] | None = None,
    logging_on: bool = True,
    log_callback: Callable[[str, str, str, str], None] | None = None,
    core: bool | None = None,
    core_max_steps: int = DEFAULT_MAX_STEPS,
) -> SimulationResult:
    """Run a system from start to stop time and return what was recorded.

    Parameters
    ----------
    system_or_path : System, str or pathlib.Path
        ``.ssp``, SSP directory, ``.ssd`` or a loaded :class:`System`.
    parameter_set : str, optional
        Named SSP parameter set, e.g. ``"pvpi_1000"`` (``None``: the first set of each
        component, which is ``default`` in ``build/GyroStabilizer.ssp``).
    params : mapping ``"instance.variable"`` -> value, optional
        Parameter (or input start) values applied after the set, SI units
        (``{"wave.gain": 1.25, "controller.mode": "off"}``).
    start_time, stop_time : float, optional
        [s]; default from the SSD's ``DefaultExperiment``.
    step_size : float, optional
        Communication (base) step ``h`` [s]; default the SSP's ``baseStepSize`` (1 ms).
    algorithm : {"jacobi", "gauss-seidel", "iterative"} or Algorithm
        Coupling algorithm (see :class:`~cosim.execution.Execution`).
    scenario : Scenario, path, or sequence of Event / ``"T:inst.var=value"`` strings
        Timed events (faults, set-point changes).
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
    real_time : float, optional
        Pace the run to the wall clock at this many simulated seconds per wall second
        (:class:`cosim.pacing.RealTimePacer`; ``1.0`` = real time); the deadline misses and
        the worst lateness are in ``result.meta["real_time"]``. Default: as fast as possible.
    observers : sequence of Observer
        More observers, attached after the recorder (and its stream): e.g. a second
        :class:`~cosim.observers.Recorder` of a few signals at every step while
        ``record_every`` thins the result (the stepping core fills every plain recorder).
    tolerance, max_iterations, init_tolerance, init_max_iterations, strict_init, visibility,
    order, slaves, logging_on, log_callback, core, core_max_steps
        As for :class:`~cosim.execution.Execution` (the iterative algorithm's convergence
        test, the initialisation fixed point, decimated outputs' visibility, the Gauss-Seidel
        order, given slaves, FMU logging, the compiled stepping core).

    Returns
    -------
    SimulationResult
        ``result.time`` [s], ``result["ship.roll"]`` (SI), ``result.units``,
        ``result.to_pandas()``; the figures of the CLI's summary:
        :func:`cosim.studies.summarize`.

    Raises
    ------
    FMUError
        An FMU failed (after the partial results were written and all FMUs freed); the
        partial result is attached as ``exc.partial_result``.
    ValueError
        No stop time, a bad step size, or a bad ``real_time`` factor.
    """
    pacer = None
    if real_time is not None:
        from .pacing import RealTimePacer

        pacer = RealTimePacer(real_time)
    t_start = _time.perf_counter()
    execution = Execution(
        system_or_path, parameter_set=parameter_set, params=params, start_time=start_time,
        stop_time=stop_time, step_size=step_size, algorithm=algorithm, tolerance=tolerance,
        max_iterations=max_iterations, init_tolerance=init_tolerance,
        init_max_iterations=init_max_iterations, strict_init=strict_init,
        visibility=visibility, order=order, slaves=slaves, out_dir=out_dir,
        logging_on=logging_on, log_callback=log_callback, core=core,
        core_max_steps=core_max_steps)
    if execution.stop_time is None:
        execution.close()
        raise ValueError("no stop time: pass stop_time= or set DefaultExperiment stopTime")
    recorder = Recorder(record, every=record_every)
    try:
        execution.add_observer(recorder)
        if pacer is not None:
            execution.add_observer(pacer)
        for observer in observers:
            execution.add_observer(observer)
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
