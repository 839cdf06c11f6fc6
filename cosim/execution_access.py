"""The execution seen by variable name: the views its observers and manipulators use.

:class:`ExecutionAccess` is the part of :class:`cosim.execution.Execution` that implements
:class:`~cosim.interfaces.Observable` (clock, ``instances``, ``value_views``, ``get``) and
:class:`~cosim.interfaces.Manipulable` (``set``, ``override``, ``reset``, ``check_target``),
and builds the :class:`~cosim.exchange.Exchange` from what they read and write. Names are
``"instance.variable"``; times in seconds; ``step_count`` counts base steps from the start
time. Errors: ``KeyError`` for an unknown instance or variable, ``ParameterError`` for a
value that variable cannot take, ``RuntimeError`` before the slaves exist.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from gyrostab.errors import ParameterError

from .algorithms import Algorithm, GaussSeidelAlgorithm
from .exchange import Exchange
from .interfaces import InstanceVariables, ValueView
from .manipulators import Manipulator
from .observers import Observer
from .parameter_values import convert_value
from .slave import Slave
from .system import System

__all__ = ["ExecutionAccess"]


class ExecutionAccess:
    """Clock, observable and manipulable access of an execution (see the module docstring);
    the state is set up by :class:`cosim.execution.Execution`."""

    system: System
    start_time: float
    step_size: float
    total_steps: int | None
    decimation: dict[str, int]
    algorithm: Algorithm
    slaves: list[Slave]
    exchange: Exchange | None
    meta: dict[str, Any]
    _n: int
    _phase: str
    _index: dict[str, int]
    _observers: list[Observer]
    _manipulators: list[Manipulator]
    _param_original: dict[str, Any]
    _extra_observed: dict[str, list[str]]
    _extra_settable: dict[str, list[str]]

    # ------------------------------------------------------------------ properties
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
        for kind in ("Real", "Integer", "Boolean"):
            cols = [j for j, n in enumerate(names) if ex.y_index[n][0] == kind]
            if cols:
                idx = np.array([ex.y_index[names[j]][1] for j in cols], dtype=np.intp)
                views.append(ValueView(ex.Y[kind], idx, np.array(cols, dtype=np.intp)))
        return views

    def _build_exchange(self) -> Exchange:
        observed: dict[str, list[str]] = {k: list(v) for k, v in self._extra_observed.items()}
        settable: dict[str, list[str]] = {k: list(v) for k, v in self._extra_settable.items()}
        for o in self._observers:
            for name in o.variables(self):
                inst, _, var = name.partition(".")
                observed.setdefault(inst, []).append(var)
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
        return Exchange(self.slaves, self.system.connections, observed, settable)

    def _rebuild_exchange(self) -> None:
        old = self.exchange
        new = self._build_exchange()
        if old is not None:
            for store_old, store_new, idx_old, idx_new in ((old.Y, new.Y, old.y_index,
                                                            new.y_index),
                                                           (old.U, new.U, old.u_index,
                                                            new.u_index)):
                for name, (kind, j) in idx_new.items():
                    if name in idx_old:
                        k2, j2 = idx_old[name]
                        store_new[kind][j] = store_old[k2][j2]
                    elif store_new is new.Y and self.slaves_alive:
                        s, v = self._resolve(name)  # newly observed: read its current value
                        store_new[kind][j] = s.get_values(v.kind, [v.value_reference])[0]
            for name, value in old.forced.items():
                if name in new.u_index and name in old.u_index and name not in old.y_index:
                    new.force_input(name, value)
                else:
                    new.force_output(name, value)
        self.exchange = new
        self._bind_algorithm()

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
        return s.get_values(v.kind, [v.value_reference])[0]

    def set(self, name: str, value: Any) -> None:
        """Write a value once: a parameter, or an input until its connection next delivers.

        For a persistent change of a connected input or of an output use :meth:`override`.
        """
        s, v = self._resolve(name)
        inst, var = s.name, v.name
        value = convert_value(inst, var, v.kind, value)
        if v.causality == "parameter":
            self._set_parameter(s, v, value)
            return
        if v.causality != "input":
            raise ParameterError(inst, var, value, f"causality {v.causality!r} cannot be set")
        if self.exchange is not None and name in self.exchange.u_index:
            kind, j = self.exchange.u_index[name]
            self.exchange.U[kind][j] = value
        s.set_values(v.kind, [v.value_reference], [value])

    def _set_parameter(self, s: Slave, v, value: Any) -> None:
        name = f"{s.name}.{v.name}"
        if v.variability != "tunable" and self._phase == "initialized":
            raise ParameterError(s.name, v.name, value,
                                 f"{v.variability} parameter can only be set before "
                                 "initialisation ends (at the start time)")
        if name not in self._param_original:
            self._param_original[name] = s.get_values(v.kind, [v.value_reference])[0]
        s.set_values(v.kind, [v.value_reference], [value])

    def override(self, name: str, value: Any) -> None:
        """Hold an input or output at ``value`` until :meth:`reset`; set a parameter."""
        s, v = self._resolve(name)
        value = convert_value(s.name, v.name, v.kind, value)
        if v.causality == "parameter":
            self._set_parameter(s, v, value)
            return
        if v.causality not in ("input", "output"):
            raise ParameterError(s.name, v.name, value,
                                 f"causality {v.causality!r} cannot be overridden")
        if v.kind == "String":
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
                s.set_values(v.kind, [v.value_reference], [self._param_original[name]])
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
            convert_value(s.name, v.name, v.kind, value)
