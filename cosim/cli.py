"""Command line of the co-simulation master: ``python -m cosim {run,info,validate,...}``.

Commands
--------
``run [SSP] [options]``
    Simulate a system, write ``DIR/results.csv``, ``DIR/summary.json`` and PNG plots
    (``roll.png``, ``precession.png``, ``spectra.png``), and print the run summary. Without
    ``SSP`` the project's own ``build/GyroStabilizer.ssp`` is used (built first when missing or
    older than its sources) with the thesis default case: identified rig, LQR, 1000 rpm,
    Pierson-Moskowitz sea, 180 s, controller on at 40 s. Unless ``--no-baseline``, the same
    system and set is run a second time with ``controller.mode = "off"`` (the undamped roll
    in the same sea), which the power ratio needs.
``info SSP``
    Components and their FMUs, variables (inputs / outputs / parameters with units and start
    values), connections, parameter sets and the default experiment.
``validate SSP``
    Load and validate; print every problem; exit status 2 if there is any.
``export`` / ``report`` / ``sweep`` / ``tune`` / ``size``
    Forwarded to ``cosim.export.main`` and the thesis studies ``cosim.studies.<name>.main``
    when those modules exist (their own ``--help`` describes them).

Exit status: 0 success, 1 simulation error, 2 usage error or invalid system, 130 / 143 when
``run`` was stopped by SIGINT / SIGTERM (at the next step boundary; the rows up to there are
kept in ``results.csv`` and ``summary.json`` says ``interrupted``). Errors are one line naming
the instance and variable; ``--debug`` adds the Python traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.util
import math
import os
import signal
import sys
import time as _time
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

__all__ = [
    "EXIT_OK",
    "EXIT_SIMULATION_ERROR",
    "EXIT_USAGE",
    "REPO_ROOT",
    "DEFAULT_BUILD_DIR",
    "UsageError",
    "RunPlan",
    "BaselineJob",
    "build_parser",
    "plan_run",
    "ensure_default_system",
    "parse_param",
    "main",
]

EXIT_OK = 0
EXIT_SIMULATION_ERROR = 1
EXIT_USAGE = 2

#: Repository root (the directory holding ``build_fmus.py``).
REPO_ROOT = Path(__file__).resolve().parents[1]
#: Where ``python -m cosim run`` without an SSP looks for / builds the project's system.
DEFAULT_BUILD_DIR = REPO_ROOT / "build"
#: File name of the project's system.
SSP_NAME = "GyroStabilizer.ssp"
#: Thesis default case (scenario / SSP parameter-set name).
DEFAULT_SET = "default"
#: Subcommands implemented in other modules of the package (``<module>.main(argv)``).
DELEGATED_COMMANDS = {
    "export": "export the SSP for libcosim / Ecos / cosim-cli (cosim.export)",
    "report": "run the thesis scenarios and write a report (cosim.studies.report)",
    "sweep": "parameter sweeps (cosim.studies.sweep)",
    "tune": "tune controller gains over sea states (cosim.studies.tune)",
    "size": "size a gyro for a boat and a design sea (cosim.studies.size)",
}
#: The module of each delegated subcommand.
DELEGATED_MODULES = {name: "cosim.export" if name == "export" else f"cosim.studies.{name}"
                     for name in DELEGATED_COMMANDS}
ALGORITHMS = ("jacobi", "gauss-seidel", "iterative")
_FMU_SOURCE_PATTERNS = ("fmus/**/*.py", "fmus/**/*.c", "src/gyrostab/**/*.py",
                        "src/gyrostab/data/*")


class UsageError(Exception):
    """Bad command-line input (exit status 2); the message is printed as one line."""


# ----------------------------------------------------------------------------- build
def _sources_mtime(root: Path = REPO_ROOT) -> float:
    """Newest modification time [s since epoch] of the files the FMUs are built from."""
    paths = [root / "build_fmus.py"]
    for pattern in _FMU_SOURCE_PATTERNS:
        paths.extend(root.glob(pattern))
    return max((p.stat().st_mtime for p in paths if p.exists()), default=0.0)


def _load_builder(root: Path = REPO_ROOT) -> Any:
    path = root / "build_fmus.py"
    if not path.exists():
        raise UsageError(f"no SSP given and {path} does not exist to build the default system")
    spec = importlib.util.spec_from_file_location("build_fmus", path)
    if spec is None or spec.loader is None:
        raise UsageError(f"{path} cannot be imported to build the default system")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def ensure_default_system(
    build_dir: Path = DEFAULT_BUILD_DIR, *, stream: TextIO | None = None
) -> Path:
    """Return ``build_dir/GyroStabilizer.ssp``, building the FMUs first if needed.

    The system is (re)built with ``build_fmus.build_all(build_dir)`` when the SSP is missing
    or older than any of its sources (``build_fmus.py``, ``fmus/``, ``src/gyrostab/``).

    Parameters
    ----------
    build_dir : Path
        Build directory (default ``<repo>/build``).
    stream : text stream, optional
        Where to say that a build happens (default ``sys.stderr``).
    """
    stream = stream if stream is not None else sys.stderr
    ssp = Path(build_dir) / SSP_NAME
    if ssp.exists() and ssp.stat().st_mtime >= _sources_mtime():
        return ssp
    reason = "missing" if not ssp.exists() else "older than its sources"
    print(f"{ssp} is {reason}: building the FMUs ...", file=stream, flush=True)
    _load_builder().build_all(Path(build_dir))
    if not ssp.exists():
        raise UsageError(f"build_fmus.build_all did not produce {ssp}")
    return ssp


# ----------------------------------------------------------------------------- parsing
def parse_param(text: str, system: Any = None) -> tuple[str, Any]:
    """Parse ``--param INSTANCE.VARIABLE=VALUE``.

    Parameters
    ----------
    text : str
        E.g. ``"gyro.target_spin_speed=157.08"``, ``"controller.mode=off"``.
    system : cosim.System, optional
        When given, the variable must exist and the value is converted to its FMI type
        (Real, Integer, Boolean, String); otherwise numbers / true / false are guessed.

    Returns
    -------
    (str, value)

    Raises
    ------
    UsageError
        Malformed text, unknown instance or variable, or a value of the wrong type.
    """
    name, sep, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    instance, dot, variable = name.partition(".")
    if not sep or not dot or not instance or not variable or raw == "":
        raise UsageError(f"--param {text!r}: expected INSTANCE.VARIABLE=VALUE")
    if system is None:
        return name, _guess_value(raw)
    try:
        _component, var = system.variable(name)
    except KeyError as exc:
        raise UsageError(f"--param {text}: {exc.args[0]}") from None
    if var.causality not in ("parameter", "input"):
        raise UsageError(
            f"--param {text}: {name} has causality {var.causality!r}; only parameters and "
            f"inputs can be set"
        )
    from .system import parse_value

    try:
        return name, parse_value(var.type, raw)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"--param {text}: {name} is {var.type}: {exc}") from None


def _guess_value(raw: str) -> Any:
    low = raw.lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(raw)
        except ValueError:
            pass
    return raw


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m cosim`` argument parser."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the Python traceback of an error")
    parser = argparse.ArgumentParser(
        prog="python -m cosim",
        description="Co-simulation master for the gyrostabilizer FMUs (SSP 1.0 systems).",
        epilog="Exit status: 0 ok, 1 simulation error, 2 usage error / invalid system.",
    )
    parser.add_argument("--debug", action="store_true", default=False,
                        help="show the Python traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser(
        "run", parents=[common], help="simulate a system and summarise the run",
        description="Simulate an SSP system; write results.csv, summary.json and plots. "
                    "Without SSP: the thesis default case on build/GyroStabilizer.ssp.")
    run.add_argument("ssp", nargs="?", type=Path, metavar="SSP",
                     help=".ssp archive, unpacked SSP directory or .ssd file")
    run.add_argument("--set", dest="parameter_set", metavar="NAME",
                     help="SSP parameter set (default: the thesis default case without SSP, "
                          "else the first set of each component)")
    run.add_argument("--param", action="append", default=[], metavar="INST.VAR=VALUE",
                     help="override a parameter (repeatable)")
    run.add_argument("--stop-time", type=_positive_float, metavar="T",
                     help="end time [s] (default: scenario / DefaultExperiment)")
    run.add_argument("--step", type=_positive_float, metavar="H",
                     help="communication step [s] (default: the SSP's base step)")
    run.add_argument("--algorithm", choices=ALGORITHMS, default="jacobi",
                     help="coupling algorithm (default jacobi)")
    run.add_argument("--scenario", type=Path, metavar="FILE",
                     help="scenario file of timed events (JSON or TOML)")
    run.add_argument("--event", action="append", default=[], metavar="T:INST.VAR=VALUE",
                     help="timed event, e.g. 60:sensor.roll_meas=0 (repeatable)")
    run.add_argument("--record", action="append", default=None, metavar="PATTERN",
                     help="glob of variables to record, e.g. 'ship.*' (repeatable; "
                          "default all signals)")
    run.add_argument("--out", type=Path, metavar="DIR",
                     help="output directory (default results/<set>)")
    run.add_argument("--no-plot", action="store_true", help="do not write PNG plots")
    run.add_argument("--seeds", type=_positive_int, default=1, metavar="N",
                     help="run N seeds (wave.seed = sensor.seed = the set's seed, 1, 2, ...) "
                          "into DIR/seed_<s>/ and print mean ± sd (cosim.seeds)")
    run.add_argument("--no-baseline", action="store_true",
                     help="skip the undamped baseline run (no power ratio)")

    info = sub.add_parser("info", parents=[common], help="describe a system")
    info.add_argument("ssp", type=Path, metavar="SSP")
    validate = sub.add_parser("validate", parents=[common],
                              help="validate a system, list every problem")
    validate.add_argument("ssp", type=Path, metavar="SSP")

    for name, help_text in DELEGATED_COMMANDS.items():
        if importlib.util.find_spec(DELEGATED_MODULES[name]) is not None:  # listed if present
            sub.add_parser(name, help=help_text, add_help=False)
    return parser


# ----------------------------------------------------------------------------- errors
def _one_line(exc: BaseException) -> str:
    """A single-line description of an error, naming instance / variable where known."""
    from .system import SystemValidationError

    if isinstance(exc, SystemValidationError):
        return f"invalid system {exc.source}: {len(exc.problems)} problem(s): " + "; ".join(
            exc.problems)
    lines = [line.strip().removeprefix("- ") for line in str(exc).splitlines() if line.strip()]
    head = lines[0] if lines else type(exc).__name__
    log = getattr(exc, "log", None)
    if log:
        # An FMU error: the FMU's last log line carries "<block>.<name> = <value>: <reason>".
        head += f" -- {str(log[-1]).strip()}"
    elif len(lines) > 1:  # a header and a list of problems: keep them all on the line
        head += " " + "; ".join(lines[1:])
    if isinstance(exc, KeyError) and exc.args:
        head = str(exc.args[0])
    return head


def _is_usage_error(exc: BaseException) -> bool:
    from .system import SystemValidationError

    if isinstance(exc, (UsageError, SystemValidationError)):
        return True
    try:
        from .manipulators import ScenarioError
    except ImportError:  # pragma: no cover
        return False
    return isinstance(exc, ScenarioError)


# ----------------------------------------------------------------------------- info
def _format_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def describe_system(system: Any) -> str:
    """Human-readable description of a loaded system (what ``info`` prints)."""
    lines = [f"system {system.name}  ({system.source})"]
    exp = system.default_experiment
    stop = "-" if exp.stop_time is None else f"{exp.stop_time:g} s"
    step = "-" if system.base_step_size is None else f"{system.base_step_size:g} s"
    lines.append(f"default experiment: start {exp.start_time:g} s, stop {stop}, base step {step}")
    lines.append("")
    lines.append(f"components ({len(system.components)}):")
    for comp in system.components.values():
        hint = "" if comp.step_size_hint is None else f", step hint {comp.step_size_hint:g} s"
        lines.append(f"  {comp.name}: {comp.source} (model {comp.model_identifier}{hint})")
        groups: dict[str, list[Any]] = {"input": [], "output": [], "parameter": []}
        for var in comp.variables.values():
            if var.causality in groups:
                groups[var.causality].append(var)
        for causality, variables in groups.items():
            if not variables:
                continue
            lines.append(f"    {causality}s:")
            width = max(len(v.name) for v in variables)
            for var in variables:
                unit = f"[{var.unit}]" if var.unit else ""
                start = _format_value(var.start)
                start_text = f" = {start}" if start and causality == "parameter" else ""
                line = f"      {var.name:<{width}}  {var.type:<7}  {unit:<12}{start_text}"
                lines.append(line.rstrip())
    lines.append("")
    lines.append(f"connections ({len(system.connections)}):")
    for conn in system.connections:
        lines.append(f"  {conn}")
    names = system.parameter_set_names
    lines.append("")
    lines.append(f"parameter sets ({len(names)}): {', '.join(names) if names else '-'}")
    return "\n".join(lines)


def _cmd_info(args: argparse.Namespace, out: TextIO) -> int:
    from .ssp import load_system

    print(describe_system(load_system(args.ssp)), file=out)
    return EXIT_OK


def _cmd_validate(args: argparse.Namespace, out: TextIO) -> int:
    from .ssp import load_system
    from .system import SystemValidationError

    try:
        system = load_system(args.ssp)
    except SystemValidationError as exc:
        print(f"{args.ssp}: {len(exc.problems)} problem(s)", file=out)
        for problem in exc.problems:
            print(f"  - {problem}", file=out)
        return EXIT_USAGE
    print(f"{args.ssp}: valid ({len(system.components)} components, "
          f"{len(system.connections)} connections, "
          f"{len(system.parameter_set_names)} parameter sets)", file=out)
    return EXIT_OK


# ----------------------------------------------------------------------------- run
def _enable_time(system: Any, set_name: str | None, params: Mapping[str, Any],
                 events: Sequence[Any]) -> float | None:
    """When the controller switches on [s]: --param / event > parameter set > FMU start."""
    key = "controller.enable_time"
    for event in events:
        if getattr(event, "target", None) == key and getattr(event, "action", "set") == "set":
            return float(event.value)
    if key in params:
        return float(params[key])
    try:
        _comp, var = system.variable(key)
    except KeyError:
        return None
    value = system.parameter_values(set_name).get("controller", {}).get("enable_time", var.start)
    return None if value is None else float(value)


def _has_variable(system: Any, name: str) -> bool:
    try:
        system.variable(name)
    except KeyError:
        return False
    return True


def _progress_bar(label: str, start: float, stop: float | None) -> Any:
    from .progress import ProgressBar

    if stop is None or not stop > start:
        return None
    return ProgressBar(stop, start, label=label)


class BaselineError(RuntimeError):
    """The undamped baseline run failed (exit status 1); the message names the cause."""


def _baseline_worker_init(tmp: str, parent: int) -> None:
    """Child-process set-up: temporary files under the parent's ``tmp`` (the parent removes
    it, even after killing the child), Ctrl-C ignored (the parent stops the child), and exit
    when the parent is gone."""
    import tempfile
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["TMPDIR"] = tmp
    tempfile.tempdir = tmp

    def watch() -> None:
        while os.getppid() == parent:
            _time.sleep(0.5)
        os._exit(3)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def _baseline_worker(ssp: str, events: list[Any], kwargs: dict[str, Any]) -> tuple:
    """Child-process body of :class:`BaselineJob`: simulate, return plain picklable data."""
    # Submodule imports: they work even where ``cosim`` resolves as a namespace package.
    from cosim.manipulators import Scenario
    from cosim.run import simulate

    try:
        scenario = Scenario(events, name="baseline") if events else None
        result = simulate(ssp, scenario=scenario, **kwargs)
    except Exception as exc:  # exceptions with custom __init__ do not unpickle: send text
        return ("error", _one_line(exc))
    return ("ok", result.time, list(result.names), result.data, result.meta, result.logs)


class BaselineJob:
    """The undamped baseline run (``controller.mode = "off"``), in a separate process.

    On a machine with two or more cores the baseline runs in parallel with the damped
    run, so ``run`` costs about one simulation's wall time instead of two. A separate
    interpreter also keeps the two runs' FMU instances (and pythonfmu's embedded-module
    state) apart. On a single core the child runs after the damped run.

    Parameters
    ----------
    ssp : Path
        The system file (the child loads it itself).
    events : list of Event
        Scenario events (the same as the damped run: the same sea).
    **kwargs
        Passed to :func:`cosim.simulate` (``parameter_set``, ``params``, ``stop_time``, ...).
    """

    def __init__(self, ssp: Path, *, events: Sequence[Any] = (), **kwargs: Any) -> None:
        import multiprocessing

        from .archive import temp_dir

        self._context = multiprocessing.get_context("spawn")
        self._tmp = temp_dir("baseline")
        # SIG_IGN survives exec: the child ignores a Ctrl-C sent to the whole process group
        # from its first instruction on (its Python then installs no KeyboardInterrupt).
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            self._pool = self._context.Pool(1, initializer=_baseline_worker_init,
                                            initargs=(str(self._tmp), os.getpid()))
        finally:
            signal.signal(signal.SIGINT, previous)
        self._parallel = (os.cpu_count() or 1) >= 2
        self._args = (str(ssp), list(events), dict(kwargs))
        self._job = self._pool.apply_async(_baseline_worker, self._args) if (
            self._parallel) else None

    def result(self) -> Any:
        """Wait for the run and return its :class:`cosim.SimulationResult`.

        Raises
        ------
        BaselineError
            If the baseline simulation failed.
        """
        from .result import SimulationResult

        job = self._job
        if job is None:  # one core: run it now, still in the child process
            job = self._pool.apply_async(_baseline_worker, self._args)
        from .interrupt import check

        if not job.ready():
            print("waiting for the baseline run (controller off) ...", file=sys.stderr,
                  flush=True)
        while not job.ready():  # a short wait at a time: a stop request ends the wait
            job.wait(0.1)
            check()
        reply = job.get()
        if reply[0] == "error":
            raise BaselineError(f"baseline run (controller.mode = off): {reply[1]}")
        _, time, names, data, meta, logs = reply
        return SimulationResult(time, names, data, meta, logs)

    def close(self) -> None:
        """Stop the child process (also when the damped run failed) and remove its files."""
        from .archive import remove_temp_dir

        try:
            self._pool.terminate()
            self._pool.join()
        finally:
            remove_temp_dir(self._tmp)


@dataclasses.dataclass
class RunPlan:
    """Everything ``run`` decided from its arguments before simulating.

    Attributes
    ----------
    ssp : Path
        The system file.
    system : cosim.System
        The loaded, validated system.
    set_name : str or None
        SSP parameter set (``None``: the first set of each component).
    params : dict
        ``--param`` overrides, converted to the variables' FMI types.
    events : list of Event
        ``--scenario`` file events followed by ``--event`` ones.
    thesis_case : gyrostab.parameters.ThesisCase or None
        The thesis scenario the set names (window, stop time, thesis figures).
    start_time, stop_time : float
        Simulated interval [s].
    out_dir : Path
        Output directory.
    simulate_options : dict
        ``parameter_set``, ``step_size``, ``algorithm``, ``stop_time`` for
        :func:`cosim.simulate` (the same for the damped and the baseline run).
    record : tuple of str
        Recorder patterns of the damped run.
    """

    ssp: Path
    system: Any
    set_name: str | None
    params: dict[str, Any]
    events: list[Any]
    thesis_case: Any
    start_time: float
    stop_time: float | None
    out_dir: Path
    simulate_options: dict[str, Any]
    record: tuple[str, ...]

    def scenario(self, name: str = "run") -> Any:
        """A fresh :class:`cosim.Scenario` of the events (a scenario keeps state while it
        runs, so every run gets its own), or ``None``."""
        from .manipulators import Scenario

        return Scenario(self.events, name=name) if self.events else None


def plan_run(args: argparse.Namespace) -> RunPlan:
    """Load the system and check every ``run`` argument against it.

    Raises
    ------
    UsageError, SystemValidationError, ScenarioError
        Unknown set, parameter or event target, malformed values (exit status 2).
    """
    from . import summary as summary_mod
    from .manipulators import load_scenario, parse_event
    from .ssp import load_system

    ssp = args.ssp if args.ssp is not None else ensure_default_system()
    system = load_system(ssp)
    set_name = args.parameter_set
    if set_name is None and args.ssp is None:
        set_name = DEFAULT_SET
    if set_name and set_name not in system.parameter_set_names:
        available = ", ".join(system.parameter_set_names) or "none"
        raise UsageError(f"--set {set_name}: system {system.name!r} has no such parameter "
                         f"set (available: {available})")
    params = dict(parse_param(p, system) for p in args.param)
    if args.scenario is not None and not args.scenario.is_file():
        raise UsageError(f"--scenario {args.scenario}: no such file")
    events = list(load_scenario(args.scenario).events) if args.scenario is not None else []
    events += [parse_event(e) for e in args.event]
    for event in events:
        if not _has_variable(system, event.target):
            raise UsageError(f"event at t = {event.time:g} s: no variable {event.target!r} in "
                             f"system {system.name!r}")
    thesis_case = summary_mod.scenario_for(set_name) if (
        (set_name or DEFAULT_SET) in system.parameter_set_names) else None
    stop_time = args.stop_time
    if stop_time is None and thesis_case is not None:
        stop_time = float(thesis_case.stop_time)
    if stop_time is None:
        stop_time = system.default_experiment.stop_time
    record = tuple(args.record) if args.record else ("*",)
    if args.record:  # the summary and the plots need roll and precession whatever is asked
        record += tuple(n for n in (summary_mod.ROLL, summary_mod.PRECESSION)
                        if _has_variable(system, n) and n not in record)
    out_dir = args.out if args.out is not None else Path("results") / (set_name or "default")
    _check_run_edges(system, args.step, system.default_experiment.start_time, stop_time,
                     events, record, out_dir)
    return RunPlan(
        ssp=Path(ssp), system=system, set_name=set_name, params=params, events=events,
        thesis_case=thesis_case, start_time=system.default_experiment.start_time,
        stop_time=stop_time,
        out_dir=out_dir,
        simulate_options=dict(parameter_set=set_name or None, step_size=args.step,
                              algorithm=args.algorithm, stop_time=stop_time),
        record=record,
    )


#: Largest share of the physical memory the recorder may preallocate before ``run`` refuses.
_RECORD_MEMORY_SHARE = 0.5


def _physical_memory() -> int | None:
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def _check_run_edges(system: Any, step: float | None, start: float, stop: float | None,
                     events: Sequence[Any], record: Sequence[str], out_dir: Path) -> None:
    """Usage errors found before anything runs: step vs. run length, step count vs. memory,
    step vs. the FMUs' step-size hints, events outside the run, unmatched ``--record``
    patterns, an ``--out`` that is not a directory."""
    from .observers import select_variables
    from .schedule import decimation_factors

    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out {out_dir}: exists and is not a directory")
    blocker = next((p for p in out_dir.parents if p.exists() and not p.is_dir()), None)
    if blocker is not None:
        raise UsageError(f"--out {out_dir}: {blocker} is a file, not a directory")
    try:
        names = select_variables(list(system.components.values()), record)
    except KeyError as exc:
        raise UsageError(f"--record: {exc.args[0]} in system {system.name!r}") from None
    h = step if step is not None else system.base_step_size
    if stop is not None and not stop > start:
        raise UsageError(f"--stop-time {stop:g}: must be after the start time {start:g} s")
    if h is not None and stop is not None:
        if h > stop - start:
            raise UsageError(f"--step {h:g}: longer than the run ({start:g} s to {stop:g} s)")
        ratio = (stop - start) / h
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise UsageError(f"--step {h:g}: the run from {start:g} s to {stop:g} s is "
                             f"{ratio:.6g} steps, not a whole number (it would end at "
                             f"{start + math.ceil(ratio) * h:g} s)")
        steps = round(ratio)
        need = (steps + 2) * (len(names) + 1) * 8
        memory = _physical_memory()
        if memory is not None and need > _RECORD_MEMORY_SHARE * memory:
            raise UsageError(
                f"--step {h:g}: {steps:.3g} steps from {start:g} s to {stop:g} s; recording "
                f"{len(names)} variables would take {need / 2**30:.3g} GiB of the "
                f"{memory / 2**30:.3g} GiB of memory (use a larger step or fewer --record)")
    if h is not None:
        hints = {c.name: c.step_size_hint for c in system.components.values()}
        try:
            decimation_factors(h, hints)
        except ValueError as exc:
            raise UsageError(f"--step {h:g}: {exc}") from None
    for event in events:
        if event.time < start or (stop is not None and event.time >= stop):
            raise UsageError(f"event at t = {event.time:g} s ({event.target}): outside the "
                             f"run, which steps from {start:g} s to {stop:g} s")


def _start_baseline(plan: RunPlan) -> BaselineJob | None:
    """Start the undamped run of the same sea (same set, ``controller.mode = "off"``)."""
    from . import summary as summary_mod

    if not (_has_variable(plan.system, "controller.mode")
            and _has_variable(plan.system, summary_mod.ROLL)):
        print("note: no controller.mode / ship.roll in this system; skipping the baseline",
              file=sys.stderr)
        return None
    params = {**plan.params, "controller.mode": "off"}
    # same sea, controller off: an event switching the controller on is left out
    events = [e for e in plan.events if e.target != "controller.mode"]
    record = tuple(n for n in (summary_mod.ROLL, summary_mod.PRECESSION)
                   if _has_variable(plan.system, n))
    return BaselineJob(plan.ssp, params=params, events=events, record=record,
                       **plan.simulate_options)


def _simulate_both(plan: RunPlan, with_baseline: bool) -> tuple[Any, Any]:
    """The damped run (in this process, with a progress bar) and the baseline (child)."""
    from .run import simulate

    baseline_job = _start_baseline(plan) if with_baseline else None
    try:
        bar = _progress_bar("run", plan.start_time, plan.stop_time)
        ok = False
        try:
            # out_dir: the master writes results.csv + meta.json, partially even on failure.
            result = simulate(plan.system, params=plan.params, scenario=plan.scenario(),
                              record=plan.record, out_dir=plan.out_dir, progress=bar,
                              **plan.simulate_options)
            ok = True
        finally:
            if bar is not None:
                bar.close(final_line=ok)
        try:
            baseline = baseline_job.result() if baseline_job is not None else None
        except BaseException as exc:
            from .interrupt import StopRequested

            if isinstance(exc, StopRequested):  # the damped run is complete and kept
                exc.time = result.time[-1] if len(result.time) else plan.start_time
                exc.partial_result = result  # type: ignore[attr-defined]
            raise
    finally:
        if baseline_job is not None:
            baseline_job.close()
    return result, baseline


#: Files ``run`` writes into its output directory (stale ones are removed before a run).
RUN_OUTPUTS = ("results.csv", "results.csv.part", "meta.json", "summary.json",
               "baseline.csv", "roll.png", "precession.png", "spectra.png")


def _prepare_out_dir(out_dir: Path) -> None:
    """Create the output directory and remove the previous run's outputs from it."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out_dir}: {exc.strerror or exc}") from None
    for name in RUN_OUTPUTS:
        (out_dir / name).unlink(missing_ok=True)


