"""Run one SSP in one external co-simulation engine and save the trajectories.

Used as a *subprocess* by the interop tests and by ``bench/bench_interop.py``, so that an engine
that crashes (libcosim segfaults on some inputs, the ecos CLI segfaults without a loadable
libpython) cannot take pytest down with it::

    python tests/interop/engines.py ENGINE SSP --set NAME --stop T --step H \
        --var ship.roll --var motor.precession --out result.npz [--kw KEY=JSON ...]

ENGINE is one of

``master``
    our master, ``cosim.Execution(..., algorithm="jacobi")`` stepped like ``cosim.simulate``
    (``--kw`` passes Execution options).
``libcosim``
    libcosimpy 0.0.6 ``CosimExecution.from_ssp_file``. The SSD's ``osp:FixedStepAlgorithm``
    annotation is used when its ``baseStepSize`` equals ``H`` (``numWorkerThreads="0"`` steps
    the FMUs inline on this thread); otherwise the step is passed explicitly. Never neither:
    that segfaults. libcosimpy cannot name a parameter set, so the requested set is applied as
    initial values on top of libcosim's own choice (the first binding of each component).
``libcosim_osp``
    libcosim from an ``OspSystemStructure.xml`` (``--kw osp="PATH"``), on libcosim's thread
    pool (the OSP format cannot ask for inline stepping).
``ecospy``
    ecospy 0.7.2 in process, under a 1-CPU affinity (set before ecospy is imported, so TBB
    starts no worker threads and every FMU call stays on the Python thread).
``ecos_cli``
    the ``ecos`` binary shipped in the ecospy wheel, run *without* LD_PRELOAD; values come
    from its CSV, which ``std::to_string`` prints with 6 decimals.
``fmpy``
    ``fmpy.ssp.simulation.simulate_ssp`` with the set passed explicitly (fmpy ignores the SSD
    bindings). fmpy does no initial exchange (every connector starts at 0.0) and labels the
    values *after* the step from t with t; here they are moved to t + h.
``cofmupy``
    CoFmuPy 1.0.0 (``cofmupy.Coordinator``, ``cosim_method="jacobi"``) in its own interpreter
    (``--kw python=PATH``, else ``$GYROSTAB_COFMUPY_PYTHON``, else this one if it has
    cofmupy; ``cofmupy_child.py``). CoFmuPy steps each strongly connected group of its graph
    in order and copies a group's outputs to the next groups at once: the wave (a group of its
    own) reaches the ship in the same step, Gauss-Seidel. The harness feeds the wave's links
    one step late instead (``delay_from``), which is our Jacobi, and sets the connected inputs
    to our master's initial exchange before the first step (CoFmuPy exchanges nothing at
    start). CoFmuPy sets Real values only (``fmi2SetReal``): a set that needs another type
    (``controller.mode`` is a String) is refused here, naming the parameter.

Output (``.npz``): ``time`` = k·h for k = 0..N (N = round(T/H)), one array per ``--var`` of
length N + 1 holding the value at that communication point (NaN where the engine gives none),
and ``meta`` (JSON): engine, wall times [s] (``load``: create + initialise, ``step``: stepping
only, ``total``), ``step_cpu`` [s] (CPU of the stepping, children included), the number of
steps the engine actually took, and engine-specific notes.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

ENGINES = ("master", "libcosim", "libcosim_osp", "ecospy", "ecos_cli", "fmpy", "cofmupy")
NANO = 1_000_000_000


def ecos_binary() -> pathlib.Path:
    """Path of the ``ecos`` CLI inside the installed ecospy wheel (made executable)."""
    import importlib.util

    spec = importlib.util.find_spec("ecospy")
    if spec is None or spec.origin is None:
        raise FileNotFoundError("ecospy is not installed")
    binary = pathlib.Path(spec.origin).parent / "binaries" / "ecos"
    if not os.access(binary, os.X_OK):
        binary.chmod(binary.stat().st_mode | 0o111)  # the wheel ships it without +x
    return binary


def _cpu() -> float:
    """CPU seconds of this process and its waited-for children (user + system)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _grid(stop_time: float, step_size: float) -> tuple[int, np.ndarray]:
    n_steps = round(stop_time / step_size)
    if abs(n_steps * step_size - stop_time) > 1e-9 * max(1.0, stop_time):
        raise ValueError(f"stop time {stop_time} s is not a whole number of {step_size} s steps")
    return n_steps, np.arange(n_steps + 1) * step_size


