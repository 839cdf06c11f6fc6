"""Sweep: grid loading/expansion (no FMUs) and a 4-run dask sweep with one failing run."""

from __future__ import annotations

import csv
import json
import math
import os

import pytest

from cosim.studies import dask_client as dask_client_module
from cosim.studies import sweep


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_expand_grid_is_the_cartesian_product_in_axis_order(tmp_path):
    grid = sweep.load_grid(_write(tmp_path, "g.toml", """
base_set = "pvpi_1000"
stop_time = 12.0
[grid]
seed = [1, 2]
rpm = [1000, 1500, 2000]
[params]
"ship.damping" = [1.41, 3.0]
"""))
    points = sweep.expand_grid(grid)
    assert len(points) == 2 * 3 * 2
    assert [p["run"] for p in points] == list(range(12))
    # GRID_AXES order (rpm before seed), then params; the last axis varies fastest
    assert list(points[0])[:4] == ["run", "rpm", "seed", "ship.damping"]
    assert [(p["rpm"], p["seed"], p["ship.damping"]) for p in points[:3]] == [
        (1000, 1, 1.41), (1000, 1, 3.0), (1000, 2, 1.41)]
    assert all(p["base_set"] == "pvpi_1000" and p["stop_time"] == 12.0 for p in points)
    assert len({json.dumps(p, sort_keys=True) for p in points}) == 12


def test_json_grid_and_scalars_become_one_element_axes(tmp_path):
    grid = sweep.load_grid(_write(tmp_path, "g.json", json.dumps(
        {"grid": {"tm": 1.5, "controller": ["lqr_1000", "pvpi"]}, "baseline": False})))
    points = sweep.expand_grid(grid)
    assert [(p["controller"], p["tm"]) for p in points] == [("lqr_1000", 1.5), ("pvpi", 1.5)]
    assert points[0]["baseline"] is False and points[0]["base_set"] == "lqr_1000"


def test_point_overrides_map_table_2_1_and_the_period_reading():
    mean = sweep.point_overrides({"sea_state": 2, "spectrum": "ittc", "rpm": 1500,
                                  "tm": 1.25, "seed": 7, "ship.damping": 2.0})
    assert mean["wave.hs"] == 0.67 and mean["wave.t1"] == 4.8 and "wave.tp" not in mean
    # 1500 rpm = 1500 * 2 pi / 60 rad/s; exact up to float rounding
    assert math.isclose(mean["gyro.target_spin_speed"], 50.0 * math.pi, rel_tol=1e-12)
    assert (mean["wave.gain"], mean["wave.seed"], mean["ship.damping"]) == (1.25, 7, 2.0)
    peak = sweep.point_overrides({"sea_state": 3, "spectrum": "pm"})
    assert peak["wave.tp"] == 6.5 and peak["wave.hs"] == 1.40 and "wave.t1" not in peak
    ctrl = sweep.point_overrides({"controller": "pvpi"})
    assert ctrl["controller.mode"] == "pvpi"


@pytest.mark.parametrize("text, fragment", [
    ('[grid]\nsea_state = [9]\n', "sea_state = 9"),
    ('[grid]\nwind = [1]\n', "unknown axis"),
    ('[grid]\nrpm = []\n', "empty list"),
    ('colour = "red"\n', "unknown key"),
    ('[params]\ninertia = [1.0]\n', "instance.variable"),
    ('[grid]\nspectrum = ["foo"]\n', "spectrum = 'foo'"),
])
def test_bad_grids_name_the_key(tmp_path, text, fragment):
    with pytest.raises(sweep.GridError, match=None) as info:
        sweep.load_grid(_write(tmp_path, "bad.toml", text))
    assert fragment in str(info.value)


