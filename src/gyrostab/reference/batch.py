"""The fast method over a batch of runs: the single run's loop, over arrays of shape (runs,).

See :func:`gyrostab.reference.simulate_batch` (``engine="vectorised"``). This module holds the
loop and no equation: every quantity comes from a block's law over runs
(:func:`gyrostab.ship.acceleration_over_runs`, :func:`gyrostab.gyro.outputs_over_runs`,
:func:`gyrostab.motor.outputs_over_runs`, :func:`gyrostab.sensor.measurement_over_runs`,
:func:`gyrostab.controller.command_over_runs`), the wave made ahead
(:class:`gyrostab.wave.ahead.WaveAhead`), the spin ramp (:func:`gyrostab.gyro.spin_after`)
or the fast method's step over runs (:class:`~gyrostab.reference.fast._StepOverRuns`: the
exact step, its clipped-regime and RK4 fallbacks run by run). Each run's arithmetic is the
single run's, in the same order, with the same wave and the same noise stream
(``numpy.random.default_rng(sensor.seed)``: the same normals in the same order), so a run of a
batch is bit for bit the single run of its parameters (tests/unit/test_batch.py, every thesis-case
family).

The runs are stepped in chunks of at most :data:`CHUNK_RUNS` (memory: the wave and the noise
of a chunk are made ahead in blocks of :data:`BLOCK_STEPS` steps). With ``processes > 1`` the
chunks are shared among this process and ``processes - 1`` forked worker processes
(:func:`_run_chunks_forked`), which write their runs' rows straight into the record arrays
(anonymous shared memory) and send back a JSON line of counts or of the error; a worker
ignores SIGINT / SIGTERM / SIGHUP (its parent decides), and the parent kills the workers it
started when it stops before they end. Threads were tried first and gave nothing: a step's
numpy calls are short, and the interpreter lock between them serialised two threads (1,000
runs x 10 s: 6.2 s wall in two threads against 6.0 s in one; 3.2 s in two processes of 500).
"""

from __future__ import annotations

import contextlib
import importlib
import json
import mmap
import os
import signal
import sys
import threading
import time as _time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..block import column
from ..errors import ModelError, ParameterError
from ..wave.ahead import WaveAhead
from .coupled_plant import TICK, _grid
from .fast import _FastRun, _StepOverRuns
from .result import _NAME, BatchResult, signal_names

#: Largest number of runs stepped together (one chunk).
CHUNK_RUNS = 1024
#: Fewest runs per chunk when a batch is split across processes. A step costs ~60 µs of numpy
#: calls whatever the runs, plus ~0.6 µs per run (one process, default case: 10 s of 128 runs
#: 1.35 s, of 256 runs 1.95 s, of 1,000 runs 5.6 s): two chunks of 64 runs still take ~0.75
#: of one of 128, smaller ones gain less.
PROCESS_RUNS = 64
#: Fewest run-steps (runs x steps) of a batch split across processes: ~0.5 s of work, against
#: a few ms to fork a worker and to read its reply.
FORK_RUN_STEPS = 1_000_000
#: Steps per block of the wave torque and sensor noise made ahead. A generator's normals do
#: not depend on how many are drawn per call, so a run's noise is its single run's (drawn
#: 3 x 4096 at a time) whatever the block (tests/unit/test_batch.py). 1,024 steps keep a block's
#: transposes within the caches: 500 runs, CPU ns per run and step, wave + transposes + draws
#: 17 + 15 + 46 against 24 + 59 + 66 in blocks of 4,096.
BLOCK_STEPS = 1024


def _spin_trajectory(p_gyro: Any, h: float, n_steps: int) -> list[float]:
    """Flywheel speed Ω(k h) [rad/s] of the spin-up ramp until it equals the target exactly.

    The ramp does not depend on the other states, so a batch computes it once per distinct
    gyro parameter set before the time loop. Returns Ω at k = 0, 1, … up to (excluding) the
    first step at which Ω == ``target_spin_speed`` (from then on Ω stays at the target: the
    exponential approach of :func:`gyrostab.gyro.step` underflows to exactly 0 within ~750
    steps of 1 ms). Each step is :func:`gyrostab.gyro.spin_after`.
    """
    gyro_mod = importlib.import_module("gyrostab.gyro")
    target = p_gyro.target_spin_speed
    speed = float(gyro_mod.initial_state(p_gyro)[0])
    out: list[float] = []
    for _ in range(n_steps + 1):
        if speed == target:
            break
        out.append(speed)
        speed = gyro_mod.spin_after(speed, h, p_gyro)
    return out


