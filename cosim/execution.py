"""Execution: a co-simulation run under stepwise control (the master's central class).

:class:`Execution` — ``setup()``, ``initialize()``, ``step(n)``, ``simulate_until(t)``,
get/set/override by ``"instance.variable"``, observers (an :class:`~cosim.interfaces.Observable`
view) and manipulators (a :class:`~cosim.interfaces.Manipulable` view), ``result()``,
``close()``; a context manager. The one-call run is :func:`cosim.run.simulate`, the result
:class:`cosim.result.SimulationResult`; the conversion of given values is
:mod:`cosim.ssp.parameter_values`, the compiled stepping :mod:`cosim.core`.

This file is one class, in sections: construction, the observable and manipulable views by
name (and the exchange they build), the life cycle (set-up, initialisation, stepping), the
stepping in the compiled core, and the end (result, failure, close).

Time is kept as the integer base-step count ``n``; ``current_time = t0 + n·h``. Names are
``"instance.variable"``; times in seconds.

Error contract: when any call fails, the execution finishes its observers, writes the results
recorded so far (if ``out_dir`` is set), terminates and frees every FMU, and re-raises. FMU
failures are :class:`~cosim.slave.FMUError` naming the instance, the FMI function, the time and
the FMU's last log lines. A slave that ends the simulation itself (``fmi2Discard`` +
``fmi2Terminated``) stops the run early without an error; ``result.meta["terminated_by"]``
names it. Access by name raises ``KeyError`` for an unknown instance or variable,
``ParameterError`` for a value that variable cannot take, ``RuntimeError`` before the slaves
exist. The compiled core: ``meta["stepping"]`` is ``"core"`` or ``"python"``, with the
one-line reason in ``meta["stepping_notice"]``; ``core=True`` raises ``RuntimeError`` when the
core cannot handle the run; FMI errors inside the core are raised as the Python path raises
them.
"""

from __future__ import annotations

import math
import pathlib
import time as _time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from gyrostab.errors import ParameterError

from . import interrupt
from .algorithms import (
    Algorithm,
    ConvergenceWarning,
    GaussSeidelAlgorithm,
    IterativeJacobiAlgorithm,
    initialize_coupled,
    make_algorithm,
)
from .core import DEFAULT_MAX_STEPS, CorePlan, is_plain_recorder, load_library, unsupported_reason
from .exchange import Exchange
from .fmu_slave import FMUSlave
from .interfaces import InstanceVariables, ValueView
from .manipulators import Manipulator, Scenario
from .observers import Observer, Recorder, RecorderStream
from .result import SimulationResult
from .schedule import decimation_factors
from .slave import FMUError, FMUTerminated, Slave
from .ssp.parameter_values import ParamValue, convert_value, run_parameter_values
from .ssp.reader import load_system
from .ssp.system import System

__all__ = ["Execution"]


