"""Results of the reference simulation: recorded signals of one run or of a batch.

Names are ``"<block>.<output>"`` in signal-flow order (:func:`signal_names`); values at a
recording instant t_k are the continuous outputs at t_k and the discrete outputs after their
update at t_k (see :mod:`gyrostab.reference`).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
from collections.abc import Iterator

import numpy as np

_NAME = "reference"
CONTINUOUS_BLOCKS: tuple[str, ...] = ("ship", "gyro", "motor")
DISCRETE_BLOCKS: tuple[str, ...] = ("sensor", "controller")
#: Integer time resolution [s] used to place sample and record instants exactly.
TICK = 1e-9


def signal_names() -> tuple[str, ...]:
    """All recorded signal names, ``"<block>.<output>"`` in signal-flow order."""
    from .. import blocks

    names: list[str] = []
    for name, descriptor in blocks().items():
        names.extend(f"{name}.{out}" for out in descriptor.output_names)
    return tuple(names)


# --------------------------------------------------------------------------- results
class _SignalLookup:
    """``result["ship.roll"]`` / ``result["time"]`` for the result records below."""

    time: np.ndarray
    signals: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time":
            return self.time
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(
                f"{name!r} is not a recorded signal; known: {', '.join(self.signals)}"
            ) from None


@dataclasses.dataclass
class Result(_SignalLookup):
    """Time series of one simulation (a :class:`gyrostab.recorded.RecordedRun`).

    Attributes
    ----------
    time : ndarray, shape (n,)
        Recording instants [s].
    signals : dict of str to ndarray
        ``"<block>.<output>"`` → values at ``time`` (SI units).
    engine : str
        ``"oracle"`` or ``"fast"`` (:func:`gyrostab.reference.simulate`).
    stats : dict
        ``wall_time`` [s], ``n_intervals``, ``n_rhs`` (oracle) / ``n_fallback_steps`` (fast).
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    engine: str = "oracle"
    stats: dict[str, float] = dataclasses.field(default_factory=dict)

    @property
    def method(self) -> str:
        """Deprecated name of :attr:`engine` (kept for one release)."""
        return self.engine

    def __contains__(self, name: object) -> bool:
        return name == "time" or name in self.signals

    def __iter__(self) -> Iterator[str]:
        return iter(self.signals)

    @property
    def names(self) -> tuple[str, ...]:
        """Recorded signal names (without ``time``)."""
        return tuple(self.signals)

    @property
    def meta(self) -> dict[str, object]:
        """``{"engine": ..., **stats}``: what made the run."""
        return {"engine": self.engine, **self.stats}

    @property
    def wall_time(self) -> float:
        """Wall-clock time of the run [s] (``stats["wall_time"]``, NaN if not measured)."""
        return float(self.stats.get("wall_time", math.nan))

    def to_structured(self) -> np.ndarray:
        """The result as a numpy structured array (``time`` first), fmpy's result layout."""
        dtype = [("time", float)] + [(name, float) for name in self.signals]
        out = np.empty(self.time.size, dtype=dtype)
        out["time"] = self.time
        for name, values in self.signals.items():
            out[name] = values
        return out

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write a CSV in fmpy's layout: header ``time,<instance>.<variable>,...``."""
        names = list(self.signals)
        columns = [self.time] + [self.signals[n] for n in names]
        with open(path, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["time", *names])
            for row in zip(*columns, strict=True):
                writer.writerow([repr(float(v)) for v in row])


@dataclasses.dataclass
class BatchResult(_SignalLookup):
    """Time series of a batch of simulations on a common time grid.

    Attributes
    ----------
    time : ndarray, shape (n_samples,)
    signals : dict of str to ndarray, shape (n_runs, n_samples)
    stats : dict
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    stats: dict[str, float] = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return next(iter(self.signals.values())).shape[0] if self.signals else 0

    def run(self, index: int) -> Result:
        """Run ``index`` as a :class:`Result`."""
        return Result(
            time=self.time,
            signals={k: v[index] for k, v in self.signals.items()},
            engine="fast",
            stats=dict(self.stats),
        )
