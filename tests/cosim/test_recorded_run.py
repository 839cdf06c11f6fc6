"""One recorded-run protocol (gyrostab.recorded.RecordedRun) met by every result type."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.result import SimulationResult
from cosim.studies import report
from gyrostab import parameters, reference
from gyrostab.recorded import RecordedRun


@pytest.fixture(scope="module")
def runs() -> dict[str, RecordedRun]:
    t = np.linspace(0.0, 1.0, 11)
    roll = np.sin(t)
    simulation = SimulationResult(t, ["ship.roll"], roll[:, None],
                                  {"parameter_set": "lqr_1000", "wall_time": 0.5})
    p = parameters.thesis_case("default").params
    single = reference.simulate(p, 0.05, engine="fast")
    batch = reference.simulate_batch([p, p], 0.05, signals=("ship.roll",))
    stored = report.Run(report.Case("x", "lqr_1000", {}, 1.0), t, {"ship.roll": roll}, 0.5)
    return {"SimulationResult": simulation, "reference.Result": single,
            "BatchResult.run": batch.run(1), "report.Run": stored}


@pytest.mark.parametrize("kind", ["SimulationResult", "reference.Result", "BatchResult.run",
                                  "report.Run"])
def test_every_result_type_is_a_recorded_run(runs, kind):
    run = runs[kind]
    assert isinstance(run, RecordedRun)
    assert "ship.roll" in run and "not.recorded" not in run
    assert "ship.roll" in tuple(run.names)
    assert np.asarray(run["ship.roll"]).shape == np.asarray(run.time).shape
    assert isinstance(dict(run.meta), dict) and isinstance(float(run.wall_time), float)
