"""``python -m cosim``: argument handling, exit codes, info / validate / run, progress, plots.

The tests that need the six built FMUs use the session ``built_dir`` fixture and are marked
``fmu``. Runs that instantiate FMUs go through a subprocess: the real entry point, and a
fresh interpreter per run, independent of the FMU instances other tests left behind.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim import cli
from cosim.cli import default_system
from cosim.progress import ProgressBar, format_duration
from cosim.result import SimulationResult
from cosim.studies.plots import amplitude_spectrum, envelope, plot_run

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RUN_TIMEOUT = 300  # [s] generous: the CI machine has 2 shared cores


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``python -m cosim ARGS`` in a fresh interpreter."""
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True,
                          text=True, timeout=RUN_TIMEOUT, cwd=cwd)


class FakeClock:
    """A wall clock the test advances by hand [s]."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


# ----------------------------------------------------------------------------- parsing
def test_help_and_missing_command():
    out = io.StringIO()
    assert cli.main([], out=out) == cli.EXIT_USAGE
    assert "run" in out.getvalue() and "validate" in out.getvalue()
    with pytest.raises(SystemExit) as exc:  # argparse prints help and exits 0
        cli.build_parser().parse_args(["run", "--help"])
    assert exc.value.code == 0


@pytest.mark.parametrize("argv", [
    ["run", "--algorithm", "euler"],        # not one of jacobi / gauss-seidel / iterative
    ["run", "--step", "-1e-3"],             # step must be > 0
    ["run", "--stop-time", "nan"],          # stop time must be finite
    ["run", "--window", "70"],              # a window is T0,T1
    ["run", "--window", "180,70"],          # T0 < T1
    ["frobnicate"],                         # unknown command
    ["info"],                               # SSP missing
])
def test_usage_errors_exit_2(argv, capsys):
    assert cli.main(argv) == cli.EXIT_USAGE
    assert "Traceback" not in capsys.readouterr().err


def test_parse_param_without_system_guesses_types():
    assert cli.parse_param("gyro.target_spin_speed=157.08") == ("gyro.target_spin_speed", 157.08)
    assert cli.parse_param("wave.seed=7") == ("wave.seed", 7)
    assert cli.parse_param("sensor.noise=false") == ("sensor.noise", False)
    assert cli.parse_param("controller.mode = off") == ("controller.mode", "off")


@pytest.mark.parametrize("text", ["ship.inertia", "inertia=1", "ship.=1", ".x=1", "ship.x="])
def test_parse_param_rejects_malformed_text(text):
    with pytest.raises(cli.UsageError, match="INSTANCE.VARIABLE=VALUE"):
        cli.parse_param(text)


def test_delegated_commands_forward_their_arguments(monkeypatch, capsys):
    seen: list[tuple[list[str], dict]] = []

    def fake_main(argv, **kwargs):
        seen.append((argv, kwargs))
        return 0

    def fake_delegated_main(name):
        if name in ("sweep", "size"):
            return fake_main
        module = cli.DELEGATED_MODULES[name]
        raise ModuleNotFoundError(f"No module named {module!r}", name=module)

    monkeypatch.setattr(cli, "_delegated_main", fake_delegated_main)
    assert cli.main(["sweep", "grid.toml", "--workers", "2"]) == cli.EXIT_OK
    assert cli.main(["size", "--sea", "ss3"]) == cli.EXIT_OK
    # both may run the FMUs (size with --fmu): they get the command line's way to the
    # project's system
    assert seen == [(["grid.toml", "--workers", "2"],
                     {"default_ssp": cli.ensure_default_system}),
                    (["--sea", "ss3"], {"default_ssp": cli.ensure_default_system})]
    assert cli.main(["report", "--quick"]) == cli.EXIT_USAGE  # module missing here
    assert "not available" in capsys.readouterr().err


def test_errors_are_reported_on_one_line_naming_instance_and_variable():
    from cosim.cli.errors import is_usage_error, one_line
    from cosim.manipulators import ScenarioError
    from cosim.slave import FMUError
    from cosim.ssp.system import SystemValidationError

    fmu_error = FMUError("ship", "fmi2ExitInitializationMode", 0.0, 3,
                         ["[Error] logStatusError: ship.inertia = -1.0: must be > 0"])
    line = one_line(fmu_error)
    assert "\n" not in line and line.startswith("ship: fmi2ExitInitializationMode")
    assert line.endswith("ship.inertia = -1.0: must be > 0")
    scenario = one_line(ScenarioError("scenario 'x':\n  event a: bad\n  event b: worse"))
    assert scenario == "scenario 'x': event a: bad; event b: worse"
    invalid = one_line(SystemValidationError(["p one", "p two"], "sys.ssp"))
    assert "\n" not in invalid and "p one" in invalid and "p two" in invalid
    assert is_usage_error(ScenarioError("x")) and not is_usage_error(fmu_error)


# ----------------------------------------------------------------------------- default build
def test_repo_root_holds_the_builder_and_the_sources():
    root = default_system.REPO_ROOT
    assert (root / "build_fmus.py").is_file() and (root / "src" / "gyrostab").is_dir()
    assert (root / "fmus" / "builder" / "__init__.py").is_file()


def test_the_command_line_gets_the_default_system_from_the_builder(tmp_path, monkeypatch):
    from fmus import builder

    asked: list[Path] = []

    def fake_default_system(build_dir, *, stream=None):
        asked.append(build_dir)
        if build_dir.name == "broken":
            raise builder.BuildError(f"the FMU build did not produce {build_dir}/x.ssp")
        return build_dir / default_system.SSP_NAME

    monkeypatch.setattr(builder, "default_system", fake_default_system)
    assert default_system.ensure_default_system(tmp_path) == tmp_path / default_system.SSP_NAME
    with pytest.raises(cli.UsageError, match="did not produce"):
        default_system.ensure_default_system(tmp_path / "broken")
    assert asked == [tmp_path, tmp_path / "broken"]


# ----------------------------------------------------------------------------- progress
def test_progress_bar_eta_and_real_time_factor():
    clock, stream = FakeClock(), io.StringIO()
    bar = ProgressBar(180.0, stream=stream, interactive=True, clock=clock)
    clock.now += 2.0
    bar(0.25, 45.0)  # the master's progress(fraction, time) callback
    # Fake-clock arithmetic on small decimals: equal up to float rounding (default rel 1e-6).
    assert bar.fraction == pytest.approx(0.25)
    assert bar.eta() == pytest.approx(6.0)  # 2 s for 25 % -> 6 s for the other 75 %
    assert bar.real_time_factor() == pytest.approx(22.5)
    drawn = stream.getvalue()
    assert drawn.startswith("\r") and "25.0%" in drawn and "ETA 6.0 s" in drawn
    clock.now += 6.0
    bar.close(180.0)
    assert stream.getvalue().endswith("180 s simulated in 8.0 s (22.5x real time)\n")


def test_progress_bar_stays_quiet_for_short_runs_and_pipes():
    clock, tty = FakeClock(), io.StringIO()
    bar = ProgressBar(10.0, stream=tty, interactive=True, clock=clock)
    clock.now += 0.5  # under a second: no live bar
    bar.update(5.0)
    assert tty.getvalue() == ""
    pipe = io.StringIO()  # StringIO is not a TTY: only the final line
    bar = ProgressBar(10.0, stream=pipe, clock=clock)
    for t in np.linspace(0.0, 10.0, 50):
        clock.now += 0.1
        bar.update(t)
    bar.close()
    bar.close()  # idempotent
    assert pipe.getvalue().count("\n") == 1 and "\r" not in pipe.getvalue()


def test_progress_in_a_log_is_a_plain_line_every_log_interval():
    clock, log = FakeClock(), io.StringIO()  # StringIO is not a TTY: a log file
    bar = ProgressBar(300.0, stream=log, clock=clock, label="tune", log_interval=10.0)
    for t in range(1, 301):  # 300 s of simulated time at 10 per wall second: 30 s of wall
        clock.now += 0.1
        bar.update(float(t))
    bar.close()
    lines = log.getvalue().splitlines()
    # a line at 10, 20 and 30 s of wall time (float sums of 0.1 may put the last one a step
    # late, never a line early), then the final one; no carriage return
    assert len(lines) in (3, 4) and "\r" not in log.getvalue()
    assert lines[0].startswith("tune [") and "/300.0 s" in lines[0] and "ETA" in lines[0]
    assert lines[-1].startswith("tune: 300 s simulated in 30.0 s")


def test_progress_bar_rejects_bad_times_and_formats_durations():
    with pytest.raises(ValueError, match="stop_time"):
        ProgressBar(1.0, 2.0)
    assert format_duration(4.24) == "4.2 s"
    assert format_duration(185.0) == "3 min 05 s"
    assert format_duration(3720.0) == "1 h 02 min"
    assert format_duration(float("inf")) == "?"


# ----------------------------------------------------------------------------- plots
def test_amplitude_spectrum_peak_equals_sine_amplitude():
    time = np.arange(0.0, 100.0, 0.01)  # 100 s: 0.4 Hz falls exactly on bin 40
    freq, amp = amplitude_spectrum(time, 3.0 * np.sin(2 * np.pi * 0.4 * time))
    assert freq[np.argmax(amp)] == pytest.approx(0.4, abs=1e-12)  # k/T with T = 100 s exactly
    assert amp.max() == pytest.approx(3.0, rel=1e-9)  # on-bin sine: exact up to rounding


def test_envelope_keeps_every_buckets_extremes_in_time_order():
    rng = np.random.default_rng(5)
    time = np.arange(100_003) * 1e-3
    signal = np.cumsum(rng.standard_normal(time.size))
    t, y = envelope(time, signal, buckets=1000)
    keep = np.searchsorted(time, t)
    assert np.array_equal(time[keep], t) and np.array_equal(signal[keep], y)  # a subset
    assert np.all(np.diff(t) > 0) and t[0] == time[0] and t[-1] == time[-1]
    assert len(t) <= 2 * 1000 + 2 + 100_003 % 1000  # 2 per bucket, the ends, the remainder
    per = time.size // 1000
    for k in (0, 1, 517, 999):  # each bucket's minimum and maximum are drawn
        block = signal[k * per:(k + 1) * per]
        assert block.min() in y and block.max() in y
    assert y.min() == signal.min() and y.max() == signal.max()
    short = np.arange(10.0)  # at most 2 samples per bucket: every sample
    assert np.array_equal(envelope(short, short, buckets=5)[0], short)


def test_plot_run_writes_four_annotated_pngs(tmp_path, monkeypatch):
    import matplotlib.figure

    texts: dict[str, list[str]] = {}
    save = matplotlib.figure.Figure.savefig

    def keep_texts(fig, path, *args, **kwargs):  # every string drawn, per file
        drawn = [t.get_text() for t in fig.texts]
        for ax in fig.axes:
            drawn += [ax.get_title(), ax.get_title("left"), *(t.get_text() for t in ax.texts)]
            legend = ax.get_legend()
            drawn += [t.get_text() for t in legend.get_texts()] if legend else []
        texts[Path(path).name] = drawn
        return save(fig, path, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep_texts)
    time = np.arange(0.0, 40.0, 0.05)  # coarse on purpose: rendering time, not accuracy
    roll = np.radians(1.0) * np.sin(2 * np.pi * 0.4 * time)
    damped = SimulationResult(time, ["ship.roll", "motor.precession", "motor.current"],
                              np.column_stack([0.3 * roll, 10 * roll, 50 * roll]), {})
    baseline = SimulationResult(time, ["ship.roll"], roll[:, None], {})
    summary = {"system": "build/GyroStabilizer.ssp", "parameter_set": "lqr_1000",
               "params": {"wave.gain": 1.25}, "events": ["60:sensor.roll_meas set 0.0"],
               "fft_area_ratio": 0.1817, "psd_area_ratio": 0.0155, "fft_area_band_hz": 2.0,
               "goal_fft_area_ratio": 0.15, "passed": False}
    limits = {"braking": np.radians(65.0), "end_stop": np.radians(70.0), "current": 5.0}
    files = plot_run(damped, tmp_path, baseline=baseline, enable_time=10.0, window=(20.0, 40.0),
                     limits=limits, figures=summary)
    assert [f.name for f in files] == ["roll.png", "precession.png", "current.png",
                                       "spectra.png"]
    for f in files:
        assert f.read_bytes()[:8] == PNG_SIGNATURE and f.stat().st_size > 10_000
        # the title says which run: system, set, overrides, events
        assert ("GyroStabilizer.ssp  ·  set lqr_1000  ·  wave.gain=1.25  ·  events "
                "60:sensor.roll_meas set 0.0") in texts[f.name]
    assert "braking angle ±65°" in texts["precession.png"]
    assert "end stops ±70°" in texts["precession.png"]
    assert "current limit ±5 A" in texts["current.png"]
    assert "verdict band 0-2 Hz" in texts["spectra.png"]
    assert ("FFT-area ratio 0.1817 (goal < 0.15: FAIL)\nPSD-area ratio 0.0155 (2nd figure)"
            in texts["spectra.png"])



def test_plot_run_asks_for_the_summary_after_the_time_series_and_draws_the_same(tmp_path):
    from cosim.studies.plots import run_context

    time = np.arange(0.0, 40.0, 0.05)  # coarse on purpose: rendering time, not accuracy
    roll = np.radians(1.0) * np.sin(2 * np.pi * 0.4 * time)
    damped = SimulationResult(time, ["ship.roll", "motor.precession", "motor.current"],
                              np.column_stack([0.3 * roll, 10 * roll, 50 * roll]), {})
    baseline = SimulationResult(time, ["ship.roll"], roll[:, None], {})
    summary = {"system": "s.ssp", "parameter_set": "default", "params": {}, "events": [],
               "fft_area_ratio": 0.1817, "psd_area_ratio": 0.0155, "fft_area_band_hz": 2.0,
               "goal_fft_area_ratio": 0.15, "passed": False}
    given = plot_run(damped, tmp_path / "given", baseline=baseline, enable_time=10.0,
                     window=(20.0, 40.0), figures=summary)
    drawn_before: list[list[str]] = []

    def later():  # the time series are on disk when the summary is asked for
        drawn_before.append(sorted(p.name for p in (tmp_path / "later").iterdir()))
        return summary

    asked = plot_run(damped, tmp_path / "later", baseline=baseline, enable_time=10.0,
                     window=(20.0, 40.0), figures=later, context=run_context(summary))
    assert drawn_before == [["current.png", "precession.png", "roll.png"]]
    for a, b in zip(given, asked, strict=True):
        assert a.name == b.name and a.read_bytes() == b.read_bytes()


# ----------------------------------------------------------------------------- built system
def _broken_copy(built_dir: Path, target: Path) -> Path:
    """Unpacked copy of the built SSP with four deliberate faults in its SSD."""
    with zipfile.ZipFile(built_dir / "GyroStabilizer.ssp") as archive:
        archive.extractall(target)
    ssd = target / "SystemStructure.ssd"
    text = ssd.read_text()
    faults = [
        ('endElement="sensor" endConnector="roll"', 'endElement="sensor" endConnector="rol"'),
        ('source="resources/Wave.fmu"', 'source="resources/Waves.fmu"'),
        ('<ssd:Connection startElement="gyro" startConnector="tau_roll" endElement="ship" '
         'endConnector="tau_gyro" />',
         '<ssd:Connection startElement="gyro" startConnector="tau_roll" endElement="ship" '
         'endConnector="tau_gyro" />\n      <ssd:Connection startElement="motor" '
         'startConnector="current" endElement="ship" endConnector="tau_gyro" />'),
        ('<ssd:Connection startElement="controller" startConnector="rate_cmd"',
         '<ssd:Connection startElement="ship" startConnector="tau_wave" endElement="gyro" '
         'endConnector="roll_rate" />\n      <ssd:Connection startElement="controller" '
         'startConnector="rate_cmd"'),
    ]
    for old, new in faults:
        assert old in text, f"the built SSD changed; fault not injected: {old}"
        text = text.replace(old, new, 1)
    ssd.write_text(text)
    return target


@pytest.mark.fmu
def test_validate_built_system_is_clean(built_dir, capsys):
    assert cli.main(["validate", str(built_dir / "GyroStabilizer.ssp")]) == cli.EXIT_OK
    assert "valid (6 components" in capsys.readouterr().out


@pytest.mark.fmu
def test_validate_broken_ssd_lists_every_problem_and_exits_2(built_dir, tmp_path, capsys):
    broken = _broken_copy(built_dir, tmp_path / "broken")
    assert cli.main(["validate", str(broken)]) == cli.EXIT_USAGE
    out = capsys.readouterr().out
    problems = [line for line in out.splitlines() if line.startswith("  - ")]
    assert len(problems) >= 4
    assert any("Waves.fmu" in p for p in problems)                      # missing FMU
    assert any("sensor" in p and "'rol'" in p for p in problems)        # unknown variable
    assert any("ship.tau_gyro" in p and "already fed" in p for p in problems)  # fed twice
    assert any("ship.tau_wave" in p and "causality" in p for p in problems)    # input as start
    assert "gyro.roll_rate" in out  # fed twice too, by the reversed connection


@pytest.mark.fmu
def test_info_lists_components_variables_connections_sets(built_dir, capsys):
    assert cli.main(["info", str(built_dir / "GyroStabilizer.ssp")]) == cli.EXIT_OK
    out = capsys.readouterr().out
    for instance in ("wave", "ship", "gyro", "motor", "sensor", "controller"):
        assert f"  {instance}: resources/" in out
    assert "ship.roll -> sensor.roll" in out
    assert "gyro.tau_roll -> ship.tau_gyro" in out
    assert "[rad/s]" in out and "[N.m]" in out  # units shown
    assert "enable_time" in out and "lqr_1000" in out and "pvpi_2000" in out
    assert "stop 180 s" in out and "base step 0.001 s" in out  # thesis default experiment


@pytest.mark.fmu
def test_run_with_unknown_parameter_or_set_is_one_usage_line(built_dir, tmp_path, capsys):
    # In-process is safe here: the errors are found before any FMU is instantiated.
    ssp = str(built_dir / "GyroStabilizer.ssp")
    assert cli.main(["run", ssp, "--param", "ship.mass=3", "--out", str(tmp_path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "ship" in lines[0] and "'mass'" in lines[0]
    assert cli.main(["run", ssp, "--param", "ship.roll=0.1", "--out", str(tmp_path)]) == 2
    assert "causality 'output'" in capsys.readouterr().err
    assert cli.main(["run", ssp, "--set", "lqr_9999", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "lqr_9999" in err and "lqr_1000" in err  # names the available sets
    assert cli.main(["run", ssp, "--event", "5:ship.nothing=1", "--out", str(tmp_path)]) == 2
    assert "ship.nothing" in capsys.readouterr().err
    assert cli.main(["run", ssp, "--output-step", "0.0015", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--output-step 0.0015: not a whole number of steps" in err[0]
    assert cli.main(["run", ssp, "--output-step", "0.0005", "--out", str(tmp_path)]) == 2
    assert "not a whole number of steps" in capsys.readouterr().err
    assert cli.main(["run", ssp, "--stop-time", "2", "--output-step", "3",
                     "--out", str(tmp_path)]) == 2
    assert "--output-step 3: longer than the run" in capsys.readouterr().err


@pytest.mark.fmu
@pytest.mark.slow  # two interpreters instantiating six FMUs: ~4 s idle, 11 s loaded
def test_run_with_invalid_parameter_value_is_a_simulation_error(built_dir, tmp_path):
    proc = run_cli("run", built_dir / "GyroStabilizer.ssp", "--param", "ship.inertia=-1",
                   "--stop-time", "0.1", "--no-baseline", "--no-plot", "--out", tmp_path)
    assert proc.returncode == cli.EXIT_SIMULATION_ERROR
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("simulation error: ") and "ship" in last and "inertia" in last
    assert "Traceback" not in proc.stderr
    debug = run_cli("run", built_dir / "GyroStabilizer.ssp", "--param", "ship.inertia=-1",
                    "--stop-time", "0.1", "--no-baseline", "--no-plot", "--out", tmp_path,
                    "--debug")
    assert debug.returncode == cli.EXIT_SIMULATION_ERROR and "Traceback" in debug.stderr


@pytest.mark.fmu
@pytest.mark.slow  # two 1 s runs of six FMUs in fresh interpreters: ~6 s idle, 15 s loaded
def test_short_run_writes_results_summary_and_plots(built_dir, tmp_path):
    out = tmp_path / "run"
    stop_time, step, output_step = 1.0, 1e-3, 0.01  # the default output step
    proc = run_cli("run", built_dir / "GyroStabilizer.ssp", "--set", "lqr_1000",
                   "--stop-time", stop_time, "--out", out, "--event",
                   "0.5:wave.gain=2.0")
    assert proc.returncode == cli.EXIT_OK, proc.stderr
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "ship.roll" in header and "motor.precession" in header
    rows = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    assert rows.shape[0] == round(stop_time / output_step) + 1  # t0 included
    # The master's grid is t0 + n*h; the CSV keeps 17 significant digits: far below 1e-12 s.
    np.testing.assert_allclose(rows[:, 0], np.arange(rows.shape[0]) * output_step, atol=1e-12)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == round(stop_time / step)
    assert summary["output_step"] == pytest.approx(output_step, rel=1e-12)  # 10 x 1 ms
    assert summary["parameter_set"] == "lqr_1000" and summary["algorithm"] == "jacobi"
    assert summary["psd_area_ratio"] is not None  # the baseline ran
    # last 60 % of the run (it ends before the thesis window 70-180 s); float rounding only
    assert summary["window"] == pytest.approx([0.4, 1.0], abs=1e-12)
    assert summary["events"] == ["0.5:wave.gain set 2.0"]
    # the set switches the controller on at 40 s: a 1 s run is the uncontrolled rig's, said
    # loudly, with no verdict and no thesis column
    assert summary["enable_time"] == 40.0 and summary["passed"] is None
    assert "never switches on" in summary["warnings"][0]
    assert proc.stdout.startswith("WARNING: the controller never switches on in this run")
    assert summary["thesis_comparable"] is False
    for name in ("roll.png", "precession.png", "current.png", "spectra.png"):
        assert (out / name).read_bytes()[:8] == PNG_SIGNATURE
    assert "FFT-area ratio" in proc.stdout and "roll RMS" in proc.stdout
    baseline = np.loadtxt(out / "baseline.csv", delimiter=",", skiprows=1)
    assert baseline.shape[0] == rows.shape[0]

    # Every step in the CSV: the rows above are every 10th of these, the same text; the
    # summary's figures are the same (both come from every step)
    every = tmp_path / "every"
    proc = run_cli("run", built_dir / "GyroStabilizer.ssp", "--set", "lqr_1000",
                   "--stop-time", stop_time, "--out", every, "--event",
                   "0.5:wave.gain=2.0", "--output-step", step)
    assert proc.returncode == cli.EXIT_OK, proc.stderr
    for name in ("results.csv", "baseline.csv"):
        thin, full = ((d / name).read_text().splitlines() for d in (out, every))
        assert len(full) == round(stop_time / step) + 2 and thin[0] == full[0]
        assert thin[1:] == full[1::10]
    again = json.loads((every / "summary.json").read_text())
    timing = ("wall_time", "real_time_factor", "baseline_wall_time", "output_step")
    assert {k: v for k, v in again.items() if k not in timing} == {
        k: v for k, v in summary.items() if k not in timing}
    shutil.rmtree(out)
    shutil.rmtree(every)
