"""Precession motor block: maxon RE 30 + GP 32 C 159:1 driving the gimbal, ESCON 50/5 speed mode.

The block integrates the gimbal (enclosure + flywheel about the precession axis). Its input
``rate_cmd`` is the precession-rate set point at the gearbox output shaft and ``load_torque``
is everything acting on the gimbal except the motor, i.e. the gyro block's ``tau_precession``
(gyroscopic torque, pendulum, bearing damping and end stops).

Model ``"dc"`` (thesis eqs 4.3-4.4 plus gearbox and the ESCON speed loop), on the motor
shaft, with motor speed ``omega = N alpha'``::

    L i'      = v - R i - K_b omega                                         (eq 4.3)
    J_eff omega' = K_t i - b omega + tau_load / (N eta)                     (eq 4.4 + gearbox)
    J_eff     = J_m + J_g + I_p / (N^2 eta)       (gimbal inertia reflected through the gearbox)
    alpha'    = omega / N,   output torque on the gimbal = N eta K_t i
    e = N rate_cmd - omega,  v* = k_p e + k_i z
    v = clip(v*, max(-V_max, K_b omega - R I_max), min(V_max, K_b omega + R I_max))
    z' = e + (v - v*) / k_p          (back-calculation anti-windup, tracking time T_i = k_p/k_i)

The voltage window both limits the supply voltage and keeps the steady-state current within
``+-I_max`` (the ESCON's current limit). While ``v`` is clipped, the back-calculation term
pulls the integral part ``k_i z`` towards the applied voltage with the integral time
``T_i = k_p / k_i`` (Astrom & Hagglund's choice ``T_t = T_i`` for a PI); inside the window it
is exactly zero. The right-hand side is thus continuous across the window's edges (with
``k_p = 0`` there is no back-calculation and the integrator runs freely). A conditional
integration (integrator frozen while clipped in the direction of the error) would make the
integrator's rate jump at the edge and a sliding mode along the current limit, which stalls
adaptive solvers (the monolithic oracle needed fixed RK4 fallbacks on ~2 % of its steps in
the 20 deg free decay) and costs RK4 sub-steps here.

Model ``"first_order"``: the identified actuator of Table 5.2, ``alpha'/rate_cmd =
dc_gain / (time_constant s + 1)`` (Experiment 1: 1/(0.013 s + 1.005); set
``time_constant = 0.013/1.005`` to reproduce it exactly). The load torque does not move the
gimbal in this mode (an ideal speed-mode drive); ``current`` and ``voltage`` are the values the
DC model would need for that motion (inductance neglected).

``step``: the ``"dc"`` loop is piecewise affine (unsaturated; clipped at the current bound
``K_b omega +- R I_max`` or at ``+-V_max``). When the
start, middle and end of a step are in the same regime, ``step`` applies that regime's exact
discretisation (a cached matrix exponential); this covers normal tracking and a drive held
at its current limit against an end stop. Only a step in which the regime changes falls back
to fixed RK4 sub-steps of at most ``max_substep``. (The electrical pole, about -5500 rad/s,
makes explicit integration at the communication step unstable.) Across a regime switch the
right-hand side is continuous with a jump in its derivative, so RK4 converges there at
second order (tests/unit/test_motor.py).
"""

from __future__ import annotations

import math

import numpy as np

from .block import ContinuousBlock
from .errors import InputError, ModelError
from .integrate import substeps
from .motor_params import (
    _NAME,
    INPUT_NAMES,
    MODELS,
    OUTPUT_NAMES,
    STATE_NAMES,
    MotorParams,
    effective_inertia,
    max_output_torque,
    speed_pi_gains,
    transfer_function,
)
from .motor_regimes import (
    UNSATURATED,
    Regime,
    _affine_row,
    _discretised,
    _regime,
    _voltage,
    closed_loop_matrices,
    regime_matrices,
    tracking_gain,
)

__all__ = [
    "MotorParams",
    "BLOCK",
    "initial_state",
    "derivatives",
    "outputs",
    "step",
    "effective_inertia",
    "max_output_torque",
    "speed_pi_gains",
    "transfer_function",
    "closed_loop_matrices",
    "regime_matrices",
    "tracking_gain",
    "MODELS",
    "STATE_NAMES",
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "Regime",
    "UNSATURATED",
]