def _split(variable: str) -> tuple[str, str]:
    instance, _, name = variable.partition(".")
    if not name:
        raise ValueError(f"variable {variable!r} must be 'instance.name'")
    return instance, name


def _libcosim_variables(execution, settable: bool = False) -> tuple[dict, dict, dict]:
    """``(index, refs, types)`` by instance and ``(instance, variable)`` name.

    If a model has two variables of the same name (seen: Gyro's parameter and output
    ``spin_speed``), ``settable=True`` picks the parameter/input one, otherwise the other.
    """
    from libcosimpy.CosimEnums import CosimVariableCausality

    writable = {CosimVariableCausality.PARAMETER.value, CosimVariableCausality.INPUT.value}
    index, refs, types = {}, {}, {}
    for info in execution.slave_infos():
        name = info.name.decode()
        index[name] = info.index
        for var in execution.slave_variables(info.index):
            key = (name, var.name.decode())
            if key in refs and (var.causality in writable) != settable:
                continue
            refs[key] = var.reference
            types[key] = var.type
    return index, refs, types


def _libcosim_observe(execution, stop_time: float, step_size: float, variables: list[str],
                      t0: float, scenario: str | None = None) -> tuple[dict, dict]:
    """Record ``variables`` at every step with a time-series observer and run to the end."""
    from ctypes import POINTER, c_double, c_int, c_int64, c_size_t, c_uint32

    from libcosimpy._internal import libcosimc, wrap_function
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    n_steps, _ = _grid(stop_time, step_size)
    h_ns = round(step_size * NANO)
    index, refs, _ = _libcosim_variables(execution)
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 1)
    execution.add_observer(observer)
    for var in variables:
        key = _split(var)
        observer.start_time_series(index[key[0]], refs[key], CosimVariableType.REAL)
    if scenario is not None:
        manager = CosimManipulator.create_scenario_manager()
        execution.add_manipulator(manager)
        if not execution.load_scenario(manager, scenario):
            raise RuntimeError(f"libcosim: cannot load scenario {scenario}")
    t1, c1 = time.perf_counter(), _cpu()
    execution.simulate_until(n_steps * h_ns)
    t2, c2 = time.perf_counter(), _cpu()
    # libcosimpy's own time_series_real_samples drops one sample (it trims every step number
    # equal to 0, including step 0 itself), so the C function is called directly.
    count = n_steps + 1
    get = wrap_function(
        lib=libcosimc(), funcname="cosim_observer_slave_get_real_samples",
        argtypes=[POINTER(CosimObserver), c_int, c_uint32, c_int64, c_size_t,
                  c_double * count, c_int64 * count, c_int64 * count],
        restype=c_int64)
    out = {}
    steps_taken = -1
    for var in variables:
        key = _split(var)
        samples, steps, times = (c_double * count)(), (c_int64 * count)(), (c_int64 * count)()
        got = get(observer.ptr(), index[key[0]], refs[key], 0, count, samples, steps, times)
        if got < 0:
            raise RuntimeError(f"libcosim: no samples for {var}")
        values = np.full(count, np.nan)
        step_numbers = np.frombuffer(steps, dtype=np.int64)[:got]
        values[step_numbers] = np.frombuffer(samples, dtype=np.float64)[:got]
        out[var] = values
        steps_taken = max(steps_taken, int(step_numbers.max()))
    return out, {"steps": steps_taken, "load": t1 - t0, "step": t2 - t1, "step_cpu": c2 - c1,
                 "scenario": scenario}


