"""The master's small C libraries: compiled on first use, cached, loaded with ctypes.

:func:`load` compiles one C source with the first C compiler found (``$CC``, cc, gcc, clang)
into a cache directory (``$GYROSTAB_CORE_CACHE``, else ``~/.cache/gyrostab``, else the
temporary directory), under a name holding the hash of the source, the flags, the machine and
the compiler, and loads it. Concurrent processes are safe: each compiles into a temporary file
renamed into place. Used by :mod:`cosim.core` (the stepping core) and
:mod:`cosim.csv_format` (the result-file formatter); both run without it (in Python) and
say why.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import platform
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["load", "cache_dirs", "compiler"]


def cache_dirs() -> list[pathlib.Path]:
    """Where compiled libraries are kept, in order of preference."""
    env = os.environ.get("GYROSTAB_CORE_CACHE")
    if env:
        return [pathlib.Path(env)]
    xdg = os.environ.get("XDG_CACHE_HOME")
    home = pathlib.Path(xdg) if xdg else pathlib.Path.home() / ".cache"
    return [home / "gyrostab", pathlib.Path(tempfile.gettempdir()) / f"gyrostab-{os.getuid()}"]


def compiler() -> str | None:
    """The C compiler: ``$CC``, cc, gcc or clang (the first found), else ``None``."""
    for candidate in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)
    return None


def _compile(cc: str, source: pathlib.Path, flags: Sequence[str], target: pathlib.Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=target.stem + ".", suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        cmd = [cc, *flags, str(source), "-o", tmp]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise OSError(f"{' '.join(cmd)} failed: {done.stderr.strip()[-300:]}")
        os.replace(tmp, target)  # atomic: concurrent processes see the old or the new file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def load(source: pathlib.Path, flags: Sequence[str], prefix: str,
         loader: Callable[[str], Any], what: str) -> tuple[Any, str]:
    """Compile ``source`` (if not cached) and load it with ``loader`` (``ctypes.CDLL``: calls
    release the GIL; ``ctypes.PyDLL``: they keep it).

    Parameters
    ----------
    source : Path
        The C file.
    flags : sequence of str
        Compiler flags (``-shared -fPIC`` among them).
    prefix : str
        File-name prefix of the cached library (``cosim-core``).
    loader : callable
        ``ctypes.CDLL`` or ``ctypes.PyDLL``.
    what : str
        What the library is, for the reason (``"stepping core"``).

    Returns
    -------
    (library, "") or (None, reason)
        The reason is one line, naming what is missing (no compiler, no writable directory,
        a failed compile, another platform).
    """
    if not sys.platform.startswith("linux"):
        return None, f"{what} not built on {sys.platform}"
    if not source.is_file():
        return None, f"{what} source {source.name} not installed"
    cc = compiler()
    stamp = " ".join([*flags, platform.machine(), cc or ""]).encode()
    key = hashlib.sha256(source.read_bytes() + stamp).hexdigest()[:16]
    problems = []
    for folder in cache_dirs():
        target = folder / f"{prefix}-{key}.so"
        try:
            if not target.is_file():
                if cc is None:
                    problems.append("no C compiler ($CC, cc, gcc, clang)")
                    break
                _compile(cc, source, flags, target)
            return loader(str(target)), ""
        except OSError as exc:
            problems.append(f"{folder}: {exc}")
    return None, f"{what} unavailable: " + "; ".join(problems)
