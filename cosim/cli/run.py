"""The ``run`` command: plan from the arguments, simulate (with the baseline), write the files.

:func:`plan_run` checks every argument against the loaded system before anything runs
(usage errors: exit status 2). :func:`run_command` writes ``DIR/results.csv`` (streamed),
``meta.json``, ``baseline.csv``, ``summary.json`` and the PNG plots, each file whole or
absent, and prints the summary. The CSV files hold a row every ``--output-step`` (default
:data:`DEFAULT_OUTPUT_STEP`); the summary's figures and the plots come from roll and
precession recorded at every step (a second recorder, filled by the stepping core). A stop
request (SIGINT / SIGTERM) ends the run at a step boundary: the rows up to there are kept,
``summary.json`` says ``interrupted`` and the exit status is 130 / 143
(:func:`keep_interrupted_run`).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from ..command_options import MEMORY_SHARE, physical_memory
from ..out_dir import default_out_dir
from .args import parse_param
from .baseline import BaselineJob
from .default_system import DEFAULT_SET, ensure_default_system
from .errors import EXIT_OK, UsageError, one_line

__all__ = ["DEFAULT_OUTPUT_STEP", "RunPlan", "plan_run", "run_command", "has_variable",
           "prepare_out_dir", "run_settings", "simulate_both", "summary_of", "print_warnings",
           "write_summary",
           "keep_interrupted_run", "RUN_OUTPUTS"]


#: Interval of the rows of results.csv and baseline.csv without ``--output-step`` [s] (the
#: whole number of steps nearest to it): 100 rows per simulated second, a 15 MB results.csv
#: for the 180 s default case instead of 155 MB at every 1 ms step.
DEFAULT_OUTPUT_STEP = 0.01


def _enable_time(system: Any, set_name: str | None, params: Mapping[str, Any],
                 events: Sequence[Any]) -> float | None:
    """When the controller switches on [s]: --param / event > parameter set > FMU start."""
    return _run_value(system, set_name, params, events, "controller.enable_time")


def _run_value(system: Any, set_name: str | None, params: Mapping[str, Any],
               events: Sequence[Any], key: str) -> float | None:
    """A Real parameter of the run: the first event setting it > --param > set > FMU start."""
    for event in events:
        if getattr(event, "target", None) == key and getattr(event, "action", "set") == "set":
            return float(event.value)
    if key in params:
        return float(params[key])
    try:
        _comp, var = system.variable(key)
    except KeyError:
        return None
    inst, _, name = key.partition(".")
    value = system.parameter_values(set_name).get(inst, {}).get(name, var.start)
    try:
        return None if value is None else float(value)
    except (TypeError, ValueError):
        return None


def has_variable(system: Any, name: str) -> bool:
    """Whether ``system`` has the variable ``"instance.variable"``."""
    try:
        system.variable(name)
    except KeyError:
        return False
    return True


def _progress_bar(label: str, start: float, stop: float | None) -> Any:
    from ..progress import ProgressBar

    if stop is None or not stop > start:
        return None
    return ProgressBar(stop, start, label=label)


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
        The thesis case the set names (window, stop time, thesis figures).
    start_time, stop_time : float
        Simulated interval [s].
    out_dir : Path
        Output directory.
    simulate_options : dict
        ``parameter_set``, ``step_size``, ``algorithm``, ``stop_time`` for
        :func:`cosim.simulate` (the same for the damped and the baseline run).
    record : tuple of str
        Recorder patterns of the damped run.
    window : (float, float) or None
        ``--window``: the summary's statistics window [s] (default: the summary's rule).
    real_time : float or None
        ``--real-time``: pace the damped run (never the baseline) to the wall clock.
    record_every : int
        Base steps between two rows of the CSV files (``--output-step`` / step).
    output_step : float or None
        ``record_every`` times the step [s] (``None``: the step is not known before the run).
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
    window: tuple[float, float] | None = None
    real_time: float | None = None
    record_every: int = 1
    output_step: float | None = None

    def scenario(self, name: str = "run") -> Any:
        """A fresh :class:`cosim.Scenario` of the events (a scenario keeps state while it
        runs, so every run gets its own), or ``None``."""
        from ..manipulators import Scenario

        return Scenario(self.events, name=name) if self.events else None


def _thesis_case_of_set(set_name: str | None) -> Any:
    """The :class:`gyrostab.parameters.ThesisCase` an SSP parameter set's name names, or
    ``None``: the project's SSP holds one set per thesis case under the case's name
    (``build_fmus.py``), and a run of an SSP knows no more than the set's name."""
    from gyrostab import parameters

    name = set_name or DEFAULT_SET
    try:
        if name not in parameters.thesis_case_names():
            return None
        return parameters.thesis_case(name)
    except Exception:  # a broken data file must not stop a run
        return None


