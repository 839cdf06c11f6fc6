"""``cosim.export`` without FMUs: SSD reading, OSP/scenario writers and their error messages.

Fast (no FMU is loaded): a hand-written two-component SSD in a temporary directory.
"""

from __future__ import annotations

import json
import zipfile

import pytest
from lxml import etree

from cosim.export import (
    CONTROLLER_OFF,
    Event,
    ExportError,
    _enable_events,
    ecos_csv_config,
    ecos_scenario,
    libcosim_scenario,
    osp_system_structure,
    read_system,
)

SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations" version="1.0" name="Mini">
  <ssd:System name="Mini"><ssd:Elements>
    <ssd:Component name="plant" source="resources/Plant.fmu">
      <ssd:Connectors><ssd:Connector name="F" kind="input"/>
        <ssd:Connector name="x" kind="output"/></ssd:Connectors>
      <ssd:ParameterBindings>
        <ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="default"><ssv:Parameters>
            <ssv:Parameter name="k"><ssv:Real value="20.0"/></ssv:Parameter>
          </ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>
        <ssd:ParameterBinding source="resources/alt.ssv"/>
      </ssd:ParameterBindings>
      <ssd:Annotations><ssc:Annotation type="com.opensimulationplatform">
        <osp:StepSizeHint value="0.01"/></ssc:Annotation></ssd:Annotations>
    </ssd:Component>
    <ssd:Component name="controller" source="resources/Controller.fmu">
      <ssd:Connectors><ssd:Connector name="x" kind="input"/>
        <ssd:Connector name="F" kind="output"/></ssd:Connectors>
      <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
        <ssv:ParameterSet version="1.0" name="default"><ssv:Parameters>
          <ssv:Parameter name="enable_time"><ssv:Real value="40.0"/></ssv:Parameter>
          <ssv:Parameter name="mode"><ssv:String value="lqr"/></ssv:Parameter>
          <ssv:Parameter name="on"><ssv:Boolean value="true"/></ssv:Parameter>
          <ssv:Parameter name="n"><ssv:Integer value="3"/></ssv:Parameter>
        </ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>
      </ssd:ParameterBindings>
    </ssd:Component>
  </ssd:Elements><ssd:Connections>
    <ssd:Connection startElement="plant" startConnector="x" endElement="controller"
        endConnector="x"/>
    <ssd:Connection startElement="controller" startConnector="F" endElement="plant"
        endConnector="F"><ssc:LinearTransformation factor="0.5" offset="1.0"/></ssd:Connection>
  </ssd:Connections></ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="60.0"><ssd:Annotations>
    <ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>
      <osp:FixedStepAlgorithm baseStepSize="0.001" numWorkerThreads="0"/></osp:Algorithm>
    </ssc:Annotation></ssd:Annotations></ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""
SSV = """<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    version="1.0" name="alt"><ssv:Parameters>
  <ssv:Parameter name="k"><ssv:Real value="30.0"/></ssv:Parameter>
</ssv:Parameters></ssv:ParameterSet>
"""


@pytest.fixture
def mini_ssp(tmp_path):
    path = tmp_path / "Mini.ssp"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("SystemStructure.ssd", SSD)
        archive.writestr("resources/alt.ssv", SSV)
    return path


def test_read_system(mini_ssp):
    system = read_system(mini_ssp)
    assert system.name == "Mini"
    assert [c.name for c in system.components] == ["plant", "controller"]
    plant = system.component("plant")
    assert plant.inputs == ("F",) and plant.outputs == ("x",)
    assert plant.step_size_hint == 0.01
    assert system.parameter_set_names() == ("default", "alt")
    assert [(p.name, p.value) for p in system.parameter_set("alt")["plant"]] == [("k", 30.0)]
    kinds = {p.name: (p.kind, p.value) for p in system.parameter_set("default")["controller"]}
    assert kinds == {"enable_time": ("real", 40.0), "mode": ("string", "lqr"),
                     "on": ("boolean", True), "n": ("integer", 3)}
    lt = system.connections[1]
    assert (lt.factor, lt.offset) == (0.5, 1.0)
    assert system.experiment.base_step_size == 0.001
    assert system.experiment.num_worker_threads == 0


def test_errors_name_what_is_wrong(mini_ssp, tmp_path):
    system = read_system(mini_ssp)
    with pytest.raises(ExportError, match="no parameter set 'nope'"):
        system.parameter_set("nope")
    with pytest.raises(ExportError, match="no component 'ship'"):
        system.component("ship")
    with pytest.raises(ExportError, match="no such SSP"):
        read_system(tmp_path / "missing.ssp")
    with pytest.raises(ExportError, match="has no plant.enable_time"):
        _enable_events(system, "default", "plant.enable_time", None)
    with pytest.raises(ExportError, match="enable time must be in"):
        _enable_events(system, "default", "controller.enable_time", -1.0)
    with pytest.raises(ExportError, match="Ecos scenarios only set values"):
        ecos_scenario([Event(1.0, "plant.F", "real", 0.0, action="reset")])


def test_osp_structure(mini_ssp):
    root = etree.fromstring(osp_system_structure(read_system(mini_ssp), parameter_set="alt"))
    ns = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    assert root.findtext("o:BaseStepSize", namespaces=ns) == "0.001"
    assert root.findtext("o:EndTime", namespaces=ns) == "60.0"
    plant = root.find("o:Simulators/o:Simulator[@name='plant']", ns)
    assert plant.get("source") == "fmus/Plant.fmu" and plant.get("stepSize") == "0.01"
    assert plant.find("o:InitialValues/o:InitialValue/o:Real", ns).get("value") == "30.0"
    # the transformed connection goes through a LinearTransformation function
    function = root.find("o:Functions/o:LinearTransformation", ns)
    assert (function.get("factor"), function.get("offset")) == ("0.5", "1.0")
    assert len(root.findall("o:Connections/o:SignalConnection", ns)) == 2
    assert len(root.findall("o:Connections/o:VariableConnection", ns)) == 1


def test_enable_event_files(mini_ssp):
    events = _enable_events(read_system(mini_ssp), "default", "controller.enable_time", 5.0)
    assert [(e.time, e.value) for e in events] == [(0.0, CONTROLLER_OFF), (5.0, 5.0)]
    ecos = etree.fromstring(ecos_scenario(events))
    assert [a.get("t") for a in ecos] == ["0.0", "5.0"]
    assert all(float(a.get("eps")) < 1e-3 for a in ecos)  # far below a 1 ms step
    scenario = json.loads(libcosim_scenario(events, end=100.0))
    assert scenario["end"] == 100.0
    assert scenario["events"][1] == {"time": 5.0, "model": "controller",
                                     "variable": "enable_time", "action": "override",
                                     "value": 5.0}
    csv = etree.fromstring(ecos_csv_config(["ship.roll", "ship.roll_rate", "motor.precession"]))
    names = [(c.get("name"), [v.get("name") for v in c]) for c in csv[0]]
    assert names == [("ship", ["roll", "roll_rate"]), ("motor", ["precession"])]
