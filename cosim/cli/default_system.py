"""The project's own system: ``build/GyroStabilizer.ssp``, built from the sources when missing
or older than them, and the thesis default case it runs without arguments.

:func:`ensure_default_system` raises :class:`~cosim.cli.errors.UsageError` when
``build_fmus.py`` is absent, cannot be imported, or does not produce the SSP.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any, TextIO

from .errors import UsageError

__all__ = ["REPO_ROOT", "DEFAULT_BUILD_DIR", "SSP_NAME", "DEFAULT_SET", "ensure_default_system"]


#: Repository root (the directory holding ``build_fmus.py``).
REPO_ROOT = Path(__file__).resolve().parents[2]  # cosim/cli/default_system.py
#: Where ``python -m cosim run`` without an SSP looks for / builds the project's system.
DEFAULT_BUILD_DIR = REPO_ROOT / "build"
#: File name of the project's system.
SSP_NAME = "GyroStabilizer.ssp"
#: Thesis default case (thesis case / SSP parameter-set name).
DEFAULT_SET = "default"
_FMU_SOURCE_PATTERNS = ("fmus/**/*.py", "fmus/**/*.c", "src/gyrostab/**/*.py",
                        "src/gyrostab/data/*")


def _sources_mtime(root: Path = REPO_ROOT) -> float:
    """Newest modification time [s since epoch] of the files the FMUs are built from."""
    paths = [root / "build_fmus.py"]
    for pattern in _FMU_SOURCE_PATTERNS:
        paths.extend(root.glob(pattern))
    return max((p.stat().st_mtime for p in paths if p.exists()), default=0.0)


def _load_builder(root: Path = REPO_ROOT) -> Any:
    path = root / "build_fmus.py"
    if not path.exists():
        raise UsageError(f"no SSP given and {path} does not exist to build the default system")
    spec = importlib.util.spec_from_file_location("build_fmus", path)
    if spec is None or spec.loader is None:
        raise UsageError(f"{path} cannot be imported to build the default system")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def ensure_default_system(
    build_dir: Path = DEFAULT_BUILD_DIR, *, stream: TextIO | None = None
) -> Path:
    """Return ``build_dir/GyroStabilizer.ssp``, building the FMUs first if needed.

    The system is (re)built with ``build_fmus.build_all(build_dir)`` when the SSP is missing
    or older than any of its sources (``build_fmus.py``, ``fmus/``, ``src/gyrostab/``).

    Parameters
    ----------
    build_dir : Path
        Build directory (default ``<repo>/build``).
    stream : text stream, optional
        Where to say that a build happens (default ``sys.stderr``).
    """
    stream = stream if stream is not None else sys.stderr
    ssp = Path(build_dir) / SSP_NAME
    if ssp.exists() and ssp.stat().st_mtime >= _sources_mtime():
        return ssp
    reason = "missing" if not ssp.exists() else "older than its sources"
    print(f"{ssp} is {reason}: building the FMUs ...", file=stream, flush=True)
    _load_builder().build_all(Path(build_dir))
    if not ssp.exists():
        raise UsageError(f"build_fmus.build_all did not produce {ssp}")
    return ssp
