"""``python -m cosim tune`` / ``size`` end to end (small settings; no FMU stage)."""

from __future__ import annotations

import csv
import json

from cosim import cli


def test_tune_writes_its_outputs_and_a_feasible_best(tmp_path, capsys):
    """Screen (3 generations), verification of 10 s runs on two seas with one training and
    one held-out seed, outputs. The controller starts at 40 s, so with --stop-time 10 every
    candidate leaves the roll as it is (ratio ~1): the test checks the pipeline and the
    outputs, the other tests the tuning."""
    out = tmp_path / "tune"
    code = cli.main(["tune", "--maxiter", "3", "--popsize", "5", "--sea", "thesis", "--sea",
                     "pm:0.5:4", "--seeds", "1", "--held-out-seeds", "1", "--stop-time", "10",
                     "--no-fmu", "--workers", "1", "--out", str(out)])
    assert code == 0
    rows = list(csv.DictReader((out / "tune.csv").open()))
    train = {r["sea"] for r in rows if r["split"] == "train"}
    assert train == {"thesis sea, seed 2024", "pm Hs 0.5 m TP 4 s, seed 2024"}
    held = {r["sea"] for r in rows if r["split"] == "held-out"}
    assert held == {"thesis sea, seed 1", "pm Hs 0.5 m TP 4 s, seed 1"}
    tuned = [r for r in rows if "tuned" in r["controller"] and r["split"] == "train"]
    assert len(tuned) == 2 and all(r["feasible"] == "True" for r in tuned)
    assert all(float(r["worst_phase_margin_deg"]) >= 45.0 for r in tuned)
    report = json.loads((out / "tune.json").read_text())
    assert set(report["times"]) == {"screen", "verify", "held_out"}
    assert report["held_out_failures"] == []
    assert (out / "pareto.png").stat().st_size > 10_000
    md = (out / "tune.md").read_text()
    assert "| **worst** |" in md and "Held-out seeds and seas" in md
    assert "phase margin, worst ship +-20 % [deg]" in md
    assert "ratio tuned" in capsys.readouterr().out


