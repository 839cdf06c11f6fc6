"""Tests of the built FMUs and the SSP (``python build_fmus.py``; fixture ``built_dir``).

Each FMU is loaded through fmpy (the pythonfmu binary behind the C shim, in this process) and
compared with its gyrostab block driven the same way: it is the same Python code on the same
floats, so agreement is to rounding (≤ 1e-12) or exact.
"""

from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest

# Import the library first so the FMUs reuse these modules (not copies in their temp folders).
import gyrostab.controller
import gyrostab.gyro
import gyrostab.motor
import gyrostab.sensor
import gyrostab.ship
import gyrostab.wave
from gyrostab import parameters

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException, calloc, free  # noqa: E402
from fmpy.fmi2 import (  # noqa: E402
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

pytestmark = pytest.mark.fmu

NAMES = ("Wave", "Ship", "Gyro", "Motor", "Sensor", "Controller")
BLOCKS = {
    "Wave": gyrostab.wave,
    "Ship": gyrostab.ship,
    "Gyro": gyrostab.gyro,
    "Motor": gyrostab.motor,
    "Sensor": gyrostab.sensor,
    "Controller": gyrostab.controller,
}
H = 1e-3  # [s] communication step
FMI2_OK, FMI2_DISCARD, FMI2_ERROR = 0, 2, 3

#: Parameter overrides so each block does something within a short test run.
OVERRIDES: dict[str, dict[str, object]] = {
    "Controller": {"enable_time": 0.0, "ramp_time": 0.1},
    "Gyro": {"spin_acceleration": 0.0},
}


def signal(name: str, t: np.ndarray) -> np.ndarray:
    """Deterministic, smooth test inputs of a plausible size for each input name."""
    seed = sum(map(ord, name))
    frequency = 0.7 + (seed % 7) * 0.3  # [Hz]
    amplitude = {"rate_cmd": 0.5, "load_torque": 0.05, "tau_wave": 1.0, "tau_gyro": 0.2}.get(
        name, 0.3
    )
    return amplitude * np.sin(2 * math.pi * frequency * t + seed % 5)


def params_for(name: str):
    block = BLOCKS[name].BLOCK
    record = parameters.load(block.name)
    return record.replace(**OVERRIDES.get(name, {})) if name in OVERRIDES else record


def fmi_param_names(name: str) -> dict[str, str]:
    """Field name -> FMI variable name (the same: the adapter refuses a clash with a signal)."""
    return {f: f for f in BLOCKS[name].BLOCK.params.names()}


def reference_run(name: str, p, t: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    """The block driven like an FMU: rows = outputs at t[0], t[1], ... (inputs held)."""
    block = BLOCKS[name].BLOCK
    rows = []
    kind = type(block).__name__
    if kind == "SourceBlock":
        return np.array([block.outputs(tk, p) for tk in t])
    x = np.asarray(block.initial_state(p), dtype=float)
    rng = np.random.default_rng(int(getattr(p, "seed", 0)))
    if kind == "ContinuousBlock":
        rows.append(block.outputs(t[0], x, inputs[0], p))
        for k in range(len(t) - 1):
            x = block.step(t[k], x, inputs[k], p, H)
            rows.append(block.outputs(t[k + 1], x, inputs[k], p))
    else:  # discrete, sample period == H: one update at the start of every step
        assert block.sample_period(p) == H
        rows.append(block.outputs(t[0], x, p))
        for k in range(len(t) - 1):
            x = block.update(t[k], x, inputs[k], p, rng)
            rows.append(block.outputs(t[k], x, p))
    return np.array(rows)


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validate_finds_no_problem(built_dir, name):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(built_dir / f"{name}.fmu")) == []


@pytest.mark.parametrize("name", NAMES)
def test_model_description_units_and_structure(built_dir, name):
    md = read_model_description(str(built_dir / f"{name}.fmu"))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert not md.coSimulation.needsExecutionTool
    defined = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        if v.type == "Real":
            assert v.unit in defined, v.name
    block = BLOCKS[name].BLOCK
    outputs = {u.variable.name: u for u in md.outputs}
    assert set(outputs) == set(block.output_names)
    with zipfile.ZipFile(built_dir / f"{name}.fmu") as zf:
        requirements = zf.read("resources/requirements.txt").decode()
    assert {"numpy", "scipy", "control"} <= {
        line.split(">")[0].split("=")[0] for line in requirements.split()
    }
    if name == "Ship":  # roll and roll_rate are states; roll_acc has feedthrough
        assert outputs["roll"].dependencies == []
        assert {d.name for d in outputs["roll_acc"].dependencies} == {
            "tau_wave", "tau_gyro", "added_inertia"}
    if name == "Gyro":
        assert {d.name for d in outputs["tau_roll"].dependencies} >= {"precession_rate"}
        # roll_acc enters the spin torque only (the rigid_body set), never the torques
        assert "roll_acc" in {d.name for d in outputs["spin_torque"].dependencies}
        assert all("roll_acc" not in {d.name for d in outputs[n].dependencies}
                   for n in ("tau_roll", "tau_precession", "added_roll_inertia"))
    if name in ("Sensor", "Controller", "Wave"):
        assert all(u.dependencies == [] for u in md.outputs)


# ---------------------------------------------------------------------------- same as block
@pytest.mark.parametrize("name", NAMES)
def test_fmu_reproduces_its_block(built_dir, name):
    p = params_for(name)
    block = BLOCKS[name].BLOCK
    n = 300
    t = np.arange(n + 1) * H
    input_names = tuple(getattr(block, "input_names", ()))
    u = (
        np.column_stack([signal(i, t) for i in input_names])
        if input_names
        else np.zeros((n + 1, 0))
    )
    table = None
    if input_names:
        table = np.zeros(n + 1, dtype=[("time", float)] + [(i, float) for i in input_names])
        table["time"] = t
        for j, i in enumerate(input_names):
            table[i] = u[:, j]
    names = fmi_param_names(name)
    start = {names[k]: v for k, v in OVERRIDES.get(name, {}).items()}
    result = simulate_fmu(
        str(built_dir / f"{name}.fmu"),
        stop_time=n * H,
        step_size=H,
        output_interval=H,
        input=table,
        start_values=start,
        output=list(block.output_names),
    )
    expected = reference_run(name, p, t, u)
    assert len(result) == n + 1
    got = np.column_stack([result[o] for o in block.output_names])
    scale = np.maximum(1.0, np.abs(expected).max(axis=0))
    # same code, same floats: only fmpy's input interpolation (t = k*h vs its time grid) can
    # differ, by an ulp of the input; 1e-12 relative is far above that and far below physics
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * scale.max())
    assert np.ptp(got, axis=0).max() > 0, "test run too short to exercise the block"


