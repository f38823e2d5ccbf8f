"""Test FMU: static gain y = k*u with direct feedthrough (y is computed whenever it is read)."""

from pythonfmu import Fmi2Causality, Fmi2Variability, Real

from cosim_test_base import CosimTestSlave


class CosimGain(CosimTestSlave):
    UNITS = {"u": "m", "y": "m/s", "k": "1/s"}
    DEPENDENCIES = {"y": ["u"]}

    description = "y = k*u, direct feedthrough"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.k = 1.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous, description="input"))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous, description="k*u",
                                    getter=lambda: self.k * self.u))
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description="gain"))

    def do_step(self, current_time, step_size):
        return True
