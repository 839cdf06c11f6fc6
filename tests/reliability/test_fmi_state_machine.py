"""Illegal FMI 2.0 call sequences through fmpy: the FMUs (their C shim) answer fmi2Error.

The allowed calls per state are those of the FMI 2.0 standard, section 4.2.4 (co-simulation
state machine and its table); see fmus/shim/shim.c, step 8. Each refusal is logged naming the
instance, the function and the state, and does not reach the Python slave.
"""

from __future__ import annotations

import math
import sys

import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from reliability_helpers import REPO, needs_build

pytestmark = needs_build
BUILD = REPO / "build"
OK, ERROR = 0, 3


class Probe:
    """One FMU instance whose FMI calls return their status instead of raising."""

    def __init__(self, name: str, tmp_path) -> None:
        path = BUILD / f"{name}.fmu"
        self.md = read_model_description(str(path))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(path), tmp_path / name),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name.lower())
        self.log: list[str] = []

        def logger(_env, _name, status, _category, message):
            self.log.append(f"[{status}] {message.decode()}")

        self.callbacks = fmi2CallbackFunctions()  # kept alive as long as the instance
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu.instantiate(loggingOn=True, callbacks=self.callbacks)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}

    def __call__(self, function: str, *args) -> int:
        try:
            getattr(self.fmu, function)(*args)
            status = OK
        except FMICallException as exc:
            status = exc.status
        return status

    def step(self, t: float, h: float) -> int:
        return self("fmi2DoStep", self.fmu.component, t, h, 1)

    def real(self, name: str) -> float:
        return self.fmu.getReal([self.vr[name]])[0]

    def start(self) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def close(self) -> None:
        self.fmu.freeInstance()


@pytest.fixture(autouse=True)
def _restore_sys_path():
    """pythonfmu puts each FMU's resources/ first on sys.path and leaves it there; processes
    spawned later by this interpreter (a dask sweep's workers) would import gyrostab from it."""
    before = list(sys.path)
    yield
    sys.path[:] = before


@pytest.fixture
def ship(tmp_path):
    probe = Probe("Ship", tmp_path)
    yield probe
    probe.close()


def _refused(probe: Probe, function: str, state: str) -> None:
    text = "\n".join(probe.log)
    assert f"[{ERROR}]" in text and function in text and f"state {state}" in text, text
    probe.log.clear()


@pytest.mark.parametrize("name", ["Wave", "Ship", "Gyro", "Motor", "Sensor", "Controller"])
def test_do_step_before_initialisation(name, tmp_path):
    probe = Probe(name, tmp_path)
    try:
        assert probe.step(0.0, 0.01) == ERROR
        _refused(probe, "fmi2DoStep", "Instantiated")
    finally:
        probe.close()


def test_do_step_in_initialisation_mode(ship):
    ship.fmu.setupExperiment(startTime=0.0)
    ship.fmu.enterInitializationMode()
    assert ship.step(0.0, 0.01) == ERROR
    _refused(ship, "fmi2DoStep", "InitializationMode")
    assert not ship.log, "nothing else is logged (formerly an unrelated message)"


@pytest.mark.parametrize("h", [-0.5, -1e-300, math.nan, math.inf, -math.inf])
def test_negative_or_non_finite_step_is_refused_and_does_nothing(ship, h):
    ship.fmu.setReal([ship.vr["initial_roll"]], [0.2])  # the probe: 0.2 -> -0.2155
    ship.start()
    roll = ship.real("roll")
    assert roll == pytest.approx(0.2)
    assert ship.step(0.0, h) == ERROR
    text = "\n".join(ship.log)
    assert "fmi2DoStep" in text and "communicationStepSize" in text, text
    assert ship.real("roll") == roll, "the refused step must not integrate"
    assert ship.step(0.0, 0.01) == ERROR, "after fmi2Error the instance is in state Error"


def test_non_finite_communication_point(ship):
    ship.start()
    assert ship.step(math.nan, 0.01) == ERROR
    assert "currentCommunicationPoint = nan" in "\n".join(ship.log)


def test_enter_initialisation_without_setup_experiment(ship):
    assert ship("enterInitializationMode") == ERROR
    assert "fmi2SetupExperiment must be called first" in "\n".join(ship.log)


@pytest.mark.parametrize(("call", "state"), [
    ("exitInitializationMode", "Instantiated"),
    ("terminate", "Instantiated"),
    ("getReal", "Instantiated"),
])
def test_calls_forbidden_after_instantiate(ship, call, state):
    args = ([0],) if call == "getReal" else ()
    assert ship(call, *args) == ERROR
    _refused(ship, f"fmi2{call[0].upper()}{call[1:]}", state)


def test_setup_experiment_twice(ship):
    ship.fmu.setupExperiment(startTime=0.0)
    ship.fmu.enterInitializationMode()
    assert ship("setupExperiment", None, 0.0) == ERROR
    _refused(ship, "fmi2SetupExperiment", "InitializationMode")


