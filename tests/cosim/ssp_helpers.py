"""SSP-writing helpers of the master tests (own module name: several test directories have
a ``conftest.py``, so ``from conftest import ...`` is ambiguous)."""

from __future__ import annotations

import pathlib
import shutil
import zipfile

SLAVES = pathlib.Path(__file__).parent / "slaves"

SSD_HEAD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"
    version="1.0" name="PlantPD">
"""

PLANT_PD_SSD = SSD_HEAD + """  <ssd:System name="Root">
    <ssd:Elements>
      <ssd:Component name="plant" type="application/x-fmu-sharedlibrary"
                     source="resources/Plant.fmu">
        <ssd:Connectors>
          <ssd:Connector name="F" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="x" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="resources/plant.ssv"/>
          <ssd:ParameterBinding source="resources/plant_stiff.ssv"/>
        </ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="pd" type="application/x-fmu-sharedlibrary" source="resources/PD.fmu">
        <ssd:Connectors>
          <ssd:Connector name="x" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="F" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="initialValues">
                <ssv:Parameters>
                  <ssv:Parameter name="kp"><ssv:Real value="8.0"/></ssv:Parameter>
                  <ssv:Parameter name="kd"><ssv:Real value="3.0"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="stiff">
                <ssv:Parameters>
                  <ssv:Parameter name="kp"><ssv:Real value="40.0"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
        <ssd:Annotations>
          <ssc:Annotation type="com.opensimulationplatform">
            <osp:StepSizeHint value="0.01"/>
          </ssc:Annotation>
        </ssd:Annotations>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="plant" startConnector="x" endElement="pd" endConnector="x"/>
      <ssd:Connection startElement="plant" startConnector="v" endElement="pd" endConnector="v"/>
      <ssd:Connection startElement="pd" startConnector="F" endElement="plant" endConnector="F">
        <ssc:LinearTransformation factor="0.5" offset="1.0"/>
      </ssd:Connection>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="2.0">
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="0.001" numWorkerThreads="0"/>
        </osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""

SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0"
    name="{name}">
  <ssv:Parameters>
{params}
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def ssv(name: str, **values: float) -> str:
    """An .ssv document with Real parameters."""
    rows = "\n".join(f'    <ssv:Parameter name="{k}"><ssv:Real value="{v!r}"/></ssv:Parameter>'
                     for k, v in values.items())
    return SSV.format(name=name, params=rows)


def write_ssp_dir(root: pathlib.Path, fmus: pathlib.Path, ssd: str,
                  files: dict[str, str] | None = None) -> pathlib.Path:
    """Write an unpacked SSP: SystemStructure.ssd, resources/*.fmu and extra files."""
    res = root / "resources"
    res.mkdir(parents=True, exist_ok=True)
    for fmu in fmus.glob("*.fmu"):
        shutil.copy(fmu, res / fmu.name)
    (root / "SystemStructure.ssd").write_text(ssd)
    for rel, text in (files or {}).items():
        (root / rel).write_text(text)
    return root


def zip_dir(root: pathlib.Path, target: pathlib.Path) -> pathlib.Path:
    """Pack an unpacked SSP directory into an .ssp archive (SSD at the archive root)."""
    with zipfile.ZipFile(target, "w") as z:
        for p in sorted(root.rglob("*")):
            if p.is_file():
                z.write(p, p.relative_to(root).as_posix())
    return target
