"""Execution: a co-simulation run under stepwise control (the master's central class).

:class:`Execution` — ``setup()``, ``initialize()``, ``step(n)``, ``simulate_until(t)``,
get/set/override by ``"instance.variable"``, observers (an :class:`~cosim.interfaces.Observable`
view) and manipulators (a :class:`~cosim.interfaces.Manipulable` view), ``result()``,
``close()``; a context manager. The one-call run is :func:`cosim.run.simulate`, the result
:class:`cosim.result.SimulationResult`. This module holds the life cycle (set-up,
initialisation, stepping, result, failure, close); the access by name and the exchange it
builds are :mod:`cosim.execution_access`, the use of the compiled core
:mod:`cosim.execution_core`, the conversion of given values :mod:`cosim.parameter_values`.

Time is kept as the integer base-step count ``n``; ``current_time = t0 + n·h``.

Error contract: when any call fails, the execution finishes its observers, writes the results
recorded so far (if ``out_dir`` is set), terminates and frees every FMU, and re-raises. FMU
failures are :class:`~cosim.slave.FMUError` naming the instance, the FMI function, the time and
the FMU's last log lines. A slave that ends the simulation itself (``fmi2Discard`` +
``fmi2Terminated``) stops the run early without an error; ``result.meta["terminated_by"]``
names it.
"""

from __future__ import annotations

import math
import pathlib
import time as _time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .algorithms import (
    Algorithm,
    ConvergenceWarning,
    IterativeJacobiAlgorithm,
    initialize_coupled,
    make_algorithm,
)
from .core import DEFAULT_MAX_STEPS, CorePlan
from .exchange import Exchange
from .execution_core import CoreStepping
from .fmu_slave import FMUSlave
from .manipulators import Manipulator, Scenario
from .observers import Observer, Recorder, RecorderStream
from .parameter_values import ParamValue, run_parameter_values
from .result import SimulationResult
from .schedule import decimation_factors
from .slave import FMUError, FMUTerminated, Slave
from .ssp import load_system
from .system import System

__all__ = ["Execution"]


