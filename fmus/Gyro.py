"""FMU script for the ``gyro`` block (pythonfmu builds it into ``Gyro.fmu``).

Control moment gyro: tau_roll = -n L alpha' cos(alpha) on the ship, the gimbal torque
tau_precession (thesis eqs 2.37/2.38).

All variables, semantics and error handling come from :class:`gyrostab_slave.GyrostabSlave`;
the equations live in :mod:`gyrostab.gyro`.
"""

from gyrostab_slave import fresh_base

# globals(): offsets pythonfmu's stolen reference, see fresh_base
GyrostabSlave = fresh_base(globals())


class Gyro(GyrostabSlave):
    """Control moment gyro torques (thesis eqs 2.37 / 2.38), spin-up and end stops."""

    block_name = "gyro"


# pythonfmu reads the class from the cached module object: keep it the current one
globals()[Gyro.__name__] = Gyro
