"""The vectorised batch against the single fast run of each of its runs, every case family.

A run of ``simulate_batch(engine="vectorised")`` does the single run's arithmetic in the same
order with the blocks' laws over runs (``*_over_runs``), the same wave made ahead and the same
noise stream, so it is the single run bit for bit (all 16 signals, at every sample) wherever
numpy's sin/cos are the C library's (the ``libm_numpy`` fixture, true on the project's
machines); elsewhere each transcendental may differ by an ulp, which the stable closed loop
keeps at rounding size (1e-9 of the signal allows for a regime decision taken one step apart).
Short horizons with the controller enabled early keep each case to a fraction of a second.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab import parameters, reference
from gyrostab.reference import batch as batch_module

#: The controller on from 0.5 s at full spin (the thesis cases start it at 40 s after the
#: spin-up): the closed loop is exercised within a short horizon.
QUICK = {"controller.enable_time": 0.5, "controller.ramp_time": 0.5,
         "gyro.spin_acceleration": 0.0}
STOP = 2.0

#: case family -> (thesis case, overrides)
FAMILIES = {
    "lqr": ("lqr_1000", QUICK),
    "pvpi": ("pvpi_1000", QUICK),
    "tm125": ("lqr_2000_tm125", QUICK),
    "free_decay (end stops, clipped motor)": ("free_decay_lqr", {}),
    "free_decay_pvpi": ("free_decay_pvpi", {}),
    "chirp": ("chirp_identification", {}),
    "undamped": ("undamped", {}),
    "tp": ("pvpi_1000_tp", QUICK),
    "yacht_15m": ("yacht_15m", QUICK),
    "rigid_body": ("lqr_1000", {**QUICK, "gyro.model": "rigid_body"}),
    "rigid_body free_decay (end stops, clipped motor)": (
        "free_decay_lqr", {"gyro.model": "rigid_body"}),
    "rigid_body spin-up, reversed spin": (
        "free_decay_lqr", {"gyro.model": "rigid_body", "gyro.spin_acceleration": 5.0,
                           "gyro.spin_direction": -1, "controller.k_roll": 64.38,
                           "controller.k_roll_rate": 8.89}),
}


@pytest.fixture
def forking(monkeypatch: pytest.MonkeyPatch) -> None:
    """The batch may fork although other threads run in this process: the suite's process
    keeps idle threads of other libraries (dask's offload thread, after the tuner's tests),
    beside which the batch otherwise steps alone (test_no_fork_while_other_threads_run)."""
    import os

    if not hasattr(os, "fork"):
        pytest.skip("no os.fork on this platform: the batch steps in one process")
    monkeypatch.setattr(batch_module, "_can_fork", lambda: True)


def seeded(case: str, overrides: dict, seeds=(1, 2)) -> list:
    base = parameters.thesis_case(case).params.with_overrides(dict(overrides))
    return [base.with_overrides({"wave.seed": s, "sensor.seed": s}) for s in seeds]


def assert_runs_equal(batch, singles, exact: bool) -> None:
    for i, single in enumerate(singles):
        np.testing.assert_array_equal(batch.time, single.time)
        for name, values in single.signals.items():
            if exact:
                np.testing.assert_array_equal(batch[name][i], values, err_msg=name)
            else:
                scale = max(float(np.max(np.abs(values))), 1e-300)
                np.testing.assert_allclose(batch[name][i], values, rtol=0, atol=1e-9 * scale,
                                           err_msg=name)


@pytest.mark.parametrize("family", list(FAMILIES))
def test_batch_run_is_the_single_fast_run(family, libm_numpy):
    case, overrides = FAMILIES[family]
    runs = seeded(case, overrides)
    singles = [reference.simulate(p, STOP, engine="fast") for p in runs]
    batch = reference.simulate_batch(runs, STOP, engine="vectorised", processes=1)
    assert_runs_equal(batch, singles, libm_numpy)
    for key in ("n_fallback_steps", "n_clipped_exact_steps"):
        assert batch.stats[key] == sum(s.stats[key] for s in singles)


def test_noise_blocks_draw_the_single_runs_normals():
    """The batch draws each run's noise in blocks of BLOCK_STEPS samples, the single run in
    chunks of 4,096: a generator's normals do not depend on how many are drawn per call (the
    premise of the block size), checked over blocks that end inside the single run's chunk."""
    from gyrostab.reference.fast import _DRAW_CHUNK

    single = np.random.default_rng(7).standard_normal((2 * _DRAW_CHUNK, 3))
    rng = np.random.default_rng(7)
    block = batch_module.BLOCK_STEPS
    blocks = [rng.standard_normal((n, 3))
              for n in (block, 1000, 3, 2 * _DRAW_CHUNK - block - 1003)]
    np.testing.assert_array_equal(np.concatenate(blocks), single)
    assert STOP / 1e-3 > batch_module.BLOCK_STEPS  # the families above cross a block's end


