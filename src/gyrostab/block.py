"""Block descriptors: one object per model block, used by every consumer.

A block module (``ship``, ``gyro``, ``motor``, ``sensor``, ``controller``, ``wave``) exposes
pure functions in python-control's convention and bundles them in a module constant
``BLOCK``. The FMU adapters (``fmus/``), the monolithic reference simulation
(:mod:`gyrostab.reference`) and the linear design model (:mod:`gyrostab.design`) all go
through this one descriptor, so there is exactly one implementation of each equation.

Conventions
-----------
* ``x`` is a 1-D float array of states in the order of ``state_names``; ``u`` a 1-D float
  array of inputs in the order of ``input_names``; the result of ``outputs`` is a 1-D array in
  the order of ``output_names``. Names are the FMU variable names.
* ``p`` is the block's validated :class:`~gyrostab.schema.BlockParams` record.
* All quantities are SI, angles in radians.
* Fast paths (optional): ``ContinuousBlock.stepper``, ``DiscreteBlock.sampler`` and
  ``SourceBlock.grid_outputs`` take and return Python floats, bit-identical to the array API
  (which is a thin wrapper of the same code where both exist).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ParamSpec, TypeVar, cast

import numpy as np

from .schema import BlockParams

__all__ = [
    "Advance", "ContinuousBlock", "DiscreteBlock", "NormalStream", "Sample", "SourceBlock",
    "column", "last_made",
]

Array = np.ndarray
T = TypeVar("T")
P = ParamSpec("P")

#: Scalar step of a continuous block: ``(t, x, u) -> (x(t + h), y(t + h))``, lists of floats.
Advance = Callable[[float, Sequence[float], Sequence[float]], tuple[list[float], list[float]]]
#: Scalar update of a discrete block: ``(t, x, u, rng) -> (x_next, y)``, lists of floats.
Sample = Callable[[float, Sequence[float], Sequence[float], Any], tuple[list[float], list[float]]]


def last_made(factory: Callable[P, T], size: int = 1) -> Callable[P, T]:
    """``factory(p, *args)``, remembered for the last ``size`` calls: ``p`` by identity,
    ``args`` by ``==``. The one cache of the blocks' made-once objects.

    For what a block makes once per parameter record (its fast path, a law, the constants of
    a record): a run uses one record, so the remembered value serves every step without
    hashing the frozen record (which would cost more than the step). Bounded: at most
    ``size`` entries (and so ``size`` records) are held, the least recently made dropped
    first; holding the record keeps its identity from being reused.

    Parameters
    ----------
    factory : callable ``(p, *args) -> value``
        Called with positional arguments only.
    size : int
        Entries kept (>= 1); 1 (the default) is the fastest test, several serve callers that
        alternate between a few records (a batch of runs).

    Returns
    -------
    callable
        With the signature and the docstring of ``factory`` (usable as a decorator).
    """
    if size < 1:
        raise ValueError(f"last_made: size = {size} must be >= 1")
    make: Callable[..., T] = factory  # called positionally: (p, *args)
    if size == 1:
        last: list[Any] = [None, None, None]

        def made(p: Any, *args: Any) -> T:
            if last[0] is not p or last[1] != args:
                last[0], last[1], last[2] = p, args, make(p, *args)
            return last[2]  # Any: no cast() here, a function call on every use

        return cast(Callable[P, T], functools.update_wrapper(made, factory))
    entries: list[tuple[Any, tuple[Any, ...], T]] = []  # least recently made first

    def made_of_several(p: Any, *args: Any) -> T:
        for entry in reversed(entries):
            if entry[0] is p and entry[1] == args:
                return entry[2]
        value = make(p, *args)
        entries.append((p, args, value))
        if len(entries) > size:
            del entries[0]
        return value

    return cast(Callable[P, T], functools.update_wrapper(made_of_several, factory))


def column(values: Sequence[Any]) -> Any:
    """Per-run constants of a block's law over a batch of runs (its ``*_over_runs`` form).

    One Python float when every run has the same value (a float broadcasts against the
    batch's arrays at no cost), else a float array of shape (runs,). Either gives the same
    bits in the law's arithmetic as the scalar law of each run.
    """
    first = float(values[0])
    floats = [float(v) for v in values]
    if all(v == first and (v != 0.0 or math.copysign(1.0, v) == math.copysign(1.0, first))
           for v in floats):
        return first
    return np.array(floats)


@dataclasses.dataclass(frozen=True)
class ContinuousBlock:
    """A continuous-time block ``dx/dt = f(t, x, u, p)``, ``y = g(t, x, u, p)``.

    Attributes
    ----------
    name : str
        Block name (``"ship"``); also the SSP instance name.
    params : type
        The block's :class:`BlockParams` subclass.
    state_names, input_names, output_names : tuple of str
        Signal names (FMU variable names for inputs/outputs).
    initial_state : callable ``(p) -> x0``
    derivatives : callable ``(t, x, u, p) -> dx/dt``
    outputs : callable ``(t, x, u, p) -> y``
    step : callable ``(t, x, u, p, h) -> x(t + h)``
        Advance the state over one communication step with ``u`` held constant (zero-order
        hold), as an FMU does in ``do_step``. Blocks provide an exact discretisation where the
        dynamics are linear and a sub-stepped integrator otherwise
        (:func:`gyrostab.integrate.rk4_step`).
    stepper : callable ``(p, h) -> advance`` or None
        Optional scalar fast path. ``advance(t, x, u) -> (x_next, y)`` takes the state and
        the inputs as sequences of Python floats and returns two new lists of floats: the
        state ``x(t + h)`` and the outputs ``y(t + h)``, inputs held over the step. It is
        bit-identical to ``step(t, x, u, p, h)`` followed by ``outputs(t + h, x_next, u, p)``
        and raises the same :class:`~gyrostab.errors.InputError` /
        :class:`~gyrostab.errors.ModelError` (block, variable and time in the message).
        ``stepper`` unpacks ``p``'s coefficients once; callers make one ``advance`` per
        ``(p, h)`` and keep it. ``None``: the block has only the array API.
    """

    name: str
    params: type[BlockParams]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    initial_state: Callable[[Any], Array]
    derivatives: Callable[[float, Array, Array, Any], Array]
    outputs: Callable[[float, Array, Array, Any], Array]
    step: Callable[[float, Array, Array, Any, float], Array]
    stepper: Callable[[Any, float], Advance] | None = None


@dataclasses.dataclass(frozen=True)
class DiscreteBlock:
    """A sampled block: ``x[n+1] = update(t_n, x[n], u(t_n), p, rng)``, ``y = outputs(...)``.

    The block samples its inputs at ``t_n = n * sample_period(p)`` and its output is held
    (zero-order hold) until the next sample. Random numbers (sensor noise) come only from the
    ``rng`` argument, owned by the caller: a :class:`numpy.random.Generator` or a
    :class:`NormalStream` over one (same variates, drawn ahead in blocks). Blocks draw only
    with ``rng.standard_normal(n)`` or a scalar ``rng.normal(loc, scale)``, a fixed number
    per update, so two callers seeded alike see identical noise.

    Attributes
    ----------
    name, params, state_names, input_names, output_names
        As for :class:`ContinuousBlock`.
    initial_state : callable ``(p) -> x0``
    update : callable ``(t, x, u, p, rng) -> x_next``
    outputs : callable ``(t, x, p) -> y``
        Output computed from the state after the update (no direct feedthrough besides what
        the update stored).
    sample_period : callable ``(p) -> float``
        Sampling period [s].
    sampler : callable ``(p) -> sample`` or None
        Optional scalar fast path. ``sample(t, x, u, rng) -> (x_next, y)`` takes the state
        and the inputs as sequences of Python floats and returns two new lists of floats: the
        state after the update at ``t`` and the outputs from it. It is bit-identical to
        ``update(t, x, u, p, rng)`` followed by ``outputs(t, x_next, p)``, draws the same
        variates from ``rng`` and raises the same errors. ``sampler`` unpacks ``p`` once;
        callers make one ``sample`` per ``p`` and keep it. ``None``: array API only.
    """

    name: str
    params: type[BlockParams]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    initial_state: Callable[[Any], Array]
    update: Callable[[float, Array, Array, Any, np.random.Generator], Array]
    outputs: Callable[[float, Array, Any], Array]
    sample_period: Callable[[Any], float]
    sampler: Callable[[Any], Sample] | None = None


@dataclasses.dataclass(frozen=True)
class SourceBlock:
    """A signal source with no inputs and no states: ``y = outputs(t, p)``.

    ``outputs`` must accept a scalar ``t`` (returns a 1-D array of length
    ``len(output_names)``) and may be called repeatedly; implementations cache whatever
    they precompute from ``p`` (e.g. random phases of a wave realisation).

    ``grid_outputs(p, h)``, optional, returns a callable ``t -> list of outputs`` for callers
    stepping on a uniform grid of step ``h``; it equals ``outputs(t, p)`` for every ``t``
    (to the accuracy its block documents) and is faster on the grid.
    """

    name: str
    params: type[BlockParams]
    output_names: tuple[str, ...]
    outputs: Callable[[float, Any], Array]
    grid_outputs: Callable[[Any, float], Callable[[float], list[float]]] | None = None


class NormalStream:
    """Standard normal variates of a :class:`numpy.random.Generator`, drawn ahead in blocks.

    ``standard_normal(n)`` returns the next ``n`` variates as a list of floats: the same
    sequence that calling ``generator.standard_normal(n)`` on the generator itself gives
    (numpy's Generator draws each variate from its bit stream in order and caches nothing
    between calls; tests/unit/test_sensor.py checks it across block boundaries), at a fraction
    of the per-call cost.

    :meth:`get_state` / :meth:`set_state` snapshot and restore the stream exactly in O(1):
    the current block (a list never modified in place), the position in it and the bit
    generator's state after that block.

    Parameters
    ----------
    generator : numpy.random.Generator
        Owned by the stream from now on (draw from it only through the stream).
    block : int
        Variates drawn per refill.
    """

    __slots__ = ("generator", "block", "_buffer", "_position", "_after")

    def __init__(self, generator: np.random.Generator, block: int = 3072) -> None:
        self.generator = generator
        self.block = int(block)
        self._buffer: list[float] = []
        self._position = 0
        self._after = generator.bit_generator.state

    def standard_normal(self, n: int) -> list[float]:
        """The next ``n`` standard normal variates."""
        start = self._position
        end = start + n
        if end > len(self._buffer):
            fresh = self.generator.standard_normal(max(self.block, n)).tolist()
            self._buffer = self._buffer[start:] + fresh
            self._after = self.generator.bit_generator.state
            start, end = 0, n
        self._position = end
        return self._buffer[start:end]

    def normal(self, loc: float = 0.0, scale: float = 1.0) -> float:
        """One normal variate ``loc + scale * z`` (numpy's ``Generator.normal`` formula)."""
        return loc + scale * self.standard_normal(1)[0]

    def get_state(self) -> tuple[list[float], int, Mapping[str, Any]]:
        """Exact snapshot ``(block, position, bit-generator state after the block)``."""
        return self._buffer, self._position, self._after

    def set_state(self, state: tuple[list[float], int, Mapping[str, Any]]) -> None:
        """Restore a snapshot of :meth:`get_state` (of this or another stream)."""
        self._buffer, self._position, self._after = state
        self.generator.bit_generator.state = self._after
