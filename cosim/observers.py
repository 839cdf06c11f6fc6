"""Observers: objects told about every completed step (libcosim's observer role).

:class:`Recorder` keeps the time series of variables selected by glob patterns on
``"instance.variable"`` names (``"ship.*"``, ``"*.roll*"``), every ``every``-th step, in
preallocated numpy arrays (grown by doubling when the run length is unknown, so recording is
amortised O(1) per sample). It writes fmpy's result layout as CSV (``time`` then one
``instance.variable`` column per variable) and gives min/max/mean/RMS per variable.

Pattern semantics: wildcards match outputs, inputs and locals of type Real, Integer or Boolean;
parameters are recorded only when named exactly (``"wave.gain"``), so ``"*"`` gives the
signals without repeating constant parameters every row.

What a row holds: the row of time ``t_n+1`` is read from the slaves right after the step
``[t_n, t_n+1]``, so outputs are their values at ``t_n+1`` and *inputs* are the values that were
held over that step (libcosim's observers read them the same way). Variables of a decimated
slave are refreshed only when that slave is read (see :mod:`cosim.schedule`).
"""

from __future__ import annotations

import fnmatch
import pathlib
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from .interfaces import Observable

__all__ = ["Observer", "Recorder", "select_variables", "summary_stats"]

_RECORDABLE = ("Real", "Integer", "Boolean", "Enumeration")
_SIGNAL_CAUSALITIES = ("output", "input", "local")


class Observer:
    """Base class. Override the hooks you need.

    Hooks
    -----
    ``variables(observable)`` → names to read after every step (called before the exchange is
    built); ``start(observable)`` after initialisation (time ``t0``); ``step_complete(step,
    time)`` after base step ``step`` (the values now are those at ``time = t0 + step·h``);
    ``finish()`` when the run ends or fails. The execution is seen only as a
    :class:`~cosim.interfaces.Observable` (read access).
    """

    def variables(self, observable: Observable) -> Sequence[str]:
        """Names ``"instance.variable"`` this observer needs read every step."""
        return ()

    def start(self, observable: Observable) -> None:
        """Called once after initialisation."""

    def step_complete(self, step: int, time: float) -> None:
        """Called after every base step."""

    def next_call_step(self, step: int) -> int:
        """The first completed step ``>= step`` at which :meth:`step_complete` may act (the
        stepping core runs to it without calling Python, and calls it at its hand-backs);
        default ``step``: every step."""
        return step

    def finish(self) -> None:
        """Called once at the end (also after an error)."""


def select_variables(instances: Iterable[Any], patterns: Iterable[str]) -> list[str]:
    """Expand glob patterns to ``"instance.variable"`` names, in system/declaration order.

    Parameters
    ----------
    instances : iterable
        Objects with ``name`` and ``variables`` (``Observable.instances()``, or slaves).
    patterns : iterable of str
        ``fnmatch`` patterns; a pattern without wildcards must name an existing variable.

    Raises
    ------
    KeyError
        For an exact name that does not exist, or a pattern that matches nothing.
    """
    patterns = list(patterns)
    chosen: dict[str, None] = {}
    matched = dict.fromkeys(patterns, False)
    for s in instances:
        for v in s.variables.values():
            if v.type not in _RECORDABLE:
                continue
            full = f"{s.name}.{v.name}"
            for p in patterns:
                exact = not any(ch in p for ch in "*?[")
                if exact:
                    ok = p == full
                else:
                    ok = v.causality in _SIGNAL_CAUSALITIES and fnmatch.fnmatchcase(full, p)
                if ok:
                    chosen.setdefault(full, None)
                    matched[p] = True
    missing = [p for p, ok in matched.items() if not ok]
    if missing:
        raise KeyError(f"no recordable variable matches {', '.join(repr(m) for m in missing)}")
    return list(chosen)


def summary_stats(names: Sequence[str], data: np.ndarray) -> dict[str, dict[str, float]]:
    """Min, max, mean and RMS of each column of ``data`` (rows = samples)."""
    out = {}
    for j, n in enumerate(names):
        col = data[:, j].astype(float)
        if col.size == 0:
            out[n] = {"min": np.nan, "max": np.nan, "mean": np.nan, "rms": np.nan}
            continue
        out[n] = {"min": float(col.min()), "max": float(col.max()),
                  "mean": float(col.mean()), "rms": float(np.sqrt(np.mean(col * col)))}
    return out


