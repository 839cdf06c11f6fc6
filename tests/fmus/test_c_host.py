"""The FMUs run in hosts that do not embed Python, through the C shim (``fmus/shim``).

``c_host.c`` (compiled here with the system C compiler; no Python linked) unzips nothing itself:
the test unzips each FMU, reads the value references of its Real outputs and its state
capabilities from ``modelDescription.xml`` and passes them on the command line. The host then
instantiates, initialises, does 1 000 steps of h = 1 ms reading every output after each step,
and checks every status is fmi2OK and every output finite.

Two levels, as in PythonFMU's own tests:

* a tiny pythonfmu FMU built here (a spring-mass oscillator stepped by semi-implicit Euler, with
  numpy imported inside the FMU so that the build environment's site-packages must resolve),
  whose outputs have a closed-form recurrence; needs only pythonfmu and a C compiler;
* the six built gyrostab FMUs (``@pytest.mark.fmu``, ``built_dir`` fixture).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import shutil
import subprocess
import sys
import textwrap
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from fmus.shim import ShimError, compile_shim, find_compiler, is_shimmed  # noqa: E402

FMU_NAMES = ("Wave", "Ship", "Gyro", "Motor", "Sensor", "Controller")
C_HOST_SOURCE = Path(__file__).with_name("c_host.c")
N_STEPS = 1000
STEP = 1e-3

# The oscillator FMU: m x'' = F - k x - c x', semi-implicit Euler (v first, then x).
OSCILLATOR = {"m": 2.0, "k": 50.0, "c": 0.7, "F": 3.0, "x0": 0.25}
OSCILLATOR_SOURCE = textwrap.dedent(
    """
    import numpy as np
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real


    class Oscillator(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.m, self.k, self.c, self.F = {m!r}, {k!r}, {c!r}, {F!r}
            self.x, self.v = {x0!r}, 0.0
            for name in ("m", "k", "c"):
                self.register_variable(
                    Real(name, causality=Fmi2Causality.parameter, variability="tunable"))
            self.register_variable(Real("F", causality=Fmi2Causality.input))
            self.register_variable(Real("x", causality=Fmi2Causality.output))
            self.register_variable(Real("v", causality=Fmi2Causality.output))

        def do_step(self, current_time, step_size):
            acceleration = (self.F - self.k * self.x - self.c * self.v) / self.m
            self.v = float(np.float64(self.v + step_size * acceleration))
            self.x = self.x + step_size * self.v
            return True
    """
).format(**OSCILLATOR)


def oscillator_reference(n_steps: int, h: float) -> tuple[float, float]:
    """(x, v) after ``n_steps`` of the FMU's recurrence, with the same float operations."""
    p = OSCILLATOR
    x, v = p["x0"], 0.0
    for _ in range(n_steps):
        v = v + h * ((p["F"] - p["k"] * x - p["c"] * v) / p["m"])
        x = x + h * v
    return x, v


@dataclasses.dataclass(frozen=True)
class Unpacked:
    """An unzipped FMU and what the C host needs from its ``modelDescription.xml``."""

    root: Path
    model_identifier: str
    guid: str
    output_vrs: tuple[int, ...]
    output_names: tuple[str, ...]
    has_state: bool  # canGetAndSetFMUstate and canSerializeFMUstate
    input_vrs: tuple[int, ...] = ()


def unpack(fmu: Path, into: Path) -> Unpacked:
    """Unzip ``fmu`` into ``into`` and read identifier, GUID, Real outputs, state flags."""
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(into)
    description = ET.parse(into / "modelDescription.xml").getroot()
    cosim = description.find("CoSimulation")
    assert cosim is not None, f"{fmu} is not a co-simulation FMU"
    outputs = [
        v
        for v in description.iter("ScalarVariable")
        if v.get("causality") == "output" and v.find("Real") is not None
    ]
    inputs = [v for v in description.iter("ScalarVariable") if v.get("causality") == "input"]
    return Unpacked(
        root=into.resolve(),
        model_identifier=cosim.attrib["modelIdentifier"],
        guid=description.attrib["guid"],
        output_vrs=tuple(int(v.attrib["valueReference"]) for v in outputs),
        output_names=tuple(v.attrib["name"] for v in outputs),
        has_state=cosim.get("canGetAndSetFMUstate") == "true"
        and cosim.get("canSerializeFMUstate") == "true",
        input_vrs=tuple(int(v.attrib["valueReference"]) for v in inputs),
    )


def zip_fmu(fmu: Unpacked, archive: Path) -> Path:
    """Zip an unpacked (e.g. freshly shimmed) FMU back into ``archive``."""
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as out:
        for path in sorted(fmu.root.rglob("*")):
            if path.is_file():
                out.write(path, path.relative_to(fmu.root).as_posix())
    return archive


def host_environment(**extra: str) -> dict[str, str]:
    """The test's environment without LD_PRELOAD (the shim must do without it)."""
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    env.update(extra)
    return env


@dataclasses.dataclass(frozen=True)
class HostRun:
    returncode: int
    stdout: str
    stderr: str
    fields: dict[str, str]
    final: tuple[float, ...]


def run_host(
    host: Path, fmu: Unpacked, *flags: str, n_steps: int = N_STEPS, **env: str
) -> HostRun:
    """Run ``c_host`` on an unpacked FMU and parse its summary line."""
    command = [str(host), str(fmu.root), fmu.model_identifier, fmu.guid, str(n_steps), repr(STEP)]
    command += list(flags) + [str(vr) for vr in fmu.output_vrs]
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=300, env=host_environment(**env)
    )
    fields: dict[str, str] = {}
    final: tuple[float, ...] = ()
    for line in result.stdout.splitlines():
        if line.startswith("c_host:"):
            fields = dict(item.split("=", 1) for item in line.split()[2:])
            final = tuple(float(value) for value in fields["final"].split(",") if value)
    return HostRun(result.returncode, result.stdout, result.stderr, fields, final)


