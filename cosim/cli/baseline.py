"""The undamped baseline run of ``python -m cosim run`` (``controller.mode = "off"``, the same
sea), in a child process so that it runs beside the damped one.

:meth:`BaselineJob.result` raises :class:`BaselineError` (exit status 1) naming the cause, and
:class:`~cosim.interrupt.StopRequested` when a stop request ends the wait; :meth:`close`
stops the child and removes its temporary files in every case.
"""

from __future__ import annotations

import os
import signal
import sys
import time as _time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .errors import one_line

__all__ = ["BaselineError", "BaselineJob"]


class BaselineError(RuntimeError):
    """The undamped baseline run failed (exit status 1); the message names the cause."""


def _baseline_worker_init(tmp: str, parent: int, unpacked: dict[str, Any] | None = None
                          ) -> None:
    """Child-process set-up: temporary files under the parent's ``tmp`` (the parent removes
    it, even after killing the child), the parent's unpacked SSP and FMUs reused
    (:func:`cosim.ssp.archive.adopt_unpacked`), Ctrl-C ignored (the parent stops the child),
    and exit when the parent is gone."""
    import tempfile
    import threading

    from cosim.ssp.archive import adopt_unpacked

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["TMPDIR"] = tmp
    tempfile.tempdir = tmp
    adopt_unpacked(unpacked)

    def watch() -> None:
        while os.getppid() == parent:
            _time.sleep(0.5)
        os._exit(3)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def _baseline_worker(ssp: str, events: list[Any], kwargs: dict[str, Any]) -> tuple:
    """Child-process body of :class:`BaselineJob`: simulate, return plain picklable data."""
    # Submodule imports: they work even where ``cosim`` resolves as a namespace package.
    from cosim.manipulators import Scenario
    from cosim.run import simulate

    try:
        scenario = Scenario(events, name="baseline") if events else None
        result = simulate(ssp, scenario=scenario, **kwargs)
    except Exception as exc:  # exceptions with custom __init__ do not unpickle: send text
        return ("error", one_line(exc))
    return ("ok", result.time, list(result.names), result.data, result.meta, result.logs)


def _baseline_main(reply_to: Any, tmp: str, parent: int, unpacked: dict[str, Any],
                   ssp: str, events: list[Any], kwargs: dict[str, Any]) -> None:
    """Child-process entry of :class:`BaselineJob`: set up, simulate, send the reply, exit."""
    _baseline_worker_init(tmp, parent, unpacked)
    reply_to.send(_baseline_worker(ssp, events, kwargs))
    reply_to.close()


class BaselineJob:
    """The undamped baseline run (``controller.mode = "off"``), in a separate process.

    On a machine with two or more cores the baseline runs in parallel with the damped
    run, so ``run`` costs about one simulation's wall time instead of two. A separate
    interpreter also keeps the two runs' FMU instances (and pythonfmu's embedded-module
    state) apart. On a single core the child runs after the damped run.

    The child is one ``spawn`` process that sends its reply through a one-way pipe and
    exits; parent and child share no lock, so killing the child at any moment (a signal to
    the process group) can neither hang :meth:`close` nor lose the reply silently: a child
    that ends without a reply is a :class:`BaselineError`.

    Parameters
    ----------
    ssp : Path
        The system file (the child loads it itself).
    events : list of Event
        Scenario events (the same as the damped run: the same sea).
    **kwargs
        Passed to :func:`cosim.simulate` (``parameter_set``, ``params``, ``stop_time``, ...).
    """

    #: Seconds :meth:`close` waits for the child after SIGTERM before it sends SIGKILL.
    TERMINATE_GRACE = 5.0

    def __init__(self, ssp: Path, *, events: Sequence[Any] = (), **kwargs: Any) -> None:
        import multiprocessing

        from ..ssp.archive import shared_unpacked, temp_dir

        self._context = multiprocessing.get_context("spawn")
        self._tmp = temp_dir("baseline")
        # the child reuses this process's unpacked copies: the unpack limit bounds both
        self._args = (str(self._tmp), os.getpid(), shared_unpacked(), str(ssp), list(events),
                      dict(kwargs))
        self._process: Any = None
        self._reply: Any = None
        if (os.cpu_count() or 1) >= 2:
            self._start()

    def _start(self) -> None:
        receiver, sender = self._context.Pipe(duplex=False)
        # SIG_IGN survives exec: the child ignores a Ctrl-C sent to the whole process group
        # from its first instruction on (its Python then installs no KeyboardInterrupt).
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            process = self._context.Process(target=_baseline_main, args=(sender, *self._args),
                                            name="cosim-baseline", daemon=True)
            process.start()
        finally:
            signal.signal(signal.SIGINT, previous)
            sender.close()  # the child holds the only write end: end of file when it ends
        self._process, self._reply = process, receiver

    def result(self) -> Any:
        """Wait for the run and return its :class:`cosim.SimulationResult`.

        Raises
        ------
        BaselineError
            If the baseline simulation failed or its process ended without a result.
        """
        from ..interrupt import check
        from ..result import SimulationResult

        if self._process is None:  # one core: run it now, still in a child process
            self._start()
        reply_pipe = self._reply
        if not reply_pipe.poll(0):
            print("waiting for the baseline run (controller off) ...", file=sys.stderr,
                  flush=True)
        while not reply_pipe.poll(0.1):  # a short wait at a time: a stop request ends it
            check()
        try:
            reply = reply_pipe.recv()
        except EOFError:
            self._process.join(self.TERMINATE_GRACE)
            raise BaselineError("baseline run (controller.mode = off): its process ended "
                                f"without a result (exit status {self._process.exitcode})"
                                ) from None
        if reply[0] == "error":
            raise BaselineError(f"baseline run (controller.mode = off): {reply[1]}")
        _, time, names, data, meta, logs = reply
        return SimulationResult(time, names, data, meta, logs)

    def close(self) -> None:
        """Stop the child process (also when the damped run failed) and remove its files."""
        from ..ssp.archive import remove_temp_dir

        try:
            process = self._process
            if process is not None:
                if process.is_alive():
                    process.terminate()
                    process.join(self.TERMINATE_GRACE)
                if process.is_alive():
                    process.kill()
                process.join()
            if self._reply is not None:
                self._reply.close()
        finally:
            remove_temp_dir(self._tmp)
