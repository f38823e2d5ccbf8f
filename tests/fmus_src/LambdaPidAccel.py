"""Test FMU: robopid's discrete λ-PID law (eq 13, `robopid.control.pid.LambdaPID`) alone, n = 3.

``tau[i] = u_i``: the acceleration command itself, without any robot model, for the
unit-inertia plant ``UnitDoubleIntegrator`` (there torque = acceleration). Gains from eq 25
(`robopid.control.tuning.lambda_tuning` of the parameter ``lambda``). ``tau`` depends directly
on ``q`` (the derivative of the filtered measurement); the state starts bumpless on the ``q``
input at the end of initialization; ``do_step`` advances the exact zero-order-hold law.
"""

from pythonfmu import Fmi2Causality, Fmi2Variability, Real

from cosim_test_base import CosimTestSlave

N = 3


def _names(base):
    return [f"{base}[{i}]" for i in range(1, N + 1)]


class LambdaPidAccel(CosimTestSlave):
    UNITS = {"lambda": "s", **{n: "rad" for n in _names("q") + _names("q_ref")},
             **{n: "N.m" for n in _names("tau")}}
    DEPENDENCIES = {f"tau[{i}]": [f"q[{i}]"] for i in range(1, N + 1)}

    description = "lambda-PID law of eq 13 (robopid.control.pid.LambdaPID), tau = u"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.lam = 0.5
        self.q = [0.0] * N
        self.q_ref = [0.0] * N
        self.pid = None
        self.register_variable(Real("lambda", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description="closed-loop time constant",
                                    start=0.5, getter=lambda: self.lam, setter=self._set_lambda))
        for i in range(N):
            self._register(i)

    def _set_lambda(self, value):
        self.lam = float(value)

    def _register(self, i):
        j = i + 1
        cont = Fmi2Variability.continuous

        def setter(attr):
            return lambda v: getattr(self, attr).__setitem__(i, float(v))

        self.register_variable(Real(f"q[{j}]", causality=Fmi2Causality.input, variability=cont,
                                    description="measured position", start=0.0,
                                    getter=lambda: self.q[i], setter=setter("q")))
        self.register_variable(Real(f"q_ref[{j}]", causality=Fmi2Causality.input, variability=cont,
                                    description="set point", start=0.0,
                                    getter=lambda: self.q_ref[i], setter=setter("q_ref")))
        self.register_variable(Real(f"tau[{j}]", causality=Fmi2Causality.output, variability=cont,
                                    description="acceleration command u (eq 13)",
                                    getter=lambda: self._u()[i]))

    def _u(self):
        if self.pid is None:
            return [0.0] * N
        return [float(v) for v in self.pid.output(self.q)]

    def exit_initialization_mode(self):
        from robopid.control.pid import LambdaPID
        from robopid.control.tuning import lambda_tuning

        self.pid = LambdaPID(lambda_tuning(self.lam), N)
        self.pid.reset(self.q)

    def do_step(self, current_time, step_size):
        self.pid.advance(self.q, self.q_ref, step_size)
        return True