@pytest.fixture(scope="session")
def c_host(tmp_path_factory) -> Path:
    """``c_host.c`` compiled with the system C compiler (``-ldl -lpthread -lm``, no Python)."""
    compiler = find_compiler()
    if compiler is None:
        pytest.skip("no C compiler (cc/gcc/clang) on PATH")
    binary = tmp_path_factory.mktemp("c_host") / "c_host"
    subprocess.run(
        [compiler, "-O2", "-Wall", "-Werror", "-o", str(binary), str(C_HOST_SOURCE),
         "-ldl", "-lpthread", "-lm"],
        check=True,
        capture_output=True,
    )
    return binary


@pytest.fixture(scope="session")
def oscillator_fmu(tmp_path_factory) -> Path:
    """The zipped oscillator FMU as pythonfmu builds it (no shim), with state support."""
    from pythonfmu.builder import FmuBuilder

    work = tmp_path_factory.mktemp("oscillator")
    script = work / "Oscillator.py"
    script.write_text(OSCILLATOR_SOURCE)
    return Path(
        FmuBuilder.build_FMU(
            script, dest=work, canGetAndSetFMUstate=True, canSerializeFMUstate=True
        )
    )


@pytest.fixture(scope="session")
def shimmed_oscillator(oscillator_fmu, tmp_path_factory) -> Unpacked:
    """The oscillator unzipped with the shim compiled in (tests only read it)."""
    if find_compiler() is None:
        pytest.skip("no C compiler (cc/gcc/clang) on PATH")
    fmu = unpack(oscillator_fmu, tmp_path_factory.mktemp("shimmed") / "Oscillator")
    assert compile_shim(fmu.root, fmu.model_identifier)
    return fmu


# ------------------------------------------------------------------ shim on a tiny pythonfmu FMU
@pytest.mark.parametrize("flags", [(), ("--thread",), ("--state",), ("--state", "--thread")])
def test_oscillator_in_c_host_matches_recurrence(c_host, shimmed_oscillator, flags):
    """1 000 steps in the C host reproduce the FMU's own recurrence bit for bit.

    The host and the reference do the same IEEE operations in the same order, so the
    comparison is exact; ``--state`` additionally restores the serialised state at step 500
    and redoes the second half, which must give identical outputs again.
    """
    run = run_host(c_host, shimmed_oscillator, *flags)
    assert run.returncode == 0, run.stderr
    assert run.fields["steps"] == str(N_STEPS) and run.fields["status"] == "OK"
    assert run.final == oscillator_reference(N_STEPS, STEP)
    if "--state" in flags:
        assert run.fields["state"] == "exact"