def test_free_decay_family_covers_the_end_stops_and_the_clipped_motor():
    """The family above that replays the nonlinear steps really takes them."""
    runs = seeded("free_decay_lqr", {})
    single = reference.simulate(runs[0], STOP, engine="fast")
    assert np.max(np.abs(single["motor.precession"])) > runs[0].motor.stop_angle
    assert single.stats["n_clipped_exact_steps"] > 100  # measured 345 (3 s)
    assert single.stats["n_fallback_steps"] > 10  # measured 57


def test_mixed_batch_in_chunks_and_processes_is_each_single_run(forking, monkeypatch, libm_numpy):
    """Modes, motor models, pendulum, lever arm and a fallback during the spin ramp in one
    batch; four chunks of runs stepped by this process and a forked worker change nothing
    (the worker writes its rows into the shared record arrays)."""
    monkeypatch.setattr(batch_module, "CHUNK_RUNS", 3)
    monkeypatch.setattr(batch_module, "PROCESS_RUNS", 1)
    monkeypatch.setattr(batch_module, "FORK_RUN_STEPS", 0)
    base = parameters.thesis_case("default").params.with_overrides(QUICK)
    runs = [
        base,
        base.with_overrides({"controller.mode": "pvpi"}),
        base.with_overrides({"controller.mode": "off", "wave.seed": 5}),
        base.with_overrides({"controller.mode": "body_state", "controller.k_body": 2.0}),
        base.with_overrides({"controller.mode": "precession_state",
                             "controller.precession_damping_gain": 0.5}),
        base.with_overrides({"motor.model": "first_order", "gyro.pendulum_stiffness": 0.3,
                             "sensor.lever_arm": 0.2, "sensor.seed": 3}),
        parameters.thesis_case("free_decay_lqr").params.with_overrides(
            {"gyro.spin_acceleration": 5.0}),  # end stops while the flywheel spins up
        base.with_overrides({"gyro.model": "rigid_body", "wave.seed": 6}),
        base.with_overrides({"gyro.spin_direction": -1, "controller.k_roll": 64.38,
                             "controller.k_roll_rate": 8.89}),
    ]
    singles = [reference.simulate(p, 1.5, engine="fast") for p in runs]
    assert singles[6].stats["n_fallback_steps"] > 0
    batch = reference.simulate_batch(runs, 1.5, engine="vectorised", processes=2)
    # 3 kinds of run: 7 thesis-gyro runs in 3 chunks of at most 3, the pendulum's and the
    # rigid body's in one each; the rows come back in the caller's order
    assert batch.stats["n_chunks"] == 5
    assert batch.stats["n_processes"] == 2
    assert_runs_equal(batch, singles, libm_numpy)
    for key in ("n_fallback_steps", "n_clipped_exact_steps"):  # the worker's counts came back
        assert batch.stats[key] == sum(single.stats[key] for single in singles)


