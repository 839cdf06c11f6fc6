"""Parameters of the precession motor block and the design quantities derived from them.

:class:`MotorParams` (Table 4.1 values where they exist), the signal names, and the
functions of the parameters alone: effective inertia at the motor shaft, largest output
torque, speed-PI gains for a given closed-loop time constant and the datasheet transfer
function (eq 4.7). The model itself is described in :mod:`gyrostab.motor`.
"""

from __future__ import annotations

import dataclasses
import math

from ..schema import BlockParams, param

__all__ = [
    "MotorParams",
    "MODELS",
    "STATE_NAMES",
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "effective_inertia",
    "output_inertia",
    "stop_coefficients",
    "stop_torque",
    "STOP_DAMPING_RAMP",
    "STOP_STEP_LIMIT",
    "max_output_torque",
    "speed_pi_gains",
    "transfer_function",
]


_NAME = "motor"
MODELS = ("dc", "first_order")


@dataclasses.dataclass(frozen=True)
class MotorParams(BlockParams):
    """Parameters of the ``motor`` block (SI units; Table 4.1 values where they exist).

    Attributes
    ----------
    model : {"dc", "first_order"}
        Electro-mechanical DC model with speed PI, or the identified first-order actuator.
    resistance : float
        Terminal resistance R_m [ohm] (Table 4.1: 0.196).
    inductance : float
        Terminal inductance L_m [H] (Table 4.1: 3.44e-5).
    rotor_inertia : float
        Rotor inertia J_m [kg.m2] (Table 4.1: 33.9e-7).
    gearbox_inertia : float
        Gearbox inertia at the motor shaft J_g [kg.m2] (Table 4.1: 0.7e-7).
    back_emf_constant : float
        K_b [V.s/rad] (Table 4.1: 0.0135).
    torque_constant : float
        K_m = K_t [N.m/A] (Table 4.1: 0.0103).
    viscous_friction : float
        b [N.m.s/rad] at the motor shaft (eq 4.4). 0: with b = 0 the datasheet values give
        eq 4.8's coefficients (after the J L correction, see :func:`transfer_function`).
    gear_ratio : float
        N (Table 4.1: 159).
    gear_efficiency : float
        eta in (0, 1] (GP 32 C, 4 stages: about 0.6, maxon catalogue, unverified).
    enclosure_inertia : float
        I_p: gimbal inertia about the precession axis at the output shaft [kg.m2]; from
        Table 3.1 the enclosure's J2_22 = 0.06548 plus the flywheel's transverse
        J3_22 = 0.01177, i.e. 0.07725 (axis 2 of every Table 3.1 tensor is the precession
        axis: docs/gyro-dynamics.md "The rig's inertia table").
    speed_kp : float
        ESCON speed-PI proportional gain on motor-shaft speed [V.s/rad]. See
        :func:`speed_pi_gains`: 0.01252 gives a 13 ms closed-loop time constant.
    speed_ki : float
        ESCON speed-PI integral gain [V/rad] (1.04 with the above).
    voltage_limit : float
        Supply voltage limit V_max [V] (the ESCON 50/5 allows up to 50; suggested 24).
    current_limit : float
        Current limit I_max [A] (ESCON 50/5: 5 A continuous).
    time_constant : float
        First-order model time constant [s] (Table 5.2: 0.013).
    dc_gain : float
        First-order model DC gain (Table 5.2: 1/1.005).
    initial_precession : float
        Gimbal angle alpha at t = 0 [rad].
    max_substep : float
        Largest RK4 sub-step [s] used while a limit is active (suggested 5e-5: 0.27 of the
        electrical time constant).
    end_stops : bool
        Precession end stops at ``+-stop_angle`` (false: a free gimbal).
    stop_angle : float
        End-stop angle [rad]: contact begins at ``|alpha| = stop_angle`` (the rig: 70 deg).
    stop_frequency : float
        Natural frequency [rad/s] of the gimbal on an end stop: the contact stiffness is
        ``output_inertia * stop_frequency**2`` (:func:`stop_coefficients`; 5.2e5 N.m/rad on
        the rig's 0.130 kg.m2). Suggested 2000: an impact at the 5 rad/s rate limit goes
        0.07 deg into the stop, the full motor torque 5e-4 deg. ``stop_frequency *
        max_substep`` must stay <= 0.5 (RK4 resolves the contact).
    stop_damping_ratio : float
        Damping ratio of the gimbal on an end stop (suggested 0.7; the damping fades in over
        :data:`STOP_DAMPING_RAMP` of penetration).
    """

    block = _NAME

    model: str = param("", "actuator model: dc (eqs 4.3-4.4) or first_order (Table 5.2)",
                       kind="string", choices=MODELS)
    resistance: float = param("Ohm", "terminal resistance R_m (Table 4.1)", minimum=0.0,
                              exclusive_minimum=True)
    inductance: float = param("H", "terminal inductance L_m (Table 4.1)", minimum=0.0,
                              exclusive_minimum=True)
    rotor_inertia: float = param("kg.m2", "rotor inertia J_m (Table 4.1)", minimum=0.0,
                                 exclusive_minimum=True)
    gearbox_inertia: float = param("kg.m2", "gearbox inertia at the motor shaft (Table 4.1)",
                                   minimum=0.0)
    back_emf_constant: float = param("V.s/rad", "back-emf constant K_b (eq 4.3)", minimum=0.0,
                                     exclusive_minimum=True)
    torque_constant: float = param("N.m/A", "torque constant K_m (eq 4.4)", minimum=0.0,
                                   exclusive_minimum=True)
    viscous_friction: float = param("N.m.s/rad", "viscous friction b at the motor shaft (eq 4.4)",
                                    minimum=0.0)
    gear_ratio: float = param("", "gear ratio N (GP 32 C 159:1)", minimum=0.0,
                              exclusive_minimum=True)
    gear_efficiency: float = param("", "gearbox efficiency eta", minimum=0.0,
                                   exclusive_minimum=True, maximum=1.0)
    enclosure_inertia: float = param(
        "kg.m2", "gimbal inertia I_p about the precession axis (Table 3.1 J2_22 + J3_22)",
        minimum=0.0)
    speed_kp: float = param("V.s/rad", "ESCON speed PI proportional gain (motor shaft)",
                            minimum=0.0)
    speed_ki: float = param("V/rad", "ESCON speed PI integral gain (motor shaft)", minimum=0.0)
    voltage_limit: float = param("V", "supply voltage limit V_max", minimum=0.0,
                                 exclusive_minimum=True)
    current_limit: float = param("A", "current limit I_max (ESCON 50/5: 5 A)", minimum=0.0,
                                 exclusive_minimum=True)
    time_constant: float = param("s", "first-order actuator time constant (Table 5.2)",
                                 minimum=0.0, exclusive_minimum=True)
    dc_gain: float = param("", "first-order actuator DC gain (Table 5.2: 1/1.005)",
                           minimum=0.0, exclusive_minimum=True)
    initial_precession: float = param("rad", "gimbal angle alpha at t = 0",
                                      minimum=-0.5 * math.pi, maximum=0.5 * math.pi)
    max_substep: float = param("s", "largest RK4 sub-step while a limit is active",
                               minimum=0.0, exclusive_minimum=True)
    end_stops: bool = param("", "precession end stops at +-stop_angle (false: a free gimbal)",
                            kind="boolean")
    stop_angle: float = param("rad", "end-stop angle: contact begins at |alpha| = stop_angle",
                              minimum=0.0, exclusive_minimum=True, maximum=math.pi)
    stop_frequency: float = param(
        "rad/s", "natural frequency of the gimbal on an end stop (contact stiffness = output "
        "inertia x frequency^2)", minimum=0.0, exclusive_minimum=True)
    stop_damping_ratio: float = param("", "damping ratio of the gimbal on an end stop",
                                      minimum=0.0)

    def _check(self) -> None:
        if self.end_stops and self.stop_frequency * self.max_substep > STOP_STEP_LIMIT:
            raise self._fail("stop_frequency", self.stop_frequency,
                             f"stop_frequency * max_substep must be <= {STOP_STEP_LIMIT} (the "
                             "RK4 sub-steps resolve the contact)")