def run_libcosim(ssp: str, set_name: str, stop_time: float, step_size: float,
                 variables: list[str], overrides: dict | None = None,
                 scenario: str | None = None, zero_inputs_first_step: bool = False,
                 worker_pool: bool = False) -> tuple[dict, dict]:
    """libcosim through libcosimpy ``from_ssp_file``; see the module docstring.

    ``overrides`` (``{"instance.name": value}``) are applied as initial values after the set;
    ``scenario`` is a libcosim scenario JSON/YAML file. ``zero_inputs_first_step`` reproduces
    fmpy's start-up: a generated scenario overrides every connected input with 0.0 for the
    step from t = 0 and removes the overrides at t = h. ``worker_pool`` passes the step size
    explicitly, which makes libcosim step the FMUs on its default thread pool (benchmarks).
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    from cosim.ssp.reader import load_system

    log_output_level(CosimLogLevel.ERROR)
    system = load_system(ssp)
    h_ns = round(step_size * NANO)
    annotated = system.base_step_size
    t0 = time.perf_counter()
    if annotated is not None and round(annotated * NANO) == h_ns and not worker_pool:
        execution = CosimExecution.from_ssp_file(ssp)
        algorithm = "SSD annotation (osp:FixedStepAlgorithm)"
    else:
        execution = CosimExecution.from_ssp_file(ssp, step_size=h_ns)
        algorithm = "explicit step size (default worker pool)"
    index, refs, types = _libcosim_variables(execution, settable=True)
    setters = {
        CosimVariableType.REAL.value: execution.real_initial_value,
        CosimVariableType.INTEGER.value: execution.integer_initial_value,
        CosimVariableType.BOOLEAN.value: execution.boolean_initial_value,
        CosimVariableType.STRING.value: execution.string_initial_value,
    }
    values = [(instance, name, value)
              for instance, pars in system.parameter_values(set_name).items()
              for name, value in pars.items()]
    values += [(*_split(var), value) for var, value in (overrides or {}).items()]
    for instance, name, value in values:
        key = (instance, name)
        if key not in refs:
            raise KeyError(f"libcosim: {instance}.{name} is not an FMU variable")
        if not setters[types[key]](index[instance], refs[key], value):
            raise RuntimeError(f"libcosim: cannot set {instance}.{name} = {value!r}")
    if zero_inputs_first_step:
        if scenario is not None:
            raise ValueError("zero_inputs_first_step and scenario cannot be combined")
        from cosim.ssp.export import EngineEvent, libcosim_scenario

        events = [EngineEvent(t, f"{c.end_element}.{c.end_connector}", "real", 0.0, action)
                  for c in system.connections
                  for t, action in ((0.0, "override"), (step_size, "reset"))]
        handle, scenario = tempfile.mkstemp(prefix="fmpy_start_", suffix=".json")
        with os.fdopen(handle, "w") as stream:
            stream.write(libcosim_scenario(events, end=step_size))
    try:
        out, meta = _libcosim_observe(execution, stop_time, step_size, variables, t0, scenario)
    finally:
        if zero_inputs_first_step:
            os.unlink(scenario)
    meta.update(algorithm=algorithm, parameters_applied=len(values),
                zero_inputs_first_step=zero_inputs_first_step)
    return out, meta


def run_ecospy(ssp: str, set_name: str, stop_time: float, step_size: float,
               variables: list[str], pin: bool = True) -> tuple[dict, dict]:
    """ecospy in process under a 1-CPU affinity (``pin=False``: all CPUs, TBB workers)."""
    if "ecospy" in sys.modules:
        raise RuntimeError("ecospy must be imported after the CPU affinity is set")
    if pin:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[os.getpid() % len(cpus)]})
    from ecospy import EcosLib, EcosSimulation

    EcosLib.set_log_level("err")
    n_steps, _ = _grid(stop_time, step_size)
    ids = [var.replace(".", "::", 1) for var in variables]
    out = {var: np.empty(n_steps + 1) for var in variables}
    arrays = [out[var] for var in variables]
    t0 = time.perf_counter()
    sim = EcosSimulation(ssp_path=ssp, step_size=step_size)
    if not sim.init(parameter_set=set_name):
        raise RuntimeError(f"ecospy: init(parameter_set={set_name!r}) failed: "
                           f"{EcosLib.get_last_error()}")
    t1, c1 = time.perf_counter(), _cpu()
    get = sim.get_real
    for array, ident in zip(arrays, ids, strict=True):
        array[0] = get(ident)
    step = sim.step
    for k in range(1, n_steps + 1):
        step(1)
        for array, ident in zip(arrays, ids, strict=True):
            array[k] = get(ident)
    t2, c2 = time.perf_counter(), _cpu()
    final_time = sim.get_time()
    sim.terminate()
    sim.free()
    meta = {"steps": n_steps, "final_time": final_time, "load": t1 - t0, "step": t2 - t1,
            "step_cpu": c2 - c1,
            "affinity": sorted(os.sched_getaffinity(0))}
    return out, meta


def run_ecos_cli(ssp: str, set_name: str, stop_time: float, step_size: float,
                 variables: list[str], preload: str | None = None,
                 scenario: str | None = None, stop_margin: float = 0.0) -> tuple[dict, dict]:
    """The ecos CLI as a child process, without LD_PRELOAD unless ``preload`` is given.

    ``stop_margin`` [s] is added to ``--stopTime`` (the CLI stops one step early when its
    accumulated clock plus a step overshoots the stop time; half a step fixes that).

    ``scenario`` is an Ecos ScenarioConfig XML passed as ``--scenarioConfig``.
    """
    from cosim.ssp.export import ECOS_CSV_NS
    from cosim.ssp.reader import load_system

    n_steps, _ = _grid(stop_time, step_size)
    system = load_system(ssp)
    env = dict(os.environ)
    env.pop("LD_PRELOAD", None)
    if preload:
        env["LD_PRELOAD"] = preload
    with tempfile.TemporaryDirectory(prefix="ecos_cli_") as work:
        by_instance: dict[str, list[str]] = {}
        for var in variables:
            instance, name = _split(var)
            by_instance.setdefault(instance, []).append(name)
        components = "".join(
            f'<ecos:component name="{inst}">'
            + "".join(f'<ecos:variable name="{n}"/>' for n in names)
            + "</ecos:component>" for inst, names in by_instance.items())
        csv_config = pathlib.Path(work, "CsvConfig.xml")
        csv_config.write_text(f'<ecos:CsvConfig xmlns:ecos="{ECOS_CSV_NS}">'
                              f"<ecos:components>{components}</ecos:components></ecos:CsvConfig>")
        command = [str(ecos_binary()), "simulate", "--path", str(pathlib.Path(ssp).resolve()),
                   "--stepSize", repr(step_size), "--stopTime", repr(stop_time + stop_margin),
                   "--parameterSet", set_name, "--csvConfig", str(csv_config),
                   "--logLevel", "warn"]
        if scenario is not None:
            command += ["--scenarioConfig", str(pathlib.Path(scenario).resolve())]
        t0, c0 = time.perf_counter(), _cpu()
        proc = subprocess.run(command, cwd=work, env=env, capture_output=True, text=True,
                              timeout=900)
        t1, c1 = time.perf_counter(), _cpu()
        meta = {"returncode": proc.returncode, "command": command, "preload": preload,
                "stderr": proc.stderr[-2000:], "stdout": proc.stdout[-2000:],
                "load": float("nan"), "step": t1 - t0, "step_cpu": c1 - c0}
        if proc.returncode != 0:
            return {}, meta
        csv = pathlib.Path(work, f"{system.name}.csv")
        if not csv.exists():
            candidates = list(pathlib.Path(work).glob("*.csv"))
            if len(candidates) != 1:
                raise RuntimeError(f"ecos CLI wrote no CSV (rc 0); files: {candidates}")
            csv = candidates[0]
        header = [h.strip() for h in csv.open().readline().split(",")]
        data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    iterations = data[:, header.index("iterations")].astype(int)
    out = {}
    for var in variables:
        column = header.index(var.replace(".", "::", 1) + "[REAL]")
        values = np.full(n_steps + 1, np.nan)
        keep = iterations <= n_steps
        values[iterations[keep]] = data[keep, column]
        out[var] = values
    meta["steps"] = int(iterations.max())
    return out, meta


def run_fmpy(ssp: str, set_name: str, stop_time: float, step_size: float,
             variables: list[str]) -> tuple[dict, dict]:
    """fmpy's ``simulate_ssp`` with the named set passed by hand; see the module docstring."""
    import fmpy.ssp.simulation as fmpy_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    from cosim.ssp.reader import load_system

    # fmpy 0.3.32's set_value raises "Unsupported type: String" and our sets choose the
    # control law by a String parameter (controller.mode): add the missing branch.
    plain_set_value = fmpy_ssp.set_value

    def set_value(component, name, value):
        variable = component.variables[name]
        if variable.type == "String":
            component.fmu.setString([variable.valueReference], [str(value)])
        else:
            plain_set_value(component, name, value)

    fmpy_ssp.set_value = set_value

    n_steps, _ = _grid(stop_time, step_size)
    system = load_system(ssp)
    parameters = ParameterSet(name=set_name)
    for instance, pset in system.parameter_set(set_name).items():
        for par in pset.values:
            kind = "Integer" if par.type == "Enumeration" else par.type
            parameters.parameters.append(Parameter(name=f"{instance}.{par.name}", type=kind,
                                                   value=par.value))
    t0, c0 = time.perf_counter(), _cpu()
    rows = fmpy_ssp.simulate_ssp(ssp, stop_time=stop_time, step_size=step_size,
                                 parameter_set=parameters)
    t1, c1 = time.perf_counter(), _cpu()
    # Row i is labelled t_i (accumulated in floating point) and holds the values after the
    # step from t_i, i.e. at t_i + h: put it at grid index i + 1.
    taken = len(rows)
    out = {}
    for var in variables:
        values = np.full(n_steps + 1, np.nan)
        m = min(taken, n_steps)
        values[1:m + 1] = rows[var][:m]
        out[var] = values
    meta = {"steps": taken, "extra_steps": taken - n_steps, "load": float("nan"),
            "patches": ["set_value: String parameters via fmi2SetString"],
            "step": t1 - t0, "step_cpu": c1 - c0, "last_row_time": float(rows["time"][-1])}
    return out, meta


