"""The report's co-simulations: the thesis's cases, running them in parallel, storing the runs.

:func:`build_cases` lists every co-simulation (or the ``--quick`` subset), :func:`run_cases`
runs them through the FMUs (:func:`cosim.run.simulate`) in spawn processes, and
:func:`save_run` / :func:`load_run` keep them as ``.npz`` for ``--reuse``. A failed run comes
back as a :class:`Run` with ``error`` set; nothing here raises for a failed simulation.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import multiprocessing
import os
import signal
import sys
import time as _time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..run_errors import failure_text

__all__ = ["PERF_SIGNALS", "PERF_ROWS", "QUICK_PERF", "TABLE_5_1", "TABLE_5_5", "PVPI_GAINS",
           "Case", "Run", "build_cases", "run_cases", "save_run", "load_run"]

#: Signals every performance run records (roll, precession, wave torque, gimbal command).
PERF_SIGNALS = ("ship.roll", "motor.precession", "wave.tau_wave", "controller.rate_cmd")
#: Sea-state/rig cases of section 8: (case, baseline case, thesis table label).
PERF_ROWS = (
    ("pvpi_1000", "undamped_1000", "Tab 6.2 / Fig 6.1"),
    ("pvpi_1500", "undamped_1500", "Tab 6.3 / Fig 6.3"),
    ("pvpi_2000", "undamped_2000", "Tab 6.2 / Fig 6.2"),
    ("lqr_1000", "undamped_1000", "Tab 6.5 / Fig 6.4"),
    ("lqr_1500", "undamped_1500", "Tab 6.6 / Fig 6.6"),
    ("lqr_2000", "undamped_2000", "Tab 6.5 / Fig 6.5"),
    ("pvpi_1000_tm125", "undamped_1000_tm125", "Tab 6.3 (T_M 1.25)"),
    ("pvpi_2000_tm125", "undamped_2000_tm125", "Tab 6.3 (T_M 1.25)"),
    ("lqr_1000_tm125", "undamped_1000_tm125", "Tab 6.6 (T_M 1.25)"),
    ("lqr_2000_tm125", "undamped_2000_tm125", "Tab 6.6 (T_M 1.25)"),
    ("pvpi_1000_tp", "undamped_tp", "Tab 6.2, T = 4 s as Tp"),
    ("lqr_1000_tp", "undamped_tp", "Tab 6.5, T = 4 s as Tp"),
)
QUICK_PERF = ("pvpi_1000", "lqr_1000")
#: Table 5.1 (thesis): (enclosure deg, amplitude N.m) -> (a, b, c, wn rad/s, fit %).
TABLE_5_1 = {
    (0, 0.3): (2.09, 5.22, 78.67, 6.13, 60.18),
    (0, 0.5): (2.13, 1.52, 55.75, 5.10, 65.34),
    (0, 0.75): (1.90, 0.74, 46.7, 4.95, 77.89),
    (0, 1.0): (1.74, 0.53, 42.10, 4.90, 82.81),
    (60, 0.3): (1.84, 4.34, 66.34, 6.0, 54.50),
    (60, 0.5): (1.75, 1.33, 48.30, 5.24, 79.10),
    (60, 0.75): (1.71, 0.70, 44.73, 5.10, 78.46),
    (60, 1.0): (1.61, 0.52, 41.41, 5.06, 83.03),
}
#: Thesis Table 5.5: theoretical / experimental (I44 [kg.m2], B44 [N.m.s/rad], C44 [N.m/rad]).
TABLE_5_5 = {"theoretical": (0.8615, 0.0, 30.94), "experimental": (1.82, 1.41, 48.85)}
#: Thesis PV-PI gains (Table 4.4 / Fig 4.8): K_P, K_V, K_T, K_I, K_E, K_EI.
PVPI_GAINS = (9.0, 1.0, 5.0, 15.0, 0.1, 1.0)


@dataclasses.dataclass(frozen=True)
class Case:
    """One co-simulation of the report.

    Attributes
    ----------
    name : str
        Key of the run in the report.
    parameter_set : str
        SSP parameter set (= thesis case name).
    params : dict
        ``"instance.variable" -> value`` overrides on top of the set.
    stop_time : float
        End time [s].
    step_size : float or None
        Communication step [s] (None: the SSP's base step, 1 ms).
    record : tuple of str
        Recorded variables.

    The report reads a run's parameters from here (:attr:`thesis_case`,
    :attr:`system_params`), never from a second copy of the data files.
    """

    name: str
    parameter_set: str
    params: Mapping[str, Any]
    stop_time: float
    step_size: float | None = None
    record: tuple[str, ...] = PERF_SIGNALS

    @functools.cached_property
    def thesis_case(self) -> Any:
        """The :class:`gyrostab.parameters.ThesisCase` the run starts from (the SSP's
        parameter set of the same name, written from it by the builder)."""
        from gyrostab import parameters

        return parameters.thesis_case(self.parameter_set)

    @functools.cached_property
    def system_params(self) -> Any:
        """The run's parameters (:class:`gyrostab.parameters.SystemParams`): the thesis
        case's with :attr:`params` applied, what the FMUs run."""
        return self.thesis_case.params.with_overrides(dict(self.params))


