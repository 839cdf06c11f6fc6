"""FMU script for the ``motor`` block (pythonfmu builds it into ``Motor.fmu``).

Precession motor RE30 + GP32C 159:1 with the ESCON speed loop, integrating the gimbal (thesis
eqs 4.3-4.8).

All variables, semantics and error handling come from :class:`gyrostab_slave.GyrostabSlave`;
the equations live in :mod:`gyrostab.motor`.
"""

from gyrostab_slave import fresh_base

# globals(): offsets pythonfmu's stolen reference, see fresh_base
GyrostabSlave = fresh_base(globals())


class Motor(GyrostabSlave):
    """Precession motor and gimbal (thesis eqs 4.3-4.8): precession, rate, current, voltage."""

    block_name = "motor"


# pythonfmu reads the class from the cached module object: keep it the current one
globals()[Motor.__name__] = Motor
