"""Paths that an untrusted system names, and files that are not files.

* Only regular files are read as systems, archives, SSDs, SSVs or FMUs: a device, FIFO or
  socket is refused with exit 2 and one line (``cosim info /dev/zero`` read until the kernel
  killed it at 23 GB; a FIFO waited for ever).
* Every path an SSD or SSV names (``source`` of a component or a parameter binding) must
  resolve inside the SSP archive or the directory of the SSD, symbolic links followed: an
  absolute path, ``../..`` or a link out is refused naming the path (an FMU anywhere on disk
  was loaded and run, ``/etc/passwd`` was opened as an SSV).
* The unpack limit bounds everything a command unpacks: each archive is unpacked once per
  process, and the baseline child reuses the parent's copies (``run`` wrote 18.5 MiB for
  9.3 MiB of archives, and the limit counted each archive alone).
"""

from __future__ import annotations

import os
import pathlib
import shutil
import socket
import zipfile

import pytest
from reliability_helpers import SSP, cosim, needs_build

from cosim.ssp import archive
from cosim.ssp.reader import load_system, unpack_fmus
from cosim.ssp.system import SystemValidationError

pytestmark = needs_build

# bytes of the archives a run unpacks: the SSP's members and every FMU's members
with zipfile.ZipFile(SSP) as _ssp:
    SSP_BYTES = sum(i.file_size for i in _ssp.infolist())
    FMU_BYTES = 0
    for _info in _ssp.infolist():
        if _info.filename.endswith(".fmu"):
            with _ssp.open(_info) as _fmu, zipfile.ZipFile(_fmu) as _inner:
                FMU_BYTES += sum(i.file_size for i in _inner.infolist())


def _one_line(proc) -> str:
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    return lines[0]


def _unpacked_copy(tmp_path: pathlib.Path) -> pathlib.Path:
    root = tmp_path / "system"
    with zipfile.ZipFile(SSP) as zf:
        zf.extractall(root)
    return root


def _edit_ssd(root: pathlib.Path, old: str, new: str) -> None:
    ssd = root / "SystemStructure.ssd"
    text = ssd.read_text()
    assert old in text
    ssd.write_text(text.replace(old, new, 1))


# --------------------------------------------------------------------------- not files
@pytest.mark.parametrize("command", ["info", "validate", "run"])
def test_a_device_is_refused(command, private_tmp, tmp_path):
    extra = ["--no-baseline", "--out", str(tmp_path / "out")] if command == "run" else []
    proc = cosim([command, "/dev/zero", *extra], private_tmp, timeout=60)
    assert proc.returncode == 2
    text = proc.stdout + proc.stderr
    assert "/dev/zero is a character device, not a regular file" in text


def test_a_fifo_and_a_socket_are_refused(private_tmp, tmp_path):
    fifo = tmp_path / "system.ssp"
    os.mkfifo(fifo)
    sock_path = tmp_path / "system.sock"
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(sock_path))
        for path, kind in ((fifo, "FIFO"), (sock_path, "socket")):
            proc = cosim(["info", str(path)], private_tmp, timeout=60)
            assert proc.returncode == 2
            assert f"{path} is a {kind}, not a regular file" in _one_line(proc)


@pytest.mark.parametrize("inside", ["SystemStructure.ssd", "resources/Ship.fmu"])
def test_a_fifo_inside_a_system_directory_is_refused(inside, private_tmp, tmp_path):
    root = _unpacked_copy(tmp_path)
    (root / inside).unlink()
    os.mkfifo(root / inside)
    proc = cosim(["validate", str(root)], private_tmp, timeout=60)
    assert proc.returncode == 2
    assert "is a FIFO, not a regular file" in proc.stdout + proc.stderr


def test_archive_check_refuses_a_device():
    with pytest.raises(archive.ArchiveError, match="character device"):
        archive.check("/dev/zero")


# --------------------------------------------------------------------------- escaping paths
ESCAPES = {
    "absolute FMU path": ('source="resources/Ship.fmu"', 'source="{outside}/Ship.fmu"',
                          "FMU path"),
    "FMU path with ..": ('source="resources/Ship.fmu"', 'source="../outside/Ship.fmu"',
                         "FMU path"),
    "SSV outside": ("<ssd:ParameterBindings>",
                    '<ssd:ParameterBindings><ssd:ParameterBinding source="/etc/passwd"/>',
                    "parameter file"),
}