def run_master(ssp: str, set_name: str, stop_time: float, step_size: float,
               variables: list[str], **options) -> tuple[dict, dict]:
    """Our master (Jacobi), with extra ``cosim.Execution`` ``options``.

    Same steps as ``cosim.simulate(ssp, parameter_set=..., stop_time=..., step_size=...,
    algorithm="jacobi", record=variables)``, spelled out so that loading + initialisation and
    the stepping are timed apart like the other engines.
    """
    from cosim.execution import Execution
    from cosim.observers import Recorder

    n_steps, _ = _grid(stop_time, step_size)
    t0 = time.perf_counter()
    execution = Execution(ssp, parameter_set=set_name, stop_time=stop_time,
                          step_size=step_size, algorithm="jacobi", **options)
    execution.add_observer(Recorder(list(variables)))
    execution.setup()
    execution.initialize()
    t1, c1 = time.perf_counter(), _cpu()
    execution.simulate_until(stop_time)
    t2, c2 = time.perf_counter(), _cpu()
    execution.close()
    result = execution.result()
    index = np.rint(np.asarray(result.time) / step_size).astype(int)
    keep = (index >= 0) & (index <= n_steps)
    out = {}
    for var in variables:
        values = np.full(n_steps + 1, np.nan)
        values[index[keep]] = np.asarray(result[var])[keep]
        out[var] = values
    meta = {"steps": int(index.max()), "samples": len(index), "load": t1 - t0,
            "step": t2 - t1, "step_cpu": c2 - c1, "options": options}
    return out, meta


