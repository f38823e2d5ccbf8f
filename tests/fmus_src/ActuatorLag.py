"""Test FMU: a first-order-lag actuator for three joints, ``T tau_out' = tau_in - tau_out``.

A "third-party" model the master was not written for: it sits between the controller's
``tau`` and the plant's ``tau``. Exact discretisation for ``tau_in`` held over the step::

    tau_out <- tau_in + (tau_out - tau_in) exp(-h / T)

``tau_out`` has no direct feedthrough (it is the lag's state); it starts at ``tau_in`` at the
end of initialization (no start transient), or at 0 when ``start_at_input`` is false.
"""

import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Real

from cosim_test_base import CosimTestSlave

N = 3


def _names(base):
    return [f"{base}[{i}]" for i in range(1, N + 1)]


class ActuatorLag(CosimTestSlave):
    UNITS = {"time_constant": "s", **{n: "N.m" for n in _names("tau_in") + _names("tau_out")}}
    DEPENDENCIES = {n: [] for n in _names("tau_out")}

    description = "first-order lag tau_out = tau_in / (T s + 1), exact per step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time_constant = 0.01
        self.start_at_input = True
        self.tau_in = [0.0] * N
        self.tau_out = [0.0] * N
        self.register_variable(Real("time_constant", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description="time constant T", start=0.01))
        self.register_variable(Boolean("start_at_input", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed,
                                       description="tau_out = tau_in at the end of initialization", start=True))
        for i in range(N):
            self._register(i)

    def _register(self, i):
        j = i + 1
        cont = Fmi2Variability.continuous
        self.register_variable(Real(f"tau_in[{j}]", causality=Fmi2Causality.input, variability=cont,
                                    description="commanded torque", start=0.0, getter=lambda: self.tau_in[i],
                                    setter=lambda v: self.tau_in.__setitem__(i, float(v))))
        self.register_variable(Real(f"tau_out[{j}]", causality=Fmi2Causality.output, variability=cont,
                                    description="delivered torque", getter=lambda: self.tau_out[i]))

    def exit_initialization_mode(self):
        if not self.time_constant > 0:
            self.log(f"time_constant = {self.time_constant!r} s; expected > 0")
            raise ValueError("time_constant must be > 0")
        if self.start_at_input:
            self.tau_out = list(self.tau_in)

    def do_step(self, current_time, step_size):
        a = math.exp(-step_size / self.time_constant)
        for i in range(N):
            self.tau_out[i] = self.tau_in[i] + (self.tau_out[i] - self.tau_in[i]) * a
        return True
