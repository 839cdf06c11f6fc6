"""gyrostab: pure models of a ship-roll + single-gimbal gyrostabilizer test rig.

The package implements every block of the thesis rig (wave source, ship roll, gyro, precession
motor, sensors, controller) as pure numpy/scipy/python-control functions, a monolithic
reference simulation and the analyses of the thesis. It never imports pythonfmu or fmpy.

SI units and radians inside; rpm and degrees only at the edges (:mod:`gyrostab.units`).

The block registry is here, once: :data:`BLOCK_NAMES` (the six blocks in signal-flow order:
the SSP's instance names, the fields of :class:`gyrostab.parameters.SystemParams`),
:func:`block_module`, :func:`block_descriptor` (a block's ``BLOCK``, the types of
:mod:`gyrostab.block`) and
:func:`blocks`. Everything that goes through every block (parameters, the reference, the FMU
builder and adapter, the benches) asks these, never ``gyrostab.<name>`` by a computed name.
"""

from __future__ import annotations

from types import ModuleType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .block import ContinuousBlock, DiscreteBlock, SourceBlock

__version__ = "0.1.0"

__all__ = ["BLOCK_NAMES", "block_descriptor", "block_module", "blocks"]

#: The six blocks, in signal-flow order.
BLOCK_NAMES: tuple[str, ...] = ("wave", "ship", "gyro", "motor", "sensor", "controller")


def block_module(name: str) -> ModuleType:
    """The module ``gyrostab.<name>`` of block ``name`` (imported on first use).

    Raises
    ------
    gyrostab.errors.ParameterError
        If ``name`` is not one of :data:`BLOCK_NAMES` (block ``"gyrostab"``, name ``"block"``).
    """
    # The six imports, explicit (the import graph sees them); here, not at the top, so that
    # ``import gyrostab`` stays cheap and a block module may import ``gyrostab`` itself.
    from . import controller, gyro, motor, sensor, ship, wave

    modules = {"wave": wave, "ship": ship, "gyro": gyro, "motor": motor, "sensor": sensor,
               "controller": controller}
    try:
        return modules[name]
    except (KeyError, TypeError):
        from .errors import ParameterError

        raise ParameterError("gyrostab", "block", name, "unknown block; expected one of "
                             + ", ".join(BLOCK_NAMES)) from None


def block_descriptor(name: str) -> ContinuousBlock | DiscreteBlock | SourceBlock:
    """The descriptor ``BLOCK`` of block ``name`` (:mod:`gyrostab.block`).

    Raises
    ------
    gyrostab.errors.ParameterError
        If ``name`` is not one of :data:`BLOCK_NAMES`.
    """
    descriptor: ContinuousBlock | DiscreteBlock | SourceBlock = block_module(name).BLOCK
    return descriptor


def blocks() -> dict[str, ContinuousBlock | DiscreteBlock | SourceBlock]:
    """``{name: BLOCK}`` of the six blocks, in signal-flow order."""
    return {name: block_descriptor(name) for name in BLOCK_NAMES}
