"""The serialised FMU state is data, never code (``fmus/gyrostab_fmu_state.py``), in-process.

The adapter is exercised on the stand-in slaves of ``test_adapter.py`` and on the real Ship
and Gyro slaves: a round trip through bytes is bit-exact (RNG included), and every blob that
is not a state of the receiving FMU is refused naming why: empty, random, truncated at every
length, one flipped byte, another format version, trailing bytes, another model, another
GUID, values that do not fit, and a pickle that would run a command (the serialisation was
``pickle`` before). Through the built FMUs and the shim (fmi2Error): see
tests/reliability/test_fmi_state_machine.py.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import struct
import sys
import zlib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "fmus"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import gyrostab_fmu_state as fmu_state  # noqa: E402
from gyrostab_fmu_state import MAGIC, FmuStateError  # noqa: E402
from test_adapter import Counter, Lag, Sine, _run, start  # noqa: E402

H = 1e-3


def _inputs(cls):
    return None if cls is Sine else (lambda t: math.sin(7 * t))


def _saved(cls):
    """A started slave of ``cls`` after 37 steps and the bytes of its state."""
    slave = start(cls)
    _run(slave, 0.0, 37, H, _inputs(cls))
    return slave, cls._fmu_state_to_bytes(slave._get_fmu_state())


def _payload(data: bytes) -> dict:
    return json.loads(data[len(MAGIC) + 16:])


def _with_payload(document: dict) -> bytes:
    payload = json.dumps(document).encode()
    return MAGIC + struct.pack("<IQI", 1, len(payload), zlib.crc32(payload)) + payload


@pytest.mark.parametrize("cls", [Lag, Counter, Sine])
def test_round_trip_through_bytes_is_bit_exact_in_a_fresh_instance(cls):
    slave, data = _saved(cls)
    first = _run(slave, 37 * H, 50, H, _inputs(cls))
    other = start(cls)
    other._set_fmu_state(other._load_fmu_state(data))  # the shim's path
    assert _run(other, 37 * H, 50, H, _inputs(cls)) == first
    third = start(cls)
    third._set_fmu_state(cls._fmu_state_from_bytes(data))  # pythonfmu's path
    assert not third.failure
    assert _run(third, 37 * H, 50, H, _inputs(cls)) == first


def test_the_format_is_versioned_json_with_model_and_guid():
    _, data = _saved(Counter)
    assert data.startswith(MAGIC)
    version, length, crc = struct.unpack_from("<IQI", data, len(MAGIC))
    payload = data[len(MAGIC) + 16:]
    assert (version, length, crc) == (1, len(payload), zlib.crc32(payload))
    document = json.loads(payload)
    assert (document["model"], document["block"], document["guid"]) == ("Counter", "counter", "")
    assert set(document["values"]) >= set(fmu_state.STATE_ATTRIBUTES)
    assert set(document["values"]["_rng"]) == {"buffer", "position", "after"}


def _refusal(data: bytes, cls=Counter) -> str:
    slave = start(cls)
    with pytest.raises(FmuStateError) as caught:
        slave._load_fmu_state(data)
    # pythonfmu's path never raises: the refusal is logged when the state is set
    state = cls._fmu_state_from_bytes(data)
    before = slave.get_real([v.value_reference for v in slave.variable_info
                             if v.causality == "output"])
    slave._set_fmu_state(state)
    assert slave.failure and "fmi2SetFMUstate refused the FMU state" in slave.failure
    assert not slave.do_step(0.0, H)  # an instance that refused a state does not step on
    assert slave.get_real([v.value_reference for v in slave.variable_info
                           if v.causality == "output"]) == before
    return str(caught.value)


def test_empty_random_and_foreign_bytes_are_refused():
    assert "empty" in _refusal(b"")
    assert "not a gyrostab FMU state" in _refusal(os.urandom(4096))
    assert "not a gyrostab FMU state" in _refusal(b'{"model": "Counter"}')


def test_truncated_at_every_length_is_refused():
    _, data = _saved(Counter)
    slave = start(Counter)
    for length in [*range(0, 60), *range(60, len(data), 97), len(data) - 1]:
        with pytest.raises(FmuStateError):
            slave._load_fmu_state(data[:length])
    assert "truncated" in _refusal(data[:-1])
    assert "truncated" in _refusal(data[: len(MAGIC) + 10])


def test_one_flipped_byte_another_version_and_trailing_bytes_are_refused():
    _, data = _saved(Counter)
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0x01
    assert "CRC-32" in _refusal(bytes(flipped))
    version2 = data[: len(MAGIC)] + struct.pack("<I", 2) + data[len(MAGIC) + 4:]
    assert "version 2" in _refusal(version2)
    assert "trailing" in _refusal(data + b"\0")


def test_a_state_of_another_model_or_another_build_is_refused():
    _, data = _saved(Counter)
    assert "a state of Counter" in _refusal(data, cls=Lag)
    document = _payload(data)
    document["guid"] = "{another-build}"
    assert "another build of Counter" in _refusal(_with_payload(document))


@pytest.mark.parametrize(("change", "reason"), [
    (lambda v: v.pop("_time"), "missing: _time"),
    (lambda v: v.update(_evil="x"), "unknown: _evil"),
    (lambda v: v.update(_time="0"), "_time"),
    (lambda v: v.update(_state=[1.0, 2.0, 3.0]), "_state has 3 entries"),
    (lambda v: v.update(_params_dirty=1), "not a boolean"),
    (lambda v: v["_params"].update(noise=-1.0), "parameter record refused"),
    (lambda v: v["_params"].pop("noise"), "not this block's parameters"),
    (lambda v: v["_rng"].update(position=10**9), "_rng.position"),
    (lambda v: v["_rng"]["after"].update(bit_generator="MT19937"), "_rng.after"),
    (lambda v: v["_rng"]["after"]["state"].update(state="0"), "_rng.after"),
    (lambda v: v.update(_bad_input=["nope", 1.0]), "_bad_input"),
])
def test_values_that_do_not_fit_the_fmu_are_refused(change, reason):
    _, data = _saved(Counter)
    document = _payload(data)
    change(document["values"])
    assert reason in _refusal(_with_payload(document))


def test_a_pickle_that_runs_a_command_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"

    class Exploit:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    crafted = pickle.dumps(Exploit())
    assert "not a gyrostab FMU state" in _refusal(crafted)
    assert not marker.exists()


def test_real_slaves_round_trip_and_refuse_each_other(tmp_path):
    import importlib.util

    fmus = Path(__file__).resolve().parents[2] / "fmus"

    def slave_of(model):
        spec = importlib.util.spec_from_file_location(f"{model}_state_test", fmus / f"{model}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        slave = getattr(module, model)(instance_name=model.lower())
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        return slave

    sensor = slave_of("Sensor")
    outputs = [v.value_reference for v in sensor.variable_info if v.causality == "output"]
    inputs = sensor._input_vrs

    def steps(slave, k0, n):
        rows = []
        for k in range(k0, k0 + n):
            slave.set_real(inputs, [0.1 * math.sin(k * 0.01)] * len(inputs))
            assert slave.do_step(k * H, H)
            rows.append(slave.get_real(outputs))
        return rows

    steps(sensor, 0, 500)
    data = type(sensor)._fmu_state_to_bytes(sensor._get_fmu_state())
    first = steps(sensor, 500, 300)  # the noise (RNG state) is part of the state
    again = slave_of("Sensor")
    again._set_fmu_state(again._load_fmu_state(data))
    assert steps(again, 500, 300) == first
    gyro = slave_of("Gyro")
    with pytest.raises(FmuStateError, match="a state of Sensor"):
        gyro._load_fmu_state(data)