@dataclasses.dataclass
class Run:
    """Recorded result of one :class:`Case` (a SimulationResult-like object, picklable).

    Attributes
    ----------
    case : Case
    time : ndarray
        Sample times [s].
    signals : dict
        ``name -> ndarray`` (SI units, radians).
    wall_time : float
        Wall-clock time of the co-simulation [s].
    steps : int
    error : str or None
        One-line error if the run failed (then ``time`` is empty).
    """

    case: Case
    time: np.ndarray
    signals: dict[str, np.ndarray]
    wall_time: float
    steps: int = 0
    error: str | None = None

    @property
    def names(self) -> tuple[str, ...]:  # noqa: D102 - SimulationResult interface
        return tuple(self.signals)

    @property
    def meta(self) -> dict[str, Any]:  # noqa: D102 - SimulationResult interface
        return {"parameter_set": self.case.parameter_set, "algorithm": "jacobi",
                "step_size": self.case.step_size or 1e-3, "completed": self.error is None,
                "wall_time": self.wall_time, "steps": self.steps}

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def __contains__(self, name: object) -> bool:
        return name in self.signals


def _perf_case(name: str, set_name: str, quick: bool, extra: Mapping[str, Any] | None = None
               ) -> Case:
    from gyrostab import parameters

    params: dict[str, Any] = dict(extra or {})
    stop = float(parameters.thesis_case(set_name).stop_time)
    if quick:  # controller on early with a short ramp, short run (not thesis-comparable)
        params.setdefault("controller.enable_time", 2.0)
        params.setdefault("controller.ramp_time", 3.0)
        params.setdefault("gyro.spin_acceleration", 0.0)  # flywheel at speed from t = 0
        stop = 20.0
    return Case(name, set_name, params, stop)


def build_cases(quick: bool = False) -> list[Case]:
    """Every co-simulation of the report (full thesis study, or the ``--quick`` subset).

    Parameters
    ----------
    quick : bool
        Short runs and fewer cases (about a minute in total on two cores).

    Returns
    -------
    list of Case
    """
    off = {"controller.mode": "off"}
    cases: list[Case] = []
    perf = QUICK_PERF if quick else tuple(dict.fromkeys(r[0] for r in PERF_ROWS))
    for name in perf:
        cases.append(_perf_case(name, name, quick))
    baselines = {"undamped_1000": "lqr_1000"} if quick else {
        "undamped_1000": "lqr_1000", "undamped_1500": "lqr_1500",
        "undamped_2000": "lqr_2000", "undamped_1000_tm125": "lqr_1000_tm125",
        "undamped_2000_tm125": "lqr_2000_tm125", "undamped_tp": "lqr_1000_tp"}
    for name, set_name in baselines.items():  # same set, same sea, controller off
        cases.append(_perf_case(name, set_name, quick, off))
    decay_stop = 10.0 if quick else 20.0
    for name in ("free_decay_lqr", "free_decay_pvpi"):
        cases.append(Case(name, name, {}, decay_stop,
                          record=("ship.roll", "ship.roll_rate", "motor.precession")))
    chirp_rows = [(0, 1.0)] if quick else sorted(TABLE_5_1)
    for angle, amplitude in chirp_rows:
        params = {"wave.amplitude": amplitude, "motor.initial_precession": math.radians(angle)}
        stop = 435.0
        if quick:
            params["wave.chirp_duration"] = 30.0
            stop = 30.0
        cases.append(Case(f"chirp_{angle}deg_{amplitude:g}Nm", "chirp_identification",
                          params, stop, step_size=0.005,
                          record=("ship.roll", "wave.tau_wave", "motor.precession")))
    return cases



