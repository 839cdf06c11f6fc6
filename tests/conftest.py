"""Shared fixtures.

``built_dir`` gives the directory holding the six built FMUs and ``GyroStabilizer.ssp``. It uses
``build/`` when ``make fmus`` has produced an up-to-date build there, and otherwise builds into a
session temporary directory, so ``python -m pytest`` works from a fresh clone too.
"""

from __future__ import annotations

import importlib.util
import os
import pathlib

import pytest
import pythonfmu.builder  # noqa: F401 - see below

# The installed pythonfmu must be the one in sys.modules before any FMU runs in this process:
# a pythonfmu FMU puts its own resources/ (holding a copy of pythonfmu without the binaries)
# first on sys.path, and a later FmuBuilder.build_FMU (the test FMUs) would then package no
# binaries from that copy, once the FMU's unpacked directory is gone.

ROOT = pathlib.Path(__file__).resolve().parents[1]
FMU_NAMES = ("Wave", "Ship", "Gyro", "Motor", "Sensor", "Controller")


def _sources_mtime() -> float:
    paths = [ROOT / "build_fmus.py"]
    for pattern in ("fmus/**/*.py", "fmus/**/*.c", "src/gyrostab/**/*.py", "src/gyrostab/data/*"):
        paths.extend(ROOT.glob(pattern))
    return max(p.stat().st_mtime for p in paths if p.exists())


def _load_builder():
    spec = importlib.util.spec_from_file_location("build_fmus", ROOT / "build_fmus.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def built_dir(tmp_path_factory) -> pathlib.Path:
    """Directory with ``<Name>.fmu`` for the six blocks and ``GyroStabilizer.ssp``."""
    default = pathlib.Path(os.environ.get("GYROSTAB_BUILD", ROOT / "build"))
    ssp = default / "GyroStabilizer.ssp"
    fresh = ssp.exists() and all((default / f"{n}.fmu").exists() for n in FMU_NAMES)
    if fresh and ssp.stat().st_mtime >= _sources_mtime():
        return default
    out = tmp_path_factory.mktemp("build")
    _load_builder().build_all(out, verbose=False)
    return out


def ecos_libraries_missing() -> str:
    """The shared libraries the ecos CLI (and ecospy) cannot find, as ``ldd`` prints them."""
    import subprocess

    spec = importlib.util.find_spec("ecospy")
    if spec is None or spec.origin is None:
        return "ecospy is not installed"
    binary = pathlib.Path(spec.origin).parent / "binaries" / "ecos"
    listing = subprocess.run(["ldd", str(binary)], capture_output=True, text=True).stdout
    return "\n".join(line.strip() for line in listing.splitlines() if "not found" in line)


@pytest.fixture(scope="session")
def ecos_engine() -> None:
    """Fail, naming the Debian package, when the Ecos engine the README promises cannot load.

    ``make test`` installs the package (scripts/system-packages.sh) when it runs as root or
    with password-less sudo; otherwise it warns, and only the Ecos tests fail, here.
    """
    missing = ecos_libraries_missing()
    if missing:
        pytest.fail("the Ecos engine (ecospy, ecos CLI) cannot load: "
                    f"{missing}\ninstall Debian's libtbb12 (sudo apt-get install libtbb12, or "
                    "run `make test` as root: scripts/system-packages.sh does it)", pytrace=False)
