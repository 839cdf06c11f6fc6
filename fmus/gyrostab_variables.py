"""What the generic adapter declares of a block's variables (used by :class:`GyrostabSlave`).

:class:`VariableInfo` describes one FMI variable as the FMU builder writes it to XML;
:func:`is_tunable` says which parameters may change between steps; :func:`feedthrough_matrix`
finds the direct feedthrough that the builder (``fmus/builder``) writes to
``<ModelStructure>``; :data:`START_PARSERS` reads start values of ``modelDescription.xml``.
The registration itself is :meth:`gyrostab_slave.GyrostabSlave._register_variables`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, cast

import numpy as np

from gyrostab.block import ContinuousBlock, DiscreteBlock, SourceBlock
from gyrostab.schema import BlockParams, ParamInfo

__all__ = ["START_PARSERS", "VariableInfo", "feedthrough_matrix", "is_tunable"]


#: Relative size of the input perturbation used to detect direct feedthrough.
_PROBE_SIZE = 1e-3

#: modelDescription.xml start attribute -> Python value, by FMI type element.
START_PARSERS: dict[str, Callable[[str], object]] = {
    "Real": float,
    "Integer": int,
    "Boolean": lambda text: text.strip().lower() in ("true", "1"),
    "String": str,
}


def is_tunable(info: ParamInfo) -> bool:
    """Whether a parameter may change between communication steps.

    Real parameters are tunable, except initial conditions (``initial_*``) and the sample
    period, which only act at initialisation (a changed sample period would break the
    integer sample counter). Integer, Boolean and String parameters are structural: fixed.
    """
    if info.kind != "real":
        return False
    return not (info.name.startswith("initial_") or info.name == "sample_period")


def feedthrough_matrix(
    block: ContinuousBlock | DiscreteBlock | SourceBlock,
    params: BlockParams,
    state: Sequence[float] | np.ndarray | None = None,
    *,
    trials: int = 4,
    seed: int = 20240601,
) -> np.ndarray:
    """Which outputs depend directly on which inputs, found by probing ``outputs``.

    Only a continuous block's ``outputs(t, x, u, p)`` can depend on ``u``; a discrete block's
    output is computed from its state and a source has no inputs. A dependency can vanish at
    special points (``-n L alpha' cos alpha`` does not change with ``alpha`` when
    ``alpha' = 0``, nor with anything while the flywheel is at rest), so the probe uses
    ``trials`` random states and inputs (seeded) around ``state`` and perturbs each input.

    Parameters
    ----------
    block : ContinuousBlock, DiscreteBlock or SourceBlock
    params : BlockParams
        The parameter record to evaluate ``outputs`` with.
    state : sequence of float, optional
        Centre of the random states (default ``block.initial_state(params)``).
    trials : int
        Number of random probe points.
    seed : int
        Seed of the probe points (the result is deterministic).

    Returns
    -------
    ndarray of bool, shape (n_outputs, n_inputs)
        ``True`` where output i changes when input j changes.
    """
    n_out = len(block.output_names)
    n_in = len(getattr(block, "input_names", ()))
    depends = np.zeros((n_out, n_in), dtype=bool)
    if type(block).__name__ != "ContinuousBlock" or n_in == 0:
        return depends
    continuous = cast(ContinuousBlock, block)  # by class name: see GyrostabSlave.__init__
    rng = np.random.default_rng(seed)
    start = continuous.initial_state(params) if state is None else state
    centre = np.asarray(start, dtype=float)
    for _ in range(trials):
        x = centre + rng.normal(size=centre.shape) * (np.abs(centre) + 1.0)
        u = rng.normal(size=n_in) * 0.5
        base = np.asarray(continuous.outputs(0.0, x, u, params), dtype=float)
        for j in range(n_in):
            probe = u.copy()
            probe[j] += _PROBE_SIZE * max(1.0, abs(probe[j]))
            y = np.asarray(continuous.outputs(0.0, x, probe, params), dtype=float)
            depends[:, j] |= y != base
    return depends


class VariableInfo:
    """Description of one FMI variable of a slave (what the FMU builder writes to XML).

    Attributes
    ----------
    name : str
        FMI variable name.
    value_reference : int
        FMI value reference.
    kind : {"real", "integer", "boolean", "string"}
    causality : {"parameter", "input", "output", "local"}
    variability : {"fixed", "tunable", "continuous", "discrete"}
    unit : str
        SI unit in FMI notation, ``""`` if dimensionless or not a Real.
    description : str
    start : object or None
        Start value (parameters and inputs), ``None`` for calculated variables.
    minimum, maximum : float or None
        Range of a parameter.
    """

    name: str
    value_reference: int
    kind: str
    causality: str
    variability: str
    unit: str
    description: str
    start: object
    minimum: float | None
    maximum: float | None

    __slots__ = (
        "name",
        "value_reference",
        "kind",
        "causality",
        "variability",
        "unit",
        "description",
        "start",
        "minimum",
        "maximum",
    )

    def __init__(self, **fields: Any) -> None:
        for key in self.__slots__:
            setattr(self, key, fields.get(key))

    def __repr__(self) -> str:
        return f"VariableInfo({self.name!r}, vr={self.value_reference}, {self.causality})"