def run_libcosim_osp(ssp: str, set_name: str, stop_time: float, step_size: float,
                     variables: list[str], osp: str | None = None) -> tuple[dict, dict]:
    """libcosim from an ``OspSystemStructure.xml`` (``osp``, e.g. written by cosim.ssp.export).

    The OSP format has no worker-thread option, so libcosim steps the FMUs on its thread pool
    (slow with pythonfmu: keep these runs short). ``set_name`` is only recorded: the set is the
    one baked into the XML's ``<InitialValues>``.
    """
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    if osp is None:
        raise ValueError("libcosim_osp needs --osp PATH")
    t0 = time.perf_counter()
    execution = CosimExecution.from_osp_config_file(osp)
    values, meta = _libcosim_observe(execution, stop_time, step_size, variables, t0)
    meta["osp"] = osp
    return values, meta


def cofmupy_python(python: str | None = None) -> str | None:
    """The interpreter that has CoFmuPy: ``python``, ``$GYROSTAB_COFMUPY_PYTHON``, or this one
    if it can import cofmupy; ``None`` if none."""
    import importlib.util

    given = python or os.environ.get("GYROSTAB_COFMUPY_PYTHON")
    if given:
        return given
    return sys.executable if importlib.util.find_spec("cofmupy") is not None else None


