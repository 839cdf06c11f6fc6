"""The gyro's equations against an independent multibody engine (MuJoCo, the ``dev`` extra).

Each case runs the multibody rig in MuJoCo at two RK4 steps (h = 2 ms, h/2) and the library's
block laws (``gyro.model = "rigid_body"`` and the thesis's default) at tight tolerance
(tests/multibody/rig_models.py describes both models). The tolerance comes from MuJoCo's step
convergence: RK4's error falls 16-fold when h halves, so |x_h − x_h/2| ≈ 15 × the error of
the h/2 run; the library must agree with the h/2 run within 2 × |x_h − x_h/2| (a 30-fold
margin on that error) plus 1e-9 rad (the armature constraints, ~1e-9 relative, and the
library's solve at rtol 1e-12), and its distance to the h run must be 10-30 times its
distance to the h/2 run (MuJoCo converges to it at order 4).

Rigs: the identified ship (I44 1.82 kg.m2) with Table 3.1's gimbal and flywheel read as in
docs/gyro-dynamics.md (ΔI = −0.05182 kg.m2), and the same with G_x chosen so that ΔI = 0, where
the thesis's equations are exact. The figures are in docs/verification.md.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rig_models as rm

pytest.importorskip("mujoco", reason="MuJoCo (PyPI 'mujoco', in the dev extra) is not "
                                     "installed: the multibody cross-check needs it")

STEP = 2e-3
CASES = {
    "free_gimbal_decay_5deg": rm.Case("free_gimbal_decay_5deg", 10.0,
                                      initial_roll=math.radians(5.0)),
    "precession_60deg_5rad_s": rm.Case("precession_60deg_5rad_s", 10.0,
                                       prescribed="precession", amplitude=math.radians(60.0),
                                       frequency=5.0),
    "roll_2deg_5rad_s": rm.Case("roll_2deg_5rad_s", 5.0, prescribed="roll",
                                amplitude=math.radians(2.0), frequency=5.0),
    "spin_up_precession_60deg": rm.Case("spin_up_precession_60deg", 3.0, spin_speed=52.36,
                                        spin_acceleration=20.0, prescribed="precession",
                                        amplitude=math.radians(60.0), frequency=5.0),
}
RIGS = {"table_3_1": rm.rig_from_parameters(),
        "no_inertia_difference": rm.without_inertia_difference(rm.rig_from_parameters())}

_RUNS: dict[tuple[str, str], dict[str, dict[str, np.ndarray]]] = {}


def runs(rig_name: str, case_name: str) -> dict[str, dict[str, np.ndarray]]:
    """MuJoCo at h and h/2, the library's rigid-body and thesis models (memoised)."""
    key = (rig_name, case_name)
    if key not in _RUNS:
        rig, case = RIGS[rig_name], CASES[case_name]
        _RUNS[key] = {
            "mujoco_h": rm.run_mujoco(rig, case, STEP),
            "mujoco_h2": rm.run_mujoco(rig, case, STEP / 2.0),
            "rigid_body": rm.run_library(rig, case, "rigid_body"),
            "thesis": rm.run_library(rig, case, "thesis"),
        }
    return _RUNS[key]


@pytest.mark.parametrize("rig_name", list(RIGS))
@pytest.mark.parametrize("case_name", list(CASES))
def test_rigid_body_gyro_agrees_with_mujoco_to_its_step_convergence(rig_name, case_name):
    r = runs(rig_name, case_name)
    step_difference = rm.deviation(r["mujoco_h"], r["mujoco_h2"])
    error_h2 = rm.deviation(r["rigid_body"], r["mujoco_h2"])
    error_h = rm.deviation(r["rigid_body"], r["mujoco_h"])
    # measured: |x_h - x_h/2| 1.8e-9 rad (free gimbal), 2.4e-7 (prescribed precession, with
    # or without spin-up), 8e-9 (prescribed roll); the library 1.1e-10 / 1.3e-8 / 4.4e-10 rad
    # from the h/2 run, ratios 16.7 / 19.1 / 19.1
    assert error_h2 <= 2.0 * step_difference + 1e-9
    assert 10.0 < error_h / error_h2 < 30.0
    # the spin drive's torque (the ideal speed loop) is the armature's reaction in MuJoCo;
    # measured agreement 4e-12 N.m (free gimbal) to 9e-7 N.m (prescribed roll: the rounding
    # of ARMATURE * qacc with two armatures) of 0.02-0.64 N.m
    torque_step = float(np.max(np.abs(r["mujoco_h"]["spin_torque"]
                                      - r["mujoco_h2"]["spin_torque"])))
    torque_error = float(np.max(np.abs(r["rigid_body"]["spin_torque"]
                                       - r["mujoco_h2"]["spin_torque"])))
    assert torque_error <= 2.0 * torque_step + 1e-5


