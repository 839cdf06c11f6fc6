"""FMU script for the ``controller`` block (pythonfmu builds it into ``Controller.fmu``).

Sampled roll controller: LQR (eqs 4.23-4.25), PV-PI (eq 4.16) and the other modes, with the
starter ramp.

All variables, semantics and error handling come from :class:`gyrostab_slave.GyrostabSlave`;
the equations live in :mod:`gyrostab.controller`.
"""

from gyrostab_slave import fresh_base

GyrostabSlave = fresh_base()


class Controller(GyrostabSlave):
    """Sampled roll controller (LQR eqs 4.23-4.25, PV-PI eq 4.16) -> rate_cmd [rad/s]."""

    block_name = "controller"