def test_after_terminate_only_reading_reset_and_free(ship):
    ship.start()
    assert ship.step(0.0, 0.01) == OK
    assert ship("terminate") == OK
    assert ship.real("roll") == ship.real("roll")  # reading stays allowed
    assert ship.step(0.01, 0.01) == ERROR
    _refused(ship, "fmi2DoStep", "Terminated")
    assert ship("reset") == OK  # Error -> Instantiated, and a new run works
    ship.start()
    assert ship.step(0.0, 0.01) == OK


def test_set_real_after_terminate(ship):
    ship.start()
    assert ship("terminate") == OK
    assert ship("setReal", [ship.vr["tau_wave"]], [1.0]) == ERROR
    _refused(ship, "fmi2SetReal", "Terminated")


def test_status_queries_and_cancel(ship):
    assert ship("getBooleanStatus", 3) == ERROR  # fmi2Terminated, before any step
    _refused(ship, "fmi2GetBooleanStatus", "Instantiated")


def test_status_queries_answer_as_pythonfmu_after_served_steps(ship):
    # the shim serves fmi2DoStep, so it keeps pythonfmu's two answers itself
    ship.start()
    for k in range(3):
        assert ship.step(k * 0.01, 0.01) == OK
    assert ship.fmu.getRealStatus(2) == 2 * 0.01 + 0.01  # fmi2LastSuccessfulTime: t + h
    assert ship.fmu.getBooleanStatus(3) is False  # fmi2Terminated


def test_cancel_step_without_a_pending_step(ship):
    ship.start()
    assert ship("cancelStep") == ERROR
    _refused(ship, "fmi2CancelStep", "StepComplete")


def test_restoring_a_saved_state_recovers_from_error(ship):
    assert ship.md.coSimulation.canGetAndSetFMUstate
    ship.start()
    assert ship.step(0.0, 0.01) == OK
    saved = ship.fmu.getFMUstate()
    roll = ship.real("roll")
    assert ship.step(0.01, -0.01) == ERROR
    ship.fmu.setFMUstate(saved)  # FMI 2.0: fmi2SetFMUstate is allowed in state Error
    assert ship.real("roll") == roll
    assert ship.step(0.01, 0.01) == OK
    ship.fmu.freeFMUstate(saved)


def test_legal_sequence_is_untouched(ship):
    ship.fmu.setReal([ship.vr["tau_wave"]], [0.0])  # Instantiated: setting is allowed
    ship.start()
    for k in range(10):
        assert ship.step(k * 0.01, 0.01) == OK
    assert math.isfinite(ship.real("roll"))
    assert ship("terminate") == OK


def test_fmpy_default_logger_still_prints_after_the_master_ran(tmp_path, capfd):
    # fmpy's logger proxy is process-wide and cosim.fmu_slave installs its dispatcher in it: a
    # plain fmpy user's FMU (default callbacks) in the same process must still see its log.
    import cosim

    cosim.simulate(str(REPO / "build" / "GyroStabilizer.ssp"), stop_time=0.002)
    path = BUILD / "Ship.fmu"
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), tmp_path / "plain"),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plain_ship")
    fmu.instantiate(loggingOn=True)  # fmpy's default callbacks
    capfd.readouterr()
    try:
        with pytest.raises(FMICallException):
            fmu.doStep(0.0, 0.01)
        text = capfd.readouterr().out
        assert "fmi2DoStep" in text and "state Instantiated" in text, text
    finally:
        fmu.freeInstance()


# ---------------------------------------------------------------------------- FMU state
# A serialised state is data, never code: every blob that is not a state of the receiving FMU
# is fmi2Error with a log line naming fmi2DeSerializeFMUstate and why (the format and its
# checks: fmus/gyrostab_fmu_state.py; in-process cases: tests/fmus/test_fmu_state.py). State
# pointers are checked by the shim before anything is dereferenced (fmus/shim/shim.c, step 10).
def _reframe(blob: bytes, **changes) -> bytes:
    """``blob`` with its JSON payload's top-level fields changed (header and CRC remade)."""
    import json
    import struct
    import zlib

    magic = b"GYROSTAB-FMU-STATE\n"
    document = json.loads(blob[len(magic) + 16:])
    document.update(changes)
    payload = json.dumps(document).encode()
    return magic + struct.pack("<IQI", 1, len(payload), zlib.crc32(payload)) + payload


def _crafted_pickle(marker) -> bytes:
    import os
    import pickle

    class Exploit:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    return pickle.dumps(Exploit())


