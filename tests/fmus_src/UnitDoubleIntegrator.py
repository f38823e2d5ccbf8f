"""Test FMU: three unit-inertia joints q'' = tau + tau_dist, integrated exactly over each step.

Same variable names and units as the robopid plant FMU (``tau[i]``, ``tau_dist[i]`` in N.m, ``q[i]``,
``qd[i]``, ``qdd[i]``; parameters ``q0[i]``, ``qd0[i]``), so a disturbance torque *is* an
acceleration (rad/s²) and the λ-PID loop around it is the paper's ideal loop of eqs 14-16.
With the inputs held over ``[t, t + h]`` (a = tau + tau_dist)::

    q  <- q + h qd + a h² / 2
    qd <- qd + a h

``q``, ``qd`` have no direct feedthrough; ``qdd = tau + tau_dist`` has.
"""

from pythonfmu import Fmi2Causality, Fmi2Variability, Real

from cosim_test_base import CosimTestSlave

N = 3


def _names(base):
    return [f"{base}[{i}]" for i in range(1, N + 1)]


class UnitDoubleIntegrator(CosimTestSlave):
    UNITS = {**{n: "N.m" for n in _names("tau") + _names("tau_dist")},
             **{n: "rad" for n in _names("q") + _names("q0")},
             **{n: "rad/s" for n in _names("qd") + _names("qd0")},
             **{n: "rad/s2" for n in _names("qdd")}}
    DEPENDENCIES = {**{n: [] for n in _names("q") + _names("qd")},
                    **{f"qdd[{i}]": [f"tau[{i}]", f"tau_dist[{i}]"] for i in range(1, N + 1)}}

    description = "unit-inertia double integrators q'' = tau + tau_dist, exact per step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.tau = [0.0] * N
        self.tau_dist = [0.0] * N
        self.q = [0.0] * N
        self.qd = [0.0] * N
        for i in range(N):
            self._register(i)

    def _register(self, i):
        j = i + 1
        cont, fixed = Fmi2Variability.continuous, Fmi2Variability.fixed

        def setter(attr):
            return lambda v: getattr(self, attr).__setitem__(i, float(v))

        self.register_variable(Real(f"tau[{j}]", causality=Fmi2Causality.input, variability=cont,
                                    description="torque (= acceleration)", start=0.0,
                                    getter=lambda: self.tau[i], setter=setter("tau")))
        self.register_variable(Real(f"tau_dist[{j}]", causality=Fmi2Causality.input, variability=cont,
                                    description="disturbance torque (= acceleration)", start=0.0,
                                    getter=lambda: self.tau_dist[i], setter=setter("tau_dist")))
        self.register_variable(Real(f"q[{j}]", causality=Fmi2Causality.output, variability=cont,
                                    description="position", getter=lambda: self.q[i]))
        self.register_variable(Real(f"qd[{j}]", causality=Fmi2Causality.output, variability=cont,
                                    description="velocity", getter=lambda: self.qd[i]))
        self.register_variable(Real(f"qdd[{j}]", causality=Fmi2Causality.output, variability=cont,
                                    description="acceleration tau + tau_dist",
                                    getter=lambda: self.tau[i] + self.tau_dist[i]))
        self.register_variable(Real(f"q0[{j}]", causality=Fmi2Causality.parameter, variability=fixed,
                                    description="initial position", start=0.0,
                                    getter=lambda: self.q[i], setter=setter("q")))
        self.register_variable(Real(f"qd0[{j}]", causality=Fmi2Causality.parameter, variability=fixed,
                                    description="initial velocity", start=0.0,
                                    getter=lambda: self.qd[i], setter=setter("qd")))

    def do_step(self, current_time, step_size):
        h = step_size
        for i in range(N):
            a = self.tau[i] + self.tau_dist[i]
            self.q[i] += h * self.qd[i] + 0.5 * a * h * h
            self.qd[i] += a * h
        return True
