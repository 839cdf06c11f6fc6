"""C shim that makes the pythonfmu FMUs loadable by non-Python FMI hosts (see ``build.py``).

Usage from the FMU builder (``fmus/builder/package.py``) on an unzipped FMU directory::

    from fmus.shim import compile_shim
    compile_shim(fmu_dir, "Ship")      # True, or False + RuntimeWarning without a C compiler
"""

from .build import (
    BINARY_TOOL,
    PythonRuntime,
    ShimError,
    annotate_binary,
    binary_note,
    compile_shim,
    find_compiler,
    is_shimmed,
    python_runtime,
    shim_fmu_archive,
    shim_unavailable,
)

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