def test_shim_initialises_python_once_and_finalises(c_host, shimmed_oscillator):
    """In a C host the shim loads libpython, initialises the build env's interpreter once,
    gives the second (stepping) thread a persistent thread state, and finalises at exit."""
    run = run_host(c_host, shimmed_oscillator, "--thread", GYROSTAB_SHIM_DEBUG="1")
    assert run.returncode == 0, run.stderr
    assert run.stderr.count("initialised the interpreter (program name") == 1
    assert sys.executable in run.stderr  # the build environment's python as program name
    assert run.stderr.count("persistent thread state") == 1
    assert "finalised the interpreter at exit" in run.stderr
    # a plain pythonfmu slave does not register: the shim forwards all of its calls
    assert "every call forwarded to pythonfmu: its slave did not register" in run.stderr


def test_without_persistent_state_same_result(c_host, shimmed_oscillator):
    """GYROSTAB_SHIM_PERSISTENT=0 (used by the benchmark) changes speed only, not results."""
    run = run_host(c_host, shimmed_oscillator, "--thread", GYROSTAB_SHIM_PERSISTENT="0",
                   GYROSTAB_SHIM_DEBUG="1")
    assert run.returncode == 0, run.stderr
    assert "persistent thread state" not in run.stderr
    assert run.final == oscillator_reference(N_STEPS, STEP)


def test_python_host_is_not_reinitialised(shimmed_oscillator, tmp_path):
    """In CPython (fmpy) the shim finds the C API global and the interpreter running, and
    only forwards; 100 steps through fmpy's FMU2Slave equal the recurrence exactly."""
    archive = zip_fmu(shimmed_oscillator, tmp_path / "Oscillator.fmu")
    script = textwrap.dedent(
        """
        import sys
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        md = read_model_description(sys.argv[1])
        vrs = {v.name: v.valueReference for v in md.modelVariables}
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1]),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="py")
        fmu.instantiate(); fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode(); fmu.exitInitializationMode()
        for k in range(100):
            fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
        x, v = fmu.getReal([vrs["x"], vrs["v"]])
        fmu.terminate(); fmu.freeInstance()
        print(repr(x), repr(v))
        """
    )
    result = subprocess.run(
        [sys.executable, "-c", script, str(archive)], capture_output=True, text=True,
        timeout=120, env=host_environment(GYROSTAB_SHIM_DEBUG="1"),
    )
    assert result.returncode == 0, result.stderr
    assert "Python C API already global" in result.stderr
    assert "not re-initialising" in result.stderr
    assert "initialised the interpreter (program name" not in result.stderr
    x, v = (float(value) for value in result.stdout.split())
    assert (x, v) == oscillator_reference(100, STEP)


def test_compile_shim_is_idempotent(shimmed_oscillator):
    """A second compile keeps pythonfmu's binary (never overwrites it with the shim)."""
    platform = shimmed_oscillator.root / "binaries" / "linux64"
    target = platform / "Oscillator_pythonfmu.so"
    size = target.stat().st_size
    assert compile_shim(shimmed_oscillator.root, "Oscillator")
    assert is_shimmed(shimmed_oscillator.root, "Oscillator")
    assert target.stat().st_size == size
    assert (platform / "Oscillator.so").stat().st_size < size  # the shim is the small one


def test_missing_compiler_warns_and_leaves_fmu_alone(oscillator_fmu, tmp_path):
    fmu = unpack(oscillator_fmu, tmp_path / "Oscillator")
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        assert not compile_shim(fmu.root, fmu.model_identifier, cc="/nonexistent/cc")
    assert not is_shimmed(fmu.root, fmu.model_identifier)
    assert (fmu.root / "binaries" / "linux64" / "Oscillator.so").is_file()


def test_missing_binary_is_a_clear_error(tmp_path):
    with pytest.raises(ShimError, match=r"Nope\.so does not exist"):
        compile_shim(tmp_path, "Nope")