def plan_run(args: argparse.Namespace) -> RunPlan:
    """Load the system and check every ``run`` argument against it.

    Raises
    ------
    UsageError, SystemValidationError, ScenarioError
        Unknown set, parameter or event target, malformed values (exit status 2).
    """
    from ..manipulators import load_scenario, parse_event
    from ..ssp.reader import load_system, unpack_fmus
    from ..studies import summary as summary_mod

    ssp = args.ssp if args.ssp is not None else ensure_default_system()
    system = load_system(ssp)
    unpack_fmus(system)  # refused archives and the unpack limit: exit 2 before anything runs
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
        if not has_variable(system, event.target):
            raise UsageError(f"event at t = {event.time:g} s: no variable {event.target!r} in "
                             f"system {system.name!r}")
    thesis_case = _thesis_case_of_set(set_name) if (
        (set_name or DEFAULT_SET) in system.parameter_set_names) else None
    stop_time = args.stop_time
    if stop_time is None and thesis_case is not None:
        stop_time = float(thesis_case.stop_time)
    if stop_time is None:
        stop_time = system.default_experiment.stop_time
    record = tuple(args.record) if args.record else ("*",)
    if args.record:  # the summary and the plots need roll and precession whatever is asked
        record += tuple(n for n in (summary_mod.ROLL, summary_mod.PRECESSION)
                        if has_variable(system, n) and n not in record)
    out_dir = args.out if args.out is not None else default_out_dir(set_name or "default",
                                                                     run_settings(args))
    step = args.step if args.step is not None else system.base_step_size
    record_every = _record_every(step, getattr(args, "output_step", None),
                                 system.default_experiment.start_time, stop_time)
    _check_run_edges(system, args.step, system.default_experiment.start_time, stop_time,
                     events, record, out_dir, record_every)
    window = getattr(args, "window", None)
    if window is not None and not (system.default_experiment.start_time <= window[0]
                                   < window[1] <= (stop_time or math.inf)):
        raise UsageError(f"--window {window[0]:g},{window[1]:g}: must lie inside the run "
                         f"({system.default_experiment.start_time:g} s to {stop_time:g} s)")
    return RunPlan(
        ssp=Path(ssp), system=system, set_name=set_name, params=params, events=events,
        thesis_case=thesis_case, start_time=system.default_experiment.start_time,
        stop_time=stop_time,
        out_dir=out_dir,
        simulate_options=dict(parameter_set=set_name or None, step_size=args.step,
                              algorithm=args.algorithm, stop_time=stop_time),
        record=record,
        window=window,
        real_time=getattr(args, "real_time", None),
        record_every=record_every,
        output_step=None if step is None else record_every * float(step),
    )


def _record_every(step: float | None, output_step: float | None, start: float,
                  stop: float | None) -> int:
    """Base steps between two CSV rows: ``--output-step`` (a whole number of steps, at most
    the run) or :data:`DEFAULT_OUTPUT_STEP` rounded to whole steps."""
    if step is None:  # the execution finds no step either and says so
        return 1
    if output_step is None:
        return max(1, round(DEFAULT_OUTPUT_STEP / step))
    ratio = output_step / step
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
        raise UsageError(f"--output-step {output_step:g}: not a whole number of steps of "
                         f"{step:g} s ({ratio:.6g} steps)")
    if stop is not None and output_step > stop - start + 1e-9 * step:
        raise UsageError(f"--output-step {output_step:g}: longer than the run ({start:g} s to "
                         f"{stop:g} s)")
    return round(ratio)


