"""Seed statistics (cosim.studies.seeds): seed sets, mean ± sd, thesis distance, ``run --seeds``."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import pytest

from cosim.studies import seeds


def test_seed_list_starts_with_the_case_seed_and_never_repeats():
    assert seeds.seed_list(11) == [2024, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    assert seeds.seed_list(4, first=2) == [2, 1, 3, 4]  # the first seed is not used twice
    assert seeds.seeded_overrides(7) == {"wave.seed": 7, "sensor.seed": 7}
    with pytest.raises(ValueError, match="at least 1"):
        seeds.seed_list(0)


def test_aggregate_gives_the_sample_mean_and_sd():
    runs = [{"roll_rms_deg": v, "fft_area_ratio": r, "passed": None if r is None else r < 0.15}
            for v, r in ((1.0, 0.1), (2.0, 0.2), (3.0, None))]
    stats = seeds.aggregate(runs)
    # mean of 1, 2, 3 = 2; sample sd (ddof 1) = 1 exactly
    assert stats["roll_rms_deg"] == {"mean": 2.0, "sd": 1.0, "n": 3.0}
    # a missing value is left out: mean 0.15 of two values, too few for an sd
    assert stats["fft_area_ratio"]["mean"] == pytest.approx(0.15, rel=1e-12)
    assert stats["fft_area_ratio"]["sd"] is None and stats["fft_area_ratio"]["n"] == 2.0
    assert stats["passed"] == {"mean": 0.5, "sd": None, "n": 2.0}  # 1 of 2 seeds with a ratio
    assert stats["psd_area_ratio"] == {"mean": None, "sd": None, "n": 0.0}


def test_sd_distance_and_table():
    assert seeds.sd_distance(0.35, 0.45, 0.025) == pytest.approx(-4.0, rel=1e-12)
    assert seeds.sd_distance(None, 0.45, 0.025) is None
    assert seeds.sd_distance(0.35, 0.45, None) is None  # a single seed has no sd
    stats = seeds.aggregate([{"roll_rms_deg": v} for v in (0.43, 0.47, 0.45)])
    table = seeds.format_seed_table(stats, {"roll_rms_deg": 0.3497}, source="test")
    lines = table.splitlines()
    assert lines[0] == "test"
    # mean 0.45, sd 0.02 exactly; (0.3497 - 0.45) / 0.02 = -5.0
    assert lines[2].split() == ["roll", "RMS", "[deg]", "0.4500", "±", "0.0200", "3",
                                "0.3497", "-5.0"]


def test_two_seeds_give_no_sd_and_no_distance():
    # two values: an sd of one degree of freedom would place the thesis "-581 sd" away
    stats = seeds.aggregate([{"roll_rms_deg": 0.4500}, {"roll_rms_deg": 0.4502}])
    assert stats["roll_rms_deg"]["sd"] is None
    table = seeds.format_seed_table(stats, {"roll_rms_deg": 0.3497})
    row = next(line for line in table.splitlines() if line.startswith("roll RMS"))
    assert "n = 2, n too small for an sd" in row and row.rstrip().endswith("n too small")
    assert " sd" not in row.replace("an sd", "")  # no distance in sd


@pytest.mark.fmu
@pytest.mark.slow  # two 1 s runs of six FMUs in fresh interpreters and a batch: ~10 s idle
def test_run_with_seeds_checks_the_first_seed_by_the_fmus_and_summarises_the_batch(
        built_dir, tmp_path):
    out = tmp_path / "seeds"
    proc = subprocess.run(
        [sys.executable, "-m", "cosim", "run", str(built_dir / "GyroStabilizer.ssp"),
         "--set", "lqr_1000", "--stop-time", "1.0", "--seeds", "3", "--no-plot",
         "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "seeds.json").read_text())
    assert [s["seed"] for s in data["summaries"]] == [2024, 1, 2]
    assert data["engine"] == "reference-fast (vectorised batch)"
    # the check: the first seed through the FMUs, written as a run writes it
    assert (out / "seed_2024" / "results.csv").is_file()
    assert not (out / "seed_1").exists()
    fmu = json.loads((out / "seed_2024" / "summary.json").read_text())
    assert fmu["params"]["wave.seed"] == 2024 and fmu["engine"] == "co-simulation (FMUs)"
    check = data["check"]
    assert check["seed"] == 2024 and check["summary"]["roll_rms_deg"] == fmu["roll_rms_deg"]
    rms = check["figures"]["roll_rms_deg"]
    assert rms["fmu"] == fmu["roll_rms_deg"]
    assert rms["reference"] == data["summaries"][0]["roll_rms_deg"]
    # co-simulation against the monolithic reference: ~0.1 % in roll RMS
    # (tests/cosim/test_vs_reference.py); 1 % leaves room and still fails a wrong seed
    assert abs(rms["difference"]) < 1e-2 * rms["reference"]
    seeds_rms = [s["roll_rms_deg"] for s in data["summaries"]]
    assert len(set(seeds_rms)) == 3  # another sea, another roll
    assert data["stats"]["roll_rms_deg"]["n"] == 3.0
    assert "mean ± sd" in proc.stdout and "vectorised batch" in proc.stdout
    assert "check, seed 2024: FMUs vs the batch's run of the same seed: roll RMS" in proc.stdout


def test_run_seeds_falls_back_to_the_fmus_where_the_reference_cannot_stand_for_the_system():
    from cosim.cli.run import RunPlan
    from cosim.cli.seeds import batch_unavailable, check_differences
    from gyrostab import parameters

    plan = RunPlan(ssp=None, system=None, set_name="lqr_1000", params={}, events=[],
                   thesis_case=parameters.thesis_case("lqr_1000"), start_time=0.0,
                   stop_time=1.0, out_dir=None, simulate_options={}, record=())
    assert batch_unavailable(plan) is None
    assert "no thesis case" in batch_unavailable(dataclasses.replace(plan, thesis_case=None))
    assert "events" in batch_unavailable(dataclasses.replace(plan, events=["e"]))
    assert "starts at 5" in batch_unavailable(dataclasses.replace(plan, start_time=5.0))
    assert "override" in batch_unavailable(dataclasses.replace(plan,
                                                               params={"ship.nope": 1.0}))
    figures = check_differences({"roll_rms_deg": 0.5}, {"roll_rms_deg": 0.4})
    assert figures["roll_rms_deg"]["difference"] == pytest.approx(0.1)
    assert figures["fft_area_ratio"]["difference"] is None
