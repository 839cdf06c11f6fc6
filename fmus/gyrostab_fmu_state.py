"""FMU state of the generic adapter: the snapshot ``fmi2GetFMUstate`` takes and its bytes.

A snapshot (:class:`FmuState`) holds ALL hidden state of a slave (block state, inputs,
outputs, parameters, RNG stream state, sample index, time) and says whose it is (model name,
block, GUID of the FMU's ``modelDescription.xml``); mutable containers are copied on get and
on set, so a snapshot is never aliased by the running instance and can be restored any number
of times.

Serialised, a state is **data, never code**: version 1 of the format is

=========  ======  ===================================================================
offset     bytes   content
=========  ======  ===================================================================
0          19      :data:`MAGIC` ``b"GYROSTAB-FMU-STATE\\n"``
19         4       format version, unsigned little-endian (:data:`VERSION` = 1)
23         8       length of the payload in bytes, unsigned little-endian
31         4       CRC-32 of the payload (``zlib.crc32``), unsigned little-endian
35         length  payload: one UTF-8 JSON object ``{"model", "block", "guid", "values"}``
=========  ======  ===================================================================

``values`` maps each attribute of :data:`STATE_ATTRIBUTES` (plus ``_period`` of an
initialised discrete block) to plain JSON: numbers (floats written with ``repr``, so they
read back bit for bit; ``NaN`` / ``Infinity`` as Python's :mod:`json` writes them), strings,
booleans, ``null``, lists and objects; the parameter record as its fields, the RNG stream as
``{"buffer", "position", "after"}`` (numpy's bit-generator state). :func:`state_from_bytes`
checks the container (magic, version, length, checksum, JSON), :func:`check` every value
against the receiving slave (model, GUID, attribute names, types, lengths, the parameter
record through its own validation, the bit-generator state through numpy's); anything else
is refused with :class:`FmuStateError`, whose message says why.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from typing import Any

import numpy as np

from gyrostab.block import NormalStream
from gyrostab.errors import GyrostabError

__all__ = [
    "MAGIC",
    "STATE_ATTRIBUTES",
    "VERSION",
    "FmuState",
    "FmuStateError",
    "check",
    "restore",
    "snapshot",
    "state_from_bytes",
    "state_to_bytes",
]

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
_COPIED = {"_param_values": dict, "_init_values": dict, "_state": list, "_inputs": list,
           "_outputs": list}

MAGIC = b"GYROSTAB-FMU-STATE\n"
VERSION = 1
_HEADER = struct.Struct("<IQI")  # version, payload length, CRC-32 of the payload
_BOOLEANS = ("_params_dirty", "_outputs_stale", "_initialized", "_pending", "_feedthrough")


class FmuStateError(GyrostabError, ValueError):
    """A serialised FMU state that is not a valid state of the receiving FMU."""


class FmuState:
    """One snapshot: whose it is and the values of :data:`STATE_ATTRIBUTES`.

    Attributes
    ----------
    model, block, guid : str
        The FMU model name (``"Ship"``), block name and GUID of the slave it was taken from.
    values : dict
        Attribute name -> value, in the slave's own representation.
    checked : bool
        True when the values are known to fit a slave of ``model`` (a snapshot taken by
        :func:`snapshot`, or one that passed :func:`check`).
    refused : str or None
        Why :func:`state_from_bytes` could not read the bytes (pythonfmu's binary calls it
        and cannot report an error: the refusal is reported when the state is set).
    """

    __slots__ = ("model", "block", "guid", "values", "checked", "refused")

    def __init__(self, model: str, block: str, guid: str, values: dict[str, Any], *,
                 checked: bool, refused: str | None = None) -> None:
        self.model, self.block, self.guid = model, block, guid
        self.values, self.checked, self.refused = values, checked, refused

    def __repr__(self) -> str:
        return f"FmuState({self.model!r}, guid={self.guid!r}, checked={self.checked})"


def identity(slave: Any) -> tuple[str, str, str]:
    """``(model, block, guid)`` of a slave: what a state of it carries."""
    return type(slave).__name__, slave.block.name, slave._fmu_guid


def snapshot(slave: Any) -> FmuState:
    """Snapshot of ALL hidden state of ``slave`` (FMI ``fmi2GetFMUstate``).

    Containers are copied, immutable values (the frozen Params record, floats, tuples)
    shared; the RNG is kept as its :meth:`NormalStream.get_state` (block, position, bit
    generator state: exact). This costs a few microseconds; the conversion to bytes happens
    only when the state is serialised.
    """
    copied = _COPIED
    values = {
        name: copied[name](getattr(slave, name)) if name in copied else getattr(slave, name)
        for name in STATE_ATTRIBUTES
        if name != "_rng"
    }
    values["_rng"] = None if slave._rng is None else slave._rng.get_state()
    if slave._kind == "discrete" and slave._initialized:
        values["_period"] = slave._period
    return FmuState(*identity(slave), values, checked=True)


def restore(slave: Any, state: FmuState) -> None:
    """Restore ``state`` into ``slave`` (``fmi2SetFMUstate``).

    Raises
    ------
    FmuStateError
        ``state`` is not a state of this FMU (another model or GUID, values that do not fit
        it, or bytes :func:`state_from_bytes` refused); the slave is then unchanged.
    """
    if type(state).__name__ != "FmuState":  # by name: a re-imported module has its own class
        raise FmuStateError(f"not an FMU state: {type(state).__name__}")
    if state.refused is not None:
        raise FmuStateError(state.refused)
    _check_identity(slave, state)
    values = state.values if state.checked else check(slave, state).values
    copied = _COPIED
    for name, value in values.items():
        if name == "_rng":
            if value is None:
                slave._rng = None
            else:
                if slave._rng is None:
                    slave._rng = NormalStream(np.random.default_rng(0))
                slave._rng.set_state(value)
        else:
            setattr(slave, name, copied[name](value) if name in copied else value)


# ---------------------------------------------------------------------------- bytes
def state_to_bytes(state: FmuState) -> bytes:
    """Serialise a snapshot (``fmi2SerializeFMUstate``): the format of the module docstring."""
    values: dict[str, Any] = {}
    for name, value in state.values.items():
        if name == "_params":
            value = value.to_dict()
        elif name == "_rng" and value is not None:
            buffer, position, after = value
            value = {"buffer": [float(x) for x in buffer], "position": int(position),
                     "after": after}
        elif name in ("_state", "_inputs", "_outputs"):
            value = [float(x) for x in value]
        elif name in ("_time", "_start_time", "_period"):
            value = float(value)
        values[name] = value
    document = {"model": state.model, "block": state.block, "guid": state.guid,
                "values": values}
    payload = json.dumps(document, separators=(",", ":")).encode("utf-8")
    return MAGIC + _HEADER.pack(VERSION, len(payload), zlib.crc32(payload)) + payload


def state_from_bytes(data: bytes) -> FmuState:
    """Read bytes of :func:`state_to_bytes` (``fmi2DeSerializeFMUstate``); never runs code.

    The result is not yet checked against a slave (:func:`check`, or :func:`restore` does).

    Raises
    ------
    FmuStateError
        Empty, truncated, corrupted or foreign bytes, another format version, or a payload
        that is not the JSON object of the format.
    """
    data = bytes(data)
    start = len(MAGIC) + _HEADER.size
    if not data:
        raise FmuStateError("empty FMU state (0 bytes)")
    if not data.startswith(MAGIC[: len(data)]) or (len(data) >= len(MAGIC)
                                                    and not data.startswith(MAGIC)):
        raise FmuStateError(
            f"not a gyrostab FMU state ({len(data)} bytes starting {data[:8]!r}; "
            f"expected {MAGIC!r})"
        )
    if len(data) < start:
        raise FmuStateError(f"truncated FMU state: {len(data)} bytes, the header alone has "
                            f"{start}")
    version, length, crc = _HEADER.unpack_from(data, len(MAGIC))
    if version != VERSION:
        raise FmuStateError(f"FMU state format version {version}; this FMU reads version "
                            f"{VERSION}")
    payload = data[start:]
    if len(payload) != length:
        what = "truncated" if len(payload) < length else "trailing bytes after the"
        raise FmuStateError(f"{what} FMU state: the header announces {length} bytes of "
                            f"payload, {len(payload)} follow it")
    if zlib.crc32(payload) != crc:
        raise FmuStateError("corrupted FMU state: the payload's CRC-32 does not match")
    try:
        document = json.loads(payload.decode("utf-8"))
    except (ValueError, RecursionError) as error:
        raise FmuStateError(f"corrupted FMU state: the payload is not JSON ({error})") from None
    if not isinstance(document, dict) or set(document) != {"model", "block", "guid", "values"}:
        raise FmuStateError("corrupted FMU state: the payload is not a "
                            "{model, block, guid, values} object")
    model, block, guid, values = (document[k] for k in ("model", "block", "guid", "values"))
    if not all(isinstance(x, str) for x in (model, block, guid)) or not isinstance(values, dict):
        raise FmuStateError("corrupted FMU state: model, block and guid must be strings, "
                            "values an object")
    return FmuState(model, block, guid, values, checked=False)


# ---------------------------------------------------------------------------- checks
def _check_identity(slave: Any, state: FmuState) -> None:
    model, block, guid = identity(slave)
    if state.model != model or state.block != block:
        raise FmuStateError(f"the FMU state is a state of {state.model or '?'} (block "
                            f"{state.block!r}), not of {model}")
    if state.guid != guid:
        raise FmuStateError(f"the FMU state belongs to another build of {model}: "
                            f"GUID {state.guid!r}, this FMU's is {guid!r}")


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FmuStateError(f"FMU state value {name} = {value!r:.60}: not a number")
    return float(value)


def _numbers(name: str, value: Any, length: int | None) -> list[float]:
    if not isinstance(value, list):
        raise FmuStateError(f"FMU state value {name}: not a list")
    if length is not None and len(value) != length:
        raise FmuStateError(f"FMU state value {name} has {len(value)} entries, "
                            f"this FMU has {length}")
    return [_number(f"{name}[{i}]", x) for i, x in enumerate(value)]


def _parameter_values(slave: Any, name: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict) or set(value) != set(slave.params_class.names()):
        raise FmuStateError(f"FMU state value {name}: not this block's parameters")
    for key, item in value.items():
        if not isinstance(item, (bool, int, float, str)):
            raise FmuStateError(f"FMU state value {name}[{key!r}] = {item!r:.60}: "
                                "not a number, boolean or string")
    return dict(value)


def check(slave: Any, state: FmuState) -> FmuState:
    """``state`` (read by :func:`state_from_bytes`) checked against ``slave``.

    Returns
    -------
    FmuState
        A checked snapshot in the slave's own representation.

    Raises
    ------
    FmuStateError
        Another model or GUID, a missing or unknown attribute, a value of the wrong type or
        length, an invalid parameter record or bit-generator state.
    """
    if state.refused is not None:
        raise FmuStateError(state.refused)
    _check_identity(slave, state)
    raw = state.values
    expected = set(STATE_ATTRIBUTES)
    if slave._kind == "discrete" and raw.get("_initialized") is True:
        expected.add("_period")
    if set(raw) != expected:
        extra, missing = sorted(set(raw) - expected), sorted(expected - set(raw))
        raise FmuStateError(f"FMU state values do not fit this FMU (unknown: "
                            f"{', '.join(extra) or '-'}; missing: {', '.join(missing) or '-'})")
    values: dict[str, Any] = {}
    for name in _BOOLEANS:
        if not isinstance(raw[name], bool):
            raise FmuStateError(f"FMU state value {name} = {raw[name]!r:.60}: "
                                "not a boolean")
        values[name] = raw[name]
    values["_param_values"] = _parameter_values(slave, "_param_values", raw["_param_values"])
    values["_init_values"] = _parameter_values(slave, "_init_values", raw["_init_values"])
    record = _parameter_values(slave, "_params", raw["_params"])
    try:
        values["_params"] = slave.params_class.from_dict(record)
    except (GyrostabError, TypeError, ValueError) as error:
        raise FmuStateError(f"FMU state parameter record refused: {error}") from None
    values["_state"] = _numbers("_state", raw["_state"], len(slave._state))
    values["_inputs"] = _numbers("_inputs", raw["_inputs"], len(slave.input_names))
    values["_outputs"] = _numbers("_outputs", raw["_outputs"], len(slave.output_names))
    values["_time"] = _number("_time", raw["_time"])
    values["_start_time"] = _number("_start_time", raw["_start_time"])
    if "_period" in raw:
        values["_period"] = _number("_period", raw["_period"])
    index = raw["_sample_index"]
    if isinstance(index, bool) or not isinstance(index, int):
        raise FmuStateError(f"FMU state value _sample_index = {index!r:.60}: "
                            "not an integer")
    values["_sample_index"] = index
    failure = raw["_failure"]
    if failure is not None and not isinstance(failure, str):
        raise FmuStateError("FMU state value _failure: not a string")
    values["_failure"] = failure
    bad = raw["_bad_input"]
    if bad is not None:
        if (not isinstance(bad, list) or len(bad) != 2 or bad[0] not in slave.input_names):
            raise FmuStateError("FMU state value _bad_input: not [input, value]")
        bad = (bad[0], _number("_bad_input", bad[1]))
    values["_bad_input"] = bad
    values["_rng"] = _rng_state(raw["_rng"])
    return FmuState(state.model, state.block, state.guid, values, checked=True)


def _rng_state(value: Any) -> tuple[list[float], int, dict[str, Any]] | None:
    """The stream state ``(buffer, position, bit-generator state)`` of a serialised RNG."""
    if value is None:
        return None
    if not isinstance(value, dict) or set(value) != {"buffer", "position", "after"}:
        raise FmuStateError("FMU state value _rng: not a random stream state")
    buffer = _numbers("_rng.buffer", value["buffer"], None)
    position, after = value["position"], value["after"]
    if (isinstance(position, bool) or not isinstance(position, int)
            or not 0 <= position <= len(buffer)):
        raise FmuStateError(f"FMU state value _rng.position = {position!r:.60}: "
                            f"not an index into its buffer of {len(buffer)}")
    generator = np.random.default_rng(0).bit_generator
    if not isinstance(after, dict) or after.get("bit_generator") != type(generator).__name__:
        raise FmuStateError(f"FMU state value _rng.after: not a "
                            f"{type(generator).__name__} state")
    try:
        generator.state = after  # numpy validates every field
    except (TypeError, ValueError, KeyError, OverflowError) as error:
        raise FmuStateError(f"FMU state value _rng.after refused: {error}") from None
    if any(not math.isfinite(x) for x in buffer):
        raise FmuStateError("FMU state value _rng.buffer: non-finite variate")
    return buffer, position, after
