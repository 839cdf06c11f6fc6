"""Compile the C shim (``shim.c``) into a pythonfmu FMU so that non-Python hosts can load it.

pythonfmu 0.7.0's ``binaries/linux64/<id>.so`` leaves the whole Python C API undefined, so a C or
C++ host (the ecos CLI, cosim-cli, the FMI compliance checker) crashes on load (rc 139). The shim
takes its place: it loads libpython ``RTLD_GLOBAL`` when needed, initialises the interpreter of the
environment the FMU was built in, keeps one Python thread state per host thread and forwards every
``fmi2*`` function to pythonfmu's binary, renamed ``<id>_pythonfmu.so``. See ``shim.c`` for the
details and for pythonfmu's exit-time use-after-free that the shim avoids.

The call of the FMU builder (``fmus/builder/package.py``; on an UNZIPPED FMU directory, after
``pythonfmu build``)::

    from fmus.shim import compile_shim
    ok = compile_shim(fmu_dir, "Ship")          # -> bool; False (with a warning) without a compiler

or, on a zipped ``.fmu`` (rewritten in place)::

    from fmus.shim import shim_fmu_archive
    ok = shim_fmu_archive(Path("build/Ship.fmu"))

``compile_shim`` is idempotent: on an FMU that already has ``<id>_pythonfmu.so`` it only
recompiles the shim. The FMU keeps working in Python hosts (fmpy) either way: there the shim sees
an initialised interpreter and only forwards.

Only Linux x86-64 (``binaries/linux64``) is handled; other platform folders are left untouched.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

SHIM_SOURCE = Path(__file__).with_name("shim.c")
PLATFORM_DIR = "binaries/linux64"
TARGET_SUFFIX = "_pythonfmu.so"

__all__ = [
    "PythonRuntime",
    "ShimError",
    "compile_shim",
    "find_compiler",
    "is_shimmed",
    "python_runtime",
    "shim_fmu_archive",
]


class ShimError(RuntimeError):
    """The shim cannot be installed into an FMU (missing binary, compiler error, ...)."""


@dataclass(frozen=True)
class PythonRuntime:
    """The interpreter the shim will start in a non-Python host (baked in at compile time).

    Attributes
    ----------
    executable : str
        Program name given to the embedded interpreter (``sys.executable`` of the build
        environment, NOT resolved, so a venv's ``pyvenv.cfg`` and site-packages are found).
    libpython : str
        Absolute path of the shared libpython (``LIBDIR/INSTSONAME``); may not exist.
    soname : str
        Fallback name for ``dlopen`` (``libpython3.11.so.1.0``).
    include_dir : str
        Directory with ``Python.h`` (types only; the shim links no Python symbol).
    shared : bool
        Whether this Python was built with ``--enable-shared``; without it there is no
        libpython to load and the shim cannot work.
    """

    executable: str
    libpython: str
    soname: str
    include_dir: str
    shared: bool


def python_runtime() -> PythonRuntime:
    """Describe the running interpreter (the build environment) for the shim."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = (
        sysconfig.get_config_var("INSTSONAME")
        or sysconfig.get_config_var("LDLIBRARY")
        or f"libpython{sys.version_info.major}.{sys.version_info.minor}.so.1.0"
    )
    return PythonRuntime(
        executable=sys.executable,
        libpython=str(Path(libdir) / soname) if libdir else "",
        soname=soname,
        include_dir=sysconfig.get_path("include") or sysconfig.get_config_var("INCLUDEPY") or "",
        shared=bool(sysconfig.get_config_var("Py_ENABLE_SHARED")),
    )


def find_compiler(cc: str | None = None) -> str | None:
    """Return the C compiler's path, or None.

    An explicit ``cc`` (name or path) is used or nothing is: it is never silently replaced.
    Without it: ``$CC``, then ``cc``, ``gcc``, ``clang`` on PATH.
    """
    candidates = (cc,) if cc else (os.environ.get("CC"), "cc", "gcc", "clang")
    for candidate in candidates:
        if candidate:
            found = shutil.which(candidate)
            if found:
                return found
    return None


def _c_string(value: str) -> str:
    """Quote ``value`` as a C string literal for a ``-D`` definition."""
    return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'


def is_shimmed(fmu_dir: Path, model_identifier: str) -> bool:
    """True if ``fmu_dir`` (unzipped) already holds the shim and the renamed pythonfmu binary."""
    platform = Path(fmu_dir) / PLATFORM_DIR
    return (platform / f"{model_identifier}{TARGET_SUFFIX}").is_file() and (
        platform / f"{model_identifier}.so"
    ).is_file()