#: Largest ``stop_frequency * max_substep`` (RK4's one-step error on the contact mode is
#: then below 3e-3 relative).
STOP_STEP_LIMIT = 0.5
#: Penetration [rad] over which the end-stop damping fades in (1e-4 rad = 0.006 deg, a tenth
#: of the penetration of a 5 rad/s impact at the suggested frequency): the contact torque is
#: a continuous function of the state, zero at first contact whatever the impact speed.
STOP_DAMPING_RAMP = 1e-4

STATE_NAMES = ("precession", "motor_speed", "current", "speed_integral")
INPUT_NAMES = ("rate_cmd", "load_torque")
OUTPUT_NAMES = ("precession", "precession_rate", "current", "voltage")


def effective_inertia(p: MotorParams) -> float:
    """Inertia at the motor shaft J_eff = J_m + J_g + I_p / (N^2 eta) [kg.m2]."""
    return (
        p.rotor_inertia
        + p.gearbox_inertia
        + p.enclosure_inertia / (p.gear_ratio * p.gear_ratio * p.gear_efficiency)
    )


def output_inertia(p: MotorParams) -> float:
    """Inertia of the drive at the gimbal (output shaft), ``J_eff N^2 eta`` [kg.m2]."""
    return effective_inertia(p) * p.gear_ratio * p.gear_ratio * p.gear_efficiency


