"""Untrusted archives cannot fill the disk: cosim.ssp.archive through the CLI and the library."""

from __future__ import annotations

import os
import pathlib
import shutil
import zipfile
import zlib

import pytest
import zipbomb
from reliability_helpers import SSP, DiskProbe, cosim, needs_build

from cosim.ssp import archive
from cosim.ssp.reader import load_system
from cosim.ssp.system import SystemValidationError

MiB = 1024 * 1024


@needs_build
@pytest.mark.parametrize("command", ["info", "validate", "run"])
def test_declared_bomb_is_refused_before_anything_is_written(tmp_path, private_tmp, command):
    # 3 GiB of zeros in a 3 MB SSP: above the default 2 GiB limit
    bomb = zipbomb.bomb(tmp_path / "bomb.ssp", 3 * 1024, base=SSP)
    assert bomb.stat().st_size - SSP.stat().st_size < 4 * MiB  # the 3 GiB member: ~3 MB
    args = [command, str(bomb)] + (["--no-baseline", "--no-plot", "--stop-time", "0.1",
                                    "--out", str(tmp_path / "out")] if command == "run" else [])
    with DiskProbe(private_tmp) as probe:
        proc = cosim(args, private_tmp)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines() if command != "validate" else [
        line for line in proc.stdout.splitlines() if "zeros.bin" in line]
    assert len(lines) == 1, proc.stderr + proc.stdout
    assert str(bomb) in lines[0] and "'resources/zeros.bin'" in lines[0]
    assert "limit" in lines[0]
    # nothing may be unpacked at all: the check reads only the central directory
    print(f"\n3 GiB bomb ({bomb.stat().st_size} B on disk), {command}: peak {probe.peak} B "
          f"in $TMPDIR")
    # 4 B: tempfile.gettempdir() probes that $TMPDIR is writable with a 4-byte file ("blat")
    assert probe.peak <= 4, f"peak {probe.peak} B written to $TMPDIR"
    assert list(private_tmp.iterdir()) == []


@needs_build
def test_lying_header_is_stopped_at_the_declared_size(tmp_path, private_tmp):
    # declares 1 kB, inflates to 600 MiB: zipfile stops at 1 kB, the CRC then fails
    liar = zipbomb.bomb(tmp_path / "liar.ssp", 600, declared=1000, base=SSP)
    with DiskProbe(private_tmp) as probe:
        proc = cosim(["info", str(liar)], private_tmp)
    assert proc.returncode == 2
    assert "'resources/zeros.bin'" in proc.stderr and "corrupt member" in proc.stderr
    honest_total = SSP.stat().st_size + 1000  # the SSP's stored members + the 1 kB declared
    print(f"\nlying header (declares 1000 B, inflates to 600 MiB): peak {probe.peak} B")
    assert probe.peak <= 2 * honest_total, f"peak {probe.peak} B"
    assert list(private_tmp.iterdir()) == []


def test_limit_is_configurable(tmp_path, monkeypatch):
    bomb = zipbomb.bomb(tmp_path / "b.zip", 64)
    target = tmp_path / "t"
    target.mkdir()
    monkeypatch.setenv(archive.LIMIT_ENV, "32M")
    with pytest.raises(archive.ArchiveError, match="limit of 32.0 MiB"):
        archive.extract(bomb, target)
    assert list(target.iterdir()) == []
    monkeypatch.setenv(archive.LIMIT_ENV, "65M")
    archive.extract(bomb, target)
    assert (target / "resources" / "zeros.bin").stat().st_size == 64 * MiB
    assert archive.unpack_limit(10) == 10
    for bad in ("lots", "0", "-5M"):
        monkeypatch.setenv(archive.LIMIT_ENV, bad)
        with pytest.raises(ValueError, match="COSIM_UNPACK_LIMIT"):
            archive.unpack_limit()


@pytest.mark.parametrize("command", ["info", "run", "sweep", "tune", "size", "report"])
def test_a_bad_limit_is_a_usage_error_of_every_command(command, private_tmp):
    # exit 1 with the same text before: the check ran only when an archive was opened
    proc = cosim([command, str(SSP)] if command == "info" else [command], private_tmp,
                 env={archive.LIMIT_ENV: "lots"})
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "usage error: $COSIM_UNPACK_LIMIT = 'lots': expected a size in bytes such as 500M "
        "or 2G"]


