"""Real-time pacing: an observer that holds a run to the wall clock (libcosim's real-time mode).

:class:`RealTimePacer` is an :class:`~cosim.observers.Observer`: after every completed base
step (simulated time ``t``) it waits until the wall clock reaches the step's deadline
``wall_0 + (t − t0) / factor``, where ``wall_0`` is the wall time at which the run started
stepping. It only reads the clock and sleeps: the algorithm, the slaves and the exchanged values
are untouched, so a paced run gives the same trajectories as an unpaced one.

A step whose outputs are ready after its deadline is a *deadline miss*; its lateness is the
wall time past the deadline. The schedule is absolute: a late step does not move the later
deadlines, so the run catches up (the next steps do not wait) as long as it can. :meth:`report`
gives the paced steps, the misses, the worst and the mean lateness [s] and the real-time factor
achieved; :func:`cosim.simulate` (``real_time=FACTOR``) puts it into ``meta["real_time"]`` and
``python -m cosim run --real-time [FACTOR]`` into the summary.

A factor above 1 runs faster than real time (``2`` = two simulated seconds per wall second),
below 1 slower. The pacer acts at every step, so the stepping core hands back to Python at
every step (:meth:`Observer.next_call_step`): pacing costs the core's batching, which is what
a hardware-in-the-loop run needs.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from typing import Any

from .interfaces import Observable
from .observers import Observer

__all__ = ["RealTimePacer"]


class RealTimePacer(Observer):
    """Hold a run to ``factor`` simulated seconds per wall-clock second.

    Parameters
    ----------
    factor : float
        Simulated time per wall time (``1.0`` = real time); finite and > 0.
    clock : callable, optional
        Wall clock in seconds (default :func:`time.perf_counter`); injectable for tests.
    sleep : callable, optional
        ``sleep(seconds)`` (default :func:`time.sleep`); injectable for tests.

    Raises
    ------
    ValueError
        If ``factor`` is not a finite number > 0.
    """

    def __init__(self, factor: float = 1.0, *, clock: Callable[[], float] = _time.perf_counter,
                 sleep: Callable[[float], None] = _time.sleep) -> None:
        try:
            factor = float(factor)
        except (TypeError, ValueError):
            raise ValueError(f"real-time factor {factor!r} is not a number") from None
        if not (math.isfinite(factor) and factor > 0.0):
            raise ValueError(f"real-time factor {factor!r} must be a finite number > 0")
        self.factor = factor
        self._clock = clock
        self._sleep = sleep
        self._observable: Observable | None = None
        self._t0 = 0.0
        self._wall0 = 0.0
        self._time = 0.0
        self.steps = 0
        self.misses = 0
        self.worst_lateness = 0.0
        self._late_total = 0.0

    def start(self, observable: Observable) -> None:
        """Start the schedule: now is the deadline of the execution's current time."""
        self._observable = observable
        self._t0 = self._time = float(observable.current_time)
        self._wall0 = self._clock()

    def step_complete(self, step: int, time: float) -> None:
        """Wait for the deadline of ``time`` [s], or count a miss if it has passed."""
        self._time = float(time)
        deadline = self._wall0 + (self._time - self._t0) / self.factor
        now = self._clock()
        self.steps += 1
        if now > deadline:
            late = now - deadline
            self.misses += 1
            self._late_total += late
            self.worst_lateness = max(self.worst_lateness, late)
        else:
            self._sleep(deadline - now)

    def finish(self) -> None:
        """Put :meth:`report` into the execution's ``meta["real_time"]``."""
        if self._observable is not None:
            self._observable.meta["real_time"] = self.report()

    def report(self) -> dict[str, Any]:
        """``factor``, ``steps`` paced, ``deadline_misses``, ``worst_lateness`` and
        ``mean_lateness`` [s] of the missed steps, ``achieved_factor`` (simulated / wall)."""
        wall = self._clock() - self._wall0
        simulated = self._time - self._t0
        return {
            "factor": self.factor,
            "steps": self.steps,
            "deadline_misses": self.misses,
            "worst_lateness": self.worst_lateness,
            "mean_lateness": self._late_total / self.misses if self.misses else 0.0,
            "achieved_factor": simulated / wall if wall > 0 else None,
        }