def test_cli_usage_error_for_a_missing_grid(tmp_path, capsys):
    assert sweep.main([str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml" in capsys.readouterr().err


@pytest.mark.fmu
@pytest.mark.slow
def test_four_runs_on_two_workers_one_reported_failure(tmp_path, built_dir):
    grid = sweep.load_grid(_write(tmp_path, "g.toml", """
base_set = "lqr_1000"
stop_time = 2.0
baseline = false
[grid]
controller = ["pvpi"]
[params]
"ship.inertia" = [1.82, -1.0, 2.5, 3.0]
"""))
    points = sweep.expand_grid(grid)
    assert len(points) == 4
    out = tmp_path / "sweep.csv"
    rows = sweep.run_sweep(points, out, ssp=built_dir / "GyroStabilizer.ssp", workers=2)
    with out.open() as fh:
        table = list(csv.DictReader(fh))
    assert len(rows) == len(table) == 4
    ok = [r for r in table if r["status"] == "ok"]
    bad = [r for r in table if r["status"] == "error"]
    assert len(ok) == 3 and len(bad) == 1
    assert float(bad[0]["ship.inertia"]) == -1.0
    assert "ship" in bad[0]["error"] and "inertia" in bad[0]["error"]
    for r in ok:
        assert r["error"] == ""
        assert float(r["roll_rms_deg"]) >= 0.0 and float(r["wall_time"]) > 0.0
    assert len({r["worker"] for r in table}) >= 1


def _blas_environ() -> dict:
    return {k: os.environ.get(k) for k in dask_client_module.WORKER_ENVIRON}


def test_local_workers_start_with_single_threaded_blas(monkeypatch):
    for name in dask_client_module.WORKER_ENVIRON:  # whatever this process has
        monkeypatch.setenv(name, "4")
    with dask_client_module.dask_client(1) as client:
        seen = client.submit(_blas_environ, pure=False).result()
    assert seen == {k: "1" for k in dask_client_module.WORKER_ENVIRON}


def test_seeds_key_adds_a_seed_axis_and_seed_sets_both_random_sources(tmp_path):
    grid = sweep.load_grid(_write(tmp_path, "s.toml", 'seeds = 3\n[grid]\nrpm = [1000]\n'))
    assert grid["grid"]["seed"] == [2024, 1, 2]  # the base set's seed first
    assert sweep.point_overrides({"seed": 5})["sensor.seed"] == 5
    assert sweep.with_seeds(grid, 11)["grid"]["seed"] == [2024, 1, 2]  # an axis is kept
    with pytest.raises(sweep.GridError, match="not both"):
        sweep.load_grid(_write(tmp_path, "b.toml", 'seeds = 2\n[grid]\nseed = [1]\n'))
    with pytest.raises(sweep.GridError, match="seeds = 0"):
        sweep.load_grid(_write(tmp_path, "z.toml", 'seeds = 0\n'))


def test_seed_statistics_group_the_other_axes():
    combos = [(1000, 1), (1000, 2), (1000, 3), (2000, 1), (2000, 2), (2000, 3)]
    points = [{"run": i, "rpm": rpm, "seed": seed, "base_set": "lqr_1000"}
              for i, (rpm, seed) in enumerate(combos)]
    rows = [{**p, "status": "ok", "roll_rms_deg": v, "fft_area_ratio": r, "passed": r < 0.15}
            for p, v, r in zip(points, (0.4, 0.6, 0.5, 0.3, 0.5, 0.9),
                               (0.1, 0.2, 0.12, 0.12, 0.14, 0.3), strict=True)]
    rows[5] = {**rows[5], "status": "error"}  # a failed seed is left out of the statistics
    stats = sweep.seed_statistics(rows, points)
    assert [s["rpm"] for s in stats] == [1000, 2000] and [s["n_seeds"] for s in stats] == [3, 2]
    assert stats[0]["roll_rms_deg_mean"] == pytest.approx(0.5, rel=1e-12)
    assert stats[0]["roll_rms_deg_sd"] == pytest.approx(0.1, rel=1e-12)  # ddof 1 of 0.4 0.6 0.5
    assert stats[0]["pass_share"] == pytest.approx(2 / 3)
    assert stats[1]["roll_rms_deg_sd"] is None  # two seeds: too few for an sd
    # rpm 1000 is the base case lqr_1000 as the thesis ran it: thesis 0.3497 deg,
    # (0.3497 - 0.5) / 0.1 = -1.50 sd
    assert stats[0]["thesis_comparable"] is True
    assert stats[0]["roll_rms_deg_sd_distance"] == pytest.approx((0.3497 - 0.5) / 0.1)
    # rpm 2000 is another case: the thesis's single LQR 1000 rpm figure does not apply
    assert stats[1]["thesis_comparable"] is False
    assert stats[1]["thesis_roll_rms_deg"] is None and stats[1]["roll_rms_deg_sd_distance"] is None
    text = sweep.format_statistics(stats)
    assert "rpm=1000: n=3; roll_rms_deg 0.5000 ± 0.1000 (thesis 0.3497: -1.5 sd)" in text
    assert "rpm=2000: n=2; roll_rms_deg 0.4000 (n too small for an sd);" in text
    assert "thesis" not in text.splitlines()[1]


@pytest.mark.slow  # a LocalCluster of one worker and four 5 s fast-reference runs: ~10 s
def test_fast_sweep_with_seeds_writes_the_statistics(tmp_path, capsys):
    grid = _write(tmp_path, "g.toml", 'base_set = "lqr_1000"\nstop_time = 5.0\n')
    out = tmp_path / "out"
    assert sweep.main([str(grid), "--fast", "--seeds", "2", "--workers", "1",
                       "--out", str(out)]) == 0
    with (out / "sweep_stats.csv").open() as fh:
        stats = list(csv.DictReader(fh))
    assert len(stats) == 1 and stats[0]["n_seeds"] == "2"
    with (out / "sweep.csv").open() as fh:
        runs = list(csv.DictReader(fh))
    assert sorted(r["seed"] for r in runs) == ["1", "2024"]
    rms = [float(r["roll_rms_deg"]) for r in runs]
    # both CSVs keep 6 significant digits: the mean of the rounded values agrees to 1e-5
    assert float(stats[0]["roll_rms_deg_mean"]) == pytest.approx(sum(rms) / 2, rel=1e-5)
    assert "mean ± sd over the seeds" in capsys.readouterr().out


def test_a_sweep_of_the_ship_inertia_moves_the_fmus_design_plant(monkeypatch):
    """The controller's LQR design plant follows the ship (controller.design_plant_from_ship):
    through the FMUs, a point that changes ship.inertia also sets controller.design_inertia,
    and a point that sets the design plant on purpose keeps it."""
    import numpy as np

    import cosim.run
    from cosim.studies.sweep import runner

    seen: list[dict] = []

    class _Run:
        time = np.array([0.0, 1.0])
        wall_time = 0.0

        def __getitem__(self, name):
            return np.zeros(2)

    def fake_simulate(ssp, *, params, **kwargs):
        seen.append(dict(params))
        return _Run()

    monkeypatch.setattr(cosim.run, "simulate", fake_simulate)
    point = {"base_set": "lqr_1000", "stop_time": 1.0}
    for overrides in ({"ship.inertia": 3.0},
                      {"ship.inertia": 3.0, "controller.design_inertia": 2.5}):
        runner._simulate_one(point, overrides, "unused.ssp", fast=False)
    assert seen[0] == {"ship.inertia": 3.0, "controller.design_inertia": 3.0}
    assert seen[1] == {"ship.inertia": 3.0, "controller.design_inertia": 2.5,
                       "controller.design_plant_from_ship": False}


def test_fast_points_in_one_batch_give_the_rows_of_one_point_at_a_time():
    """run_points_fast (one vectorised batch) against run_point (single fast runs): the same
    figures, a bad point its own error row, a point without baseline its own row."""
    from cosim.studies.sweep import runner

    points = sweep.expand_grid(sweep.normalise_grid(
        {"base_set": "lqr_1000", "stop_time": 1.0, "grid": {"seed": [2024, 3]}}))
    points.append({**points[0], "run": 2, "baseline": False})
    points.append({**points[0], "run": 3, "rpm": "fast"})  # not a number: its own error
    rows = runner.run_points_fast(points)
    assert [r["status"] for r in rows] == ["error", "ok", "ok", "ok"]
    assert rows[0]["run"] == 3 and "fast" in rows[0]["error"]
    by_run = {r["run"]: r for r in rows[1:]}
    for point in points[:3]:
        one = runner.run_point(point, fast=True)
        for key in ("roll_rms_deg", "roll_max_deg", "precession_rms_deg", "fft_area_ratio",
                    "baseline_roll_rms_deg", "passed"):
            assert by_run[point["run"]][key] == one[key], (point["run"], key)
    assert by_run[2]["baseline_roll_rms_deg"] is None
