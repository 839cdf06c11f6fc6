"""The linear design model: plant coefficients and the state-space models built on them.

States x = [φ, φ', α] (roll [rad], roll rate [rad/s], precession [rad]), control input
u = α' [rad/s], disturbance τ_wave [N·m], linearised with cos α ≈ 1 (see
:mod:`gyrostab.design`). The design plant record :class:`ShipPlant` and its matrices
(:func:`lqr_plant`, :func:`thesis_printed_plant`) are the controller's own
(:mod:`gyrostab.controller.design`, where the one LQR design lives), re-exported here; this
module adds :func:`plant_from_params` and the actuated, sensed :func:`linear_plant`. Bad
coefficients raise :class:`~gyrostab.errors.ParameterError` naming the block ``"analysis"``.
"""

from __future__ import annotations

from typing import Any

import control as ct
import numpy as np

from ..controller.design import ShipPlant, lqr_plant, thesis_printed_plant
from ..errors import ParameterError

__all__ = ["ShipPlant", "plant_from_params", "lqr_plant", "thesis_printed_plant", "linear_plant"]

_BLOCK = "analysis"


def plant_from_params(params: Any) -> ShipPlant:
    """Build the design model from a :class:`~gyrostab.parameters.SystemParams`.

    Uses ``ship.inertia/damping/stiffness``, the gyros' roll inertia at α = 0
    (:func:`gyrostab.gyro.roll_inertia_change`: 0 for both gyro models; every rigid-body term
    vanishes to first order there), ``gyro.spin_direction·gyro.spin_inertia·
    gyro.target_spin_speed`` (s L at the target spin speed, i.e. after spin-up) and
    ``gyro.n_gyros``.
    """
    from .. import gyro as gyro_block

    ship, gyro = params.ship, params.gyro
    return ShipPlant(
        inertia=float(ship.inertia) + gyro_block.roll_inertia_change(0.0, gyro),
        damping=float(ship.damping),
        stiffness=float(ship.stiffness),
        angular_momentum=float(gyro.spin_direction) * (
            float(gyro.spin_inertia) * float(gyro.target_spin_speed)),
        n_gyros=int(getattr(gyro, "n_gyros", 1)),
    )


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

