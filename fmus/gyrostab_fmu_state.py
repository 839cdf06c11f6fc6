"""FMU state of the generic adapter: the snapshot ``fmi2GetFMUstate`` takes and its bytes.

A snapshot holds ALL hidden state of a slave (block state, inputs, outputs, parameters, RNG
stream state, sample index, time); mutable containers are copied on get and on set, so a
snapshot is never aliased by the running instance and can be restored any number of times.
Serialisation pickles the snapshot.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable
from typing import Any

import numpy as np

from gyrostab.block import NormalStream

__all__ = ["STATE_ATTRIBUTES", "restore", "snapshot", "state_from_bytes", "state_to_bytes"]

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

#: Mutable containers among STATE_ATTRIBUTES: copied on get AND on set, so a snapshot
#: is never aliased by the running instance and can be restored any number of times.
_COPIED: dict[str, Callable[[Any], Any]] = {
    "_param_values": dict,
    "_init_values": dict,
    "_state": list,
    "_inputs": list,
    "_outputs": list,
}


def snapshot(slave: Any) -> dict[str, Any]:
    """Snapshot of ALL hidden state of ``slave`` (FMI ``fmi2GetFMUstate``).

    Containers are copied, immutable values (the frozen Params record, floats, tuples)
    shared; the RNG is kept as its :meth:`NormalStream.get_state` (block, position, bit
    generator state: exact). This costs a few microseconds, against ~40 us for pickling
    (mostly the ``Generator``); pickling happens only when the state is serialised.
    """
    copied = _COPIED
    state = {
        name: copied[name](getattr(slave, name)) if name in copied else getattr(slave, name)
        for name in STATE_ATTRIBUTES
        if name != "_rng"
    }
    state["_rng"] = None if slave._rng is None else slave._rng.get_state()
    if slave._kind == "discrete" and slave._initialized:
        state["_period"] = slave._period
    return state


def restore(slave: Any, state: dict[str, Any]) -> None:
    """Restore a :func:`snapshot` into ``slave`` (``fmi2SetFMUstate``)."""
    copied = _COPIED
    for name, value in state.items():
        if name == "_rng":
            if value is None:
                slave._rng = None
            else:
                if slave._rng is None:
                    slave._rng = NormalStream(np.random.default_rng(0))
                slave._rng.set_state(value)
        else:
            setattr(slave, name, copied[name](value) if name in copied else value)


def state_to_bytes(state: dict[str, Any]) -> bytes:
    """Serialise a snapshot (``fmi2SerializeFMUstate``): one pickle."""
    return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)


def state_from_bytes(state: bytes) -> dict[str, Any]:
    """Inverse of :func:`state_to_bytes` (``fmi2DeSerializeFMUstate``)."""
    return pickle.loads(bytes(state))