# ---------------------------------------------------------------------------- low-level host
class Host:
    """One FMU instance driven through fmpy's FMU2Slave, with a capturing logger."""

    def __init__(self, path, instance="test"):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.messages: list[tuple[int, str]] = []
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}

        def logger(env, name, status, category, message):
            self.messages.append((status, message.decode()))

        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=instance,
        )
        try:
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        except Exception as error:
            raise AssertionError(f"{path.name}: instantiate failed: {self.messages}") from error

    def set(self, **values):
        for name, value in values.items():
            vr = [self.vr[name]]
            if isinstance(value, str):
                self.fmu.setString(vr, [value])
            elif isinstance(value, bool):
                self.fmu.setBoolean(vr, [value])
            else:
                self.fmu.setReal(vr, [float(value)])

    def initialise(self):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        return self._status(self.fmu.fmi2ExitInitializationMode, self.fmu.component)

    def status_of_step(self, t):
        return self._status(self.fmu.fmi2DoStep, self.fmu.component, t, H, True)

    @staticmethod
    def _status(function, *args) -> int:
        """The fmi2Status of a call (fmpy raises for anything worse than fmi2Warning)."""
        try:
            return function(*args)
        except FMICallException as error:
            return error.status

    def free(self):
        self.fmu.fmi2FreeInstance(self.fmu.component)


def _run(host: Host, k0: int, k1: int, input_names, outputs) -> list[list[float]]:
    rows = []
    vrs_in = [host.vr[i] for i in input_names]
    vrs_out = [host.vr[o] for o in outputs]
    for k in range(k0, k1):
        t = k * H
        if vrs_in:
            host.fmu.setReal(vrs_in, [float(signal(i, np.array(t))) for i in input_names])
        host.fmu.doStep(t, H)
        rows.append(host.fmu.getReal(vrs_out))
    return rows


@pytest.mark.parametrize("name", NAMES)
def test_state_round_trip_is_bit_identical(built_dir, name):
    block = BLOCKS[name].BLOCK
    inputs = tuple(getattr(block, "input_names", ()))
    watched = list(block.output_names) + [f"state.{s}" for s in getattr(block, "state_names", ())]
    host = Host(built_dir / f"{name}.fmu")
    host.set(**{fmi_param_names(name)[k]: v for k, v in OVERRIDES.get(name, {}).items()})
    assert host.initialise() == FMI2_OK
    _run(host, 0, 40, inputs, watched)
    state = host.fmu.getFMUstate()
    first = _run(host, 40, 120, inputs, watched)
    host.fmu.setFMUstate(state)
    again = _run(host, 40, 120, inputs, watched)
    assert again == first  # bit-identical, including the noise (RNG state) of the sensor
    serialized = host.fmu.serializeFMUstate(state)
    host.fmu.freeFMUstate(state)
    _run(host, 120, 150, inputs, watched)  # move on, then restore from the bytes
    restored = host.fmu.deSerializeFMUstate(serialized)
    host.fmu.setFMUstate(restored)
    assert _run(host, 40, 120, inputs, watched) == first
    host.fmu.freeFMUstate(restored)
    host.fmu.terminate()
    host.free()