class Execution(CoreStepping):
    """A co-simulation run under stepwise control.

    Parameters
    ----------
    system : System, str or pathlib.Path
        A loaded system or a path for :func:`cosim.load_system`.
    parameter_set : str, optional
        Named SSP parameter set (``None``/``""`` = the first set of each component).
    params : mapping ``"instance.variable"`` -> value, optional
        Parameter (or input start) values applied after the set.
    start_time, stop_time : float, optional
        [s]; default from ``ssd:DefaultExperiment`` (stop may stay ``None`` for stepwise use).
    step_size : float, optional
        Base step ``h`` [s]; default ``osp:FixedStepAlgorithm baseStepSize``, else the
        smallest step-size hint.
    algorithm : {"jacobi", "gauss-seidel", "iterative"} or Algorithm
    tolerance, max_iterations : float, int
        Convergence test and cap of the iterative algorithm (per step).
    init_tolerance, init_max_iterations : float, int
        Same for the initialisation fixed point.
    strict_init : bool
        Raise (instead of warning) when initialisation does not converge.
    visibility : {"end", "start"}
        Output visibility of decimated slaves: libcosim (end of the slow step, default) or
        ecos (start).
    order : sequence of str, optional
        Gauss-Seidel order (default :func:`cosim.schedule.gauss_seidel_order`).
    slaves : mapping instance -> Slave, optional
        Use these slaves instead of instantiating the components' FMUs (tests).
    out_dir : path, optional
        Where ``results.csv`` / ``meta.json`` go when the run ends or fails.
    logging_on : bool
        ``loggingOn`` of ``fmi2Instantiate`` (default on: pythonfmu forwards FMU log messages
        only then).
    log_callback : callable, optional
        ``(instance, status, category, message)`` for every FMU log message.
    core : bool, optional
        Stepping core (:mod:`cosim.core`): ``None`` (default) uses it when it can be built and
        handles the run (Jacobi / Gauss-Seidel on FMU slaves), else steps in Python with the
        reason in ``meta["stepping_notice"]``; ``True`` requires it (also for Python slaves,
        through callbacks; ``RuntimeError`` if unavailable); ``False`` steps in Python.
        ``meta["stepping"]`` says which was used.
    core_max_steps : int
        Most base steps per call into the core (the longest time between two checks for a
        stop request; the streaming result writer is fed at every hand-back).
    """

    def __init__(
        self,
        system: System | str | pathlib.Path,
        *,
        parameter_set: str | None = None,
        params: Mapping[str, ParamValue] | None = None,
        start_time: float | None = None,
        stop_time: float | None = None,
        step_size: float | None = None,
        algorithm: str | Algorithm = "jacobi",
        tolerance: float = 1e-10,
        max_iterations: int = 20,
        init_tolerance: float = 1e-10,
        init_max_iterations: int = 50,
        strict_init: bool = False,
        visibility: str = "end",
        order: Sequence[str] | None = None,
        slaves: Mapping[str, Slave] | None = None,
        out_dir: str | pathlib.Path | None = None,
        logging_on: bool = True,
        log_callback: Callable[[str, str, str, str], None] | None = None,
        core: bool | None = None,
        core_max_steps: int = DEFAULT_MAX_STEPS,
    ) -> None:
        self.system = system if isinstance(system, System) else load_system(system)
        sysm = self.system
        self.parameter_set = parameter_set or ""
        self._param_values, self.meta_components_without_set = run_parameter_values(
            sysm, parameter_set, params)
        self.start_time = float(sysm.default_experiment.start_time
                                if start_time is None else start_time)
        stop = sysm.default_experiment.stop_time if stop_time is None else stop_time
        self.stop_time = None if stop is None else float(stop)
        hints = {c.name: c.step_size_hint for c in sysm.components.values()}
        if step_size is None:
            step_size = sysm.base_step_size
        if step_size is None:
            given = [h for h in hints.values() if h is not None]
            step_size = min(given) if given else None
        if step_size is None:
            raise ValueError(f"system {sysm.name!r} gives no step size: pass step_size= or add "
                             "an osp:FixedStepAlgorithm baseStepSize annotation")
        if not (isinstance(step_size, (int, float)) and math.isfinite(step_size)
                and step_size > 0):
            raise ValueError(f"step_size must be a positive number, got {step_size!r}")
        self.step_size = float(step_size)
        self.decimation = decimation_factors(self.step_size, hints)
        if self.stop_time is not None:
            if self.stop_time <= self.start_time:
                raise ValueError(f"stop_time {self.stop_time} must be > start_time "
                                 f"{self.start_time}")
            self.total_steps: int | None = math.ceil(
                (self.stop_time - self.start_time) / self.step_size - 1e-9)
        else:
            self.total_steps = None
        self.algorithm = make_algorithm(algorithm, tolerance=tolerance,
                                        max_iterations=max_iterations, visibility=visibility,
                                        order=order)
        self.init_tolerance = float(init_tolerance)
        self.init_max_iterations = int(init_max_iterations)
        self.strict_init = strict_init
        self.out_dir = None if out_dir is None else pathlib.Path(out_dir)
        self._given_slaves = dict(slaves or {})
        self._logging_on = logging_on
        self._log_callback = log_callback
        self.slaves: list[Slave] = []
        self.exchange: Exchange | None = None
        self._observers: list[Observer] = []
        self._manipulators: list[Manipulator] = []
        self._n = 0
        self._phase = "created"  # created, setup, initialized, closed, failed
        self._param_original: dict[str, Any] = {}
        self._extra_observed: dict[str, list[str]] = {}
        self._extra_settable: dict[str, list[str]] = {}
        self.meta: dict[str, Any] = {
            "system": sysm.name,
            "source": str(sysm.source) if sysm.source else None,
            "algorithm": self.algorithm.name,
            "step_size": self.step_size,
            "start_time": self.start_time,
            "stop_time": self.stop_time,
            "parameter_set": self.parameter_set,
            "params": dict(params or {}),
            "decimation": dict(self.decimation),
            "visibility": visibility,
            "terminated_by": None,
            "error": None,
        }
        self._t_created = _time.perf_counter()
        self._run_time = 0.0
        if core_max_steps < 1:
            raise ValueError(f"core_max_steps must be >= 1, got {core_max_steps!r}")
        self._core_mode = core
        self._core_max_steps = int(core_max_steps)
        self._core_plan: CorePlan | None = None

    # ------------------------------------------------------------------ lifecycle
    def add_observer(self, observer: Observer) -> Observer:
        """Attach an observer (any time; the exchange is rebuilt if needed)."""
        self._observers.append(observer)
        if self.exchange is not None:
            self._rebuild_exchange()
            observer.start(self)
        return observer

    def add_manipulator(self, manipulator: Manipulator) -> Manipulator:
        """Attach a manipulator (before :meth:`initialize`)."""
        if self._phase == "initialized":
            raise RuntimeError("add manipulators before initialize()")
        self._manipulators.append(manipulator)
        return manipulator

    def setup(self) -> None:
        """Instantiate every slave, set up the experiment, enter initialisation mode and apply
        the parameter values."""
        if self._phase != "created":
            return
        try:
            for comp in self.system.components.values():
                slave = self._given_slaves.get(comp.name)
                if slave is None:
                    slave = FMUSlave(comp, logging_on=self._logging_on,
                                     log_callback=self._log_callback)
                self.slaves.append(slave)
                slave.instantiate()
            self._index = {s.name: i for i, s in enumerate(self.slaves)}
            self._phase = "setup"
            for s in self.slaves:
                s.setup_experiment(self.start_time, self.stop_time)
            for s in self.slaves:
                # typed once: by the system loader (SSP sets) or run_parameter_values (overrides)
                values = self._param_values.get(s.name, {})
                by_kind: dict[str, tuple[list[int], list[Any]]] = {}
                for var, value in values.items():
                    v = s.variables[var]
                    refs, vals = by_kind.setdefault(v.kind, ([], []))
                    refs.append(v.value_reference)
                    vals.append(value)
                for kind, (refs, vals) in by_kind.items():
                    s.set_values(kind, refs, vals)
        except BaseException as exc:
            self._fail(exc)
            raise

    def initialize(self) -> None:
        """Exchange values in initialisation mode to a fixed point, exit initialisation mode,
        and start the observers (time ``t0``)."""
        if self._phase == "created":
            self.setup()
        if self._phase != "setup":
            return
        try:
            self.exchange = self._build_exchange()
            for name, (kind, j) in self.exchange.u_index.items():
                inst, _, var = name.partition(".")
                if var in self._param_values.get(inst, {}):
                    self.exchange.U[kind][j] = self._param_values[inst][var]
            self._bind_algorithm()
            for m in self._manipulators:
                m.initialize(self)
            residual, iterations, converged = initialize_coupled(
                self.exchange, self.init_tolerance, self.init_max_iterations)
            self.meta.update(init_residual=residual, init_iterations=iterations,
                             init_converged=converged)
            if not converged:
                msg = (f"initialisation did not converge: residual {residual:.3g} > "
                       f"{self.init_tolerance:g} after {iterations} iterations")
                if self.strict_init:
                    raise RuntimeError(msg)
                import warnings

                warnings.warn(msg, ConvergenceWarning, stacklevel=2)
            for s in self.slaves:
                s.exit_initialization_mode()
            self._phase = "initialized"
            self.exchange.read(range(len(self.slaves)))
            self.exchange.copy_all()
            for o in self._observers:
                o.start(self)
        except BaseException as exc:
            self._fail(exc)
            raise

    def step(self, n: int = 1) -> None:
        """Advance ``n`` base steps (initialising first if needed)."""
        if self._phase in ("created", "setup"):
            self.initialize()
        if self._phase != "initialized":
            raise RuntimeError(f"execution is {self._phase}; cannot step")
        self._run(self._n + int(n))

    def simulate_until(self, time: float | None = None,
                       progress: Callable[[float, float], None] | None = None) -> None:
        """Step until ``current_time >= time`` (default: the stop time).

        Parameters
        ----------
        time : float, optional
            Target time [s]; the run ends at the first grid point ``t_n >= time - 1e-9·h``.
        progress : callable, optional
            ``progress(fraction, time)`` about every 1 % of the way.
        """
        if self._phase in ("created", "setup"):
            self.initialize()
        if time is None:
            if self.total_steps is None:
                raise ValueError("no stop time: pass simulate_until(time)")
            target = self.total_steps
        else:
            target = math.ceil((time - self.start_time) / self.step_size - 1e-9)
        if target <= self._n:
            return
        if progress is None:
            self._run(target)
            return
        first = self._n
        chunk = max(1, (target - first) // 100)
        while self._n < target and self._phase == "initialized":
            self._run(min(target, self._n + chunk))
            progress((self._n - first) / (target - first), self.current_time)

    def _run(self, n_end: int) -> None:
        clock = _time.perf_counter()
        observers = self._observers
        try:
            if self._use_core():
                self._run_core(n_end)
            else:
                self._run_python(n_end)
        except FMUTerminated as exc:
            self._run_time += _time.perf_counter() - clock
            self.meta["terminated_by"] = {"instance": exc.instance, "time": exc.time}
            self._phase = "terminated"
            for o in observers:
                o.finish()
            return
        except BaseException as exc:
            self._run_time += _time.perf_counter() - clock
            self._fail(exc)
            raise
        self._run_time += _time.perf_counter() - clock

    def _run_python(self, n_end: int) -> None:
        alg_step = self.algorithm.step
        manipulators = self._manipulators
        observers = self._observers
        t0, h = self.start_time, self.step_size
        n = self._n
        if manipulators:
            while n < n_end:
                t = t0 + n * h
                for m in manipulators:
                    m.step_commencing(n, t)
                alg_step(n, t)
                n += 1
                self._n = n
                for o in observers:
                    o.step_complete(n, t0 + n * h)
        else:
            while n < n_end:
                alg_step(n, t0 + n * h)
                n += 1
                self._n = n
                for o in observers:
                    o.step_complete(n, t0 + n * h)

    # ------------------------------------------------------------------ ending
    def result(self) -> SimulationResult:
        """Results recorded so far by the first :class:`Recorder` (empty if none)."""
        rec = next((o for o in self._observers if isinstance(o, Recorder)), None)
        meta = dict(self.meta)
        meta["steps"] = self._n
        meta["end_time"] = self.current_time
        meta["completed"] = self.total_steps is not None and self._n >= self.total_steps
        meta["run_time"] = self._run_time
        meta["wall_time"] = _time.perf_counter() - self._t_created
        if isinstance(self.algorithm, IterativeJacobiAlgorithm):
            meta["iterations"] = dict(self.algorithm.stats)
        for m in self._manipulators:
            if isinstance(m, Scenario):
                meta.setdefault("events", []).extend(
                    {"time": t, "target": e.target, "action": e.action, "value": e.value}
                    for t, e in m.applied)
        if self.meta_components_without_set:
            meta["components_without_set"] = list(self.meta_components_without_set)
        logs = {s.name: list(s.log) for s in self.slaves}
        if rec is None:
            return SimulationResult(np.zeros(0), [], np.zeros((0, 0)), meta, logs)
        return SimulationResult(rec.time.copy(), list(rec.names), rec.data.copy(), meta, logs)

    def _fail(self, exc: BaseException) -> None:
        from .interrupt import StopRequested

        if not isinstance(exc, StopRequested):  # a stop request is recorded as "interrupted"
            self.meta["error"] = f"{type(exc).__name__}: {exc}"
        if isinstance(exc, FMUError):
            self.meta["error_detail"] = {"instance": exc.instance, "function": exc.function,
                                         "time": exc.time, "status": exc.status}
        try:
            for o in self._observers:
                try:
                    o.finish()
                except Exception:  # pragma: no cover - never mask the original error
                    pass
            if self.out_dir is not None:
                streamed = any(isinstance(o, RecorderStream) for o in self._observers)
                try:
                    self.result().write(self.out_dir, csv=not streamed)
                except Exception:  # pragma: no cover
                    pass
        finally:
            self.close()
            self._phase = "failed"

    def close(self) -> None:
        """Finish observers, release FMU states, terminate and free every slave. Idempotent."""
        if self._phase in ("closed", "failed"):
            return
        if self._phase in ("initialized", "terminated"):
            for o in self._observers:
                try:
                    o.finish()
                except Exception:  # pragma: no cover
                    pass
        try:
            if isinstance(self.algorithm, IterativeJacobiAlgorithm) and self.exchange:
                self.algorithm.release()
        finally:
            errors = []
            for s in self.slaves:
                try:
                    s.close()
                except Exception as exc:  # pragma: no cover - keep freeing the others
                    errors.append(f"{s.name}: {exc}")
            if errors:
                self.meta["close_errors"] = errors
            self._phase = "closed"

    def __enter__(self) -> Execution:
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()
