"""The baseline child of ``cosim run``: killed at any moment, it is an error, never a hang.

A signal to the whole process group (SIGTERM) also reaches the baseline's child process. A
multiprocessing pool hangs when its worker dies: the task is lost (the result never comes)
and a worker killed while holding the pool's queue lock deadlocks ``Pool.terminate``. The
baseline is one child with a one-way pipe, so its death is an end of file.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time

import pytest
from reliability_helpers import SSP, needs_build

from cosim.cli.baseline import BaselineError, BaselineJob

pytestmark = [needs_build, pytest.mark.skipif(os.name != "posix", reason="POSIX signals"),
              pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: the baseline runs "
                                 "after the damped run")]

WAIT = 60.0  # [s] far above the ~0.2 s the parent needs once the child is gone


def _within(seconds: float, call) -> tuple[bool, BaseException | None]:
    """Run ``call()`` in a thread: (returned in time, the exception it raised)."""
    raised: list[BaseException] = []

    def body() -> None:
        try:
            call()
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            raised.append(exc)

    thread = threading.Thread(target=body, daemon=True)
    thread.start()
    thread.join(seconds)
    return not thread.is_alive(), (raised[0] if raised else None)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_killed_baseline_child_is_an_error_not_a_hang(signum):
    before = set(multiprocessing.active_children())
    job = BaselineJob(SSP, parameter_set="default", stop_time=600.0,
                      params={"controller.mode": "off"}, record=("ship.roll",))
    tmp = job._tmp
    try:
        time.sleep(1.0)  # starting up or stepping: either moment must end the same way
        children = [p for p in multiprocessing.active_children() if p not in before]
        assert children, "the baseline runs in a child process"
        for child in children:
            os.kill(child.pid, signum)
        done, exc = _within(WAIT, job.result)
        assert done, f"result() still waits {WAIT:g} s after its process was killed"
        assert isinstance(exc, BaselineError), repr(exc)
        assert "without a result" in str(exc)
    finally:
        done, exc = _within(WAIT, job.close)
    assert done and exc is None, f"close() did not return within {WAIT:g} s: {exc!r}"
    assert not tmp.exists(), "the baseline's temporary directory is removed"


def _where_and_rows(baseline, every):
    """Run by BaselineJob.call: the process it ran in and the decimated baseline's rows."""
    return os.getpid(), len(baseline.decimated(every).time)


def _decimated(baseline, every):
    return baseline.decimated(every)  # every = 0 raises ValueError


@pytest.mark.slow  # three 0.5 s baselines in fresh child processes: ~8 s idle, 20 s loaded
def test_call_runs_in_the_child_else_here_with_the_same_value_or_error():
    values = {}
    for case in ("child", "killed", "error"):
        job = BaselineJob(SSP, parameter_set="default", stop_time=0.5,
                          params={"controller.mode": "off"}, record=("ship.roll",),
                          preload=os.getcwd)  # any importable callable
        try:
            baseline = job.result()
            if case == "killed":  # gone before the call: the work is done here
                os.kill(job._process.pid, signal.SIGKILL)
                job._process.join(WAIT)
            if case == "error":
                with pytest.raises(ValueError, match="every must be >= 1"):
                    job.call(_decimated, 0)  # raised in the child, raised again here
                continue
            done, exc = _within(WAIT, lambda: values.setdefault(
                case, job.call(_where_and_rows, 7)))  # noqa: B023 - called at once
            assert done and exc is None, f"{case}: call() {exc!r}"
            assert len(baseline.time) == 501
        finally:
            job.close()
    assert values["child"][0] != os.getpid() and values["killed"][0] == os.getpid()
    assert values["child"][1] == values["killed"][1] == 500 // 7 + 2  # the same rows



def _with_follow_up(baseline, receive, every):
    """Run by BaselineJob.submit(follow_up=True): rows, then what send() sent, and where."""
    rows = len(baseline.decimated(every).time)
    return os.getpid(), rows, receive(), receive()


def test_a_submitted_call_gets_what_send_sends_in_the_child_else_here():
    answers = {}
    for case in ("child", "killed"):
        job = BaselineJob(SSP, parameter_set="default", stop_time=0.5,
                          params={"controller.mode": "off"}, record=("ship.roll",))
        try:
            job.result()
            if case == "killed":  # gone before the call: the work is done here
                os.kill(job._process.pid, signal.SIGKILL)
                job._process.join(WAIT)
            job.submit(_with_follow_up, 7, follow_up=True)
            job.send({"first": 1})
            job.send([2])
            done, exc = _within(WAIT, lambda: answers.setdefault(
                case, job.answer()))  # noqa: B023 - called at once
            assert done and exc is None, f"{case}: answer() {exc!r}"
        finally:
            job.close()
    assert answers["child"][0] != os.getpid() and answers["killed"][0] == os.getpid()
    assert answers["child"][1:] == answers["killed"][1:] == (500 // 7 + 2, {"first": 1}, [2])


def test_a_forked_and_a_spawned_child_give_the_same_baseline(monkeypatch):
    """The child is a fork of a single-threaded process, else spawned: the same run.

    The fork is allowed beside the idle threads other libraries leave in the suite's process
    (dask's offload thread after the tuner's tests); the spawn is the real decision beside a
    thread of this test's own."""
    import numpy as np

    from cosim.cli import baseline as baseline_module

    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork start method on this platform")
    can_fork = baseline_module._can_fork
    runs = {}
    for how in ("fork", "spawn"):
        release = threading.Event()
        other = threading.Thread(target=release.wait, daemon=True)  # another thread: spawn
        if how == "spawn":
            other.start()
            monkeypatch.setattr(baseline_module, "_can_fork", can_fork)
            assert not can_fork()
        else:
            monkeypatch.setattr(baseline_module, "_can_fork", lambda: True)
        try:
            job = BaselineJob(SSP, parameter_set="default", stop_time=0.5,
                              params={"controller.mode": "off"}, record=("ship.roll",))
            try:
                assert job._forked == (how == "fork")
                runs[how] = job.result()
            finally:
                job.close()
        finally:
            release.set()
    assert np.array_equal(runs["fork"].time, runs["spawn"].time)
    assert np.array_equal(runs["fork"].data, runs["spawn"].data)  # bit for bit
