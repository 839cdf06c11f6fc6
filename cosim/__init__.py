"""gyrostab co-simulation master: SSP 1.0 systems of FMI 2.0 co-simulation FMUs.

Public API (see :mod:`cosim.execution` and :mod:`cosim.run`)::

    import cosim
    system = cosim.load_system("build/GyroStabilizer.ssp")        # validated data objects
    result = cosim.simulate(system, parameter_set="lqr_1500", algorithm="gauss-seidel",
                            stop_time=60.0, record=("ship.*", "gyro.tau_roll"))
    result.time, result["ship.roll"], result.to_csv("out.csv")

    with cosim.Execution(system, step_size=1e-3) as ex:             # stepwise control
        rec = ex.add_observer(cosim.Recorder(["*.roll*"]))
        ex.initialize(); ex.simulate_until(10.0); ex.override("sensor.roll_meas", 0.0)
        ex.step(1000); res = ex.result()

Roles (libcosim's): :mod:`cosim.ssp` (reading SSP files), :mod:`cosim.ssp.system` (the system
model + validation), :mod:`cosim.slave` (the slave interface), :mod:`cosim.fmu_slave` and
:mod:`cosim.in_memory` (FMU and Python slaves), :mod:`cosim.algorithms` (Jacobi, Gauss-Seidel,
iterative) on :mod:`cosim.exchange` and :mod:`cosim.schedule` (decimation, order),
:mod:`cosim.observers` (recording), :mod:`cosim.manipulators` (scenarios).
"""

from . import interrupt as _interrupt

if _interrupt.running_as_cli():  # `python -m cosim`: SIGINT/SIGTERM set a flag from the start
    _interrupt.install()

from .algorithms import (
    ALGORITHMS,
    Algorithm,
    ConvergenceWarning,
    GaussSeidelAlgorithm,
    IterativeJacobiAlgorithm,
    JacobiAlgorithm,
)
from .execution import Execution
from .fmu_slave import FMUSlave
from .in_memory import InMemorySlave, in_memory_system
from .manipulators import Event, Manipulator, Scenario, ScenarioError, load_scenario, parse_event
from .observers import Observer, Recorder
from .result import SimulationResult
from .run import simulate
from .schedule import gauss_seidel_order
from .slave import FMUError, FMUTerminated, Slave
from .ssp import Component, Connection, System, SystemValidationError, Variable, load_system

__all__ = [
    "ALGORITHMS",
    "Algorithm",
    "Component",
    "Connection",
    "ConvergenceWarning",
    "Event",
    "Execution",
    "FMUError",
    "FMUSlave",
    "FMUTerminated",
    "GaussSeidelAlgorithm",
    "InMemorySlave",
    "IterativeJacobiAlgorithm",
    "JacobiAlgorithm",
    "Manipulator",
    "Observer",
    "Recorder",
    "Scenario",
    "ScenarioError",
    "SimulationResult",
    "Slave",
    "System",
    "SystemValidationError",
    "Variable",
    "gauss_seidel_order",
    "in_memory_system",
    "load_scenario",
    "load_system",
    "parse_event",
    "simulate",
]