class Execution:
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
        self._observers_finished = False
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
            # every value applied at set-up (the set's bindings, then params), by instance
            "parameter_values": {inst: dict(values)
                                 for inst, values in self._param_values.items()},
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

    # ------------------------------------------------------------------ clock
    @property
    def step_count(self) -> int:
        """Base steps taken so far."""
        return self._n

    @property
    def current_time(self) -> float:
        """``t0 + n·h`` [s]."""
        return self.start_time + self._n * self.step_size

    @property
    def slaves_alive(self) -> bool:
        """Whether the slaves are instantiated and not freed."""
        return self._phase in ("setup", "initialized")

    # ------------------------------------------------------------------ observable
    @property
    def readable(self) -> bool:
        """Whether the exchanged values are those of a completed step (:class:`Observable`)."""
        return (self.exchange is not None and self.meta.get("error") is None
                and self.slaves_alive)

    def instances(self) -> list[InstanceVariables]:
        """Every slave's name and variables, in system order (:class:`Observable`)."""
        return [InstanceVariables(s.name, s.variables) for s in self.slaves]

    def value_views(self, names: Sequence[str]) -> list[ValueView]:
        """Live views of the exchanged values of ``names`` (:class:`Observable`)."""
        ex = self.exchange
        if ex is None:
            raise RuntimeError("value views need an initialised execution")
        views = []
        for base_type in ("Real", "Integer", "Boolean"):
            cols = [j for j, n in enumerate(names) if ex.y_index[n][0] == base_type]
            if cols:
                idx = np.array([ex.y_index[names[j]][1] for j in cols], dtype=np.intp)
                views.append(ValueView(ex.Y[base_type], idx, np.array(cols, dtype=np.intp)))
        return views

    def _build_exchange(self) -> Exchange:
        observed: dict[str, list[str]] = {k: list(v) for k, v in self._extra_observed.items()}
        settable: dict[str, list[str]] = {k: list(v) for k, v in self._extra_settable.items()}
        sampled: dict[str, list[str]] = {}
        for o in self._observers:
            # a plain recorder every k > 1 steps needs its variables at those steps only
            table = sampled if isinstance(o, Recorder) and is_plain_recorder(o) and o.every > 1 \
                else observed
            for name in o.variables(self):
                inst, _, var = name.partition(".")
                table.setdefault(inst, []).append(var)
        for m in self._manipulators:
            for name in m.targets(self):
                inst, _, var = name.partition(".")
                try:
                    v = self._slave(inst).variable(var)
                except KeyError:
                    continue  # reported with every other problem by the manipulator
                if v.causality == "input":
                    settable.setdefault(inst, []).append(var)
                elif v.causality == "output":
                    observed.setdefault(inst, []).append(var)
        return Exchange(self.slaves, self.system.connections, observed, settable, sampled)

    def _rebuild_exchange(self) -> None:
        old = self.exchange
        new = self._build_exchange()
        if old is not None:
            for store_old, store_new, idx_old, idx_new in ((old.Y, new.Y, old.y_index,
                                                            new.y_index),
                                                           (old.U, new.U, old.u_index,
                                                            new.u_index)):
                for name, (base_type, j) in idx_new.items():
                    if name in idx_old:
                        k2, j2 = idx_old[name]
                        store_new[base_type][j] = store_old[k2][j2]
                    elif store_new is new.Y and self.slaves_alive:
                        s, v = self._resolve(name)  # newly observed: read its current value
                        store_new[base_type][j] = s.get_values(v.base_type, [v.value_reference])[0]
            for name, value in old.forced.items():
                if name in new.u_index and name in old.u_index and name not in old.y_index:
                    new.force_input(name, value)
                else:
                    new.force_output(name, value)
        self.exchange = new
        self._bind_algorithm()
        for o in self._observers:
            o.exchange_rebuilt(self)

    def _bind_algorithm(self) -> None:
        assert self.exchange is not None, "the exchange is built before the algorithm binds"
        factors = [self.decimation[s.name] for s in self.slaves]
        if isinstance(self.algorithm, GaussSeidelAlgorithm):
            self.algorithm.bind(self.exchange, factors, self.step_size,
                                components=list(self.system.components.values()))
            self.meta["order"] = list(self.algorithm.order_names or ())
        else:
            self.algorithm.bind(self.exchange, factors, self.step_size)

    # ------------------------------------------------------------------ access by name
    def _slave(self, inst: str) -> Slave:
        if not self.slaves:
            raise RuntimeError("call setup() first")
        try:
            return self.slaves[self._index[inst]]
        except KeyError:
            raise KeyError(f"no instance {inst!r} in system {self.system.name!r}") from None

    def _resolve(self, name: str):
        inst, _, var = name.partition(".")
        s = self._slave(inst)
        return s, s.variable(var)

    def get(self, name: str) -> Any:
        """Current value of ``"instance.variable"`` (overridden outputs give the override)."""
        s, v = self._resolve(name)
        if self.exchange is not None and name in self.exchange.forced:
            return self.exchange.forced[name]
        return s.get_values(v.base_type, [v.value_reference])[0]

    def set(self, name: str, value: Any) -> None:
        """Write a value once: a parameter, or an input until its connection next delivers.

        For a persistent change of a connected input or of an output use :meth:`override`.
        """
        s, v = self._resolve(name)
        inst, var = s.name, v.name
        value = convert_value(inst, var, v.base_type, value)
        if v.causality == "parameter":
            self._set_parameter(s, v, value)
            return
        if v.causality != "input":
            raise ParameterError(inst, var, value, f"causality {v.causality!r} cannot be set")
        if self.exchange is not None and name in self.exchange.u_index:
            base_type, j = self.exchange.u_index[name]
            self.exchange.U[base_type][j] = value
        s.set_values(v.base_type, [v.value_reference], [value])

    def _set_parameter(self, s: Slave, v, value: Any) -> None:
        name = f"{s.name}.{v.name}"
        if v.variability != "tunable" and self._phase == "initialized":
            raise ParameterError(s.name, v.name, value,
                                 f"{v.variability} parameter can only be set before "
                                 "initialisation ends (at the start time)")
        if name not in self._param_original:
            self._param_original[name] = s.get_values(v.base_type, [v.value_reference])[0]
        s.set_values(v.base_type, [v.value_reference], [value])

    def override(self, name: str, value: Any) -> None:
        """Hold an input or output at ``value`` until :meth:`reset`; set a parameter."""
        s, v = self._resolve(name)
        value = convert_value(s.name, v.name, v.base_type, value)
        if v.causality == "parameter":
            self._set_parameter(s, v, value)
            return
        if v.causality not in ("input", "output"):
            raise ParameterError(s.name, v.name, value,
                                 f"causality {v.causality!r} cannot be overridden")
        if v.base_type == "String":
            if v.causality == "output":
                raise ParameterError(s.name, v.name, value, "String outputs cannot be overridden")
            s.set_values("String", [v.value_reference], [value])
            return
        if self.exchange is None:
            raise RuntimeError("overrides need an initialised execution (call initialize())")
        if v.causality == "input":
            if name not in self.exchange.u_index:
                self._extra_settable.setdefault(s.name, []).append(v.name)
                self._rebuild_exchange()
            self.exchange.force_input(name, value)
        else:
            if name not in self.exchange.y_index:
                self._extra_observed.setdefault(s.name, []).append(v.name)
                self._rebuild_exchange()
            self.exchange.force_output(name, value)

    def reset(self, name: str) -> None:
        """End an override (parameters return to their value before the first change)."""
        s, v = self._resolve(name)
        if v.causality == "parameter":
            if name in self._param_original:
                s.set_values(v.base_type, [v.value_reference], [self._param_original[name]])
            return
        if self.exchange is None:
            return
        if v.causality == "input" and name in self.exchange.u_index:
            self.exchange.force_input(name, None)
            self.exchange.copy_all()
        elif v.causality == "output" and name in self.exchange.y_index:
            self.exchange.force_output(name, None)
            self.exchange.read((self._index[s.name],))
            self.exchange.copy_all()

    def check_target(self, name: str, time: float, value: Any = None) -> None:
        """Raise ``KeyError``/``ValueError`` if an event at ``time`` cannot change ``name``."""
        s, v = self._resolve(name)
        if v.causality not in ("input", "output", "parameter"):
            raise ValueError(f"causality {v.causality!r} cannot be changed")
        if v.causality == "parameter" and v.variability != "tunable" and (
                time > self.start_time + 1e-9 * self.step_size):
            raise ValueError(f"{v.variability} parameter can only be changed at the start "
                             f"time {self.start_time:g} s (variability must be tunable)")
        if value is not None:
            convert_value(s.name, v.name, v.base_type, value)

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
                by_type: dict[str, tuple[list[int], list[Any]]] = {}
                for var, value in values.items():
                    v = s.variables[var]
                    refs, vals = by_type.setdefault(v.base_type, ([], []))
                    refs.append(v.value_reference)
                    vals.append(value)
                for base_type, (refs, vals) in by_type.items():
                    s.set_values(base_type, refs, vals)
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
            for name, (base_type, j) in self.exchange.u_index.items():
                inst, _, var = name.partition(".")
                if var in self._param_values.get(inst, {}):
                    self.exchange.U[base_type][j] = self._param_values[inst][var]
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
        try:
            if self._use_core():
                self._run_core(n_end)
            else:
                self._run_python(n_end)
        except FMUTerminated as exc:
            self._run_time += _time.perf_counter() - clock
            self.meta["terminated_by"] = {"instance": exc.instance, "time": exc.time}
            self._phase = "terminated"
            write_errors = self._finish_observers()
            if write_errors:  # the results file could not be written
                self._fail(write_errors[0])
                raise write_errors[0] from None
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

    # ------------------------------------------------------------------ compiled core
    def _use_core(self) -> bool:
        """Decide (once per plan) whether the compiled core steps; note why not in meta."""
        if self._core_mode is False:
            self.meta["stepping"] = "python"
            return False
        plan = self._core_plan
        if plan is not None and plan.current():
            self.meta["stepping"] = "core"
            return True
        lib, notice = load_library()
        if not notice:
            notice = unsupported_reason(self.algorithm, self.algorithm.schedule.period)
        if not notice and self._core_mode is None:
            python = [s.name for s in self.slaves if not isinstance(s, FMUSlave)]
            if python:
                notice = f"Python slaves ({', '.join(python)}) step in Python"
        if notice:
            if self._core_mode:
                raise RuntimeError(f"core=True but {notice}")
            self.meta["stepping"] = "python"
            self.meta["stepping_notice"] = notice
            self._core_plan = None
            return False
        recorders: Any = [o for o in self._observers if is_plain_recorder(o)]
        stop = None if self._core_plan is None else self._core_plan.stop
        algorithm: Any = self.algorithm  # unsupported_reason() accepted it: Jacobi or GS
        self._core_plan = CorePlan(lib, algorithm, self.start_time, self.step_size,
                                   recorders, stop)
        self.meta["stepping"] = "core"
        self.meta.pop("stepping_notice", None)
        return True

    def _run_core(self, n_end: int) -> None:
        """Step to ``n_end`` in the core, handing back to Python where it is needed: where a
        manipulator acts before a step, where an observer other than the core-filled recorder
        acts after one (:meth:`Observer.next_call_step`), every ``core_max_steps`` steps."""
        plan = self._core_plan
        assert plan is not None
        observers = [o for o in self._observers if not any(o is r for r in plan.recorders)]
        stop = plan.stop  # shared by the plans of this execution

        def request_stop() -> None:  # from the signal handler: end the C loop after this step
            stop.value = 1

        interrupt.add_listener(request_stop)
        try:
            self._run_core_loop(self._n, n_end, observers)
        finally:
            interrupt.remove_listener(request_stop)
            stop.value = 0

    def _run_core_loop(self, n: int, n_end: int, observers: list[Observer]) -> None:
        plan = self._core_plan
        assert plan is not None
        t0, h = self.start_time, self.step_size
        manipulators = self._manipulators
        while n < n_end:
            limit = min(n_end, n + self._core_max_steps)
            if observers:
                limit = min(limit, *(max(n + 1, o.next_call_step(n + 1)) for o in observers))
            if manipulators:
                t = t0 + n * h
                for m in manipulators:
                    if m.next_action_step(n) <= n:
                        m.step_commencing(n, t)
                limit = min(limit, *(max(n + 1, m.next_action_step(n + 1))
                                     for m in manipulators))
                if not plan.current():  # an override added a variable to the exchange
                    self._use_core()
                    plan = self._core_plan
                    assert plan is not None
            try:
                n = plan.run(n, limit)
            finally:
                self._n = int(plan.outcome.steps)
            for o in observers:  # the steps in between are no-ops for them (next_call_step)
                o.step_complete(n, t0 + n * h)
            if plan.stop.value and interrupt.requested() is not None:
                self.meta.setdefault("interrupted", {
                    "signal": interrupt.signal_name(interrupt.requested() or 0),
                    "time": t0 + n * h})
                interrupt.check(t0 + n * h)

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
        return SimulationResult(rec.time.copy(), list(rec.names), rec.data.copy(), meta, logs,
                                units=self._units(rec.names))

    def _units(self, names: Sequence[str]) -> dict[str, str]:
        """The unit of each ``"instance.variable"`` (modelDescription's, ``""`` if none)."""
        by_instance = {s.name: s.variables for s in self.slaves}
        units = {}
        for name in names:
            inst, _, var = name.partition(".")
            v = by_instance.get(inst, {}).get(var)
            units[name] = str(getattr(v, "unit", "") or "")
        return units

    def _finish_observers(self) -> list[Exception]:
        """Finish every observer once (a streaming writer closes its file); their errors."""
        if self._observers_finished:
            return []
        self._observers_finished = True
        errors: list[Exception] = []
        for o in self._observers:
            try:
                o.finish()
            except Exception as exc:  # keep finishing the others
                errors.append(exc)
        return errors

    def _fail(self, exc: BaseException) -> None:
        """End the run after ``exc``: write what was recorded, free every FMU. A stop request
        whose results could not be written becomes that write error (the run must not say
        its rows were kept); after a failure the write errors are noted in ``meta``."""
        from .interrupt import StopRequested

        if not isinstance(exc, StopRequested):  # a stop request is recorded as "interrupted"
            self.meta["error"] = f"{type(exc).__name__}: {exc}"
        if isinstance(exc, FMUError):
            self.meta["error_detail"] = {"instance": exc.instance, "function": exc.function,
                                         "time": exc.time, "status": exc.status}
        write_errors: list[Exception] = []
        try:
            write_errors = self._finish_observers()
            if write_errors:
                self.meta["write_errors"] = [str(e) for e in write_errors]
            if self.out_dir is not None:
                streamed = any(isinstance(o, RecorderStream) for o in self._observers)
                try:
                    self.result().write(self.out_dir, csv=not streamed)
                except Exception as write_exc:  # never mask the original error
                    write_errors.append(write_exc)
        finally:
            self.close()
            self._phase = "failed"
        if write_errors and isinstance(exc, StopRequested):
            raise write_errors[0] from exc

    def close(self) -> None:
        """Finish observers, release FMU states, terminate and free every slave. Idempotent.

        Raises
        ------
        OSError (WriteError)
            An observer could not write its file (a full disk, a failed rename): raised
            after every FMU is freed, naming the file.
        """
        if self._phase in ("closed", "failed"):
            return
        write_errors: list[Exception] = []
        if self._phase in ("initialized", "terminated"):
            write_errors = self._finish_observers()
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
        if write_errors:
            self.meta["write_errors"] = [str(e) for e in write_errors]
            raise write_errors[0]

    def __enter__(self) -> Execution:
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()


# help(Execution.__init__) shows the parameters (documented once, on the class).
Execution.__init__.__doc__ = Execution.__doc__
