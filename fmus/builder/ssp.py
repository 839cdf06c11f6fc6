"""``GyroStabilizer.ssp``: the SSD (SSP 1.0, literal ``ssd:``/``ssc:``/``ssv:`` prefixes).

The six components named after their blocks with all connectors (inputs, outputs,
parameters), the connections of :data:`gyrostab.wiring.CONNECTIONS`, one named parameter set
per thesis case of :func:`gyrostab.parameters.thesis_case_names` (default first; values from
``thesis_case(name).params``), the OSP fixed-step algorithm annotation and ``osp:StepSizeHint``
on components sampled slower than the base step.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .model_description import format_value
from .settings import BASE_STEP, FMUS, STOP_TIME, slave_class
from .unit_definitions import unit_element, unit_exponents

__all__ = ["SSD_NS", "SSC_NS", "SSV_NS", "OSP_NS", "ssd_root", "add_component", "sample_period",
           "add_step_size_hint", "add_connections", "add_default_experiment", "ssd_document",
           "write_ssp"]

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"


def sample_period(block_name: str, record) -> float | None:
    """Sample period [s] of block ``block_name`` with parameters ``record``; None if continuous."""
    import gyrostab

    block = gyrostab.block_descriptor(block_name)
    period = getattr(block, "sample_period", None)
    return float(period(record)) if period is not None else None


def ssd_root(name: str, generation_tool: str) -> ET.Element:
    """The ``ssd:SystemStructureDescription`` element (SSP 1.0) declaring our four prefixes."""
    return ET.Element(
        "ssd:SystemStructureDescription",
        {
            "xmlns:ssc": SSC_NS,
            "xmlns:ssd": SSD_NS,
            "xmlns:ssv": SSV_NS,
            "xmlns:osp": OSP_NS,
            "version": "1.0",
            "name": name,
            "generationTool": generation_tool,
        },
    )


def add_component(elements: ET.Element, name: str, fmu_file: Path) -> ET.Element:
    """An FMU ``ssd:Component`` named ``name`` whose source is ``resources/<fmu file name>``."""
    return ET.SubElement(
        elements,
        "ssd:Component",
        {
            "name": name,
            "type": "application/x-fmu-sharedlibrary",
            "source": f"resources/{fmu_file.name}",
        },
    )


def add_step_size_hint(component: ET.Element, period: float | None,
                       base_step: float = BASE_STEP) -> None:
    """OSP ``StepSizeHint`` annotation for a block sampled slower than ``base_step`` [s]."""
    if period is not None and period > base_step * (1 + 1e-9):
        annotations = ET.SubElement(component, "ssd:Annotations")
        annotation = ET.SubElement(
            annotations, "ssc:Annotation", {"type": "com.opensimulationplatform"}
        )
        ET.SubElement(annotation, "osp:StepSizeHint", {"value": repr(period)})


def add_connections(system: ET.Element) -> None:
    """``ssd:Connections`` of :data:`gyrostab.wiring.CONNECTIONS` under ``system``."""
    from gyrostab import wiring

    connections = ET.SubElement(system, "ssd:Connections")
    for start_element, start_connector, end_element, end_connector in wiring.CONNECTIONS:
        ET.SubElement(
            connections,
            "ssd:Connection",
            {
                "startElement": start_element,
                "startConnector": start_connector,
                "endElement": end_element,
                "endConnector": end_connector,
            },
        )


def add_default_experiment(root: ET.Element, base_step: float = BASE_STEP) -> None:
    """``ssd:DefaultExperiment`` 0 to :data:`STOP_TIME` [s] with the OSP fixed-step algorithm
    annotation of step ``base_step`` [s], under the SSD's ``root``."""
    experiment = ET.SubElement(
        root, "ssd:DefaultExperiment", {"startTime": "0", "stopTime": f"{STOP_TIME:g}"}
    )
    annotations = ET.SubElement(experiment, "ssd:Annotations")
    annotation = ET.SubElement(
        annotations, "ssc:Annotation", {"type": "com.opensimulationplatform"}
    )
    algorithm = ET.SubElement(annotation, "osp:Algorithm")
    ET.SubElement(
        algorithm,
        "osp:FixedStepAlgorithm",
        {"baseStepSize": f"{base_step:g}", "numWorkerThreads": "0"},
    )


