"""The linear design model: plant coefficients and the state-space models built on them.

States x = [φ, φ', α] (roll [rad], roll rate [rad/s], precession [rad]), control input
u = α' [rad/s], disturbance τ_wave [N·m], linearised with cos α ≈ 1 (see
:mod:`gyrostab.design`). Bad coefficients raise :class:`~gyrostab.errors.ParameterError`
naming the block ``"analysis"``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import control as ct
import numpy as np

from ..errors import ParameterError

__all__ = ["ShipPlant", "plant_from_params", "lqr_plant", "thesis_printed_plant", "linear_plant"]

_BLOCK = "analysis"


# --------------------------------------------------------------------------- plant records
@dataclasses.dataclass(frozen=True)
class ShipPlant:
    """Coefficients of the linear roll + gyro design model.

    Attributes
    ----------
    inertia : float
        I44 [kg·m²], roll inertia including added inertia (eq 4.11 / Table 5.5).
    damping : float
        B44 [N·m·s/rad] (eq 4.12: 0 in theory, 1.41 identified).
    stiffness : float
        C44 [N·m/rad] (eq 4.13).
    angular_momentum : float
        L = J_spin·Ω [N·m·s] of one gyro (eq 4.14 with J3₃₃).
    n_gyros : int
        Number of gyros n (eq 2.37).
    """

    inertia: float
    damping: float
    stiffness: float
    angular_momentum: float
    n_gyros: int = 1

    def __post_init__(self) -> None:
        for name in ("inertia", "stiffness"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(_BLOCK, name, value, "must be finite and > 0")
        for name in ("damping", "angular_momentum"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(_BLOCK, name, value, "must be finite and >= 0")
        if not (isinstance(self.n_gyros, int) and self.n_gyros >= 1):
            raise ParameterError(_BLOCK, "n_gyros", self.n_gyros, "must be an integer >= 1")

    @property
    def natural_frequency(self) -> float:
        """Undamped roll natural frequency ω₄₄ = √(C44/I44) [rad/s] (eq 2.19)."""
        return math.sqrt(self.stiffness / self.inertia)

    @property
    def damping_ratio(self) -> float:
        """Roll damping ratio B44 / (2√(C44·I44)) [-] (eq 2.21)."""
        return self.damping / (2.0 * math.sqrt(self.stiffness * self.inertia))

    def replace(self, **changes: Any) -> ShipPlant:
        """Copy with some coefficients changed (e.g. ``angular_momentum`` for another rpm)."""
        return dataclasses.replace(self, **changes)


def plant_from_params(params: Any) -> ShipPlant:
    """Build the design model from a :class:`~gyrostab.parameters.SystemParams`.

    Uses ``ship.inertia/damping/stiffness`` and ``gyro.spin_inertia·gyro.target_spin_speed`` (the
    target spin speed, i.e. after spin-up) and ``gyro.n_gyros``.
    """
    ship, gyro = params.ship, params.gyro
    return ShipPlant(
        inertia=float(ship.inertia),
        damping=float(ship.damping),
        stiffness=float(ship.stiffness),
        angular_momentum=float(gyro.spin_inertia) * float(gyro.target_spin_speed),
        n_gyros=int(getattr(gyro, "n_gyros", 1)),
    )


def lqr_plant(plant: ShipPlant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Design matrices of eqs 4.23–4.25 derived properly (our sign convention).

    Parameters
    ----------
    plant : ShipPlant

    Returns
    -------
    A : ndarray, shape (3, 3)
        ``[[0, 1, 0], [−C/I, −B/I, 0], [0, 0, 0]]`` for x = [φ, φ', α].
    B : ndarray, shape (3, 1)
        ``[0, −n·L/I, 1]ᵀ`` for u = α' (τ_gyro = −n L α').
    Bw : ndarray, shape (3, 1)
        ``[0, 1/I, 0]ᵀ`` for the wave torque τ_wave.
    """
    from ..controller import lqr_plant as _controller_plant  # the one implementation

    A, B = _controller_plant(plant.inertia, plant.damping, plant.stiffness,
                             plant.angular_momentum, plant.n_gyros)
    Bw = np.array([[0.0], [1.0 / plant.inertia], [0.0]])
    return np.asarray(A, dtype=float), np.asarray(B, dtype=float), Bw


