"""Exceptions raised by the gyrostab library.

Every error names the block and the variable it is about, so that the same message can be
forwarded unchanged through an FMU's logger (``fmi2Error``) or raised to a Python caller.
"""

from __future__ import annotations

__all__ = ["GyrostabError", "ParameterError", "InputError", "ModelError"]


class GyrostabError(Exception):
    """Base class of all errors raised by gyrostab."""


class ParameterError(GyrostabError, ValueError):
    """A parameter is missing, has the wrong type or lies outside its valid range.

    Parameters
    ----------
    block : str
        Block the parameter belongs to (``"ship"``, ``"motor"``, ...).
    name : str
        Parameter name, exactly as in the parameter dataclass and the FMU.
    value : object
        The offending value.
    reason : str
        What is wrong, e.g. ``"must be > 0"``.
    """

    def __init__(self, block: str, name: str, value: object, reason: str) -> None:
        self.block = block
        self.name = name
        self.value = value
        self.reason = reason
        super().__init__(f"{block}.{name} = {value!r}: {reason}")


class InputError(GyrostabError, ValueError):
    """An input signal is not finite (NaN or inf) or otherwise unusable.

    Parameters
    ----------
    block : str
        Block receiving the input.
    name : str
        Input name.
    value : float
        The offending value.
    time : float
        Simulation time [s] at which it was seen.
    reason : str
        What is wrong with it (default: not finite).
    """

    def __init__(self, block: str, name: str, value: float, time: float,
                 reason: str = "input must be finite") -> None:
        self.block = block
        self.name = name
        self.value = value
        self.time = time
        super().__init__(f"{block}.{name} = {value!r} at t = {time:.6g} s: {reason}")


class ModelError(GyrostabError, RuntimeError):
    """The model reached a state it cannot continue from (e.g. a non-finite state)."""