class _SpinRamp:
    """The flywheel speed of every run of a chunk at each step (the single run's sequence).

    Runs follow the trajectory of their gyro parameters (:func:`_spin_trajectory`, shared)
    until an RK4 fallback step hands back a different speed; from then on such a run's speed
    is stepped on its own by :func:`gyrostab.gyro.spin_after`, as the single run does. Values
    are one float while every run shares one speed, else arrays (runs,).
    """

    def __init__(self, params: list[Any], spins: dict[str, list[float]]) -> None:
        self.params = params
        self.spin_after = importlib.import_module("gyrostab.gyro").spin_after
        trajectories = [spins[repr(p.gyro)] for p in params]
        self.targets = np.array([p.gyro.target_spin_speed for p in params])
        self.n_ramp = max(len(tr) for tr in trajectories)
        self.shared = len({repr(p.gyro) for p in params}) == 1
        self.rows = np.empty((self.n_ramp + 1, len(params)))
        for k, (traj, target) in enumerate(zip(trajectories, self.targets, strict=True)):
            self.rows[:len(traj), k] = traj
            self.rows[len(traj):, k] = target
        self.own: dict[int, float] = {}  # run -> its speed at the current step
        self.pending: dict[int, float] = {}  # run -> its speed at the next step

    def _shared_or_rows(self, k: int) -> Any:
        row = self.rows[min(k, self.n_ramp)]
        if self.shared and not self.own:
            return float(row[0])
        if not self.own:
            return row
        values = row.copy()
        for r, value in self.own.items():
            values[r] = value
        return values

    def at(self, k: int) -> Any:
        """Ω [rad/s] of every run at step ``k``."""
        return self._shared_or_rows(k)

    def after(self, k: int, h: float) -> Any:
        """Ω at step ``k + 1`` (runs on their own: :func:`~gyrostab.gyro.spin_after`)."""
        self.pending = {}
        for r, value in self.own.items():
            pg = self.params[r].gyro
            self.pending[r] = value if value == pg.target_spin_speed else self.spin_after(
                value, h, pg)
        row = self.rows[min(k + 1, self.n_ramp)]
        if self.shared and not self.own:
            return float(row[0])
        values = row.copy()
        for r, value in self.pending.items():
            values[r] = value
        return values

    def set_after(self, r: int, value: float, scheduled: float) -> None:
        """Run ``r``'s speed at step ``k + 1`` is ``value`` (an RK4 fallback's) instead of
        ``scheduled``."""
        if value != scheduled or r in self.own:
            self.pending[r] = value

    def advance(self) -> None:
        """Step ``k + 1`` becomes the current one."""
        self.own = self.pending
        self.pending = {}


def _check_batch(params_list: list[Any], stop_time: float, record_step: float | None) -> Any:
    """The common time grid of the runs (ParameterError if they do not share one)."""
    grids = [_grid(p, stop_time, record_step) for p in params_list]
    g0 = grids[0]
    for gi in grids:
        if gi != g0:
            raise ParameterError(
                _NAME, "sample_period", None, "all runs of a batch need the same sample periods"
            )
    if g0.sensor != g0.controller:
        raise ParameterError(
            _NAME, "sensor.sample_period", g0.sensor * TICK,
            "the fast method needs equal sensor and controller sample periods",
        )
    if g0.record % g0.controller:
        raise ParameterError(_NAME, "record_step", g0.record * TICK,
                             "must be a multiple of the controller sample period (fast method)")
    return g0


def default_processes() -> int:
    """The processes a vectorised batch uses by default: the machine's cores, at most 2."""
    return max(1, min(os.cpu_count() or 1, 2))


