"""The Python API as a notebook user meets it: every option visible to help(), units per
signal, ``to_pandas()``, and the CLI's run figures from :func:`cosim.studies.summarize`."""

from __future__ import annotations

import builtins
import inspect
import json
import subprocess
import sys

import numpy as np
import pytest

import cosim
from cosim import Execution, SimulationResult, simulate
from cosim.studies import format_summary, summarize


def test_simulate_names_every_option_of_execution():
    sim = inspect.signature(simulate).parameters
    assert not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sim.values())
    ex = inspect.signature(Execution.__init__).parameters
    # every Execution option is a named parameter of simulate (none behind **options)
    assert set(ex) - {"self", "system"} <= set(sim)
    for name in ("parameter_set", "params", "stop_time", "real_time", "algorithm"):
        assert name in sim and (f"{name} :" in (simulate.__doc__ or "")
                                or f"{name}," in (simulate.__doc__ or "")), name


def test_help_of_execution_init_lists_its_parameters():
    doc = Execution.__init__.__doc__ or ""
    for name in ("parameter_set :", "params :", "stop_time", "step_size :", "algorithm :"):
        assert name in doc


def test_result_units_and_to_pandas():
    time = np.arange(4) * 0.5
    data = np.column_stack([np.sin(time), np.cos(time)])
    r = SimulationResult(time, ["ship.roll", "motor.current"], data, {"algorithm": "jacobi"},
                         units={"ship.roll": "rad", "motor.current": "A"})
    assert r.units == {"ship.roll": "rad", "motor.current": "A"}
    frame = r.to_pandas()
    assert list(frame.columns) == ["ship.roll", "motor.current"]
    assert frame.index.name == "time"
    np.testing.assert_array_equal(frame.index.to_numpy(), time)
    np.testing.assert_array_equal(frame["ship.roll"].to_numpy(), data[:, 0])  # a copy, exact
    assert frame.attrs["units"]["motor.current"] == "A"
    assert SimulationResult(time, ["a.b"], data[:, :1], {}).units == {"a.b": ""}


def test_to_pandas_without_pandas_says_how_to_get_it(monkeypatch):
    real_import = builtins.__import__

    def no_pandas(name, *args, **kwargs):
        if name == "pandas" or name.startswith("pandas."):
            raise ImportError("No module named 'pandas'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pandas)
    r = SimulationResult(np.zeros(1), ["a.b"], np.zeros((1, 1)), {})
    with pytest.raises(ImportError, match="pip install pandas"):
        r.to_pandas()


@pytest.mark.fmu
def test_fmu_run_carries_the_model_description_units(built_dir):
    r = simulate(built_dir / "GyroStabilizer.ssp", stop_time=0.01,
                 record=("ship.roll", "ship.roll_rate", "gyro.tau_roll", "motor.current"))
    assert r.units == {"ship.roll": "rad", "ship.roll_rate": "rad/s", "gyro.tau_roll": "N.m",
                       "motor.current": "A"}
    assert r.meta["parameter_values"]["controller"]["enable_time"] == 40.0  # the default set


@pytest.mark.fmu
@pytest.mark.slow  # two 1 s runs in-process and two in a CLI child: ~8 s idle, 20 s loaded
def test_summarize_gives_the_figures_the_cli_prints(built_dir, tmp_path):
    ssp = built_dir / "GyroStabilizer.ssp"
    damped = simulate(ssp, parameter_set="lqr_1000", stop_time=1.0)
    undamped = simulate(ssp, parameter_set="lqr_1000", stop_time=1.0,
                        params={"controller.mode": "off"})
    ours = summarize(damped, baseline=undamped, window=(0.4, 1.0))
    proc = subprocess.run([sys.executable, "-m", "cosim", "run", str(ssp), "--set", "lqr_1000",
                           "--stop-time", "1", "--window", "0.4,1", "--no-plot", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    cli = json.loads((tmp_path / "summary.json").read_text())
    for key in ("roll_rms_deg", "roll_max_deg", "precession_max_deg", "fft_area_ratio",
                "psd_area_ratio", "baseline_roll_rms_deg"):
        assert ours[key] == cli[key], key  # same runs, same code: equal to the last bit
    assert "FFT-area ratio" in format_summary(ours)
    assert cosim.studies.summarize is summarize
