"""The model library must stay pure: numpy / scipy / python-control only."""

from __future__ import annotations

import ast
import pathlib

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "gyrostab"
FORBIDDEN = {"pythonfmu", "fmpy", "cosim", "libcosimpy", "ecospy", "matplotlib", "dask"}


def _imported_modules(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_library_imports_no_fmi_or_master_packages():
    offenders = {
        str(p.relative_to(SRC)): sorted(_imported_modules(p) & FORBIDDEN)
        for p in SRC.rglob("*.py")
        if _imported_modules(p) & FORBIDDEN
    }
    assert offenders == {}


def test_the_check_itself_detects_a_forbidden_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import numpy\nfrom fmpy import simulate_fmu\n")
    assert _imported_modules(bad) & FORBIDDEN == {"fmpy"}