def cofmupy_real_values(ssp: str, set_name: str) -> dict[str, dict[str, float]]:
    """The set's parameter values as CoFmuPy can apply them: Real ones only.

    Raises
    ------
    ValueError
        The set gives a parameter of another type a value other than the FMU's start value
        (CoFmuPy 1.0.0 writes every value with ``fmi2SetReal``).
    """
    from cosim.ssp.reader import load_system

    system = load_system(ssp)
    values: dict[str, dict[str, float]] = {}
    for instance, params in system.parameter_values(set_name).items():
        variables = system.components[instance].variables
        for name, value in params.items():
            var = variables[name]
            if var.type == "Real":
                values.setdefault(instance, {})[name] = float(value)
            elif value != var.start:
                raise ValueError(
                    f"CoFmuPy sets Real values only: set {set_name!r} needs "
                    f"{instance}.{name} = {value!r} ({var.type}, FMU start {var.start!r})")
    return values


def run_cofmupy(ssp: str, set_name: str, stop_time: float, step_size: float,
                variables: list[str], python: str | None = None) -> tuple[dict, dict]:
    """CoFmuPy in its own interpreter (``cofmupy_child.py``); see the module docstring."""
    import cosim
    from cosim.ssp.reader import load_system

    real = cofmupy_real_values(ssp, set_name)  # first: a set CoFmuPy cannot apply is refused
    interpreter = cofmupy_python(python)
    if interpreter is None:
        raise RuntimeError("no interpreter with cofmupy: pass --kw python=PATH or set "
                           "GYROSTAB_COFMUPY_PYTHON")
    n_steps, _ = _grid(stop_time, step_size)
    system = load_system(ssp)
    with cosim.Execution(system, parameter_set=set_name, step_size=step_size) as ex:
        ex.initialize()  # our initial exchange: the connected inputs' values at t = 0
        initial: dict[str, dict[str, list[float]]] = {}
        for link in system.connections:
            initial.setdefault(link.end_element, {})[link.end_connector] = [
                float(ex.get(link.target))]
    sources = {link.start_element for link in system.connections}
    inputs = {link.end_element for link in system.connections}
    config = {"fmus": [{"id": c.name, "path": str(c.fmu_path),
                        "initialization": real.get(c.name, {})}
                       for c in system.components.values()],
              "connections": [[k.start_element, k.start_connector, k.end_element,
                               k.end_connector] for k in system.connections],
              # a source without inputs is a group of its own: CoFmuPy feeds it forward
              "delay_from": sorted(sources - inputs),
              "steps": n_steps, "step_size": step_size, "variables": variables,
              "initial_inputs": initial}
    with tempfile.TemporaryDirectory(prefix="cofmupy_") as work:
        cfg, out = pathlib.Path(work) / "config.json", pathlib.Path(work) / "out.npz"
        cfg.write_text(json.dumps(config))
        child = pathlib.Path(__file__).resolve().parent / "cofmupy_child.py"
        c0 = _cpu()
        proc = subprocess.run([interpreter, str(child), str(cfg), str(out)], cwd=work,
                              capture_output=True, text=True)
        cpu = _cpu() - c0
        meta: dict = {"returncode": proc.returncode, "stderr": proc.stderr[-4000:],
                      "python": interpreter, "delay_from": config["delay_from"],
                      "step_cpu": cpu}
        values = {v: np.full(n_steps + 1, np.nan) for v in variables}
        if proc.returncode == 0:
            with np.load(out) as data:
                meta.update(json.loads(str(data["meta"])))
                for v in variables:
                    values[v] = data[v]
    return values, meta