@pytest.mark.parametrize("case", list(ESCAPES))
@pytest.mark.parametrize("packed", [False, True], ids=["directory", "archive"])
def test_a_path_outside_the_system_is_refused(case, packed, tmp_path, private_tmp):
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.copy(SSP.parent / "Ship.fmu", outside / "Ship.fmu")
    old, new, what = ESCAPES[case]
    root = _unpacked_copy(tmp_path)
    _edit_ssd(root, old, new.format(outside=outside))
    target = root
    if packed:
        target = tmp_path / "escape.ssp"
        with zipfile.ZipFile(target, "w") as zf:
            for p in sorted(root.rglob("*")):
                if p.is_file():
                    zf.write(p, p.relative_to(root).as_posix())
    with pytest.raises(SystemValidationError) as err:
        load_system(target)
    problems = [p for p in err.value.problems if "resolves outside" in p]
    assert len(problems) == 1, err.value.problems
    named = "/etc/passwd" if "SSV" in case else new.format(outside=outside).split('"')[1]
    assert f"{what} {named!r} resolves outside the " in problems[0]
    assert ("archive " + str(target)) in problems[0] if packed else "directory" in problems[0]
    proc = cosim(["run", str(target), "--no-baseline", "--out", str(tmp_path / "out")],
                 private_tmp)
    assert proc.returncode == 2 and "resolves outside" in _one_line(proc)
    assert not (tmp_path / "out").exists()


def test_a_symbolic_link_out_of_the_directory_is_refused(tmp_path):
    outside = tmp_path / "elsewhere.fmu"
    shutil.copy(SSP.parent / "Ship.fmu", outside)
    root = _unpacked_copy(tmp_path)
    (root / "resources" / "Ship.fmu").unlink()
    (root / "resources" / "Ship.fmu").symlink_to(outside)
    with pytest.raises(SystemValidationError, match="resolves outside the directory"):
        load_system(root)


# --------------------------------------------------------------------------- unpack total
def test_each_archive_is_unpacked_once_per_process(monkeypatch):
    monkeypatch.setattr(archive, "_UNPACKED", {})
    monkeypatch.setattr(archive, "_spent", [0])
    system = load_system(SSP)
    unpack_fmus(system)
    unpack_fmus(load_system(SSP))
    assert archive.unpacked_bytes() == SSP_BYTES + FMU_BYTES
    assert len(archive._UNPACKED) == 7  # the SSP and its six FMUs


def test_the_limit_bounds_the_total(monkeypatch):
    monkeypatch.setattr(archive, "_UNPACKED", {})
    monkeypatch.setattr(archive, "_spent", [0])
    # every archive alone is below this limit (the SSP is the largest), their total is not
    monkeypatch.setenv(archive.LIMIT_ENV, str(SSP_BYTES + FMU_BYTES // 2))
    system = load_system(SSP)
    with pytest.raises(archive.ArchiveError, match="everything a command unpacks"):
        unpack_fmus(system)
    assert archive.unpacked_bytes() <= SSP_BYTES + FMU_BYTES // 2


def test_run_with_its_baseline_unpacks_each_archive_once(tmp_path, private_tmp):
    # the limit lies between one copy of everything and two: the baseline child must reuse
    # the parent's copies for the run to pass
    limit = int(1.5 * (SSP_BYTES + FMU_BYTES))
    proc = cosim(["run", str(SSP), "--stop-time", "0.5", "--no-plot", "--out",
                  str(tmp_path / "out")], private_tmp, env={archive.LIMIT_ENV: str(limit)})
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "baseline.csv").exists()
    limit = SSP_BYTES + FMU_BYTES // 2
    proc = cosim(["run", str(SSP), "--stop-time", "0.5", "--no-plot", "--out",
                  str(tmp_path / "out2")], private_tmp, env={archive.LIMIT_ENV: str(limit)})
    assert proc.returncode == 2
    assert "everything a command unpacks" in _one_line(proc)
    assert list(private_tmp.iterdir()) == []