def thesis_printed_plant(plant: ShipPlant) -> tuple[np.ndarray, np.ndarray]:
    """The state-space matrices exactly as eq 4.25 prints them.

    ``A = [[0, 1, 0], [−C44, −B44, 0], [0, I44, 0]]``, ``B = [0, L, 1]ᵀ`` (n·L with n gyros).
    The printed form is not dimensionally consistent (no division by I44, and a row
    α' = I44·φ' that contradicts u = α'); it is kept only to check what the thesis's own
    matrices give (controllability, LQR gains).
    """
    i, b, c = plant.inertia, plant.damping, plant.stiffness
    nl = plant.n_gyros * plant.angular_momentum
    A = np.array([[0.0, 1.0, 0.0], [-c, -b, 0.0], [0.0, i, 0.0]])
    B = np.array([[0.0], [nl], [1.0]])
    return A, B


def linear_plant(
    plant: ShipPlant,
    *,
    actuator: str | None = None,
    actuator_time_constant: float | None = None,
    actuator_gain: float = 1.0,
    motor_tf: ct.TransferFunction | None = None,
    sensor_time_constant: float | None = None,
) -> ct.StateSpace:
    """Linearised plant as a ``control.StateSpace`` with named signals.

    Parameters
    ----------
    plant : ShipPlant
    actuator : {None, "first_order", "dc"}
        ``None``: ideal actuator, α' = rate_cmd. ``"first_order"``: α'/rate_cmd =
        ``actuator_gain / (actuator_time_constant·s + 1)`` (Table 5.2 form, e.g. 1/1.005 and
        0.013/1.005 s). ``"dc"``: α'/rate_cmd = ``motor_tf`` normalised to unit DC gain (the
        speed-controlled DC motor's closed loop, e.g. built from
        :func:`gyrostab.motor.transfer_function`).
    actuator_time_constant : float, optional
        τ [s] for ``"first_order"``.
    actuator_gain : float
        DC gain [-] for ``"first_order"``.
    motor_tf : control.TransferFunction, optional
        Rate-to-rate actuator transfer function for ``"dc"``.
    sensor_time_constant : float, optional
        If given, the three measured outputs pass through 1/(τ_s·s + 1) (Table 5.3:
        0.0001/0.91 s ≈ 0.11 ms).

    Returns
    -------
    control.StateSpace
        Inputs ``["rate_cmd", "tau_wave"]``; outputs ``["roll", "roll_rate", "precession"]``
        (measured, i.e. after the sensor lag if any).
    """
    A, B, Bw = lqr_plant(plant)
    core = ct.ss(
        A,
        np.hstack([B, Bw]),
        np.eye(3),
        np.zeros((3, 2)),
        inputs=["precession_rate", "tau_wave"],
        outputs=["roll", "roll_rate", "precession"],
        states=["roll", "roll_rate", "precession"],
        name="ship_gyro",
    )
    if actuator is None:
        act = ct.ss([], [], [], [[1.0]], inputs="rate_cmd", outputs="precession_rate")
    elif actuator == "first_order":
        if actuator_time_constant is None or not actuator_time_constant > 0:
            raise ParameterError(
                _BLOCK, "actuator_time_constant", actuator_time_constant, "must be > 0"
            )
        act = ct.tf2ss(
            ct.tf([actuator_gain], [actuator_time_constant, 1.0]),
            inputs="rate_cmd",
            outputs="precession_rate",
        )
    elif actuator == "dc":
        if motor_tf is None:
            raise ParameterError(_BLOCK, "motor_tf", None, "required for actuator='dc'")
        tf = ct.tf(motor_tf)
        tf = tf / float(np.real(tf.dcgain()))
        act = ct.tf2ss(tf, inputs="rate_cmd", outputs="precession_rate")
    else:
        raise ParameterError(_BLOCK, "actuator", actuator, "must be None, first_order or dc")
    act.name = "actuator"
    systems = [act, core]
    outputs = ["roll", "roll_rate", "precession"]
    if sensor_time_constant is not None:
        if not sensor_time_constant > 0:
            raise ParameterError(
                _BLOCK, "sensor_time_constant", sensor_time_constant, "must be > 0"
            )
        lag = ct.tf2ss(ct.tf([1.0], [sensor_time_constant, 1.0]))
        sens = ct.append(lag, lag, lag)
        sens = ct.ss(
            sens.A,
            sens.B,
            sens.C,
            sens.D,
            inputs=["roll", "roll_rate", "precession"],
            outputs=["roll_meas", "roll_rate_meas", "precession_meas"],
            name="sensor",
        )
        systems.append(sens)
        outputs = ["roll_meas", "roll_rate_meas", "precession_meas"]
    sys = ct.interconnect(
        systems, inputs=["rate_cmd", "tau_wave"], outputs=outputs, name="plant"
    )
    return sys

