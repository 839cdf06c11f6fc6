"""Gyro block: flywheel spin and gyroscopic torques.

One block stands for ``n_gyros`` identical single-gimbal units with a vertical spin axis at
precession 0 (the rig has one). It does *not* integrate the gimbal: the precession motor
(:mod:`gyrostab.motor`) owns the gimbal's angle and rate and receives this block's
``tau_precession`` as its load torque. The only state is the flywheel speed, which follows a
spin-up ramp towards the (tunable) ``target_spin_speed``.

Frames and signs (docs/ARCHITECTURE.md, docs/gyro-dynamics.md): ship x forward (roll φ about
+x, positive starboard down), y to port (precession α about +y, positive tips the top of the
spin axis towards the bow), z up; at α = 0 the gimbal's z axis (the spin axis) is vertical.
``spin_direction`` s = +1: the flywheel spins about the gimbal's +z axis (counter-clockwise
seen from above); s = -1 the other way, which mirrors the precession (α → −α for the same
roll). ``L = J_spin Omega`` is the magnitude (``angular_momentum``), ``s L`` the component
along the gimbal's z axis.

``model = "thesis"`` (default; physics.md section 1.1, thesis eqs 2.37-2.38 with the sign the
physics requires)::

    L              = J_spin * Omega                                   (eq 4.14, J_spin = J3_33)
    tau_roll       = -n * s L * alpha' * cos(alpha)                   (on the ship, eq 2.37)
    tau_precession = s L * phi' * cos(alpha) - C_g * sin(alpha) - B_g * alpha'
                                                                      (on one gimbal, eq 2.38)
    added_roll_inertia = 0,    spin_torque = J_spin * Omega'

``model = "rigid_body"``: the exact equations of a rigid gimbal (principal inertias G_x, G_y,
G_z about its x, y, z axes) carrying an axisymmetric flywheel (A about a diameter, C =
J_spin about its axis) whose speed Omega relative to the gimbal is held by an ideal speed
loop (Omega(t) is the spin ramp, whatever the load). Derivation (Lagrange, gimbal and
flywheel centres of mass on the axes, no gravity terms beyond C_g): the gimbal's angular
velocity in its own axes is (φ' cos α, α', φ' sin α), the flywheel's adds s Omega about z, so
the kinetic energy of one unit is::

    T = 1/2 [(G_x + A) cos^2 α + G_z sin^2 α] φ'^2 + 1/2 (G_y + A) α'^2
        + 1/2 C (s Omega + φ' sin α)^2

With the ship's own roll inertia the roll inertia at α = 0 is I44 (``ship.inertia``), and::

    dT/dφ'       = (I44 + ΔI sin^2 α) φ' + s C Omega sin α,     ΔI = G_z + C - G_x - A
    dT/dα        = ΔI φ'^2 sin α cos α + s L φ' cos α
    d/dt dT/dα'  = I_p α'',   I_p = G_y + A  (the motor's ``enclosure_inertia``)

so Lagrange's equations for φ and α, with the ship's hydrostatics and the other torques as
generalised forces, are (n units moving together)::

    (I44 + n ΔI sin^2 α) φ'' = τ_wave - B44 φ' - C44 φ + tau_roll
    tau_roll = -n [s L α' cos α + ΔI sin(2α) α' φ' + s C Omega' sin α]
    I_p α''  = τ_motor + tau_precession
    tau_precession = s L φ' cos α + ΔI φ'^2 sin α cos α - C_g sin α - B_g α'

and the spin drive's torque on the flywheel (about the spin direction) that holds Omega is::

    spin_torque = d/dt [C (Omega + s φ' sin α)] = C [Omega' + s (φ'' sin α + φ' α' cos α)]

The block reports ``added_roll_inertia = n ΔI sin^2 α`` for the ship (its input
``added_inertia``, eq above) and takes the ship's φ'' (input ``roll_acc``) for
``spin_torque`` only. Term by term: the varying roll inertia, the Coriolis roll torque
``-ΔI sin 2α α' φ'``, the centrifugal gimbal torque ``+ΔI φ'^2 sin α cos α`` (restoring
towards α = 0 when ΔI < 0, as on the rig) and the spin drive's reaction ``-s C Omega' sin α``
during spin-up. The thesis's equations are the exact limit ΔI = 0 at constant spin speed:
then both models give the same bits. With the rig's Table 3.1 inertias ΔI = 0.05093 +
0.01834 - 0.10932 - 0.01177 = -0.05182 kg.m2 (docs/gyro-dynamics.md; checked against an
independent multibody model in tests/multibody). At α = 0 every added term and its first
derivative vanish, so the linear design model (:mod:`gyrostab.design`) is the same for both.

The precession end stops act on the gimbal inside the motor block, which integrates it
(:func:`gyrostab.motor.stop_torque`): a stiff stop there is resolved by the motor's own
sub-steps, where a stop torque computed here would reach the motor one communication step
late (which held the stop to 1000 N.m/rad and 0.9-1.7 deg of penetration).

The thesis's eq 4.14 prints ``L = theta3' * J3_11``; the spin axis of the flywheel is its 3-axis
(Table 3.1, J3_33 = 0.01834 kg.m2, J3_11 = J3_22 = 0.01177 kg.m2), and eq 4.9's gyroscopic
term ``theta2' theta3' cos(theta2) (J3_11 - J3_22 + J3_33)`` reduces to J3_33, so J3_11 is a
typo. The thesis's values are kept; ``spin_inertia`` is J3_33.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .block import Advance, ContinuousBlock, column, last_made
from .errors import InputError, ParameterError
from .schema import BlockParams, param

__all__ = [
    "GyroParams",
    "BLOCK",
    "initial_state",
    "derivatives",
    "outputs",
    "step",
    "stepper",
    "output_law",
    "spin_after",
    "spin_law",
    "spin_rate",
    "outputs_over_runs",
    "rigid_body_over_runs",
    "spin_rate_over_runs",
    "roll_inertia_change",
    "rigid_body_law",
    "MODELS",
    "SPIN_SETTLE_TIME",
]

#: Time constant [s] of the final exponential approach of the spin ramp to its target. The
#: ramp ``Omega' = a * clip((Omega* - Omega) / (a * tau), -1, 1)`` is a constant acceleration
#: ``a`` until within ``a * tau`` of the target, then a first-order approach with this time
#: constant. It keeps the right-hand side continuous (no chattering at the target in an ODE
#: solver) and has an exact solution, used by :func:`step`.
SPIN_SETTLE_TIME = 1.0e-3

_NAME = "gyro"
MODELS = ("thesis", "rigid_body")


@dataclasses.dataclass(frozen=True)
class GyroParams(BlockParams):
    """Parameters of the ``gyro`` block (SI units).

    Attributes
    ----------
    n_gyros : int
        Number of identical gyro units n (eq 2.37). The rig has 1.
    spin_inertia : float
        Flywheel inertia about its spin axis J_spin [kg.m2]; Table 3.1 J3_33 = 0.01834
        (eq 4.14 prints J3_11, a typo, see the module docstring).
    target_spin_speed : float
        Target flywheel speed Omega = theta3' [rad/s]; the thesis runs 1000/1500/2000 rpm
        (104.72/157.08/209.44 rad/s). Tunable: a change during a run starts a new ramp.
    spin_acceleration : float
        Spin-up ramp rate [rad/s2]; 0 = the flywheel spins at ``target_spin_speed`` from t = 0 and a
        target change is a step. Suggested 2.618 (25 rpm/s: 1000 rpm after 40 s).
    pendulum_stiffness : float
        Gimbal pendulum stiffness C_g = m g h [N.m/rad] (eq 2.38). 0 for the rig: the flywheel
        CoG lies on the precession axis (Table 3.2, r21 = g33).
    precession_damping : float
        Gimbal bearing damping B_g [N.m.s/rad] (eq 2.38).
    model : {"thesis", "rigid_body"}
        The thesis's equations (default) or the exact rigid-body ones (module docstring).
    spin_direction : int
        +1: spin about the gimbal's +z axis (up at alpha = 0, counter-clockwise seen from
        above), the thesis's sign; -1: the other way (alpha changes sign with it).
    gimbal_inertia_x, gimbal_inertia_z : float
        Gimbal (enclosure) principal inertias about its x axis (the roll axis at alpha = 0)
        and its z axis (vertical at alpha = 0) [kg.m2]; Table 3.1 J2_11 = 0.10932 and
        J2_33 = 0.05093 (docs/gyro-dynamics.md). The third, about the precession axis, is in
        the motor's ``enclosure_inertia`` (G_y + A), since the motor integrates the gimbal.
        ``rigid_body`` only.
    flywheel_transverse_inertia : float
        Flywheel inertia about a diameter A [kg.m2]; Table 3.1 J3_11 = J3_22 = 0.01177.
        ``rigid_body`` only.
    """

    block = _NAME

    n_gyros: int = param("", "number of gyro units n (eq 2.37)", kind="integer", minimum=1)
    spin_inertia: float = param(
        "kg.m2",
        "flywheel inertia about the spin axis J_spin = J3_33 (Table 3.1; eq 4.14 prints J3_11)",
        minimum=0.0,
        exclusive_minimum=True,
    )
    target_spin_speed: float = param(
        "rad/s", "target flywheel speed Omega = theta3' (eq 4.14)", minimum=0.0
    )
    spin_acceleration: float = param(
        "rad/s2", "spin-up ramp rate; 0 = at target speed from t = 0", minimum=0.0
    )
    pendulum_stiffness: float = param(
        "N.m/rad", "gimbal pendulum stiffness C_g (eq 2.38); 0 for the rig", minimum=0.0
    )
    precession_damping: float = param(
        "N.m.s/rad", "gimbal bearing damping B_g (eq 2.38)", minimum=0.0
    )
    model: str = param(
        "", "gyro equations: thesis (eqs 2.37/2.38) or rigid_body (exact rigid gimbal and "
        "flywheel, docs/gyro-dynamics.md)", kind="string", choices=MODELS)
    spin_direction: int = param(
        "", "direction of spin: +1 about the gimbal's +z axis (up at alpha = 0, "
        "counter-clockwise seen from above), -1 the other way (alpha changes sign with it)",
        kind="integer", minimum=-1, maximum=1)
    gimbal_inertia_x: float = param(
        "kg.m2", "gimbal principal inertia about its x axis, the roll axis at alpha = 0 "
        "(Table 3.1 J2_11; rigid_body only)", minimum=0.0)
    gimbal_inertia_z: float = param(
        "kg.m2", "gimbal principal inertia about its z axis, vertical at alpha = 0 "
        "(Table 3.1 J2_33; rigid_body only)", minimum=0.0)
    flywheel_transverse_inertia: float = param(
        "kg.m2", "flywheel inertia about a diameter A (Table 3.1 J3_11 = J3_22; rigid_body "
        "only)", minimum=0.0)

    def _check(self) -> None:
        if self.spin_direction not in (-1, 1):
            raise ParameterError(self.block, "spin_direction", self.spin_direction,
                                 "must be +1 or -1")


STATE_NAMES = ("spin_speed",)
INPUT_NAMES = ("roll_rate", "precession", "precession_rate", "roll_acc")
OUTPUT_NAMES = ("tau_roll", "tau_precession", "spin_speed", "angular_momentum",
                "added_roll_inertia", "spin_torque")


def initial_state(p: GyroParams) -> np.ndarray:
    """Initial flywheel speed [rad/s]: at rest if it spins up, else at the target.

    Parameters
    ----------
    p : GyroParams

    Returns
    -------
    ndarray, shape (1,)
        ``[spin_speed]``.
    """
    return np.array([p.target_spin_speed if p.spin_acceleration == 0.0 else 0.0])


def spin_rate(spin_speed: float, p: GyroParams) -> float:
    """Spin acceleration Omega' [rad/s2] of the ramp (see :data:`SPIN_SETTLE_TIME`)."""
    a = p.spin_acceleration
    if a == 0.0:
        return 0.0
    band = a * SPIN_SETTLE_TIME
    error = p.target_spin_speed - spin_speed
    if error > band:
        return a
    if error < -band:
        return -a
    return error / SPIN_SETTLE_TIME


