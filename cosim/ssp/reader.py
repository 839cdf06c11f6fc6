"""Reading SSP 1.0 systems: archives, unpacked directories and ``.ssd`` files.

:func:`load_system` reads any flat SSP 1.0 system (not only the one built by this project) into
the frozen data objects of :mod:`cosim.ssp.system` and validates it against each FMU's
``modelDescription.xml`` (read by :func:`read_variables` with
:func:`fmpy.read_model_description`). Every problem found is collected and raised at once in
one :class:`~cosim.ssp.system.SystemValidationError`, each line naming the element it concerns.

What is read
------------
* ``ssd:Component`` elements (``source`` = FMU path relative to the SSD), their
  ``ssd:Connectors`` and ``ssd:ParameterBindings`` (inline ``ssd:ParameterValues`` and external
  ``.ssv`` files, with the optional ``prefix``).
* ``ssd:Connection`` elements, with an optional ``ssc:LinearTransformation factor offset``
  (the value delivered is ``factor * source + offset``, SSP 1.0 §5.3.4).
* ``ssd:DefaultExperiment startTime stopTime`` and its OSP annotation
  ``osp:FixedStepAlgorithm baseStepSize``; per-component ``osp:StepSizeHint value``.

Elements are matched by namespace URI, not by prefix, so any prefix works. Nested systems,
system-level connectors and ``.ssm`` parameter mappings are reported as unsupported problems.
"""

from __future__ import annotations

import math
import pathlib
import zipfile
from types import MappingProxyType
from typing import Any

from lxml import etree

from .system import (
    Component,
    Connection,
    Connector,
    DefaultExperiment,
    ParameterSet,
    ParameterValue,
    ParamScalar,
    System,
    SystemValidationError,
    Variable,
    parse_value,
    validate,
)

__all__ = ["NS", "TYPES", "load_system", "read_variables", "unpack_fmus"]

#: Namespace URIs of SSP 1.0 and the OSP annotations.
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}

#: FMI 2.0 base types handled by the master. ``Enumeration`` is exchanged as ``Integer``.
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
# --------------------------------------------------------------------------- FMUs
def read_variables(
    fmu_path: pathlib.Path,
) -> tuple[dict[str, Variable], dict[str, tuple[str, ...]] | None, Any]:
    """Read the scalar variables and output dependencies of an FMU.

    Parameters
    ----------
    fmu_path : pathlib.Path
        ``.fmu`` archive or unpacked FMU directory.

    Returns
    -------
    variables : dict of str to Variable
    feedthrough : dict or None
        Output name → input names it depends on; ``None`` if ``ModelStructure`` gives no
        ``dependencies`` for any output (pythonfmu writes none: all inputs assumed).
    model_description : fmpy.model_description.ModelDescription
    """
    from fmpy import read_model_description

    from .archive import ArchiveError, check, file_kind

    if not pathlib.Path(fmu_path).is_dir():  # untrusted: refuse a bomb, a device, a FIFO
        check(fmu_path)
    elif (kind := file_kind(pathlib.Path(fmu_path) / "modelDescription.xml")) not in (
            "regular file", "missing"):
        raise ArchiveError(fmu_path, "modelDescription.xml", f"is a {kind}, not a regular file")
    md = read_model_description(str(fmu_path), validate=False)
    variables: dict[str, Variable] = {}
    for mv in md.modelVariables:
        start: ParamScalar | None = None
        if mv.start is not None:
            try:
                start = parse_value(mv.type, str(mv.start))
            except ValueError:
                start = None
        variables[mv.name] = Variable(
            name=mv.name,
            value_reference=int(mv.valueReference),
            type=str(mv.type),
            causality=str(mv.causality or "local"),
            variability=str(mv.variability or "continuous"),
            start=start,
            unit=str(mv.unit or (mv.declaredType.unit if mv.declaredType else "") or ""),
        )
    feedthrough: dict[str, tuple[str, ...]] | None = {}
    for unknown in md.outputs:
        if unknown.dependencies is None:
            feedthrough = None
            break
        deps = tuple(v.name for v in unknown.dependencies if v.causality == "input")
        feedthrough[unknown.variable.name] = deps  # type: ignore[index]  # None only after break
    if not md.outputs:
        feedthrough = None
    return variables, feedthrough, md


# --------------------------------------------------------------------------- loading
def _unpack_ssp(path: pathlib.Path) -> pathlib.Path:
    """The unpacked copy of an ``.ssp`` (one per process: :func:`cosim.ssp.archive.unpacked`,
    removed at exit)."""
    from . import archive

    try:
        return archive.unpacked(path, "ssp")
    except archive.ArchiveError as exc:
        raise SystemValidationError([str(exc)], str(path)) from None