def test_unshimmed_fmu_fails_in_c_host(c_host, oscillator_fmu, tmp_path):
    """The failure the shim exists for: pythonfmu's own binary cannot be loaded by a C host
    (undefined Py* symbols with RTLD_NOW), so the host reports the dlopen error (rc 1)."""
    fmu = unpack(oscillator_fmu, tmp_path / "raw")
    run = run_host(c_host, fmu)
    assert run.returncode == 1
    assert re.search(r"undefined symbol: _?Py", run.stderr), run.stderr


@pytest.mark.interop
def test_ecos_cli_runs_shimmed_fmu_without_preload(shimmed_oscillator, tmp_path, ecos_engine):
    """The ecos CLI (C++, TBB workers) simulates the shimmed FMU with no LD_PRELOAD."""
    import importlib.util

    spec = importlib.util.find_spec("ecospy")
    if spec is None or spec.origin is None:
        pytest.skip("ecospy not installed")
    ecos = tmp_path / "ecos"
    shutil.copy(Path(spec.origin).parent / "binaries" / "ecos", ecos)  # the wheel lacks +x
    ecos.chmod(0o755)
    result = subprocess.run(
        [str(ecos), "simulate", "--path", str(zip_fmu(shimmed_oscillator, tmp_path / "Osc.fmu")),
         "--stepSize", "0.001",
         "--stopTime", "1"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path, env=host_environment(),
    )
    assert result.returncode == 0, result.stdout + result.stderr
    csv_files = list(tmp_path.glob("*.csv"))
    assert csv_files, result.stdout
    lines = csv_files[0].read_text().splitlines()
    header = [name.strip() for name in lines[0].split(",")]
    last = dict(zip(header, (float(value) for value in lines[-1].split(",")), strict=True))
    x_column = next(name for name in header if name.endswith("::x[REAL]"))
    # row k holds the values after k steps ("iterations, time, instance::x[REAL], ...")
    x_ref, _ = oscillator_reference(int(last["iterations"]), STEP)
    # ecos writes std::to_string (6 decimals): half a unit in the 6th place, plus rounding.
    assert math.isclose(last[x_column], x_ref, abs_tol=1e-6)


# --------------------------------------------------- error statuses from the slave's log messages
FAULTY_SOURCE = textwrap.dedent(
    """
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real
    from pythonfmu.enums import Fmi2Status


    class Faulty(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.gain = 1.0
            self.y = 0.0
            self.register_variable(
                Real("gain", causality=Fmi2Causality.parameter, variability="tunable"))
            self.register_variable(Real("y", causality=Fmi2Causality.output))

        def exit_initialization_mode(self):
            if self.gain <= 0.0:
                self.log(f"faulty.gain = {self.gain}: must be > 0 (100% sure)", Fmi2Status.error)

        def do_step(self, current_time, step_size):
            if self.gain == 2.0:
                raise RuntimeError("a Python exception")
            if current_time >= 0.0025:
                self.log(f"faulty: input u = nan at t = {current_time}", Fmi2Status.error)
                return False
            self.log("step ok", Fmi2Status.ok, "logAll")
            self.y += self.gain * step_size
            return True
    """
)

FAULTY_DRIVER = textwrap.dedent(
    """
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi1 import FMICallException
    md = read_model_description(sys.argv[1])
    unzipped = extract(sys.argv[1])
    GAIN = next(v.valueReference for v in md.modelVariables if v.name == "gain")

    def case(name, gain, steps, logging):
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, instanceName=name,
                        modelIdentifier=md.coSimulation.modelIdentifier)
        fmu.instantiate(loggingOn=logging)
        fmu.setReal([GAIN], [gain])
        try:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode(); fmu.exitInitializationMode()
            for k in range(steps):
                fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
            print(name, "RESULT ok", flush=True)
        except FMICallException as error:
            print(name, "RESULT", error, flush=True)
        fmu.freeInstance()

    case("bad_param", -1.0, 1, False)
    case("bad_step", 1.0, 5, False)
    case("quiet", 1.0, 2, False)
    case("chatty", 1.0, 2, True)
    case("exception", 2.0, 1, False)
    print("END", flush=True)
    """
)


@pytest.fixture(scope="session")
def shimmed_faulty(tmp_path_factory) -> Path:
    """A zipped, shimmed pythonfmu FMU that logs errors / raises on demand."""
    from pythonfmu.builder import FmuBuilder

    if find_compiler() is None:
        pytest.skip("no C compiler (cc/gcc/clang) on PATH")
    work = tmp_path_factory.mktemp("faulty")
    (work / "Faulty.py").write_text(FAULTY_SOURCE)
    fmu = unpack(Path(FmuBuilder.build_FMU(work / "Faulty.py", dest=work)), work / "Faulty")
    assert compile_shim(fmu.root, fmu.model_identifier)
    return zip_fmu(fmu, work / "FaultyShimmed.fmu")


def test_logged_errors_become_error_statuses(shimmed_faulty):
    """What the shim adds to pythonfmu's statuses (fmpy host, so messages are visible):

    * an error logged in exit_initialization_mode (pythonfmu ignores its return value and
      says fmi2OK) -> fmi2Error (3), message forwarded although loggingOn = false;
    * do_step logging an error and returning False (pythonfmu: fmi2Discard) -> fmi2Error;
    * debug messages reach the host only with loggingOn = true;
    * a Python exception stays fmi2Fatal (4) and fmi2FreeInstance afterwards does not crash.
    """
    result = subprocess.run(
        [sys.executable, "-c", FAULTY_DRIVER, str(shimmed_faulty)], capture_output=True,
        text=True, timeout=120, env=host_environment(),
    )
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    results = dict(
        line.split(" RESULT ", 1) for line in out.splitlines() if " RESULT " in line
    )
    assert results["bad_param"] == "fmi2ExitInitializationMode failed with status 3 (error)."
    # FMI loggers take a printf format and fmpy's formats it: the shim must escape the '%'.
    assert "[ERROR] faulty.gain = -1.0: must be > 0 (100% sure)" in out
    assert results["bad_step"] == "fmi2DoStep failed with status 3 (error)."
    assert "[ERROR] faulty: input u = nan at t = 0.003" in out
    assert results["quiet"] == "ok" and results["chatty"] == "ok"
    assert out.count("[OK] step ok") == 2  # the chatty instance's two steps only
    assert results["exception"] == "fmi2DoStep failed with status 4 (fatal)."
    assert "a Python exception" in out
    assert out.rstrip().endswith("END")


# ------------------------------------------- pythonfmu's over-release of the slave module's dict
THIN_BASE = textwrap.dedent(
    """
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real


    class ThinBase(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.y = 1.0
            self.register_variable(Real("y", causality=Fmi2Causality.output))

        def do_step(self, current_time, step_size):
            return True
    """
)
# A slave class without methods of its own, like gyrostab's Wave.py ... Controller.py; five
# module-level functions hold references to the module's __dict__ so that pythonfmu alone does
# not free it during the test (it loses one reference per instantiation).
THIN = "from thin_base import ThinBase\n\n" + "".join(
    f"def helper_{i}():\n    pass\n\n" for i in range(5)
) + "\nclass Thin(ThinBase):\n    pass\n"
REFCOUNT_DRIVER = textwrap.dedent(
    """
    import gc, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(sys.argv[1])
    unzipped = extract(sys.argv[1])

    def instantiate():
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, instanceName="thin",
                        modelIdentifier=md.coSimulation.modelIdentifier)
        fmu.instantiate()
        fmu.freeInstance()

    instantiate()
    gc.collect()
    before = sys.getrefcount(sys.modules["Thin"].__dict__)
    for _ in range(3):
        instantiate()
    gc.collect()
    print(before, sys.getrefcount(sys.modules["Thin"].__dict__))
    """
)


@pytest.fixture(scope="session")
def thin_fmus(tmp_path_factory) -> tuple[Path, Path]:
    """(raw, shimmed) zipped FMUs of a slave class that only subclasses a base class."""
    from pythonfmu.builder import FmuBuilder

    if find_compiler() is None:
        pytest.skip("no C compiler (cc/gcc/clang) on PATH")
    work = tmp_path_factory.mktemp("thin")
    (work / "thin_base.py").write_text(THIN_BASE)
    (work / "Thin.py").write_text(THIN)
    raw = Path(FmuBuilder.build_FMU(work / "Thin.py", dest=work,
                                    project_files=[work / "thin_base.py"]))
    fmu = unpack(raw, work / "Thin")
    assert compile_shim(fmu.root, fmu.model_identifier)
    return raw, zip_fmu(fmu, work / "ThinShimmed.fmu")


def module_dict_refcounts(fmu: Path) -> tuple[int, int]:
    result = subprocess.run(
        [sys.executable, "-c", REFCOUNT_DRIVER, str(fmu)], capture_output=True, text=True,
        timeout=120, env=host_environment(),
    )
    assert result.returncode == 0, result.stdout + result.stderr
    before, after = (int(value) for value in result.stdout.split())
    return before, after


def test_pythonfmu_alone_loses_a_module_dict_reference_per_instantiation(thin_fmus):
    """The bug the shim compensates (findClass decrefs a borrowed dict): 3 instantiations
    cost exactly 3 references to the slave module's __dict__."""
    before, after = module_dict_refcounts(thin_fmus[0])
    assert after == before - 3


def test_shim_keeps_the_slave_module_dict_alive(thin_fmus):
    """Through the shim the reference count is unchanged by further instantiations."""
    before, after = module_dict_refcounts(thin_fmus[1])
    assert after == before


# ------------------------------------------------------------------------- the six built FMUs
@pytest.mark.fmu
@pytest.mark.parametrize("name", FMU_NAMES)
def test_built_fmu_runs_in_c_host(c_host, built_dir, tmp_path, name):
    """Each built FMU: 1 000 x fmi2DoStep(h = 1 ms) on a second host thread, every output
    read and finite, every status fmi2OK; where the FMU can serialise its state, a restore at
    step 500 must reproduce the second half bit for bit (the contract: state is exact)."""
    fmu = unpack(built_dir / f"{name}.fmu", tmp_path / name)
    assert is_shimmed(fmu.root, fmu.model_identifier), (
        f"{name}.fmu has no C shim: build_fmus.py must call "
        f"fmus.shim.compile_shim(fmu_dir, {fmu.model_identifier!r})"
    )
    assert fmu.output_vrs, f"{name}.fmu declares no Real outputs"
    flags = ["--thread"] + (["--state"] if fmu.has_state else [])
    with warnings.catch_warnings():
        run = run_host(c_host, fmu, *flags)
    assert run.returncode == 0, f"rc {run.returncode}\n{run.stdout}\n{run.stderr}"
    assert run.fields["steps"] == str(N_STEPS)
    assert len(run.final) == len(fmu.output_vrs)
    assert all(math.isfinite(value) for value in run.final)
    if fmu.has_state:
        assert run.fields["state"] == "exact"


@pytest.mark.fmu
@pytest.mark.parametrize("name", FMU_NAMES)
def test_built_fmu_served_by_the_shim_equals_the_forwarded_path(c_host, built_dir, tmp_path,
                                                                 name):
    """The shim serves the hot calls of our slaves itself (fmus/shim/shim.c, step 9): the
    same steps, then every hot call alone and the master's cycle SetReal + DoStep + GetReal
    (``--time``: a deferred SetReal, a prefetched GetReal), give the same bits as with every
    call forwarded to pythonfmu's binary (GYROSTAB_SHIM_SERVE=0)."""
    fmu = unpack(built_dir / f"{name}.fmu", tmp_path / name)
    flags = ["--thread", "--time"] + [f for vr in fmu.input_vrs for f in ("--in", str(vr))]
    served = run_host(c_host, fmu, *flags, n_steps=300, GYROSTAB_SHIM_DEBUG="1")
    forwarded = run_host(c_host, fmu, *flags, n_steps=300, GYROSTAB_SHIM_SERVE="0",
                         GYROSTAB_SHIM_DEBUG="1")
    assert served.returncode == 0 and forwarded.returncode == 0, served.stderr + forwarded.stderr
    assert "hot calls and FMU states served by the shim" in served.stderr
    assert "hot calls and FMU states served" not in forwarded.stderr
    counts = re.search(r"(\d+) steps served, (\d+) fmi2SetReal deferred, (\d+) fmi2GetReal "
                       r"prefetched", served.stderr)
    assert counts is not None, served.stderr
    steps, deferred, prefetched = (int(x) for x in counts.groups())
    assert steps == 3 * 300 and prefetched >= 300 and deferred >= (300 if fmu.input_vrs else 0)
    assert served.final == forwarded.final  # bit for bit
    assert served.stdout.count("c_host_time:") == 1
