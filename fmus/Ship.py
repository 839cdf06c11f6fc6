"""FMU script for the ``ship`` block (pythonfmu builds it into ``Ship.fmu``).

Ship / rig roll dynamics I44 phi'' + B44 phi' + C44 phi = tau_wave + tau_gyro (thesis eqs 2.16,
4.9).

All variables, semantics and error handling come from :class:`gyrostab_slave.GyrostabSlave`;
the equations live in :mod:`gyrostab.ship`.
"""

from gyrostab_slave import fresh_base

# globals(): offsets pythonfmu's stolen reference, see fresh_base
GyrostabSlave = fresh_base(globals())


class Ship(GyrostabSlave):
    """Ship roll dynamics (thesis eqs 2.16 / 4.9): roll, roll_rate, roll_acc."""

    block_name = "ship"


# pythonfmu reads the class from the cached module object: keep it the current one
globals()[Ship.__name__] = Ship
