"""Export an SSP as the run-ready files other co-simulation tools want.

:func:`export` takes ``GyroStabilizer.ssp`` (SSP 1.0, as written by ``build_fmus.py``) and writes,
into one directory::

    GyroStabilizer.ssp            a byte-for-byte copy (libcosim, Ecos, fmpy, OMSimulator)
    fmus/<Model>.fmu              the FMUs, unpacked from the SSP's resources/
    OspSystemStructure.xml        the same system for cosim-cli / libcosim ``from_osp_config_file``
                                  (schema: libcosim data/xsd/OspSystemStructure.xsd, version 0.1)
    ecos_scenario.xml             Ecos ScenarioConfig: the controller-enable event
    libcosim_scenario.json        the same event for libcosim's scenario manager
    ecos_csv_config.xml           Ecos CsvConfig logging the signals the thesis plots
    README.txt                    the exact command for each engine

The OSP structure carries one named parameter set (``default`` unless asked otherwise) as
``<InitialValues>``, because the OSP format has no named sets. The controller-enable event
acts on the tunable controller parameter ``enable_time`` [s] (``--enable-variable`` overrides
the name): the scenario files hold the controller off from t = 0 (``enable_time`` :=
:data:`CONTROLLER_OFF`) and switch it on at T (``enable_time`` := T), so the run equals one
whose set has ``enable_time = T`` (checked in ``tests/interop/test_interop_export.py`` in
libcosim and the ecos CLI).

The SSP is read (and validated against its FMUs) by the master's :func:`cosim.ssp.load_system`;
the writers take its :class:`cosim.ssp.system.System`. It matches elements by namespace URI, so any
prefix works here (libcosim and Ecos themselves need the literal ``ssd:``/``ssc:``/``ssv:``/``osp:``
prefixes; see ``docs/interop.md``).

The CLI hook is :func:`main`, reached as ``python -m cosim export SSP --out DIR`` (the CLI
forwards to it) or ``python -m cosim.ssp.export SSP --out DIR``; :func:`add_arguments` and
:func:`run_from_args` are its two halves for a host parser.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import shutil
from collections.abc import Sequence

from lxml import etree

from .reader import load_system
from .system import ParameterValue, System

__all__ = [
    "CONTROLLER_OFF",
    "EngineEvent",
    "ExportError",
    "add_arguments",
    "ecos_csv_config",
    "ecos_scenario",
    "export",
    "libcosim_scenario",
    "main",
    "osp_system_structure",
    "run_from_args",
]

OSP_STRUCTURE_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
ECOS_SCENARIO_NS = "http://github.com/Ecos-platform/libecos/resources/schema/ScenarioConfig"
ECOS_CSV_NS = "http://github.com/Ecos-platform/libecos/resources/schema/CsvConfig"

#: OSP ``<InitialValue>`` element of each SSP parameter type (an enumeration is an integer).
_OSP_TYPES = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
              "String": "String"}

#: Signals logged by the exported Ecos CSV configuration (the thesis's plotted quantities).
LOGGED_SIGNALS: tuple[str, ...] = (
    "wave.tau_wave", "ship.roll", "ship.roll_rate", "motor.precession",
    "motor.precession_rate", "controller.rate_cmd", "gyro.tau_roll",
)


class ExportError(ValueError):
    """The SSP cannot be exported; the message names the file and the element.

    An SSP that cannot be read raises :class:`cosim.ssp.system.SystemValidationError` instead.
    """


def _set_values(system: System, set_name: str) -> dict[str, tuple[ParameterValue, ...]]:
    """``{instance: parameters}`` of one named set (components without it are omitted)."""
    try:
        return {inst: pset.values for inst, pset in system.parameter_set(set_name).items()}
    except KeyError as exc:
        raise ExportError(exc.args[0]) from None


def _fmt(value: float | int | bool | str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def osp_system_structure(system: System, fmu_dir: str = "fmus",
                         parameter_set: str = "default", step_size: float | None = None,
                         stop_time: float | None = None) -> bytes:
    """The system as an ``OspSystemStructure.xml`` (libcosim / cosim-cli format, version 0.1).

    Parameters
    ----------
    system : cosim.ssp.system.System
        From :func:`cosim.ssp.load_system`.
    fmu_dir : str
        Directory of the FMUs relative to the XML file; ``<Simulator source>`` is
        ``<fmu_dir>/<file name of the SSP component's source>``.
    parameter_set : str
        Named SSP set written as ``<InitialValues>`` (the OSP format has no named sets).
    step_size : float, optional
        ``<BaseStepSize>`` [s]; default the SSD's ``osp:FixedStepAlgorithm baseStepSize``.
    stop_time : float, optional
        ``<EndTime>`` [s]; default the SSD's ``DefaultExperiment stopTime``.

    Returns
    -------
    bytes
        UTF-8 XML. Connections with an ``ssc:LinearTransformation`` become an OSP
        ``<LinearTransformation>`` function with two ``<SignalConnection>``\\ s; plain ones
        are ``<VariableConnection>``\\ s. A component's ``osp:StepSizeHint`` becomes the
        simulator's ``stepSize`` attribute (libcosim decimation).

    Raises
    ------
    ExportError
        If ``parameter_set`` does not exist or no base step size is known.
    """
    values = _set_values(system, parameter_set)
    base_step = step_size if step_size is not None else system.base_step_size
    if base_step is None or not base_step > 0:
        raise ExportError(f"{system.name}: no base step size (give step_size=, or add an "
                          f"osp:FixedStepAlgorithm annotation); got {base_step!r}")
    end = stop_time if stop_time is not None else system.default_experiment.stop_time
    root = etree.Element(f"{{{OSP_STRUCTURE_NS}}}OspSystemStructure",
                         nsmap={None: OSP_STRUCTURE_NS}, version="0.1")

    def sub(parent, tag, text=None, **attrs):
        element = etree.SubElement(parent, f"{{{OSP_STRUCTURE_NS}}}{tag}",
                                   {k: v for k, v in attrs.items() if v is not None})
        if text is not None:
            element.text = text
        return element

    sub(root, "StartTime", _fmt(float(system.default_experiment.start_time or 0.0)))
    if end is not None:
        sub(root, "EndTime", _fmt(float(end)))
    sub(root, "BaseStepSize", _fmt(float(base_step)))
    sub(root, "Algorithm", "fixedStep")
    simulators = sub(root, "Simulators")
    for comp in system.components.values():
        hint = None if comp.step_size_hint is None else _fmt(float(comp.step_size_hint))
        sim = sub(simulators, "Simulator", name=comp.name,
                  source=f"{fmu_dir}/{pathlib.PurePosixPath(comp.source).name}", stepSize=hint)
        if values.get(comp.name):
            initial = sub(sim, "InitialValues")
            for par in values[comp.name]:
                iv = sub(initial, "InitialValue", variable=par.name)
                sub(iv, _OSP_TYPES[par.type], value=_fmt(par.value))
    transformed = [c for c in system.connections if (c.factor, c.offset) != (1.0, 0.0)]
    if transformed:
        functions = sub(root, "Functions")
        for k, con in enumerate(transformed):
            sub(functions, "LinearTransformation", name=f"lt{k}", factor=_fmt(con.factor),
                offset=_fmt(con.offset))
    connections = sub(root, "Connections")
    for con in system.connections:
        if con in transformed:
            k = transformed.index(con)
            into = sub(connections, "SignalConnection")
            sub(into, "Variable", simulator=con.start_element, name=con.start_connector)
            sub(into, "Signal", function=f"lt{k}", name="in")
            out = sub(connections, "SignalConnection")
            sub(out, "Variable", simulator=con.end_element, name=con.end_connector)
            sub(out, "Signal", function=f"lt{k}", name="out")
        else:
            vc = sub(connections, "VariableConnection")
            sub(vc, "Variable", simulator=con.start_element, name=con.start_connector)
            sub(vc, "Variable", simulator=con.end_element, name=con.end_connector)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


@dataclasses.dataclass(frozen=True)
class EngineEvent:
    """A timed variable override as another engine writes it (Ecos XML, libcosim JSON).

    Attributes
    ----------
    time : float
        [s] simulation time at which the value is applied (before the step from that time).
    variable : str
        ``"instance.name"``.
    kind : {"real", "integer", "boolean", "string"}
    value : float or int or bool or str
        Ignored for ``action="reset"``.
    action : {"override", "reset"}
        ``reset`` removes an earlier override (libcosim only; Ecos has no such action).
    """

    time: float
    variable: str
    kind: str
    value: float | int | bool | str
    action: str = "override"


def ecos_scenario(events: Sequence[EngineEvent]) -> bytes:
    """Ecos ``ScenarioConfig`` XML (``ecos simulate --scenarioConfig FILE``) for ``events``.

    Each event is one ``<ecos:action t="..." eps="1e-6">`` with one
    ``<ecos:variable id="inst::name">``. Ecos fires an action in the pre-step of the first step
    whose start time is ``> t`` or within ``eps`` of it; Ecos's clock is an accumulated double
    (2999 steps of 1 ms end at 2.9999999999998), so without ``eps`` an event at 3 s would fire
    one step late.
    """
    root = etree.Element(f"{{{ECOS_SCENARIO_NS}}}Scenario", nsmap={"ecos": ECOS_SCENARIO_NS})
    for event in events:
        if event.action != "override":
            raise ExportError(f"Ecos scenarios only set values; cannot write {event.action!r} "
                              f"of {event.variable} at t = {event.time} s")
        action = etree.SubElement(root, f"{{{ECOS_SCENARIO_NS}}}action",
                                  t=_fmt(float(event.time)), eps=_fmt(ECOS_EVENT_EPS))
        instance, _, name = event.variable.partition(".")
        var = etree.SubElement(action, f"{{{ECOS_SCENARIO_NS}}}variable", id=f"{instance}::{name}")
        etree.SubElement(var, f"{{{ECOS_SCENARIO_NS}}}{event.kind}", value=_fmt(event.value))
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def libcosim_scenario(events: Sequence[EngineEvent], end: float | None = None) -> str:
    """libcosim scenario JSON (``execution.load_scenario`` / ``cosim run --scenario FILE``).

    Every event is an ``override`` (or ``reset``) of ``model``/``variable`` at ``time`` [s],
    applied when a step starting at or after that time commences. ``end`` [s] is the
    scenario's end: libcosim then *removes* every override, so a parameter reverts to its
    initial value; omitting it makes the scenario end right after its last event.
    """
    scenario: dict = {"events": []}
    for e in events:
        entry = {"time": float(e.time), "model": e.variable.partition(".")[0],
                 "variable": e.variable.partition(".")[2], "action": e.action}
        if e.action != "reset":
            entry["value"] = e.value
        scenario["events"].append(entry)
    if end is not None:
        scenario["end"] = float(end)
    return json.dumps(scenario, indent=2)


def ecos_csv_config(signals: Sequence[str] = LOGGED_SIGNALS, decimation: int = 1) -> bytes:
    """Ecos ``CsvConfig`` XML (``--csvConfig FILE``) logging ``signals`` every ``decimation`` steps.

    Ecos matches variable names within the listed components, and prints each value with
    ``std::to_string`` (6 decimals: 5e-7 rad resolution on an angle).
    """
    root = etree.Element(f"{{{ECOS_CSV_NS}}}CsvConfig", nsmap={"ecos": ECOS_CSV_NS},
                         decimationFactor=str(int(decimation)))
    components = etree.SubElement(root, f"{{{ECOS_CSV_NS}}}components")
    by_instance: dict[str, list[str]] = {}
    for signal in signals:
        instance, _, name = signal.partition(".")
        by_instance.setdefault(instance, []).append(name)
    for instance, names in by_instance.items():
        comp = etree.SubElement(components, f"{{{ECOS_CSV_NS}}}component", name=instance)
        for name in names:
            etree.SubElement(comp, f"{{{ECOS_CSV_NS}}}variable", name=name)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


#: Time window [s] within which an Ecos action fires (far below any step, far above the
#: rounding of Ecos's accumulated clock).
ECOS_EVENT_EPS = 1.0e-6
#: Enable time [s] that keeps the controller off for any run (scenario event at t = 0).
CONTROLLER_OFF = 1.0e9
#: Far beyond any run: libcosim's scenario manager removes its overrides once ``end`` has passed.
_LIBCOSIM_SCENARIO_END = 1.0e6


def _enable_events(system: System, parameter_set: str, variable: str,
                   enable_time: float | None) -> list[EngineEvent]:
    """The controller-enable event as two overrides of ``variable`` (a tunable time [s]).

    At t = 0 the enable time is pushed to :data:`CONTROLLER_OFF` (the controller stays off
    whatever the set says); at ``enable_time`` it is set to ``enable_time``, so the controller
    starts there, with its starter ramp measured from that instant, exactly as a run whose
    parameter set had that enable time.
    """
    instance, _, name = variable.partition(".")
    values = {p.name: p for p in _set_values(system, parameter_set).get(instance, ())}
    if name not in values:
        raise ExportError(f"{system.name}: parameter set {parameter_set!r} has no {variable}; "
                          f"cannot write the controller-enable event")
    par = values[name]
    if par.type != "Real":
        raise ExportError(f"{system.name}: {variable} is {par.type}, expected a real time [s]")
    when = float(par.value) if enable_time is None else float(enable_time)
    if not 0.0 <= when < CONTROLLER_OFF:
        raise ExportError(f"{system.name}: {variable} = {when!r}: enable time must be in "
                          f"[0, {CONTROLLER_OFF:g}) s")
    return [EngineEvent(time=0.0, variable=variable, kind="real", value=CONTROLLER_OFF),
            EngineEvent(time=when, variable=variable, kind="real", value=when)]


def export(ssp_path: str | pathlib.Path, out_dir: str | pathlib.Path,
           parameter_set: str = "default", enable_time: float | None = None,
           enable_variable: str = "controller.enable_time",
           stop_time: float | None = None) -> dict[str, pathlib.Path]:
    """Write the run-ready files for other tools (see the module docstring).

    Parameters
    ----------
    ssp_path : str or pathlib.Path
        The SSP 1.0 archive (``build/GyroStabilizer.ssp``).
    out_dir : str or pathlib.Path
        Created if missing; existing files of the same names are replaced.
    parameter_set : str
        Named set written into ``OspSystemStructure.xml`` and whose controller enable time
        the scenario files use.
    enable_time : float, optional
        [s] time of the controller-enable event; default the set's ``enable_variable``.
    enable_variable : str
        ``"instance.parameter"`` the scenario files override (the controller's switch-on
        time [s]; the controller runs for ``t >= enable_time``).
    stop_time : float, optional
        [s] ``<EndTime>`` of the OSP structure; default the SSD's DefaultExperiment stopTime.

    Returns
    -------
    dict of str to pathlib.Path
        ``{"ssp", "osp", "ecos_scenario", "libcosim_scenario", "ecos_csv_config", "readme",
        "fmus"}`` (``fmus`` is the directory holding the ``.fmu`` files).

    Raises
    ------
    ExportError
        If the SSP is an unpacked directory, has no such set, or the set lacks
        ``enable_variable``.
    cosim.ssp.system.SystemValidationError
        If the SSP cannot be read or does not match its FMUs.
    """
    ssp = pathlib.Path(ssp_path)
    if ssp.is_dir():
        raise ExportError(f"{ssp}: export needs the .ssp archive, not an unpacked directory")
    system = load_system(ssp)
    out = pathlib.Path(out_dir)
    fmu_dir = out / "fmus"
    fmu_dir.mkdir(parents=True, exist_ok=True)
    paths = {"ssp": out / ssp.name, "fmus": fmu_dir,
             "osp": out / "OspSystemStructure.xml",
             "ecos_scenario": out / "ecos_scenario.xml",
             "libcosim_scenario": out / "libcosim_scenario.json",
             "ecos_csv_config": out / "ecos_csv_config.xml",
             "readme": out / "README.txt"}
    shutil.copyfile(ssp, paths["ssp"])
    for comp in system.components.values():
        if comp.fmu_path is None:
            raise ExportError(f"{ssp}: component {comp.name!r}: FMU {comp.source!r} not found")
        shutil.copyfile(comp.fmu_path, fmu_dir / pathlib.PurePosixPath(comp.source).name)
    paths["osp"].write_bytes(osp_system_structure(system, "fmus", parameter_set,
                                                  stop_time=stop_time))
    events = _enable_events(system, parameter_set, enable_variable, enable_time)
    paths["ecos_scenario"].write_bytes(ecos_scenario(events))
    paths["libcosim_scenario"].write_text(libcosim_scenario(events, end=_LIBCOSIM_SCENARIO_END))
    paths["ecos_csv_config"].write_bytes(ecos_csv_config())
    step = system.base_step_size
    stop = stop_time if stop_time is not None else system.default_experiment.stop_time
    paths["readme"].write_text(_README.format(
        ssp=ssp.name, set=parameter_set, step=step, stop=stop, enable=events[-1].time,
        variable=enable_variable))
    return paths


_README = """\
Run-ready files exported from {ssp} (parameter set '{set}'; base step {step} s; stop {stop} s).
The controller-enable event switches {variable} to {enable} s.

