"""Signals at random moments to a real ``python -m cosim run``: the results are kept.

Each trial starts ``cosim run`` (with its undamped baseline worker) in its own session and
with a private $TMPDIR and sends the signal at a random moment: during start-up (0.2-1.5 s
after the spawn) or while stepping (0.1-3 s after the results file appeared; the start-up
itself takes 1-5 s on a loaded machine). Checked: the exit status
(130 SIGINT, 143 SIGTERM), one line ``interrupted at t = T s; N rows kept in PATH`` and no
traceback, a results.csv of N whole rows ending at T (a row every output step of 10 steps and
the last step: N = floor(n/10) + 1, plus 1 if n = T/h is off that grid),
summary.json saying when, no process of the run left, and an empty $TMPDIR. SIGKILL cannot be
handled: the streamed ``results.csv.part`` must hold whole rows up to the last flush, the
worker must exit by itself, and the next cosim command sweeps the dead run's directories.
The seed is printed in every assertion message; ``RELIABILITY_SEED`` replays a run.
"""

from __future__ import annotations

import json
import os
import pathlib
import random
import re
import signal
import subprocess
import sys
import time

import pytest
from reliability_helpers import REPO, SSP, cosim, needs_build

pytestmark = [needs_build, pytest.mark.skipif(sys.platform == "win32", reason="POSIX")]

SEED = int(os.environ.get("RELIABILITY_SEED", time.time_ns() % 1_000_000))
RNG = random.Random(SEED)
H = 0.001  # base step of build/GyroStabilizer.ssp [s]
EVERY = 10  # steps per results.csv row: cosim.cli.run.DEFAULT_OUTPUT_STEP / H
FLUSH = 1.0  # cosim.results_file.DEFAULT_FLUSH_INTERVAL [simulated s]
LINE = re.compile(r"^interrupted at t = (\S+) s; (\d+) rows kept in (.+)$")


def _start(out: pathlib.Path, tmp: pathlib.Path) -> subprocess.Popen:
    # faulthandler: a run that does not end is made to print every thread's stack (SIGABRT)
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONFAULTHANDLER": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "cosim", "run", str(SSP), "--set", "default", "--stop-time", "600",
         "--no-plot", "--out", str(out)],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)


