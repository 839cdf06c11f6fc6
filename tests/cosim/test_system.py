"""SSP loading and validation: hand-written SSDs around the Plant/PD test FMUs."""

from __future__ import annotations

import pytest
from ssp_helpers import SSD_HEAD, ssv, write_ssp_dir, zip_dir

from cosim import SystemValidationError, load_system


def check_plant_pd(system):
    assert system.name == "PlantPD"
    assert list(system.components) == ["plant", "pd"]
    assert system.base_step_size == 0.001
    assert system.default_experiment.start_time == 0.0
    assert system.default_experiment.stop_time == 2.0
    assert system.components["pd"].step_size_hint == 0.01
    assert system.components["plant"].step_size_hint is None
    lt = [c for c in system.connections if c.target == "plant.F"]
    assert len(lt) == 1 and (lt[0].factor, lt[0].offset) == (0.5, 1.0)
    assert all(c.is_identity for c in system.connections if c.target != "plant.F")
    # value references resolved by name from the modelDescription
    plant = system.components["plant"]
    assert plant.variables["x"].causality == "output"
    assert plant.variables["x0"].variability == "fixed"
    assert plant.can_get_and_set_state


def test_load_unpacked_directory(plant_pd_dir):
    system = load_system(plant_pd_dir)
    check_plant_pd(system)
    assert system.parameter_set_names == ("initialValues", "stiff")
    # default set "" = the first set of each component (libcosim)
    assert system.parameter_values() == {"plant": {"k": 20.0, "x0": 0.5},
                                         "pd": {"kp": 8.0, "kd": 3.0}}
    assert system.parameter_values("stiff") == {"plant": {"k": 80.0}, "pd": {"kp": 40.0}}
    with pytest.raises(KeyError, match="no parameter set 'rough'.*'initialValues', 'stiff'"):
        system.parameter_values("rough")
    # the same selection with the SSP types kept
    typed = system.parameter_set("stiff")
    assert [(pv.name, pv.type, pv.value) for pv in typed["pd"].values] == [("kp", "Real", 40.0)]
    with pytest.raises(KeyError, match="no parameter set 'rough'"):
        system.parameter_set("rough")


def test_load_archive_and_ssd_file(plant_pd_dir, tmp_path):
    check_plant_pd(load_system(zip_dir(plant_pd_dir, tmp_path / "PlantPD.ssp")))
    check_plant_pd(load_system(plant_pd_dir / "SystemStructure.ssd"))


def test_prefixes_do_not_matter(plant_pd_dir):
    ssd = plant_pd_dir / "SystemStructure.ssd"
    text = ssd.read_text().replace("ssd:", "d:").replace("xmlns:ssd=", "xmlns:d=")
    ssd.write_text(text)
    check_plant_pd(load_system(plant_pd_dir))


BROKEN = SSD_HEAD + """  <ssd:System name="Root">
    <ssd:Elements>
      <ssd:Component name="plant" source="resources/Plant.fmu">
        <ssd:Connectors>
          <ssd:Connector name="F" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="nothing" kind="input"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="resources/missing.ssv"/>
          <ssd:ParameterBinding source="resources/bad.ssv"/>
        </ssd:ParameterBindings>
        <ssd:Annotations><ssc:Annotation type="com.opensimulationplatform">
          <osp:StepSizeHint value="-1"/></ssc:Annotation></ssd:Annotations>
      </ssd:Component>
      <ssd:Component name="pd" source="resources/PD.fmu"/>
      <ssd:Component name="ghost" source="resources/Ghost.fmu"/>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="plant" startConnector="x" endElement="pd" endConnector="x"/>
      <ssd:Connection startElement="pd" startConnector="F" endElement="pd" endConnector="x"/>
      <ssd:Connection startElement="plant" startConnector="x" endElement="plant" endConnector="v"/>
      <ssd:Connection startElement="pd" startConnector="F" endElement="plant" endConnector="k"/>
      <ssd:Connection startElement="pd" startConnector="xref" endElement="plant" endConnector="F"/>
      <ssd:Connection startElement="nobody" startConnector="y" endElement="pd" endConnector="v"/>
      <ssd:Connection startElement="plant" startConnector="vv" endElement="pd" endConnector="v"/>
    </ssd:Connections>
  </ssd:System>
</ssd:SystemStructureDescription>
"""


def test_malformed_system_reports_every_problem_at_once(tmp_path, test_fmus):
    bad_ssv = ssv("initialValues", k=1.0, nope=2.0, x=3.0).replace(
        '<ssv:Real value="1.0"/>', '<ssv:Boolean value="true"/>')
    root = write_ssp_dir(tmp_path / "broken", test_fmus, BROKEN, {"resources/bad.ssv": bad_ssv})
    with pytest.raises(SystemValidationError) as info:
        load_system(root)
    problems = info.value.problems
    text = "\n".join(problems)
    expected = [
        "component 'ghost': FMU file 'resources/Ghost.fmu' not found",
        "component 'plant': parameter file 'resources/missing.ssv' not found",
        "component 'plant': osp:StepSizeHint value=-1.0 must be > 0",
        "connector 'F': declared kind 'output' but the FMU variable has causality 'input'",
        "connector 'nothing': the FMU has no variable 'nothing'",
        "parameter 'k': value of type Boolean for a Real variable",
        "parameter 'nope': the FMU has no variable 'nope'",
        "parameter 'x': causality 'output' cannot be set",
        "connection pd.F -> pd.x: input pd.x is already fed by plant.x",
        "connection plant.x -> plant.v: end plant.v has causality 'output' (must be input)",
        "connection pd.F -> plant.k: end plant.k has causality 'parameter' (must be input)",
        "connection pd.xref -> plant.F: start pd.xref has causality 'input' (must be output)",
        "connection nobody.y -> pd.v: unknown start component 'nobody'",
        "connection plant.vv -> pd.v: component 'plant' has no variable 'vv'",
    ]
    for e in expected:
        assert e in text, f"missing problem: {e}\n--- got:\n{text}"
    assert len(problems) == len(expected) + 1  # + the second feed of pd.v (by plant.vv)
    assert str(info.value).startswith(f"{len(problems)} problem(s) in system")


def test_not_an_ssp(tmp_path):
    p = tmp_path / "x.txt"
    p.write_text("hello")
    with pytest.raises(SystemValidationError, match="neither an .ssp archive"):
        load_system(p)
    with pytest.raises(SystemValidationError, match="does not exist"):
        load_system(tmp_path / "none.ssp")
    (tmp_path / "d").mkdir()
    with pytest.raises(SystemValidationError, match="no SystemStructure.ssd"):
        load_system(tmp_path / "d")
    bad = tmp_path / "bad.ssd"
    bad.write_text("<ssd:Sys")
    with pytest.raises(SystemValidationError, match="not valid XML"):
        load_system(bad)


def test_nested_systems_are_reported(tmp_path, test_fmus):
    ssd = SSD_HEAD + """  <ssd:System name="Root"><ssd:Elements>
      <ssd:System name="sub"/>
    </ssd:Elements></ssd:System>
</ssd:SystemStructureDescription>"""
    root = write_ssp_dir(tmp_path / "n", test_fmus, ssd)
    with pytest.raises(SystemValidationError, match="nested ssd:System is not supported"):
        load_system(root)