def _not_readable(path: pathlib.Path, allow_dir: bool) -> str | None:
    """Why ``path`` must not be read (a device, FIFO or socket; a directory unless allowed),
    or None."""
    from .archive import file_kind

    kind = file_kind(path)
    if kind == "regular file" or (allow_dir and kind == "directory"):
        return None
    return f"is a {kind}, not a regular file" + (" or a directory" if allow_dir else "")


def _inside(root: pathlib.Path, container: str, base: pathlib.Path, source: str, what: str,
            where: str, problems: list[str]) -> pathlib.Path | None:
    """``base / source`` resolved, if it lies inside ``root`` (the directory of the SSD, or
    the unpacked archive, called ``container`` in messages); otherwise a problem naming the
    path, and None."""
    resolved = (base / source).resolve()
    if not resolved.is_relative_to(root):
        problems.append(f"{where}: {what} {source!r} resolves outside the {container} "
                        f"(to {resolved}); refused")
        return None
    return resolved


def _locate_ssd(path: pathlib.Path, given: pathlib.Path | None = None) -> pathlib.Path:
    if path.is_dir():
        ssd = path / "SystemStructure.ssd"
        what = f"archive {given}" if given is not None else f"directory {path}"
        if not ssd.exists():
            raise SystemValidationError([f"{what} has no SystemStructure.ssd"],
                                        str(given or path))
        reason = _not_readable(ssd, allow_dir=False)
        if reason is not None:
            raise SystemValidationError([f"{what}: SystemStructure.ssd {reason}"],
                                        str(given or path))
        return ssd
    if path.suffix.lower() == ".ssd":
        return path
    if zipfile.is_zipfile(path):
        return _locate_ssd(_unpack_ssp(path), given=path)
    raise SystemValidationError(
        [f"{path} is neither an .ssp archive, an unpacked SSP directory nor an .ssd file"],
        str(path),
    )


def _type_of(element: etree._Element) -> str | None:
    for child in element:
        if not isinstance(child.tag, str):
            continue
        qname = etree.QName(child)
        if qname.namespace == NS["ssc"] and qname.localname in TYPES:
            return qname.localname
    return None


def _osp_annotation(element: etree._Element, localname: str) -> etree._Element | None:
    return element.find(f"ssd:Annotations/ssc:Annotation//osp:{localname}", NS)


def _parse_parameter_set(
    root: etree._Element, prefix: str, origin: str, where: str, problems: list[str]
) -> ParameterSet:
    values = []
    for p in root.iterfind("ssv:Parameters/ssv:Parameter", NS):
        pname = prefix + (p.get("name") or "")
        value_el = None
        for child in p:
            if isinstance(child.tag, str) and etree.QName(child).namespace == NS["ssv"]:
                if etree.QName(child).localname in TYPES:
                    value_el = child
                    break
        if value_el is None:
            problems.append(f"{where}: parameter {pname!r} has no typed value")
            continue
        type_name = etree.QName(value_el).localname
        text = value_el.get("value")
        if text is None:
            problems.append(f"{where}: parameter {pname!r} has no value attribute")
            continue
        try:
            value = parse_value(type_name, text)
        except ValueError as exc:
            problems.append(f"{where}: parameter {pname!r}: {exc}")
            continue
        values.append(ParameterValue(pname, type_name, value))
    return ParameterSet(root.get("name") or "", tuple(values), origin)


def _parse_bindings(
    comp_el: etree._Element, base: pathlib.Path, root_dir: pathlib.Path, container: str,
    where: str, problems: list[str]
) -> tuple[ParameterSet, ...]:
    merged: dict[str, list[ParameterSet]] = {}
    for binding in comp_el.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        prefix = binding.get("prefix") or ""
        if binding.find("ssd:ParameterMapping", NS) is not None:
            problems.append(f"{where}: ssd:ParameterMapping (.ssm) is not supported")
        src = binding.get("source")
        sets: list[etree._Element] = []
        origin = "inline"
        if src:
            origin = src
            ssv_path = _inside(root_dir, container, base, src, "parameter file", where,
                               problems)
            if ssv_path is None:
                continue
            if not ssv_path.exists():
                problems.append(f"{where}: parameter file {src!r} not found")
                continue
            reason = _not_readable(ssv_path, allow_dir=False)
            if reason is not None:
                problems.append(f"{where}: parameter file {src!r} {reason}")
                continue
            try:
                ssv_root = etree.parse(str(ssv_path)).getroot()
            except etree.XMLSyntaxError as exc:
                problems.append(f"{where}: parameter file {src!r} is not valid XML: {exc}")
                continue
            if etree.QName(ssv_root).localname != "ParameterSet":
                problems.append(f"{where}: {src!r} is not an ssv:ParameterSet")
                continue
            sets.append(ssv_root)
        else:
            sets.extend(binding.iterfind("ssd:ParameterValues/ssv:ParameterSet", NS))
            if not sets:
                problems.append(f"{where}: ParameterBinding without source or ParameterValues")
        for s in sets:
            pset = _parse_parameter_set(s, prefix, origin, where, problems)
            merged.setdefault(pset.name, []).append(pset)
    out = []
    for name, psets in merged.items():
        values = tuple(v for p in psets for v in p.values)
        out.append(ParameterSet(name, values, ", ".join(p.origin for p in psets)))
    return tuple(out)