def _run_case(ssp: str, case: Case) -> Run:
    """Worker body: one co-simulation through the FMUs (runs in a child process)."""
    from cosim.run import simulate

    started = _time.perf_counter()
    try:
        result = simulate(ssp, parameter_set=case.parameter_set, params=dict(case.params),
                          stop_time=case.stop_time, step_size=case.step_size,
                          record=case.record)
    except Exception as exc:  # reported in the report, never lost
        return Run(case, np.zeros(0), {}, _time.perf_counter() - started, error=failure_text(exc))
    signals = {n: np.asarray(result[n], dtype=float).copy() for n in result.names}
    return Run(case, np.asarray(result.time, dtype=float).copy(), signals,
               float(result.wall_time), int(result.steps))


def _case_key(case: Case) -> str:
    """A text that changes whenever anything that defines the run changes."""
    return repr((case.parameter_set, sorted(case.params.items()), case.stop_time,
                 case.step_size, case.record))


def save_run(run: Run, directory: Path) -> Path:
    """Store a successful run as ``directory/<name>.npz`` (signals, time, case key, wall)."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{run.case.name}.npz"
    arrays: dict[str, Any] = {f"signal:{k}": v for k, v in run.signals.items()}
    np.savez_compressed(path, time=run.time, case_key=np.array(_case_key(run.case)),
                        wall_time=np.array(run.wall_time), steps=np.array(run.steps), **arrays)
    return path


def load_run(case: Case, directory: Path) -> Run | None:
    """The stored run of ``case`` if there is one made with the same definition, else None."""
    path = directory / f"{case.name}.npz"
    if not path.exists():
        return None
    try:
        with np.load(path) as data:
            if str(data["case_key"]) != _case_key(case):
                return None
            signals = {k.removeprefix("signal:"): data[k] for k in data.files
                       if k.startswith("signal:")}
            return Run(case, data["time"], signals, float(data["wall_time"]),
                       int(data["steps"]))
    except (OSError, KeyError, ValueError):
        return None


def run_cases(ssp: Path, cases: Sequence[Case], jobs: int = 2, stream: Any = None,
              done: Callable[[Run], None] | None = None) -> dict[str, Run]:
    """Run the cases in ``jobs`` parallel spawn processes; return ``name -> Run``.

    Longest runs are submitted first (simple longest-processing-time scheduling). A failed
    run comes back as a :class:`Run` with ``error`` set (also when its process died: the case
    is failed and a new process takes the next case); ``done(run)`` is called as each one
    ends (the report stores it at once). After a stop request (:mod:`cosim.interrupt`) the
    runs not finished are dropped: the processes, which ignore the signals sent to the
    process group (:func:`cosim.child_process.init_child`), are killed and their temporary
    files removed; the runs done so far are returned.

    Each process has a pipe of its own each way (:class:`_CaseWorker`), shared with no other
    process and guarded by no lock: killing a process at any moment, even while it sends a
    run, only ends its own pipe (end of file here). A ``ProcessPoolExecutor`` shares one
    result pipe among its workers; a worker killed in the middle of sending its run (several
    MB) left a partial message that the executor's thread then waited to complete for ever,
    so ``shutdown`` never returned and the stopped report hung.
    """
    from ...interrupt import StopRequested, requested
    from ...ssp.archive import remove_temp_dir, temp_dir

    stream = stream if stream is not None else sys.stderr
    order = sorted(cases, key=lambda c: -c.stop_time / (c.step_size or 1e-3))
    runs: dict[str, Run] = {}

    def finished(i: int, run: Run) -> None:
        runs[run.case.name] = run
        status = "FAILED " + run.error if run.error else f"{run.wall_time:.1f} s"
        print(f"[{i}/{len(order)}] {run.case.name}: {status}", file=stream, flush=True)
        if done is not None:
            done(run)

    if jobs <= 1:
        for i, case in enumerate(order, 1):
            if requested() is not None:
                break
            try:
                run = _run_case(str(ssp), case)
            except StopRequested:  # the run stopped at a step boundary: not kept
                break
            finished(i, run)
        return runs
    from multiprocessing.connection import wait

    tmp = temp_dir("report")
    todo = list(order)
    busy: dict[Any, tuple[_CaseWorker, Case]] = {}  # reply pipe -> (its process, its case)
    workers: list[_CaseWorker] = []
    try:
        i = 0
        while (todo or busy) and requested() is None:
            while todo and len(busy) < jobs and requested() is None:
                worker = next((w for w in workers if w.idle and w.alive()), None)
                if worker is None:
                    worker = _CaseWorker(tmp, str(ssp))
                    workers.append(worker)
                case = todo.pop(0)
                try:
                    worker.send(case)
                except OSError:  # it died before it took the case: another takes it
                    todo.insert(0, case)
                    worker.kill()
                    workers.remove(worker)
                    continue
                busy[worker.replies] = (worker, case)
            for pipe in wait(list(busy), timeout=0.2):
                worker, case = busy.pop(pipe)
                try:
                    run = worker.receive()
                except (EOFError, OSError):  # its process died (the only writer)
                    code = worker.kill()
                    workers.remove(worker)
                    run = Run(case, np.zeros(0), {}, 0.0,
                              error=f"its process ended without a result (exit status {code})")
                i += 1
                finished(i, run)
    finally:
        for worker in workers:
            if requested() is None:
                worker.close()
            else:  # they ignore the signals: killed, their runs not finished are dropped
                worker.kill()
        remove_temp_dir(tmp)
    return runs


class _CaseWorker:
    """One spawn process of :func:`run_cases` that runs the cases it is sent, one at a time.

    It starts with SIGINT, SIGTERM and SIGHUP blocked and then ignored
    (:func:`cosim.interrupt.children_immune`, :func:`cosim.child_process.init_child`), puts
    its temporary files under ``tmp`` and reuses the parent's unpacked SSP and FMUs. Cases
    go down one pipe, runs come back up another; this process holds no write end of the
    second, so the child's end is end of file here.
    """

    #: Seconds :meth:`close` waits for the child to end by itself before killing it.
    CLOSE_GRACE = 5.0

    def __init__(self, tmp: Path, ssp: str) -> None:
        from ...interrupt import children_immune
        from ...ssp.archive import shared_unpacked

        context = multiprocessing.get_context("spawn")
        self.replies, reply_end = context.Pipe(duplex=False)
        request_end, self._requests = context.Pipe(duplex=False)
        with children_immune():
            self.process = context.Process(
                target=_case_worker_main, name="cosim-report-case", daemon=True,
                args=(request_end, reply_end, ssp,
                      (str(tmp), os.getpid(), shared_unpacked(),
                       (signal.SIGINT, signal.SIGTERM, signal.SIGHUP))))
            try:
                self.process.start()
            finally:
                reply_end.close()
                request_end.close()
        self.idle = True

    def alive(self) -> bool:
        """Whether the process still runs."""
        return self.process.is_alive()

    def send(self, case: Case) -> None:
        """Give the process ``case`` to run (``OSError`` if it is gone)."""
        self._requests.send(case)
        self.idle = False

    def receive(self) -> Run:
        """The run of the case sent (``EOFError`` if the process ended without it)."""
        run = self.replies.recv()
        self.idle = True
        return run

    def kill(self) -> int | None:
        """End the process now (SIGKILL); its exit status."""
        self.process.kill()
        self.process.join()
        self._close_pipes()
        return self.process.exitcode

    def close(self) -> None:
        """End the process: it exits at the end of its request pipe (killed if it does not)."""
        self._close_pipes()
        self.process.join(self.CLOSE_GRACE)
        if self.process.is_alive():
            self.kill()

    def _close_pipes(self) -> None:
        for pipe in (self._requests, self.replies):
            try:
                pipe.close()
            except OSError:
                pass


def _case_worker_main(requests: Any, replies: Any, ssp: str, init_args: tuple) -> None:
    """Body of a :class:`_CaseWorker` process: run each case received until end of file."""
    from ...child_process import init_child

    init_child(*init_args)
    while True:
        try:
            case = requests.recv()
        except EOFError:
            return
        try:
            run = _run_case(ssp, case)
        except Exception as exc:  # sent as the case's failure, never lost
            run = Run(case, np.zeros(0), {}, 0.0, error=failure_text(exc))
        replies.send(run)