@pytest.mark.parametrize("case_name", [c for c, v in CASES.items() if not v.spin_acceleration])
def test_without_inertia_difference_the_option_is_the_thesis_model_bit_for_bit(case_name):
    r = runs("no_inertia_difference", case_name)
    for name in ("roll", "precession"):
        np.testing.assert_array_equal(r["rigid_body"][name], r["thesis"][name])


def test_during_spin_up_the_thesis_model_misses_the_spin_drive_reaction():
    # ΔI = 0, flywheel spinning up at 20 rad/s2 under a +-60 deg precession: the only term
    # the thesis leaves out is -C Omega' sin(alpha) on the roll (measured: 1.63 deg of roll)
    r = runs("no_inertia_difference", "spin_up_precession_60deg")
    tolerance = 2.0 * rm.deviation(r["mujoco_h"], r["mujoco_h2"]) + 1e-9
    assert rm.deviation(r["rigid_body"], r["mujoco_h2"]) <= tolerance
    assert rm.amounts(r["thesis"], r["mujoco_h2"])["roll_max_deg"] > 1.0


#: How far the thesis's equations are from the multibody rig with the Table 3.1 inertias
#: (measured: free-gimbal decay 0.278 deg / 4.63 % roll, 3.93 deg precession; prescribed
#: precession 3.33 deg / 4.19 % roll; prescribed roll 2.72 deg precession; spin-up 1.06 deg /
#: 3.6 %): per case, the signal that is free and the range the figure must lie in.
THESIS_GAP = {
    "free_gimbal_decay_5deg": (("roll_max_deg", 0.2, 0.4), ("roll_rms_pct", 3.0, 7.0),
                               ("precession_max_deg", 2.0, 6.0)),
    "precession_60deg_5rad_s": (("roll_max_deg", 2.0, 5.0), ("roll_rms_pct", 2.5, 6.0)),
    "roll_2deg_5rad_s": (("precession_max_deg", 1.5, 4.0),),
    "spin_up_precession_60deg": (("roll_max_deg", 0.5, 2.0), ("roll_rms_pct", 2.0, 6.0)),
}


@pytest.mark.parametrize("case_name", list(CASES))
def test_the_thesis_equations_differ_from_the_multibody_rig_by_percent(case_name):
    r = runs("table_3_1", case_name)
    gap = rm.amounts(r["thesis"], r["mujoco_h2"])
    for key, low, high in THESIS_GAP[case_name]:
        assert low < gap[key] < high, (key, gap)
    # and far beyond the agreement of the rigid-body option (>= 1e4 times its tolerance)
    tolerance = 2.0 * rm.deviation(r["mujoco_h"], r["mujoco_h2"]) + 1e-9
    assert rm.deviation(r["thesis"], r["mujoco_h2"]) > 1e4 * tolerance


def test_the_other_reading_of_table_3_1_gives_its_known_gap():
    """Enclosure axis 3 about the precession axis (I_p 0.0627, ΔI −0.0373 kg.m2): the
    free-gimbal decay from 5 deg over 10 s differs from the thesis's equations by 0.31 deg /
    5.5 % RMS of roll (the figures known for that reading), against 0.28 deg / 4.6 % with
    the library's reading: the gap depends on the reading, not only on |ΔI|."""
    rig = rm.rig_from_parameters("swapped")
    case = CASES["free_gimbal_decay_5deg"]
    multibody = rm.run_mujoco(rig, case, STEP / 2.0)
    gap = rm.amounts(rm.run_library(rig, case, "thesis"), multibody)
    assert gap["roll_max_deg"] == pytest.approx(0.31, abs=0.005)
    assert gap["roll_rms_pct"] == pytest.approx(5.5, abs=0.05)
