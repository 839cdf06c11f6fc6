"""Unit tests of the controller block: LQR design, PV-PI realisation, modes, limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrostab import controller
from gyrostab.controller import ControllerParams
from gyrostab.errors import InputError, ParameterError

#: Table 5.5 experimental ship and L at 1000 rpm (J3_33 = 0.01834 kg.m2).
SHIP = (1.82, 1.41, 48.85)
L1000 = 0.01834 * 1000.0 * math.pi / 30.0
#: Table 6.4 rows 1-3: (Q diagonal, R, thesis K).
TABLE_6_4 = [
    ((30.0, 10.0, 1.0), 0.001, (251.7, 92.2, 31.62)),
    ((15.0, 5.0, 1.0), 0.001, (193.0, 63.15, 31.62)),
    ((5.0, 1.0, 0.1), 0.001, (86.63, 29.54, 10.0)),
]
PVPI_FIG_6_1 = dict(kp=9.0, kv=1.0, kt=5.0, ki=15.0, ke=0.1, kei=1.0)
PVPI_TABLE_5_4 = dict(kp=9.0, kv=1.0, kt=7.0, ki=15.0, ke=0.01, kei=1.0)


def thesis_controller() -> ControllerParams:
    """Experiment-5 LQR with the thesis's other gains (fallback without data files)."""
    return ControllerParams(
        mode="lqr", sample_period=1e-3, enable_time=40.0, ramp_time=30.0,
        k_roll=-64.38, k_roll_rate=-8.89, k_precession=0.4082, lqr_from_design=False,
        q_roll=5.0, q_roll_rate=0.05, q_precession=0.0017, r_rate=0.001,
        design_inertia=SHIP[0], design_damping=SHIP[1], design_stiffness=SHIP[2],
        design_angular_momentum=L1000, design_n_gyros=1, design_plant_from_ship=True,
        **PVPI_FIG_6_1, k_body=0.0,
        precession_damping_gain=0.0, precession_stiffness_gain=0.0, gimbal_inertia=0.07725,
        gimbal_damping=0.0, gimbal_stiffness=0.0, rate_limit=5.0,
        precession_limit=math.radians(65.0), integrator_limit=5.0,
    )


@pytest.fixture
def params() -> ControllerParams:
    try:
        from gyrostab import parameters

        return parameters.load("controller")
    except (ImportError, ParameterError):
        return thesis_controller()


@pytest.fixture
def active(params) -> ControllerParams:
    """Enabled from t = 0 at full gain, wide limits."""
    return params.replace(enable_time=0.0, ramp_time=0.0, rate_limit=100.0,
                          precession_limit=1.5, integrator_limit=100.0)


def command(p, u, t=0.0, x=None):
    x = controller.initial_state(p) if x is None else x
    return controller.update(t, x, np.asarray(u, dtype=float), p)[0]


@pytest.mark.parametrize(("q", "r", "thesis_k"), TABLE_6_4)
def test_lqr_riccati_residual_and_k3(q, r, thesis_k):
    design = controller.lqr_design(q, r, controller.ShipPlant(*SHIP, L1000, 1))
    a, b, _ = controller.lqr_plant(controller.ShipPlant(*SHIP, L1000, 1))
    p = design.riccati
    residual = a.T @ p + p @ a + np.diag(q) - p @ b @ b.T @ p / r
    # eq 4.26 solved by scipy's CARE (Schur method) to rounding: entries of P are
    # O(1-40), so 1e-9 leaves three orders of magnitude over the ~1e-12 observed
    assert np.max(np.abs(residual)) < 1e-9
    # closed form: alpha is a pure integrator of u with no feedback into roll in A, giving
    # K3 = sqrt(Q33 / R); the thesis's K3 (31.62, 31.62, 10) agrees to its 4 digits
    assert design.gain[2] == pytest.approx(math.sqrt(q[2] / r), rel=1e-8)
    assert design.gain[2] == pytest.approx(thesis_k[2], abs=0.005)
    assert np.all(design.closed_loop_poles.real < 0.0)


def test_default_lqr_gain_is_stable_and_the_thesis_sign_is_not(params):
    a, b, _ = controller.lqr_plant(controller.ShipPlant(*SHIP, L1000, 1))
    k_ours = np.array([[params.k_roll, params.k_roll_rate, params.k_precession]])
    assert np.all(np.linalg.eigvals(a - b @ k_ours).real < 0.0)
    # the thesis's printed K used with our (physical) B is unstable: the sign matters
    k_thesis = np.array([[64.38, 8.89, 0.4082]])
    assert np.any(np.linalg.eigvals(a - b @ k_thesis).real > 0.0)


