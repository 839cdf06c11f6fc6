"""Real-time pacing (cosim.pacing.RealTimePacer, ``simulate(real_time=...)``, ``run
--real-time``): deadlines on the wall clock, misses and lateness counted, trajectories
untouched (the pacer is an observer: it reads the clock and sleeps, never steps)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from fakes import lag

from cosim import in_memory_system, simulate
from cosim.pacing import RealTimePacer


class FakeWall:
    """A wall clock that moves only when slept on or advanced by hand [s]."""

    def __init__(self) -> None:
        self.now = 1000.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds


class FakeClock:
    current_time = 2.0  # a run that starts at t0 = 2 s
    meta: dict = {}


def test_pacer_waits_for_each_deadline_and_counts_misses():
    wall = FakeWall()
    pacer = RealTimePacer(2.0, clock=wall, sleep=wall.sleep)  # 2 simulated s per wall s
    observable = FakeClock()
    pacer.start(observable)
    pacer.step_complete(1, 2.1)  # deadline 1000.05: on time, sleeps 0.05 s
    wall.now += 0.3  # the next step takes 0.3 s of wall time
    pacer.step_complete(2, 2.2)  # deadline 1000.10, now 1000.35: 0.25 s late
    pacer.step_complete(3, 3.0)  # deadline 1000.50: absolute schedule, 0.15 s to wait
    assert wall.slept == pytest.approx([0.05, 0.15], abs=1e-9)  # float sums of 0.1-ish
    report = pacer.report()
    assert report["steps"] == 3 and report["deadline_misses"] == 1
    assert report["worst_lateness"] == pytest.approx(0.25, abs=1e-9)
    assert report["achieved_factor"] == pytest.approx(2.0, rel=1e-9)  # 1 s in 0.5 s
    pacer.finish()
    assert observable.meta["real_time"]["deadline_misses"] == 1


@pytest.mark.parametrize("factor", [0.0, -1.0, float("nan"), float("inf"), "fast"])
def test_pacer_refuses_a_bad_factor(factor):
    with pytest.raises(ValueError, match="real-time factor"):
        RealTimePacer(factor)


def _run(**options):
    slave = lag("a", 2.0, 1.0)
    system = in_memory_system([slave], [], base_step_size=0.01, stop_time=0.5)
    return simulate(system, slaves={"a": slave}, **options)


@pytest.mark.parametrize("factor", [1.0, 10.0])
def test_paced_run_takes_its_wall_time_and_keeps_the_trajectory(factor):
    free = _run()
    started = time.perf_counter()
    paced = _run(real_time=factor)
    wall = time.perf_counter() - started
    # 0.5 s simulated at FACTOR: never faster than its schedule (the last deadline is
    # 0.5 / FACTOR after the start); the upper bound only guards against a runaway sleep
    assert 0.5 / factor <= wall < 0.5 / factor + 5.0
    np.testing.assert_array_equal(paced["a.y"], free["a.y"])  # observer only: same bits
    report = paced.meta["real_time"]
    assert report["factor"] == factor and report["steps"] == 50
    assert 0 <= report["deadline_misses"] <= 50 and report["worst_lateness"] >= 0.0


@pytest.mark.fmu
@pytest.mark.slow  # 1 s in real time plus start-up of six FMUs: ~4 s idle, 10 s loaded
def test_cli_real_time_run_reports_misses_and_lateness(built_dir, tmp_path):
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "cosim", "run", str(built_dir /
                           "GyroStabilizer.ssp"), "--stop-time", "1", "--real-time",
                           "--no-plot", "--no-baseline", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    wall = time.perf_counter() - started
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    paced = summary["real_time"]
    assert paced["factor"] == 1.0 and paced["steps"] == 1000
    assert wall >= 1.0  # one simulated second took at least one wall second
    assert "real-time pacing" in proc.stdout and "steps late, worst" in proc.stdout
