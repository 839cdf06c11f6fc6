"""The undamped baseline run of ``python -m cosim run`` (``controller.mode = "off"``, the same
sea), in a child process so that it runs beside the damped one; afterwards the same child
makes what needs both runs (the plots) while this process finishes (the summary).

:meth:`BaselineJob.result` raises :class:`BaselineError` (exit status 1) naming the cause, and
:class:`~cosim.interrupt.StopRequested` when a stop request ends the wait;
:meth:`BaselineJob.call` (or :meth:`~BaselineJob.submit`, :meth:`~BaselineJob.send` and
:meth:`~BaselineJob.answer`) runs a function of the baseline in the child, or here when the
child cannot (the same result either way); :meth:`close` stops the child and removes its
temporary files in every case.
"""

from __future__ import annotations

import os
import signal
import sys
import time as _time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .errors import one_line

__all__ = ["BaselineError", "BaselineJob"]


class BaselineError(RuntimeError):
    """The undamped baseline run failed (exit status 1); the message names the cause."""


def _baseline_worker_init(tmp: str, parent: int, unpacked: dict[str, Any] | None = None
                          ) -> None:
    """Child-process set-up (:func:`cosim.child_process.init_child`): temporary files under
    the parent's ``tmp`` (the parent removes it, even after killing the child), the parent's
    unpacked SSP and FMUs reused, Ctrl-C and hang-up ignored (the parent stops the child),
    and exit when the parent is gone."""
    from cosim.child_process import init_child

    init_child(tmp, parent, unpacked)


def _baseline_worker(ssp: Any, events: list[Any], kwargs: dict[str, Any]) -> tuple:
    """Child-process body of :class:`BaselineJob`: simulate ``ssp`` (a path, or the parent's
    loaded :class:`cosim.System` in a forked child), return plain picklable data."""
    # Submodule imports: they work even where ``cosim`` resolves as a namespace package.
    from cosim.manipulators import Scenario
    from cosim.run import simulate

    try:
        scenario = Scenario(events, name="baseline") if events else None
        result = simulate(ssp, scenario=scenario, **kwargs)
    except Exception as exc:  # exceptions with custom __init__ do not unpickle: send text
        return ("error", one_line(exc))
    return ("ok", result.time, list(result.names), result.data, result.meta, result.logs)


def _baseline_main(reply_to: Any, requests: Any, tmp: str, parent: int,
                   unpacked: dict[str, Any], preload: Callable[[], None] | None, ssp: Any,
                   events: list[Any], kwargs: dict[str, Any], forked: bool = False) -> None:
    """Child-process entry of :class:`BaselineJob`: set up, simulate, call ``preload`` (the
    imports of the call to come, while the parent still steps: the reply waits for the
    parent to read it anyway), send the reply, then serve the parent's call."""
    if forked:
        _forget_parent_signals()
    _baseline_worker_init(tmp, parent, unpacked)
    reply = _baseline_worker(ssp, events, kwargs)
    if reply[0] == "ok" and preload is not None:
        try:
            preload()
        except Exception:  # the call imports the same again and reports what fails
            pass
    reply_to.send(reply)
    if reply[0] == "ok":
        from cosim.result import SimulationResult

        _serve(reply_to, requests, SimulationResult(*reply[1:]))
    reply_to.close()
    # Everything is sent and the FMUs are freed: end now, without the interpreter's
    # finalisation (tenths of a second with matplotlib and the FMUs' modules loaded), for
    # the parent's close() waits for this process.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _forget_parent_signals() -> None:
    """In a forked child: SIGTERM kills it again (:meth:`BaselineJob.close` sends it; the
    parent's flag handler was inherited) and no stop request or listener of the parent's is
    kept (SIGINT and SIGHUP are ignored from the fork on, see :meth:`BaselineJob._start`)."""
    from .. import interrupt

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    interrupt.reset()
    interrupt.forget_listeners()


def _can_fork() -> bool:
    """Whether the baseline's child can be a fork of this process: POSIX ``fork`` and no
    other thread (a thread's locks would stay held in the copy)."""
    import multiprocessing
    import threading

    return ("fork" in multiprocessing.get_all_start_methods()
            and threading.active_count() == 1)


