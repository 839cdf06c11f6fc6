"""Temporary directories under concurrency: no process deletes a live directory of another.

Every cosim process sweeps ``$TMPDIR`` for the ``cosim-*`` directories of processes that are
gone (:func:`cosim.ssp.archive.sweep_stale`) while others are making theirs. A directory is
live while its owner holds the flock on ``<dir>.lock``; the lock file is made and locked
before the directory exists, so a sweeper never sees a live directory unlocked. Making the
directory first (and its lock a moment later) lost 74 of 3,000 fresh directories in the
stress below (6 processes x 500); the test runs 4 x 300 (about 4 s).
"""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys

from reliability_helpers import REPO

from cosim.ssp import archive

# One stress process: make a directory, sweep, write into it, sweep, check it, remove it.
_WORKER = """
import sys, tempfile
from cosim.ssp import archive
lost = 0
base = tempfile.gettempdir()
for i in range(int(sys.argv[1])):
    try:
        d = archive.temp_dir("stress")
        archive.sweep_stale(base)
        (d / "alive").write_text("x")
        archive.sweep_stale(base)
        lost += not (d / "alive").exists()
        archive.remove_temp_dir(d)
    except FileNotFoundError:
        lost += 1
print(lost)
"""


def test_concurrent_makers_and_sweepers_lose_no_directory(private_tmp):
    env = {**os.environ, "TMPDIR": str(private_tmp)}
    procs = [subprocess.Popen([sys.executable, "-c", _WORKER, "300"], cwd=REPO, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(4)]
    outputs = [p.communicate(timeout=120) for p in procs]
    for proc, (_out, err) in zip(procs, outputs, strict=True):
        assert proc.returncode == 0, err
    lost = sum(int(out.strip()) for out, _ in outputs)
    assert lost == 0, f"{lost} of 1200 live directories were deleted by another process"
    assert list(private_tmp.iterdir()) == [], "every directory and lock file is removed"


def test_directory_of_a_killed_owner_is_swept(private_tmp):
    env = {**os.environ, "TMPDIR": str(private_tmp)}
    code = ("from cosim.ssp import archive; import sys, time; d = archive.temp_dir('probe'); "
            "print(d, flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    path = pathlib.Path(proc.stdout.readline().strip())
    assert path.is_dir()
    assert archive.sweep_stale(private_tmp) == [], "a live owner's directory is kept"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert archive.sweep_stale(private_tmp) == [str(path)]
    assert list(private_tmp.iterdir()) == []
