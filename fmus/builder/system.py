"""The project's system: build the six FMUs and the SSP, and find or build the default one.

:func:`build_all` builds ``DIR/<Name>.fmu`` for the six blocks and ``DIR/GyroStabilizer.ssp``
(what ``python build_fmus.py`` runs); :func:`default_system` returns the project's
``build/GyroStabilizer.ssp``, built first when it is missing or older than any of its sources.
The command line (:mod:`cosim.cli`) calls :func:`default_system` when no SSP is given; the
co-simulation master never imports the builder.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import TextIO

from .package import build_fmus
from .settings import FMUS, ROOT
from .ssp import write_ssp

__all__ = ["SSP_NAME", "DEFAULT_BUILD_DIR", "SOURCE_PATTERNS", "build_all", "sources_mtime",
           "default_system", "BuildError"]

#: File name of the project's system.
SSP_NAME = "GyroStabilizer.ssp"
#: Where the project's system is built by default.
DEFAULT_BUILD_DIR = ROOT / "build"
#: The files the FMUs and the SSP are built from (relative to the repository root).
SOURCE_PATTERNS = ("build_fmus.py", "fmus/**/*.py", "fmus/**/*.c", "src/gyrostab/**/*.py",
                   "src/gyrostab/data/*")


class BuildError(RuntimeError):
    """The build did not produce the file it was asked for."""


def build_all(out: Path, *, verbose: bool = True, names: Iterable[str] | None = None) -> list[Path]:
    """Build the six FMUs and ``GyroStabilizer.ssp`` into ``out``.

    Parameters
    ----------
    out : Path
        Destination directory (created if needed).
    verbose : bool
        Print one line per FMU and the total time.
    names : iterable of str, optional
        Build only these FMUs (no SSP unless all six are built).

    Returns
    -------
    list of Path
        The FMUs, then the SSP.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    wanted = [m for m, _ in FMUS if names is None or m in set(names)]
    started = time.perf_counter()
    files: dict[str, Path] = {}
    for model, (path, note, spent) in build_fmus(wanted, out).items():
        files[model] = path
        if verbose:
            size = path.stat().st_size / 1024
            print(f"  {model + '.fmu':<16} {size:7.0f} kB  {spent:5.2f} s  {note}")
    built = list(files.values())
    if len(files) == len(FMUS):
        t0 = time.perf_counter()
        ssp = write_ssp(out, files)
        built.append(ssp)
        if verbose:
            size = ssp.stat().st_size / 1024
            print(f"  {ssp.name:<16} {size:7.0f} kB  {time.perf_counter() - t0:5.2f} s")
    if verbose:
        print(f"built {len(built)} files in {out} in {time.perf_counter() - started:.2f} s")
    return built


def sources_mtime(root: Path = ROOT) -> float:
    """Newest modification time [s since epoch] of the files the FMUs are built from."""
    paths: list[Path] = []
    for pattern in SOURCE_PATTERNS:
        paths.extend(root.glob(pattern))
    return max((p.stat().st_mtime for p in paths if p.exists()), default=0.0)


def default_system(build_dir: Path = DEFAULT_BUILD_DIR, *, stream: TextIO | None = None
                   ) -> Path:
    """``build_dir/GyroStabilizer.ssp``, built first when missing or older than its sources.

    Parameters
    ----------
    build_dir : Path
        Build directory (default ``<repository>/build``).
    stream : text stream, optional
        Where to say that a build happens, and the build's own lines (default ``sys.stderr``).

    Raises
    ------
    BuildError
        If the build ran and the SSP is still not there.
    """
    stream = stream if stream is not None else sys.stderr
    ssp = Path(build_dir) / SSP_NAME
    if ssp.exists() and ssp.stat().st_mtime >= sources_mtime():
        return ssp
    reason = "missing" if not ssp.exists() else "older than its sources"
    print(f"{ssp} is {reason}: building the FMUs ...", file=stream, flush=True)
    build_all(Path(build_dir))
    if not ssp.exists():
        raise BuildError(f"the FMU build did not produce {ssp}")
    return ssp
