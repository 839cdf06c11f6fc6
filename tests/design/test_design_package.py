"""``gyrostab.design``: every re-exported name resolves to its submodule's object, and the
metrics alone do not import python-control (names are loaded on first use)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import gyrostab.design as design


def test_every_name_is_its_submodules_object_also_after_the_submodules_loaded():
    for name, module in design._MODULE_OF.items():
        sub = importlib.import_module(f"gyrostab.design.{module}")
        assert getattr(design, name) is getattr(sub, name), name
    # linear_plant and free_decay are a module and a function: the package gives the function
    assert callable(design.linear_plant) and callable(design.free_decay)
    assert sorted(design.__all__) == sorted(design._MODULE_OF)


def test_importing_the_metrics_does_not_import_python_control():
    code = ("import sys, gyrostab.design.metrics; "
            "print('control' in sys.modules, 'matplotlib' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.split() == ["False", "False"]
