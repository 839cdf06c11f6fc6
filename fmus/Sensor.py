"""FMU script for the ``sensor`` block (pythonfmu builds it into ``Sensor.fmu``).

Sampled sensors: MPU-6050 complementary filter for roll (thesis eq 4.2) and the precession
encoder.

All variables, semantics and error handling come from :class:`gyrostab_slave.GyrostabSlave`;
the equations live in :mod:`gyrostab.sensor`.
"""

from gyrostab_slave import fresh_base

# globals(): offsets pythonfmu's stolen reference, see fresh_base
GyrostabSlave = fresh_base(globals())


class Sensor(GyrostabSlave):
    """Sampled roll / roll-rate / precession measurements (thesis eq 4.2)."""

    block_name = "sensor"


# pythonfmu reads the class from the cached module object: keep it the current one
globals()[Sensor.__name__] = Sensor