def derivatives(t: float, x: np.ndarray, u: np.ndarray, p: GyroParams) -> np.ndarray:
    """Flywheel-speed derivative ``[Omega']`` [rad/s2] (the spin ramp; inputs unused).

    Parameters
    ----------
    t : float
        Time [s] (unused).
    x : ndarray, shape (1,)
        ``[spin_speed]`` [rad/s].
    u : ndarray, shape (4,)
        ``[roll_rate, precession, precession_rate, roll_acc]`` (unused by the state equation).
    p : GyroParams

    Returns
    -------
    ndarray, shape (1,)
    """
    return np.array([spin_rate(float(x[0]), p)])


def roll_inertia_change(precession: float, p: GyroParams) -> float:
    """Roll inertia the gyros add at precession ``alpha`` [rad], relative to alpha = 0 [kg.m2].

    ``n ΔI sin^2(alpha)`` with ``ΔI = G_z + C - G_x - A`` for ``model = "rigid_body"`` (module
    docstring), 0 for the thesis's equations. The one implementation of the output
    ``added_roll_inertia`` (the ship's input ``added_inertia``); the linear design model takes
    the roll inertia at alpha = 0 from it.
    """
    if p.model != "rigid_body":
        return 0.0
    sin_alpha = math.sin(precession)
    return p.n_gyros * _inertia_difference(p) * sin_alpha * sin_alpha


