"""Fixtures of the master tests: small pythonfmu FMUs and hand-written SSP systems.

``test_fmus`` builds ``Plant.fmu`` and ``PD.fmu`` from ``tests/cosim/slaves/`` once per session
(pythonfmu, ``canGetAndSetFMUstate=true``); ``plant_pd_dir`` writes an unpacked SSP around
them whose SSD exercises an external ``.ssv``, inline bindings, two named parameter sets, a
``ssc:LinearTransformation`` and the OSP annotations.
"""

from __future__ import annotations

import pathlib

import pytest
from ssp_helpers import PLANT_PD_SSD, SLAVES, ssv, write_ssp_dir


@pytest.fixture(scope="session")
def test_fmus(tmp_path_factory) -> pathlib.Path:
    """Directory with Plant.fmu and PD.fmu built by pythonfmu."""
    from pythonfmu.builder import FmuBuilder

    out = tmp_path_factory.mktemp("fmus")
    for name in ("Plant", "PD"):
        FmuBuilder.build_FMU(SLAVES / f"{name}.py", dest=out, canGetAndSetFMUstate="true",
                             needsExecutionTool="false")
    return out


@pytest.fixture
def plant_pd_dir(tmp_path, test_fmus) -> pathlib.Path:
    """Unpacked PlantPD SSP (k=20, x0=0.5 from plant.ssv; kp=8, kd=3 inline)."""
    return write_ssp_dir(tmp_path / "PlantPD", test_fmus, PLANT_PD_SSD, {
        "resources/plant.ssv": ssv("initialValues", k=20.0, x0=0.5),
        "resources/plant_stiff.ssv": ssv("stiff", k=80.0),
    })
