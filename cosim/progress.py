"""Progress of long commands: a live bar on a terminal, plain lines in logs.

The bar is written to ``stderr`` so that ``stdout`` stays clean for the run summary. On an
interactive terminal it is drawn in place, once a run has lasted longer than ``min_duration``
wall-clock seconds (a short run stays quiet). When the stream is not a TTY (CI logs, pipes,
``nohup``, a file) nothing is redrawn: one plain line is written every ``log_interval``
wall-clock seconds (default 10 s) while the run goes on, and a final line when it ends, so a
log shows that a 5-minute stage is alive and how far it is.

Example
-------
>>> bar = ProgressBar(stop_time=180.0)                     # doctest: +SKIP
>>> result = cosim.simulate(system, progress=bar)           # doctest: +SKIP
>>> bar.close()                                             # doctest: +SKIP

The bar is the master's ``progress(fraction, time)`` callback; :meth:`ProgressBar.update`
takes the simulated time alone.

Why not tqdm: tqdm 4.70 was tried; it writes a line per ``mininterval`` in a pipe too, but it
counts iterations, so the simulated time, the real-time factor and the stage counts of
``tune`` would still need this adapter, for a new run-time dependency; the bar itself is a
few lines (:meth:`ProgressBar.line`).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["ProgressBar", "format_duration"]


def format_duration(seconds: float) -> str:
    """Format a wall-clock duration compactly: ``"4.2 s"``, ``"3 min 05 s"``, ``"1 h 02 min"``.

    Parameters
    ----------
    seconds : float
        Duration [s]; negative, NaN or infinite values give ``"?"``.

    Returns
    -------
    str
    """
    if not math.isfinite(seconds) or seconds < 0.0:
        return "?"
    if seconds < 60.0:
        return f"{seconds:.1f} s"
    whole = int(round(seconds))
    if whole < 3600:
        return f"{whole // 60} min {whole % 60:02d} s"
    return f"{whole // 3600} h {(whole % 3600) // 60:02d} min"


class ProgressBar:
    """Progress of a simulation in simulated time, with ETA and real-time factor.

    Parameters
    ----------
    stop_time : float
        Simulated time at which the run ends [s].
    start_time : float, optional
        Simulated start time [s] (default 0).
    stream : text stream, optional
        Where to write (default ``sys.stderr``).
    interactive : bool, optional
        Draw the live bar. Default: ``stream.isatty()``.
    min_duration : float, optional
        Wall-clock time [s] a run must have lasted before the live bar appears (default 1 s).
    refresh_interval : float, optional
        Minimum wall-clock time [s] between two redraws (default 0.1 s), so the bar costs
        nothing measurable even when :meth:`update` is called every step.
    log_interval : float, optional
        When not interactive: wall-clock time [s] between two progress lines (default 10 s).
    width : int, optional
        Number of characters of the bar itself.
    label : str, optional
        Text in front of the bar.
    clock : callable, optional
        Wall clock returning seconds (default :func:`time.perf_counter`); injectable for tests.

    Notes
    -----
    The ETA assumes a constant real-time factor: ``eta = elapsed * (remaining / done)`` in
    simulated time. The real-time factor is simulated time / wall time.
    """

    def __init__(
        self,
        stop_time: float,
        start_time: float = 0.0,
        *,
        stream: TextIO | None = None,
        interactive: bool | None = None,
        min_duration: float = 1.0,
        refresh_interval: float = 0.1,
        log_interval: float = 10.0,
        width: int = 30,
        label: str = "simulating",
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        if not (math.isfinite(stop_time) and math.isfinite(start_time)) or stop_time < start_time:
            raise ValueError(
                f"progress: stop_time = {stop_time!r} must be finite and >= start_time "
                f"= {start_time!r}"
            )
        self.stop_time = float(stop_time)
        self.start_time = float(start_time)
        self.stream = stream if stream is not None else sys.stderr
        if interactive is None:
            isatty = getattr(self.stream, "isatty", None)
            interactive = bool(isatty()) if callable(isatty) else False
        self.interactive = interactive
        self.min_duration = float(min_duration)
        self.refresh_interval = float(refresh_interval)
        self.log_interval = float(log_interval)
        self.width = int(width)
        self.label = label
        self._clock = clock
        self._wall_start = clock()
        self._last_draw = -math.inf
        self._last_log = self._wall_start
        self._drawn = False
        self._closed = False
        self.time = self.start_time

    # ------------------------------------------------------------------ state
    @property
    def fraction(self) -> float:
        """Fraction of the simulated interval done, in [0, 1]."""
        span = self.stop_time - self.start_time
        if span <= 0.0:
            return 1.0
        return min(max((self.time - self.start_time) / span, 0.0), 1.0)

    @property
    def elapsed(self) -> float:
        """Wall-clock time since the bar was created [s]."""
        return self._clock() - self._wall_start

    def eta(self) -> float:
        """Estimated remaining wall-clock time [s] (``inf`` before any progress)."""
        done = self.fraction
        if done <= 0.0:
            return math.inf
        return self.elapsed * (1.0 - done) / done

    def real_time_factor(self) -> float:
        """Simulated time per wall-clock time so far (``nan`` before any wall time passed)."""
        elapsed = self.elapsed
        if elapsed <= 0.0:
            return math.nan
        return (self.time - self.start_time) / elapsed

    # ------------------------------------------------------------------ drawing
    def line(self) -> str:
        """The progress line as currently drawn (without carriage return)."""
        done = self.fraction
        filled = int(round(done * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        rtf = self.real_time_factor()
        rtf_text = f"{rtf:.1f}x real time" if math.isfinite(rtf) else "-"
        return (
            f"{self.label} [{bar}] {100.0 * done:5.1f}%  t = {self.time:.1f}/{self.stop_time:.1f} s"
            f"  elapsed {format_duration(self.elapsed)}  ETA {format_duration(self.eta())}"
            f"  {rtf_text}"
        )

    def final_line(self) -> str:
        """One-line summary written when the run ends."""
        rtf = self.real_time_factor()
        rtf_text = f" ({rtf:.1f}x real time)" if math.isfinite(rtf) else ""
        return (
            f"{self.label}: {self.time - self.start_time:.6g} s simulated in "
            f"{format_duration(self.elapsed)}{rtf_text}"
        )

    def update(self, time: float) -> None:
        """Report that the simulation has reached simulated time ``time`` [s].

        Cheap enough to call every step: it redraws at most every ``refresh_interval``.
        """
        self.time = float(time)
        if self._closed:
            return
        now = self._clock()
        if not self.interactive:
            if now - self._last_log >= self.log_interval:
                self._last_log = now
                self.stream.write(self.line() + "\n")
                self.stream.flush()
            return
        if now - self._wall_start < self.min_duration:
            return
        if now - self._last_draw < self.refresh_interval:
            return
        self._last_draw = now
        self.stream.write("\r" + self.line())
        self.stream.flush()
        self._drawn = True

    def __call__(self, fraction: float, time: float) -> None:
        """The master's progress callback: ``progress(fraction, time)``.

        :func:`cosim.simulate` calls it about every 1 % of the run; only ``time`` [s] is
        used (the fraction is recomputed from the start and stop times).
        """
        self.update(time)

    def close(self, time: float | None = None, *, final_line: bool = True) -> None:
        """Finish: erase the live bar (if drawn) and write the final line. Idempotent.

        Parameters
        ----------
        time : float, optional
            Simulated time reached [s] (default: the last update).
        final_line : bool
            Write the one-line summary (``False`` after a failed run: the error message
            follows instead).
        """
        if self._closed:
            return
        if time is not None:
            self.time = float(time)
        self._closed = True
        prefix = "\r\033[K" if self._drawn else ""
        if final_line:
            self.stream.write(prefix + self.final_line() + "\n")
        elif prefix:
            self.stream.write(prefix)
        self.stream.flush()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
