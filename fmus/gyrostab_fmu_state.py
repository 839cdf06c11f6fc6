"""FMU state of the generic adapter: ``fmi2GetFMUstate`` / ``SetFMUstate`` / (de)serialise.

A snapshot holds ALL hidden state of a slave (block state, inputs, outputs, parameters, RNG
stream state, sample index, time); mutable containers are copied on get and on set, so a
snapshot is never aliased by the running instance and can be restored any number of times.
Serialisation pickles the snapshot.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from gyrostab.block import NormalStream

__all__ = ["STATE_ATTRIBUTES", "FmuStateSnapshots"]

# Attributes copied by fmi2GetFMUstate / restored by fmi2SetFMUstate.
STATE_ATTRIBUTES = (
    "_param_values",
    "_params",
    "_init_values",
    "_params_dirty",
    "_state",
    "_inputs",
    "_outputs",
    "_outputs_stale",
    "_rng",
    "_sample_index",
    "_time",
    "_start_time",
    "_initialized",
    "_failure",
    "_bad_input",
    "_pending",
    "_feedthrough",
)


class FmuStateSnapshots:
    """Mixin of :class:`gyrostab_slave.GyrostabSlave`: the FMU state callbacks of pythonfmu."""

    # set by the slave (gyrostab_slave.GyrostabSlave)
    _kind: str
    _initialized: bool
    _period: float
    _rng: NormalStream | None

    #: Mutable containers among STATE_ATTRIBUTES: copied on get AND on set, so a snapshot
    #: is never aliased by the running instance and can be restored any number of times.
    _COPIED: ClassVar[dict[str, Callable[[Any], Any]]] = {
        "_param_values": dict,
        "_init_values": dict,
        "_state": list,
        "_inputs": list,
        "_outputs": list,
    }

    def _get_fmu_state(self) -> dict[str, Any]:
        """Snapshot of ALL hidden state (FMI ``fmi2GetFMUstate``).

        Containers are copied, immutable values (the frozen Params record, floats, tuples)
        shared; the RNG is kept as its :meth:`NormalStream.get_state` (block, position, bit
        generator state: exact).
        This costs a few microseconds, against ~40 us for pickling (mostly the
        ``Generator``); pickling happens only when the state is serialised.
        """
        copied = self._COPIED
        snapshot = {
            name: copied[name](getattr(self, name)) if name in copied else getattr(self, name)
            for name in STATE_ATTRIBUTES
            if name != "_rng"
        }
        snapshot["_rng"] = None if self._rng is None else self._rng.get_state()
        if self._kind == "discrete" and self._initialized:
            snapshot["_period"] = self._period
        return snapshot

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        """Restore a snapshot taken by :meth:`_get_fmu_state` (``fmi2SetFMUstate``)."""
        copied = self._COPIED
        for name, value in state.items():
            if name == "_rng":
                if value is None:
                    self._rng = None
                else:
                    if self._rng is None:
                        self._rng = NormalStream(np.random.default_rng(0))
                    self._rng.set_state(value)
            else:
                setattr(self, name, copied[name](value) if name in copied else value)

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        """Serialise a snapshot (``fmi2SerializeFMUstate``): one pickle."""
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        """Inverse of :meth:`_fmu_state_to_bytes` (``fmi2DeSerializeFMUstate``)."""
        return pickle.loads(bytes(state))
