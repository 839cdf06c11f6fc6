"""No command reports a file it did not write: a failed write is exit 1 naming the file.

Two ways to make writes fail:

* a full disk: the output directory (or ``$TMPDIR``) on a tmpfs of a few MiB, mounted in a
  private mount namespace (``unshare -m``, or ``unshare -rm`` as a user) when this machine
  permits it (else those tests are skipped: the injected failures below still run);
* injection in the process: ``os.replace`` or the stream's file ``write`` raising the
  ``OSError`` a full disk or a failing rename gives.

Before, ``Execution.close`` swallowed every error of the results stream's close: a failed
final rename gave exit 0, "wrote .../results.csv" and no ``results.csv``; a full disk gave
"simulation error: [Errno 28] No space left on device", naming no file; a full ``$TMPDIR``
while unpacking was reported as an invalid system.
"""

from __future__ import annotations

import errno
import functools
import os
import pathlib
import shutil
import subprocess
import sys

import pytest
from reliability_helpers import REPO, SSP, needs_build

from cosim import cli
from cosim.errors import WriteError
from cosim.results_file import ResultsStream, result_rows

pytestmark = needs_build


# --------------------------------------------------------------------------- a full disk
@functools.cache
def _unshare_prefix() -> tuple[str, ...] | None:
    """The command prefix that mounts in a private mount namespace here, or None."""
    if shutil.which("unshare") is None or sys.platform != "linux":
        return None
    for prefix in (("unshare", "-m"), ("unshare", "-rm")):
        probe = subprocess.run([*prefix, "sh", "-c", "mount -t tmpfs -o size=1m tmpfs /mnt"],
                               capture_output=True, timeout=30)
        if probe.returncode == 0:
            return prefix
    return None


def _on_small_disk(mount: pathlib.Path, size: str, args: list[str], *,
                   tmpdir: pathlib.Path | None = None) -> subprocess.CompletedProcess:
    """``python -m cosim ARGS`` with a tmpfs of ``size`` mounted at ``mount`` (private)."""
    prefix = _unshare_prefix()
    if prefix is None:
        pytest.skip("no private mount namespace here (unshare -m / -rm refused)")
    mount.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "TMPDIR": str(tmpdir or mount)}
    script = 'mount -t tmpfs -o size="$1" tmpfs "$2" && shift 2 && exec "$@"'
    return subprocess.run([*prefix, "sh", "-c", script, "sh", size, str(mount),
                           sys.executable, "-m", "cosim", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=300)


def _error_line(proc: subprocess.CompletedProcess) -> str:
    lines = proc.stderr.strip().splitlines()
    assert lines and "Traceback" not in proc.stderr, proc.stderr
    return lines[-1]


def test_a_disk_that_fills_while_streaming_names_the_file(tmp_path):
    # 3 MiB hold the header and ~3000 rows of the 20 000 the run records (a row per step)
    mount = tmp_path / "disk"
    proc = _on_small_disk(mount, "3m", ["run", str(SSP), "--no-baseline", "--no-plot",
                                        "--stop-time", "20", "--output-step", "0.001",
                                        "--out", str(mount / "out")], tmpdir=tmp_path)
    assert proc.returncode == 1, proc.stderr
    line = _error_line(proc)
    assert line.startswith("error: No space left on device while writing ")
    assert str(mount / "out" / "results.csv.part") in line
    assert "wrote" not in proc.stdout


def test_a_full_tmpdir_while_unpacking_is_not_an_invalid_system(tmp_path):
    # the SSP's members are 2.6 MiB: 2 MiB of $TMPDIR cannot hold them
    mount = tmp_path / "tmp"
    proc = _on_small_disk(mount, "2m", ["info", str(SSP)])
    assert proc.returncode == 1, proc.stderr
    line = _error_line(proc)
    assert line.startswith("error: No space left on device while writing "), line
    assert str(mount) in line and "invalid system" not in line


# --------------------------------------------------------------------------- injected failures
def _failing_replace(name: str, code: int = errno.EIO):
    real = os.replace

    def replace(src, dst, *args, **kwargs):
        if os.path.basename(os.fspath(dst)) == name:
            raise OSError(code, os.strerror(code))
        return real(src, dst, *args, **kwargs)

    return replace


def test_stream_close_failure_is_raised_every_time_and_keeps_the_part(tmp_path, monkeypatch):
    import numpy as np

    stream = ResultsStream(tmp_path / "results.csv", ["x"], flush_interval=1.0)
    stream.rows(2.0, np.array([0.0, 1.0, 2.0]), np.array([[0.0], [1.0], [2.0]]))
    monkeypatch.setattr(os, "replace", _failing_replace("results.csv"))
    for _ in range(2):  # never reported as written, however often it is asked
        with pytest.raises(WriteError) as err:
            stream.close()
        assert err.value.filename == str(tmp_path / "results.csv")
        assert "3 rows written to" in str(err.value)
    assert not (tmp_path / "results.csv").exists()
    assert result_rows(tmp_path / "results.csv.part") == 3


@pytest.mark.parametrize("target", ["results.csv", "meta.json", "summary.json",
                                    "baseline.csv"])
def test_run_whose_final_write_fails_exits_1_naming_the_file(target, tmp_path, monkeypatch,
                                                              capsys):
    monkeypatch.setattr(os, "replace", _failing_replace(target))
    out = tmp_path / "out"
    extra = [] if target == "baseline.csv" else ["--no-baseline"]
    code = cli.main(["run", str(SSP), "--stop-time", "0.5", "--output-step", "0.001",
                     "--no-plot", "--out", str(out), *extra])
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 1, captured.err
    assert lines[-1] == (f"error: Input/output error while writing {out / target}"
                         + (f" (501 rows written to {out / 'results.csv.part'} before)"
                            if target == "results.csv" else "")), lines
    assert "wrote" not in captured.out
    assert not (out / target).exists()


def test_a_full_disk_while_streaming_by_injection(tmp_path, monkeypatch, capsys):
    import cosim.results_file as results_file

    real = results_file.write_rows
    calls = []

    def write_rows(handle, table, **kwargs):
        calls.append(len(table))
        if len(calls) == 2:  # the second flush: the disk is full
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(handle, table, **kwargs)

    monkeypatch.setattr(results_file, "write_rows", write_rows)
    out = tmp_path / "out"
    code = cli.main(["run", str(SSP), "--stop-time", "3", "--output-step", "0.001", "--no-plot",
                     "--no-baseline", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err[-1] == (f"error: No space left on device while writing "
                       f"{out / 'results.csv.part'} ({calls[0]} rows written to "
                       f"{out / 'results.csv.part'} before)")
    assert result_rows(out / "results.csv.part") == calls[0]
    assert not (out / "results.csv").exists()
