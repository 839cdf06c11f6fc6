"""Units and descriptions of the signals (inputs, outputs, states) of the six blocks.

One table for every consumer: the FMU adapters (``fmus/``) declare FMI variables with these
units and descriptions, reports and plots label axes with them. Names are the FMU variable
names of docs/ARCHITECTURE.md; sign conventions are the ones stated there.
"""

from __future__ import annotations

__all__ = ["SIGNAL_UNITS", "SIGNAL_DESCRIPTIONS", "unit", "description"]

#: SI unit (FMI notation) of each signal and block state, by name.
SIGNAL_UNITS: dict[str, str] = {
    "tau_wave": "N.m",
    "tau_gyro": "N.m",
    "tau_roll": "N.m",
    "tau_precession": "N.m",
    "load_torque": "N.m",
    "roll": "rad",
    "roll_meas": "rad",
    "precession": "rad",
    "precession_meas": "rad",
    "roll_rate": "rad/s",
    "roll_rate_meas": "rad/s",
    "precession_rate": "rad/s",
    "rate_cmd": "rad/s",
    "spin_speed": "rad/s",
    "roll_acc": "rad/s2",
    "angular_momentum": "N.m.s",
    "added_inertia": "kg.m2",
    "added_roll_inertia": "kg.m2",
    "spin_torque": "N.m",
    "current": "A",
    "voltage": "V",
    # block states (locals state.<name>)
    "motor_speed": "rad/s",
    "speed_integral": "rad",
    "precession_integral": "rad.s",
    "virtual_precession_rate": "rad/s",
}

#: One-line description of each signal (sign conventions of docs/ARCHITECTURE.md).
SIGNAL_DESCRIPTIONS: dict[str, str] = {
    "tau_wave": "wave roll-excitation moment on the ship (eq 2.36), + rolls starboard down",
    "tau_gyro": "gyro reaction moment on the ship, = gyro.tau_roll",
    "tau_roll": "gyro moment on the ship tau_gyro = -n s L alpha' cos(alpha) (eq 2.37; "
    "rigid_body model: + Coriolis and spin-up terms)",
    "tau_precession": "gimbal torque s L phi' cos(alpha) - C_g sin(alpha) - B_g alpha' + end "
    "stop (eq 2.38 without the motor torque; rigid_body model: + centrifugal term)",
    "added_inertia": "roll inertia the gyros add at their precession, = gyro.added_roll_inertia",
    "added_roll_inertia": "roll inertia the gyros add, n (G_z + C - G_x - A) sin^2(alpha) "
    "(rigid_body model; 0 for eqs 2.37/2.38)",
    "spin_torque": "spin drive torque on one flywheel that holds Omega, about its direction of "
    "spin",
    "load_torque": "load torque on the motor output shaft, = gyro.tau_precession",
    "roll": "roll angle phi (rig theta1), positive starboard down",
    "roll_rate": "roll rate phi'",
    "roll_acc": "roll acceleration phi''",
    "precession": "precession angle alpha (rig theta2), 0 = spin axis vertical",
    "precession_rate": "precession rate alpha'",
    "roll_meas": "measured roll (complementary filter, eq 4.2)",
    "roll_rate_meas": "measured roll rate (MPU-6050 gyro)",
    "precession_meas": "measured precession angle (encoder)",
    "rate_cmd": "commanded precession rate alpha'_cmd at the gimbal",
    "spin_speed": "flywheel spin speed Omega",
    "angular_momentum": "flywheel angular momentum L = J_spin Omega",
    "current": "motor armature current",
    "voltage": "motor terminal voltage",
}


def unit(name: str) -> str:
    """SI unit of a signal or state name; ``""`` when dimensionless or unknown."""
    return SIGNAL_UNITS.get(name, "")


def description(name: str) -> str | None:
    """One-line description of a signal, or None if it has none."""
    return SIGNAL_DESCRIPTIONS.get(name)
