"""Test FMU: mass-spring-damper ``m·a = F − k·x − c·v`` (semi-implicit Euler, 10 sub-steps).

Built by the cosim tests with pythonfmu (``--handle-state``). ``fail_time >= 0`` makes the step
that starts at or after that time log an error and return False (fmi2Discard), to test the
master's failure path without a Python exception (which pythonfmu 0.7.0 turns into fmi2Fatal
and a use-after-free on fmi2FreeInstance).
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class Plant(Fmi2Slave):
    """Mass-spring-damper with force input F and outputs x [m], v [m/s]."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m = 1.0
        self.k = 5.0
        self.c = 1.0
        self.x0 = 1.0
        self.fail_time = -1.0
        self.F = 0.0
        self.x = 0.0
        self.v = 0.0
        tunable = Fmi2Variability.tunable
        for name in ("m", "k", "c", "fail_time"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=tunable))
        self.register_variable(Real("x0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("F", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output))
        self.register_variable(Real("v", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.x = self.x0
        self.v = 0.0

    def do_step(self, current_time, step_size):
        if self.fail_time >= 0.0 and current_time >= self.fail_time - 1e-12:
            self.log(f"plant.x = {self.x!r}: blew up at t = {current_time:.6g} s",
                     Fmi2Status.error)
            return False
        n = 10
        dt = step_size / n
        for _ in range(n):
            a = (self.F - self.k * self.x - self.c * self.v) / self.m
            self.v += dt * a
            self.x += dt * self.v
        return True
