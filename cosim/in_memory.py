"""Slaves written in Python (no FMU) and systems of already-built slaves, for tests and
small helper blocks."""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from .slave import ERROR, FMUError, Slave
from .ssp.system import (
    Component,
    Connection,
    DefaultExperiment,
    System,
    SystemValidationError,
    Variable,
    validate,
)

__all__ = ["InMemorySlave", "in_memory_system"]


def in_memory_system(
    slaves: Sequence[Slave],
    connections: Iterable[Connection | tuple[str, str]],
    *,
    step_size_hints: Mapping[str, float] | None = None,
    feedthrough: Mapping[str, Mapping[str, Sequence[str]]] | None = None,
    name: str = "in-memory",
    start_time: float = 0.0,
    stop_time: float | None = None,
    base_step_size: float | None = None,
) -> System:
    """Describe a system of already-built slaves (tests, Python-only blocks).

    Parameters
    ----------
    slaves : sequence of Slave
    connections : iterable of Connection or ``("a.y", "b.u")`` pairs
    step_size_hints : mapping instance -> hint [s], optional
    feedthrough : mapping instance -> {output: inputs it depends on}, optional
        Direct feed-through per instance (unknown → every output depends on every input).

    Raises
    ------
    SystemValidationError
        With every problem of the connections (names, causality, types, fed twice).
    """
    hints = dict(step_size_hints or {})
    ft = dict(feedthrough or {})
    comps = {}
    for s in slaves:
        f = ft.get(s.name)
        comps[s.name] = Component(
            name=s.name, source="<in-memory>", fmu_path=None,
            step_size_hint=hints.get(s.name), variables=dict(s.variables),
            feedthrough=None if f is None else {k: tuple(v) for k, v in f.items()},
            can_get_and_set_state=s.can_get_and_set_state,
        )
    conns = []
    for c in connections:
        if isinstance(c, Connection):
            conns.append(c)
        else:
            a, b = c
            ae, _, ac = a.partition(".")
            be, _, bc = b.partition(".")
            conns.append(Connection(ae, ac, be, bc))
    system = System(name, None, comps, tuple(conns),
                    DefaultExperiment(start_time, stop_time), base_step_size)
    problems = validate(system)
    if problems:
        raise SystemValidationError(problems, name)
    return system


class InMemorySlave(Slave):
    """A slave implemented in Python, for tests and small helper blocks.

    Subclasses (or the ``step`` argument) update ``self.values`` (variable name → value) in
    :meth:`step`; inputs are written there by :meth:`set_inputs` and outputs read from there
    by :meth:`get_outputs`.

    Parameters
    ----------
    name : str
        Instance name.
    variables : iterable of Variable
        The variables (value references must be unique).
    step : callable, optional
        ``step(slave, time, step_size)`` used by :meth:`do_step` unless overridden.
    initialize : callable, optional
        ``initialize(slave)`` called by :meth:`exit_initialization_mode` (compute initial
        outputs from parameters, validate them...).
    can_get_and_set_state : bool
        Allow state save/restore (a deep copy of ``values`` plus :attr:`extra_state`).

    Attributes
    ----------
    calls : list of tuple
        ``(function, time)`` of every lifecycle and step call, for tests of ordering.
    """

    def __init__(
        self,
        name: str,
        variables: Iterable[Variable],
        *,
        step: Callable[[InMemorySlave, float, float], None] | None = None,
        initialize: Callable[[InMemorySlave], None] | None = None,
        can_get_and_set_state: bool = True,
    ) -> None:
        super().__init__()
        self.name = name
        self.variables = {v.name: v for v in variables}
        self._by_ref = {v.value_reference: v for v in self.variables.values()}
        if len(self._by_ref) != len(self.variables):
            raise ValueError(f"{name}: duplicate value references")
        self.values: dict[str, Any] = {
            v.name: (v.start if v.start is not None else _zero(v.base_type))
            for v in self.variables.values()
        }
        self.extra_state: dict[str, Any] = {}
        self.calls: list[tuple[str, float | None]] = []
        self._step_fn = step
        self._init_fn = initialize
        self.can_get_and_set_state = can_get_and_set_state
        self.closed = False
        self._get: list[tuple[list[str], np.ndarray]] = []
        self._set: list[tuple[list[str], np.ndarray]] = []

    def instantiate(self) -> None:
        self.calls.append(("instantiate", None))

    def setup_experiment(self, start_time: float, stop_time: float | None) -> None:
        self.time = start_time
        self.calls.append(("setup_experiment", start_time))

    def exit_initialization_mode(self) -> None:
        self.calls.append(("exit_initialization_mode", self.time))
        if self._init_fn is not None:
            self._run("fmi2ExitInitializationMode", self._init_fn, self)

    def do_step(self, time: float, step_size: float) -> None:
        """Call :meth:`step`; exceptions become :class:`FMUError` (``fmi2DoStep``)."""
        self.time = time
        self.calls.append(("do_step", time))
        self._run("fmi2DoStep", self.step, time, step_size)

    def step(self, time: float, step_size: float) -> None:
        """Advance ``values`` from ``time`` to ``time + step_size``; override or pass ``step``."""
        if self._step_fn is not None:
            self._step_fn(self, time, step_size)

    def _run(self, function: str, fn: Callable[..., None], *args: Any) -> None:
        try:
            fn(*args)
        except FMUError:
            raise
        except Exception as exc:
            self.log.append(f"[Error] {exc}")
            raise FMUError(self.name, function, self.time, ERROR, list(self.log),
                           str(exc)) from exc

    def close(self) -> None:
        if not self.closed:
            self.calls.append(("close", self.time))
        self.closed = True

    def bind(self, get, set_) -> None:
        names = {v.value_reference: v.name for v in self.variables.values()}
        self._get = [([names[int(r)] for r in refs], buf) for refs, buf in get.values()
                     if len(refs)]
        self._set = [([names[int(r)] for r in refs], buf) for refs, buf in set_.values()
                     if len(refs)]

    def get_outputs(self) -> None:
        for names, buf in self._get:
            for i, n in enumerate(names):
                buf[i] = self.values[n]

    def set_inputs(self) -> None:
        for names, buf in self._set:
            for i, n in enumerate(names):
                v = buf[i]
                self.values[n] = float(v) if buf.dtype == np.float64 else int(v)

    def get_values(self, base_type: str, refs: Sequence[int]) -> list[Any]:
        return [self.values[self._by_ref[int(r)].name] for r in refs]

    def set_values(self, base_type: str, refs: Sequence[int], values: Sequence[Any]) -> None:
        for r, v in zip(refs, values, strict=True):
            self.values[self._by_ref[int(r)].name] = v

    def get_state(self, previous: Any = None) -> Any:
        if not self.can_get_and_set_state:
            return super().get_state(previous)
        return copy.deepcopy((self.values, self.extra_state))

    def set_state(self, state: Any) -> None:
        if not self.can_get_and_set_state:
            super().set_state(state)
        values, extra = copy.deepcopy(state)
        self.values.update(values)
        self.extra_state = extra


def _zero(base_type: str) -> Any:
    return {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}[base_type]