def test_tune_infeasible_limit_exits_2_naming_the_constraint(tmp_path, capsys):
    code = cli.main(["tune", "--maxiter", "2", "--sea", "thesis", "--max-current", "0.05",
                     "--no-fmu", "--workers", "1", "--out", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("usage error: ") and "limit.current" in err and "infeasible" in err


def test_tune_and_size_reject_bad_input_with_exit_2(capsys):
    assert cli.main(["tune", "--sea", "ss9", "--no-fmu"]) == 2
    assert "Table 2.1" in capsys.readouterr().err
    assert cli.main(["size", "--set", "lqr_1000", "--reduction", "150"]) == 2
    assert "argument --reduction" in capsys.readouterr().err
    for argv, option in ((["--seeds", "0"], "--seeds"), (["--noise-gain", "-1"], "--noise-gain"),
                         (["--phase-margin-deg", "nan"], "--phase-margin-deg"),
                         (["--ship-spread", "120"], "--ship-spread"),
                         (["--sea", "thesis*x"], "--sea"),
                         (["--held-out-sea", "ss9"], "--held-out-sea"),
                         (["--ship-size", "length=15,beam=4.5,width=3"], "--ship-size")):
        assert cli.main(["tune", *argv, "--no-fmu"]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("usage error: ") and option in err[0], err


def test_size_prints_the_sizing_and_its_hand_check(capsys, tmp_path):
    assert cli.main(["size", "--set", "lqr_1000", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "angular momentum L" in text and "hand estimate" in text
    sized = json.loads((tmp_path / "size.json").read_text())
    assert abs(sized["reduction"] - 0.7) < 1e-6


def _figures(ratio, precession_deg, limits):
    import math

    peak = math.radians(precession_deg)
    return {"ratio": ratio, "max_precession": peak, "max_precession_rate": 1.0,
            "max_current": 1.0,
            "violation": {"precession": peak / limits.precession - 1.0,
                          "precession_rate": 1.0 / limits.precession_rate - 1.0,
                          "current": 1.0 / limits.current - 1.0}}


def test_tune_outcome_says_why_the_thesis_gains_were_or_were_not_beaten():
    import math
    from types import SimpleNamespace

    from cosim.studies.tune.report import outcome_text
    from gyrostab.design.tuning import Limits

    limits = Limits(math.radians(65.0), 5.0, 5.0, 4.0)
    seas = [SimpleNamespace(name=f"sea {i}") for i in range(2)]
    # the thesis's gains break the 65 deg braking angle; the tuned ones stay inside, worse
    broken = [[_figures(0.28, 68.2, limits), _figures(0.31, 60.0, limits)] for _ in seas]
    text = outcome_text(broken, 1, seas, limits, "mean")
    assert "thesis gains break a limit" in text and "precession 68.2 deg > 65.0 deg" in text
    assert "worse than the thesis gains on 2 of 2 seas" in text and "not kept" in text
    # both inside the limits, the tuned ones lower: beaten
    beaten = [[_figures(0.28, 50.0, limits), _figures(0.20, 60.0, limits)] for _ in seas]
    assert "The tuned gains beat the thesis gains" in outcome_text(beaten, 1, seas, limits,
                                                                   "mean")
    # nothing better: the base gains are kept, and it says so
    kept = outcome_text(beaten, 0, seas, limits, "worst", base_label="base")
    assert kept.startswith("The base gains are kept") and "ARE the base gains" in kept


_BOAT = ["--displacement", "22000", "--gm", "1.0", "--roll-period", "4.1", "--damping-ratio",
         "0.1"]


def test_size_answers_a_full_size_boat_from_the_command_line(capsys, tmp_path):
    """Displacement, GM, roll period and damping ratio alone: every derived quantity is
    printed, L with its unit; the inverse question on the sized L gives the target back."""
    assert cli.main(["size", *_BOAT, "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    for item in ("C44 = m g GM", "215746 N.m/rad", "I44 + A44", "(roll period)", "B44",
                 "natural roll period T44", "4.1 s", "uncontrolled roll RMS",
                 "flat-spectrum hand estimate", "does NOT apply"):
        assert item in text, item
    line = next(x for x in text.splitlines() if "angular momentum L" in x)
    assert line.rstrip().endswith("N.m.s")
    sized = json.loads((tmp_path / "size.json").read_text())
    assert abs(sized["reduction"] - 0.7) < 1e-6
    momentum = sized["angular_momentum"]
    assert cli.main(["size", *_BOAT, "--angular-momentum", f"{momentum:.6g}", "--spin-rpm",
                     "6000"]) == 0
    text = capsys.readouterr().out
    assert "rating of the gyro" in text and "reduction 70." in text


def test_size_catalogue_and_quoted_sea(capsys):
    """Three units in one call are a table; a JONSWAP sea quoted by its zero-crossing period
    is shown with its other periods."""
    assert cli.main(["size", *_BOAT, "--spectrum", "jonswap", "--hs", "1.5", "--period", "5.5",
                     "--period-type", "tz", "--slope-coefficient", "0.7", "--angular-momentum",
                     "5000", "10000", "20000", "--spin-rpm", "6000"]) == 0
    text = capsys.readouterr().out
    assert "Tz 5.5 s" in text and "slope coefficient" in text.lower()
    rows = [x for x in text.splitlines() if x.startswith("| ") and x[2].isdigit()]
    assert [r.split("|")[1].strip() for r in rows] == ["5000", "10000", "20000"]


def test_size_rejects_bad_boat_data_with_one_line(capsys):
    for argv, option in ((["--displacement", "22000"], "--gm"),
                         ([*_BOAT[:4], "--roll-period", "-4"], "--roll-period"),
                         ([*_BOAT, "--roll-inertia", "9e4"], "--roll-inertia"),
                         (["--ship-size", "length=15,beam=4.5,width=3"], "--ship-size"),
                         ([*_BOAT, "--hs", "1.5"], "--period"),
                         ([*_BOAT, "--band", "3,0.2"], "--band"),
                         ([*_BOAT, "--angular-momentum", "1e4", "2e4", "--spin-rpm", "1", "2",
                           "3"], "--spin-rpm")):
        assert cli.main(["size", *argv]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("usage error: ") and option in err[0], err