def _inertia_difference(p: GyroParams) -> float:
    """ΔI = G_z + C - G_x - A [kg.m2] of one unit (module docstring)."""
    return (p.gimbal_inertia_z + p.spin_inertia - p.gimbal_inertia_x
            - p.flywheel_transverse_inertia)


def output_law(p: GyroParams) -> Callable[[float, float, float, float, float], list[float]]:
    """``(spin_speed, roll_rate, precession, precession_rate, roll_acc) -> [tau_roll,
    tau_precession, spin_speed, angular_momentum, added_roll_inertia, spin_torque]`` on
    floats: the one implementation of :func:`outputs`.

    ``model = "thesis"``: ``tau_roll = -n s L alpha' cos(alpha)`` (eq 2.37),
    ``tau_precession = s L phi' cos(alpha) - C_g sin(alpha) - B_g alpha'`` (eq 2.38; the end
    stops are the motor's), ``added_roll_inertia = 0``,
    ``spin_torque = J_spin Omega'``. ``model = "rigid_body"`` adds the terms of the module
    docstring, each added last so that with ΔI = 0 and Omega' = 0 the two models give the
    same bits. SI units; a new list per call; Omega' is the spin ramp's rate at
    ``spin_speed``.
    """
    spin_inertia, minus_n = p.spin_inertia, -p.n_gyros
    direction = float(p.spin_direction)
    pendulum, damping = p.pendulum_stiffness, p.precession_damping
    sin, cos = math.sin, math.cos
    ramp, target = p.spin_acceleration != 0.0, p.target_spin_speed

    if p.model != "rigid_body":

        def gyro_outputs(spin_speed: float, roll_rate: float, precession: float,
                         precession_rate: float, roll_acc: float) -> list[float]:
            momentum = spin_inertia * spin_speed
            signed = momentum * direction
            cos_alpha = cos(precession)
            return [
                minus_n * signed * precession_rate * cos_alpha,
                signed * roll_rate * cos_alpha - pendulum * sin(precession)
                - damping * precession_rate,
                spin_speed,
                momentum,
                0.0,
                # Omega' = 0 at the target (spin_rate's own value there, without the call)
                spin_inertia * spin_rate(spin_speed, p) if ramp and spin_speed != target
                else 0.0,
            ]

        return gyro_outputs

    thesis = output_law(dataclasses.replace(p, model="thesis"))
    terms = rigid_body_law(p)

    def rigid_outputs(spin_speed: float, roll_rate: float, precession: float,
                      precession_rate: float, roll_acc: float) -> list[float]:
        out = thesis(spin_speed, roll_rate, precession, precession_rate, roll_acc)
        roll, gimbal, added, spin = terms(spin_speed, roll_rate, precession, precession_rate,
                                          roll_acc)
        out[0] += roll
        out[1] += gimbal
        out[4] = added
        out[5] += spin
        return out

    return rigid_outputs