#: Most steps of one run: the step count stays an exact integer in a float (2**53).
MAX_STEPS = 2**53
#: Largest share of the physical memory the recorder may preallocate before ``run`` refuses.
_RECORD_MEMORY_SHARE = MEMORY_SHARE


def _check_run_edges(system: Any, step: float | None, start: float, stop: float | None,
                     events: Sequence[Any], record: Sequence[str], out_dir: Path,
                     record_every: int = 1) -> None:
    """Usage errors found before anything runs: step vs. run length, step count vs. memory,
    step vs. the FMUs' step-size hints, events outside the run, unmatched ``--record``
    patterns, an ``--out`` that is not a directory."""
    from ..observers import select_variables
    from ..schedule import decimation_factors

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
        ratio = (stop - start) / h
        if not (math.isfinite(ratio) and ratio <= MAX_STEPS):
            raise UsageError(f"--stop-time {stop:g}: {ratio:.3g} steps of {h:g} s from "
                             f"{start:g} s; a run counts at most 2**53 steps (use a shorter "
                             f"--stop-time or a larger --step)")
        if h > stop - start:
            raise UsageError(f"--step {h:g}: longer than the run ({start:g} s to {stop:g} s)")
        ratio = (stop - start) / h
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise UsageError(f"--step {h:g}: the run from {start:g} s to {stop:g} s is "
                             f"{ratio:.6g} steps, not a whole number (it would end at "
                             f"{start + math.ceil(ratio) * h:g} s)")
        steps = round(ratio)
        need = (steps // record_every + 2) * (len(names) + 1) * 8
        if record_every > 1:  # roll and precession at every step, for the summary
            need += (steps + 2) * 3 * 8
        memory = physical_memory()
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


def _start_baseline(plan: RunPlan, preload: Callable[[], None] | None = None
                    ) -> BaselineJob | None:
    """Start the undamped run of the same sea (same set, ``controller.mode = "off"``); its
    process imports ``preload`` after the run (for :meth:`BaselineJob.call`)."""
    from ..studies import summary as summary_mod

    if not (has_variable(plan.system, "controller.mode")
            and has_variable(plan.system, summary_mod.ROLL)):
        print("note: no controller.mode / ship.roll in this system; skipping the baseline",
              file=sys.stderr)
        return None
    params = {**plan.params, "controller.mode": "off"}
    # same sea, controller off: an event switching the controller on is left out
    events = [e for e in plan.events if e.target != "controller.mode"]
    record = tuple(n for n in (summary_mod.ROLL, summary_mod.PRECESSION)
                   if has_variable(plan.system, n))
    # the child reuses this process's unpacked copies (plan_run made them); a forked child
    # this process's loaded system (no FMU of it is instantiated yet)
    return BaselineJob(plan.ssp, params=params, events=events, record=record,
                       preload=preload, system=plan.system, **plan.simulate_options)


def _every_step(recorder: Any, result: Any) -> Any:
    """The every-step recorder's signals as a result with ``result``'s meta and logs."""
    from ..result import SimulationResult

    return SimulationResult(recorder.time.copy(), recorder.names, recorder.data.copy(),
                            result.meta, result.logs)


def simulate_both(plan: RunPlan, with_baseline: bool) -> tuple[Any, Any]:
    """The damped run (in this process, with a progress bar) and the baseline (child).

    Returns
    -------
    result, baseline : SimulationResult
        Roll, precession and the motor current (those recorded) at every step (with
        ``plan.record_every`` > 1: a second recorder beside the one of results.csv; its meta
        and logs are the run's), and the baseline's
        (``None`` without it). A stop request's ``partial_result`` is the same kind.
    """
    result, baseline, job = _simulate_keeping_job(plan, with_baseline)
    if job is not None:
        job.close()
    return result, baseline


def _simulate_keeping_job(plan: RunPlan, with_baseline: bool,
                          preload: Callable[[], None] | None = None
                          ) -> tuple[Any, Any, BaselineJob | None]:
    """:func:`simulate_both` that leaves the baseline's job open for one
    :meth:`BaselineJob.call` (the caller closes it; it is closed here on any exception)."""
    from ..observers import Recorder, select_variables
    from ..run import simulate
    from ..studies import summary as summary_mod
    from ..studies.plots import CURRENT

    every_step = None
    if plan.record_every > 1:  # the summary's and the plots' signals among those recorded
        recorded = select_variables(list(plan.system.components.values()), plan.record)
        every_step = Recorder(tuple(n for n in (summary_mod.ROLL, summary_mod.PRECESSION,
                                                CURRENT) if n in recorded))
    baseline_job = _start_baseline(plan, preload) if with_baseline else None
    try:
        bar = _progress_bar("run", plan.start_time, plan.stop_time)
        ok = False
        try:
            # out_dir: the master writes results.csv + meta.json, partially even on failure.
            result = simulate(plan.system, params=plan.params, scenario=plan.scenario(),
                              record=plan.record, record_every=plan.record_every,
                              observers=() if every_step is None else (every_step,),
                              out_dir=plan.out_dir, progress=bar, real_time=plan.real_time,
                              **plan.simulate_options)
            ok = True
        except BaseException as exc:
            partial = getattr(exc, "partial_result", None)
            if every_step is not None and partial is not None:
                exc.partial_result = _every_step(every_step, partial)  # type: ignore[attr-defined]
            raise
        finally:
            if bar is not None:
                bar.close(final_line=ok)
        if every_step is not None:
            result = _every_step(every_step, result)
        try:
            baseline = baseline_job.result() if baseline_job is not None else None
        except BaseException as exc:
            from ..interrupt import StopRequested

            if isinstance(exc, StopRequested):  # the damped run is complete and kept
                exc.time = result.time[-1] if len(result.time) else plan.start_time
                exc.partial_result = result  # type: ignore[attr-defined]
            raise
    except BaseException:
        if baseline_job is not None:
            baseline_job.close()
        raise
    return result, baseline, baseline_job


#: Files ``run`` writes into its output directory (an earlier run's are moved aside).
RUN_OUTPUTS = ("results.csv", "results.csv.part", "meta.json", "summary.json",
               "baseline.csv", "roll.png", "precession.png", "current.png", "spectra.png")
#: What ``run --seeds`` writes there.
SEEDS_OUTPUTS = ("seeds.json", "seed_*")
#: ``run`` options that do not change what a run computes (left out of its default --out).
_NOT_SETTINGS = frozenset({"out", "no_plot", "debug", "command"})


def run_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The ``run`` options that differ from their defaults and change the results (the
    ``--scenario`` file by its content too): what names a default output directory apart."""
    from ..out_dir import settings_digest
    from .args import build_parser

    defaults = vars(build_parser().parse_args(["run"]))
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
                if k not in _NOT_SETTINGS and v != defaults.get(k)}
    if settings.get("parameter_set") and args.ssp is None:
        settings.pop("parameter_set")  # the directory is named after it
    scenario = getattr(args, "scenario", None)
    if scenario is not None and Path(scenario).is_file():
        try:
            settings["scenario_text"] = settings_digest({"t": Path(scenario).read_text()})
        except (OSError, UnicodeDecodeError):
            pass
    return settings


def prepare_out_dir(out_dir: Path, outputs: Sequence[str] = RUN_OUTPUTS) -> Any:
    """Claim the output directory for this run (:func:`cosim.out_dir.claim_out_dir`:
    locked, an earlier run's files moved aside and said so); returns the claim."""
    from ..out_dir import claim_out_dir

    owned = claim_out_dir(out_dir, outputs, command="run")
    owned.print_notes()
    return owned


def summary_of(plan: RunPlan, result: Any, baseline: Any) -> dict[str, Any]:
    """The run's ``summary.json`` content: the figures of
    :func:`cosim.studies.summary.summarize` (for an interrupted run too short for them,
    ``figures_error``) and the run's arguments."""
    from ..studies import summary as summary_mod

    options, extras = _summary_inputs(plan, result)
    try:
        summary = summary_mod.summarize(result, baseline=baseline, **options)
    except Exception as exc:  # an interrupted run may be too short for the figures
        if result.meta.get("interrupted") is None:
            raise
        summary = {"completed": False, "figures_error": one_line(exc)}
    summary.update(extras)
    return summary


def _summary_inputs(plan: RunPlan, result: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """The options of :func:`cosim.studies.summary.summarize` and the run's arguments that
    ``summary.json`` adds to its figures."""
    options = dict(thesis_case=plan.thesis_case, window=plan.window,
                   enable_time=_enable_time(plan.system, plan.set_name, plan.params,
                                            plan.events))
    extras = {
        "system": str(plan.ssp),
        "parameter_set": plan.set_name or None,
        "params": dict(plan.params),
        # every planned event (meta["events"] holds those applied, fewer after a stop)
        "events": [f"{e.time:g}:{e.target} {e.action} {e.value!r}" for e in plan.events],
        "interrupted": result.meta.get("interrupted"),
        "output_step": plan.output_step,
    }
    return options, extras


def _figures(baseline: Any, result: Any, options: dict[str, Any],
             extras: dict[str, Any]) -> dict[str, Any]:
    """The summary: :func:`~cosim.studies.summary.summarize` of the two runs with
    ``options``, then ``extras``."""
    from ..studies import summary as summary_mod

    summary = summary_mod.summarize(result, baseline=baseline, **options)
    summary.update(extras)
    return summary


def _plots(baseline: Any, figures: Callable[[], dict[str, Any]], result: Any,
           plot_dir: str, enable_time: float | None, window: tuple[float, float],
           context: str, limits: dict[str, Any]) -> list[str]:
    """The PNG plots written into ``plot_dir``; ``figures()`` (the summary, for the spectra)
    is asked for after the time series, so it can be computed meanwhile: in the baseline's
    process when it can (:meth:`BaselineJob.submit`), which has imported matplotlib while this
    one stepped, while this one computes the summary."""
    from ..studies.plots import plot_run

    made = plot_run(result, plot_dir, baseline=baseline, enable_time=enable_time,
                    window=window, context=context, limits=limits, figures=figures)
    return [str(path) for path in made]


def _preload_figures(plots: bool) -> None:
    """In the baseline's process after its run, while this one still steps: the imports of
    :func:`_plots` (matplotlib, with ``plots``)."""
    if plots:
        from ..studies import plots as run_plots

        run_plots.preload()


def print_warnings(summary: Mapping[str, Any]) -> None:
    """Each of the summary's warnings as one ``WARNING:`` line on stderr (logs see them)."""
    for warning in summary.get("warnings") or ():
        print(f"WARNING: {warning}", file=sys.stderr)


def write_summary(summary: dict[str, Any], path: Path) -> Path:
    """Write ``summary`` as JSON to ``path``, atomically (whole or absent); return ``path``."""
    from ..results_file import atomic_target
    from ..studies import summary as summary_mod

    with atomic_target(path) as tmp:
        summary_mod.write_summary(summary, tmp)
    return path


def _summary_and_plots(plan: RunPlan, result: Any, baseline: Any, job: BaselineJob | None,
                       no_plot: bool) -> tuple[dict[str, Any], list[Path]]:
    """The summary (here) and the plots (moved into the output directory, each whole or
    absent): the plots by the baseline's process, when there is one, while this one computes
    the summary."""
    import tempfile

    from ..studies import summary as summary_mod
    from ..studies.plots import run_context

    options, extras = _summary_inputs(plan, result)
    if no_plot:
        return _figures(baseline, result, options, extras), []
    # the summary's window and the plots' title, known before the summary's figures
    window, _source = summary_mod.resolve_window(result, options["window"],
                                                 options["thesis_case"])
    context, limits = run_context(extras), _plot_limits(plan)
    with tempfile.TemporaryDirectory(dir=plan.out_dir, prefix=".plots-") as tmp:
        plot_args = (result, tmp, options["enable_time"], window, context, limits)
        if job is not None:
            job.submit(_plots, *plot_args, follow_up=True)
            summary = _figures(baseline, result, options, extras)
            job.send(summary)
            made = job.answer()
        else:
            summary = _figures(baseline, result, options, extras)
            made = _plots(baseline, lambda: summary, *plot_args)
        final = []
        for path in made:  # each plot appears complete or not at all
            os.replace(path, plan.out_dir / Path(path).name)
            final.append(plan.out_dir / Path(path).name)
    return summary, final


def _plot_limits(plan: RunPlan) -> dict[str, Any]:
    """The limits the plots draw (:data:`cosim.studies.plots.LIMIT_NAMES`), SI."""
    from ..studies.plots import LIMIT_NAMES

    return {key: _run_value(plan.system, plan.set_name, plan.params, plan.events, name)
            for key, name in LIMIT_NAMES.items() if has_variable(plan.system, name)}


def keep_interrupted_run(plan: RunPlan, stop: Any, also: str = "") -> int:
    """Keep what the stopped run recorded; one line on stderr (``also`` appended to it);
    exit 130 / 143 / 129."""
    from ..interrupt import exit_status, signal_name
    from ..observers import select_variables
    from ..results_file import atomic_write_text, csv_header, result_rows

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
        summary = summary_of(plan, partial, None)
    else:
        summary = {"completed": False, "system": str(plan.ssp),
                   "parameter_set": plan.set_name or None, "interrupted": interrupted}
    write_summary(summary, plan.out_dir / "summary.json")
    print(f"interrupted at t = {when:g} s; {rows} rows kept in {csv}{also}", file=sys.stderr)
    return exit_status(stop.signum)


def run_command(args: argparse.Namespace, out: TextIO) -> int:
    """``python -m cosim run``: simulate, write the files, print the summary; the exit status
    (0, or 130 / 143 after a stop request). Usage errors and simulation errors raise."""
    from ..interrupt import StopRequested, catch_signals, check, exit_status, requested
    from ..studies import summary as summary_mod

    with catch_signals(), contextlib.ExitStack() as owned:
        plan = plan_run(args)
        owned.callback(prepare_out_dir(plan.out_dir).release)  # held until the run ends
        preload = functools.partial(_preload_figures, not args.no_plot)
        try:
            check(plan.start_time)
            result, baseline, job = _simulate_keeping_job(plan, not args.no_baseline, preload)
        except StopRequested as stop:
            return keep_interrupted_run(plan, stop)
        # From here on signals only set the flag: every file below is written atomically.
        try:
            written = [plan.out_dir / "results.csv", plan.out_dir / "meta.json"]
            summary, plots = _summary_and_plots(plan, result, baseline, job, args.no_plot)
        finally:
            if job is not None:
                job.close()
        if baseline is not None:
            written.append(baseline.decimated(plan.record_every).to_csv(
                plan.out_dir / "baseline.csv"))
        written.append(write_summary(summary, plan.out_dir / "summary.json"))
        written += plots
        print(summary_mod.format_summary(summary), file=out)
        print("wrote " + ", ".join(str(p) for p in written), file=out)
        signum = requested()
        if signum is not None:
            from ..results_file import result_rows

            print(f"interrupted while writing the results; the run was complete and every "
                  f"file is whole ({result_rows(written[0])} rows in {written[0]})",
                  file=sys.stderr)
            return exit_status(signum)
    return EXIT_OK