def initial_state(p: MotorParams) -> np.ndarray:
    """``[precession, motor_speed, current, speed_integral]`` at rest at ``initial_precession``."""
    return np.array([p.initial_precession, 0.0, 0.0, 0.0])


def _dc_rates(x0, x1, x2, x3, rate_cmd, load, p):
    """Scalar right-hand side of the ``"dc"`` model (see module docstring)."""
    v_star, v, lo, hi = _voltage(x1, x3, rate_cmd, p)
    error = p.gear_ratio * rate_cmd - x1
    d3 = error if v == v_star else error + (v - v_star) * tracking_gain(p)
    j_eff = effective_inertia(p)
    d0 = x1 / p.gear_ratio
    d1 = (
        p.torque_constant * x2
        - p.viscous_friction * x1
        + load / (p.gear_ratio * p.gear_efficiency)
    ) / j_eff
    d2 = (v - p.resistance * x2 - p.back_emf_constant * x1) / p.inductance
    return d0, d1, d2, d3


def derivatives(t: float, x: np.ndarray, u: np.ndarray, p: MotorParams) -> np.ndarray:
    """State derivative of the motor block.

    Parameters
    ----------
    t : float
        Time [s] (unused).
    x : ndarray, shape (4,)
        ``[precession alpha [rad], motor_speed omega [rad/s] (motor shaft), current i [A],
        speed_integral z [rad] (integral of the motor-shaft speed error)]``.
    u : ndarray, shape (2,)
        ``[rate_cmd [rad/s] (output shaft), load_torque [N.m] (on the gimbal)]``.
    p : MotorParams

    Returns
    -------
    ndarray, shape (4,)
        For ``"dc"`` the equations of the module docstring; for ``"first_order"``
        ``omega' = (N dc_gain rate_cmd - omega) / time_constant`` and ``i' = z' = 0``.
    """
    rate_cmd = float(u[0])
    if p.model == "first_order":
        speed = float(x[1])
        return np.array([
            speed / p.gear_ratio,
            (p.gear_ratio * p.dc_gain * rate_cmd - speed) / p.time_constant,
            0.0,
            0.0,
        ])
    return np.array(
        _dc_rates(float(x[0]), float(x[1]), float(x[2]), float(x[3]), rate_cmd, float(u[1]), p)
    )


def outputs(t: float, x: np.ndarray, u: np.ndarray, p: MotorParams) -> np.ndarray:
    """Gimbal angle and rate, motor current and applied voltage.

    Parameters
    ----------
    t : float
        Time [s] (unused).
    x : ndarray, shape (4,)
        State (see :func:`derivatives`).
    u : ndarray, shape (2,)
        ``[rate_cmd, load_torque]``.
    p : MotorParams

    Returns
    -------
    ndarray, shape (4,)
        ``[precession [rad], precession_rate = omega / N [rad/s], current [A], voltage [V]]``.
        In ``"first_order"`` mode current and voltage are the DC-model values needed for the
        first-order motion: ``i = (J_eff omega' + b omega - load/(N eta)) / K_t``,
        ``v = R i + K_b omega``.
    """
    speed = float(x[1])
    rate_cmd = float(u[0])
    if p.model == "first_order":
        accel = (p.gear_ratio * p.dc_gain * rate_cmd - speed) / p.time_constant
        current = (
            effective_inertia(p) * accel
            + p.viscous_friction * speed
            - float(u[1]) / (p.gear_ratio * p.gear_efficiency)
        ) / p.torque_constant
        voltage = p.resistance * current + p.back_emf_constant * speed
    else:
        current = float(x[2])
        voltage = _voltage(speed, float(x[3]), rate_cmd, p)[1]
    return np.array([float(x[0]), speed / p.gear_ratio, current, voltage])


def _unsaturated(x: np.ndarray, rate_cmd: float, p: MotorParams) -> bool:
    """True if the PI voltage lies inside its window at state ``x``."""
    return _regime(float(x[1]), float(x[3]), rate_cmd, p) == UNSATURATED