def _rigid_body_terms(minus_n: Any, delta: Any, two_delta: Any, n_delta: Any,
                      signed_inertia: Any, sin_alpha: Any, cos_alpha: Any, omega_dot: Any,
                      roll_rate: Any, precession_rate: Any, roll_acc: Any) -> list[Any]:
    """The four terms of :func:`rigid_body_law`, on floats or on arrays over runs (the same
    operations in the same order either way, so a batch run equals its single run bit for
    bit); ``sin(2 alpha) = 2 sin(alpha) cos(alpha)``."""
    return [
        minus_n * (two_delta * sin_alpha * cos_alpha * precession_rate * roll_rate
                   + signed_inertia * omega_dot * sin_alpha),
        delta * roll_rate * roll_rate * sin_alpha * cos_alpha,
        n_delta * sin_alpha * sin_alpha,
        signed_inertia * (roll_acc * sin_alpha + roll_rate * precession_rate * cos_alpha),
    ]


def rigid_body_law(p: GyroParams) -> Callable[[float, float, float, float, float], list[float]]:
    """``(spin_speed, roll_rate, precession, precession_rate, roll_acc) -> [roll_torque,
    gimbal_torque, added_roll_inertia, spin_torque]``: the terms ``model = "rigid_body"`` adds
    to the thesis's equations, on floats (module docstring; the one implementation, used by
    :func:`output_law` and by the fast reference's held torques).

    ``roll_torque = -n [ΔI sin(2 alpha) alpha' phi' + s C Omega' sin(alpha)]`` on the ship,
    ``gimbal_torque = ΔI phi'^2 sin(alpha) cos(alpha)`` on one gimbal,
    ``added_roll_inertia = n ΔI sin^2(alpha)`` and the spin drive's extra torque
    ``s C (phi'' sin(alpha) + phi' alpha' cos(alpha))`` (beyond ``C Omega'``). All four are 0
    (or -0.0) when ΔI = 0 and Omega' = 0, apart from the spin torque.
    """
    spin_inertia, minus_n = p.spin_inertia, -p.n_gyros
    direction = float(p.spin_direction)
    delta = _inertia_difference(p)
    two_delta, n_delta = 2.0 * delta, p.n_gyros * delta
    signed_inertia = direction * spin_inertia
    sin, cos = math.sin, math.cos
    ramp = p.spin_acceleration != 0.0

    def terms(spin_speed: float, roll_rate: float, precession: float,
              precession_rate: float, roll_acc: float) -> list[float]:
        sin_alpha, cos_alpha = sin(precession), cos(precession)
        omega_dot = spin_rate(spin_speed, p) if ramp else 0.0
        return _rigid_body_terms(minus_n, delta, two_delta, n_delta, signed_inertia, sin_alpha,
                                 cos_alpha, omega_dot, roll_rate, precession_rate, roll_acc)

    return terms


