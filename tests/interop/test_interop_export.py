"""``cosim.ssp.export``: the files written for other tools load and run in those tools.

* ``OspSystemStructure.xml`` is validated by libcosim itself (it checks every OSP structure
  against its built-in ``OspSystemStructure.xsd`` and refuses invalid ones; a mutated copy
  proves that) and runs to the same trajectories as the SSP.
* The controller-enable scenario (libcosim JSON, Ecos XML) switches the controller on at the
  requested time: same trajectories as a run whose parameter set has that enable time.
"""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from interop_config import CSV_ROUNDING_TOL, SAME_SEMANTICS_TOL
from lxml import etree

from cosim.ssp.export import (
    CONTROLLER_OFF,
    ECOS_SCENARIO_NS,
    ExportError,
    export,
)
from cosim.ssp.reader import load_system

pytestmark = [pytest.mark.interop, pytest.mark.fmu]

SIGNALS = ("ship.roll", "motor.precession")


def _max_diff(a: dict, b: dict) -> float:
    worst = 0.0
    for name in SIGNALS:
        both = ~(np.isnan(a[name]) | np.isnan(b[name]))
        assert both.sum() >= 0.99 * len(a[name])
        worst = max(worst, float(np.max(np.abs(a[name][both] - b[name][both]))))
    return worst


@pytest.fixture(scope="module")
def exported(ssp_path, tmp_path_factory):
    """Export of ``pvpi_1000`` with the controller enabled at 2 s (the set says 40 s)."""
    return export(ssp_path, tmp_path_factory.mktemp("export"), parameter_set="pvpi_1000",
                  enable_time=2.0)


def test_export_writes_every_file(ssp_path, exported):
    assert exported["ssp"].read_bytes() == ssp_path.read_bytes()
    system = load_system(ssp_path)
    with zipfile.ZipFile(ssp_path) as archive:
        for comp in system.components.values():
            fmu = exported["fmus"] / comp.source.rsplit("/", 1)[-1]
            assert fmu.read_bytes() == archive.read(comp.source), fmu
    readme = exported["readme"].read_text()
    assert "ecos simulate" in readme and "from_osp_config_file" in readme
    osp = etree.parse(str(exported["osp"])).getroot()
    names = [s.get("name") for s in osp.iter("{*}Simulator")]
    assert names == list(system.components)
    # every connection of the SSD is in the OSP structure
    assert len(list(osp.iter("{*}VariableConnection"))) == len(system.connections)
    initial = {(s.get("name"), iv.get("variable")): iv[0].get("value")
               for s in osp.iter("{*}Simulator") for iv in s.iter("{*}InitialValue")}
    assert initial[("controller", "mode")] == "pvpi"


def test_scenario_files_hold_the_enable_event(exported):
    ecos = etree.parse(str(exported["ecos_scenario"])).getroot()
    actions = [(float(a.get("t")), v.get("id"), float(v[0].get("value")))
               for a in ecos.iter(f"{{{ECOS_SCENARIO_NS}}}action") for v in a]
    assert actions == [(0.0, "controller::enable_time", CONTROLLER_OFF),
                       (2.0, "controller::enable_time", 2.0)]
    events = json.loads(exported["libcosim_scenario"].read_text())
    assert [(e["time"], e["model"], e["variable"], e["action"], e["value"])
            for e in events["events"]] == [
        (0.0, "controller", "enable_time", "override", CONTROLLER_OFF),
        (2.0, "controller", "enable_time", "override", 2.0)]
    assert events["end"] > 1e5  # libcosim reverts overrides once "end" has passed


def test_export_rejects_unknown_set(ssp_path, tmp_path):
    with pytest.raises(ExportError, match="no parameter set 'nope'"):
        export(ssp_path, tmp_path, parameter_set="nope")


def test_osp_structure_validates_and_runs_in_libcosim(runs, exported, tmp_path):
    """libcosim validates the XML against its XSD and runs it like the SSP (2 s, thread pool)."""
    stop = 2.0
    from_osp = runs.get("libcosim_osp", "pvpi_1000", stop_time=stop, osp=str(exported["osp"]))
    assert from_osp["returncode"] == 0, from_osp["stderr"]
    from_ssp = runs.get("libcosim", "pvpi_1000", stop_time=stop)
    assert from_ssp["returncode"] == 0, from_ssp["stderr"]
    assert _max_diff(from_osp, from_ssp) <= SAME_SEMANTICS_TOL
    # Negative control: the same file with an element the schema does not allow is refused,
    # so loading it above really was a schema validation.
    bad_dir = tmp_path / "bad"
    (bad_dir / "fmus").mkdir(parents=True)
    for fmu in exported["fmus"].iterdir():
        (bad_dir / "fmus" / fmu.name).symlink_to(fmu)
    text = exported["osp"].read_text().replace("<Algorithm>", "<Bogus/><Algorithm>")
    (bad_dir / "OspSystemStructure.xml").write_text(text)
    refused = runs.get("libcosim_osp", "pvpi_1000", stop_time=stop,
                       osp=str(bad_dir / "OspSystemStructure.xml"))
    assert refused["returncode"] != 0
    assert "Validation" in refused["stderr"] and "Bogus" in refused["stderr"]


def test_enable_scenarios_equal_a_set_with_that_enable_time(runs, exported, ecos_engine):
    """libcosim + JSON and ecos CLI + XML switch the controller on at 2 s, like enable_time=2."""
    stop = 6.0
    reference = runs.get("libcosim", "pvpi_1000", stop_time=stop,
                         overrides={"controller.enable_time": 2.0})
    baseline = runs.get("libcosim", "pvpi_1000", stop_time=stop)
    with_json = runs.get("libcosim", "pvpi_1000", stop_time=stop,
                         scenario=str(exported["libcosim_scenario"]))
    with_xml = runs.get("ecos_cli", "pvpi_1000", stop_time=stop,
                        scenario=str(exported["ecos_scenario"]))
    for run in (reference, baseline, with_json):
        assert run["returncode"] == 0, run["stderr"]
    # The event matters: enabling at 2 s instead of 40 s changes the precession by far more
    # than the tolerances below (1e-4 rad is 100x the CSV rounding).
    assert _max_diff(reference, baseline) > 1e-4
    assert _max_diff(with_json, reference) <= SAME_SEMANTICS_TOL
    if with_xml.get("meta", {}).get("returncode") in (-11, 139):
        pytest.xfail("ecos CLI segfaults without LD_PRELOAD (no FMU shim in this build)")
    assert with_xml["meta"]["returncode"] == 0, with_xml["meta"]["stderr"]
    assert _max_diff(with_xml, reference) <= CSV_ROUNDING_TOL
