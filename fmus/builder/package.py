"""Packaging one FMU: pythonfmu's build, our model description, run-time requirements, the shim.

:func:`build_fmus` runs ``pythonfmu.FmuBuilder.build_FMU`` on ``fmus/<Name>.py`` with the
``gyrostab`` package and the adapter base as project files, rewrites ``modelDescription.xml``
(:mod:`.model_description`), adds ``resources/requirements.txt`` (``[project] dependencies`` of
``pyproject.toml``) and a copy of the model description in ``resources/`` (an FMU takes its
parameters from its start values and the host, not from the data files), then installs the C
shim (:func:`fmus.shim.compile_shim`; without a C compiler the FMU ships pythonfmu's binary).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
import tomllib
import warnings
import zipfile
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from xml.etree import ElementTree as ET

from .model_description import model_description
from .settings import FMU_DIR, ROOT, slave_class

__all__ = ["PACKAGE_DIR", "ADAPTER", "NO_SHIM", "RUNTIME_REQUIREMENTS", "annotate_binary",
           "install_shim", "zip_dir",
           "pythonfmu_build", "build_fmus", "build_fmu"]

PACKAGE_DIR = ROOT / "src" / "gyrostab"
#: The generic adapter bundled in every FMU: gyrostab_slave and the modules it imports.
ADAPTER = tuple(sorted(FMU_DIR.glob("gyrostab_*.py")))


def _runtime_requirements() -> str:
    """The FMUs' run-time packages: ``[project] dependencies`` of pyproject.toml, one a line."""
    with (ROOT / "pyproject.toml").open("rb") as fh:
        return "".join(f"{dep}\n" for dep in tomllib.load(fh)["project"]["dependencies"])


RUNTIME_REQUIREMENTS = _runtime_requirements()