def spin_rate_over_runs(runs: Sequence[GyroParams]) -> Callable[[Any], Any]:
    """:func:`spin_rate` over a batch: ``Omega'(spin_speed)`` on arrays (runs,) or a float.

    The same arithmetic as :func:`spin_rate` of each run (equal bit for bit).
    """
    accel = column([p.spin_acceleration for p in runs])
    target = column([p.target_spin_speed for p in runs])
    band = column([p.spin_acceleration * SPIN_SETTLE_TIME for p in runs])

    def rate(spin_speed: Any) -> Any:
        error = target - spin_speed
        value = np.where(error > band, accel, np.where(error < -band, -accel,
                                                       error / SPIN_SETTLE_TIME))
        return np.where(np.asarray(accel) == 0.0, 0.0, value)

    return rate


def rigid_body_over_runs(runs: Sequence[GyroParams]) -> Callable[..., list[Any]]:
    """:func:`rigid_body_law` over a batch: ``(spin_speed, roll_rate, precession,
    precession_rate, roll_acc) -> [roll_torque, gimbal_torque, added_roll_inertia,
    spin_torque]`` on arrays (runs,), the same arithmetic as each run's
    :func:`rigid_body_law` (whatever the run's ``model``: the caller selects the runs).
    """
    minus_n = column([-p.n_gyros for p in runs])
    delta = column([_inertia_difference(p) for p in runs])
    two_delta = column([2.0 * _inertia_difference(p) for p in runs])
    n_delta = column([p.n_gyros * _inertia_difference(p) for p in runs])
    signed_inertia = column([float(p.spin_direction) * p.spin_inertia for p in runs])
    ramping = np.array([p.spin_acceleration != 0.0 for p in runs])
    any_ramp = bool(ramping.any())
    rate_of = spin_rate_over_runs(runs)

    def terms(spin_speed: Any, roll_rate: Any, precession: Any, precession_rate: Any,
              roll_acc: Any) -> list[Any]:
        sin_alpha, cos_alpha = np.sin(precession), np.cos(precession)
        omega_dot = np.where(ramping, rate_of(spin_speed), 0.0) if any_ramp else 0.0
        return _rigid_body_terms(minus_n, delta, two_delta, n_delta, signed_inertia, sin_alpha,
                                 cos_alpha, omega_dot, roll_rate, precession_rate, roll_acc)

    return terms


