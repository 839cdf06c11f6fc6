"""``modelDescription.xml`` of one FMU, written from its adapter's variable list.

``<UnitDefinitions>`` for every unit, ``unit=`` on every Real, descriptions, parameter ranges,
``<DefaultExperiment>``, and a ``<ModelStructure>`` whose ``<Outputs>`` list as
``dependencies`` only the inputs with direct feedthrough (probed from the block's ``outputs``
over all of its named parameter sets, :func:`gyrostab_slave.feedthrough_matrix`) and whose
``<InitialUnknowns>`` add the parameters.
"""

from __future__ import annotations

import time
import warnings
from typing import Any
from xml.etree import ElementTree as ET

from .settings import BASE_STEP, START_TIME, STOP_TIME
from .unit_definitions import unit_element

__all__ = ["format_value", "output_dependencies", "model_description"]


def format_value(kind: str, value: Any) -> str:
    """``value`` as the XML attribute text of an FMI/SSV variable of type ``kind``."""
    if kind == "real":
        return repr(float(value))
    if kind == "integer":
        return str(int(value))
    if kind == "boolean":
        return "true" if value else "false"
    return str(value)


def _package_version() -> str:
    import gyrostab

    return gyrostab.__version__



def output_dependencies(slave: Any) -> dict[str, list[str]]:
    """Inputs each output depends on directly, probed over all named parameter sets."""
    from gyrostab_slave import feedthrough_matrix

    from gyrostab import parameters

    block = slave.block
    if type(block).__name__ != "ContinuousBlock":  # sampled or source: no direct feedthrough
        return {out: [] for out in slave.output_names}
    depends = None
    records = [slave.default_params()]
    try:
        sets = parameters.available_sets(block.name)
    except Exception:  # noqa: BLE001 - stand-in blocks have no data files
        sets = ()
    for set_name in sets:
        try:
            records.append(parameters.load(block.name, set_name))
        except Exception as error:  # noqa: BLE001 - report, keep building
            warnings.warn(f"{block.name}: set {set_name!r} does not load: {error}", stacklevel=2)
    for record in records:
        matrix = feedthrough_matrix(block, record)
        depends = matrix if depends is None else depends | matrix
    assert depends is not None, f"{block.name}: no parameter set loads"
    return {
        out: [inp for j, inp in enumerate(slave.input_names) if depends[i, j]]
        for i, out in enumerate(slave.output_names)
    }


def model_description(slave: Any, guid: str, cosim_attributes: dict[str, str]) -> bytes:
    """The complete ``modelDescription.xml`` of one slave.

    Parameters
    ----------
    slave : GyrostabSlave
        An instance (its ``variable_info`` gives names, value references, units, ...).
    guid : str
        The GUID pythonfmu generated (kept so the FMU stays self-consistent).
    cosim_attributes : dict
        Attributes of the ``<CoSimulation>`` element.

    Returns
    -------
    bytes
        UTF-8 XML.
    """
    variables = slave.variable_info
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": type(slave).__name__,
            "guid": guid,
            "description": slave.description or "",
            "author": "gyrostab",
            "version": _package_version(),
            "license": "MIT",
            "generationTool": "gyrostab build_fmus.py (pythonfmu 0.7.0)",
            "generationDateAndTime": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "variableNamingConvention": "structured",
            "numberOfEventIndicators": "0",
        },
    )
    ET.SubElement(root, "CoSimulation", cosim_attributes)
    units = sorted({v.unit for v in variables if v.kind == "real" and v.unit is not None} | {"1"})
    unit_defs = ET.SubElement(root, "UnitDefinitions")
    for unit in units:
        if unit:
            unit_defs.append(unit_element("Unit", unit))
    categories = ET.SubElement(root, "LogCategories")
    for category, text in slave.log_categories.items():
        ET.SubElement(categories, "Category", {"name": category, "description": text})
    ET.SubElement(
        root,
        "DefaultExperiment",
        {"startTime": repr(START_TIME), "stopTime": repr(STOP_TIME), "stepSize": repr(BASE_STEP)},
    )
    model_variables = ET.SubElement(root, "ModelVariables")
    for v in variables:
        attributes = {
            "name": v.name,
            "valueReference": str(v.value_reference),
            "description": v.description or v.name,
            "causality": v.causality,
            "variability": v.variability,
        }
        if v.causality in ("output", "local"):
            attributes["initial"] = "calculated"
        element = ET.SubElement(model_variables, "ScalarVariable", attributes)
        type_attributes: dict[str, str] = {}
        if v.kind == "real":
            type_attributes["unit"] = v.unit or "1"
        if v.kind in ("real", "integer"):
            if v.minimum is not None:
                type_attributes["min"] = format_value(v.kind, v.minimum)
            if v.maximum is not None:
                type_attributes["max"] = format_value(v.kind, v.maximum)
        if v.start is not None:
            type_attributes["start"] = format_value(v.kind, v.start)
        ET.SubElement(element, v.kind.capitalize(), type_attributes)
    structure = ET.SubElement(root, "ModelStructure")
    index = {v.name: i + 1 for i, v in enumerate(variables)}
    depends = output_dependencies(slave)
    parameters = [index[v.name] for v in variables if v.causality == "parameter"]
    outputs = ET.SubElement(structure, "Outputs")
    initial = ET.SubElement(structure, "InitialUnknowns")
    for name in slave.output_names:
        inputs = sorted(index[n] for n in depends[name])
        ET.SubElement(
            outputs,
            "Unknown",
            {"index": str(index[name]), "dependencies": " ".join(map(str, inputs))},
        )
        ET.SubElement(
            initial,
            "Unknown",
            {
                "index": str(index[name]),
                "dependencies": " ".join(map(str, sorted(inputs + parameters))),
            },
        )
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)