def test_free_disk_is_checked(tmp_path, monkeypatch):
    bomb = zipbomb.bomb(tmp_path / "b.zip", 8)
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(archive.shutil, "disk_usage",
                        lambda _p: usage._replace(free=archive.DISK_RESERVE + 4 * MiB))
    with pytest.raises(archive.WriteError, match="only 4.0 MiB are free") as err:
        archive.extract(bomb, tmp_path)
    assert err.value.filename == str(tmp_path) and str(bomb) in str(err.value)


@pytest.mark.parametrize("name", ["../evil.txt", "/etc/evil", "C:/evil", "a\\..\\b",
                                  "resources/../../x"])
def test_unsafe_member_names(tmp_path, name):
    path = zipbomb.write_zip(tmp_path / "x.zip", [(name, 0, b"x", 0, 1)])
    with pytest.raises(archive.ArchiveError, match="unsafe member name") as info:
        archive.check(path)
    assert info.value.member == name


def test_member_count_is_capped(tmp_path, monkeypatch):
    path = tmp_path / "many.zip"
    with zipfile.ZipFile(path, "w") as zf:
        for i in range(11):
            zf.writestr(f"f{i}", b"")
    monkeypatch.setattr(archive, "MAX_MEMBERS", 10)
    with pytest.raises(archive.ArchiveError, match="11 members"):
        archive.check(path)


@needs_build
def test_fmu_bomb_inside_an_ssp_names_the_fmu(tmp_path):
    fmu_bomb = zipbomb.bomb(tmp_path / "Ship.fmu", 3 * 1024, name="binaries/linux64/Ship.so")
    ssp = tmp_path / "sys.ssp"
    with zipfile.ZipFile(SSP) as src, zipfile.ZipFile(ssp, "w") as dst:
        for info in src.infolist():
            data = fmu_bomb.read_bytes() if info.filename.endswith("Ship.fmu") else src.read(info)
            dst.writestr(info.filename, data)
    with pytest.raises(SystemValidationError) as err:
        load_system(ssp)
    text = "; ".join(err.value.problems)
    assert "Ship.fmu" in text and "'binaries/linux64/Ship.so'" in text and "limit" in text


@needs_build
def test_a_zip_that_is_not_an_ssp_is_named_by_the_users_file(tmp_path):
    path = zipbomb.write_zip(tmp_path / "photos.zip", [("a.jpg", 0, b"x", zlib.crc32(b"x"), 1)])
    with pytest.raises(SystemValidationError) as err:
        load_system(path)
    assert str(path) in err.value.problems[0] and "SystemStructure.ssd" in err.value.problems[0]


@needs_build
def test_one_unpacked_copy_per_ssp_per_process():
    first = load_system(SSP)
    second = load_system(SSP)
    copies = {pathlib.Path(p) for k, p in archive._UNPACKED.items()
              if k[0] == str(SSP.resolve())}
    assert len(copies) == 1
    fmu_dirs = {pathlib.Path(c.fmu_path).parents[1] for c in (*first.components.values(),
                                                               *second.components.values())}
    assert fmu_dirs == copies


def test_sweep_removes_only_dirs_whose_owner_is_gone(tmp_path):
    # Liveness is the owner's flock on <dir>.lock, not its pid: processes in other PID
    # namespaces share $TMPDIR, and a pid there says nothing here.
    import fcntl
    import time

    dead = tmp_path / "cosim-ssp-999999999-abc"        # lock file, nobody holds it
    live = tmp_path / "cosim-ssp-999999998-abc"        # lock held (by us, as its owner would)
    young = tmp_path / "cosim-ssp-999999997-abc"       # no lock file, recent: left alone
    old = tmp_path / "cosim-ssp-999999996-abc"         # no lock file, older than STALE_AGE
    other = tmp_path / "cosim-notours"
    for d in (dead, live, young, old, other):
        d.mkdir()
    pathlib.Path(f"{dead}.lock").touch()
    fd = os.open(f"{live}.lock", os.O_CREAT | os.O_WRONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    past = time.time() - 2 * archive.STALE_AGE
    os.utime(old, (past, past))
    try:
        removed = archive.sweep_stale(tmp_path)
    finally:
        os.close(fd)
    assert sorted(removed) == sorted([str(dead), str(old)])
    assert not pathlib.Path(f"{dead}.lock").exists()
    assert live.exists() and young.exists() and other.exists()


def test_temp_dir_is_locked_while_its_owner_lives(tmp_path, monkeypatch):
    monkeypatch.setattr(archive.tempfile, "tempdir", str(tmp_path))
    path = archive.temp_dir("probe")
    assert archive._stale(path, os.getpid()) is False
    assert archive.sweep_stale(tmp_path) == []
    archive.remove_temp_dir(path)
    assert not path.exists() and not pathlib.Path(f"{path}.lock").exists()
