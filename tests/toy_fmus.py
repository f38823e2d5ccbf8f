"""The toy FMUs of the test suite: every toy FMU's source and how it is built (test-only).

* `SCENARIO_PLANT` (``ToyPlant``): a double integrator m qdd = tau + tau_dist, exact
  zero-order-hold step; ``do_step`` fails for m = 0 and crashes its process for m < 0.
* `RELIABILITY_PLANT` (``RelPlant``): the same integrator without tau_dist that also fails at a
  chosen time (``fail_at_s``) or runs slowly (``slow`` times ``$ROBOPID_TOY_DELAY_S`` per step).
* `toy_controller_source`: the one-joint PD controller (any class name).
* ``tests/fmus_src/``: the master's test FMUs, each a file there because pythonfmu builds one
  script (an upper-case ``<Name>.py`` is an FMU, the lower-case ones are helpers shipped with
  each), built by `build_fmus_src`.
"""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

FMUS_SRC = Path(__file__).resolve().parent / "fmus_src"

SCENARIO_PLANT = '''
import os

from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real


class ToyPlant(Fmi2Slave):
    """m qdd = tau + tau_dist with an exact zero-order-hold step; do_step fails when m <= 0."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v = {"q": 0.0, "qd": 0.0, "tau": 0.0, "tau_dist": 0.0, "q0": 0.0, "mass_factor": 1.0}
        self.started = False
        C, V = Fmi2Causality, Fmi2Variability
        for name, caus, var in (("tau", C.input, V.continuous), ("tau_dist", C.input, V.continuous),
                                ("q", C.output, V.continuous), ("qd", C.output, V.continuous),
                                ("q0", C.parameter, V.fixed), ("mass_factor", C.parameter, V.fixed)):
            self.register_variable(Real(f"{name}[1]", causality=caus, variability=var,
                                        getter=self._getter(name), setter=self._setter(name)))

    def _getter(self, name):
        def get():
            return self.v["q0"] if name == "q" and not self.started else self.v[name]
        return get

    def _setter(self, name):
        def set_(value):
            self.v[name] = value
        return set_

    def exit_initialization_mode(self):
        self.v["q"] = self.v["q0"]
        self.started = True

    def do_step(self, current_time, step_size):
        m = self.v["mass_factor"]
        if m < 0:
            os._exit(3)  # a crashing FMU (only ever run in a child process)
        if m == 0:
            raise ValueError(f"mass_factor must be > 0, got {m}")
        a = (self.v["tau"] + self.v["tau_dist"]) / m
        self.v["q"] += self.v["qd"] * step_size + 0.5 * a * step_size ** 2
        self.v["qd"] += a * step_size
        return True
'''

RELIABILITY_PLANT = '''
import os
import time

from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real


class RelPlant(Fmi2Slave):
    """m qdd = tau with an exact zero-order-hold step; failures and delays on request."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v = {"q": 0.0, "qd": 0.0, "tau": 0.0, "q0": 0.0, "mass_factor": 1.0, "fail_at_s": -1.0, "slow": 0.0}
        self.started = False
        C, V = Fmi2Causality, Fmi2Variability
        for name, caus, var in (("tau[1]", C.input, V.continuous), ("q[1]", C.output, V.continuous),
                                ("qd[1]", C.output, V.continuous), ("q0[1]", C.parameter, V.fixed),
                                ("mass_factor[1]", C.parameter, V.fixed), ("fail_at_s", C.parameter, V.fixed),
                                ("slow", C.parameter, V.fixed)):
            key = name.split("[")[0]
            self.register_variable(Real(name, causality=caus, variability=var,
                                        getter=self._getter(key), setter=self._setter(key)))
        self.delay = float(os.environ.get("ROBOPID_TOY_DELAY_S", "0"))

    def _getter(self, name):
        def get():
            return self.v["q0"] if name == "q" and not self.started else self.v[name]
        return get

    def _setter(self, name):
        def set_(value):
            self.v[name] = value
        return set_

    def exit_initialization_mode(self):
        self.v["q"] = self.v["q0"]
        self.started = True

    def do_step(self, current_time, step_size):
        m = self.v["mass_factor"]
        if m < 0:
            os._exit(3)  # a crashing FMU (only ever run in a child process)
        if 0 <= self.v["fail_at_s"] <= current_time + 1e-12:
            raise RuntimeError(f"injected fault at t = {current_time}")
        if self.v["slow"] > 0 and self.delay > 0:
            time.sleep(self.delay * self.v["slow"])
        a = self.v["tau"] / m
        self.v["q"] += self.v["qd"] * step_size + 0.5 * a * step_size ** 2
        self.v["qd"] += a * step_size
        return True
'''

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


def build_toy_pair(root: Path, plant: tuple, controller: str) -> Path:
    """Build a toy plant (``(class name, source)``, outputs declared without feedthrough) and the
    PD controller ``controller`` (class name) into ``root/fmus``; that folder."""
    from pythonfmu import FmuBuilder

    out = root / "fmus"
    out.mkdir(parents=True)
    plant_name, plant_source = plant
    for name, source in ((plant_name, plant_source), (controller, toy_controller_source(controller))):
        script = root / f"{name}.py"
        script.write_text(source)
        FmuBuilder.build_FMU(script, dest=out)
    declare_no_feedthrough(out / f"{plant_name}.fmu")
    xml = zipfile.ZipFile(out / f"{plant_name}.fmu").read("modelDescription.xml").decode()
    assert xml.count('dependencies=""') == 2, f"{plant_name}: expected its two outputs without feedthrough"
    return out


def build_fmus_src(out: Path) -> Path:
    """Every FMU of ``tests/fmus_src`` built into ``out`` with ``pythonfmu build``; ``out``."""
    helpers = sorted(str(p) for p in FMUS_SRC.glob("*.py") if p.name[0].islower())
    for script in sorted(FMUS_SRC.glob("*.py")):
        if not script.name[0].isupper():
            continue
        result = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(out),
                                 *helpers], capture_output=True, text=True, timeout=600)
        if result.returncode != 0 or not (out / f"{script.stem}.fmu").is_file():
            raise RuntimeError(f"pythonfmu build of {script.name} failed:\n{result.stdout}\n{result.stderr}")
    return out