# ---------------------------------------------------------------------------- errors
BAD_PARAMETERS = [
    ("Ship", {"inertia": -1.0}, "ship.inertia = -1.0"),
    ("Controller", {"mode": "zzz"}, "controller.mode = 'zzz'"),
]


@pytest.mark.parametrize(("name", "values", "text"), BAD_PARAMETERS)
def test_invalid_parameter_is_logged_by_name_and_the_instance_can_be_freed(
    built_dir, name, values, text
):
    host = Host(built_dir / f"{name}.fmu")
    host.set(**values)
    status = host.initialise()
    assert status in (FMI2_OK, FMI2_ERROR)  # never fmi2Fatal
    errors = [m for s, m in host.messages if s == FMI2_ERROR]
    assert errors and errors[0].startswith(text), host.messages
    assert host.status_of_step(0.0) in (FMI2_DISCARD, FMI2_ERROR)  # the step is refused
    host.free()  # must not crash


def has_shim(path) -> bool:
    with zipfile.ZipFile(path) as zf:
        return any(n.endswith("_pythonfmu.so") for n in zf.namelist())


@pytest.mark.parametrize(("name", "values", "text"), BAD_PARAMETERS)
def test_invalid_parameter_gives_fmi2error_at_initialisation(built_dir, name, values, text):
    # pythonfmu 0.7.0 alone ignores exit_initialization_mode's result (fmi2OK) and maps a
    # refused do_step to fmi2Discard; the C shim turns the logged error into fmi2Error
    if not has_shim(built_dir / f"{name}.fmu"):
        pytest.skip("FMU built without the C shim (no C compiler): no fmi2Error from Python")
    host = Host(built_dir / f"{name}.fmu")
    host.set(**values)
    try:
        assert host.initialise() == FMI2_ERROR
        assert host.status_of_step(0.0) == FMI2_ERROR
    finally:
        host.free()


def test_nan_input_gives_fmi2error(built_dir):
    if not has_shim(built_dir / "Motor.fmu"):
        pytest.skip("FMU built without the C shim (no C compiler): no fmi2Error from Python")
    host = Host(built_dir / "Motor.fmu")
    assert host.initialise() == FMI2_OK
    assert host.status_of_step(0.0) == FMI2_OK
    host.set(load_torque=float("inf"))
    assert host.status_of_step(H) == FMI2_ERROR
    assert [m for s, m in host.messages if s == FMI2_ERROR] == [
        "motor.load_torque = inf at t = 0.001 s: input must be finite"
    ]
    host.free()


def test_nan_input_is_reported_with_name_and_time(built_dir):
    host = Host(built_dir / "Ship.fmu")
    assert host.initialise() == FMI2_OK
    host.fmu.doStep(0.0, H)
    host.set(tau_wave=float("nan"))
    status = host.status_of_step(H)
    assert status in (FMI2_DISCARD, FMI2_ERROR)  # fmi2Error once the shim upgrades it
    errors = [m for s, m in host.messages if s == FMI2_ERROR]
    assert errors == ["ship.tau_wave = nan at t = 0.001 s: input must be finite"]
    host.free()


def test_do_step_failure_does_not_raise_through_fmpy_as_fatal(built_dir):
    host = Host(built_dir / "Ship.fmu")
    host.set(inertia=-1.0)
    host.initialise()
    with pytest.raises(FMICallException) as raised:
        host.fmu.doStep(0.0, H)
    assert raised.value.status in (FMI2_DISCARD, FMI2_ERROR)
    host.free()