def outputs_over_runs(runs: Sequence[GyroParams]) -> Callable[..., list[Any]]:
    """:func:`output_law` over a batch: ``(spin_speed, roll_rate, precession,
    precession_rate, roll_acc=0.0) -> [tau_roll, tau_precession, spin_speed,
    angular_momentum, added_roll_inertia, spin_torque]`` on arrays.

    Each argument an array of shape (runs,) or a float; the same arithmetic in the same order
    as :func:`output_law` of each run (both gyro models, either spin direction), so equal bit
    for bit up to the sign of a zero (the pendulum term is left out when no run has one, the
    rigid-body terms when no run uses them; tests/unit/test_over_runs.py).
    """
    spin_inertia = column([p.spin_inertia for p in runs])
    direction = column([float(p.spin_direction) for p in runs])
    minus_n = column([-p.n_gyros for p in runs])
    pendulum = column([p.pendulum_stiffness for p in runs])
    damping = column([p.precession_damping for p in runs])
    has_pendulum = bool(np.any(np.asarray(pendulum) != 0.0))
    ramping = np.array([p.spin_acceleration != 0.0 for p in runs])
    any_ramp = bool(ramping.any())
    target = column([p.target_spin_speed for p in runs])
    rate_of = spin_rate_over_runs(runs)
    rigid = np.array([p.model == "rigid_body" for p in runs])
    any_rigid, all_rigid = bool(rigid.any()), bool(rigid.all())
    rigid_terms = rigid_body_over_runs(runs)

    def gyro_outputs(spin_speed: Any, roll_rate: np.ndarray, precession: np.ndarray,
                     precession_rate: np.ndarray, roll_acc: Any = 0.0) -> list[Any]:
        momentum = spin_inertia * spin_speed
        signed = momentum * direction
        cos_alpha = np.cos(precession)
        gimbal = signed * roll_rate * cos_alpha
        if has_pendulum:
            gimbal = gimbal - pendulum * np.sin(precession)
        spin_rate_now = rate_of(spin_speed) if any_ramp else 0.0
        out = [
            minus_n * signed * precession_rate * cos_alpha,
            gimbal - damping * precession_rate,
            spin_speed,
            momentum,
            np.zeros(np.shape(precession)),
            np.where(ramping & (spin_speed != target), spin_inertia * spin_rate_now, 0.0)
            if any_ramp else np.zeros(np.shape(precession)),
        ]
        if any_rigid:  # rigid_body_law's terms, added last as in output_law
            extra = rigid_terms(spin_speed, roll_rate, precession, precession_rate, roll_acc)
            for i, value in zip((0, 1, 4, 5), extra, strict=True):
                if i == 4:
                    out[i] = value if all_rigid else np.where(rigid, value, out[i])
                else:
                    out[i] = out[i] + value if all_rigid else np.where(rigid, out[i] + value,
                                                                       out[i])
        return out

    return gyro_outputs