def write_csv(path: str | pathlib.Path, time: np.ndarray, names: Sequence[str],
              data: np.ndarray) -> pathlib.Path:
    """Write ``time`` and the columns of ``data`` as CSV (fmpy's ``write_csv`` layout),
    atomically (temporary file + rename)."""
    from .results_file import atomic_target, csv_header

    path = pathlib.Path(path)
    table = np.column_stack([time, data]) if len(names) else time.reshape(-1, 1)
    with atomic_target(path) as tmp:  # never a truncated file, whatever interrupts
        np.savetxt(tmp, table, delimiter=",", header=csv_header(names), comments="",
                   fmt="%.17g")
    return path


class Recorder(Observer):
    """Record variables matching glob patterns every ``every`` base steps.

    Parameters
    ----------
    patterns : iterable of str
        Glob patterns on ``"instance.variable"`` (see module docstring). Default all signals.
    every : int
        Decimation: record the initial point and every ``every``-th step (and always the last
        step of a run that ends off the grid, see :meth:`finish`).
    capacity : int, optional
        Rows to preallocate; by default from the execution's stop time.

    Attributes
    ----------
    names : list of str
        Recorded variables (column order).
    """

    def __init__(self, patterns: Iterable[str] = ("*",), every: int = 1,
                 capacity: int | None = None) -> None:
        if int(every) < 1:
            raise ValueError(f"Recorder: every must be >= 1, got {every!r}")
        self.patterns = tuple(patterns)
        self.every = int(every)
        self._capacity = capacity
        self.names: list[str] = []
        self._rows = 0
        self._time = np.zeros(0)
        self._data = np.zeros((0, 0))
        self._last_step = -1

    # ------------------------------------------------------------------ hooks
    def variables(self, observable: Observable) -> Sequence[str]:
        self.names = select_variables(observable.instances(), self.patterns)
        return self.names

    def start(self, observable: Observable) -> None:
        self._observable = observable
        self._plan = observable.value_views(self.names)
        total = observable.total_steps
        rows = self._capacity or (total // self.every + 2 if total is not None else 1024)
        self._time = np.zeros(rows)
        self._data = np.zeros((rows, len(self.names)))
        self._rows = 0
        self._t0 = observable.start_time
        self._h = observable.step_size
        self._sample(0, observable.current_time)

    def step_complete(self, step: int, time: float) -> None:
        if step % self.every == 0:
            self._sample(step, time)

    def next_call_step(self, step: int) -> int:
        """The next multiple of ``every``."""
        return -(-step // self.every) * self.every

    def _sample(self, step: int, time: float) -> None:
        r = self._rows
        if r == self._time.shape[0]:
            self._grow()
        self._time[r] = time
        row = self._data[r]
        for Y, idx, cols in self._plan:
            if len(self._plan) == 1 and cols.size == row.size:
                row[:] = Y[idx]
            else:
                row[cols] = Y[idx]
        self._rows = r + 1
        self._last_step = step

    def _grow(self) -> None:
        n = max(16, 2 * self._time.shape[0])
        t = np.zeros(n)
        d = np.zeros((n, self._data.shape[1]))
        t[: self._rows] = self._time[: self._rows]
        d[: self._rows] = self._data[: self._rows]
        self._time, self._data = t, d

    def finish(self) -> None:
        """Record the final point if the run stopped between two recorded steps."""
        observable = getattr(self, "_observable", None)
        if observable is None or not observable.readable:
            return  # after a failure the values may be those of a half-finished step
        step = observable.step_count
        if step != self._last_step and self._rows > 0:
            self._sample(step, observable.current_time)

    # ------------------------------------------------------------------ results
    @property
    def time(self) -> np.ndarray:
        """Recorded times [s] (a view, length = rows recorded)."""
        return self._time[: self._rows]

    @property
    def data(self) -> np.ndarray:
        """Recorded values, shape ``(rows, len(names))`` (a view)."""
        return self._data[: self._rows]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            j = self.names.index(name)
        except ValueError:
            raise KeyError(f"{name!r} was not recorded") from None
        return self.data[:, j]

    def write_csv(self, path: str | pathlib.Path) -> pathlib.Path:
        """Write ``time,instance.variable,...`` rows (fmpy's result CSV layout)."""
        return write_csv(path, self.time, self.names, self.data)

    def summary(self) -> dict[str, dict[str, float]]:
        """``{name: {"min", "max", "mean", "rms"}}`` over the recorded samples."""
        return summary_stats(self.names, self.data)
