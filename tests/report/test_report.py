"""``python -m cosim report --quick``: every section, the PNGs, and the analysis figures."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from cosim.studies import report
from cosim.studies.report import runs as report_runs

SECTIONS = (
    "## Summary",
    "## 1. Ship parameters",
    "## 2. Precession motor",
    "## 3. Controllability and LQR",
    "## 4. Free decay",
    "## 5. Root locus",
    "## 6. System identification",
    "## 7. Wave disturbance",
    "## 8. Performance",
    "## 9. Seed statistics",
)


def test_quick_cases_are_a_subset_of_the_full_study():
    quick = {c.name for c in report.build_cases(quick=True)}
    full = {c.name for c in report.build_cases(quick=False)}
    assert quick <= full
    # all eight Table 5.1 chirps, both readings of T = 4 s, three baselines + the Tp one
    assert sum(n.startswith("chirp_") for n in full) == 8
    assert {"lqr_1000_tp", "pvpi_1000_tp", "undamped_tp"} <= full
    assert all(c.stop_time == 180.0 for c in report.build_cases() if c.name.startswith("lqr"))


def test_settling_time_is_the_first_sample_after_the_last_excursion():
    t = np.linspace(0.0, 10.0, 1001)
    y = np.exp(-t)  # |y| <= 0.1 from t = ln 10 = 2.303 s on
    # the grid step is 0.01 s, so the answer is within one step of ln 10
    assert abs(report_runs.settling_time(t, y, 0.1) - math.log(10.0)) <= 0.01
    assert report_runs.settling_time(t, np.ones_like(t), 0.5) is None


@pytest.fixture(scope="module")
def quick_report(built_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    status = report.main(["--quick", "--out", str(out), "--jobs", "2",
                          "--ssp", str(built_dir / "GyroStabilizer.ssp")])
    assert status == 0
    return out, (out / "report.md").read_text()


@pytest.mark.fmu
@pytest.mark.slow
def test_quick_report_has_every_section_and_its_figures(quick_report):
    out, text = quick_report
    for heading in SECTIONS:
        assert heading in text, heading
    images = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", text)
    assert len(images) >= 8
    for name in images:
        assert (out / name).stat().st_size > 1000, name  # a real PNG, not an empty file
    assert "failed)" in text and "(0 failed)" in text


@pytest.mark.fmu
@pytest.mark.slow
def test_quick_report_numbers_against_the_thesis(quick_report):
    _out, text = quick_report
    corner = float(re.search(r"corner \*\*(\d+) rad/s\*\*", text).group(1))
    # Fig 4.4 reads "about 200 rad/s"; the exact -3 dB point of eq 4.7 is 213 rad/s (pole)
    assert 190.0 <= corner <= 230.0
    # the chirp fit recovers the simulated rig 1/(1.82 s^2 + 1.41 s + 48.85): sqrt(48.85/1.82)
    wn = float(re.search(r"\| 0° \| 1 N m \| [^|]+\| [^|]+\| ([\d.]+) \(4.9\)", text).group(1))
    assert abs(wn - math.sqrt(48.85 / 1.82)) < 0.02  # 2 decimals printed + fit on 30 s only
    assert "rank 3" in text  # controllable with B44 = 0 (the thesis's claim does not hold)
    assert "| PV-PI stable for all flywheel speeds | yes | yes |" in text


def test_stored_runs_are_reused_only_for_the_same_case(tmp_path):
    case = report.Case("x", "lqr_1000", {"wave.seed": 3}, 2.0)
    t = np.linspace(0.0, 2.0, 5)
    run = report.Run(case, t, {"ship.roll": np.sin(t)}, 1.5, 4)
    report.save_run(run, tmp_path)
    back = report.load_run(case, tmp_path)
    assert back is not None and back.wall_time == 1.5 and back.steps == 4
    np.testing.assert_array_equal(back["ship.roll"], np.sin(t))  # stored exactly (npz)
    changed = report.Case("x", "lqr_1000", {"wave.seed": 4}, 2.0)
    assert report.load_run(changed, tmp_path) is None
    assert report.load_run(report.Case("y", "lqr_1000", {}, 2.0), tmp_path) is None
