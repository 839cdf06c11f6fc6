"""Fixtures of the interop suite: engine runs shared by all tests, two at a time.

See :mod:`interop_config` for the run settings and the pool.
"""

from __future__ import annotations

import os
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from interop_config import SETS, STANDARD_ENGINES, RunPool  # noqa: E402


@pytest.fixture(scope="session")
def ssp_path(built_dir) -> pathlib.Path:
    """``GyroStabilizer.ssp`` from the shared build."""
    path = pathlib.Path(built_dir) / "GyroStabilizer.ssp"
    assert path.exists(), f"{path} missing: run python build_fmus.py --out build"
    return path


#: The session's pools, closed after the last test of this directory.
_POOLS: list[RunPool] = []


def pytest_runtest_teardown(item, nextitem):
    """After the last test here, close the pool: its two threads would otherwise live for the
    rest of the session, and a process with another thread does not fork (the baseline's
    child of ``run``, the batch's workers: the tests of those would see a spawn or threads)."""
    here = pathlib.Path(__file__).parent
    if nextitem is None or here not in pathlib.Path(nextitem.path).parents:
        while _POOLS:
            _POOLS.pop().close()


@pytest.fixture(scope="session")
def runs(ssp_path, tmp_path_factory):
    """The session's :class:`RunPool`, with every standard run already queued."""
    pool = RunPool(ssp_path, tmp_path_factory.mktemp("interop_runs"))
    _POOLS.append(pool)
    # GYROSTAB_INTEROP_PREQUEUE=0 runs only what the selected tests ask for (e.g. with -k).
    if os.environ.get("GYROSTAB_INTEROP_PREQUEUE", "1") != "0":
        for set_name in SETS:
            for engine in STANDARD_ENGINES:
                pool.submit(engine, set_name)
    yield pool
    pool.close()
