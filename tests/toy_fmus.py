"""Shared pieces of the toy pythonfmu FMUs that the scenario tests build (test-only helpers)."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

_TOY_CONTROLLER = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real


class CLASS_NAME(Fmi2Slave):
    """PD with a critically damped double pole at -1/lambda: tau = (q_ref - q)/lambda^2 - 2 qd/lambda."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v = {"q": 0.0, "qd": 0.0, "q_ref": 0.0, "lambda": 0.5}
        C, V = Fmi2Causality, Fmi2Variability
        for name in ("q", "qd", "q_ref"):
            self.register_variable(Real(f"{name}[1]", causality=C.input, variability=V.continuous,
                                        getter=self._getter(name), setter=self._setter(name)))
        self.register_variable(Real("lambda", causality=C.parameter, variability=V.fixed,
                                    getter=self._getter("lambda"), setter=self._setter("lambda")))
        self.register_variable(Real("tau[1]", causality=C.output, variability=V.continuous, getter=self._tau))

    def _tau(self):
        lam = self.v["lambda"]
        return (self.v["q_ref"] - self.v["q"]) / lam ** 2 - 2.0 * self.v["qd"] / lam

    def _getter(self, name):
        return lambda: self.v[name]

    def _setter(self, name):
        def set_(value):
            self.v[name] = value
        return set_

    def do_step(self, current_time, step_size):
        return True
'''


def toy_controller_source(class_name: str) -> str:
    """pythonfmu source of the one-joint PD toy controller (q, qd, q_ref -> tau, feedthrough)."""
    return _TOY_CONTROLLER.replace("CLASS_NAME", class_name)


def declare_no_feedthrough(fmu: Path) -> None:
    """pythonfmu lists outputs without dependencies (= all inputs): declare a plant's outputs as
    depending on no input, in place in the FMU file."""
    with zipfile.ZipFile(fmu) as zf:
        items = {n: zf.read(n) for n in zf.namelist()}
    xml = items["modelDescription.xml"].decode()
    xml = re.sub(r'(<Outputs>.*?</Outputs>)', lambda m: m.group(1).replace('"/>', '" dependencies=""/>'), xml,
                 flags=re.S)
    items["modelDescription.xml"] = xml.encode()
    with zipfile.ZipFile(fmu, "w") as zf:
        for name, data in items.items():
            zf.writestr(name, data)
