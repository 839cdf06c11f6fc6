"""Observers: objects told about every completed step (libcosim's observer role).

:class:`Recorder` keeps the time series of variables selected by glob patterns on
``"instance.variable"`` names (``"ship.*"``, ``"*.roll*"``), every ``every``-th step, in
preallocated numpy arrays (grown by doubling when the run length is unknown, so recording is
amortised O(1) per sample). It writes fmpy's result layout as CSV (``time`` then one
``instance.variable`` column per variable) and gives min/max/mean/RMS per variable.
:class:`RecorderStream` streams a recorder's rows to ``results.csv`` while the run goes on
(:mod:`cosim.results_file`); it is where the Python stepping loop notices a stop request, at
a step boundary (:class:`cosim.interrupt.StopRequested`).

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
import os
import pathlib
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from . import interrupt
from .interfaces import Observable
from .results_file import DEFAULT_FLUSH_INTERVAL, ResultsStream, write_csv

__all__ = ["Observer", "Recorder", "RecorderStream", "select_variables", "summary_stats"]

_RECORDABLE = ("Real", "Integer", "Boolean", "Enumeration")
_SIGNAL_CAUSALITIES = ("output", "input", "local")


class Observer:
    """Base class. Override the hooks you need.

    Hooks
    -----
    ``variables(observable)`` → names to read after every step (called before the exchange is
    built); ``start(observable)`` after initialisation (time ``t0``); ``step_complete(step,
    time)`` after base step ``step`` (the values now are those at ``time = t0 + step·h``);
    ``exchange_rebuilt(observable)`` when the exchange vectors were replaced during the run;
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

    def exchange_rebuilt(self, observable: Observable) -> None:
        """Called when the execution rebuilt its exchange (an observer added, or an override
        of a new variable, during the run): value views taken before read the old vectors
        and must be taken again."""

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

    def exchange_rebuilt(self, observable: Observable) -> None:
        """Take the value views of the new exchange (the old vectors are no longer read)."""
        if getattr(self, "_plan", None) is not None:
            self._plan = observable.value_views(self.names)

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


class RecorderStream(Observer):
    """Stream a :class:`Recorder`'s rows to a :class:`ResultsStream`; stop on request.

    Add it *after* the recorder. Every ``flush_interval`` simulated seconds (in base steps)
    it hands the recorder's new rows to the stream; when :mod:`cosim.interrupt` reports a
    signal, the next step boundary hands over the rows, records
    ``execution.meta["interrupted"] = {"signal", "time"}`` and raises
    :class:`cosim.interrupt.StopRequested`.

    Parameters
    ----------
    recorder : Recorder
    path : path
        The final CSV file.
    flush_interval : float
        [simulated s].
    """

    def __init__(self, recorder: Recorder, path: str | os.PathLike[str], *,
                 flush_interval: float = DEFAULT_FLUSH_INTERVAL) -> None:
        self.recorder = recorder
        self.path = pathlib.Path(path)
        self.flush_interval = float(flush_interval)
        self.stream: ResultsStream | None = None
        self._handed = 0
        self._next = 0
        self._every = 1

    def start(self, execution: Observable) -> None:
        self._execution = execution
        self._every = max(1, round(self.flush_interval / execution.step_size))
        self.stream = ResultsStream(self.path, self.recorder.names,
                                    flush_interval=self.flush_interval)
        self._hand_over(execution.current_time)
        self._next = execution.step_count + self._every
        interrupt.add_listener(self._poke)

    def _poke(self) -> None:  # from the signal handler: look at the very next step
        self._next = 0

    def next_call_step(self, step: int) -> int:
        """The next flush step (the stepping core hands back there, so a stop request waits
        at most one flush interval there)."""
        return max(step, self._next)

    def step_complete(self, step: int, time: float) -> None:
        if step >= self._next:
            self._hand_over(time)
            signum = interrupt.requested()
            if signum is not None:
                self._execution.meta["interrupted"] = {
                    "signal": interrupt.signal_name(signum), "time": time}
                raise interrupt.StopRequested(signum, time)
            self._next = step + self._every

    def _hand_over(self, time: float) -> None:
        rec = self.recorder
        rows = rec.time.shape[0]
        if self.stream is not None:
            self.stream.rows(time, rec.time[self._handed:rows], rec.data[self._handed:rows])
        self._handed = rows

    def finish(self) -> None:
        """Hand over the last rows and close the stream (idempotent)."""
        interrupt.remove_listener(self._poke)
        if self.stream is None:
            return
        ex = getattr(self, "_execution", None)
        self._hand_over(ex.current_time if ex is not None else 0.0)
        self.stream.close()

    @property
    def rows_written(self) -> int:
        """Rows in the results file so far."""
        return 0 if self.stream is None else self.stream.rows_written
