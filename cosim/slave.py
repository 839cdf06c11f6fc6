"""Slaves: the simulator instances an algorithm drives (libcosim's ``slave`` role).

:class:`Slave` is the small interface every algorithm uses, with the FMI 2.0 status codes and
the errors every slave raises (:class:`FMUError`, :class:`FMUTerminated`). Implementations:
:class:`cosim.fmu_slave.FMUSlave` (an FMI 2.0 co-simulation FMU through fmpy) and
:class:`cosim.in_memory.InMemorySlave` (a slave written in Python, for tests).

Exchange binding
----------------
Before initialisation the master calls :meth:`Slave.bind` with, per base type
(``"Real"``, ``"Integer"``, ``"Boolean"``), the value references to *get* after each step and
to *set* before each step, together with the numpy arrays (views into the master's exchange
vectors) holding those values. :meth:`get_outputs` fills the get arrays from the slave,
:meth:`set_inputs` sends the set arrays to the slave.
"""

from __future__ import annotations

import abc
import collections
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .ssp.system import Variable

__all__ = [
    "FMUError",
    "FMUTerminated",
    "Slave",
    "BASE_TYPE_DTYPES",
    "STATUS_NAMES",
    "status_name",
]

#: numpy dtype of each exchanged base type (FMI 2.0: fmi2Boolean is a C int).
BASE_TYPE_DTYPES: dict[str, type] = {"Real": np.float64, "Integer": np.int32, "Boolean": np.int32}
STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
#: FMI 2.0 status codes (fmi2Status).
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4


def status_name(status: int) -> str:
    """``"OK"`` ... ``"Pending"`` for an fmi2Status, ``"illegal(<n>)"`` outside the enum."""
    return STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else f"illegal({status})"



class FMUError(RuntimeError):
    """An FMI call failed (status Discard, Error, Fatal or an exception in a slave).

    Parameters
    ----------
    instance : str
        Instance name (``"gyro"``).
    function : str
        The FMI function (``"fmi2DoStep"``, ``"fmi2ExitInitializationMode"``, ...).
    time : float or None
        Simulation time [s] of the call (the communication point of the step), ``None``
        before the experiment is set up.
    status : int
        FMI status code (2 Discard, 3 Error, 4 Fatal).
    log : list of str
        The last log lines of that instance (most recent last).
    """

    def __init__(
        self,
        instance: str,
        function: str,
        time: float | None,
        status: int,
        log: Sequence[str] = (),
        detail: str = "",
    ) -> None:
        self.instance = instance
        self.function = function
        self.time = time
        self.status = status
        self.log = list(log)
        self.detail = detail
        when = "" if time is None else f" at t = {time:.9g} s"
        msg = f"{instance}: {function} returned {status_name(status)}{when}"
        if detail:
            msg += f": {detail}"
        if self.log:
            msg += "\n  FMU log:\n" + "\n".join(f"    {line}" for line in self.log[-10:])
        super().__init__(msg)

    def __reduce__(self):  # picklable across processes (custom __init__ arguments)
        return (type(self), (self.instance, self.function, self.time, self.status, self.log,
                             self.detail))


class FMUTerminated(FMUError):  # noqa: N818 - not an error: a requested end
    """A slave asked to end the simulation (``fmi2Discard`` and ``fmi2Terminated`` true)."""


class Slave(abc.ABC):
    """What an algorithm needs from a simulator instance.

    Attributes
    ----------
    name : str
        Instance name.
    variables : Mapping[str, Variable]
        Scalar variables by name.
    can_get_and_set_state : bool
        Whether :meth:`get_state` / :meth:`set_state` work (iterative coupling needs it).
    log : collections.deque of str
        Log lines written by the instance.
    time : float or None
        Communication point of the last call (for error messages).
    """

    name: str
    variables: Mapping[str, Variable]
    can_get_and_set_state: bool = False

    def __init__(self) -> None:
        self.log: collections.deque[str] = collections.deque(maxlen=2000)
        self.time: float | None = None

    # ------------------------------------------------------------------ lifecycle
    @abc.abstractmethod
    def instantiate(self) -> None:
        """Create the instance (``fmi2Instantiate``)."""

    @abc.abstractmethod
    def setup_experiment(self, start_time: float, stop_time: float | None) -> None:
        """``fmi2SetupExperiment`` [s]; also enters initialisation mode."""

    @abc.abstractmethod
    def exit_initialization_mode(self) -> None:
        """``fmi2ExitInitializationMode`` (parameters are validated here by our FMUs)."""

    @abc.abstractmethod
    def do_step(self, time: float, step_size: float) -> None:
        """Advance from ``time`` to ``time + step_size`` [s] with the inputs last set."""

    @abc.abstractmethod
    def close(self) -> None:
        """Terminate (when legal) and free the instance; safe to call twice."""

    # ------------------------------------------------------------------ batched exchange
    @abc.abstractmethod
    def bind(
        self,
        get: Mapping[str, tuple[np.ndarray, np.ndarray]],
        set_: Mapping[str, tuple[np.ndarray, np.ndarray]],
    ) -> None:
        """Bind the exchange buffers.

        Parameters
        ----------
        get, set_ : mapping base type -> (value_references, values)
            ``value_references`` a uint32 array, ``values`` an array of
            ``BASE_TYPE_DTYPES[base_type]`` of the same length (a view the master keeps
            reading/writing).
        """

    @abc.abstractmethod
    def get_outputs(self) -> None:
        """Fill the bound *get* buffers from the instance (one call per base type)."""

    @abc.abstractmethod
    def set_inputs(self) -> None:
        """Send the bound *set* buffers to the instance (one call per base type)."""

    # ------------------------------------------------------------------ one-off access
    @abc.abstractmethod
    def get_values(self, base_type: str, refs: Sequence[int]) -> list[Any]:
        """Read variables of one base type (``Real``, ``Integer``, ``Boolean``, ``String``)."""

    @abc.abstractmethod
    def set_values(self, base_type: str, refs: Sequence[int], values: Sequence[Any]) -> None:
        """Write variables of one base type."""

    # ------------------------------------------------------------------ state
    def get_state(self, previous: Any = None) -> Any:
        """Save the full state (may reuse ``previous``); needs ``can_get_and_set_state``."""
        raise FMUError(self.name, "fmi2GetFMUstate", self.time, ERROR, self.log,
                       "the slave cannot save its state (canGetAndSetFMUstate=false)")

    def set_state(self, state: Any) -> None:
        """Restore a state saved by :meth:`get_state`."""
        raise FMUError(self.name, "fmi2SetFMUstate", self.time, ERROR, self.log,
                       "the slave cannot restore its state (canGetAndSetFMUstate=false)")

    def free_state(self, state: Any) -> None:  # noqa: B027 - optional hook
        """Release a saved state."""

    def variable(self, name: str) -> Variable:
        """Look up a variable; ``KeyError`` naming the instance if absent."""
        try:
            return self.variables[name]
        except KeyError:
            raise KeyError(f"instance {self.name!r} has no variable {name!r}") from None