libcosim (Python):
  from libcosimpy.CosimExecution import CosimExecution
  ex = CosimExecution.from_ssp_file("{ssp}")       # uses the SSD's osp:FixedStepAlgorithm
  # or: CosimExecution.from_osp_config_file("OspSystemStructure.xml")
cosim-cli:
  cosim run OspSystemStructure.xml --duration {stop} --scenario libcosim_scenario.json
ecos CLI (needs Debian libtbb12; no LD_PRELOAD with the gyrostab shim):
  ecos simulate --path {ssp} --stepSize {step} --stopTime {stop} --parameterSet {set} \\
      --csvConfig ecos_csv_config.xml --scenarioConfig ecos_scenario.xml
fmpy (parameters must be passed by hand, see docs/interop.md):
  python -m fmpy.ssp.simulate {ssp} --stop-time {stop}
The FMUs need Python 3.11 with the packages in each FMU's resources/requirements.txt; set
GYROSTAB_LIBPYTHON to libpython3.11.so if the host cannot find it.
"""


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m cosim.ssp.export SSP --out DIR [--set NAME] [--enable-time T]``."""
    summary = (export.__doc__ or "").split("\n")[0]
    parser = argparse.ArgumentParser(prog="cosim export", description=summary)
    add_arguments(parser)
    args = parser.parse_args(argv)
    return run_from_args(args)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``export`` options to ``parser`` (for the ``python -m cosim`` sub-command)."""
    parser.add_argument("ssp", help="SSP 1.0 archive, e.g. build/GyroStabilizer.ssp")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--set", dest="parameter_set", default="default",
                        help="parameter set for OspSystemStructure.xml and the scenario")
    parser.add_argument("--enable-time", type=float, default=None,
                        help="controller-enable time [s] (default: the set's value)")
    parser.add_argument("--enable-variable", default="controller.enable_time")
    parser.add_argument("--stop-time", type=float, default=None)


def run_from_args(args: argparse.Namespace) -> int:
    """Run :func:`export` from parsed arguments; print the written paths; return 0."""
    paths = export(args.ssp, args.out, parameter_set=args.parameter_set,
                   enable_time=args.enable_time, enable_variable=args.enable_variable,
                   stop_time=args.stop_time)
    for key, path in paths.items():
        print(f"{key:18s} {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