def install_shim(fmu_dir: Path, model_identifier: str) -> str:
    """Install the C shim in an unzipped FMU; returns a short note for the build log.

    The note is also written into the FMU's model description (:func:`annotate_binary`)."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    try:
        from fmus.shim import compile_shim, shim_unavailable
    except ImportError as error:
        warnings.warn(f"no C shim available ({error}); shipping pythonfmu's binary", stacklevel=2)
        return "plain pythonfmu binary (no shim module)"
    missing = shim_unavailable()
    if missing is not None:  # e.g. no C compiler at build time: pythonfmu's binary as it is
        warnings.warn(f"{model_identifier}: shim not installed: {missing}; the FMU runs in "
                      "Python hosts only", RuntimeWarning, stacklevel=2)
        return annotate_binary(fmu_dir, f"plain pythonfmu binary ({missing.split(' (')[0]})")
    try:
        compile_shim(fmu_dir, model_identifier)
    except Exception as error:  # noqa: BLE001 - a shim failure must not stop the build
        warnings.warn(f"{model_identifier}: shim not installed: {error}", stacklevel=2)
        return annotate_binary(fmu_dir, "plain pythonfmu binary (shim failed)")
    return annotate_binary(fmu_dir, "C shim")


#: The note of an FMU built with ``shim=False``.
NO_SHIM = "plain pythonfmu binary (no shim requested)"


def annotate_binary(fmu_dir: Path, note: str) -> str:
    """Write ``note`` (which binary the FMU carries) into its model descriptions; returns it.

    See :func:`fmus.shim.annotate_binary` (``<VendorAnnotations><Tool name="gyrostab">``).
    """
    try:
        from fmus.shim import annotate_binary as annotate
    except ImportError:
        return note
    annotate(fmu_dir, note)
    return note


def zip_dir(directory: Path, archive: Path) -> None:
    """Zip ``directory`` (no ``__pycache__``) to ``archive``, atomically."""
    tmp = archive.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(directory.rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts:
                zf.write(path, path.relative_to(directory).as_posix())
    tmp.replace(archive)


def pythonfmu_build(script: Path, work: Path, project_files: Iterable[Path] = ()) -> Path:
    """``pythonfmu``'s FMU of ``script`` (with ``project_files``), unzipped as ``work/fmu``.

    Declares ``needsExecutionTool=false`` and FMU state get/set and serialisation.
    """
    from pythonfmu import FmuBuilder

    raw = FmuBuilder.build_FMU(
        script,
        dest=work,
        project_files=set(project_files),
        needsExecutionTool="false",
        canGetAndSetFMUstate="true",
        canSerializeFMUstate="true",
    )
    unpacked = work / "fmu"
    with zipfile.ZipFile(raw) as zf:
        zf.extractall(unpacked)
    return unpacked


def _prepare_fmu(name: str, work: Path) -> tuple[Path, str]:
    """pythonfmu build + rewritten model description + requirements, unzipped in ``work``.

    Returns the unzipped FMU directory and its model identifier.
    """
    unpacked = pythonfmu_build(FMU_DIR / f"{name}.py", work, {PACKAGE_DIR, *ADAPTER})
    original = ET.parse(unpacked / "modelDescription.xml").getroot()
    cosim_element = original.find("CoSimulation")
    guid = original.get("guid")
    if cosim_element is None or guid is None:
        raise RuntimeError(f"{name}: pythonfmu wrote no CoSimulation element or guid")
    cosim = dict(cosim_element.attrib)
    cosim.update(
        needsExecutionTool="false",
        canGetAndSetFMUstate="true",
        canSerializeFMUstate="true",
        canHandleVariableCommunicationStepSize="true",
    )
    # no resources: the start values come from the data files (default_params), once, here
    slave = slave_class(name)(instance_name="build")
    xml = model_description(slave, guid, cosim)
    (unpacked / "modelDescription.xml").write_bytes(xml)
    (unpacked / "resources" / "requirements.txt").write_text(RUNTIME_REQUIREMENTS)
    # the FMU takes its start values from this copy (hosts need not unpack the top-level
    # file, fmpy's simulate_fmu does not) and the host, never from the packaged data files
    # (they stay: a Python host that imported the FMU's gyrostab copy may still read them)
    (unpacked / "resources" / "modelDescription.xml").write_bytes(xml)
    return unpacked, cosim["modelIdentifier"]


def build_fmus(
    names: Iterable[str], out: Path, *, shim: bool = True
) -> dict[str, tuple[Path, str, float]]:
    """Build ``out/<name>.fmu`` for each name; the C shims compile in parallel.

    Parameters
    ----------
    names : iterable of str
        FMU model names (``"Ship"``).
    out : Path
        Destination directory.
    shim : bool
        Install the C shim (``fmus/shim``) if possible.

    Returns
    -------
    dict
        ``name -> (fmu path, note on its binary, seconds spent on it)``.
    """
    out.mkdir(parents=True, exist_ok=True)
    names = list(names)
    results: dict[str, tuple[Path, str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="gyrostab_build_") as tmp:
        prepared: dict[str, tuple[Path, str, float]] = {}
        for name in names:  # pythonfmu's builder imports modules: keep it sequential
            t0 = time.perf_counter()
            work = Path(tmp) / name
            work.mkdir()
            unpacked, identifier = _prepare_fmu(name, work)
            prepared[name] = (unpacked, identifier, time.perf_counter() - t0)

        def finish(name: str) -> tuple[str, tuple[Path, str, float]]:
            unpacked, identifier, spent = prepared[name]
            t0 = time.perf_counter()
            note = (install_shim(unpacked, identifier) if shim
                    else annotate_binary(unpacked, NO_SHIM))
            target = out / f"{name}.fmu"
            zip_dir(unpacked, target)
            return name, (target, note, spent + time.perf_counter() - t0)

        # the shim compiles are separate compiler processes: run them side by side
        with ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as pool:
            for name, result in pool.map(finish, names):
                results[name] = result
    return results


def build_fmu(name: str, out: Path, *, shim: bool = True) -> tuple[Path, str]:
    """:func:`build_fmus` for one FMU model name; returns ``(fmu path, note on its binary)``."""
    path, note, _ = build_fmus([name], out, shim=shim)[name]
    return path, note