def _compile(output: Path, model_identifier: str, compiler: str, runtime: PythonRuntime) -> None:
    command = [
        compiler,
        "-shared",
        "-fPIC",
        "-O2",
        "-fvisibility=hidden",
        "-Wall",
        "-Wextra",
        "-Wno-unused-parameter",
        f"-I{runtime.include_dir}",
        f"-DSHIM_TARGET_NAME={_c_string(model_identifier + TARGET_SUFFIX)}",
        f"-DSHIM_LIBPYTHON_PATH={_c_string(runtime.libpython)}",
        f"-DSHIM_LIBPYTHON_SONAME={_c_string(runtime.soname)}",
        f"-DSHIM_PYTHON_EXECUTABLE={_c_string(runtime.executable)}",
        str(SHIM_SOURCE),
        "-o",
        str(output),
        "-ldl",
        "-lpthread",
    ]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise ShimError(
            f"shim: compiling for {model_identifier} failed (rc {result.returncode}):\n"
            f"{' '.join(command)}\n{result.stderr.strip()}"
        )


def compile_shim(fmu_dir: Path, model_identifier: str, *, cc: str | None = None) -> bool:
    """Install the C shim into an unzipped pythonfmu FMU.

    Renames pythonfmu's ``binaries/linux64/<id>.so`` to ``<id>_pythonfmu.so`` and compiles
    ``shim.c`` as ``binaries/linux64/<id>.so`` with ``cc -shared -fPIC -O2 ... -ldl``, baking in
    this interpreter's libpython path and executable (see :class:`PythonRuntime`). The rename
    happens only after a successful compile, so on failure the FMU is left as it was.

    Parameters
    ----------
    fmu_dir : Path
        Root of the unzipped FMU (holding ``modelDescription.xml`` and ``binaries/``).
    model_identifier : str
        ``modelIdentifier`` of the CoSimulation element, e.g. ``"Ship"``.
    cc : str, optional
        C compiler (name or path); default ``$CC``, else ``cc``/``gcc``/``clang`` on PATH.

    Returns
    -------
    bool
        True when the shim is installed; False, with a ``RuntimeWarning``, when no C compiler
        is found, this Python has no shared libpython or no ``Python.h`` (the FMU then still
        works in Python hosts, but not in C hosts).

    Raises
    ------
    ShimError
        If the FMU has no ``binaries/linux64/<id>.so`` or the compiler rejects the shim.
    """
    platform = Path(fmu_dir) / PLATFORM_DIR
    original = platform / f"{model_identifier}.so"
    renamed = platform / f"{model_identifier}{TARGET_SUFFIX}"
    if not renamed.is_file() and not original.is_file():
        raise ShimError(
            f"shim: {original} does not exist (is {fmu_dir} an unzipped pythonfmu FMU?)"
        )
    runtime = python_runtime()
    if not runtime.shared:
        warnings.warn(
            f"shim: {sys.executable} has no shared libpython (Py_ENABLE_SHARED=0); "
            f"{model_identifier} will only run in Python hosts",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    if not (Path(runtime.include_dir) / "Python.h").is_file():
        warnings.warn(
            f"shim: no Python.h in {runtime.include_dir!r} (install the Python development "
            f"headers); {model_identifier} will only run in Python hosts",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    compiler = find_compiler(cc)
    if compiler is None:
        warnings.warn(
            f"shim: no C compiler found (cc={cc!r}, $CC, cc, gcc, clang); "
            f"{model_identifier} will only run in Python hosts",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    with tempfile.TemporaryDirectory(prefix="gyrostab-shim-") as tmp:
        built = Path(tmp) / f"{model_identifier}.so"
        _compile(built, model_identifier, compiler, runtime)
        if not renamed.is_file():
            original.rename(renamed)
        shutil.copyfile(built, original)
    original.chmod(0o755)
    return True


def shim_fmu_archive(fmu_path: Path, *, cc: str | None = None) -> bool:
    """Install the shim into a zipped ``.fmu`` in place (unzip, :func:`compile_shim`, rezip).

    The model identifier is read from ``modelDescription.xml`` (CoSimulation element). Returns
    what :func:`compile_shim` returns; on False the archive is not modified.
    """
    import xml.etree.ElementTree as ET

    fmu_path = Path(fmu_path)
    with tempfile.TemporaryDirectory(prefix="gyrostab-shim-") as tmp:
        root = Path(tmp) / "fmu"
        with zipfile.ZipFile(fmu_path) as archive:
            archive.extractall(root)
        description = ET.parse(root / "modelDescription.xml").getroot()
        cosim = description.find("CoSimulation")
        if cosim is None:
            raise ShimError(f"shim: {fmu_path} has no CoSimulation element")
        if not compile_shim(root, cosim.attrib["modelIdentifier"], cc=cc):
            return False
        rebuilt = Path(tmp) / "rebuilt.fmu"
        with zipfile.ZipFile(rebuilt, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted(root.rglob("*")):
                if path.is_file():
                    archive.write(path, path.relative_to(root).as_posix())
        shutil.move(rebuilt, fmu_path)
    return True

