"""Test FMU: PD controller ``F = −kp·(x − xref) − kd·v`` evaluated in do_step (held inputs)."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class PD(Fmi2Slave):
    """PD law; output F [N] from inputs xref, x [m] and v [m/s]."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.kp = 5.0
        self.kd = 1.0
        self.xref = 0.0
        self.x = 0.0
        self.v = 0.0
        self.F = 0.0
        for name in ("kp", "kd"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        for name in ("xref", "x", "v"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        self.register_variable(Real("F", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.F = -self.kp * (self.x - self.xref) - self.kd * self.v
        return True
