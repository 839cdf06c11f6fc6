"""What observers and manipulators may do with a running execution (libcosim's roles).

An :class:`~cosim.observers.Observer` sees the execution as an :class:`Observable` (it reads
values); a :class:`~cosim.manipulators.Manipulator` sees it as a :class:`Manipulable` (it sets
or overrides values). Neither reaches the slaves, the exchange buffers or the algorithm, and
neither module imports :mod:`cosim.execution`; :class:`cosim.execution.Execution` implements
both protocols. Names are ``"instance.variable"``; times in seconds; ``step`` counts base
steps from the start time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple, Protocol

import numpy as np

from .ssp.system import Variable

__all__ = ["InstanceVariables", "ValueView", "Clock", "Observable", "Manipulable"]


class InstanceVariables(NamedTuple):
    """The variables of one instance: its name and ``{variable name: Variable}``."""

    name: str
    variables: Mapping[str, Variable]


class ValueView(NamedTuple):
    """Live values of some variables: ``names[columns[i]]`` is ``buffer[indices[i]]``.

    ``buffer`` is updated in place by the execution after every step; reading it is the
    cheapest way to sample many variables (a recorder copies ``buffer[indices]``).
    """

    buffer: np.ndarray
    indices: np.ndarray
    columns: np.ndarray


class Clock(Protocol):
    """Time of an execution: ``current_time = start_time + step_count · step_size``."""

    @property
    def start_time(self) -> float: ...

    @property
    def step_size(self) -> float: ...

    @property
    def current_time(self) -> float: ...

    @property
    def step_count(self) -> int: ...


class Observable(Clock, Protocol):
    """Read access (libcosim's ``observable``)."""

    @property
    def total_steps(self) -> int | None:
        """Base steps of the whole run, or None when the stop time is open."""
        ...

    @property
    def readable(self) -> bool:
        """Whether the values are those of a completed step (False before initialisation,
        after the slaves were freed and after a failure)."""
        ...

    def instances(self) -> Sequence[InstanceVariables]:
        """Every instance with its variables, in system order."""
        ...

    def value_views(self, names: Sequence[str]) -> list[ValueView]:
        """Live views of the values of ``names`` (read after :meth:`Observer.variables`
        asked for them); raises ``KeyError`` for a name the execution does not read."""
        ...

    def get(self, name: str) -> Any:
        """The current value of one variable."""
        ...

    @property
    def meta(self) -> dict[str, Any]:
        """The run's result metadata (an observer may add an entry about the run)."""
        ...


class Manipulable(Clock, Protocol):
    """Write access (libcosim's ``manipulable``)."""

    def check_target(self, name: str, time: float, value: Any = None) -> None:
        """Raise ``KeyError`` / ``ValueError`` if ``name`` cannot take ``value`` at ``time``."""
        ...

    def get(self, name: str) -> Any:
        """The current value of one variable."""
        ...

    def override(self, name: str, value: Any) -> None:
        """Hold an input or output at ``value`` until :meth:`reset`; set a parameter."""
        ...

    def reset(self, name: str) -> None:
        """Remove an override."""
        ...