def test_lqr_from_design_uses_the_designed_gain(active):
    p = active.replace(mode="lqr", lqr_from_design=True)
    k = controller.lqr_design((p.q_roll, p.q_roll_rate, p.q_precession), p.r_rate,
                              controller.ShipPlant(*SHIP, L1000, 1)).gain
    u = np.array([0.01, -0.02, 0.3])
    assert command(p, u) == pytest.approx(-float(k @ u), rel=1e-12)


def test_lqr_law_and_starter_ramp(params):
    p = params.replace(mode="lqr", enable_time=40.0, ramp_time=30.0, rate_limit=100.0)
    u = np.array([0.02, 0.1, -0.05])
    full = -(p.k_roll * u[0] + p.k_roll_rate * u[1] + p.k_precession * u[2])
    assert command(p, u, t=39.999) == 0.0  # not yet enabled
    assert command(p, u, t=55.0) == pytest.approx(0.5 * full, rel=1e-12)  # half way
    assert command(p, u, t=100.0) == pytest.approx(full, rel=1e-12)


def pvpi_response(p, amplitude, omega, duration):
    """Discrete PV-PI with an ideal actuator (alpha integrates rate_cmd), roll = A sin wt."""
    dt = p.sample_period
    n = int(round(duration / dt))
    x = controller.initial_state(p)
    alpha = 0.0
    alphas = np.empty(n)
    for i in range(n):
        t = i * dt
        u = np.array([amplitude * math.sin(omega * t), amplitude * omega * math.cos(omega * t),
                      alpha])
        x = controller.update(t, x, u, p)
        alpha += dt * x[0]
        alphas[i] = alpha
    return np.arange(1, n + 1) * dt, alphas


@pytest.mark.parametrize("gains", [PVPI_FIG_6_1, PVPI_TABLE_5_4], ids=["fig6_1", "table5_4"])
def test_pvpi_matches_eq_4_16_on_a_sine(active, gains):
    p = active.replace(mode="pvpi", **gains)
    amplitude, omega = 0.01, 5.0  # near the roll resonance (Table 5.1: ~5 rad/s)
    t, alpha = pvpi_response(p, amplitude, omega, 60.0)
    # the start transient lives in the inner-loop poles s^2 + K_E s + K_EI (time constant
    # 2 / K_E = 20 s for K_E = 0.1): fit it together with the steady sine and a constant
    pole = np.roots([1.0, p.ke, p.kei])[0]
    tw = t[t > 10.0]
    decay = np.exp(pole.real * tw)
    basis = np.column_stack([
        np.sin(omega * tw), np.cos(omega * tw), decay * np.cos(pole.imag * tw),
        decay * np.sin(pole.imag * tw), np.ones_like(tw),
    ])
    coef, *_ = np.linalg.lstsq(basis, alpha[t > 10.0], rcond=None)
    measured = complex(coef[0], coef[1]) / amplitude  # alpha / phi as a phasor
    s = 1j * omega
    # eq 4.16 read as theta2/theta1 with G_DC = 1
    expected = ((p.kt * p.kv * s**2 + (p.kt * p.kp + p.ki * p.kv) * s + p.ki * p.kp) / s**2
                * s**2 / (s**2 + p.ke * s + p.kei))
    # forward-Euler integrators and the one-sample loop delay at omega dt = 0.005 give
    # ~0.3 % (measured); 1 % tolerance, while a wrong gain or sign is off by > 10 %
    assert abs(measured - expected) / abs(expected) < 0.01


def test_pvpi_realisation_is_stable_where_printed_eq_4_17_is_not():
    for rpm in (1000.0, 1500.0, 2000.0):
        big_l = 0.01834 * rpm * math.pi / 30.0
        for gains in (PVPI_FIG_6_1, PVPI_TABLE_5_4):
            ours = controller.pvpi_characteristic_polynomial(*SHIP, big_l, **gains)
            printed = controller.thesis_eq_4_17_polynomial(*SHIP, big_l, **gains)
            assert np.all(np.roots(ours).real < 0.0)
            assert np.any(np.roots(printed).real > 0.0)


def test_pvpi_polynomial_equals_state_space_of_the_realisation():
    g = PVPI_FIG_6_1
    inertia, damping, stiffness = SHIP
    # states phi, phi', alpha, int e, int alpha; u = K_T e + K_I int e - K_E alpha - K_EI int a
    u_row = np.array([g["kt"] * g["kp"], g["kt"] * g["kv"], -g["ke"], g["ki"], -g["kei"]])
    m = np.zeros((5, 5))
    m[0, 1] = 1.0
    m[1] = np.array([-stiffness, -damping, 0, 0, 0]) / inertia - L1000 / inertia * u_row
    m[2] = u_row
    m[3, :2] = [g["kp"], g["kv"]]
    m[4, 2] = 1.0
    eig = np.linalg.eigvals(m)
    # one eigenvalue is 0: equal and opposite offsets of the two integrators cancel in u
    eig = eig[np.argsort(np.abs(eig))]
    assert abs(eig[0]) < 1e-9
    roots = np.roots(controller.pvpi_characteristic_polynomial(*SHIP, L1000, **g))
    # eigenvalues of a 5x5 vs polynomial roots: agreement to ~1e-10 (conditioning)
    np.testing.assert_allclose(np.sort_complex(eig[1:]), np.sort_complex(roots), atol=1e-8)