def _can_fork() -> bool:
    """Whether forking workers is safe here: ``os.fork`` exists and no other thread runs in
    this process (a fork copies only the calling thread; a lock another thread held would
    stay locked in the child)."""
    return hasattr(os, "fork") and threading.active_count() == 1


def _simulate_fast(params_list: list[Any], stop_time: float, record_step: float | None,
                   signals: Sequence[str] | None, discrete_chain: str,
                   processes: int | None = None) -> BatchResult:
    wall0 = _time.perf_counter()
    if not params_list:
        raise ParameterError(_NAME, "params_list", params_list, "must not be empty")
    grid = _check_batch(params_list, stop_time, record_step)
    names = list(signal_names()) if signals is None else list(signals)
    known = set(signal_names())
    for name in names:
        if name not in known:
            raise ParameterError(_NAME, "signals", name, "unknown signal name")
    h = grid.controller * TICK
    n_steps = grid.stop // grid.controller
    every = grid.record // grid.controller
    n_rec = n_steps // every + 1
    count = len(params_list)
    if processes is None:
        processes = default_processes()
    if int(processes) != processes or processes < 1:
        raise ParameterError(_NAME, "processes", processes, "must be a whole number >= 1")
    order, assignments = _chunk_plan(params_list, int(processes)
                                     if count * n_steps >= FORK_RUN_STEPS else 1)
    if order is not None:
        params_list = [params_list[i] for i in order]
    workers = len(assignments)
    rec = _record_arrays(names, count, n_rec, shared=workers > 1)
    # runs that share the continuous-part parameters share one κ-table (129 matrix
    # exponentials each)
    table_cache: dict[str, _FastRun] = {}
    runs = []
    for p in params_list:
        key = repr((p.ship, p.gyro, p.motor))
        if key not in table_cache:
            table_cache[key] = _FastRun(p, h)
        runs.append(table_cache[key])
    spins: dict[str, list[float]] = {}
    for p in params_list:
        if repr(p.gyro) not in spins:
            spins[repr(p.gyro)] = _spin_trajectory(p.gyro, h, n_steps)

    def chunk(first: int, stop: int) -> dict[str, float]:
        if order is None:  # the chunk's rows of the records, written in place
            rows = {name: values[first:stop] for name, values in rec.items()}
        else:  # runs taken by kind: the chunk's rows, then into the caller's rows
            rows = {name: np.empty((stop - first, n_rec)) for name in rec}
        counts = _run_chunk(params_list[first:stop], runs[first:stop], spins, h, n_steps,
                            every, rows, discrete_chain == "same_instant")
        if order is not None:
            for name, values in rec.items():
                values[order[first:stop]] = rows[name]
        return counts

    if workers > 1:
        parts = _run_chunks_forked(chunk, assignments)
    else:
        parts = [chunk(*b) for b in assignments[0]]
    stats = {"wall_time": _time.perf_counter() - wall0, "n_intervals": float(n_steps),
             "n_chunks": float(sum(len(own) for own in assignments)),
             "n_processes": float(workers)}
    for key in ("n_fallback_steps", "n_clipped_exact_steps"):
        stats[key] = float(sum(part[key] for part in parts))
    return BatchResult(time=np.arange(n_rec) * every * h, signals=rec, stats=stats)


def _kind(p: Any) -> tuple[bool, bool]:
    """What sets a run's work per step besides the runs: the rigid-body gyro (its held torques,
    two exact steps a step) and a held gimbal torque (one product column more)."""
    rigid = p.gyro.model == "rigid_body"
    return rigid, rigid or p.gyro.pendulum_stiffness != 0.0


