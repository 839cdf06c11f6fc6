"""The pass-through benchmark fixture (bench/passthrough) mirrors our system's wiring.

The fixture is the floor our speed goals are measured against, so it must have exactly our
FMUs' inputs and outputs, our 14 connections, our instance names and our step annotations;
and it must load and step in a host (here our master, through the C shim).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from cosim.ssp.reader import load_system

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.fmu


@pytest.fixture(scope="module")
def passthrough_ssp(tmp_path_factory) -> Path:
    spec = importlib.util.spec_from_file_location(
        "passthrough_build", ROOT / "bench" / "passthrough" / "build.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.build(tmp_path_factory.mktemp("passthrough"), verbose=False)


def _signals(system) -> dict[str, dict[str, tuple[str, str]]]:
    return {
        name: {
            v.name: (v.causality, v.type)
            for v in comp.variables.values()
            if v.causality in ("input", "output")
        }
        for name, comp in system.components.items()
    }


def test_same_signals_connections_and_annotations(passthrough_ssp, built_dir):
    ours = load_system(built_dir / "GyroStabilizer.ssp")
    floor = load_system(passthrough_ssp)
    assert list(floor.components) == list(ours.components)
    assert _signals(floor) == _signals(ours)
    assert set(floor.connections) == set(ours.connections)
    assert len(floor.connections) == 16
    assert floor.base_step_size == ours.base_step_size
    for name, comp in ours.components.items():
        assert floor.components[name].step_size_hint == comp.step_size_hint
        assert floor.components[name].model_identifier == "Pass" + comp.model_identifier


def test_steps_in_the_master(passthrough_ssp):
    import cosim

    result = cosim.simulate(passthrough_ssp, parameter_set="default", stop_time=0.01)
    assert len(result.time) == 11
    np.testing.assert_array_equal(result["ship.roll"], 0.0)  # do_step changes nothing


def test_with_parameters_declares_all_our_variables(tmp_path, built_dir):
    spec = importlib.util.spec_from_file_location(
        "passthrough_build_params", ROOT / "bench" / "passthrough" / "build.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    floor = load_system(module.build(tmp_path, verbose=False, with_parameters=True))
    ours = load_system(built_dir / "GyroStabilizer.ssp")
    for name, comp in ours.components.items():
        mine = {v.name: (v.causality, v.type) for v in comp.variables.values()}
        theirs = {v.name: (v.causality, v.type) for v in floor.components[name].variables.values()}
        assert theirs == mine, name