def _blobs(tmp_path) -> dict[str, tuple[bytes, str]]:
    """Refused blobs for Ship, with the text their log line must hold."""
    import os

    gyro = Probe("Gyro", tmp_path)
    gyro.start()
    gyro_state = gyro.fmu.getFMUstate()
    gyro_blob = gyro.fmu.serializeFMUstate(gyro_state)
    gyro.fmu.freeFMUstate(gyro_state)
    gyro.close()
    ship = Probe("Ship", tmp_path / "other")
    ship.start()
    state = ship.fmu.getFMUstate()
    ship_blob = ship.fmu.serializeFMUstate(state)
    ship.fmu.freeFMUstate(state)
    ship.close()
    return {
        "crafted pickle": (_crafted_pickle(tmp_path / "ran"), "not a gyrostab FMU state"),
        "a Gyro state": (gyro_blob, "is a state of Gyro"),
        "another build (GUID)": (_reframe(ship_blob, guid="{not-this-build}"),
                                 "another build of Ship"),
        "truncated": (ship_blob[:-7], "truncated"),
        "random": (os.urandom(512), "not a gyrostab FMU state"),
        "empty": (b"", "empty FMU state"),
    }


def test_refused_state_blobs_are_fmi2error_naming_the_reason(tmp_path):
    blobs = _blobs(tmp_path)
    ship = Probe("Ship", tmp_path / "ship")
    try:
        ship.start()
        assert ship.step(0.0, 0.001) == OK
        good = ship.fmu.getFMUstate()
        for label, (blob, reason) in blobs.items():
            ship.log.clear()
            try:
                ship.fmu.deSerializeFMUstate(blob)
                status = OK
            except FMICallException as exc:
                status = exc.status
            text = "\n".join(ship.log)
            assert status == ERROR, label
            assert "fmi2DeSerializeFMUstate" in text and reason in text, (label, text)
            assert ship.step(0.001, 0.001) == ERROR, "after fmi2Error: state Error"
            ship.fmu.setFMUstate(good)  # FMI 2.0: restart from a saved state
            assert ship.step(0.001, 0.001) == OK, label
        assert not (tmp_path / "ran").exists(), "the crafted pickle ran its command"
        ship.fmu.freeFMUstate(good)
    finally:
        ship.close()


_POINTER_TRIALS = r'''
import json, sys
sys.path[:0] = [sys.argv[1]]
from ctypes import c_void_p
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2FMUstate
import pathlib
from test_fmi_state_machine import Probe
tmp = pathlib.Path(sys.argv[2])
ship, other = Probe("Ship", tmp / "a"), Probe("Ship", tmp / "b")
ship.start(); other.start()
ship.step(0.0, 0.001)

def status(call, *args):
    ship.log.clear()
    try:
        call(*args)
        return [0, ""]
    except FMICallException as exc:
        return [exc.status, "\n".join(ship.log)]

results = {}
saved = ship.fmu.getFMUstate()
pointer = saved.value
ship.fmu.freeFMUstate(saved)
results["nulled by free"] = [saved.value is None, ""]
results["set freed"] = status(ship.fmu.setFMUstate, fmi2FMUstate(pointer))
results["serialize freed"] = status(ship.fmu.serializeFMUstate, fmi2FMUstate(pointer))
results["free freed"] = status(ship.fmu.freeFMUstate, fmi2FMUstate(pointer))
results["set unknown"] = status(ship.fmu.setFMUstate, fmi2FMUstate(0xdeadbeef))
foreign = other.fmu.getFMUstate()
results["set another instance's"] = status(ship.fmu.setFMUstate, foreign)
other.fmu.freeFMUstate(foreign)
results["free null"] = status(ship.fmu.freeFMUstate, fmi2FMUstate())
ship.close(); other.close()
print("RESULTS " + json.dumps(results))
'''


def test_freed_unknown_and_foreign_state_pointers_are_fmi2error_not_a_crash(tmp_path):
    import json
    import subprocess

    run = subprocess.run([sys.executable, "-c", _POINTER_TRIALS, str(REPO / "tests/reliability"),
                          str(tmp_path)], capture_output=True, text=True, timeout=300,
                         cwd=REPO)
    assert run.returncode == 0, f"host died (rc {run.returncode}): {run.stderr[-2000:]}"
    line = next(ln for ln in run.stdout.splitlines() if ln.startswith("RESULTS "))
    results = json.loads(line.split(" ", 1)[1])
    assert results.pop("nulled by free") == [True, ""]  # FMI 2.0: *FMUstate = NULL
    assert results.pop("free null") == [OK, ""]  # FMI 2.0: a null pointer is ignored
    for trial, (status, text) in results.items():
        assert status == ERROR, trial
        assert "is not a live state of this instance" in text, (trial, text)


@pytest.mark.parametrize("target", ["roll", "no such vr"])
def test_set_real_on_an_output_or_unknown_reference_is_fmi2error(ship, target):
    ship.start()
    vr = ship.vr["roll"] if target == "roll" else 99999
    assert ship("setReal", [vr], [1.0]) == ERROR
    text = "\n".join(ship.log)
    assert "fmi2SetReal" in text and f"valueReference={vr}" in text, text
    assert ("roll, real output" if target == "roll" else "no such variable") in text, text
    assert ship.real("roll") == ship.real("roll")  # the instance is still there (not fatal)
