"""Stop requests: SIGINT / SIGTERM / SIGHUP become a flag that the run checks at step boundaries.

The FMUs' Python code runs on the main thread, where CPython runs signal handlers. A handler
that raises (the default ``KeyboardInterrupt``) would land inside an FMU callback and turn
into ``fmi2Fatal``; the handler here only records the first signal and tells the listeners
(cheap callables, e.g. a streaming observer that then checks at its next step). The run raises
:class:`StopRequested` at the next step boundary, from plain Python code. Later signals are
counted and otherwise ignored, so they cannot interrupt the final writing of the results.

Usage::

    with interrupt.catch_signals():
        ...                      # interrupt.check() where stopping is safe

SIGHUP (the terminal closed) is handled like SIGTERM; the exit status of a stopped command is
``128 + signal`` (130 SIGINT, 143 SIGTERM, 129 SIGHUP). :func:`catch_signals` with
``raising=True`` raises :class:`StopRequested` from the handler at once instead, for commands
whose main thread runs no FMU (``size``). :func:`children_immune` starts child processes
(dask workers, a process pool) with the three signals blocked, so that a signal to the whole
process group reaches the parent only, which then stops them itself.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import time
from collections.abc import Callable, Iterator

__all__ = [
    "HANDLED_SIGNALS",
    "StopRequested",
    "children_immune",
    "signals_blocked",
    "catch_signals",
    "install",
    "running_as_cli",
    "requested",
    "check",
    "add_listener",
    "remove_listener",
    "exit_status",
    "signal_name",
    "reset",
    "forget_listeners",
]

#: The signals that ask a command to stop.
HANDLED_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_HANDLED = HANDLED_SIGNALS
_state: dict[str, object] = {"signal": None, "wall": None, "count": 0}
_listeners: list[Callable[[], None]] = []


class StopRequested(BaseException):
    """The user asked the run to stop (a BaseException, like KeyboardInterrupt, so that
    ``except Exception`` blocks do not swallow it).

    Attributes
    ----------
    signum : int
        The signal number (``signal.SIGINT`` or ``signal.SIGTERM``).
    time : float or None
        Simulated time [s] of the step boundary where the run stopped (set by who raises).
    """

    def __init__(self, signum: int, time: float | None = None) -> None:
        self.signum = int(signum)
        self.time = time
        where = "" if time is None else f" at t = {time:g} s"
        super().__init__(f"{signal_name(signum)} received; stopped{where}")


def signal_name(signum: int) -> str:
    """``"SIGINT"`` for 2 etc."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def exit_status(signum: int) -> int:
    """The shell's exit status for a run stopped by ``signum`` (130 SIGINT, 143 SIGTERM, 129
    SIGHUP)."""
    return 128 + int(signum)


def _handler(signum: int, _frame: object) -> None:
    _state["count"] = int(_state["count"]) + 1  # type: ignore[call-overload]
    if _state["signal"] is not None:
        return
    _state["signal"] = signum
    _state["wall"] = time.monotonic()
    for listener in list(_listeners):
        try:
            listener()
        except Exception:  # pragma: no cover - a handler must never raise
            pass


def running_as_cli() -> bool:
    """Whether this interpreter is importing ``cosim`` for ``python -m cosim`` (not for
    ``-m cosim.ssp.export`` or a library user): then the handler is installed at once, before
    the heavy imports, and :mod:`cosim.cli` restores Python's own for commands other than
    ``run``."""
    argv = getattr(sys, "orig_argv", [])
    return sys.argv[:1] == ["-m"] and any(argv[i:i + 2] == ["-m", "cosim"]
                                          for i in range(len(argv)))


def _raising_handler(signum: int, frame: object) -> None:
    _handler(signum, frame)
    if int(_state["count"]) == 1:  # type: ignore[call-overload]
        raise StopRequested(signum)


def install(raising: bool = False) -> None:
    """Install the flag-setting handler for SIGINT, SIGTERM and SIGHUP (main thread only);
    with ``raising`` the first signal also raises :class:`StopRequested` where the main thread
    is."""
    for signum in _HANDLED:
        signal.signal(signum, _raising_handler if raising else _handler)


@contextlib.contextmanager
def catch_signals(raising: bool = False) -> Iterator[None]:
    """Install the handler for the block and restore the previous handlers afterwards."""
    previous = {s: signal.getsignal(s) for s in _HANDLED}
    install(raising)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


@contextlib.contextmanager
def signals_blocked() -> Iterator[None]:
    """Block SIGINT, SIGTERM and SIGHUP in this thread for the block; a signal that arrives
    meanwhile is delivered (its handler runs) when the block ends."""
    try:
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, _HANDLED)
    except (AttributeError, OSError, ValueError):  # pragma: no cover - not POSIX
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@contextlib.contextmanager
def children_immune() -> Iterator[None]:
    """:func:`signals_blocked` for starting processes: those started in the block (``spawn``
    keeps the mask across ``exec``) never receive the signals, so a Ctrl-C to the process
    group stops only the parent, which ends them (SIGKILL, or their own close)."""
    with signals_blocked():
        try:
            # multiprocessing's resource tracker (a child too, started on first use) unblocks
            # SIGINT and SIGTERM once it has spawned itself: start it now, then block again
            from multiprocessing import resource_tracker

            resource_tracker.ensure_running()
        except (ImportError, OSError):  # pragma: no cover - not POSIX
            pass
        signal.pthread_sigmask(signal.SIG_BLOCK, _HANDLED)
        yield


def requested() -> int | None:
    """The first signal received (``None`` if none)."""
    value = _state["signal"]
    return None if value is None else int(value)  # type: ignore[call-overload]


def check(time: float | None = None) -> None:
    """Raise :class:`StopRequested` if a stop was requested."""
    signum = requested()
    if signum is not None:
        raise StopRequested(signum, time)


def add_listener(listener: Callable[[], None]) -> None:
    """Call ``listener()`` (from the signal handler) when the first signal arrives."""
    _listeners.append(listener)
    if requested() is not None:
        listener()


def remove_listener(listener: Callable[[], None]) -> None:
    """Stop calling ``listener``."""
    with contextlib.suppress(ValueError):
        _listeners.remove(listener)


def reset() -> None:
    """Forget a received signal (tests; a new run in the same process)."""
    _state.update(signal=None, wall=None, count=0)


def forget_listeners() -> None:
    """Drop every listener (a forked child: its parent's listeners are not its own)."""
    _listeners.clear()