def ssd_document(fmu_files: dict[str, Path], *, base_step: float = BASE_STEP) -> bytes:
    """The ``SystemStructure.ssd`` text (SSP 1.0, literal ssd/ssc/ssv/osp prefixes).

    Parameters
    ----------
    fmu_files : dict
        FMU path by model name (``"Ship"`` -> ``build/Ship.fmu``); the SSD refers to them as
        ``resources/<Name>.fmu``.
    base_step : float
        Co-simulation base step [s] (``osp:FixedStepAlgorithm``; step-size hints above it).
    """
    from gyrostab import parameters

    scenario_names = list(parameters.thesis_case_names())
    scenarios = {n: parameters.thesis_case(n) for n in scenario_names}
    root = ssd_root("GyroStabilizer", "gyrostab build_fmus.py")
    system = ET.SubElement(
        root,
        "ssd:System",
        {
            "name": "GyroStabilizer",
            "description": "Ship roll + single-gimbal gyrostabilizer rig (Simulink model, "
            "thesis Fig 4.5)",
        },
    )
    elements = ET.SubElement(system, "ssd:Elements")
    units: set[str] = set()
    for model, block_name in FMUS:
        slave = slave_class(model)(instance_name=block_name)
        component = add_component(elements, block_name, fmu_files[model])
        connectors = ET.SubElement(component, "ssd:Connectors")
        for v in slave.variable_info:
            if v.causality not in ("parameter", "input", "output"):
                continue
            connector = ET.SubElement(
                connectors, "ssd:Connector", {"name": v.name, "kind": v.causality}
            )
            type_attributes = {}
            # SSP units need integer SI exponents: units such as rad/s/Hz0.5 (a noise
            # density) are left off the connector (the FMU still declares them).
            if v.kind == "real" and v.unit and unit_exponents(v.unit) is not None:
                type_attributes["unit"] = v.unit
                units.add(v.unit)
            ET.SubElement(connector, f"ssc:{v.kind.capitalize()}", type_attributes)
        bindings = ET.SubElement(component, "ssd:ParameterBindings")
        kinds = {v.name: v.kind for v in slave.variable_info if v.causality == "parameter"}
        for set_name in scenario_names:
            record = getattr(scenarios[set_name].params, block_name)
            binding = ET.SubElement(bindings, "ssd:ParameterBinding")
            values = ET.SubElement(binding, "ssd:ParameterValues")
            pset = ET.SubElement(values, "ssv:ParameterSet", {"version": "1.0", "name": set_name})
            plist = ET.SubElement(pset, "ssv:Parameters")
            for name, value in record.to_dict().items():
                kind = kinds[name]
                parameter = ET.SubElement(plist, "ssv:Parameter", {"name": name})
                ET.SubElement(
                    parameter, f"ssv:{kind.capitalize()}", {"value": format_value(kind, value)}
                )
        default_record = getattr(scenarios[scenario_names[0]].params, block_name)
        add_step_size_hint(component, sample_period(block_name, default_record), base_step)
    add_connections(system)
    unit_list = ET.SubElement(root, "ssd:Units")
    for unit in sorted(units):
        unit_list.append(unit_element("ssc:Unit", unit, ssc=True))
    add_default_experiment(root, base_step)
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def write_ssp(out: Path, fmu_files: dict[str, Path]) -> Path:
    """Write ``out/GyroStabilizer.ssp``: ``SystemStructure.ssd`` + ``resources/<Name>.fmu``."""
    target = out / "GyroStabilizer.ssp"
    tmp = target.with_suffix(".ssp.tmp")
    ssd = ssd_document(fmu_files)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ssd)
        for path in fmu_files.values():
            zf.write(path, f"resources/{path.name}")
    tmp.replace(target)
    return target
