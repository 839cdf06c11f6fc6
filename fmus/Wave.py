"""FMU script for the ``wave`` block (pythonfmu builds it into ``Wave.fmu``).

Source of the roll-excitation moment tau_wave [N.m] (thesis eq 2.36 wave synthesis, chirp,
sine, step).

All variables, semantics and error handling come from :class:`gyrostab_slave.GyrostabSlave`;
the equations live in :mod:`gyrostab.wave`.
"""

from gyrostab_slave import fresh_base

# globals(): offsets pythonfmu's stolen reference, see fresh_base
GyrostabSlave = fresh_base(globals())


class Wave(GyrostabSlave):
    """Wave roll-excitation moment tau_wave [N.m] (thesis eq 2.36)."""

    block_name = "wave"


# pythonfmu reads the class from the cached module object: keep it the current one
globals()[Wave.__name__] = Wave