def test_body_state_law(active):
    p = active.replace(mode="body_state", k_body=0.7)
    assert command(p, [0.3, 0.2, 0.1]) == pytest.approx(0.14, rel=1e-12)


def test_precession_state_virtual_gimbal_steady_rate(active):
    p = active.replace(mode="precession_state", precession_damping_gain=2.0,
                       precession_stiffness_gain=5.0, gimbal_damping=0.5)
    x = controller.initial_state(p)
    roll_rate = 0.1
    for i in range(3000):  # 3 s, I_g/(B_g+K_b) = 25 ms
        x = controller.update(i * 1e-3, x, np.array([0.0, roll_rate, 0.0]), p)
    # eq 2.42 at alpha = 0: (B_g + K_b) alpha' = L phi' (the exact ZOH update: rounding only)
    assert x[0] == pytest.approx(L1000 * roll_rate / 2.5, rel=1e-9)
    # the stiffness term: at alpha = 0.1 the steady rate drops by (C_g + K_c) alpha / damping
    for i in range(3000):
        x = controller.update(i * 1e-3, x, np.array([0.0, roll_rate, 0.1]), p)
    assert x[0] == pytest.approx((L1000 * roll_rate * math.cos(0.1) - 5.0 * 0.1) / 2.5,
                                 rel=1e-9)


def test_passive_mode_ignores_active_gains(active):
    p = active.replace(mode="passive", precession_damping_gain=2.0, gimbal_damping=0.5)
    x = controller.initial_state(p)
    for i in range(3000):
        x = controller.update(i * 1e-3, x, np.array([0.0, 0.1, 0.0]), p)
    assert x[0] == pytest.approx(L1000 * 0.1 / 0.5, rel=1e-6)


def test_off_mode_commands_nothing(active):
    assert command(active.replace(mode="off"), [0.3, 1.0, 0.2]) == 0.0


def test_braking_cuts_commands_beyond_the_precession_limit(active):
    p = active.replace(mode="body_state", k_body=1.0, precession_limit=1.0)
    assert command(p, [0.0, 0.5, 1.01]) == 0.0  # would push further out
    assert command(p, [0.0, -0.5, 1.01]) == pytest.approx(-0.5)  # back towards 0 is allowed
    assert command(p, [0.0, -0.5, -1.01]) == 0.0
    assert command(p, [0.0, 0.5, 0.99]) == pytest.approx(0.5)


def test_rate_and_integrator_limits(active):
    p = active.replace(mode="body_state", k_body=100.0, rate_limit=2.0)
    assert command(p, [0.0, 1.0, 0.0]) == 2.0
    assert command(p, [0.0, -1.0, 0.0]) == -2.0
    q = active.replace(mode="pvpi", integrator_limit=0.3, kt=0.0, ke=0.0)
    x = controller.initial_state(q)
    for i in range(5000):
        x = controller.update(i * 1e-3, x, np.array([1.0, 0.0, 1.0]), q)
    assert abs(q.ki * x[1]) == pytest.approx(0.3, rel=1e-12)
    assert abs(q.kei * x[2]) == pytest.approx(0.3, rel=1e-12)


def test_nan_input_raises_input_error(active):
    with pytest.raises(InputError, match=r"controller\.precession_meas"):
        command(active, [0.0, 0.0, math.nan], t=3.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [("mode", "pid"), ("sample_period", -1e-3), ("r_rate", 0.0), ("gimbal_inertia", 0.0),
     ("design_n_gyros", 0), ("rate_limit", 0.0)],
)
def test_bad_parameters_raise_parameter_error_naming_the_field(params, field, value):
    with pytest.raises(ParameterError, match=rf"controller\.{field}"):
        params.replace(**{field: value})


def test_unsolvable_lqr_design_is_a_parameter_error(params):
    # no damping and no stiffness nor momentum: the plant is not stabilisable
    with pytest.raises(ParameterError, match=r"controller\.q_roll"):
        params.replace(mode="lqr", lqr_from_design=True, design_angular_momentum=0.0,
                       design_damping=0.0)
