"""``cosim.ssp.export`` without FMUs: OSP/scenario writers and their error messages.

Fast (no FMU is loaded): a hand-built two-component :class:`cosim.ssp.system.System` (the objects
:func:`cosim.ssp.load_system` returns are pure data; reading SSPs is tested in
``tests/cosim/test_system.py``).
"""

from __future__ import annotations

import json

import pytest
from lxml import etree

from cosim.ssp.export import (
    CONTROLLER_OFF,
    EngineEvent,
    ExportError,
    _enable_events,
    ecos_csv_config,
    ecos_scenario,
    export,
    libcosim_scenario,
    osp_system_structure,
)
from cosim.ssp.system import (
    Component,
    Connection,
    DefaultExperiment,
    ParameterSet,
    ParameterValue,
    System,
    SystemValidationError,
)


@pytest.fixture
def mini() -> System:
    """Plant and controller, two sets (``alt`` only on the plant), one transformed connection."""
    plant = Component(
        name="plant", source="resources/Plant.fmu", fmu_path=None, step_size_hint=0.01,
        parameter_sets=(ParameterSet("default", (ParameterValue("k", "Real", 20.0),)),
                        ParameterSet("alt", (ParameterValue("k", "Real", 30.0),),
                                     "resources/alt.ssv")))
    controller = Component(
        name="controller", source="resources/Controller.fmu", fmu_path=None,
        parameter_sets=(ParameterSet("default", (
            ParameterValue("enable_time", "Real", 40.0), ParameterValue("mode", "String", "lqr"),
            ParameterValue("on", "Boolean", True), ParameterValue("n", "Integer", 3))),))
    return System(
        name="Mini", source=None, components={"plant": plant, "controller": controller},
        connections=(Connection("plant", "x", "controller", "x"),
                     Connection("controller", "F", "plant", "F", factor=0.5, offset=1.0)),
        default_experiment=DefaultExperiment(0.0, 60.0), base_step_size=0.001)


def test_errors_name_what_is_wrong(mini, tmp_path):
    with pytest.raises(ExportError, match="no parameter set 'nope'"):
        osp_system_structure(mini, parameter_set="nope")
    with pytest.raises(SystemValidationError, match="does not exist"):
        export(tmp_path / "missing.ssp", tmp_path / "out")
    with pytest.raises(ExportError, match="has no plant.enable_time"):
        _enable_events(mini, "default", "plant.enable_time", None)
    with pytest.raises(ExportError, match="controller.mode is String, expected a real"):
        _enable_events(mini, "default", "controller.mode", None)
    with pytest.raises(ExportError, match="enable time must be in"):
        _enable_events(mini, "default", "controller.enable_time", -1.0)
    with pytest.raises(ExportError, match="Ecos scenarios only set values"):
        ecos_scenario([EngineEvent(1.0, "plant.F", "real", 0.0, action="reset")])


def test_osp_structure(mini):
    root = etree.fromstring(osp_system_structure(mini, parameter_set="alt"))
    ns = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    assert root.findtext("o:BaseStepSize", namespaces=ns) == "0.001"
    assert root.findtext("o:EndTime", namespaces=ns) == "60.0"
    plant = root.find("o:Simulators/o:Simulator[@name='plant']", ns)
    assert plant.get("source") == "fmus/Plant.fmu" and plant.get("stepSize") == "0.01"
    assert plant.find("o:InitialValues/o:InitialValue/o:Real", ns).get("value") == "30.0"
    # the controller has no set "alt": no initial values
    assert root.find("o:Simulators/o:Simulator[@name='controller']/o:InitialValues", ns) is None
    # the transformed connection goes through a LinearTransformation function
    function = root.find("o:Functions/o:LinearTransformation", ns)
    assert (function.get("factor"), function.get("offset")) == ("0.5", "1.0")
    assert len(root.findall("o:Connections/o:SignalConnection", ns)) == 2
    assert len(root.findall("o:Connections/o:VariableConnection", ns)) == 1


def test_osp_initial_value_types(mini):
    root = etree.fromstring(osp_system_structure(mini, parameter_set="default"))
    ns = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    controller = root.find("o:Simulators/o:Simulator[@name='controller']", ns)
    values = {iv.get("variable"): (etree.QName(iv[0]).localname, iv[0].get("value"))
              for iv in controller.iterfind("o:InitialValues/o:InitialValue", ns)}
    assert values == {"enable_time": ("Real", "40.0"), "mode": ("String", "lqr"),
                      "on": ("Boolean", "true"), "n": ("Integer", "3")}


def test_enable_event_files(mini):
    events = _enable_events(mini, "default", "controller.enable_time", 5.0)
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