def outputs(t: float, x: np.ndarray, u: np.ndarray, p: GyroParams) -> np.ndarray:
    """Gyroscopic torques and flywheel state.

    Parameters
    ----------
    t : float
        Time [s] (unused).
    x : ndarray, shape (1,)
        ``[spin_speed]`` Omega [rad/s].
    u : ndarray, shape (4,)
        ``[roll_rate phi' [rad/s], precession alpha [rad], precession_rate alpha' [rad/s],
        roll_acc phi'' [rad/s2]]`` (``roll_acc`` enters ``spin_torque`` only).
    p : GyroParams

    Returns
    -------
    ndarray, shape (6,)
        ``[tau_roll, tau_precession, spin_speed, angular_momentum, added_roll_inertia,
        spin_torque]``:

        * ``tau_roll`` [N.m], on the ship (eq 2.37; rigid body: module docstring);
        * ``tau_precession`` [N.m], on one gimbal, everything but the motor torque and the
          end stops (eq 2.38; the stops are the motor's);
        * ``spin_speed`` Omega [rad/s], ``angular_momentum`` L = J_spin Omega [N.m.s];
        * ``added_roll_inertia`` n ΔI sin^2(alpha) [kg.m2] (0 for the thesis's equations);
        * ``spin_torque`` [N.m]: the spin drive's torque on one flywheel, about its direction
          of spin, that holds Omega on its ramp.

        :func:`output_law` computes them.
    """
    return np.array(_outputs(p)(float(x[0]), float(u[0]), float(u[1]), float(u[2]),
                                float(u[3])))


def _check_inputs(t: float, values: Sequence[float]) -> None:
    """Raise :class:`InputError` for the first non-finite input."""
    for name, value in zip(INPUT_NAMES, values, strict=True):
        if not math.isfinite(value):
            raise InputError(_NAME, name, value, t)