def test_chunk_plan_keeps_one_kind_per_chunk_and_balances_the_work(forking, monkeypatch):
    """Runs of several kinds (thesis gyro, rigid body) are ordered by kind and chunked
    without mixing; the chunks go to the processes by their work (a rigid run counts 2)."""
    monkeypatch.setattr(batch_module, "CHUNK_RUNS", 4)
    base = parameters.thesis_case("lqr_1000").params
    rigid = base.with_overrides({"gyro.model": "rigid_body"})
    params = [base, rigid] * 5  # interleaved: 5 thesis, 5 rigid
    order, assignments = batch_module._chunk_plan(params, 2)
    assert order == [0, 2, 4, 6, 8, 1, 3, 5, 7, 9]
    sorted_kinds = [batch_module._kind(params[i]) for i in order]
    pieces = [piece for own in assignments for piece in own]
    assert sorted(pieces) == [(0, 2), (2, 5), (5, 8), (8, 10)]  # 5 runs -> 2 + 3 a kind
    for first, stop in pieces:
        assert len(set(sorted_kinds[first:stop])) == 1
    work = [sum((b - a) * (2 if sorted_kinds[a][0] else 1) for a, b in own)
            for own in assignments]
    assert sorted(work) == [7, 8]  # thesis 2, 3; rigid 2 x 3, 2 x 2: largest first
    # one kind, runs already by kind, or one process: the caller's order, contiguous chunks
    assert batch_module._chunk_plan([base] * 10, 2)[0] is None
    assert batch_module._chunk_plan([base] * 5 + [rigid] * 5, 2)[0] is None
    assert batch_module._chunk_plan(params, 1) == (None, [[(0, 3), (3, 7), (7, 10)]])


