"""Test FMU: explicit-Euler integrator x_{k+1} = x_k + h*u_k (no direct feedthrough).

Fails (do_step returns False after logging an error) once the step starts at t > fail_time,
and raises in exit_initialization_mode when x0 is NaN (fmi2Fatal).
"""

from pythonfmu import Fmi2Causality, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from cosim_test_base import CosimTestSlave


class CosimIntegrator(CosimTestSlave):
    UNITS = {"x": "m", "x0": "m", "fail_time": "s"}
    DECLARED_TYPES = {"u": ("Velocity", "m/s")}
    DEPENDENCIES = {"x": [], "steps": []}

    description = "x' = u by explicit Euler per communication step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.x = 0.0
        self.x0 = 0.0
        self.fail_time = 1e300
        self.steps = 0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous, description="rate"))
        self.register_variable(Real("x", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous, description="state"))
        self.register_variable(Real("x0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description="initial state",
                                    setter=self._set_x0))
        self.register_variable(Real("fail_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed,
                                    description="do_step fails when it starts after this time"))
        self.register_variable(Integer("steps", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete,
                                       description="number of steps taken"))

    def _set_x0(self, value):
        self.x0 = value
        self.x = value

    def exit_initialization_mode(self):
        if self.x0 != self.x0:  # pythonfmu turns the exception into fmi2Fatal
            self.log("x0 is NaN", Fmi2Status.error)
            raise ValueError("x0 is NaN")

    def do_step(self, current_time, step_size):
        if current_time > self.fail_time:
            self.log(f"integrator blew up at t={current_time:.6g}", Fmi2Status.error)
            return False
        self.x = self.x + step_size * self.u
        self.steps += 1
        return True
