"""Tests of gyrostab.design against closed forms and the thesis's numbers.

The plant coefficients are the thesis's (Table 5.5: theoretical 0.8615 / 0 / 30.94,
identified 1.82 / 1.41 / 48.85; L = J3₃₃·Ω = 0.01834 kg·m² × 1000 rpm). They are written
here (not loaded) because these tests check the analysis functions, not the data files.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from gyrostab import design as an
from gyrostab.errors import ParameterError

L_1000 = 0.01834 * 1000.0 * 2.0 * math.pi / 60.0
THEORETICAL = an.ShipPlant(inertia=0.8615, damping=0.0, stiffness=30.94, angular_momentum=L_1000)
IDENTIFIED = an.ShipPlant(inertia=1.82, damping=1.41, stiffness=48.85, angular_momentum=L_1000)
PVPI = dict(kp=9.0, kv=1.0, kt=5.0, ki=15.0, ke=0.1, kei=1.0)  # Fig 6.1 gains
TABLE_6_4_Q = [(30, 10, 1), (15, 5, 1), (5, 1, 0.1), (5, 1, 0.0001), (5, 0.05, 0.0017)]


@pytest.mark.parametrize("plant", [THEORETICAL, IDENTIFIED], ids=["theoretical", "identified"])
def test_plant_is_controllable_with_and_without_damping(plant):
    # The thesis says B44 = 0 makes eq 4.25 uncontrollable; the rank test says otherwise for
    # both our derived matrices and the printed ones (see controllability's docstring).
    derived = an.controllability(*an.lqr_plant(plant)[:2])
    printed = an.controllability(*an.thesis_printed_plant(plant))
    assert derived.rank == 3 and derived.controllable
    assert printed.rank == 3
    # det W = -(C/I)(nL/I)^2 (derived) and -C (nL)^2 (printed); 1e-9 relative is rounding.
    gamma, b = plant.stiffness / plant.inertia, plant.angular_momentum / plant.inertia
    assert derived.determinant == pytest.approx(-gamma * b * b, rel=1e-9)
    assert printed.determinant == pytest.approx(
        -plant.stiffness * plant.angular_momentum**2, rel=1e-9
    )


def test_controllability_detects_a_rank_deficient_pair():
    # Without the gyro (L = 0) the precession integrator is the only reachable state.
    plant = IDENTIFIED.replace(angular_momentum=0.0)
    result = an.controllability(*an.lqr_plant(plant)[:2])
    assert result.rank == 1 and not result.controllable


def test_controllability_accepts_a_state_space_system():
    A, B, _ = an.lqr_plant(IDENTIFIED)
    assert an.controllability(ct.ss(A, B, np.eye(3), 0)).rank == 3


@pytest.mark.parametrize("q", TABLE_6_4_Q)
@pytest.mark.parametrize("plant", [THEORETICAL, IDENTIFIED], ids=["theoretical", "identified"])
def test_lqr_riccati_residual_and_k3(plant, q):
    design = an.lqr_design(q, 0.001, plant)
    # The ARE solution is accurate to rounding: 1e-9 relative leaves six orders of margin
    # over the ~1e-15 observed.
    assert design.residual < 1e-9
    assert np.all(design.closed_loop_poles.real < 0)
    # K3 = sqrt(Q33/R) exactly because A's third column is zero (lqr_design Notes); 1e-9
    # relative is rounding.
    assert design.gain[2] == pytest.approx(math.sqrt(q[2] / 0.001), rel=1e-9)
    # Our convention: u = -K x with B = [0, -nL/I, 1] -> roll gains negative.
    assert design.gain[0] < 0 and design.gain[1] < 0
    np.testing.assert_allclose(design.thesis_gain, design.gain * np.array([-1, -1, 1]))


def test_lqr_gains_for_table_6_4_row_5_have_the_thesis_magnitude():
    # Thesis: K = [64.38, 8.89, 0.4082] with Q = diag(5, 0.05, 0.0017), R = 0.001. The plant
    # it used is not stated; with either plant we get K1, K2 within 20 % of the thesis
    # (theoretical: 59.1 / 9.58; identified: 53.6 / 10.5). K3 cannot match (1.304 vs 0.4082)
    # because K3 = sqrt(Q33/R) is plant-independent: the thesis's 0.4082 = sqrt(1/6) implies
    # Q33 = 1.667e-4, i.e. the printed 0.0017 is a typo.
    for plant in (THEORETICAL, IDENTIFIED):
        k = an.lqr_design(TABLE_6_4_Q[4], 0.001, plant).thesis_gain
        assert k[0] == pytest.approx(64.38, rel=0.20)
        assert k[1] == pytest.approx(8.89, rel=0.20)
    k_fixed = an.lqr_design((5, 0.05, 1.0 / 6000.0), 0.001, THEORETICAL).thesis_gain
    assert k_fixed[2] == pytest.approx(0.4082, abs=5e-5)  # thesis prints 4 digits


def test_lqr_design_rejects_bad_weights():
    with pytest.raises(ParameterError, match="analysis.R"):
        an.lqr_design((1, 1, 1), 0.0, IDENTIFIED)
    with pytest.raises(ParameterError, match="analysis.Q"):
        an.lqr_design((1, -1, 1), 1.0, IDENTIFIED)


def test_ship_plant_rejects_negative_inertia():
    with pytest.raises(ParameterError, match="analysis.inertia"):
        an.ShipPlant(inertia=-1.0, damping=0.0, stiffness=1.0, angular_momentum=1.0)


def test_eq_4_17_as_printed_is_eq_4_15_with_the_printed_eq_4_16():
    printed = an.eq_4_17_printed(IDENTIFIED, **PVPI)
    composed = an.eq_4_15(IDENTIFIED, an.eq_4_16_printed(**PVPI))
    w = np.logspace(-1, 2, 30)
    # Two algebraically identical rational functions: 1e-8 relative is rounding in minreal.
    np.testing.assert_allclose(an.bode_data(printed, w)[0], an.bode_data(composed, w)[0],
                               rtol=1e-8)


@pytest.mark.parametrize("plant", [THEORETICAL, IDENTIFIED], ids=["theoretical", "identified"])
def test_pvpi_realisation_is_stable_but_printed_eq_4_17_is_not(plant):
    assert an.is_stable(an.closed_loop_roll(plant, an.pvpi_transfer_function(**PVPI)))
    assert not an.is_stable(an.eq_4_17_printed(plant, **PVPI))


def test_pvpi_transfer_function_closed_form_at_one_frequency():
    # Hand evaluation of (K_T + K_I/s)(K_P + K_V s) s^2 / (s^2 + K_E s + K_EI) at s = 2j.
    s = 2j
    g = PVPI
    expected = (g["kt"] + g["ki"] / s) * (g["kp"] + g["kv"] * s) * s**2 / (
        s**2 + g["ke"] * s + g["kei"]
    )
    tf = an.pvpi_transfer_function(**PVPI)
    assert complex(tf(s)) == pytest.approx(expected, rel=1e-12)  # rounding only


def test_body_state_control_adds_n_l_k_damping():
    # eq 2.40: alpha' = K2 phi' gives B44 + n L K2.
    k2 = 0.5
    cl = an.eq_4_15(IDENTIFIED, ct.tf([k2, 0.0], [1.0]))
    den = np.atleast_1d(np.squeeze(cl.den[0][0])) / np.atleast_1d(np.squeeze(cl.num[0][0]))[-1]
    np.testing.assert_allclose(
        den, [IDENTIFIED.inertia, IDENTIFIED.damping + L_1000 * k2, IDENTIFIED.stiffness],
        rtol=1e-12,
    )


def test_lqr_closed_loop_state_space_matches_a_minus_bk():
    design = an.lqr_design(TABLE_6_4_Q[4], 0.001, IDENTIFIED)
    cl = an.lqr_closed_loop(IDENTIFIED, design.gain)
    np.testing.assert_allclose(
        np.sort_complex(ct.poles(cl)), np.sort_complex(design.closed_loop_poles), rtol=1e-9
    )
    # With a 13 ms first-order actuator and the 0.11 ms sensor lag the loop stays stable.
    lagged = an.lqr_closed_loop(
        IDENTIFIED, design.gain, actuator="first_order",
        actuator_time_constant=0.013 / 1.005, actuator_gain=1 / 1.005,
        sensor_time_constant=1e-4 / 0.91,
    )
    assert an.is_stable(lagged)
    assert ct.poles(lagged).size == 7


def test_root_locus_over_momentum_starts_at_the_open_loop_poles_and_stays_stable():
    loop = an.pvpi_transfer_function(**PVPI)
    momenta = np.concatenate([[0.0], np.logspace(-2, 2, 40)])
    for plant in (THEORETICAL, IDENTIFIED):
        poles = an.root_locus_over_momentum(plant, loop, momenta)
        ship_poles = np.roots([plant.inertia, plant.damping, plant.stiffness])
        # At L = 0 the ship poles are among the closed-loop poles (1e-6: root conditioning).
        for p in ship_poles:
            assert np.min(np.abs(poles[0] - p)) < 1e-6
        if plant is IDENTIFIED:
            assert np.all(poles[1:].real < 0)


def test_analytic_free_decay_satisfies_the_ode():
    t = np.linspace(0.0, 5.0, 5001)
    for damping in (0.0, 1.41, 2 * math.sqrt(1.82 * 48.85), 30.0):
        roll, rate = an.analytic_free_decay(t, 1.82, damping, 48.85, 0.3, 0.1)
        assert roll[0] == pytest.approx(0.3) and rate[0] == pytest.approx(0.1)
        acc = np.gradient(rate, t)
        resid = 1.82 * acc + damping * rate + 48.85 * roll
        # Central differences at h = 1 ms: O(h^2 w^3) ~ 1e-4 of the stiffness term.
        assert np.max(np.abs(resid[1:-1])) < 2e-3 * 48.85 * 0.3
        np.testing.assert_allclose(np.gradient(roll, t)[1:-1], rate[1:-1], atol=1e-4)


def test_table_6_4_from_the_data_sets():
    rows = an.table_6_4(IDENTIFIED)
    assert [r["set"] for r in rows] == [f"lqr_exp{i}" for i in range(1, 6)]
    for row, q in zip(rows, TABLE_6_4_Q, strict=True):
        assert tuple(row["Q"]) == pytest.approx(q)
        assert row["residual"] < 1e-9  # see test_lqr_riccati_residual_and_k3
        assert row["stable"]


def test_one_lqr_design_serves_the_controller_block_and_the_tools():
    from gyrostab import controller, parameters

    # one function, one result type
    assert an.lqr_design is controller.lqr_design and an.LQRDesign is controller.LQRDesign
    p = parameters.thesis_case("lqr_1000").params.replace("controller", lqr_from_design=True)
    q = (p.controller.q_roll, p.controller.q_roll_rate, p.controller.q_precession)
    design = an.lqr_design(q, p.controller.r_rate, an.plant_from_params(p))
    # the block's gain is the tools' design on the ship's plant, to the bit
    assert controller.state_feedback_gain(p.controller) == tuple(float(k) for k in design.gain)
    # an independent solver (python-control's lqr) agrees to rounding: entries O(1-60),
    # 1e-8 relative is far above the ~1e-14 the two Schur solutions differ by
    k_control, _, _ = ct.lqr(*an.lqr_plant(an.plant_from_params(p))[:2], np.diag(q),
                             p.controller.r_rate)
    np.testing.assert_allclose(design.gain, np.ravel(k_control), rtol=1e-8)


def test_printed_structure_gives_the_gain_in_our_convention_too():
    derived = an.lqr_design(TABLE_6_4_Q[4], 0.001, IDENTIFIED)
    printed = an.lqr_design(TABLE_6_4_Q[4], 0.001, IDENTIFIED, structure="printed")
    # one sign convention for .gain whatever the structure: the thesis's is .thesis_gain
    for d in (derived, printed):
        np.testing.assert_array_equal(d.thesis_gain, d.gain * np.array([-1.0, -1.0, 1.0]))
    # K3 = sqrt(Q33/R) for both structures (third column of A zero); 1e-9 is rounding
    assert printed.gain[2] == pytest.approx(derived.gain[2], rel=1e-9)