def _summary_of(plan: RunPlan, result: Any, baseline: Any) -> dict[str, Any]:
    from . import summary as summary_mod

    try:
        summary = summary_mod.summarize(result, baseline=baseline, scenario=plan.thesis_case)
    except Exception as exc:  # an interrupted run may be too short for the figures
        if result.meta.get("interrupted") is None:
            raise
        summary = {"completed": False, "figures_error": _one_line(exc)}
    summary["system"] = str(plan.ssp)
    summary["parameter_set"] = plan.set_name or None
    summary["params"] = dict(plan.params)
    summary["events"] = [f"{e.time:g}:{e.target} {e.action} {e.value!r}" for e in plan.events]
    summary["interrupted"] = result.meta.get("interrupted")
    return summary


def _write_summary(summary: dict[str, Any], path: Path) -> Path:
    from . import summary as summary_mod
    from .results_file import atomic_target

    with atomic_target(path) as tmp:
        summary_mod.write_summary(summary, tmp)
    return path


def _write_plots(plan: RunPlan, result: Any, baseline: Any, summary: dict[str, Any]
                 ) -> list[Path]:
    import tempfile

    from .plots import plot_run

    window = tuple(summary["window"]) if summary.get("window") else None
    enable = _enable_time(plan.system, plan.set_name, plan.params, plan.events)
    with tempfile.TemporaryDirectory(dir=plan.out_dir, prefix=".plots-") as tmp:
        made = plot_run(result, tmp, baseline=baseline, enable_time=enable, window=window)
        final = []
        for path in made:  # each plot appears complete or not at all
            os.replace(path, plan.out_dir / Path(path).name)
            final.append(plan.out_dir / Path(path).name)
    return final