def stop_coefficients(p: MotorParams) -> tuple[float, float, float]:
    """``(stop angle [rad], stiffness [N.m/rad], damping [N.m.s/rad])`` of the end stops:
    ``k = J_out w_s^2``, ``c = 2 zeta_s J_out w_s`` (:func:`output_inertia`); the angle is
    ``inf`` without end stops."""
    if not p.end_stops:
        return math.inf, 0.0, 0.0
    j_out = output_inertia(p)
    w = p.stop_frequency
    return p.stop_angle, j_out * w * w, 2.0 * p.stop_damping_ratio * j_out * w


def stop_torque(precession: float, precession_rate: float, p: MotorParams) -> float:
    """Torque of the end stops on the gimbal [N.m] (0 inside the free range).

    A one-sided spring-damper beyond ``|alpha| = stop_angle`` (:func:`stop_coefficients`):
    with penetration ``delta = |alpha| - stop_angle > 0`` and ``delta' = sign(alpha) alpha'``
    the contact force is ``F = max(0, k delta + c min(1, delta / STOP_DAMPING_RAMP) delta')``
    and the torque ``-sign(alpha) F``. It only pushes back and is continuous in the state.
    """
    angle, stiffness, damping = stop_coefficients(p)
    penetration = abs(precession) - angle
    if penetration <= 0.0:
        return 0.0
    side = 1.0 if precession > 0.0 else -1.0
    fade = penetration / STOP_DAMPING_RAMP
    if fade > 1.0:
        fade = 1.0
    force = stiffness * penetration + damping * fade * side * precession_rate
    if force <= 0.0:
        return 0.0
    return -side * force


def max_output_torque(p: MotorParams) -> float:
    """Largest steady torque the drive puts on the gimbal, N eta K_t I_max [N.m]."""
    return p.gear_ratio * p.gear_efficiency * p.torque_constant * p.current_limit


def speed_pi_gains(p: MotorParams, time_constant: float) -> tuple[float, float]:
    """Speed-PI gains giving a first-order speed loop with the given time constant.

    With the inductance neglected the plant is ``omega / v = K_t / (J_eff R s + D)``,
    ``D = b R + K_t K_b``. The PI zero cancels the mechanical pole (``k_i / k_p =
    D / (J_eff R)``), so the loop is ``k_p K_t / (J_eff R s)`` and the closed loop is
    ``1 / (tau s + 1)`` with ``tau = J_eff R / (k_p K_t)``.

    Parameters
    ----------
    p : MotorParams
        Motor data (the PI gains in it are ignored).
    time_constant : float
        Desired closed-loop time constant tau [s] (Table 5.2 identifies 0.013).

    Returns
    -------
    (float, float)
        ``(speed_kp [V.s/rad], speed_ki [V/rad])``.
    """
    j_eff = effective_inertia(p)
    damping = p.viscous_friction * p.resistance + p.torque_constant * p.back_emf_constant
    kp = j_eff * p.resistance / (p.torque_constant * time_constant)
    ki = damping / (p.torque_constant * time_constant)
    return kp, ki


def transfer_function(p: MotorParams, include_load: bool = False):
    """Motor speed over voltage, eq 4.7, rebuilt from the datasheet values.

    ``G(s) = K_m / (J L s^2 + (J R + b L) s + (b R + K_m K_b))`` with ``J = J_m + J_g``
    (Table 4.1 lists both; ``include_load`` adds the reflected gimbal inertia).

    With Table 4.1 the coefficients are ``J L = 1.190e-10`` (eq 4.8 prints 1.19e-9, a factor
    10 error, physics.md section 7: with 1.19e-9 the poles would be complex,
    -285 +- 189j), ``J R = 6.78e-7`` and ``K_m K_b = 1.39e-4``: real poles at about -212.9
    and -5485 rad/s, corner about 200 rad/s (thesis Fig 4.4) and DC gain 74.1 rad/s/V.

    Parameters
    ----------
    p : MotorParams
    include_load : bool
        Use ``J_eff`` (with the gimbal) instead of ``J_m + J_g``.

    Returns
    -------
    control.TransferFunction
        ``omega(s) / v(s)`` [rad/s per V] at the motor shaft.
    """
    import control

    inertia = effective_inertia(p) if include_load else p.rotor_inertia + p.gearbox_inertia
    b = p.viscous_friction
    den = [
        inertia * p.inductance,
        inertia * p.resistance + b * p.inductance,
        b * p.resistance + p.torque_constant * p.back_emf_constant,
    ]
    return control.tf([p.torque_constant], den)