def _wait_for_stepping(out: pathlib.Path, proc: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not (out / "results.csv.part").exists() and proc.poll() is None:
        assert time.monotonic() < deadline, "the run did not start stepping"
        time.sleep(0.01)


def _communicate(proc: subprocess.Popen, where: str, timeout: float = 60) -> tuple[str, str]:
    """The run's output once it exited; a run still alive after ``timeout`` seconds fails the
    trial with the Python stacks of its threads (SIGABRT to a faulthandler-enabled child)."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGABRT)
        try:
            _, stderr = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"{where}: the run did not end within {timeout:g} s of the signal; its "
                    f"stacks:\n{stderr[-8000:]}")


def _processes_using(tmp: pathlib.Path) -> list[int]:
    """PIDs whose environment's TMPDIR lies under ``tmp`` (the run and its worker)."""
    found = []
    for entry in pathlib.Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if any(v.startswith(b"TMPDIR=" + str(tmp).encode()) for v in environ):
            found.append(int(entry.name))
    return found


def _wait_gone(tmp: pathlib.Path, timeout: float = 5.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while (left := _processes_using(tmp)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


def _check_csv(path: pathlib.Path, whole_last_line: bool = True) -> tuple[int, float | None]:
    lines = path.read_text().split("\n")
    header, rows = lines[0].split(","), lines[1:]
    if rows and rows[-1] == "":
        rows.pop()
    elif rows and not whole_last_line:
        rows.pop()  # SIGKILL may cut the line being written
    for k, line in enumerate(rows):
        fields = line.split(",")
        assert len(fields) == len(header), f"row {k} has {len(fields)} fields"
        [float(f) for f in fields]
    times = [float(r.split(",", 1)[0]) for r in rows]
    assert times == sorted(times)
    return len(rows), (times[-1] if times else None)


def _figure(record_property, figure: dict) -> None:
    """The trial's figure (when, rows kept), with the seed: in the test's report
    (``record_property``, e.g. ``--junitxml``) and printed (``pytest -s``)."""
    figure = {"seed": SEED, **figure}
    record_property("signal_trial", json.dumps(figure))
    print("signal trial " + json.dumps(figure))


TRIALS = [("SIGINT", "process", "stepping"), ("SIGTERM", "process", "stepping"),
          ("SIGINT", "group", "stepping"), ("SIGTERM", "group", "stepping"),
          ("SIGINT", "twice", "stepping"), ("SIGTERM", "twice", "stepping"),
          ("SIGINT", "group", "startup"), ("SIGTERM", "process", "startup"),
          # the terminal closed: killed run, .part and ~1000 temporary entries left before
          ("SIGHUP", "group", "stepping")]


@pytest.mark.parametrize(("name", "how", "phase"), TRIALS,
                         ids=[f"{n}-{h}-{p}" for n, h, p in TRIALS])
def test_stop_signal_keeps_the_results(tmp_path, private_tmp, record_property, name, how,
                                       phase):
    signum = getattr(signal, name)
    delay = RNG.uniform(0.1, 3.0) if phase == "stepping" else RNG.uniform(0.2, 1.5)
    where = f"seed {SEED}, {name} to the {how} {delay:.2f} s into {phase}"
    out = tmp_path / "out"
    proc = _start(out, private_tmp)
    if phase == "stepping":
        _wait_for_stepping(out, proc)
    time.sleep(delay)
    target = -proc.pid if how == "group" else proc.pid
    os.kill(target, signum) if target > 0 else os.killpg(proc.pid, signum)
    if how == "twice":  # the second one lands while the results are being written
        time.sleep(0.05)
        if proc.poll() is None:
            os.kill(proc.pid, signum)
    stdout, stderr = _communicate(proc, where)
    assert proc.returncode == 128 + signum, f"{where}: exit {proc.returncode}\n{stderr}"
    assert "Traceback" not in stderr and "Fatal" not in stderr, f"{where}\n{stderr}"
    last = [ln for ln in stderr.splitlines() if ln.strip()][-1]
    match = LINE.match(last)
    assert match, f"{where}: last line {last!r}"
    t_stop, rows = float(match.group(1)), int(match.group(2))
    assert pathlib.Path(match.group(3)) == out / "results.csv"
    n, t_last = _check_csv(out / "results.csv")
    assert n == rows, where
    if rows:
        assert t_last == pytest.approx(t_stop, abs=1e-9), where
        steps = round(t_stop / H)
        assert rows == steps // EVERY + 1 + (steps % EVERY != 0), f"{where}: rows on the grid"
    assert not (out / "results.csv.part").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"]["signal"] == name, where
    assert summary["interrupted"]["time"] == pytest.approx(t_stop), where
    assert _wait_gone(private_tmp) == [], f"{where}: processes left"
    assert list(private_tmp.iterdir()) == [], f"{where}: temporary files left"
    _figure(record_property, {"trial": f"{name}-{how}-{phase}", "delay_s": round(delay, 2),
                              "t_stop_s": t_stop, "rows_kept": rows})


def test_sigkill_keeps_the_rows_streamed_so_far(tmp_path, private_tmp, record_property):
    delay = RNG.uniform(1.5, 3.0)
    where = f"seed {SEED}, SIGKILL {delay:.2f} s into stepping"
    out = tmp_path / "out"
    proc = _start(out, private_tmp)
    _wait_for_stepping(out, proc)
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    partial = out / "results.csv.part"
    n, t_last = _check_csv(partial, whole_last_line=False)
    if n:  # the rows on disk are whole and consecutive from t = 0, every output step
        assert n == round(t_last / (EVERY * H)) + 1, where
    assert _wait_gone(private_tmp, timeout=5.0) == [], f"{where}: the orphaned worker stays"
    # the killed run's directories stay behind until the next cosim command sweeps them
    cosim(["info", str(SSP)], private_tmp)
    assert list(private_tmp.iterdir()) == [], f"{where}: stale directories not swept"
    _figure(record_property, {"trial": "SIGKILL-process-stepping", "delay_s": round(delay, 2),
                              "t_last_s": t_last, "rows_kept": n})