def _float_attr(el: etree._Element, attr: str, where: str, problems: list[str]) -> float | None:
    text = el.get(attr)
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        problems.append(f"{where}: {attr}={text!r} is not a number")
        return None
    if not math.isfinite(value):
        problems.append(f"{where}: {attr}={text!r} is not finite")
        return None
    return value


def load_system(path: str | pathlib.Path) -> System:
    """Load and validate an SSP 1.0 system.

    Parameters
    ----------
    path : str or pathlib.Path
        An ``.ssp`` archive (unpacked into a temporary directory removed at exit), an unpacked
        SSP directory with ``SystemStructure.ssd`` at its root, or an ``.ssd`` file (FMU and
        ``.ssv`` paths are resolved relative to the SSD's directory).

    Returns
    -------
    System

    Raises
    ------
    SystemValidationError
        Listing every problem found: XML errors, missing FMU files, unknown component or
        variable names, connector kinds that contradict the FMU's causality, type mismatches,
        connections that do not run output → input, inputs fed twice, parameters that do not
        exist / are not parameters / have the wrong type, bad step-size hints.
    """
    path = pathlib.Path(path)
    if not path.exists():
        raise SystemValidationError([f"{path} does not exist"], str(path))
    reason = _not_readable(path, allow_dir=True)
    if reason is not None:
        raise SystemValidationError([f"{path} {reason}"], str(path))
    ssd_path = _locate_ssd(path)
    base = ssd_path.parent
    root_dir = base.resolve()  # every path the SSD or an SSV names must resolve inside it
    container = (f"archive {path}" if path.is_file() and ssd_path != path
                 else f"directory {root_dir}")
    problems: list[str] = []
    try:
        root = etree.parse(str(ssd_path)).getroot()
    except etree.XMLSyntaxError as exc:
        raise SystemValidationError(
            [f"{ssd_path.name} is not valid XML: {exc}"], str(path)
        ) from None
    if etree.QName(root).namespace != NS["ssd"] or etree.QName(root).localname != (
        "SystemStructureDescription"
    ):
        raise SystemValidationError(
            [f"{ssd_path.name}: root element is not ssd:SystemStructureDescription (SSP 1.0)"],
            str(path),
        )
    version = root.get("version")
    if version not in (None, "1.0"):
        problems.append(f"{ssd_path.name}: SSP version {version!r} (only 1.0 is supported)")
    system_el = root.find("ssd:System", NS)
    if system_el is None:
        raise SystemValidationError([f"{ssd_path.name}: no ssd:System element"], str(path))
    name = root.get("name") or system_el.get("name") or ssd_path.stem

    components: dict[str, Component] = {}
    elements = system_el.find("ssd:Elements", NS)
    for el in elements if elements is not None else ():
        if not isinstance(el.tag, str):
            continue
        local = etree.QName(el).localname
        cname = el.get("name") or ""
        where = f"component {cname!r}"
        if local == "System":
            problems.append(f"element {cname!r}: nested ssd:System is not supported")
            continue
        if local != "Component":
            problems.append(f"element {cname!r}: ssd:{local} is not supported")
            continue
        if not cname:
            problems.append("a component has no name")
            continue
        if cname in components:
            problems.append(f"{where}: duplicate component name")
            continue
        if "." in cname:
            problems.append(f"{where}: instance names must not contain '.'")
        ctype = el.get("type", "application/x-fmu-sharedlibrary")
        if ctype != "application/x-fmu-sharedlibrary":
            problems.append(f"{where}: component type {ctype!r} is not an FMU")
        source = el.get("source") or ""
        fmu_path = None
        if source:
            fmu_path = _inside(root_dir, container, base, source, "FMU path", where,
                               problems)
        connectors = tuple(
            Connector(c.get("name") or "", c.get("kind") or "", _type_of(c))
            for c in el.iterfind("ssd:Connectors/ssd:Connector", NS)
        )
        psets = _parse_bindings(el, base, root_dir, container, where, problems)
        hint = None
        hint_el = _osp_annotation(el, "StepSizeHint")
        if hint_el is not None:
            hint = _float_attr(hint_el, "value", f"{where} osp:StepSizeHint", problems)
            if hint is not None and hint <= 0:
                problems.append(f"{where}: osp:StepSizeHint value={hint} must be > 0")
                hint = None
        variables: dict[str, Variable] = {}
        feedthrough = None
        ident = guid = ""
        can_state = False
        if not source:
            problems.append(f"{where}: no source attribute (FMU file)")
        elif fmu_path is None:
            pass  # outside the system's directory: the problem is listed
        elif not fmu_path.exists():
            problems.append(f"{where}: FMU file {source!r} not found")
        elif (reason := _not_readable(fmu_path, allow_dir=True)) is not None:
            problems.append(f"{where}: FMU file {source!r} {reason}")
        else:
            try:
                variables, feedthrough, md = read_variables(fmu_path)
                if md.coSimulation is None:
                    problems.append(f"{where}: {source!r} is not a co-simulation FMU")
                else:
                    ident = md.coSimulation.modelIdentifier
                    can_state = bool(md.coSimulation.canGetAndSetFMUstate)
                if not str(md.fmiVersion).startswith("2."):
                    problems.append(f"{where}: FMI version {md.fmiVersion} (only 2.0)")
                guid = md.guid or ""
            except Exception as exc:  # fmpy raises bare Exceptions on broken archives
                problems.append(f"{where}: cannot read modelDescription of {source!r}: {exc}")
        components[cname] = Component(
            name=cname,
            source=source,
            fmu_path=fmu_path,
            connectors=connectors,
            parameter_sets=psets,
            step_size_hint=hint,
            variables=MappingProxyType(variables),
            feedthrough=None if feedthrough is None else MappingProxyType(feedthrough),
            model_identifier=ident,
            guid=guid,
            can_get_and_set_state=can_state,
        )

    connections = []
    for c in system_el.iterfind("ssd:Connections/ssd:Connection", NS):
        se, sc = c.get("startElement"), c.get("startConnector") or ""
        ee, ec = c.get("endElement"), c.get("endConnector") or ""
        where = f"connection {se}.{sc} -> {ee}.{ec}"
        if not se or not ee:
            problems.append(f"{where}: system-level connectors are not supported")
            continue
        factor, offset = 1.0, 0.0
        lt = c.find("ssc:LinearTransformation", NS)
        if lt is None:
            lt = c.find("ssd:LinearTransformation", NS)
        if lt is not None:
            f = _float_attr(lt, "factor", where, problems)
            o = _float_attr(lt, "offset", where, problems)
            factor = 1.0 if f is None else f
            offset = 0.0 if o is None else o
        for other in ("ssc:BooleanMappingTransformation", "ssc:IntegerMappingTransformation",
                      "ssc:EnumerationMappingTransformation"):
            if c.find(other, NS) is not None:
                problems.append(f"{where}: {other} is not supported")
        connections.append(Connection(se, sc, ee, ec, factor, offset))

    start_time, stop_time, base_step = 0.0, None, None
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        st = _float_attr(de, "startTime", "DefaultExperiment", problems)
        start_time = 0.0 if st is None else st
        stop_time = _float_attr(de, "stopTime", "DefaultExperiment", problems)
        if stop_time is not None and stop_time <= start_time:
            problems.append(
                f"DefaultExperiment: stopTime={stop_time} must be > startTime={start_time}"
            )
        algo = _osp_annotation(de, "FixedStepAlgorithm")
        if algo is not None:
            base_step = _float_attr(algo, "baseStepSize", "osp:FixedStepAlgorithm", problems)
            if base_step is not None and base_step <= 0:
                problems.append(f"osp:FixedStepAlgorithm: baseStepSize={base_step} must be > 0")
                base_step = None

    system = System(
        name=name,
        source=path,
        components=MappingProxyType(components),
        connections=tuple(connections),
        default_experiment=DefaultExperiment(start_time, stop_time),
        base_step_size=base_step,
    )
    problems.extend(validate(system))
    if problems:
        raise SystemValidationError(problems, str(path))
    return system




def unpack_fmus(system: System) -> None:
    """Unpack every component's FMU now (once per process, :func:`cosim.ssp.archive.unpacked`),
    so that :func:`cosim.ssp.archive.shared_unpacked` can hand the copies to a child process
    (the baseline run, a dask worker) that would otherwise unpack them again.

    Raises
    ------
    ArchiveError, WriteError
        As :func:`cosim.ssp.archive.unpacked`.
    """
    from . import archive

    for component in system.components.values():
        path = component.fmu_path
        if path is not None and not pathlib.Path(path).is_dir():
            archive.unpacked(path, "fmu")