def _recording_forks(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The pids the batch forks, recorded (this process may have other children)."""
    import os

    forked: list[int] = []
    fork = os.fork

    def recording_fork() -> int:
        pid = fork()
        if pid:
            forked.append(pid)
        return pid

    monkeypatch.setattr(batch_module.os, "fork", recording_fork)
    return forked


def _reaped(pids: list[int]) -> bool:
    """Whether every one of ``pids`` has ended and been reaped (no zombie, none running)."""
    import os

    for pid in pids:
        try:
            os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            continue
        return False
    return bool(pids)


def _forked_batch(monkeypatch: pytest.MonkeyPatch, in_worker: object) -> None:
    """A batch of 4 runs in 2 processes whose worker calls ``in_worker()`` first."""
    import os

    monkeypatch.setattr(batch_module, "PROCESS_RUNS", 1)
    monkeypatch.setattr(batch_module, "FORK_RUN_STEPS", 0)
    parent = os.getpid()
    step_chunk = batch_module._run_chunk

    def chunk(*args: object, **kwargs: object) -> object:
        if os.getpid() != parent:
            in_worker()  # type: ignore[operator]
        return step_chunk(*args, **kwargs)

    monkeypatch.setattr(batch_module, "_run_chunk", chunk)
    runs = seeded("lqr_1000", QUICK, seeds=(1, 2, 3, 4))
    reference.simulate_batch(runs, 0.2, engine="vectorised", processes=2)


def test_a_worker_error_is_the_batch_error(forking, monkeypatch):
    """A worker's ModelError (a non-finite state) reaches the caller as itself, with its
    message; the worker is reaped."""
    from gyrostab.errors import ModelError

    def fail() -> None:
        raise ModelError("reference: non-finite state in the fast method by t = 0.1 s")

    forked = _recording_forks(monkeypatch)
    with pytest.raises(ModelError, match="non-finite state"):
        _forked_batch(monkeypatch, fail)
    assert _reaped(forked)


def test_a_killed_worker_is_an_error_naming_its_signal(forking, monkeypatch):
    import os
    import signal

    from gyrostab.errors import ModelError

    forked = _recording_forks(monkeypatch)
    with pytest.raises(ModelError, match=f"signal {int(signal.SIGKILL)}"):
        _forked_batch(monkeypatch, lambda: os.kill(os.getpid(), signal.SIGKILL))
    assert _reaped(forked)


def test_a_worker_ignores_the_stop_signals(forking, monkeypatch):
    """SIGINT, SIGTERM and SIGHUP sent to a worker: it goes on and sends its runs (its
    parent decides about a stop)."""
    import os
    import signal

    def signalled() -> None:
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            os.kill(os.getpid(), signum)

    forked = _recording_forks(monkeypatch)
    _forked_batch(monkeypatch, signalled)
    assert _reaped(forked)


def test_a_stop_in_the_parent_kills_the_workers(forking, monkeypatch):
    """KeyboardInterrupt in this process's chunk: the worker (which ignores SIGINT) is killed
    and reaped before the exception goes on."""
    import os

    monkeypatch.setattr(batch_module, "PROCESS_RUNS", 1)
    monkeypatch.setattr(batch_module, "FORK_RUN_STEPS", 0)
    forked = _recording_forks(monkeypatch)
    parent = os.getpid()
    step_chunk = batch_module._run_chunk

    def chunk(*args: object, **kwargs: object) -> object:
        if os.getpid() == parent:
            raise KeyboardInterrupt
        return step_chunk(*args, **kwargs)

    monkeypatch.setattr(batch_module, "_run_chunk", chunk)
    runs = seeded("lqr_1000", QUICK, seeds=(1, 2, 3, 4))
    with pytest.raises(KeyboardInterrupt):
        reference.simulate_batch(runs, 30.0, engine="vectorised", processes=2)
    assert _reaped(forked)


def test_a_small_batch_stays_in_this_process(forking):
    """Fewer run-steps than FORK_RUN_STEPS (here 128 runs x 100 steps): no worker forked."""
    runs = seeded("lqr_1000", QUICK, seeds=tuple(range(1, 129)))
    batch = reference.simulate_batch(runs, 0.1, engine="vectorised", processes=2)
    assert 128 * 100 < batch_module.FORK_RUN_STEPS
    assert batch.stats["n_processes"] == 1


def test_no_fork_while_other_threads_run(monkeypatch):
    """With another thread running, a batch steps in this process only."""
    import threading

    monkeypatch.setattr(batch_module, "PROCESS_RUNS", 1)
    monkeypatch.setattr(batch_module, "FORK_RUN_STEPS", 0)
    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:
        runs = seeded("lqr_1000", QUICK, seeds=(1, 2))
        batch = reference.simulate_batch(runs, 0.1, engine="vectorised", processes=2)
    finally:
        release.set()
        other.join()
    assert batch.stats["n_processes"] == 1


def test_batch_keeps_the_requested_signals_at_the_record_step(libm_numpy):
    runs = seeded("lqr_1000", QUICK, seeds=(4, 5, 6))
    batch = reference.simulate_batch(runs, 1.0, engine="vectorised", record_step=0.01,
                                     signals=("ship.roll", "motor.current"), processes=1)
    assert set(batch.signals) == {"ship.roll", "motor.current"}
    assert batch["ship.roll"].shape == (3, 101)
    single = reference.simulate(runs[1], 1.0, engine="fast", record_step=0.01)
    np.testing.assert_array_equal(batch.time, single.time)
    if libm_numpy:
        np.testing.assert_array_equal(batch["motor.current"][1], single["motor.current"])


def test_batch_rejects_runs_without_a_common_grid():
    a = parameters.thesis_case("default").params
    b = a.with_overrides({"sensor.sample_period": 0.002, "controller.sample_period": 0.002})
    with pytest.raises(Exception, match="same sample periods"):
        reference.simulate_batch([a, b], 0.1, engine="vectorised")
    with pytest.raises(Exception, match="unknown signal"):
        reference.simulate_batch([a], 0.1, engine="vectorised", signals=("ship.nope",))
    assert math.isfinite(a.ship.inertia)
