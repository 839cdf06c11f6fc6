"""``python -m cosim tune`` / ``size`` end to end (small settings; no FMU stage)."""

from __future__ import annotations

import csv
import json

from cosim import cli


def test_tune_writes_its_outputs_and_a_feasible_best(tmp_path, capsys):
    """Screen (3 generations), verification of 10 s runs on two seas, outputs. The
    controller starts at 40 s, so with --stop-time 10 every candidate leaves the roll as it
    is (ratio ~1): the test checks the pipeline and the outputs, the other tests the tuning."""
    out = tmp_path / "tune"
    code = cli.main(["tune", "--maxiter", "3", "--sea", "thesis", "--sea", "pm:0.5:4",
                     "--stop-time", "10", "--no-fmu", "--workers", "1", "--out", str(out)])
    assert code == 0
    rows = list(csv.DictReader((out / "tune.csv").open()))
    assert {r["sea"] for r in rows} == {"thesis sea", "pm Hs 0.5 m TP 4 s"}
    tuned = [r for r in rows if "tuned" in r["controller"]]
    assert len(tuned) == 2 and all(r["feasible"] == "True" for r in tuned)
    report = json.loads((out / "tune.json").read_text())
    assert set(report["times"]) == {"screen", "verify"}
    assert (out / "pareto.png").stat().st_size > 10_000
    assert "| **worst** |" in (out / "tune.md").read_text()
    assert "tuned ratio" in capsys.readouterr().out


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
    assert "argument --reduction" in capsys.readouterr().err  # names the option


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
