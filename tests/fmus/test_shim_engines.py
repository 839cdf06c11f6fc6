"""The calls the shim serves itself give the same bits as pythonfmu's binary, in every engine.

``GYROSTAB_SHIM_SERVE=0`` makes the shim forward every call to pythonfmu's binary (the path
of an FMU whose slave does not register, and of the shim before it served calls). Each engine
the interop suite runs (tests/interop/engines.py: our master, libcosim inline, ecospy, the
ecos CLI, fmpy) runs the built SSP both ways, one after the other, for 1 s of the
``free_decay_lqr`` set (the controller acts from t = 0), recording every output of the six
FMUs; the trajectories must be equal bit for bit (the ecos CLI's 6-decimal CSV included).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "interop"))

import engines  # noqa: E402

pytestmark = [pytest.mark.fmu, pytest.mark.interop]

VARIABLES = ["wave.tau_wave", "ship.roll", "ship.roll_rate", "ship.roll_acc", "gyro.tau_roll",
             "gyro.tau_precession", "gyro.spin_speed", "gyro.angular_momentum",
             "motor.precession", "motor.precession_rate", "motor.current", "motor.voltage",
             "sensor.roll_meas", "sensor.roll_rate_meas", "sensor.precession_meas",
             "controller.rate_cmd"]


@pytest.mark.parametrize("engine", ["master", "libcosim", "ecospy", "ecos_cli", "fmpy"])
def test_served_and_forwarded_calls_give_the_same_trajectories(engine, built_dir, tmp_path,
                                                               monkeypatch, request):
    if engine.startswith("ecos"):
        request.getfixturevalue("ecos_engine")
    ssp = str(Path(built_dir) / "GyroStabilizer.ssp")
    runs = {}
    for serve in ("1", "0"):
        monkeypatch.setenv("GYROSTAB_SHIM_SERVE", serve)
        run = engines.run(engine, ssp, "free_decay_lqr", 1.0, 1e-3, VARIABLES,
                          tmp_path / f"{engine}_{serve}.npz")
        assert run["returncode"] == 0, f"{engine} failed: {run['stderr']}"
        runs[serve] = run
    for variable in VARIABLES:
        served, forwarded = runs["1"][variable], runs["0"][variable]
        assert np.isfinite(served).sum() >= 0.99 * len(served), variable
        assert np.array_equal(served, forwarded, equal_nan=True), variable