def _serve(reply_to: Any, requests: Any, baseline: Any) -> None:
    """Answer the ``(function, args, follow_up)`` request with ``("ok", function(baseline,
    *args))`` (with ``follow_up``: ``function(baseline, receive, *args)``, ``receive()`` the
    parent's next message) or ``("error", text)``; return without one at ``None`` or the end
    of the parent's pipe."""
    try:
        request = requests.recv()
    except (EOFError, OSError):
        return
    if request is None:
        return
    function, args, follow_up = request
    try:
        front = (requests.recv,) if follow_up else ()
        answer: tuple = ("ok", function(baseline, *front, *args))
    except Exception as exc:  # also the end of the parent's pipe while receiving
        answer = ("error", one_line(exc))
    try:
        reply_to.send(answer)  # one call per job: the child ends here
    except OSError:  # the parent is no longer listening
        pass


class BaselineJob:
    """The undamped baseline run (``controller.mode = "off"``), in a separate process.

    On a machine with two or more cores the baseline runs in parallel with the damped
    run, so ``run`` costs about one simulation's wall time instead of two. A separate
    process also keeps the two runs' FMU instances (and pythonfmu's embedded-module
    state) apart. On a single core the child runs after the damped run.

    The child is one process that sends its reply through a one-way pipe; parent
    and child share no lock, so killing the child at any moment (a signal to the process
    group) can neither hang :meth:`close` nor lose the reply silently: a child that ends
    without a reply is a :class:`BaselineError`. Before its reply the child calls
    ``preload``; after it, it waits for one :meth:`call` request on a second one-way pipe;
    :meth:`close` ends it.

    The child is a ``fork`` of this process when it has no other thread (POSIX): it starts
    in milliseconds with the modules and the loaded system of this one (``system``), ahead
    of this process's own set-up; else a ``spawn`` process that imports and loads the system
    itself (about a second of one core). Either way it instantiates FMUs of its own.

    Parameters
    ----------
    ssp : Path
        The system file (a spawned child loads it).
    system : cosim.System, optional
        ``ssp`` as this process loaded it, for a forked child (else it loads ``ssp``).
    events : list of Event
        Scenario events (the same as the damped run: the same sea).
    preload : callable, optional
        Called in the child after its run, before its reply (importable by name): the
        imports of the function :meth:`call` will send.
    **kwargs
        Passed to :func:`cosim.simulate` (``parameter_set``, ``params``, ``stop_time``, ...).
    """

    #: Seconds :meth:`close` waits for the child after SIGTERM before it sends SIGKILL.
    TERMINATE_GRACE = 5.0
    #: Seconds :meth:`call` waits for the child's answer before it does the work here instead.
    CALL_TIMEOUT = 120.0

    def __init__(self, ssp: Path, *, events: Sequence[Any] = (),
                 preload: Callable[[], None] | None = None, system: Any = None,
                 **kwargs: Any) -> None:
        import multiprocessing

        from ..ssp.archive import shared_unpacked, temp_dir

        self._forked = _can_fork()
        self._context: Any = multiprocessing.get_context("fork" if self._forked else "spawn")
        self._tmp = temp_dir("baseline")
        source = system if self._forked and system is not None else str(ssp)
        # the child reuses this process's unpacked copies: the unpack limit bounds both
        self._args = (str(self._tmp), os.getpid(), shared_unpacked(), preload, source,
                      list(events), dict(kwargs), self._forked)
        self._process: Any = None
        self._reply: Any = None
        self._requests: Any = None
        self._baseline: Any = None
        self._call: tuple | None = None  # (function, args, follow_up, deadline) submitted
        self._child_calls = False  # the call went to the child (it may still fail there)
        self._follow_up: list[Any] = []  # what send() sent
        if (os.cpu_count() or 1) >= 2:
            self._start()

    def _start(self) -> None:
        receiver, sender = self._context.Pipe(duplex=False)
        requests_in, requests_out = self._context.Pipe(duplex=False)
        # SIG_IGN survives fork and exec: the child ignores a Ctrl-C or a hang-up sent to the whole
        # process group from its first instruction on (its Python then installs no
        # KeyboardInterrupt), and so does multiprocessing's resource tracker if it starts now.
        previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGHUP)}
        try:
            process = self._context.Process(target=_baseline_main,
                                            args=(sender, requests_in, *self._args),
                                            name="cosim-baseline", daemon=True)
            process.start()
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)
            sender.close()  # the child holds the only write end: end of file when it ends
            requests_in.close()
        self._process, self._reply, self._requests = process, receiver, requests_out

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
        self._baseline = SimulationResult(time, names, data, meta, logs)
        return self._baseline

    def call(self, function: Callable[..., Any], *args: Any) -> Any:
        """``function(baseline, *args)``, computed in the child (beside this process) when it
        answers within :data:`CALL_TIMEOUT`, else here: the same value either way (an error
        in the child is computed again here, so it is raised as it is).

        One call per job (the child exits after its answer); ``function`` must be importable
        by name (the child unpickles it); call :meth:`result` first. Stop requests do not end
        the wait: the run is complete.
        """
        self.submit(function, *args)
        return self.answer()

    def submit(self, function: Callable[..., Any], *args: Any, follow_up: bool = False
               ) -> None:
        """Start :meth:`call`'s work in the child and return; :meth:`answer` gives its value.

        With ``follow_up`` the work is ``function(baseline, receive, *args)``: each
        ``receive()`` returns the next value :meth:`send` sends (computed here meanwhile).
        """
        if self._baseline is None:
            raise RuntimeError("BaselineJob.submit: result() first")
        if self._call is not None:
            raise RuntimeError("BaselineJob.submit: one call per job")
        self._call = (function, args, follow_up, _time.monotonic() + self.CALL_TIMEOUT)
        if self._process is None or not self._process.is_alive():
            return
        try:  # the child waits for it since its reply: the send does not block for long
            self._requests.send((function, args, follow_up))
            self._child_calls = True
        except OSError:  # the child ended: the work is done here
            pass

    def send(self, value: Any) -> None:
        """Give the submitted call's next ``receive()`` its value (see :meth:`submit`)."""
        if self._call is None or not self._call[2]:
            raise RuntimeError("BaselineJob.send: no call with follow_up submitted")
        self._follow_up.append(value)
        if self._child_calls:
            try:
                self._requests.send(value)
            except OSError:  # the child ended: the work is done here
                self._child_calls = False

    def answer(self) -> Any:
        """The submitted call's value: the child's answer, else computed here (see
        :meth:`call`)."""
        if self._call is None:
            raise RuntimeError("BaselineJob.answer: nothing submitted")
        function, args, follow_up, deadline = self._call
        if self._child_calls:
            try:
                reply = self._receive(deadline)
            except (EOFError, OSError):  # the child ended: the work is done here
                reply = None
            if reply is not None and reply[0] == "ok":
                return reply[1]
        if not follow_up:
            return function(self._baseline, *args)
        values = iter(list(self._follow_up))

        def receive() -> Any:
            try:
                return next(values)
            except StopIteration:
                raise RuntimeError("BaselineJob: receive() beyond what send() sent") from None

        return function(self._baseline, receive, *args)

    def _receive(self, deadline: float) -> tuple | None:
        """The child's next message, or None once it is gone or the deadline passed."""
        while not self._reply.poll(0.05):
            if not self._process.is_alive():
                return self._reply.recv() if self._reply.poll(0) else None
            if _time.monotonic() > deadline:
                return None
        return self._reply.recv()

    def close(self) -> None:
        """Stop the child process (also when the damped run failed) and remove its files."""
        from ..ssp.archive import remove_temp_dir

        try:
            process = self._process
            if self._requests is not None:
                try:  # the child ends by itself at the end of its request pipe
                    self._requests.close()
                except OSError:
                    pass
                if process is not None and process.is_alive():
                    process.join(1.0)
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