def _rk4_dc(x: np.ndarray, rate_cmd: float, load: float, p: MotorParams, h: float) -> np.ndarray:
    """Scalar classical RK4 of the ``"dc"`` model with ``ceil(h / max_substep)`` sub-steps.

    Same equations as :func:`_dc_rates`, with the parameter combinations hoisted out of the
    sub-step loop (this path runs while a limit is active, 20 sub-steps per millisecond).
    """
    n_sub = substeps(h, p.max_substep)
    dt = h / n_sub
    half = 0.5 * dt
    ratio = p.gear_ratio
    speed_ref = ratio * rate_cmd
    kp, ki = p.speed_kp, p.speed_ki
    kb, res = p.back_emf_constant, p.resistance
    reserve = res * p.current_limit
    v_max = p.voltage_limit
    inv_j = 1.0 / effective_inertia(p)
    kt_j = p.torque_constant * inv_j
    b_j = p.viscous_friction * inv_j
    load_j = load / (ratio * p.gear_efficiency) * inv_j
    inv_l = 1.0 / p.inductance
    inv_n = 1.0 / ratio
    g = tracking_gain(p)

    def rates(x1: float, x2: float, x3: float) -> tuple[float, float, float, float]:
        error = speed_ref - x1
        v_star = kp * error + ki * x3
        emf = kb * x1
        lo = max(emf - reserve, -v_max)
        hi = min(emf + reserve, v_max)
        v = v_star
        d3 = error
        if v < lo:
            v = lo
            d3 = error + (v - v_star) * g
        if v > hi:
            v = hi
            d3 = error + (v - v_star) * g
        return x1 * inv_n, kt_j * x2 - b_j * x1 + load_j, (v - res * x2 - emf) * inv_l, d3

    x0, x1, x2, x3 = (float(v) for v in x)
    sixth = dt / 6.0
    for _ in range(n_sub):
        a0, a1, a2, a3 = rates(x1, x2, x3)
        b0, b1, b2, b3 = rates(x1 + half * a1, x2 + half * a2, x3 + half * a3)
        c0, c1, c2, c3 = rates(x1 + half * b1, x2 + half * b2, x3 + half * b3)
        d0, d1, d2, d3 = rates(x1 + dt * c1, x2 + dt * c2, x3 + dt * c3)
        x0 += sixth * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        x1 += sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        x2 += sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        x3 += sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
    return np.array([x0, x1, x2, x3])


#: ``(p, h, constants)`` of the last :func:`_unsaturated_step` (identity-keyed, see above).
_UNSATURATED_LAST: tuple = (None, None, None)


def _unsaturated_step(x0: float, x1: float, x2: float, x3: float, rate_cmd: float,
                      load: float, p: MotorParams, h: float) -> np.ndarray | None:
    """The exact step of :func:`step` when start, middle and end are unsaturated, else None.

    The same arithmetic as :func:`_regime` / :func:`_voltage` / :func:`_affine_row` on the
    unsaturated regime (so the same bits), with the rows and gains unpacked once per (p, h).
    The voltage window test ``lo <= v* <= hi`` is false when the window is empty.
    """
    global _UNSATURATED_LAST
    last = _UNSATURATED_LAST
    if last[0] is p and last[1] == h:
        constants = last[2]
    else:
        full, half = _discretised(p, h, UNSATURATED)
        constants = (full[0], full[1], full[2], full[3], half[1], half[3], p.speed_kp,
                     p.speed_ki, p.gear_ratio, p.back_emf_constant,
                     p.resistance * p.current_limit, p.voltage_limit)
        _UNSATURATED_LAST = (p, h, constants)
    r0, r1, r2, r3, m1, m3, kp, ki, ratio, kb, reserve, v_max = constants
    reference = ratio * rate_cmd
    speed = (r1[0] * x0 + r1[1] * x1 + r1[2] * x2 + r1[3] * x3
             + r1[4] * rate_cmd + r1[5] * load + r1[6])
    integral = (r3[0] * x0 + r3[1] * x1 + r3[2] * x2 + r3[3] * x3
                + r3[4] * rate_cmd + r3[5] * load + r3[6])
    for s, z in ((x1, x3), (speed, integral),  # the window holds at start, end and midpoint
                 (m1[0] * x0 + m1[1] * x1 + m1[2] * x2 + m1[3] * x3
                  + m1[4] * rate_cmd + m1[5] * load + m1[6],
                  m3[0] * x0 + m3[1] * x1 + m3[2] * x2 + m3[3] * x3
                  + m3[4] * rate_cmd + m3[5] * load + m3[6])):
        v_star = kp * (reference - s) + ki * z
        emf = kb * s
        lo = emf - reserve
        if lo < -v_max:
            lo = -v_max
        hi = emf + reserve
        if hi > v_max:
            hi = v_max
        if not lo <= v_star <= hi:
            return None
    angle = (r0[0] * x0 + r0[1] * x1 + r0[2] * x2 + r0[3] * x3
             + r0[4] * rate_cmd + r0[5] * load + r0[6])
    current = (r2[0] * x0 + r2[1] * x1 + r2[2] * x2 + r2[3] * x3
               + r2[4] * rate_cmd + r2[5] * load + r2[6])
    if not math.isfinite(angle + speed + current + integral):
        return None  # the general path raises the ModelError
    return np.array((angle, speed, current, integral))


