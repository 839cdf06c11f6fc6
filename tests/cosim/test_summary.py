"""Run-summary maths on synthetic signals with known answers (no FMUs).

Signals are sines of the rig's roll frequency (0.4 Hz, thesis Fig 6.8) sampled at 100 Hz, so
every window below holds whole periods and the closed forms (RMS = A/√2, MAX = A, FFT-area
ratio of a scaled copy = scale, PSD-area ratio = scale²) apply.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cosim.result import SimulationResult
from cosim.studies.summary import (
    DEFAULT_WINDOW_FRACTION,
    FFT_AREA_BAND_HZ,
    GOAL_FFT_AREA_RATIO,
    format_summary,
    resolve_window,
    write_summary,
)
from cosim.studies.summary import summarize as _summarize
from gyrostab import parameters

ROLL_FREQUENCY = 0.4  # [Hz], the rig's roll resonance (thesis §6.3)
DT = 0.01  # [s]


def summarize(result, **kwargs):
    """The summary of a run of the thesis case its set names, as ``cosim run`` asks for it
    (the command knows the case; :func:`cosim.studies.summary.summarize` never looks it up)."""
    name = result.meta.get("parameter_set")
    if "thesis_case" not in kwargs and name in parameters.thesis_case_names():
        kwargs["thesis_case"] = parameters.thesis_case(name)
    return _summarize(result, **kwargs)


def make_result(
    roll_amplitude_deg: float,
    *,
    stop_time: float = 180.0,
    precession_amplitude_deg: float | None = 20.0,
    parameter_set: str | None = "lqr_1000",
    wall_time: float = 4.0,
    seed: int | None = None,
) -> SimulationResult:
    """A result with ship.roll (and motor.precession) sines; optional seeded noise."""
    time = np.round(np.arange(0.0, stop_time + DT / 2, DT), 10)
    roll = np.radians(roll_amplitude_deg) * np.sin(2 * np.pi * ROLL_FREQUENCY * time)
    if seed is not None:
        roll = roll + np.radians(0.05) * np.random.default_rng(seed).standard_normal(time.size)
    columns, names = [roll], ["ship.roll"]
    if precession_amplitude_deg is not None:
        names.append("motor.precession")
        columns.append(np.radians(precession_amplitude_deg)
                       * np.cos(2 * np.pi * ROLL_FREQUENCY * time))
    meta = {"parameter_set": parameter_set, "algorithm": "jacobi", "step_size": DT,
            "wall_time": wall_time, "steps": time.size - 1}
    return SimulationResult(time, names, np.column_stack(columns), meta)


# ----------------------------------------------------------------------------- maths
def test_half_amplitude_gives_psd_area_ratio_one_quarter():
    summary = summarize(make_result(1.0), baseline=make_result(2.0))
    # PSD areas of a signal and its exact half on the same grid: 0.25 up to rounding.
    assert summary["psd_area_ratio"] == pytest.approx(0.25, rel=1e-12)
    # The FFT-amplitude area (the thesis's printed figure) scales with the amplitude.
    assert summary["fft_area_ratio"] == pytest.approx(0.5, rel=1e-12)
    # RR = 1 − σ_c/σ_u = 50 % exactly for an exact half (ratio of two RMS values).
    assert summary["roll_reduction_percent"] == pytest.approx(50.0, rel=1e-12)
    assert summary["passed"] is False


def test_psd_area_ratio_of_noisy_signal_against_itself_is_one():
    noisy = make_result(1.0, seed=1234)
    summary = summarize(noisy, baseline=make_result(1.0, seed=1234))
    assert summary["psd_area_ratio"] == pytest.approx(1.0, rel=1e-12)  # identical signals
    assert summary["roll_reduction_percent"] == pytest.approx(0.0, abs=1e-9)  # 100·(1 − 1)


@pytest.mark.parametrize(("scale", "passed"),
                         [(0.1, True), (0.149, True), (0.151, False), (0.3, False)])
def test_pass_fail_is_judged_on_the_fft_area_ratio(scale, passed):
    # FFT-area ratio = scale (linear in the amplitude): 0.1, 0.149 pass (< 0.15), 0.151 fails;
    # 0.3 fails although its PSD-area ratio 0.09 is below 0.15 (the verdict is not the PSD's).
    summary = summarize(make_result(2.0 * scale), baseline=make_result(2.0))
    assert summary["fft_area_ratio"] == pytest.approx(scale, rel=1e-9)  # exact scaling
    assert summary["psd_area_ratio"] == pytest.approx(scale**2, rel=1e-9)  # exact scaling
    assert summary["goal_fft_area_ratio"] == GOAL_FFT_AREA_RATIO == 0.15
    assert summary["fft_area_band_hz"] == FFT_AREA_BAND_HZ == 2.0
    assert summary["passed"] is passed


def test_rms_and_max_in_degrees_match_the_sine_closed_forms():
    summary = summarize(make_result(1.5, precession_amplitude_deg=25.0))
    # 110 s = 44 whole periods, 11001 samples: the extra end sample biases RMS by < 1e-4.
    assert summary["roll_rms_deg"] == pytest.approx(1.5 / math.sqrt(2), rel=1e-4)
    assert summary["precession_rms_deg"] == pytest.approx(25.0 / math.sqrt(2), rel=1e-4)
    # Peaks fall on the 10 ms grid up to half a sample: 1 − cos(2π·0.4·0.005) < 1e-4.
    assert summary["roll_max_deg"] == pytest.approx(1.5, rel=1e-4)
    assert summary["precession_max_deg"] == pytest.approx(25.0, rel=1e-4)


def test_without_baseline_the_ratio_and_verdict_are_missing():
    summary = summarize(make_result(1.0))
    assert summary["psd_area_ratio"] is None
    assert summary["roll_reduction_percent"] is None
    assert summary["passed"] is None
    assert summary["baseline_roll_rms_deg"] is None


def test_missing_precession_gives_none_not_an_error():
    summary = summarize(make_result(1.0, precession_amplitude_deg=None))
    assert summary["precession_rms_deg"] is None and summary["precession_max_deg"] is None
    assert summary["roll_rms_deg"] is not None


def test_run_figures_wall_time_real_time_factor_steps():
    summary = summarize(make_result(1.0, wall_time=4.0))
    assert summary["wall_time"] == 4.0
    assert summary["real_time_factor"] == pytest.approx(180.0 / 4.0, rel=1e-12)  # one division
    assert summary["steps"] == 18000
    assert summary["algorithm"] == "jacobi" and summary["step_size"] == DT


# ----------------------------------------------------------------------------- window
def test_window_comes_from_the_thesis_case_named_by_the_set():
    summary = summarize(make_result(1.0, parameter_set="lqr_1000"))
    assert summary["window"] == [70.0, 180.0]  # thesis Table 6.5, 1000 rpm
    assert summary["window_source"] == "thesis case lqr_1000"
    assert summary["thesis"]["roll_rms_deg"] == 0.3497  # copied from the data file
    # The thesis's FFT-area ratio for LQR at 1000 rpm: 0.0389 / 0.3890.
    assert summary["thesis"]["fft_area_ratio"] == pytest.approx(0.1, rel=1e-9)  # one division
    assert summary["thesis_comparable"] is True


def test_the_summary_never_finds_a_thesis_case_by_the_sets_name():
    summary = _summarize(make_result(1.0, parameter_set="lqr_1000"))
    assert summary["thesis_case"] is None and summary["thesis"] == {}
    assert summary["window_source"] == "last 60 % of the run"


def test_window_is_the_last_60_percent_without_a_thesis_case():
    result = make_result(1.0, stop_time=50.0, parameter_set="not_a_thesis_case")
    window, source = resolve_window(result)
    # (t_end − 0.6·span, t_end): two float operations on round numbers
    assert window == pytest.approx((50.0 * (1 - DEFAULT_WINDOW_FRACTION), 50.0), abs=1e-12)
    assert source == "last 60 % of the run"
    assert summarize(result)["thesis"] == {}


def test_run_shorter_than_the_thesis_case_window_falls_back_and_is_not_comparable():
    summary = summarize(make_result(1.0, stop_time=20.0, parameter_set="lqr_1000"))
    assert summary["window"] == pytest.approx([8.0, 20.0], abs=1e-12)  # 20 − 0.6·20, rounding
    assert summary["thesis_comparable"] is False
    assert "thesis" not in format_summary(summary).splitlines()[0]


def test_explicit_window_wins_and_bad_windows_are_rejected():
    result = make_result(1.0)
    assert summarize(result, window=(10.0, 20.0))["window"] == [10.0, 20.0]
    with pytest.raises(ValueError, match="window"):
        resolve_window(result, (30.0, 10.0))
    with pytest.raises(ValueError, match="outside the run"):
        resolve_window(result, (200.0, 300.0))


# ----------------------------------------------------------------------------- output
def test_summary_json_round_trip_has_no_nan(tmp_path):
    summary = summarize(make_result(0.2), baseline=make_result(2.0))
    path = write_summary(summary, tmp_path / "out" / "summary.json")
    loaded = json.loads(path.read_text())
    assert loaded["psd_area_ratio"] == summary["psd_area_ratio"]  # JSON floats round-trip exactly
    assert loaded["passed"] is True
    assert "NaN" not in path.read_text()


def test_table_shows_values_verdict_and_thesis_column():
    summary = summarize(make_result(0.2), baseline=make_result(2.0))
    table = format_summary(summary)
    assert "PASS" in table
    rows = {line[:28].strip(): line[29:].split() for line in table.splitlines()}
    assert rows["FFT-area ratio (f <= 2 Hz)"][0] == "0.1000"  # 0.2 / 2.0, the verdict's figure
    assert rows["PSD-area ratio (2nd figure)"] == [f"{summary['psd_area_ratio']:.4f}"]
    assert rows["goal FFT-area ratio < 0.15"] == ["PASS"]
    assert "thesis" in table.splitlines()[0]
    assert "0.3497 deg" in table  # thesis roll RMS, Table 6.5
    failing = format_summary(summarize(make_result(1.0), baseline=make_result(2.0)))
    assert "FAIL" in failing


def test_window_too_short_for_the_band_gives_no_verdict():
    # 0.3 s window: FFT lines 3.3 Hz apart, only f = 0 lies in 0..2 Hz -> no ratio, no verdict
    summary = summarize(make_result(1.0, stop_time=10.0), baseline=make_result(2.0,
                        stop_time=10.0), window=(9.7, 10.0))
    assert summary["fft_area_ratio"] is None and summary["passed"] is None
    assert summary["psd_area_ratio"] is not None  # the PSD needs no band


# ----------------------------------------------------------------------------- honesty
def _with_meta(result: SimulationResult, **meta) -> SimulationResult:
    result.meta.update(meta)
    return result


def test_overrides_and_events_make_a_run_not_thesis_comparable_and_are_printed():
    plain = summarize(make_result(0.2), baseline=make_result(2.0))
    assert plain["thesis_comparable"] is True and plain["thesis_not_comparable"] is None
    changed = summarize(_with_meta(make_result(0.2), params={"wave.gain": 1.5}),
                        baseline=make_result(2.0))
    assert changed["thesis_comparable"] is False
    assert changed["thesis_not_comparable"] == "overrides wave.gain=1.5"
    table = format_summary(changed)
    assert "thesis" not in table.splitlines()[0]  # no thesis column
    assert "0.3497" not in table
    assert ["overrides", "wave.gain=1.5"] in [line.split() for line in table.splitlines()]
    assert "not shown: overrides wave.gain=1.5" in table
    event = {"time": 60.0, "target": "sensor.roll_meas", "action": "set", "value": 0.0}
    faulted = summarize(_with_meta(make_result(0.2), events=[event]), baseline=make_result(2.0))
    assert faulted["events"] == ["60:sensor.roll_meas set 0.0"]
    assert faulted["thesis_comparable"] is False
    assert "60:sensor.roll_meas set 0.0" in format_summary(faulted)


def test_seed_overrides_keep_the_thesis_comparison():
    # another seed is another realisation of the thesis's sea, compared over seeds
    seeded = summarize(_with_meta(make_result(0.2), params={"wave.seed": 3, "sensor.seed": 3}),
                       baseline=make_result(2.0))
    assert seeded["thesis_comparable"] is True


def test_a_window_across_the_controller_start_is_warned_about_and_not_judged():
    # a 60 s run of lqr_1000: the thesis window 70-180 s is outside it, the fallback window
    # 24-60 s straddles the controller's start at 40 s
    short = _with_meta(make_result(0.2, stop_time=60.0),
                       parameter_values={"controller": {"enable_time": 40.0}})
    summary = summarize(short, baseline=make_result(2.0, stop_time=60.0))
    assert summary["enable_time"] == 40.0
    assert summary["window"] == pytest.approx([24.0, 60.0], abs=1e-12)
    assert len(summary["warnings"]) == 1 and "straddles the controller's start at 40 s" in (
        summary["warnings"][0])
    assert summary["fft_area_ratio"] == pytest.approx(0.1, rel=1e-9)  # still computed
    assert summary["passed"] is None and summary["thesis_comparable"] is False
    table = format_summary(summary)
    assert table.splitlines()[0].startswith("WARNING: the window 24..60 s straddles")
    assert "not judged (see the warning)" in table and "PASS" not in table


def test_a_run_in_which_the_controller_never_starts_is_warned_about():
    short = _with_meta(make_result(0.2, stop_time=30.0), params={"controller.enable_time": 40.0})
    summary = summarize(short, baseline=make_result(2.0, stop_time=30.0))
    assert "never switches on" in summary["warnings"][0] and summary["passed"] is None
    # an explicit enable time and window after it: no warning
    late = summarize(make_result(0.2), baseline=make_result(2.0), enable_time=40.0,
                     window=(70.0, 180.0))
    assert late["warnings"] == [] and late["passed"] is True
