"""The scalar fast path of a block as the adapter calls it in ``do_step``.

Each function returns the block's own fast path (``ContinuousBlock.stepper``,
``DiscreteBlock.sampler``, ``SourceBlock.grid_outputs``) when it has one, else the same
contract made from its array API (state and inputs converted to arrays per call, results to
lists of floats; the same arithmetic, so the same bits). The adapter makes one per parameter
record and step size and keeps it (:meth:`gyrostab_slave.GyrostabSlave.do_step`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from gyrostab.block import ContinuousBlock, DiscreteBlock, SourceBlock
from gyrostab.schema import BlockParams

if TYPE_CHECKING:
    from gyrostab.block import Advance, Sample

__all__ = ["grid_for", "sampler_for", "stepper_for"]


def stepper_for(block: ContinuousBlock, p: BlockParams, h: float) -> Advance:
    """``advance(t, x, u) -> (x(t + h), y(t + h))`` of a continuous block for ``(p, h)``."""
    if block.stepper is not None:
        return block.stepper(p, h)
    step, outputs = block.step, block.outputs

    def advance(
        t: float, x: Sequence[float], u: Sequence[float]
    ) -> tuple[list[float], list[float]]:
        inputs = np.array(u)
        x_next = step(t, np.array(x), inputs, p, h)
        y = outputs(t + h, x_next, inputs, p)
        return np.asarray(x_next, dtype=float).tolist(), np.asarray(y, dtype=float).tolist()

    return advance


def sampler_for(block: DiscreteBlock, p: BlockParams) -> Sample:
    """``sample(t, x, u, rng) -> (x_next, y)`` of a discrete block for ``p``."""
    if block.sampler is not None:
        return block.sampler(p)
    update, outputs = block.update, block.outputs

    def sample(
        t: float, x: Sequence[float], u: Sequence[float], rng: Any
    ) -> tuple[list[float], list[float]]:
        x_next = update(t, np.array(x), np.array(u), p, rng)
        y = outputs(t, x_next, p)
        return np.asarray(x_next, dtype=float).tolist(), np.asarray(y, dtype=float).tolist()

    return sample


def grid_for(block: SourceBlock, p: BlockParams, h: float) -> Callable[[float], list[float]]:
    """``t -> y(t)`` of a source for ``(p, h)``: its grid synthesis if it has one."""
    if block.grid_outputs is not None:
        return block.grid_outputs(p, h)
    outputs = block.outputs
    return lambda time: np.asarray(outputs(time, p), dtype=float).tolist()
