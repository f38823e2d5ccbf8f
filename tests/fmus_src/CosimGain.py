"""Test FMU: static gain y = k*u (if enable) with direct feedthrough (evaluated whenever read).

Also carries discrete feedthrough signals for the Integer/Boolean transfer tests:
count_out = count_in + 1 and positive = (u > 0).
"""

from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real

from cosim_test_base import CosimTestSlave


class CosimGain(CosimTestSlave):
    UNITS = {"u": "m", "y": "m/s", "k": "1/s"}
    DEPENDENCIES = {"y": ["u", "enable"], "count_out": ["count_in"], "positive": ["u"]}

    description = "y = k*u if enable else 0, direct feedthrough"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.k = 1.0
        self.enable = True
        self.count_in = 0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous, description="input"))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous, description="k*u if enable",
                                    getter=lambda: self.k * self.u if self.enable else 0.0))
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description="gain"))
        self.register_variable(Boolean("enable", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete, description="y = 0 when false"))
        self.register_variable(Integer("count_in", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete, description="a count"))
        self.register_variable(Integer("count_out", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete, description="count_in + 1",
                                       getter=lambda: self.count_in + 1))
        self.register_variable(Boolean("positive", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete, description="u > 0",
                                       getter=lambda: self.u > 0))

    def do_step(self, current_time, step_size):
        return True
