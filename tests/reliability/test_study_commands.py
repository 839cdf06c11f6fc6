"""The study commands (``sweep``, ``report``, ``tune``, ``size``) meet the contract of ``run``.

* every bad value is exit 2 with one line naming the option, before anything runs;
* SIGINT, SIGTERM and SIGHUP to the whole process group stop them with exit 130 / 143 / 129
  and one line, keep what was done (the sweep's rows and their statistics, the report's
  co-simulations and a report of them), and leave no process and no temporary file (their
  dask workers and pool processes start with those signals blocked and are stopped by the
  command); the dask dashboard is off, or on 127.0.0.1 only.

Before: Ctrl-C gave a KeyboardInterrupt traceback of 25-84 lines; an FMU sweep kept none
of the 4 rows it had and no statistics file, and left 19 MB in 25 entries in $TMPDIR; a
report kept nothing of the 4 co-simulations done; SIGHUP was not handled.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import re
import signal
import subprocess
import sys
import time
import warnings

import pytest
from reliability_helpers import REPO, cosim, needs_build

from cosim.studies.dask_client import local_address

pytestmark = needs_build

#: A sweep on the fast reference model: 16 runs of 200 s with their baselines, ~11 s of CPU
#: each (22 s for 2 at load 24); the rows appear as each task of a few points ends.
GRID = """base_set = "lqr_1000"
stop_time = 200.0
seeds = 8
[grid]
rpm = [1000, 1500]
"""
SWEEP_LINE = re.compile(r"^interrupted by (SIG\w+); (\d+) of (\d+) runs kept in (\S+) "
                        r"\((\d+) failed\), their statistics in (\S+)$")


def _processes_using(tmp: pathlib.Path) -> list[int]:
    found = []
    for entry in pathlib.Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                environ = (entry / "environ").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"TMPDIR=" + str(tmp).encode() in environ:
                found.append(int(entry.name))
    return found


def _left_behind(tmp: pathlib.Path, timeout: float = 10.0) -> tuple[list[int], list[str]]:
    deadline = time.monotonic() + timeout
    while (procs := _processes_using(tmp)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return procs, sorted(p.name for p in tmp.iterdir())


def _start(args: list[str], tmp: pathlib.Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cosim", *args], cwd=REPO,
                            env={**os.environ, "TMPDIR": str(tmp)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _signal_when(proc: subprocess.Popen, ready, signum: int, timeout: float = 240) -> str:
    """Send ``signum`` to the process group once ``ready()``; the stderr once it ended.

    A command that does not get going within ``timeout`` s, or does not end within 120 s of
    the signal, is killed with its process group (a failed trial leaves nothing running)."""
    deadline = time.monotonic() + timeout
    try:
        while not ready():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the command did not get going"
            time.sleep(0.05)
        os.killpg(proc.pid, signum)
        _stdout, stderr = proc.communicate(timeout=120)
    except BaseException:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        with contextlib.suppress(Exception):
            proc.communicate(timeout=30)
        raise
    return stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM", "SIGHUP"])
def test_sweep_stopped_keeps_its_rows_and_their_statistics(name, tmp_path, private_tmp):
    signum = getattr(signal, name)
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    out = tmp_path / "out"
    proc = _start(["sweep", str(grid), "--fast", "--workers", "2", "--out", str(out)],
                  private_tmp)
    csv = out / "sweep.csv"
    stderr = _signal_when(proc, lambda: csv.exists() and csv.read_text().count("\n") >= 2,
                          signum)
    assert proc.returncode == 128 + signum, stderr
    assert "Traceback" not in stderr, stderr
    match = SWEEP_LINE.match(stderr.strip().splitlines()[-1])
    assert match, stderr
    kept, total = int(match.group(2)), int(match.group(3))
    assert match.group(1) == name and total == 16 and 1 <= kept <= total
    assert csv.read_text().count("\n") == kept + 1  # the header and every row kept
    stats = pathlib.Path(match.group(6)).read_text().splitlines()
    assert stats[0].startswith("rpm,") and len(stats) >= 2  # a point's mean over its seeds
    assert _left_behind(private_tmp) == ([], []), "processes or temporary files left"


@pytest.mark.slow
def test_report_stopped_keeps_its_runs_and_reports_them(tmp_path, private_tmp):
    out = tmp_path / "out"
    proc = _start(["report", "--quick", "--jobs", "2", "--out", str(out)], private_tmp)
    stderr = _signal_when(proc, lambda: len(list((out / "runs").glob("*.npz"))) >= 1,
                          signal.SIGINT)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr, stderr
    last = stderr.strip().splitlines()[-1]
    match = re.match(r"^interrupted by SIGINT; (\d+) of (\d+) co-simulations kept in (\S+), "
                     r"the report of them in (\S+)$", last)
    assert match, stderr
    kept = int(match.group(1))
    assert kept == len(list((out / "runs").glob("*.npz"))) and kept >= 1
    assert "**Interrupted by SIGINT:**" in (out / "report.md").read_text()
    assert _left_behind(private_tmp) == ([], []), "processes or temporary files left"


@pytest.mark.slow
def test_run_seeds_stopped_keeps_the_seeds_done_and_their_statistics(tmp_path, private_tmp):
    # before: the seeds done were kept in seed_<s>/, but no seeds.json for them. An event
    # makes every seed run through the FMUs (the fast reference cannot stand for it).
    import json

    from reliability_helpers import SSP

    out = tmp_path / "out"
    proc = _start(["run", str(SSP), "--seeds", "3", "--stop-time", "2", "--no-baseline",
                   "--no-plot", "--event", "1.5:sensor.roll_meas=0", "--out", str(out)],
                  private_tmp)
    stderr = _signal_when(proc, lambda: len(list(out.glob("seed_*/results.csv.part"))) == 1
                          and len(list(out.glob("seed_*"))) == 2, signal.SIGINT)
    assert proc.returncode == 130, stderr
    last = stderr.strip().splitlines()[-1]
    assert re.match(r"^interrupted at t = \S+ s; \d+ rows kept in \S+/seed_\d+/results.csv; "
                    r"the 1 seed\(s\) done before and their statistics in \S+seeds.json$",
                    last), stderr
    doc = json.loads((out / "seeds.json").read_text())
    assert doc["interrupted"] is True and len(doc["summaries"]) == 1
    assert _left_behind(private_tmp) == ([], []), "processes or temporary files left"


@pytest.mark.slow
def test_tune_stopped_is_one_line_and_leaves_nothing(tmp_path, private_tmp):
    out = tmp_path / "out"
    proc = _start(["tune", "--no-fmu", "--out", str(out)], private_tmp)
    started = time.monotonic()
    stderr = _signal_when(proc, lambda: time.monotonic() - started > 15, signal.SIGTERM)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr, stderr
    assert stderr.strip().splitlines()[-1].startswith("interrupted by SIGTERM"), stderr
    assert _left_behind(private_tmp) == ([], []), "processes or temporary files left"


# --------------------------------------------------------------------------- bad values
_PLAIN = 'base_set = "lqr_1000"\nstop_time = 5.0\n[grid]\nrpm = [1000]\n'
BAD = {  # case: (arguments, the grid file's text or None, words of the one line)
    "sweep --workers 0": (["sweep", "{grid}", "--workers", "0"], _PLAIN, "argument --workers"),
    "sweep --seeds 0": (["sweep", "{grid}", "--seeds", "0"], _PLAIN, "argument --seeds"),
    "sweep --seeds 1e23": (["sweep", "{grid}", "--seeds", "1e23"], _PLAIN, "argument --seeds"),
    "sweep --seeds beyond the runs": (
        ["sweep", "{grid}", "--seeds", "10000", "--dry-run"],
        'stop_time = 5.0\n[grid]\nrpm = [1000, 1100, 1200, 1300, 1400, 1500, 1600, 1700, '
        '1800, 1900, 2000]\n', "more than the 100000 a sweep may have"),
    "sweep --scheduler": (["sweep", "{grid}", "--scheduler", "nonsense"], _PLAIN,
                          "argument --scheduler"),
    "sweep grid seeds = 1e20": (["sweep", "{grid}", "--dry-run"],
                                "seeds = 100000000000000000000\n[grid]\nrpm = [1000]\n",
                                "seeds = 100000000000000000000"),
    "sweep grid of 3e6 runs": (
        ["sweep", "{grid}", "--dry-run"],
        "[grid]\nseed = [" + ",".join(map(str, range(3000))) + "]\nrpm = ["
        + ",".join(map(str, range(1, 1001))) + "]\n", "more than the 100000 a sweep may have"),
    "sweep grid stop_time = 1e12": (["sweep", "{grid}", "--dry-run"],
                                    "stop_time = 1e12\n[grid]\nrpm = [1000]\n",
                                    "stop_time = 1e+12"),
    "sweep grid seed beyond 32 bits": (["sweep", "{grid}", "--dry-run"],
                                       "[grid]\nseed = [4294967301]\n",
                                       "grid.seed = 4294967301"),
    "sweep grid is a FIFO": (["sweep", "{fifo}", "--dry-run"], None, "is a FIFO"),
    # size and tune: exit 1 with a traceback before (ZeroDivisionError, OverflowError,
    # TypeError), tune --stop-time 1e12 tried to allocate 7 PiB, --stop-time 0 ran 180 s
    "size Hs = 0": (["size", "--sea", "pm:0:4"], None, "--sea 'pm:0:4': Hs = 0 m"),
    "size Hs = 1e308": (["size", "--sea", "pm:1e308:4"], None, "Hs = 1e+308 m"),
    "size --spin-rpm 0": (["size", "--spin-rpm", "0"], None, "argument --spin-rpm"),
    "size --peak-factor 0": (["size", "--peak-factor", "0"], None, "argument --peak-factor"),
    "size --ship-size missing": (["size", "--ship-size", "length=10,beam=3"], None,
                                 "missing draft, displacement, gm"),
    "size --ship-size unknown": (["size", "--ship-size", "length=10,beam=3,draft=1,"
                                  "displacement=1e4,gm=1,foo=2"], None, "unknown field 'foo'"),
    "tune --stop-time 1e12": (["tune", "--stop-time", "1e12"], None,
                              "--stop-time 1e+12: 1e+15 steps"),
    "tune --stop-time 0": (["tune", "--stop-time", "0"], None, "argument --stop-time"),
    "tune --scheduler": (["tune", "--scheduler", "nonsense"], None, "argument --scheduler"),
    "tune Hs = 0": (["tune", "--sea", "pm:0:4"], None, "Hs = 0 m"),
    "tune --peak-factor 0": (["tune", "--peak-factor", "0"], None, "argument --peak-factor"),
    "report --jobs 0": (["report", "--jobs", "0"], None, "argument --jobs"),
    "report --ssp missing": (["report", "--ssp", "/no/such.ssp"], None, "--ssp /no/such.ssp"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_value_is_one_line_naming_the_option(case, tmp_path, private_tmp):
    args, grid_text, words = BAD[case]
    grid = tmp_path / "grid.toml"
    if grid_text is not None:
        grid.write_text(grid_text)
    fifo = tmp_path / "grid_fifo.toml"
    os.mkfifo(fifo)
    argv = [a.replace("{grid}", str(grid)).replace("{fifo}", str(fifo)) for a in args]
    started = time.monotonic()
    proc = cosim(argv, private_tmp, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("usage error: "), proc.stderr
    assert words in lines[0], lines[0]
    assert time.monotonic() - started < 60, "refused before anything ran"


def test_an_unreachable_scheduler_is_a_usage_error(tmp_path, monkeypatch, capsys):
    from cosim.studies import dask_client, sweep

    monkeypatch.setattr(dask_client, "CONNECT_TIMEOUT", 2.0)
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    with pytest.raises(Exception) as err:  # the command line prints it as one line, exit 2
        sweep.main([str(grid), "--fast", "--scheduler", "tcp://127.0.0.1:9", "--out",
                    str(tmp_path / "out")])
    from cosim.errors import UsageError

    assert isinstance(err.value, UsageError)
    assert str(err.value).startswith("--scheduler tcp://127.0.0.1:9: cannot connect")


def test_the_dashboard_listens_on_loopback_only(capfd):
    import socket

    assert local_address(None) is None
    assert local_address(":0") == "127.0.0.1:0"
    assert local_address("0.0.0.0:8787") == "127.0.0.1:8787"
    assert local_address("localhost:8787") == "localhost:8787"
    from cosim.studies.dask_client import dask_client

    # the scheduler's HTTP server's default port taken (by another cluster, say): before,
    # every study command printed a 4-line "Port 8787 is already in use" UserWarning
    taken = socket.socket()
    with contextlib.suppress(OSError):  # already taken by another process: the same case
        taken.bind(("127.0.0.1", 8787))
        taken.listen()
    try:
        with warnings.catch_warnings(record=True) as caught, dask_client(1) as client:
            warnings.simplefilter("always")
            assert client.cluster.scheduler_address.startswith("tcp://127.0.0.1:")
            assert client.dashboard_link is None or "127.0.0.1" in client.dashboard_link
    finally:
        taken.close()
    assert not [w for w in caught if "already in use" in str(w.message)]
    assert "already in use" not in capfd.readouterr().err
    with dask_client(1, dashboard_address=":0") as client:
        link = client.dashboard_link
        assert link is not None and link.startswith("http://127.0.0.1:")


# --------------------------------------------------------------------------- report's pool
def _probe(*args: str) -> list[str]:
    """Run ``report_stop_probe.py`` (in its own process group, killed if it hangs)."""
    probe = pathlib.Path(__file__).with_name("report_stop_probe.py")
    proc = subprocess.Popen([sys.executable, str(probe), *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise AssertionError("run_cases did not return within 90 s of the stop "
                             "request") from None
    assert proc.returncode == 0, stderr
    return stdout.splitlines()


def test_report_stop_while_a_worker_sends_its_run_returns():
    # Before: a ProcessPoolExecutor's worker killed in the middle of sending a run left a
    # partial message in the pipe all workers share; the executor's thread waited for its
    # end for ever and shutdown() never returned (6 of 6 probes still hung after 30 s;
    # the stopped report that did not end within 120 s). Now 2 runs kept, in ~4 s.
    assert _probe("2") == ["2"]


def test_report_worker_that_dies_fails_its_case_only():
    # a worker process killed (the OOM killer, say) fails its own case; a new process
    # takes the next ones (with a ProcessPoolExecutor this probe did not end within 90 s)
    from cosim.studies.report.cases import build_cases

    first = max(build_cases(False), key=lambda c: c.stop_time / (c.step_size or 1e-3))
    lines = _probe("4", first.name)  # the stop once 4 cases ended, the first one failed
    assert lines == ["4", f"{first.name}: its process ended without a result (exit status 9)"]


def test_report_stop_during_its_own_simulations_leaves_sections_9_and_10_out(
        tmp_path, monkeypatch):
    # Before: a stop request after the co-simulations, while the seed statistics (section
    # 9, 5 min in a full report) or the rigid-body section ran, was ignored until both
    # were done, and the report then exited 0 with "wrote report.md" as if not stopped.
    import cosim.studies.report as report
    from cosim import interrupt

    calls = []

    def seed_statistics(rep, rows):
        calls.append(9)
        os.kill(os.getpid(), signal.SIGINT)  # arrives while the section simulates ...
        interrupt.check()  # ... and its next batch sees it (between_batches)

    monkeypatch.setattr(report, "section_ship", lambda rep, runs: (None, None))
    for name in ("section_motor", "section_lqr", "section_free_decay", "section_root_locus",
                 "section_sysid", "section_wave", "section_performance"):  # 20 s of work
        monkeypatch.setattr(report, name, lambda *args: None)
    monkeypatch.setattr(report, "section_seeds", seed_statistics)
    monkeypatch.setattr(report, "section_rigid_body", lambda rep: calls.append(10))
    try:
        with interrupt.catch_signals():
            path = report.write_report(tmp_path, {}, True, 1.0, pathlib.Path("x.ssp"), 2,
                                       planned=6)
            assert interrupt.requested() == signal.SIGINT  # main() then reports the stop
    finally:
        interrupt.reset()
    text = path.read_text()
    assert calls == [9], "section 10 is not started after the stop"
    assert "**Interrupted by SIGINT:**" in text and "sections 9 and 10" in text
    assert "This section failed" not in text
