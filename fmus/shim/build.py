"""Compile the C shim (``shim.c``) into a pythonfmu FMU so that non-Python hosts can load it.

pythonfmu 0.7.0's ``binaries/linux64/<id>.so`` leaves the whole Python C API undefined, so a C or
C++ host (the ecos CLI, cosim-cli, the FMI compliance checker) crashes on load (rc 139). The shim
takes its place: it loads libpython ``RTLD_GLOBAL`` when needed, initialises the interpreter of the
environment the FMU was built in, keeps one Python thread state per host thread, serves the hot
co-simulation calls and the FMU states of a gyrostab slave itself (its bound methods, found once)
and forwards the other ``fmi2*`` calls to pythonfmu's binary, renamed ``<id>_pythonfmu.so``. See
``shim.c`` for the details and for pythonfmu's exit-time use-after-free that the shim avoids.

The call of the FMU builder (``fmus/builder/package.py``; on an UNZIPPED FMU directory, after
``pythonfmu build``)::

    from fmus.shim import compile_shim
    ok = compile_shim(fmu_dir, "Ship")          # -> bool; False (with a warning) without a compiler

or, on a zipped ``.fmu`` (rewritten in place)::

    from fmus.shim import shim_fmu_archive
    ok = shim_fmu_archive(Path("build/Ship.fmu"))

``compile_shim`` is idempotent: on an FMU that already has ``<id>_pythonfmu.so`` it only
recompiles the shim. :func:`annotate_binary` records in the FMU's ``modelDescription.xml``
(``<VendorAnnotations><Tool name="gyrostab">``) which binary ``binaries/linux64`` carries,
so an FMU built without a C compiler says so; :func:`binary_note` reads it back.

The FMU keeps working in Python hosts (fmpy) either way: there the shim finds an initialised
interpreter and does not start one. It serves the hot FMI calls of a gyrostab slave itself
and forwards the rest, and every call of any other pythonfmu slave (see ``shim.c``).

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
#: ``name`` of the modelDescription ``<VendorAnnotations>`` tool that says which binary the
#: FMU carries (:func:`annotate_binary`).
BINARY_TOOL = "gyrostab"

__all__ = [
    "BINARY_TOOL",
    "PythonRuntime",
    "ShimError",
    "annotate_binary",
    "binary_note",
    "compile_shim",
    "find_compiler",
    "is_shimmed",
    "python_runtime",
    "shim_fmu_archive",
    "shim_unavailable",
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


def shim_unavailable(cc: str | None = None) -> str | None:
    """Why the shim cannot be compiled here, or None when it can.

    One of ``"no shared libpython (<python>: Py_ENABLE_SHARED=0)"``, ``"no Python.h in
    <dir> (install the Python development headers)"``, ``"no C compiler (cc=..., $CC, cc,
    gcc, clang)"``, checked in that order (the words before the parenthesis say which).
    """
    runtime = python_runtime()
    if not runtime.shared:
        return f"no shared libpython ({sys.executable}: Py_ENABLE_SHARED=0)"
    if not (Path(runtime.include_dir) / "Python.h").is_file():
        return (f"no Python.h in {runtime.include_dir!r} (install the Python development "
                "headers)")
    if find_compiler(cc) is None:
        return f"no C compiler (cc={cc!r}, $CC, cc, gcc, clang)"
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
    missing = shim_unavailable(cc)
    if missing is not None:
        warnings.warn(f"shim: {missing}; {model_identifier} will only run in Python hosts",
                      RuntimeWarning, stacklevel=2)
        return False
    runtime = python_runtime()
    compiler = find_compiler(cc)
    assert compiler is not None  # shim_unavailable checked it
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


def annotate_binary(fmu_dir: Path, note: str) -> None:
    """Say in an unzipped FMU's model description(s) which Linux binary it carries.

    Writes ``<VendorAnnotations><Tool name="gyrostab"><Binary platform="linux64" shim="yes|no"
    note="..."/></Tool></VendorAnnotations>`` (before ``<ModelVariables>``, where FMI 2.0
    puts vendor annotations) into ``modelDescription.xml`` and its copy in ``resources/``,
    replacing an earlier one. ``shim`` is ``yes`` when ``binaries/linux64`` holds the shim
    (:func:`is_shimmed`), ``note`` is the builder's note (``"C shim"``, ``"plain pythonfmu
    binary (no C compiler)"``, ...).
    """
    import xml.etree.ElementTree as ET

    fmu_dir = Path(fmu_dir)
    for path in (fmu_dir / "modelDescription.xml", fmu_dir / "resources" / "modelDescription.xml"):
        if not path.is_file():
            continue
        root = ET.parse(path).getroot()
        cosim = root.find("CoSimulation")
        identifier = cosim.get("modelIdentifier", "") if cosim is not None else ""
        annotations = root.find("VendorAnnotations")
        if annotations is None:
            annotations = ET.Element("VendorAnnotations")
            children = list(root)
            before = root.find("ModelVariables")
            root.insert(children.index(before) if before is not None else len(children),
                        annotations)
        for tool in annotations.findall("Tool"):
            if tool.get("name") == BINARY_TOOL:
                annotations.remove(tool)
        tool = ET.SubElement(annotations, "Tool", {"name": BINARY_TOOL})
        shimmed = is_shimmed(fmu_dir, identifier)
        ET.SubElement(tool, "Binary", {"platform": "linux64", "shim": "yes" if shimmed else "no",
                                       "note": note})
        ET.indent(root)
        path.write_bytes(ET.tostring(root, encoding="utf-8", xml_declaration=True))


def binary_note(model_description: bytes | str | Path) -> str | None:
    """The note :func:`annotate_binary` left in a model description, or None.

    ``model_description`` is the XML (bytes or text) or the path of a ``modelDescription.xml``
    or of a zipped ``.fmu``.
    """
    import xml.etree.ElementTree as ET

    if isinstance(model_description, Path):
        if model_description.suffix == ".fmu":
            with zipfile.ZipFile(model_description) as archive:
                model_description = archive.read("modelDescription.xml")
        else:
            model_description = model_description.read_bytes()
    root = ET.fromstring(model_description)
    for tool in root.iterfind("VendorAnnotations/Tool"):
        binary = tool.find("Binary")
        if tool.get("name") == BINARY_TOOL and binary is not None:
            return binary.get("note")
    return None
