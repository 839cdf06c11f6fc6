"""Controller block: precession-rate command from the measured roll and precession.

A sampled block (period ``sample_period``, 1 ms) with output ``rate_cmd`` [rad/s], the
precession-rate set point of the motor's speed loop. Modes (``mode``):

``lqr``
    Full-state feedback ``u = -K x``, ``x = [phi, phi', alpha]`` (eqs 4.23-4.27 derived with
    the physical sign, docs/ARCHITECTURE.md): ``A = [[0,1,0],[-C/I,-B/I,0],[0,0,0]]``,
    ``B = [0, -n L / I, 1]^T``. The thesis's experiment-5 gain ``[64.38, 8.89, 0.4082]`` is in
    its own convention (its printed B has +L); in ours it is ``[-64.38, -8.89, +0.4082]``.
    With ``lqr_from_design`` the gain is computed by :func:`lqr_design` (the one LQR design,
    :mod:`gyrostab.controller.design`) from the ``q_*``, ``r_rate`` and ``design_*`` fields
    instead of taken from ``k_*``.
``pvpi``
    Eq 4.16 realised with discrete states: ``e = K_P phi + K_V phi'``,
    ``r = K_T e + K_I int(e)``, ``alpha'_cmd = r - K_E alpha - K_EI int(alpha)``. With an ideal
    actuator its transfer function is ``alpha / phi = (K_V s + K_P)(K_T s + K_I) / s^2 *
    s^2 / (s^2 + K_E s + K_EI)``, which is eq 4.16 read as ``theta2/theta1`` (the printed
    left side ``theta2'/theta1`` has one s too many). Closing the loop with the ship
    ``I s^2 + B s + C`` and ``tau_gyro = -n L alpha'`` gives the characteristic polynomial
    ``(I s^2 + B s + C)(s^2 + K_E s + K_EI) + n L s (K_V s + K_P)(K_T s + K_I)``, i.e.
    ``a4 = I, a3 = I K_E + B + nL K_T K_V, a2 = I K_EI + B K_E + C + nL (K_T K_P + K_I K_V),
    a1 = B K_EI + C K_E + nL K_I K_P, a0 = C K_EI``; it is stable with the thesis gains
    (Table 5.4 and the Fig 6.1 set) on the Table 5.5 experimental ship at 1000-2000 rpm.
    Eq 4.17 as printed shifts the L terms down by one power of s (``a3`` without
    ``L K_T K_V``, ``a0 = C K_EI + L K_P K_I``) and is unstable with the same gains: see
    :func:`pvpi_characteristic_polynomial` and :func:`thesis_eq_4_17_polynomial`. (As a
    5-state system the realisation also has one eigenvalue at 0: equal and opposite offsets
    of the two integrators cancel in the command and are invisible in roll and precession.)
``body_state``
    Eq 2.39, ``alpha'_cmd = K_2 phi'`` (``k_body``); adds roll damping ``n L K_2`` (eq 2.40).
``precession_state``
    Eq 2.41, ``tau = -K_b alpha' - K_c alpha``, realised with a *virtual* gimbal whose rate is
    commanded: ``I_g w' = L phi' cos(alpha) - (B_g + K_b) w - (C_g + K_c) alpha`` (eq 2.42),
    ``alpha'_cmd = w``, with alpha the measured precession and w a controller state, so the
    stiff speed-mode drive makes the real gimbal behave like eq 2.42's torque-controlled one.
``passive``
    The same virtual gimbal with ``K_b = K_c = 0``: a free gimbal with passive damping
    ``B_g`` and stiffness ``C_g`` only.
``off``
    ``rate_cmd = 0``.

Common to all modes: nothing before ``enable_time``; the starter ramp (section 4.3) scales the
command by ``clip((t - enable_time) / ramp_time, 0, 1)``; integrators and the virtual gimbal
run from ``enable_time`` on (forward Euler at ``sample_period``; the virtual gimbal's rate uses
the exact ZOH solution of its first-order equation); each integral's contribution to the
command is clamped to ``+-integrator_limit`` (anti-windup); a command that would drive
``|alpha|`` beyond ``precession_limit`` is cut to 0 (braking); finally ``|rate_cmd| <=
rate_limit``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, cast

import numpy as np

from ..block import DiscreteBlock, Sample, column, last_made
from ..errors import InputError, ParameterError
from ..schema import BlockParams, param
from .design import (
    LQRDesign,
    LqrDesign,
    ShipPlant,
    lqr_design,
    lqr_gain,
    lqr_plant,
    pvpi_characteristic_polynomial,
    thesis_eq_4_17_polynomial,
)

__all__ = [
    "ControllerParams",
    "BLOCK",
    "MODES",
    "initial_state",
    "update",
    "sampler",
    "command_law",
    "command_over_runs",
    "outputs",
    "sample_period",
    "starter_gain",
    "ShipPlant",
    "lqr_plant",
    "lqr_design",
    "lqr_gain",
    "LQRDesign",
    "LqrDesign",
    "DESIGN_FIELDS",
    "design_plant",
    "lqr_design_from_params",
    "state_feedback_gain",
    "pvpi_characteristic_polynomial",
    "thesis_eq_4_17_polynomial",
]

_NAME = "controller"
MODES = ("lqr", "pvpi", "body_state", "precession_state", "passive", "off")


@dataclasses.dataclass(frozen=True)
class ControllerParams(BlockParams):
    """Parameters of the ``controller`` block (SI units, angles in rad).

    Attributes
    ----------
    mode : {"lqr", "pvpi", "body_state", "precession_state", "passive", "off"}
        Control law (see the module docstring).
    sample_period : float
        Sampling period [s] (1e-3).
    enable_time : float
        Time the controller starts [s] (40 in the thesis tests).
    ramp_time : float
        Starter ramp duration [s] (30); 0 = full gain at ``enable_time``.
    k_roll, k_roll_rate, k_precession : float
        LQR gain K in u = -K x [rad/s per rad, rad/s per rad/s, rad/s per rad]; thesis exp 5
        in our sign: -64.38, -8.89, +0.4082.
    lqr_from_design : bool
        Compute K with :func:`lqr_design` instead of using ``k_*``.
    q_roll, q_roll_rate, q_precession : float
        Diagonal of the LQR state weight Q (Table 6.4; exp 5: 5, 0.05, 0.0017).
    r_rate : float
        LQR input weight R (Table 6.4: 0.001).
    design_plant_from_ship : bool
        The design plant (the ``design_*`` fields) follows the ship's ``inertia``,
        ``damping``, ``stiffness`` and the gyro's L = ``spin_inertia`` ``target_spin_speed``
        and ``n_gyros`` wherever the system's parameters are assembled
        (:class:`gyrostab.parameters.SystemParams`: thesis cases, overrides, sweeps, the SSP's
        parameter sets). Setting a ``design_*`` field on purpose (``replace`` or an override)
        turns it off for that record; the record alone (one block, one FMU) keeps its values.
    design_inertia, design_damping, design_stiffness : float
        Design ship I44 [kg.m2], B44 [N.m.s/rad], C44 [N.m/rad] (Table 5.5 experimental:
        1.82, 1.41, 48.85, the identified rig).
    design_angular_momentum : float
        Design L = J_spin Omega [N.m.s] (1000 rpm: 0.01834 * 104.72 = 1.9205). Also the L of
        the virtual gimbal (``precession_state``, ``passive``).
    design_n_gyros : int
        Design number of gyros n.
    kp, kv, kt, ki, ke, kei : float
        PV-PI gains K_P [1], K_V [s], K_T [1/s], K_I [1/s2], K_E [1/s], K_EI [1/s2] (eq 4.16;
        Fig 6.1: 9, 1, 5, 15, 0.1, 1; Table 5.4: 9, 1, 7, 15, 0.01, 1).
    k_body : float
        Body-state gain K_2 [1] (eq 2.39).
    precession_damping_gain, precession_stiffness_gain : float
        K_b [N.m.s/rad], K_c [N.m/rad] of precession-state control (eq 2.41).
    gimbal_inertia, gimbal_damping, gimbal_stiffness : float
        Virtual gimbal I_g [kg.m2], B_g [N.m.s/rad], C_g [N.m/rad] (eq 2.42; the rig's
        I_g = 0.07725, see the motor's ``enclosure_inertia``).
    rate_limit : float
        Largest |rate_cmd| [rad/s].
    precession_limit : float
        Braking angle [rad]: commands pushing |alpha| further are cut.
    integrator_limit : float
        Largest contribution of each integrator to the command [rad/s].
    """

    block = _NAME

    mode: str = param("", "control law", kind="string", choices=MODES)
    sample_period: float = param("s", "sampling period", minimum=0.0, exclusive_minimum=True)
    enable_time: float = param("s", "controller start time", minimum=0.0)
    ramp_time: float = param("s", "starter ramp duration (section 4.3)", minimum=0.0)
    k_roll: float = param("1/s", "LQR gain on roll, u = -K x (eq 4.27)")
    k_roll_rate: float = param("", "LQR gain on roll rate, u = -K x (eq 4.27)")
    k_precession: float = param("1/s", "LQR gain on precession, u = -K x (eq 4.27)")
    lqr_from_design: bool = param("", "compute the LQR gain from Q, R and the design plant",
                                  kind="boolean")
    q_roll: float = param("", "LQR weight Q11 on roll (Table 6.4)", minimum=0.0)
    q_roll_rate: float = param("", "LQR weight Q22 on roll rate (Table 6.4)", minimum=0.0)
    q_precession: float = param("", "LQR weight Q33 on precession (Table 6.4)", minimum=0.0)
    r_rate: float = param("", "LQR weight R on the precession rate (Table 6.4)", minimum=0.0,
                          exclusive_minimum=True)
    design_inertia: float = param("kg.m2", "design ship inertia I44 (Table 5.5)", minimum=0.0,
                                  exclusive_minimum=True)
    design_damping: float = param("N.m.s/rad", "design ship damping B44 (Table 5.5)",
                                  minimum=0.0)
    design_stiffness: float = param("N.m/rad", "design ship stiffness C44 (Table 5.5)",
                                    minimum=0.0)
    design_angular_momentum: float = param(
        "N.m.s", "design angular momentum s L along the gimbal's z axis (eq 4.14; s = "
        "gyro.spin_direction)")
    design_n_gyros: int = param("", "design number of gyros n", kind="integer", minimum=1)
    design_plant_from_ship: bool = param(
        "", "the design plant follows the ship's and the gyro's parameters when the system's "
        "parameters are assembled", kind="boolean")
    kp: float = param("", "PV-PI K_P on roll (eq 4.16)")
    kv: float = param("s", "PV-PI K_V on roll rate (eq 4.16)")
    kt: float = param("1/s", "PV-PI K_T proportional on e (eq 4.16)")
    ki: float = param("1/s2", "PV-PI K_I integral on e (eq 4.16)")
    ke: float = param("1/s", "PV-PI K_E on precession (eq 4.16)")
    kei: float = param("1/s2", "PV-PI K_EI on the precession integral (eq 4.16)")
    k_body: float = param("", "body-state gain K_2 (eq 2.39)")
    precession_damping_gain: float = param("N.m.s/rad", "precession-state K_b (eq 2.41)")
    precession_stiffness_gain: float = param("N.m/rad", "precession-state K_c (eq 2.41)")
    gimbal_inertia: float = param("kg.m2", "virtual gimbal inertia I_g (eq 2.42)",
                                  minimum=0.0, exclusive_minimum=True)
    gimbal_damping: float = param("N.m.s/rad", "virtual gimbal damping B_g (eq 2.42)",
                                  minimum=0.0)
    gimbal_stiffness: float = param("N.m/rad", "virtual gimbal stiffness C_g (eq 2.42)",
                                    minimum=0.0)
    rate_limit: float = param("rad/s", "largest |rate_cmd|", minimum=0.0,
                              exclusive_minimum=True)
    precession_limit: float = param("rad", "braking angle for the precession", minimum=0.0,
                                    exclusive_minimum=True)
    integrator_limit: float = param("rad/s", "largest integrator contribution (anti-windup)",
                                    minimum=0.0)

    def following(self, ship: Any, gyro: Any) -> ControllerParams:
        """This record with its design plant taken from ``ship`` and ``gyro`` when
        ``design_plant_from_ship`` (the record itself when off or already equal).

        The plant is I44 = ``ship.inertia``, B44 = ``ship.damping``, C44 = ``ship.stiffness``,
        s L = ``gyro.spin_direction * gyro.spin_inertia * gyro.target_spin_speed`` (the spin
        speed after spin-up; an LQR designed on it flips its roll gains with the spin, as the
        mirrored precession requires) and n = ``gyro.n_gyros``;
        :class:`gyrostab.parameters.SystemParams` calls this whenever a system's parameters
        are assembled.
        """
        if not self.design_plant_from_ship:
            return self
        values = {
            "design_inertia": float(ship.inertia),
            "design_damping": float(ship.damping),
            "design_stiffness": float(ship.stiffness),
            "design_angular_momentum": float(gyro.spin_direction) * (
                float(gyro.spin_inertia) * float(gyro.target_spin_speed)),
            "design_n_gyros": int(gyro.n_gyros),
        }
        if all(getattr(self, k) == v for k, v in values.items()):
            return self
        return self.replace(design_plant_from_ship=True, **values)

    def replace(self, **changes: object) -> ControllerParams:
        """Copy with some fields changed; changing a ``design_*`` field without saying
        ``design_plant_from_ship`` sets the design plant on purpose (the flag turns off)."""
        if "design_plant_from_ship" not in changes and not DESIGN_FIELDS.isdisjoint(changes):
            changes["design_plant_from_ship"] = False
        return cast(ControllerParams, super().replace(**changes))

    def _check(self) -> None:
        if self.mode == "lqr" and self.lqr_from_design:
            try:
                design = lqr_design_from_params(self)
            except Exception as exc:  # control raises several types for unsolvable AREs
                raise ParameterError(
                    self.block, "q_roll", self.q_roll,
                    f"LQR design failed for this Q, R and design plant ({exc})",
                ) from None
            if not np.all(design.closed_loop_poles.real < 0.0):
                # e.g. an undamped ship with L = 0: uncontrollable imaginary-axis poles
                raise ParameterError(
                    self.block, "q_roll", self.q_roll,
                    "LQR design is not stabilising for this design plant "
                    f"(closed-loop poles {design.closed_loop_poles})",
                )
        if self.mode in ("precession_state", "passive"):
            damping = self.gimbal_damping + (
                self.precession_damping_gain if self.mode == "precession_state" else 0.0
            )
            if damping < 0.0:
                raise ParameterError(
                    self.block, "precession_damping_gain", self.precession_damping_gain,
                    "gimbal_damping + precession_damping_gain must be >= 0",
                )


STATE_NAMES = ("rate_cmd", "error_integral", "precession_integral", "virtual_precession_rate")
INPUT_NAMES = ("roll_meas", "roll_rate_meas", "precession_meas")
OUTPUT_NAMES = ("rate_cmd",)


#: The fields of the controller's design plant (:func:`design_plant`).
DESIGN_FIELDS = frozenset(("design_inertia", "design_damping", "design_stiffness",
                           "design_angular_momentum", "design_n_gyros"))


def design_plant(p: ControllerParams) -> ShipPlant:
    """The controller's design plant: its ``design_*`` fields as a :class:`ShipPlant`."""
    return ShipPlant(p.design_inertia, p.design_damping, p.design_stiffness,
                     p.design_angular_momentum, p.design_n_gyros)


def lqr_design_from_params(p: ControllerParams) -> LQRDesign:
    """:func:`lqr_design` with the ``q_*`` and ``r_rate`` fields of ``p`` on its
    :func:`design_plant`."""
    return lqr_design((p.q_roll, p.q_roll_rate, p.q_precession), p.r_rate, design_plant(p))


def _designed_gain(p: ControllerParams) -> tuple[float, float, float]:
    k = lqr_design_from_params(p).gain
    return float(k[0]), float(k[1]), float(k[2])


#: The designed gains of the last 32 records (a batch designs one per run, once).
_gain_of = last_made(_designed_gain, size=32)


def state_feedback_gain(p: ControllerParams) -> tuple[float, float, float]:
    """The LQR gain the block uses: designed (``lqr_from_design``, remembered per record) or
    ``k_*``."""
    if not p.lqr_from_design:
        return p.k_roll, p.k_roll_rate, p.k_precession
    return _gain_of(p)


def starter_gain(t: float, p: ControllerParams) -> float:
    """Starter ramp ``clip((t - enable_time) / ramp_time, 0, 1)`` (0 before enable)."""
    if t < p.enable_time:
        return 0.0
    if p.ramp_time <= 0.0:
        return 1.0
    g = (t - p.enable_time) / p.ramp_time
    return 1.0 if g > 1.0 else g


def sample_period(p: ControllerParams) -> float:
    """Sampling period [s]."""
    return p.sample_period


def initial_state(p: ControllerParams) -> np.ndarray:
    """``[rate_cmd, error_integral, precession_integral, virtual_precession_rate]`` = 0."""
    return np.zeros(4)


def update(t: float, x: np.ndarray, u: np.ndarray, p: ControllerParams,
           rng: np.random.Generator | None = None) -> np.ndarray:
    """One controller sample: the array form of :func:`sampler` (same arithmetic, errors).

    Parameters
    ----------
    t : float
        Sample time [s].
    x : ndarray, shape (4,)
        ``[rate_cmd [rad/s], error_integral (int e dt), precession_integral [rad.s],
        virtual_precession_rate [rad/s]]``.
    u : ndarray, shape (3,)
        ``[roll_meas [rad], roll_rate_meas [rad/s], precession_meas [rad]]`` at ``t``.
    p : ControllerParams
    rng : numpy.random.Generator, optional
        Unused (the controller is deterministic).

    Returns
    -------
    ndarray, shape (4,)
        New state; ``x[0]`` is the command held until the next sample.

    Raises
    ------
    InputError
        If an input is NaN or infinite.
    """
    x_next, _ = _sampler(p)(t, [float(x[0]), float(x[1]), float(x[2]), float(x[3])],
                            [float(u[0]), float(u[1]), float(u[2])], rng)
    return np.array(x_next)


def sampler(p: ControllerParams) -> Sample:
    """The scalar sample of ``p`` (the :class:`~gyrostab.block.DiscreteBlock` ``sampler``).

    ``sample(t, x, [roll_meas, roll_rate_meas, precession_meas], rng)`` returns
    ``(x_next, [rate_cmd])``: :func:`command_law` of ``p`` on the inputs checked to be
    finite; ``rng`` is unused. The one implementation of :func:`update`.

    Raises
    ------
    InputError
        If an input is NaN or infinite.
    """
    law = command_law(p)

    def sample(t: float, x: Sequence[float], u: Sequence[float],
               rng: object = None) -> tuple[list[float], list[float]]:
        roll, roll_rate, precession = u
        total = roll + roll_rate + precession
        if total - total != 0.0:  # NaN or inf: one test per sample
            for name, value in zip(INPUT_NAMES, u, strict=True):
                if not math.isfinite(value):
                    raise InputError(_NAME, name, value, t)
        x_next = law(t, roll, roll_rate, precession, x[1], x[2], x[3])
        return x_next, [x_next[0]]

    return sample


#: Signature of the function :func:`command_law` returns.
CommandLaw = Callable[[float, float, float, float, float, float, float], list[float]]

@last_made  # the law of the last record (by identity: one record per run)
def command_law(p: ControllerParams) -> CommandLaw:
    """The sample function of ``p``: the control law of ``p.mode`` on floats.

    ``law(t, roll, roll_rate, precession, error_integral, precession_integral,
    virtual_rate)`` takes the sample time [s], the measured roll [rad], roll rate [rad/s]
    and precession [rad] and the states after the previous sample, and returns the new
    state as a new list ``[rate_cmd [rad/s], error_integral, precession_integral [rad.s],
    virtual_precession_rate [rad/s]]``. The one implementation, used by :func:`update` and
    the fast reference; inputs are not checked here.
    """
    dt, mode = p.sample_period, p.mode
    enable, ramp = p.enable_time, p.ramp_time
    limit, rate_limit = p.precession_limit, p.rate_limit
    k1, k2, k3 = state_feedback_gain(p) if mode == "lqr" else (0.0, 0.0, 0.0)
    kp, kv, kt, ki, ke, kei, k_body = p.kp, p.kv, p.kt, p.ki, p.ke, p.kei, p.k_body
    # anti-windup: |gain * integral| <= integrator_limit (no bound for a zero gain)
    e_bound = p.integrator_limit / abs(ki) if ki != 0.0 else math.inf
    a_bound = p.integrator_limit / abs(kei) if kei != 0.0 else math.inf
    # virtual gimbal of eq 2.42 (precession_state / passive)
    damping, stiffness, momentum, inertia, decay = _virtual_gimbal(p)
    cos = math.cos

    def law(t: float, roll: float, roll_rate: float, precession: float,
            error_integral: float, precession_integral: float,
            virtual_rate: float) -> list[float]:
        if mode == "off" or t < enable:
            return [0.0, error_integral, precession_integral, virtual_rate]
        if ramp <= 0.0:  # starter_gain
            gain = 1.0
        else:
            gain = (t - enable) / ramp
            if gain > 1.0:
                gain = 1.0
        if mode == "lqr":
            command = -(k1 * roll + k2 * roll_rate + k3 * precession)
        elif mode == "pvpi":
            error = kp * roll + kv * roll_rate
            command = kt * error + ki * error_integral - ke * precession - kei * precession_integral
            error_integral += dt * error
            if error_integral > e_bound:
                error_integral = e_bound
            elif error_integral < -e_bound:
                error_integral = -e_bound
            precession_integral += dt * precession
            if precession_integral > a_bound:
                precession_integral = a_bound
            elif precession_integral < -a_bound:
                precession_integral = -a_bound
        elif mode == "body_state":
            command = k_body * roll_rate
        else:  # precession_state / passive: virtual gimbal, eq 2.42
            forcing = momentum * roll_rate * cos(precession) - stiffness * precession
            if damping > 0.0:
                virtual_rate = virtual_rate * decay + (forcing / damping) * (1.0 - decay)
            else:
                virtual_rate += dt * forcing / inertia
            command = virtual_rate
        command *= gain
        if (precession >= limit and command > 0.0) or (precession <= -limit and command < 0.0):
            command = 0.0
        if command > rate_limit:
            command = rate_limit
        elif command < -rate_limit:
            command = -rate_limit
        return [command, error_integral, precession_integral, virtual_rate]

    return law


#: Signature of the function :func:`command_over_runs` returns (arrays of shape (runs,)).
CommandOverRuns = Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


def command_over_runs(runs: Sequence[ControllerParams]) -> CommandOverRuns:
    """:func:`command_law` over a batch of runs, every mode, on arrays of shape (runs,).

    ``law(t, roll, roll_rate, precession, error_integral, precession_integral,
    virtual_rate)`` with one sample time ``t`` [s] for all runs and the other arguments arrays
    (runs,) returns ``(rate_cmd, error_integral, precession_integral, virtual_rate)``: for
    each run the arithmetic of :func:`command_law` of its record in the same order (equal bit
    for bit, tests/unit/test_over_runs.py). A run that is off (``mode = "off"`` or before
    its ``enable_time``) commands 0 and keeps its states.
    """
    modes = [p.mode for p in runs]
    present = set(modes)
    dt = column([p.sample_period for p in runs])
    enable = column([p.enable_time for p in runs])
    ramp = column([p.ramp_time for p in runs])
    limit = column([p.precession_limit for p in runs])
    neg_limit = column([-p.precession_limit for p in runs])
    rate_limit = column([p.rate_limit for p in runs])
    neg_rate_limit = column([-p.rate_limit for p in runs])
    gains = [state_feedback_gain(p) if p.mode == "lqr" else (0.0, 0.0, 0.0) for p in runs]
    k1, k2, k3 = (column([g[i] for g in gains]) for i in range(3))
    kp, kv, kt, ki, ke, kei, k_body = (column([getattr(p, name) for p in runs])
                                       for name in ("kp", "kv", "kt", "ki", "ke", "kei",
                                                    "k_body"))
    bounds = [(p.integrator_limit / abs(p.ki) if p.ki != 0.0 else math.inf,
               p.integrator_limit / abs(p.kei) if p.kei != 0.0 else math.inf) for p in runs]
    e_bound, a_bound = column([b[0] for b in bounds]), column([b[1] for b in bounds])
    neg_e_bound, neg_a_bound = column([-b[0] for b in bounds]), column([-b[1] for b in bounds])
    gimbal = [_virtual_gimbal(p) for p in runs]
    v_damping, v_stiffness, v_momentum, v_inertia, v_decay = (
        column([g[i] for g in gimbal]) for i in range(5))
    v_damped = np.array([g[0] > 0.0 for g in gimbal])
    v_divisor = column([g[0] if g[0] > 0.0 else 1.0 for g in gimbal])
    masks = {mode: np.array([m == mode for m in modes]) for mode in present}
    virtual = np.array([m in ("precession_state", "passive") for m in modes])
    any_virtual = bool(virtual.any())
    off = masks.get("off")
    single = next(iter(present)) if len(present) == 1 else None
    enable_first, enable_last = float(np.min(enable)), float(np.max(enable))
    ramps = bool(np.any(np.asarray(ramp) > 0.0))
    shared_ramp = isinstance(enable, float) and isinstance(ramp, float)
    ramp_safe = np.where(np.asarray(ramp) > 0.0, ramp, 1.0)
    # from here on every run's starter gain is exactly 1 (margin for the rounding of t - enable)
    ramp_end = float(np.max(np.asarray(enable) + np.asarray(ramp)))
    ramp_end += 1e-9 * (1.0 + ramp_end)

    def law(t: float, roll: np.ndarray, roll_rate: np.ndarray, precession: np.ndarray,
            error_integral: np.ndarray, precession_integral: np.ndarray,
            virtual_rate: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if single == "off" or t < enable_first:
            return (np.zeros(np.shape(roll)), error_integral, precession_integral,
                    virtual_rate)
        active: np.ndarray | None = None  # None: every run active
        if t < enable_last or off is not None:
            active = t >= np.asarray(enable)
            if off is not None:
                active = active & ~off
        command: np.ndarray
        if single == "lqr":
            command = -(k1 * roll + k2 * roll_rate + k3 * precession)
        else:
            command = np.zeros(np.shape(roll))
            if "lqr" in masks:
                command = np.where(masks["lqr"], -(k1 * roll + k2 * roll_rate
                                                   + k3 * precession), command)
        if "pvpi" in masks:
            error = kp * roll + kv * roll_rate
            pvpi = kt * error + ki * error_integral - ke * precession - kei * precession_integral
            new_error = np.minimum(np.maximum(error_integral + dt * error, neg_e_bound),
                                   e_bound)
            new_prec = np.minimum(np.maximum(precession_integral + dt * precession,
                                             neg_a_bound), a_bound)
            update = masks["pvpi"] if active is None else masks["pvpi"] & active
            error_integral = np.where(update, new_error, error_integral)
            precession_integral = np.where(update, new_prec, precession_integral)
            command = pvpi if single == "pvpi" else np.where(masks["pvpi"], pvpi, command)
        if "body_state" in masks:
            command = np.where(masks["body_state"], k_body * roll_rate, command)
        if any_virtual:
            forcing = v_momentum * roll_rate * np.cos(precession) - v_stiffness * precession
            new_rate = np.where(v_damped,
                                virtual_rate * v_decay + (forcing / v_divisor) * (1.0 - v_decay),
                                virtual_rate + dt * forcing / v_inertia)
            update = virtual if active is None else virtual & active
            virtual_rate = np.where(update, new_rate, virtual_rate)
            command = np.where(virtual, new_rate, command)
        if ramps and t < ramp_end:  # starter_gain: (t - enable) / ramp, at most 1
            if shared_ramp:
                gain = (t - enable) / ramp
                command = command * (1.0 if gain > 1.0 else gain)
            else:
                command = command * np.where(np.asarray(ramp) > 0.0,
                                             np.minimum((t - enable) / ramp_safe, 1.0), 1.0)
        above, below = precession >= limit, precession <= neg_limit
        if (above | below).any():  # braking: a command driving |alpha| further is cut to 0
            cut = (above & (command > 0.0)) | (below & (command < 0.0))
            command = np.where(cut, 0.0, command)
        command = np.minimum(np.maximum(command, neg_rate_limit), rate_limit)
        if active is not None:
            command = np.where(active, command, 0.0)
        return command, error_integral, precession_integral, virtual_rate

    return law


def _virtual_gimbal(p: ControllerParams) -> tuple[float, float, float, float, float]:
    """``(damping, stiffness, momentum, inertia, decay)`` of eq 2.42's virtual gimbal of p."""
    if p.mode == "precession_state":
        damping = p.gimbal_damping + p.precession_damping_gain
        stiffness = p.gimbal_stiffness + p.precession_stiffness_gain
    else:
        damping = p.gimbal_damping
        stiffness = p.gimbal_stiffness
    inertia = p.gimbal_inertia
    decay = math.exp(-damping * p.sample_period / inertia) if damping > 0.0 else 0.0
    return damping, stiffness, p.design_angular_momentum, inertia, decay


def outputs(t: float, x: np.ndarray, p: ControllerParams) -> np.ndarray:
    """``[rate_cmd]`` [rad/s] (held state)."""
    return np.array([float(x[0])])


_sampler = last_made(sampler)

BLOCK = DiscreteBlock(
    name=_NAME,
    params=ControllerParams,
    state_names=STATE_NAMES,
    input_names=INPUT_NAMES,
    output_names=OUTPUT_NAMES,
    initial_state=initial_state,
    update=update,
    outputs=outputs,
    sample_period=sample_period,
    sampler=sampler,
)
