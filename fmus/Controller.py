"""FMU script for the ``controller`` block (pythonfmu builds it into ``Controller.fmu``).

Sampled roll controller: LQR (eqs 4.23-4.25), PV-PI (eq 4.16) and the other modes, with the
starter ramp.

All variables, semantics and error handling come from :class:`gyrostab_slave.GyrostabSlave`;
the equations live in :mod:`gyrostab.controller`.
"""

from gyrostab_slave import fresh_base

# globals(): offsets pythonfmu's stolen reference, see fresh_base
GyrostabSlave = fresh_base(globals())


class Controller(GyrostabSlave):
    """Sampled roll controller (LQR eqs 4.23-4.25, PV-PI eq 4.16) -> rate_cmd [rad/s]."""

    block_name = "controller"


# pythonfmu reads the class from the cached module object: keep it the current one
globals()[Controller.__name__] = Controller
