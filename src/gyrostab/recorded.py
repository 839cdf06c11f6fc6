"""The recorded-run protocol: what every result of one simulation run offers.

:class:`RecordedRun` is met by every type that holds one recorded run, so that the run
figures (:mod:`cosim.studies.summary`), the plots and the report take any of them:

* :class:`cosim.SimulationResult` — a co-simulation through the FMUs;
* :class:`gyrostab.reference.Result` — a run of the monolithic reference (also each run of a
  :class:`gyrostab.reference.BatchResult`, ``batch.run(i)``);
* :class:`cosim.studies.report.Run` — a stored co-simulation of the report (with its case
  and, when it failed, its error).

Signals are named ``"<instance>.<variable>"`` (``"ship.roll"``), SI units, radians.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["RecordedRun"]


@runtime_checkable
class RecordedRun(Protocol):
    """One recorded simulation run.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Recording instants [s].
    names : sequence of str
        The recorded signals (without ``time``).
    meta : mapping
        What the run was (``parameter_set``, ``algorithm``, ``step_size``, ``engine``,
        ``params``, ``events``, ...; each type documents its keys); may be empty.
    wall_time : float
        Wall-clock time of the run [s] (NaN if unknown).
    """

    time: np.ndarray

    @property
    def names(self) -> Sequence[str]:
        """The recorded signals."""
        ...

    @property
    def meta(self) -> Mapping[str, Any]:
        """What the run was."""
        ...

    @property
    def wall_time(self) -> float:
        """Wall-clock time of the run [s]."""
        ...

    def __getitem__(self, name: str) -> np.ndarray:
        """The values of signal ``name`` at :attr:`time` (SI); ``KeyError`` if not recorded."""
        ...

    def __contains__(self, name: object) -> bool:
        """Whether signal ``name`` was recorded."""
        ...