def _interrupted(plan: RunPlan, stop: Any) -> int:
    """Keep what the stopped run recorded; one line on stderr; exit 130 / 143."""
    from .interrupt import exit_status, signal_name
    from .observers import select_variables
    from .results_file import atomic_write_text, csv_header, result_rows

    partial = getattr(stop, "partial_result", None)
    when = stop.time if stop.time is not None else plan.start_time
    interrupted = {"signal": signal_name(stop.signum), "time": when}
    plan.out_dir.mkdir(parents=True, exist_ok=True)
    csv = plan.out_dir / "results.csv"
    if not csv.exists():  # stopped before the first step: the columns, no rows
        names = select_variables(list(plan.system.components.values()), plan.record)
        atomic_write_text(csv, csv_header(names) + "\n")
    rows = result_rows(csv)
    if partial is not None:
        partial.meta.setdefault("interrupted", interrupted)
        summary = _summary_of(plan, partial, None)
    else:
        summary = {"completed": False, "system": str(plan.ssp),
                   "parameter_set": plan.set_name or None, "interrupted": interrupted}
    _write_summary(summary, plan.out_dir / "summary.json")
    print(f"interrupted at t = {when:g} s; {rows} rows kept in {csv}", file=sys.stderr)
    return exit_status(stop.signum)


