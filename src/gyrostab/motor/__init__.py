"""Precession motor block: maxon RE 30 + GP 32 C 159:1 driving the gimbal, ESCON 50/5 speed mode.

The block integrates the gimbal (enclosure + flywheel about the precession axis). Its input
``rate_cmd`` is the precession-rate set point at the gearbox output shaft and ``load_torque``
is everything acting on the gimbal except the motor and the end stops, i.e. the gyro block's
``tau_precession`` (gyroscopic torque, pendulum, bearing damping).

End stops (``"dc"`` model): a one-sided spring-damper beyond ``|alpha| = stop_angle``
(:func:`stop_torque`, stiffness ``output_inertia * stop_frequency**2``) adds to the load inside
this block, so the motor's own RK4 sub-steps resolve the contact: a stop of 2000 rad/s keeps
an impact at 5 rad/s within 0.07 deg of the stop angle. A step with the gimbal in contact at
its start, middle or end (by the contact-free solution) takes the RK4 sub-steps.
``end_stops = false`` is a free gimbal. The ``"first_order"`` model is an ideal speed source
and has no stops.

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
from collections.abc import Callable, Sequence

import numpy as np

from ..block import Advance, ContinuousBlock, column, last_made
from ..errors import InputError, ModelError
from ..integrate import substeps
from .params import (
    _NAME,
    INPUT_NAMES,
    MODELS,
    OUTPUT_NAMES,
    STATE_NAMES,
    STOP_DAMPING_RAMP,
    STOP_STEP_LIMIT,
    MotorParams,
    effective_inertia,
    max_output_torque,
    output_inertia,
    speed_pi_gains,
    stop_coefficients,
    stop_torque,
    transfer_function,
)
from .regimes import (
    UNSATURATED,
    Regime,
    affine_row,
    closed_loop_matrices,
    discretised,
    regime_at,
    regime_matrices,
    tracking_gain,
    voltage_at,
    voltage_over_runs,
    window_law,
    window_over_runs,
)

__all__ = [
    "MotorParams",
    "BLOCK",
    "initial_state",
    "derivatives",
    "rates",
    "outputs",
    "step",
    "stepper",
    "effective_inertia",
    "output_inertia",
    "stop_coefficients",
    "stop_torque",
    "max_output_torque",
    "speed_pi_gains",
    "transfer_function",
    "closed_loop_matrices",
    "regime_matrices",
    "tracking_gain",
    "outputs_over_runs",
    "window_law",
    "window_over_runs",
    "voltage_over_runs",
    "MODELS",
    "STOP_DAMPING_RAMP",
    "STOP_STEP_LIMIT",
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
    v_star, v, lo, hi = voltage_at(x1, x3, rate_cmd, p)
    error = p.gear_ratio * rate_cmd - x1
    d3 = error if v == v_star else error + (v - v_star) * tracking_gain(p)
    j_eff = effective_inertia(p)
    d0 = x1 / p.gear_ratio
    if p.end_stops and not -p.stop_angle <= x0 <= p.stop_angle:  # on an end stop
        load = load + stop_torque(x0, d0, p)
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
    return np.array(rates(float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(u[0]),
                          float(u[1]), p))


def rates(x0: float, x1: float, x2: float, x3: float, rate_cmd: float, load: float,
          p: MotorParams) -> tuple[float, float, float, float]:
    """:func:`derivatives` on floats (the one implementation of the state equations).

    ``(alpha', omega', i', z')`` of the state ``x0 ... x3`` and the inputs ``rate_cmd``,
    ``load`` [N.m]: :func:`_dc_rates` for ``"dc"``; for ``"first_order"``
    ``(omega / N, (N dc_gain rate_cmd - omega) / time_constant, 0, 0)``.
    """
    if p.model == "first_order":
        return (x1 / p.gear_ratio,
                (p.gear_ratio * p.dc_gain * rate_cmd - x1) / p.time_constant, 0.0, 0.0)
    return _dc_rates(x0, x1, x2, x3, rate_cmd, load, p)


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
    return np.array(_output_values(float(x[0]), float(x[1]), float(x[2]), float(x[3]),
                                   float(u[0]), float(u[1]), p))


def _output_values(x0: float, x1: float, x2: float, x3: float, rate_cmd: float, load: float,
                   p: MotorParams) -> list[float]:
    """:func:`outputs` on floats (the one implementation of the output equations)."""
    if p.model == "first_order":
        accel = (p.gear_ratio * p.dc_gain * rate_cmd - x1) / p.time_constant
        current = (
            effective_inertia(p) * accel
            + p.viscous_friction * x1
            - load / (p.gear_ratio * p.gear_efficiency)
        ) / p.torque_constant
        voltage = p.resistance * current + p.back_emf_constant * x1
    else:
        current = x2
        voltage = voltage_at(x1, x3, rate_cmd, p)[1]
    return [x0, x1 / p.gear_ratio, current, voltage]


def outputs_over_runs(runs: Sequence[MotorParams]) -> Callable[..., list[np.ndarray]]:
    """:func:`outputs` over a batch: ``(x0, x1, x2, x3, rate_cmd, load) -> [precession,
    precession_rate, current, voltage]`` on arrays of shape (runs,).

    The arithmetic of :func:`_output_values` for each run's model (``"dc"`` and
    ``"first_order"`` runs may be mixed), equal to it bit for bit
    (tests/unit/test_over_runs.py).
    """
    dc = np.array([p.model == "dc" for p in runs])
    any_dc, all_dc = bool(dc.any()), bool(dc.all())
    ratio = column([p.gear_ratio for p in runs])
    voltage = voltage_over_runs(runs)
    speed_gain = column([p.gear_ratio * p.dc_gain for p in runs])
    tau = column([p.time_constant for p in runs])
    j_eff = column([effective_inertia(p) for p in runs])
    friction = column([p.viscous_friction for p in runs])
    load_ratio = column([p.gear_ratio * p.gear_efficiency for p in runs])
    kt = column([p.torque_constant for p in runs])
    resistance = column([p.resistance for p in runs])
    kb = column([p.back_emf_constant for p in runs])

    def motor_outputs(x0: np.ndarray, x1: np.ndarray, x2: np.ndarray, x3: np.ndarray,
                      rate_cmd: np.ndarray, load: np.ndarray) -> list[np.ndarray]:
        if all_dc:
            return [x0, x1 / ratio, x2, voltage(x1, x3, rate_cmd)[1]]
        accel = (speed_gain * rate_cmd - x1) / tau
        current = (j_eff * accel + friction * x1 - load / load_ratio) / kt
        volts = resistance * current + kb * x1
        if any_dc:
            current = np.where(dc, x2, current)
            volts = np.where(dc, voltage(x1, x3, rate_cmd)[1], volts)
        return [x0, x1 / ratio, current, volts]

    return motor_outputs


def _unsaturated(x: np.ndarray, rate_cmd: float, p: MotorParams) -> bool:
    """True if the PI voltage lies inside its window at state ``x``."""
    return regime_at(float(x[1]), float(x[3]), rate_cmd, p) == UNSATURATED


def _rk4_dc(x: np.ndarray, rate_cmd: float, load: float, p: MotorParams, h: float) -> np.ndarray:
    """:func:`_rk4_dc_values` on an array state, as an array."""
    return np.array(_rk4_dc_values(float(x[0]), float(x[1]), float(x[2]), float(x[3]),
                                   rate_cmd, load, p, h))


def _rk4_dc_values(x0: float, x1: float, x2: float, x3: float, rate_cmd: float, load: float,
                   p: MotorParams, h: float) -> list[float]:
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
    stop_angle, _, _ = stop_coefficients(p)
    stop_j = inv_j / (ratio * p.gear_efficiency)

    def rates(x0: float, x1: float, x2: float, x3: float) -> tuple[float, float, float, float]:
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
        d1 = kt_j * x2 - b_j * x1 + load_j
        if not -stop_angle <= x0 <= stop_angle:  # on an end stop (motor.stop_torque)
            d1 += stop_torque(x0, x1 * inv_n, p) * stop_j
        return x1 * inv_n, d1, (v - res * x2 - emf) * inv_l, d3

    sixth = dt / 6.0
    for _ in range(n_sub):
        a0, a1, a2, a3 = rates(x0, x1, x2, x3)
        b0, b1, b2, b3 = rates(x0 + half * a0, x1 + half * a1, x2 + half * a2, x3 + half * a3)
        c0, c1, c2, c3 = rates(x0 + half * b0, x1 + half * b1, x2 + half * b2, x3 + half * b3)
        d0, d1, d2, d3 = rates(x0 + dt * c0, x1 + dt * c1, x2 + dt * c2, x3 + dt * c3)
        x0 += sixth * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        x1 += sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        x2 += sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        x3 += sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
    return [x0, x1, x2, x3]


def _regime_step(x0: float, x1: float, x2: float, x3: float, rate_cmd: float, load: float,
                 p: MotorParams, h: float) -> list[float]:
    """One ``"dc"`` step by regimes: exact if start, middle and end share one and lie off the
    end stops, else RK4."""
    regime = regime_at(x1, x3, rate_cmd, p)
    limit = stop_coefficients(p)[0]
    if regime is not None and -limit <= x0 <= limit:
        full, half = discretised(p, h, regime)
        row = affine_row
        speed = row(full[1], x0, x1, x2, x3, rate_cmd, load)
        integral = row(full[3], x0, x1, x2, x3, rate_cmd, load)
        angle = row(full[0], x0, x1, x2, x3, rate_cmd, load)
        if (regime_at(speed, integral, rate_cmd, p) == regime
                and regime_at(row(half[1], x0, x1, x2, x3, rate_cmd, load),
                            row(half[3], x0, x1, x2, x3, rate_cmd, load),
                            rate_cmd, p) == regime
                and -limit <= angle <= limit
                and -limit <= row(half[0], x0, x1, x2, x3, rate_cmd, load) <= limit):
            return [angle, speed, row(full[2], x0, x1, x2, x3, rate_cmd, load), integral]
    return _rk4_dc_values(x0, x1, x2, x3, rate_cmd, load, p, h)


def _bad_input(rate_cmd: float, load: float, t: float) -> None:
    """Raise the InputError of the first non-finite input (none if both are finite)."""
    if not math.isfinite(rate_cmd):
        raise InputError(_NAME, "rate_cmd", rate_cmd, t)
    if not math.isfinite(load):
        raise InputError(_NAME, "load_torque", load, t)


def _bad_state(new: list[float], t: float) -> ModelError:
    """The ModelError of a non-finite state at ``t``."""
    return ModelError(f"motor: non-finite state {np.array(new)!r} at t = {t:.6g} s")


def stepper(p: MotorParams, h: float) -> Advance:
    """The scalar step of the motor over ``h`` [s]: ``advance(t, x, u) -> (x(t+h), y(t+h))``.

    ``x`` and ``u`` are sequences of floats (as for :func:`step`); the result is two new lists,
    the state and the outputs of :func:`outputs` at ``t + h``. The one implementation of
    :func:`step` (a wrapper of it), with ``p``'s coefficients and the unsaturated regime's
    ``[Phi | Gamma]`` rows unpacked once. The unsaturated step is the arithmetic of
    :func:`_regime_step` on that regime with its exactly-zero terms left out (column 0 of Phi
    is ``e_0``, the constant column 0): the same bits, because the constant ``+0.0`` still
    ends each state row. A state whose start, middle or end leaves the voltage window takes
    :func:`_regime_step`.

    Raises
    ------
    InputError
        If an input is NaN or infinite.
    ModelError
        If the new state is not finite.
    """
    h = float(h)
    if p.model == "first_order":
        return _first_order_stepper(p, h)
    isfinite = math.isfinite
    full, half = discretised(p, h, UNSATURATED)
    (c00, c01, c02, c03, c04, c05, c06), (c10, c11, c12, c13, c14, c15, c16), \
        (c20, c21, c22, c23, c24, c25, c26), (c30, c31, c32, c33, c34, c35, c36) = full
    (m00, m01, m02, m03, m04, m05, m06), (m10, m11, m12, m13, m14, m15, m16), _, \
        (m30, m31, m32, m33, m34, m35, m36) = half
    structured = (c00 == 1.0 and m00 == 1.0 and c10 == c20 == c30 == m10 == m30 == 0.0
                  and all(v == 0.0 and math.copysign(1.0, v) > 0.0
                          for v in (c06, c16, c26, c36, m06, m16, m36)))
    limit = stop_coefficients(p)[0]
    kp, ki, ratio = p.speed_kp, p.speed_ki, p.gear_ratio
    kb, reserve, v_max = p.back_emf_constant, p.resistance * p.current_limit, p.voltage_limit
    neg_v_max = -v_max

    def advance(t: float, x: Sequence[float], u: Sequence[float]
                ) -> tuple[list[float], list[float]]:
        rate_cmd, load = u[0], u[1]
        total = rate_cmd + load
        if total - total != 0.0:  # NaN or inf (or an overflow): name the input if one is
            _bad_input(rate_cmd, load, t)
        x0, x1, x2, x3 = x
        if structured and -limit <= x0 <= limit:
            # the voltage window lo <= v* <= hi (regimes.voltage_at) at start, end, middle
            reference = ratio * rate_cmd
            v_star = kp * (reference - x1) + ki * x3
            emf = kb * x1
            if emf - reserve <= v_star <= emf + reserve and neg_v_max <= v_star <= v_max:
                speed = (c11 * x1 + c12 * x2 + c13 * x3 + c14 * rate_cmd + c15 * load + c16)
                integral = (c31 * x1 + c32 * x2 + c33 * x3 + c34 * rate_cmd + c35 * load + c36)
                voltage = kp * (reference - speed) + ki * integral
                emf = kb * speed
                if emf - reserve <= voltage <= emf + reserve and neg_v_max <= voltage <= v_max:
                    s = m11 * x1 + m12 * x2 + m13 * x3 + m14 * rate_cmd + m15 * load
                    v_star = kp * (reference - s) + ki * (m31 * x1 + m32 * x2 + m33 * x3
                                                          + m34 * rate_cmd + m35 * load)
                    emf = kb * s
                    if emf - reserve <= v_star <= emf + reserve \
                            and neg_v_max <= v_star <= v_max:
                        angle = (x0 + c01 * x1 + c02 * x2 + c03 * x3 + c04 * rate_cmd
                                 + c05 * load + c06)
                        current = (c21 * x1 + c22 * x2 + c23 * x3 + c24 * rate_cmd
                                   + c25 * load + c26)
                        total = angle + speed + current + integral
                        middle = x0 + m01 * x1 + m02 * x2 + m03 * x3 + m04 * rate_cmd \
                            + m05 * load
                        if total - total == 0.0 and -limit <= angle <= limit \
                                and -limit <= middle <= limit:  # finite, off the stops
                            return ([angle, speed, current, integral],
                                    [angle, speed / ratio, current, voltage])
        new = _regime_step(x0, x1, x2, x3, rate_cmd, load, p, h)
        if not isfinite(new[0] + new[1] + new[2] + new[3]):
            raise _bad_state(new, t + h)
        return new, _output_values(new[0], new[1], new[2], new[3], rate_cmd, load, p)

    return advance


def _first_order_stepper(p: MotorParams, h: float) -> Advance:
    """:func:`stepper` of the ``"first_order"`` model: the exact exponential solution."""
    isfinite = math.isfinite
    gain = p.gear_ratio * p.dc_gain
    tau, ratio = p.time_constant, p.gear_ratio
    decay = math.exp(-h / tau)

    def advance(t: float, x: Sequence[float], u: Sequence[float]
                ) -> tuple[list[float], list[float]]:
        rate_cmd, load = u[0], u[1]
        total = rate_cmd + load
        if total - total != 0.0:  # NaN or inf (or an overflow): name the input if one is
            _bad_input(rate_cmd, load, t)
        target = gain * rate_cmd
        speed0 = x[1]
        speed1 = target + (speed0 - target) * decay
        # integral of the speed over the step, divided by N, is the angle increment
        angle = x[0] + (target * h + (speed0 - target) * tau * (1.0 - decay)) / ratio
        new = [angle, speed1, 0.0, 0.0]
        if not isfinite(angle + speed1):
            raise _bad_state(new, t + h)
        return new, _output_values(angle, speed1, 0.0, 0.0, rate_cmd, load, p)

    return advance


#: ``stepper(p, h)`` of the last :func:`step` (the record by identity, as ``_DISCRETISED``).
_stepper = last_made(stepper)


def step(t: float, x: np.ndarray, u: np.ndarray, p: MotorParams, h: float) -> np.ndarray:
    """Advance the motor state from ``t`` to ``t + h`` with the inputs held.

    ``"first_order"``: exact exponential solution. ``"dc"``: the loop is piecewise affine
    (unsaturated; clipped at the current or the voltage bound). When the start, the middle and
    the end of the step are in the same regime, the
    step is the exact discretisation ``x(t+h) = Phi x + Gamma [u, 1]`` of that regime (matrix
    exponential cached per (p, h, regime)); when the regime changes within the step, classical
    RK4 with sub-steps of at most ``max_substep``. The array form of :func:`stepper`.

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
    new, _ = _stepper(p, h)(t, np.asarray(x, dtype=float).tolist(), [float(u[0]), float(u[1])])
    return np.array(new)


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
    stepper=stepper,
)