def _chunk_plan(params: list[Any], processes: int
                ) -> tuple[list[int] | None, list[list[tuple[int, int]]]]:
    """``(order, assignments)``: the chunks (``first, stop`` rows of the runs taken in
    ``order``, None for the caller's) of each process, this one first.

    One kind of run (:func:`_kind`): a whole number of chunks of at most :data:`CHUNK_RUNS`
    runs per process, in up to ``processes`` processes of at least :data:`PROCESS_RUNS` runs
    each (the caller passes 1 for a batch of fewer than :data:`FORK_RUN_STEPS` run-steps).
    Several kinds, with more than one process allowed: the runs ordered by kind (stably), a
    chunk never mixing two (a mixed chunk pays the dearer kind's step for all its runs), the
    chunks shared among the processes by their work (the largest first, to the least loaded;
    a rigid-body run counting twice).
    """
    count = len(params)
    can_split = processes > 1 and _can_fork()
    kinds = [_kind(p) for p in params]
    distinct = sorted(set(kinds))
    if len(distinct) == 1 or not can_split:
        workers = max(1, min(processes, count // PROCESS_RUNS)) if can_split else 1
        n_chunks = workers * max(1, -(-count // (workers * CHUNK_RUNS)))
        bounds = np.linspace(0, count, n_chunks + 1).round().astype(int).tolist()
        pieces = list(zip(bounds[:-1], bounds[1:], strict=True))
        return None, [pieces[n::workers] for n in range(workers)]
    order: list[int] | None = sorted(range(count), key=lambda i: kinds[i])
    if order == list(range(count)):  # already by kind: no reordering of the records
        order = None
    chunks: list[tuple[float, int, int]] = []  # (work, first, stop)
    first = 0
    for kind in distinct:
        size = kinds.count(kind)
        n_chunks = -(-size // CHUNK_RUNS)
        bounds = np.linspace(first, first + size, n_chunks + 1).round().astype(int).tolist()
        chunks += [((b - a) * (2.0 if kind[0] else 1.0), a, b)
                   for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        first += size
    workers = min(processes, len(chunks))
    load = [0.0] * workers
    assignments: list[list[tuple[int, int]]] = [[] for _ in range(workers)]
    for work, a, b in sorted(chunks, reverse=True):
        least = load.index(min(load))
        assignments[least].append((a, b))
        load[least] += work
    return order, assignments


def _record_arrays(names: list[str], count: int, n_rec: int, shared: bool
                   ) -> dict[str, np.ndarray]:
    """Arrays (count, n_rec) of the recorded signals; in anonymous shared memory (``mmap``,
    ``MAP_SHARED``) when forked workers write into them."""
    if not shared:
        return {name: np.empty((count, n_rec)) for name in names}
    size = max(1, count * n_rec * 8)
    return {name: np.frombuffer(mmap.mmap(-1, size), dtype=float, count=count * n_rec
                                ).reshape(count, n_rec) for name in names}


def _run_chunks_forked(chunk: Any, assignments: list[list[tuple[int, int]]]
                       ) -> list[dict[str, float]]:
    """``chunk(first, stop)`` of every piece of ``assignments``: the first list's by this
    process, each other list's by a forked child (see the module docstring).

    Each child sends one JSON line on its pipe: ``{"parts": [counts, ...]}`` or ``{"error":
    type name, "message": text}``. Raises the first child's error as a ``ModelError`` with its
    message (a non-finite state, or the signal that ended a child) after every child has ended;
    an exception in this process (a stop request included) kills the children first.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    children: list[tuple[int, int]] = []  # (pid, read end of its pipe)
    try:
        for own in assignments[1:]:
            read, write = os.pipe()
            # the stop signals held back across the fork: the child ignores them before one
            # can reach it (a signal pending here stays this process's)
            mask = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
            try:
                pid = os.fork()
                if pid == 0:  # the worker: its chunks, one JSON line, out without clean-up
                    os.close(read)
                    _worker(chunk, own, write, mask)
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            os.close(write)
            children.append((pid, read))
        parts = [chunk(*b) for b in assignments[0]]
        replies = [_reply(pid, read) for pid, read in children]
    except BaseException:
        for pid, read in children:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
            with contextlib.suppress(OSError):
                os.waitpid(pid, 0)
            with contextlib.suppress(OSError):
                os.close(read)
        raise
    for reply in replies:
        if "error" in reply:
            raise ModelError(reply["message"])
    for reply in replies:
        parts += reply["parts"]
    return parts


#: The signals a worker ignores (its parent decides about a stop).
_STOP_SIGNALS = frozenset(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                          if hasattr(signal, name))


def _worker(chunk: Any, own: list[tuple[int, int]], write: int, mask: Any) -> None:
    """In a forked child: ignore the stop signals, restore the signal ``mask`` the parent had
    before the fork, step ``own``'s chunks, write the JSON line, ``os._exit`` (never returns;
    the parent's atexit handlers, buffers and finalisers are not run twice)."""
    status = 1
    try:
        for signum in _STOP_SIGNALS:
            signal.signal(signum, signal.SIG_IGN)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        try:
            reply: dict[str, Any] = {"parts": [chunk(*b) for b in own]}
        except Exception as exc:
            reply = {"error": type(exc).__name__, "message": str(exc)}
        data = (json.dumps(reply) + "\n").encode()
        while data:
            data = data[os.write(write, data):]
        status = 0
    finally:
        os._exit(status)


def _reply(pid: int, read: int) -> dict[str, Any]:
    """A child's JSON line (parsed), once the child has ended."""
    with os.fdopen(read, "rb") as stream:
        data = stream.read(1 << 20)
    _, status = os.waitpid(pid, 0)
    try:
        reply = json.loads(data.decode())
        if not isinstance(reply, dict):
            raise ValueError(reply)
    except ValueError:
        ended = (f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status)
                 else f"exit status {os.WEXITSTATUS(status)}")
        return {"error": "ModelError",
                "message": f"reference: a batch worker process ended ({ended}) before it "
                           f"sent its runs"}
    if "error" not in reply and not (isinstance(reply.get("parts"), list) and all(
            isinstance(part, dict) for part in reply["parts"])):
        return {"error": "ModelError", "message": "reference: a batch worker's reply is not "
                                                  "its counts"}
    return reply


def _run_chunk(params: list[Any], runs: list[_FastRun], spins: dict[str, list[float]], h: float,
               n_steps: int, every: int, rec: dict[str, np.ndarray], same_instant: bool
               ) -> dict[str, float]:
    """Step one chunk of runs through the whole horizon, recording into ``rec``'s rows.

    Returns ``{"n_fallback_steps", "n_clipped_exact_steps"}``: run-steps that took the RK4
    fallback / a clipped regime's exact step (each run counts as in its single run).
    """
    gyro = importlib.import_module("gyrostab.gyro")
    ship = importlib.import_module("gyrostab.ship")
    motor = importlib.import_module("gyrostab.motor")
    sensor = importlib.import_module("gyrostab.sensor")
    controller = importlib.import_module("gyrostab.controller")
    count = len(params)
    step = _StepOverRuns(params, runs, h)
    gyro_outputs = gyro.outputs_over_runs([p.gyro for p in params])
    roll_acceleration = ship.acceleration_over_runs([p.ship for p in params])
    motor_outputs = motor.outputs_over_runs([p.motor for p in params])
    sensor_params = [p.sensor for p in params]
    measure = sensor.measurement_over_runs(sensor_params)
    needs_roll_acc = sensor.uses_roll_acc(sensor_params)
    command = controller.command_over_runs([p.controller for p in params])
    # --- exogenous inputs, made ahead block by block
    waves: dict[str, WaveAhead] = {}
    for p in params:
        if repr(p.wave) not in waves:
            waves[repr(p.wave)] = WaveAhead(p.wave, h, n_steps + 1)
    wave_of = [waves[repr(p.wave)] for p in params]
    rngs = {k: np.random.default_rng(p.sensor.seed) for k, p in enumerate(params)
            if p.sensor.noise}
    ramp = _SpinRamp(params, spins)
    j_spin = column([p.gyro.spin_inertia for p in params])
    direction = column([float(p.gyro.spin_direction) for p in params])
    # --- states: both ends of a step as rows (2, 6, runs), z = [φ, φ', α, ω, i, z_int]
    # (_FastRun's order)
    states = np.zeros((2, 6, count))
    states[0, 0] = [p.ship.initial_roll for p in params]
    states[0, 1] = [p.ship.initial_roll_rate for p in params]
    states[0, 2] = [p.motor.initial_precession for p in params]
    z, z_next = states[0], states[1]
    sensed = np.zeros((3, count))
    e_int, p_int, v_rate = np.zeros(count), np.zeros(count), np.zeros(count)
    rate_cmd = np.zeros(count)
    names = list(rec)
    state_only = {"ship.roll": 0, "ship.roll_rate": 1, "motor.precession": 2}
    direct_only = all(n in state_only for n in names)
    n_fallback = n_clipped = 0
    tau = np.empty((0, count))
    slopes = np.empty((0, count))
    noise = np.empty((0, count, 3))
    contact_now = step.contact(z[2])
    for k in range(n_steps + 1):
        t = k * h
        j = k % BLOCK_STEPS
        if j == 0:  # the next block of wave torque (one step beyond it, for the slope) and noise
            tau, slopes, noise = _ahead(k, min(BLOCK_STEPS, n_steps + 1 - k), n_steps, h,
                                        wave_of, rngs, measure)
        tw = tau[j]
        spin = ramp.at(k)
        phi, rate, alpha = z[0], z[1], z[2]
        recording = k % every == 0
        roll_acc = None
        if needs_roll_acc:
            motor_y = motor_outputs(alpha, z[3], z[4], z[5], rate_cmd, 0.0)
            gyro_y = gyro_outputs(spin, rate, alpha, motor_y[1])
            roll_acc = roll_acceleration(phi, rate, tw + gyro_y[0], gyro_y[4])
        # ---- sensor sample at t (the block's law over runs)
        if same_instant:
            sensed[0], sensed[1], sensed[2] = measure(sensed[0], k > 0, phi, rate, roll_acc,
                                                      alpha, noise[j] if rngs else None)
            seen = sensed
        else:
            seen = sensed.copy()
            sensed[0], sensed[1], sensed[2] = measure(sensed[0], k > 0, phi, rate, roll_acc,
                                                      alpha, noise[j] if rngs else None)
        # ---- controller sample at t (the block's law over runs)
        rate_cmd, e_int, p_int, v_rate = command(t, seen[0], seen[1], seen[2], e_int, p_int,
                                                 v_rate)
        if recording:
            _record(rec, k // every, names, state_only, direct_only, z, tw, spin, rate_cmd,
                    sensed, gyro_outputs, roll_acceleration, motor_outputs)
        if k == n_steps:
            break
        # ---- spin ramp t -> t + h
        spin_next = ramp.after(k, h)
        mom_mid = direction * (0.5 * j_spin * (spin + spin_next))
        # ---- exact step t -> t + h with κ frozen at mid-step
        slope = slopes[j]
        if step.any_rigid:  # the rigid-body terms held: the trapezoid of start and end
            start_roll, start_gimbal = step.held(phi, rate, alpha, z[3], spin, tw)
            step.advance(z, rate_cmd, tw + start_roll, slope, mom_mid, z_next, start_gimbal)
            end_roll, end_gimbal = step.held(z_next[0], z_next[1], z_next[2], z_next[3],
                                             spin_next, tau[j + 1])
            i0, w = step.advance(z, rate_cmd, tw + 0.5 * (start_roll + end_roll), slope,
                                 mom_mid, z_next, 0.5 * (start_gimbal + end_gimbal))
        else:
            i0, w = step.advance(z, rate_cmd, tw, slope, mom_mid, z_next)
        contact_next = step.contact(z_next[2])
        bad = step.uncovered(states, rate_cmd, contact_now, contact_next)
        if bad.any():
            for r in np.flatnonzero(bad).tolist():
                rigid = None if not step.any_rigid else (
                    float(start_roll[r]), float(start_gimbal[r]),
                    float(spin_next if np.ndim(spin_next) == 0 else spin_next[r]),
                    float(tau[j + 1, r]))
                clipped = step.clipped(r, z, float(rate_cmd[r]), float(tw[r]),
                                       float(slope[r]), i0, w, mom_mid, not contact_now[r],
                                       rigid)
                if clipped is not None:
                    n_clipped += 1
                    z_next[:, r] = clipped
                else:
                    n_fallback += 1
                    spin_r = float(spin if np.ndim(spin) == 0 else spin[r])
                    x = step.fallback(r, t, [z[0, r], z[1, r], spin_r, *z[2:, r].tolist()],
                                      float(rate_cmd[r]), float(tw[r]), float(tau[j + 1, r]))
                    z_next[:, r] = [x[0], x[1], *x[3:]]
                    ramp.set_after(r, x[2], float(spin_next if np.ndim(spin_next) == 0
                                                  else spin_next[r]))
            contact_next = step.contact(z_next[2])
        ramp.advance()
        z, z_next = z_next, z
        contact_now = contact_next
        if k % 64 == 0 and not np.isfinite(z).all():  # NaN/inf persist: found within 64
            raise ModelError(f"reference: non-finite state in the fast method by t = {t:.6g} s")
    if not np.isfinite(z).all():
        raise ModelError("reference: non-finite state in the fast method at the stop time")
    return {"n_fallback_steps": float(n_fallback), "n_clipped_exact_steps": float(n_clipped)}


def _ahead(k: int, size: int, n_steps: int, h: float, wave_of: list[WaveAhead],
           rngs: dict[int, np.random.Generator], measure: Any
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The block of steps ``k ... k + size - 1`` made ahead for every run of a chunk.

    Returns ``tau`` (size + 1, runs), the wave torque of each step and of the one after the
    block (0 past the stop time), ``slope`` (size, runs), its first-order slope over each step
    ``(tau(k + 1) - tau(k)) / h``, and ``noise`` (size, runs, 3), the sensor's noise terms of
    each sample (:meth:`gyrostab.sensor.MeasurementOverRuns.noise` of each run's next
    ``3 size`` normals, drawn as the single run draws them; empty without noise). Each run's
    values are made in its own contiguous row, then transposed once.
    """
    count = len(wave_of)
    ahead = min(size + 1, n_steps + 1 - k)
    by_run = np.zeros((count, size + 1))
    for r, wave in enumerate(wave_of):
        by_run[r, :ahead] = wave.block(k, k + ahead)
    tau = np.ascontiguousarray(by_run.T)
    slope = (tau[1:] - tau[:-1]) / h
    noise = np.empty((0, count, 3))
    if rngs:
        draws = np.zeros((count, size, 3))
        for r, rng in rngs.items():
            rng.standard_normal(out=draws[r])
        noise = measure.noise(np.ascontiguousarray(draws.transpose(1, 0, 2)))
    return tau, slope, noise


def _record(rec: dict[str, np.ndarray], column: int, names: list[str],
            state_only: dict[str, int], direct_only: bool, z: np.ndarray, tw: np.ndarray,
            spin: Any, rate_cmd: np.ndarray, sensed: np.ndarray, gyro_outputs: Any,
            roll_acceleration: Any, motor_outputs: Any) -> None:
    """Record the signals at this step (the single run's row, from the blocks' laws)."""
    if direct_only:  # only state columns requested: skip the derived outputs
        for name in names:
            rec[name][:, column] = z[state_only[name]]
        return
    phi, rate, alpha = z[0], z[1], z[2]
    motor_state = motor_outputs(alpha, z[3], z[4], z[5], rate_cmd, 0.0)
    gyro_y = gyro_outputs(spin, rate, alpha, motor_state[1])
    motor_y = motor_outputs(alpha, z[3], z[4], z[5], rate_cmd, gyro_y[1])
    roll_acc = roll_acceleration(phi, rate, tw + gyro_y[0], gyro_y[4])
    values = {
        "wave.tau_wave": tw, "ship.roll": phi, "ship.roll_rate": rate,
        "ship.roll_acc": roll_acc,
        "gyro.tau_roll": gyro_y[0], "gyro.tau_precession": gyro_y[1],
        "gyro.spin_speed": gyro_y[2], "gyro.angular_momentum": gyro_y[3],
        "gyro.added_roll_inertia": gyro_y[4],
        "gyro.spin_torque": gyro_outputs(spin, rate, alpha, motor_state[1], roll_acc)[5],
        "motor.precession": motor_y[0], "motor.precession_rate": motor_y[1],
        "motor.current": motor_y[2], "motor.voltage": motor_y[3],
        "sensor.roll_meas": sensed[0], "sensor.roll_rate_meas": sensed[1],
        "sensor.precession_meas": sensed[2], "controller.rate_cmd": rate_cmd,
    }
    for name in names:
        rec[name][:, column] = values[name]