def _cmd_run(args: argparse.Namespace, out: TextIO) -> int:
    from . import summary as summary_mod
    from .interrupt import StopRequested, catch_signals, check, exit_status, requested

    if args.seeds > 1:
        from .seeds import run_cosim_seeds

        return run_cosim_seeds(args, out)

    with catch_signals():
        plan = plan_run(args)
        try:
            check(plan.start_time)
            _prepare_out_dir(plan.out_dir)
            result, baseline = _simulate_both(plan, with_baseline=not args.no_baseline)
        except StopRequested as stop:
            return _interrupted(plan, stop)
        # From here on signals only set the flag: every file below is written atomically.
        written = [plan.out_dir / "results.csv", plan.out_dir / "meta.json"]
        if baseline is not None:
            written.append(baseline.to_csv(plan.out_dir / "baseline.csv"))
        summary = _summary_of(plan, result, baseline)
        written.append(_write_summary(summary, plan.out_dir / "summary.json"))
        if not args.no_plot:
            written += _write_plots(plan, result, baseline, summary)
        print(summary_mod.format_summary(summary), file=out)
        print("wrote " + ", ".join(str(p) for p in written), file=out)
        signum = requested()
        if signum is not None:
            print(f"interrupted while writing the results; the run was complete and every "
                  f"file is whole ({len(result.time)} rows in {written[0]})", file=sys.stderr)
            return exit_status(signum)
    return EXIT_OK