def step(t: float, x: np.ndarray, u: np.ndarray, p: MotorParams, h: float) -> np.ndarray:
    """Advance the motor state from ``t`` to ``t + h`` with the inputs held.

    ``"first_order"``: exact exponential solution. ``"dc"``: the loop is piecewise affine
    (unsaturated; clipped at the current or the voltage bound). When the start, the middle and
    the end of the step are in the same regime, the
    step is the exact discretisation ``x(t+h) = Phi x + Gamma [u, 1]`` of that regime (matrix
    exponential cached per (p, h, regime)); when the regime changes within the step, classical
    RK4 with sub-steps of at most ``max_substep``.

    Parameters
    ----------
    t : float
        Start time [s].
    x : ndarray, shape (4,)
        State at ``t``.
    u : ndarray, shape (2,)
        ``[rate_cmd, load_torque]``, held over the step.
    p : MotorParams
    h : float
        Step length [s], > 0.

    Returns
    -------
    ndarray, shape (4,)
        State at ``t + h``.

    Raises
    ------
    InputError
        If an input is NaN or infinite.
    ModelError
        If the new state is not finite.
    """
    rate_cmd = float(u[0])
    load = float(u[1])
    if not math.isfinite(rate_cmd):
        raise InputError(_NAME, "rate_cmd", rate_cmd, t)
    if not math.isfinite(load):
        raise InputError(_NAME, "load_torque", load, t)
    x = np.asarray(x, dtype=float)
    new: np.ndarray | None
    if p.model == "first_order":
        target = p.gear_ratio * p.dc_gain * rate_cmd
        decay = math.exp(-h / p.time_constant)
        speed0 = float(x[1])
        speed1 = target + (speed0 - target) * decay
        # integral of the speed over the step, divided by N, is the angle increment
        angle = float(x[0]) + (target * h + (speed0 - target) * p.time_constant
                               * (1.0 - decay)) / p.gear_ratio
        new = np.array([angle, speed1, 0.0, 0.0])
    else:
        x0, x1, x2, x3 = float(x[0]), float(x[1]), float(x[2]), float(x[3])
        new = _unsaturated_step(x0, x1, x2, x3, rate_cmd, load, p, float(h))
        if new is not None:
            return new
        regime = _regime(x1, x3, rate_cmd, p)
        new = None
        if regime is not None:
            full, half = _discretised(p, float(h), regime)
            row = _affine_row
            speed = row(full[1], x0, x1, x2, x3, rate_cmd, load)
            integral = row(full[3], x0, x1, x2, x3, rate_cmd, load)
            if (_regime(speed, integral, rate_cmd, p) == regime
                    and _regime(row(half[1], x0, x1, x2, x3, rate_cmd, load),
                                row(half[3], x0, x1, x2, x3, rate_cmd, load),
                                rate_cmd, p) == regime):
                new = np.array((row(full[0], x0, x1, x2, x3, rate_cmd, load), speed,
                                row(full[2], x0, x1, x2, x3, rate_cmd, load), integral))
        if new is None:
            new = _rk4_dc(x, rate_cmd, load, p, h)
    if not math.isfinite(float(new[0]) + float(new[1]) + float(new[2]) + float(new[3])):
        raise ModelError(f"motor: non-finite state {new!r} at t = {t + h:.6g} s")
    return new


BLOCK = ContinuousBlock(
    name=_NAME,
    params=MotorParams,
    state_names=STATE_NAMES,
    input_names=INPUT_NAMES,
    output_names=OUTPUT_NAMES,
    initial_state=initial_state,
    derivatives=derivatives,
    outputs=outputs,
    step=step,
)
