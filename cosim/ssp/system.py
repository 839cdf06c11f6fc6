"""The system model: what an SSP system is once loaded (frozen data, no runtime state).

:class:`System` holds its :class:`Component` s (FMU path, :class:`Variable` s from the
modelDescription, :class:`Connector` s, :class:`ParameterSet` s), :class:`Connection` s and
:class:`DefaultExperiment`; :func:`validate` checks a system against its components'
variables and returns every problem; :func:`parse_value` types an SSP/FMI literal. Reading
SSP files into this model is :mod:`cosim.ssp`.

Parameter sets follow libcosim: each binding's ``ssv:ParameterSet`` has a ``name``; the default
set ``""`` applies the *first* set of every component; a named set applies, for every
component, the bindings with that name (components without such a set keep their FMU start
values).
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
from collections.abc import Mapping

__all__ = [
    "SystemValidationError",
    "Variable",
    "Connector",
    "ParameterValue",
    "ParameterSet",
    "Component",
    "Connection",
    "DefaultExperiment",
    "System",
    "validate",
    "parse_value",
]

#: The FMU causalities a connector's causality (its SSD ``kind`` attribute) may match.
_CONNECTOR_CAUSALITIES = {
    "input": {"input"},
    "output": {"output"},
    "parameter": {"parameter"},
    "calculatedParameter": {"calculatedParameter"},
    "inout": {"input", "output"},
}

ParamScalar = float | int | bool | str


class SystemValidationError(ValueError):
    """A system description is malformed or inconsistent with its FMUs.

    Parameters
    ----------
    problems : list of str
        One line per problem, each naming the element it concerns
        (``"connection ship.roll -> sensor.rol: sensor has no variable 'rol'"``).
    source : str
        The file the system was loaded from.
    """

    def __init__(self, problems: list[str], source: str = "") -> None:
        self.problems = list(problems)
        self.source = source
        head = f"{len(self.problems)} problem(s) in system {source}".rstrip()
        super().__init__(head + ":\n" + "\n".join(f"  - {p}" for p in self.problems))

    def __reduce__(self):  # picklable across processes (custom __init__ arguments)
        return (type(self), (self.problems, self.source))


@dataclasses.dataclass(frozen=True)
class Variable:
    """One FMI scalar variable of an FMU, as declared in its modelDescription.

    Attributes
    ----------
    name : str
        Variable name (``"roll"``).
    value_reference : int
        FMI value reference (resolved by name, never hard-coded).
    type : {"Real", "Integer", "Boolean", "String", "Enumeration"}
    causality : str
        ``parameter``, ``calculatedParameter``, ``input``, ``output``, ``local``, ...
    variability : str
        ``constant``, ``fixed``, ``tunable``, ``discrete`` or ``continuous``.
    start : float, int, bool, str or None
        Declared start value, converted to the Python type.
    unit : str
        Unit string (``""`` if none).
    """

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    start: ParamScalar | None = None
    unit: str = ""

    @property
    def base_type(self) -> str:
        """The base type it is exchanged as: ``Real``, ``Integer`` (also enumerations),
        ``Boolean`` or ``String``."""
        return "Integer" if self.type == "Enumeration" else self.type


@dataclasses.dataclass(frozen=True)
class Connector:
    """An ``ssd:Connector`` of a component.

    Attributes
    ----------
    name : str
    causality : str
        The SSD ``kind`` attribute: ``input``, ``output``, ``inout``, ``parameter``,
        ``calculatedParameter``.
    type : str or None
        The declared SSC type (``Real``, ...), ``None`` if the connector gives none.
    """

    name: str
    causality: str
    type: str | None


@dataclasses.dataclass(frozen=True)
class ParameterValue:
    """One ``ssv:Parameter``: name (prefix applied), SSP type and the parsed value."""

    name: str
    type: str
    value: ParamScalar


@dataclasses.dataclass(frozen=True)
class ParameterSet:
    """One named ``ssv:ParameterSet`` bound to one component.

    Attributes
    ----------
    name : str
        The set name (``""`` if the file gives none).
    values : tuple of ParameterValue
    origin : str
        ``"inline"`` or the ``.ssv`` path it was read from (for messages).
    """

    name: str
    values: tuple[ParameterValue, ...]
    origin: str = "inline"


@dataclasses.dataclass(frozen=True)
class Component:
    """One FMU instance of the system.

    Attributes
    ----------
    name : str
        Instance name (``"ship"``).
    source : str
        The ``source`` attribute as written in the SSD.
    fmu_path : pathlib.Path or None
        Resolved FMU file (``None`` for in-memory components).
    connectors : tuple of Connector
    parameter_sets : tuple of ParameterSet
        In document order; bindings with the same set name are merged.
    step_size_hint : float or None
        ``osp:StepSizeHint`` [s].
    variables : Mapping[str, Variable]
        All scalar variables of the FMU by name.
    feedthrough : Mapping[str, tuple of str] or None
        For each output, the inputs it depends on directly (from ``ModelStructure``);
        ``None`` when the FMU does not say (then every output depends on every input).
    model_identifier, guid : str
    can_get_and_set_state : bool
        ``canGetAndSetFMUstate`` of the FMU (needed by the iterative algorithm).
    """

    name: str
    source: str
    fmu_path: pathlib.Path | None
    connectors: tuple[Connector, ...] = ()
    parameter_sets: tuple[ParameterSet, ...] = ()
    step_size_hint: float | None = None
    variables: Mapping[str, Variable] = dataclasses.field(default_factory=dict, repr=False)
    feedthrough: Mapping[str, tuple[str, ...]] | None = dataclasses.field(
        default=None, repr=False
    )
    model_identifier: str = ""
    guid: str = ""
    can_get_and_set_state: bool = False

    def parameter_set(self, name: str) -> ParameterSet | None:
        """The set called ``name`` (``""`` = the first set), or ``None``."""
        if name == "":
            return self.parameter_sets[0] if self.parameter_sets else None
        for pset in self.parameter_sets:
            if pset.name == name:
                return pset
        return None

    def depends(self, output: str, input_name: str) -> bool:
        """Whether ``output`` depends directly on ``input_name`` (unknown → True)."""
        if self.feedthrough is None or output not in self.feedthrough:
            return True
        return input_name in self.feedthrough[output]


@dataclasses.dataclass(frozen=True)
class Connection:
    """A connection ``start_element.start_connector -> end_element.end_connector``.

    The value delivered to the end connector is ``factor * start + offset``
    (``ssc:LinearTransformation``; identity when absent).
    """

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    factor: float = 1.0
    offset: float = 0.0

    @property
    def source(self) -> str:
        """``"instance.variable"`` of the start."""
        return f"{self.start_element}.{self.start_connector}"

    @property
    def target(self) -> str:
        """``"instance.variable"`` of the end."""
        return f"{self.end_element}.{self.end_connector}"

    @property
    def is_identity(self) -> bool:
        """True when the connection carries no linear transformation."""
        return self.factor == 1.0 and self.offset == 0.0

    def __str__(self) -> str:
        return f"{self.source} -> {self.target}"


@dataclasses.dataclass(frozen=True)
class DefaultExperiment:
    """``ssd:DefaultExperiment``: start and stop time [s] (stop ``None`` when absent)."""

    start_time: float = 0.0
    stop_time: float | None = None


@dataclasses.dataclass(frozen=True)
class System:
    """A loaded, validated system.

    Attributes
    ----------
    name : str
        ``name`` of the SSD (``"GyroStabilizer"``).
    source : pathlib.Path
        What was loaded (``.ssp``, directory or ``.ssd``).
    components : Mapping[str, Component]
        In document order.
    connections : tuple of Connection
    default_experiment : DefaultExperiment
    base_step_size : float or None
        ``osp:FixedStepAlgorithm baseStepSize`` [s].
    """

    name: str
    source: pathlib.Path | None
    components: Mapping[str, Component]
    connections: tuple[Connection, ...] = ()
    default_experiment: DefaultExperiment = DefaultExperiment()
    base_step_size: float | None = None

    @property
    def parameter_set_names(self) -> tuple[str, ...]:
        """All parameter-set names, in first-seen order (``""`` excluded)."""
        seen: dict[str, None] = {}
        for comp in self.components.values():
            for pset in comp.parameter_sets:
                if pset.name:
                    seen.setdefault(pset.name, None)
        return tuple(seen)

    def parameter_set(self, set_name: str | None = None) -> dict[str, ParameterSet]:
        """The parameter set a set name applies to each component, ``{instance: ParameterSet}``.

        Same selection and errors as :meth:`parameter_values`, keeping each value's SSP type.
        """
        name = set_name or ""
        if name and name not in self.parameter_set_names:
            available = ", ".join(repr(n) for n in self.parameter_set_names) or "none"
            raise KeyError(
                f"system {self.name!r} has no parameter set {name!r} (available: {available})"
            )
        out: dict[str, ParameterSet] = {}
        for comp in self.components.values():
            pset = comp.parameter_set(name)
            if pset is not None:
                out[comp.name] = pset
        return out

    def parameter_values(self, set_name: str | None = None) -> dict[str, dict[str, ParamScalar]]:
        """The parameter values a set applies, ``{instance: {variable: value}}``.

        Parameters
        ----------
        set_name : str or None
            ``None`` or ``""``: the first set of each component (libcosim's default).
            Otherwise the set of that name of each component that has one.

        Raises
        ------
        KeyError
            If no component has a set called ``set_name``.
        """
        return {inst: {pv.name: pv.value for pv in pset.values}
                for inst, pset in self.parameter_set(set_name).items()}

    def variable(self, qualified: str) -> tuple[Component, Variable]:
        """Resolve ``"instance.variable"``; raises ``KeyError`` naming what is missing."""
        instance, _, var = qualified.partition(".")
        if instance not in self.components:
            raise KeyError(f"no instance {instance!r} in system {self.name!r} ({qualified})")
        comp = self.components[instance]
        if var not in comp.variables:
            raise KeyError(f"instance {instance!r} has no variable {var!r} ({qualified})")
        return comp, comp.variables[var]


# --------------------------------------------------------------------------- values
#: FMI 2.0's ``fmi2Integer`` is a C ``int``: 32 bits on every platform FMUs are built for.
FMI_INTEGER_MIN, FMI_INTEGER_MAX = -(2**31), 2**31 - 1


def fmi_integer(value: int) -> int:
    """``value`` if it fits FMI's 32-bit ``fmi2Integer``.

    Raises
    ------
    ValueError
        Outside ``[-2147483648, 2147483647]`` (it would wrap modulo 2**32 in the FMU:
        4294967301 would arrive as 5).
    """
    if not FMI_INTEGER_MIN <= value <= FMI_INTEGER_MAX:
        raise ValueError(f"{value} is outside FMI's 32-bit Integer range "
                         f"[{FMI_INTEGER_MIN}, {FMI_INTEGER_MAX}]")
    return int(value)


def parse_value(type_name: str, text: str) -> ParamScalar:
    """Convert an SSP/FMI literal to a Python value of the given type.

    Raises
    ------
    ValueError
        If ``text`` is not a valid literal of ``type_name``.
    """
    if type_name == "Real":
        value = float(text)
        if not math.isfinite(value):
            raise ValueError(f"{text!r} is not a finite real")
        return value
    if type_name in ("Integer", "Enumeration"):
        return fmi_integer(int(text))
    if type_name == "Boolean":
        low = text.strip().lower()
        if low in ("true", "1"):
            return True
        if low in ("false", "0"):
            return False
        raise ValueError(f"{text!r} is not a boolean")
    return str(text)


# --------------------------------------------------------------------------- validation
def _types_compatible(a: str, b: str) -> bool:
    exchanged_as = {"Enumeration": "Integer"}
    return exchanged_as.get(a, a) == exchanged_as.get(b, b)


def validate(system: System) -> list[str]:
    """Check a system against its components' variables; return every problem found.

    Components whose FMU could not be read (no variables) are skipped for the name checks,
    since that problem is already reported.
    """
    problems: list[str] = []
    comps = system.components

    def known(comp: Component) -> bool:
        return bool(comp.variables)

    for comp in comps.values():
        if not known(comp):
            continue
        for conn in comp.connectors:
            where = f"component {comp.name!r} connector {conn.name!r}"
            var = comp.variables.get(conn.name)
            if var is None:
                problems.append(f"{where}: the FMU has no variable {conn.name!r}")
                continue
            allowed = _CONNECTOR_CAUSALITIES.get(conn.causality)
            if allowed is None:
                problems.append(f"{where}: unknown connector kind {conn.causality!r}")
            elif var.causality not in allowed:
                problems.append(
                    f"{where}: declared kind {conn.causality!r} but the FMU variable has "
                    f"causality {var.causality!r}"
                )
            if conn.type is not None and not _types_compatible(conn.type, var.type):
                problems.append(
                    f"{where}: declared type {conn.type} but the FMU variable is {var.type}"
                )
        for pset in comp.parameter_sets:
            for pv in pset.values:
                where = (
                    f"component {comp.name!r} parameter set {pset.name!r} ({pset.origin}) "
                    f"parameter {pv.name!r}"
                )
                var = comp.variables.get(pv.name)
                if var is None:
                    problems.append(f"{where}: the FMU has no variable {pv.name!r}")
                    continue
                if var.causality not in ("parameter", "input"):
                    problems.append(
                        f"{where}: causality {var.causality!r} cannot be set (needs parameter "
                        f"or input)"
                    )
                elif var.variability == "constant":
                    problems.append(f"{where}: the variable is constant")
                if not _types_compatible(pv.type, var.type):
                    problems.append(f"{where}: value of type {pv.type} for a {var.type} variable")

    fed: dict[str, Connection] = {}
    for c in system.connections:
        where = f"connection {c}"
        ends: list[Variable | None] = []
        for role, inst, vname in (("start", c.start_element, c.start_connector),
                                  ("end", c.end_element, c.end_connector)):
            end_comp = comps.get(inst)
            if end_comp is None:
                problems.append(f"{where}: unknown {role} component {inst!r}")
                ends.append(None)
                continue
            if not known(end_comp):
                ends.append(None)
                continue
            var = end_comp.variables.get(vname)
            if var is None:
                problems.append(f"{where}: component {inst!r} has no variable {vname!r}")
                ends.append(None)
                continue
            ends.append(var)
        start, end = ends
        if start is not None and start.causality != "output":
            problems.append(
                f"{where}: start {c.source} has causality {start.causality!r} (must be output)"
            )
        if end is not None and end.causality != "input":
            problems.append(
                f"{where}: end {c.target} has causality {end.causality!r} (must be input)"
            )
        if start is not None and end is not None:
            if not _types_compatible(start.type, end.type):
                problems.append(f"{where}: type {start.type} fed into {end.type}")
            elif start.base_type == "String":
                problems.append(f"{where}: String connections are not supported")
            if not c.is_identity and (start.type != "Real" or end.type != "Real"):
                problems.append(f"{where}: LinearTransformation needs Real connectors")
        if c.target in fed:
            problems.append(
                f"{where}: input {c.target} is already fed by {fed[c.target].source}"
            )
        else:
            fed[c.target] = c
        if c.start_element == c.end_element and c.start_connector == c.end_connector:
            problems.append(f"{where}: connects a variable to itself")
    return problems