# ---------------------------------------------------------------------------- SSP
def test_ssp_validates_and_lists_every_thesis_case(built_dir):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(built_dir / "GyroStabilizer.ssp"))  # validates against the SSP 1.0 XSD
    names = list(parameters.thesis_case_names())
    assert names[0] == "default"
    components = {c.name: c for c in ssd.system.elements}
    assert list(components) == ["wave", "ship", "gyro", "motor", "sensor", "controller"]
    for block_name, component in components.items():
        sets = [ps.name for b in component.parameterBindings for ps in b.parameterValues]
        assert sets == names, block_name
        model = next(n for n in NAMES if BLOCKS[n].BLOCK.name == block_name)
        block = BLOCKS[model].BLOCK
        kinds = {c.name: c.kind for c in component.connectors}
        for i in getattr(block, "input_names", ()):
            assert kinds[i] == "input"
        for o in block.output_names:
            assert kinds[o] == "output"
        fmi_names = fmi_param_names(model)
        assert {fmi_names[f] for f in block.params.names()} <= {
            n for n, k in kinds.items() if k == "parameter"
        }
        # values come from the library's scenarios, e.g. for the last set
        last = getattr(parameters.thesis_case(names[-1]).params, block_name).to_dict()
        values = {
            p.name: p.value
            for b in component.parameterBindings
            for ps in b.parameterValues
            if ps.name == names[-1]
            for p in ps.parameters
        }
        for field, value in last.items():
            got = values[fmi_names[field]]
            if isinstance(value, float):
                assert float(got) == value, (block_name, field)
            else:
                assert str(got).lower() == str(value).lower(), (block_name, field)
    connections = {
        (c.startElement, c.startConnector, c.endElement, c.endConnector)
        for c in ssd.system.connections
    }
    assert ("gyro", "tau_roll", "ship", "tau_gyro") in connections
    assert ("gyro", "tau_precession", "motor", "load_torque") in connections
    assert len(connections) == 16


def test_ssp_layout_and_osp_annotations(built_dir):
    with zipfile.ZipFile(built_dir / "GyroStabilizer.ssp") as zf:
        files = set(zf.namelist())
        ssd = zf.read("SystemStructure.ssd").decode()
    assert {f"resources/{n}.fmu" for n in NAMES} <= files
    assert 'version="1.0"' in ssd and "<ssd:SystemStructureDescription" in ssd
    assert '<ssd:DefaultExperiment startTime="0" stopTime="180">' in ssd
    assert '<osp:FixedStepAlgorithm baseStepSize="0.001" numWorkerThreads="0" />' in ssd
    # a component sampled slower than the base step gets a step-size hint, the others not
    for model in ("Sensor", "Controller"):
        block = BLOCKS[model].BLOCK
        period = block.sample_period(parameters.load(block.name))
        hinted = (
            f'<ssd:Component name="{block.name}"' in ssd
            and (ssd.split(f'<ssd:Component name="{block.name}"')[1].split("</ssd:Component>")[0])
        )
        assert ("osp:StepSizeHint" in hinted) == (period > 0.001 * (1 + 1e-9))


FRESH_PROCESS = """
import sys
from fmpy import simulate_fmu
built = sys.argv[1]
for name in ["Wave", "Ship", "Gyro", "Motor", "Sensor", "Controller", "Ship", "Ship", "Wave"]:
    result = simulate_fmu(f"{built}/{name}.fmu", stop_time=0.01, step_size=1e-3)
    assert len(result) == 11, (name, len(result))
import gyrostab
print("gyrostab from", gyrostab.__file__)
"""


def test_fmus_run_one_after_another_in_a_fresh_python_process(built_dir, tmp_path):
    # No gyrostab imported beforehand: each FMU imports its bundled copy from an unzip folder
    # that fmpy deletes afterwards (stale modules), and Ship/Wave are instantiated again
    # (pythonfmu's stolen module-dict reference); see gyrostab_slave.fresh_base.
    import subprocess
    import sys

    script = tmp_path / "fresh.py"
    script.write_text(FRESH_PROCESS)
    run = subprocess.run(
        [sys.executable, str(script), str(built_dir)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "resources/gyrostab/__init__.py" in run.stdout  # the FMU's own copy was used


def test_fmu_takes_its_start_values_from_its_model_description(built_dir, tmp_path):
    # Its parameters start at the values of its own modelDescription copy in resources/, not
    # at those of the packaged data files: change one there and the instance reports it.
    source = built_dir / "Ship.fmu"
    with zipfile.ZipFile(source) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    default = parameters.load("ship").inertia
    text = members["resources/modelDescription.xml"].decode()
    assert text == members["modelDescription.xml"].decode()
    marker = 'name="inertia"'
    head, tail = text.split(marker, 1)
    start = f'start="{default!r}"'
    assert start in tail.split("</ScalarVariable>", 1)[0]
    members["resources/modelDescription.xml"] = (
        head + marker + tail.replace(start, f'start="{2 * default!r}"', 1)
    ).encode()
    changed = tmp_path / "Ship.fmu"
    with zipfile.ZipFile(changed, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    host = Host(changed)
    try:  # fmi2GetReal is allowed from initialisation mode on (FMI 2.0 section 4.2.4)
        host.fmu.setupExperiment(startTime=0.0)
        host.fmu.enterInitializationMode()
        assert host.fmu.getReal([host.vr["inertia"]]) == [2 * default]
    finally:
        host.free()
