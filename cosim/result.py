"""The result of a co-simulation run: recorded time series, metadata and FMU logs.

:class:`SimulationResult` is what :meth:`cosim.execution.Execution.result` and
:func:`cosim.run.simulate` return; :meth:`SimulationResult.write` stores it as
``results.csv`` (fmpy's layout) and ``meta.json``.
"""

from __future__ import annotations

import json
import math
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .observers import summary_stats
from .results_file import atomic_write_text, write_csv

__all__ = ["SimulationResult"]


class SimulationResult:
    """Recorded time series and run metadata.

    Attributes
    ----------
    time : ndarray
        Sample times [s] (exactly ``t0 + n·h`` for the recorded steps ``n``).
    names : list of str
        ``"instance.variable"`` of each column.
    data : ndarray
        Shape ``(len(time), len(names))``.
    wall_time : float
        Wall-clock time of the whole run (setup + initialisation + stepping) [s].
    steps : int
        Base steps taken.
    init_residual : float
        Final residual of the initialisation fixed point.
    meta : dict
        ``algorithm``, ``step_size``, ``start_time``, ``stop_time``, ``parameter_set``,
        ``params``, ``parameter_values`` (instance -> variable -> value applied at set-up),
        ``decimation``, ``order``, ``init_iterations``, ``init_converged``,
        ``iterations`` (iterative), ``run_time`` (stepping only) [s], ``terminated_by``,
        ``error``, ``events`` applied, ...
    logs : dict of str to list of str
        FMU log lines per instance.
    units : dict of str to str
        Unit of each column, from the FMUs' modelDescription.xml (SI: ``"rad"``,
        ``"rad/s"``, ``"N.m"``, ...; ``""`` where the FMU gives none).
    completed : bool
        Whether the run reached its stop time.

    Examples
    --------
    >>> r = cosim.simulate("build/GyroStabilizer.ssp", stop_time=1.0)   # doctest: +SKIP
    >>> r["ship.roll"], r.units["ship.roll"]                            # doctest: +SKIP
    (array([...]), 'rad')
    >>> r.to_pandas()["ship.roll"]                  # pandas, if installed  # doctest: +SKIP
    """

    def __init__(self, time: np.ndarray, names: Sequence[str], data: np.ndarray,
                 meta: dict[str, Any], logs: Mapping[str, list[str]] | None = None, *,
                 units: Mapping[str, str] | None = None) -> None:
        self.time = np.asarray(time)
        self.names = list(names)
        self.data = np.asarray(data)
        self.meta = dict(meta)
        self.logs = dict(logs or {})
        given = dict(units or {})
        self.units = {n: str(given.get(n, "")) for n in self.names}
        self._col = {n: j for j, n in enumerate(self.names)}

    @property
    def wall_time(self) -> float:
        """Wall-clock time of the run [s]."""
        return float(self.meta.get("wall_time", math.nan))

    @property
    def steps(self) -> int:
        """Base steps taken."""
        return int(self.meta.get("steps", 0))

    @property
    def init_residual(self) -> float:
        """Final residual of the initialisation fixed point."""
        return float(self.meta.get("init_residual", math.nan))

    @property
    def completed(self) -> bool:
        """Whether the stop time was reached."""
        return bool(self.meta.get("completed", False))

    def __getitem__(self, name: str) -> np.ndarray:
        """Column ``"instance.variable"``."""
        try:
            return self.data[:, self._col[name]]
        except KeyError:
            raise KeyError(f"{name!r} was not recorded (recorded: "
                           f"{', '.join(self.names[:8])}{'...' if len(self.names) > 8 else ''})"
                           ) from None

    def __contains__(self, name: object) -> bool:
        return name in self._col

    def to_pandas(self) -> Any:
        """The time series as a :class:`pandas.DataFrame` (pandas is optional).

        Index ``time`` [s]; one column per ``"instance.variable"``, SI values as recorded;
        ``df.attrs["units"]`` maps each column to its unit and ``df.attrs["meta"]`` is
        :attr:`meta`.

        Raises
        ------
        ImportError
            pandas is not installed (``pip install pandas``); the project does not need it.
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("SimulationResult.to_pandas() needs pandas, which gyrostab does "
                              "not install: pip install pandas (or use result.time, "
                              "result[name], result.units)") from None
        frame = pd.DataFrame(self.data, index=pd.Index(self.time, name="time"),
                             columns=list(self.names))
        frame.attrs["units"] = dict(self.units)
        frame.attrs["meta"] = dict(self.meta)
        return frame

    def to_csv(self, path: str | pathlib.Path) -> pathlib.Path:
        """Write fmpy's CSV layout (``time`` then ``instance.variable`` columns)."""
        return write_csv(path, self.time, self.names, self.data)

    def decimated(self, every: int) -> SimulationResult:
        """The rows a ``Recorder(every=every)`` of the same run keeps: the first row, every
        ``every``-th row after it and the last one (the same values, bit for bit).

        For a result recorded at every base step (row ``i`` = step ``i``); ``every = 1``
        returns ``self``.
        """
        if int(every) < 1:
            raise ValueError(f"decimated: every must be >= 1, got {every!r}")
        if every == 1 or len(self.time) == 0:
            return self
        rows = np.arange(0, len(self.time), int(every))
        if rows[-1] != len(self.time) - 1:
            rows = np.append(rows, len(self.time) - 1)
        return SimulationResult(self.time[rows], self.names, self.data[rows], self.meta,
                                self.logs)

    def summary(self) -> dict[str, dict[str, float]]:
        """Min, max, mean and RMS of every recorded variable."""
        return summary_stats(self.names, self.data)

    def write(self, out_dir: str | pathlib.Path, *, csv: bool = True) -> pathlib.Path:
        """Write ``results.csv`` (unless ``csv=False``: a stream wrote it) and ``meta.json``
        (metadata + logs) into ``out_dir``, each atomically."""
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        if csv:
            self.to_csv(out / "results.csv")
        doc = {"meta": _jsonable(self.meta), "logs": self.logs}
        atomic_write_text(out / "meta.json", json.dumps(doc, indent=2))
        return out

    def __repr__(self) -> str:
        return (f"SimulationResult({len(self.time)} rows x {len(self.names)} variables, "
                f"steps={self.steps}, algorithm={self.meta.get('algorithm')!r})")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)
