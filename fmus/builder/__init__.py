"""The FMU builder behind ``python build_fmus.py``: six block FMUs and the SSP that wires them.

Modules: :mod:`.settings` (paths, the six FMUs, base step and stop time),
:mod:`.unit_definitions` (SI exponents of unit strings), :mod:`.model_description`
(``modelDescription.xml`` from an adapter's variable list), :mod:`.package` (pythonfmu build,
requirements, C shim, zip), :mod:`.ssp` (``SystemStructure.ssd`` and ``GyroStabilizer.ssp``)
and :mod:`.system` (build everything; :func:`default_system`, the project's SSP built when
stale, which the command line calls). Their public names are re-exported here. The builder
runs at build time only and is never bundled into an FMU.
"""

from __future__ import annotations

from .model_description import format_value, model_description, output_dependencies
from .package import (
    ADAPTER,
    NO_SHIM,
    PACKAGE_DIR,
    RUNTIME_REQUIREMENTS,
    annotate_binary,
    build_fmu,
    build_fmus,
    install_shim,
    pythonfmu_build,
    zip_dir,
)
from .settings import BASE_STEP, FMU_DIR, FMUS, ROOT, START_TIME, STOP_TIME, slave_class
from .ssp import (
    OSP_NS,
    SSC_NS,
    SSD_NS,
    SSV_NS,
    add_component,
    add_connections,
    add_default_experiment,
    add_step_size_hint,
    sample_period,
    ssd_document,
    ssd_root,
    write_ssp,
)
from .system import (
    DEFAULT_BUILD_DIR,
    SOURCE_PATTERNS,
    SSP_NAME,
    BuildError,
    build_all,
    default_system,
    sources_mtime,
)
from .unit_definitions import unit_element, unit_exponents

__all__ = [
    "ADAPTER", "BASE_STEP", "BuildError", "DEFAULT_BUILD_DIR", "FMU_DIR", "FMUS", "NO_SHIM",
    "OSP_NS", "PACKAGE_DIR", "ROOT",
    "RUNTIME_REQUIREMENTS", "SOURCE_PATTERNS", "SSC_NS", "SSD_NS", "SSP_NAME", "SSV_NS",
    "START_TIME", "STOP_TIME", "build_all", "default_system", "sources_mtime",
    "add_component", "add_connections", "add_default_experiment", "add_step_size_hint",
    "annotate_binary", "build_fmu", "build_fmus", "format_value", "install_shim",
    "model_description", "output_dependencies", "pythonfmu_build", "sample_period",
    "slave_class", "ssd_document", "ssd_root", "unit_element", "unit_exponents", "write_ssp",
    "zip_dir",
]