# ----------------------------------------------------------------------------- main
_COMMANDS: dict[str, Callable[[argparse.Namespace, TextIO], int]] = {
    "run": _cmd_run,
    "info": _cmd_info,
    "validate": _cmd_validate,
}


def _default_signals() -> None:
    """Python's own SIGINT / SIGTERM behaviour (``cosim/__init__`` sets a flag handler for
    ``python -m cosim``); a signal that came meanwhile is delivered now."""
    from . import interrupt

    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signum = interrupt.requested()
    if signum is not None:
        interrupt.reset()
        signal.raise_signal(signum)


def _delegate(name: str, argv: Sequence[str]) -> int:
    try:
        module = importlib.import_module(DELEGATED_MODULES[name])
    except ModuleNotFoundError as exc:
        if exc.name == DELEGATED_MODULES[name]:
            print(f"error: the {name!r} command is not available (no module "
                  f"{DELEGATED_MODULES[name]})", file=sys.stderr)
            return EXIT_USAGE
        raise
    entry = getattr(module, "main", None)
    if entry is None:
        print(f"error: cosim.{name} has no main(argv)", file=sys.stderr)
        return EXIT_USAGE
    try:
        return int(entry(list(argv)) or 0)
    except SystemExit as exc:  # their argparse: --help or a usage error
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE


def main(argv: Sequence[str] | None = None, *, out: TextIO | None = None) -> int:
    """Run the command line; return the exit status (0 ok, 1 simulation error, 2 usage).

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).
    out : text stream, optional
        Where normal output goes (default ``sys.stdout``); errors go to ``sys.stderr``.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    out = out if out is not None else sys.stdout
    # Delegated commands take their own options: forward everything after the name.
    first = next((i for i, a in enumerate(argv) if not a.startswith("-")), None)
    if first is not None and argv[first] in DELEGATED_COMMANDS:
        _default_signals()
        return _delegate(argv[first], argv[first + 1:])
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help(out)
        return EXIT_USAGE
    if args.command != "run":  # stop requests as a flag are for `run` only
        _default_signals()
    debug = bool(getattr(args, "debug", False))
    started = _time.perf_counter()
    try:
        return _COMMANDS[args.command](args, out)
    except KeyboardInterrupt:
        print(f"interrupted after {_time.perf_counter() - started:.1f} s", file=sys.stderr)
        return 130
    except Exception as exc:  # one clear line; the traceback only with --debug
        if debug:
            traceback.print_exc()
        code = EXIT_USAGE if _is_usage_error(exc) else EXIT_SIMULATION_ERROR
        kind = "usage error" if code == EXIT_USAGE else "simulation error"
        print(f"{kind}: {_one_line(exc)}", file=sys.stderr)
        return code