def stepper(p: GyroParams, h: float) -> Advance:
    """The scalar step of ``p`` over ``h`` [s] (the :class:`ContinuousBlock` ``stepper``).

    ``advance(t, [spin_speed], [roll_rate, precession, precession_rate, roll_acc])`` returns
    ``([spin_speed], [tau_roll, tau_precession, spin_speed, angular_momentum,
    added_roll_inertia, spin_torque])`` at ``t + h``: the spin ramp of :func:`spin_law` (at
    the target it stays there), the outputs of :func:`output_law`. The one implementation of
    :func:`step`.

    Raises
    ------
    InputError
        If an input is NaN or infinite.
    """
    h = float(h)
    outputs_of = output_law(p)
    spin = spin_law(p, h)
    target = p.target_spin_speed
    ramp = p.spin_acceleration != 0.0

    def advance(t: float, x: Sequence[float],
                u: Sequence[float]) -> tuple[list[float], list[float]]:
        roll_rate, precession, precession_rate, roll_acc = u
        total = roll_rate + precession + precession_rate + roll_acc
        if total - total != 0.0:  # NaN or inf: one test per step
            _check_inputs(t, u)
        speed = x[0]
        if ramp and speed != target:
            speed = spin(speed)
        else:  # spin_law gives the target exactly (a = 0, or zero error)
            speed = target
        return [speed], outputs_of(speed, roll_rate, precession, precession_rate, roll_acc)

    return advance


def step(t: float, x: np.ndarray, u: np.ndarray, p: GyroParams, h: float) -> np.ndarray:
    """Advance the flywheel speed from ``t`` to ``t + h`` (exact solution of the ramp).

    The ramp ODE of :func:`derivatives` is piecewise linear and solved in closed form: a
    constant acceleration until within ``a * SPIN_SETTLE_TIME`` of the target, then an
    exponential approach. A target change (``p.target_spin_speed``) starts a new ramp from the
    current speed. The inputs do not affect the state; they are only checked to be finite.
    The array form of :func:`stepper` (same arithmetic, same errors).

    Parameters
    ----------
    t : float
        Start time [s].
    x : ndarray, shape (1,)
        ``[spin_speed]`` at ``t``.
    u : ndarray, shape (4,)
        Inputs held over the step.
    p : GyroParams
    h : float
        Step [s], > 0.

    Returns
    -------
    ndarray, shape (1,)
        ``[spin_speed]`` at ``t + h``.

    Raises
    ------
    InputError
        If an input is NaN or infinite.
    """
    x_next, _ = _stepper(p, h)(t, [float(x[0])], [float(v) for v in u])
    return np.array(x_next)


def spin_law(p: GyroParams, h: float) -> Callable[[float], float]:
    """``speed -> speed h [s] later`` [rad/s] on floats: the ramp of :func:`step`.

    Constant acceleration ``p.spin_acceleration`` until within ``a * SPIN_SETTLE_TIME`` of
    ``p.target_spin_speed``, then the exponential approach (closed form; ``a = 0``: the
    target at once). The one implementation, used by :func:`stepper` and :func:`spin_after`.
    """
    a, target = p.spin_acceleration, p.target_spin_speed
    if a == 0.0:
        return lambda speed: target
    band = a * SPIN_SETTLE_TIME
    ramp_step = a * h
    settle = math.exp(-h / SPIN_SETTLE_TIME)
    exp, copysign = math.exp, math.copysign

    def after(speed: float) -> float:
        error = target - speed
        if abs(error) > band:
            ramp_time = (abs(error) - band) / a
            if ramp_time >= h:
                return speed + copysign(ramp_step, error)
            return target - copysign(band, error) * exp(-(h - ramp_time) / SPIN_SETTLE_TIME)
        return target - error * settle

    return after


def spin_after(speed: float, h: float, p: GyroParams) -> float:
    """Flywheel speed [rad/s] ``h`` [s] after ``speed`` [rad/s]: :func:`spin_law` of ``p``.

    Shared by :func:`step` and the fast reference.
    """
    return _spin(p, h)(speed)


_spin = last_made(spin_law)
_outputs = last_made(output_law)
_stepper = last_made(stepper)

BLOCK = ContinuousBlock(
    name=_NAME,
    params=GyroParams,
    state_names=STATE_NAMES,
    input_names=INPUT_NAMES,
    output_names=OUTPUT_NAMES,
    initial_state=initial_state,
    derivatives=derivatives,
    outputs=outputs,
    step=step,
    stepper=stepper,
)
