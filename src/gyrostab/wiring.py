"""The wiring of the six blocks: which output feeds which input (the one table).

:data:`CONNECTIONS` is read by ``build_fmus.py`` (the SSP's ``<Connections>``), by the
reference simulation (:mod:`gyrostab.reference`, which couples the blocks the same way) and is
the table of docs/ARCHITECTURE.md "Signal flow" (a test keeps the two equal). Names are the
block (= SSP instance) names and the block signal names (= FMU variable names).
"""

from __future__ import annotations

__all__ = ["CONNECTIONS", "source"]

#: ``(start block, output, end block, input)`` in signal-flow order (thesis Fig 4.5).
CONNECTIONS: tuple[tuple[str, str, str, str], ...] = (
    ("wave", "tau_wave", "ship", "tau_wave"),
    ("ship", "roll", "sensor", "roll"),
    ("ship", "roll_rate", "sensor", "roll_rate"),
    ("ship", "roll_acc", "sensor", "roll_acc"),
    ("ship", "roll_rate", "gyro", "roll_rate"),
    ("ship", "roll_acc", "gyro", "roll_acc"),
    ("sensor", "roll_meas", "controller", "roll_meas"),
    ("sensor", "roll_rate_meas", "controller", "roll_rate_meas"),
    ("sensor", "precession_meas", "controller", "precession_meas"),
    ("controller", "rate_cmd", "motor", "rate_cmd"),
    ("motor", "precession", "gyro", "precession"),
    ("motor", "precession_rate", "gyro", "precession_rate"),
    ("motor", "precession", "sensor", "precession"),
    ("gyro", "tau_roll", "ship", "tau_gyro"),
    ("gyro", "added_roll_inertia", "ship", "added_inertia"),
    ("gyro", "tau_precession", "motor", "load_torque"),
)


def source(block: str, input_name: str) -> tuple[str, str]:
    """``(block, output)`` that feeds ``block.input_name``.

    Raises
    ------
    KeyError
        If no connection ends at that input.
    """
    for start, output, end, inp in CONNECTIONS:
        if end == block and inp == input_name:
            return start, output
    raise KeyError(f"wiring: no connection feeds {block}.{input_name}")
