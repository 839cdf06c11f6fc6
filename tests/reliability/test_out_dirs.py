"""Output directories: one run owns one at a time, and no run deletes or reports another's files.

Before: two runs into one ``--out`` both exited 0 and both printed "wrote results.csv", which
held the second run's 1001 rows beside the first's ``meta.json`` (its 20 001 rows gone); the
next run into a directory left by a SIGKILL deleted the survivor ``results.csv.part`` without
a word; every ``--param`` run without ``--out`` went to ``results/default``.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
from reliability_helpers import REPO, SSP, cosim, needs_build

from cosim.cli import build_parser
from cosim.cli.run import run_settings
from cosim.errors import UsageError
from cosim.out_dir import LOCK_NAME, claim_out_dir, default_out_dir
from cosim.results_file import result_rows

pytestmark = needs_build


def _run(out: pathlib.Path, tmp: pathlib.Path, stop: float, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cosim", "run", str(SSP), "--no-plot", "--no-baseline",
         "--stop-time", str(stop), "--out", str(out), *extra],
        cwd=REPO, env={**os.environ, "TMPDIR": str(tmp)}, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)


def _wait_for(path: pathlib.Path, proc: subprocess.Popen, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.05)


def test_a_second_run_into_a_directory_in_use_exits_2_naming_the_holder(tmp_path, private_tmp):
    out = tmp_path / "out"
    first = _run(out, private_tmp, 600)
    try:
        _wait_for(out / "results.csv.part", first)
        second = cosim(["run", str(SSP), "--no-plot", "--no-baseline", "--stop-time", "1",
                        "--out", str(out)], private_tmp)
        lines = second.stderr.strip().splitlines()
        assert second.returncode == 2, second.stderr
        assert len(lines) == 1 and lines[0].startswith(f"usage error: --out {out}: in use by "
                                                       f"pid {first.pid} on "), lines
        assert "--stop-time 600" in lines[0]  # the holder's command line
        assert first.poll() is None, "the first run was still running"
    finally:
        first.send_signal(signal.SIGINT)  # it keeps its rows
        _stdout, stderr = first.communicate(timeout=120)
    assert first.returncode == 130, stderr
    rows = int(stderr.strip().splitlines()[-1].split("; ")[1].split()[0])
    assert rows > 0 and result_rows(out / "results.csv") == rows  # all of the first's rows
    assert not list(out.glob("previous-*")), "the second run touched nothing"


def test_an_earlier_runs_files_are_moved_aside_and_said_so(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_text("time,x\n0,1\n")
    (out / "summary.json").write_text("{}\n")
    (out / "notes.txt").write_text("the user's own file\n")
    with claim_out_dir(out, ("results.csv", "results.csv.part", "summary.json")) as owned:
        assert owned.moved_to is not None and owned.moved_to.parent == out
        assert owned.moved_to.name.startswith("previous-")
        assert (owned.moved_to / "results.csv").read_text() == "time,x\n0,1\n"
        assert (owned.moved_to / "summary.json").read_text() == "{}\n"
        assert sorted(owned.moved) == ["results.csv", "summary.json"]
        assert owned.notes == [f"{out} held an earlier run's files (results.csv, "
                               f"summary.json); moved to {owned.moved_to}"]
    assert (out / "notes.txt").read_text() == "the user's own file\n"
    assert not (out / "results.csv").exists()


def test_the_lock_is_held_for_the_claim_and_names_its_holder(tmp_path):
    out = tmp_path / "out"
    owned = claim_out_dir(out, ())
    try:
        code = ("import sys; from cosim.out_dir import claim_out_dir\n"
                f"claim_out_dir({str(out)!r}, ())")
        other = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                               text=True, timeout=60)
        assert other.returncode != 0 and f"in use by pid {os.getpid()} on" in other.stderr
    finally:
        owned.release()
    assert f"pid {os.getpid()}" in (out / LOCK_NAME).read_text()
    claim_out_dir(out, ()).release()  # free again


def test_a_killed_runs_part_is_kept_and_named(tmp_path, private_tmp):
    out = tmp_path / "out"
    killed = _run(out, private_tmp, 600)
    _wait_for(out / "results.csv.part", killed)
    time.sleep(1.5)  # at least one flush of rows
    killed.send_signal(signal.SIGKILL)
    killed.communicate(timeout=60)
    part = (out / "results.csv.part").read_bytes()
    rows = part.count(b"\n") - 1
    assert rows > 0
    proc = cosim(["run", str(SSP), "--no-plot", "--no-baseline", "--stop-time", "0.5",
                  "--out", str(out)], private_tmp)
    assert proc.returncode == 0, proc.stderr
    (previous,) = out.glob("previous-*")
    assert (previous / "results.csv.part").read_bytes() == part  # kept, byte for byte
    assert (f"note: results.csv.part is what a run that did not finish (killed?) had written: "
            f"{rows} whole rows, kept as {previous / 'results.csv.part'}") in proc.stderr
    assert result_rows(out / "results.csv") == 51  # 0.5 s at the default 10 ms output step


def test_a_stop_at_start_reports_its_own_rows_not_the_earlier_runs(tmp_path, private_tmp):
    out = tmp_path / "out"
    out.mkdir()
    older = "time,ship.roll\n" + "".join(f"{i / 1000},0\n" for i in range(5001))
    (out / "results.csv").write_text(older)
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim", "run", str(SSP), "--no-plot", "--no-baseline",
         "--stop-time", "600", "--out", str(out)], cwd=REPO,
        env={**os.environ, "TMPDIR": str(private_tmp)}, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    _wait_for(out / LOCK_NAME, proc)  # claimed: the earlier files are aside now
    proc.send_signal(signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    line = stderr.strip().splitlines()[-1]
    rows = int(line.split("; ")[1].split()[0])
    assert rows == result_rows(out / "results.csv") and rows != 5001, line
    (previous,) = out.glob("previous-*")
    assert (previous / "results.csv").read_text() == older


# --------------------------------------------------------------------------- default --out
def _settings(*argv: str) -> dict:
    args = build_parser().parse_args(["run", *argv])
    return run_settings(args)


def test_runs_that_differ_never_share_a_default_directory():
    plain = default_out_dir("default", _settings())
    assert plain == pathlib.Path("results/default")
    a = default_out_dir("default", _settings("--param", "wave.seed=7"))
    b = default_out_dir("default", _settings("--param", "wave.seed=8"))
    c = default_out_dir("default", _settings("--event", "60:sensor.roll_meas=0"))
    d = default_out_dir("default", _settings("--stop-time", "60"))
    assert len({plain, a, b, c, d}) == 5
    assert a == default_out_dir("default", _settings("--param", "wave.seed=7"))
    assert all(p.name.startswith("default-") for p in (a, b, c, d))
    # options that change no result keep the directory
    assert default_out_dir("default", _settings("--no-plot")) == plain


def test_a_scenario_file_names_its_directory_by_its_content(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text('[[event]]\ntime = 60\ntarget = "sensor.roll_meas"\nvalue = 0\n')
    first = default_out_dir("default", _settings("--scenario", str(scenario)))
    scenario.write_text('[[event]]\ntime = 61\ntarget = "sensor.roll_meas"\nvalue = 0\n')
    assert default_out_dir("default", _settings("--scenario", str(scenario))) != first


def test_claim_refuses_a_directory_it_cannot_make(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(UsageError, match=r"--out .*file/inner"):
        claim_out_dir(blocker / "inner", ())


def test_run_settings_ignore_unknown_namespace_fields():
    # options added to `run` later take part in the digest without a change here
    args = build_parser().parse_args(["run"])
    extended = argparse.Namespace(**vars(args), some_new_option=3)
    assert run_settings(extended) == {"some_new_option": 3}