#: exit status of the harness when the engine it ran reported failure (its meta is still written)
ENGINE_FAILED = 3

RUNNERS = {"master": run_master, "libcosim": run_libcosim, "libcosim_osp": run_libcosim_osp,
           "ecospy": run_ecospy, "ecos_cli": run_ecos_cli, "fmpy": run_fmpy,
           "cofmupy": run_cofmupy}


def run(engine: str, ssp: str | os.PathLike, set_name: str, stop_time: float,
        step_size: float, variables: list[str], out: str | os.PathLike,
        timeout: float = 900.0, **options) -> dict:
    """Run ``engine`` in a fresh Python process and return its result.

    ``options`` are passed to the engine's ``run_<engine>`` function as keyword arguments
    (JSON-encoded on the command line), e.g. ``overrides={"controller.enable_time": 5.0}``,
    ``scenario=PATH``, ``preload=PATH`` (ecos_cli), ``osp=PATH`` (libcosim_osp) or master
    options.

    Returns
    -------
    dict
        ``time`` (ndarray), one ndarray per variable, ``meta`` (dict, see the module
        docstring) and ``returncode`` of the child process. A crash of the engine shows as a
        non-zero ``returncode`` (e.g. -11 for SIGSEGV) and an empty result, never as an
        exception here.
    """
    command = [sys.executable, str(pathlib.Path(__file__).resolve()), engine, str(ssp),
               "--set", set_name, "--stop", repr(stop_time), "--step", repr(step_size),
               "--out", str(out)]
    for key, value in options.items():
        command += ["--kw", f"{key}={json.dumps(value)}"]
    for var in variables:
        command += ["--var", var]
    t0 = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    result: dict = {"returncode": proc.returncode, "wall": wall,
                    "stderr": (proc.stderr[-4000:] + proc.stdout[-2000:])}
    # A child whose engine failed (ENGINE_FAILED) still writes its meta: keep it for the message.
    if proc.returncode in (0, ENGINE_FAILED) and pathlib.Path(out).exists():
        with np.load(out) as data:
            for key in data.files:
                result[key] = data[key]
        result["meta"] = json.loads(str(result["meta"]))
    return result


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point of the subprocess (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("engine", choices=ENGINES)
    parser.add_argument("ssp")
    parser.add_argument("--set", default="default", dest="set_name")
    parser.add_argument("--stop", type=float, required=True)
    parser.add_argument("--step", type=float, required=True)
    parser.add_argument("--var", action="append", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--kw", action="append", default=[],
                        help="KEY=JSON keyword argument of the engine's runner")
    args = parser.parse_args(argv)
    kwargs = {}
    for item in args.kw:
        key, _, value = item.partition("=")
        kwargs[key] = json.loads(value)
    t0 = time.perf_counter()
    values, meta = RUNNERS[args.engine](args.ssp, args.set_name, args.stop, args.step,
                                        args.var, **kwargs)
    meta["engine"] = args.engine
    meta["total"] = time.perf_counter() - t0
    _, grid = _grid(args.stop, args.step)
    np.savez(args.out, time=grid, meta=json.dumps(meta), **values)
    # An engine run as a child process (the ecos CLI) may fail without raising here: the
    # harness never reports such a run as a success.
    return ENGINE_FAILED if meta.get("returncode", 0) != 0 else 0


if __name__ == "__main__":
    sys.exit(main())
