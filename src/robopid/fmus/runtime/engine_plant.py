"""Plant slaves on third-party engines: Pinocchio (ABA) and MuJoCo, behind our plant's contract.

A thin adapter from FMI onto :class:`~robopid.engines.base.PlantEngine` (see docs/engines.md
and docs/plant-interface.md): parameters → engine options, ``set_mass_factors``,
``set_gravity``, ``set_friction``; ``exitInitializationMode`` → ``reset(q0, qd0)``; ``doStep(t, h)`` →
``step(tau + tau_dist, h)``; outputs ``q``, ``qd``, ``ee`` from the engine's state (no direct
feedthrough), ``qdd`` from ``forward_dynamics(q, qd, tau + tau_dist)`` at the current inputs;
``fmi2Get/SetFMUstate`` → ``get_state`` / ``set_state``.

The FMU carries the robot's URDF (``resources/robot.urdf``: the engines parse it themselves)
next to ``robot.json`` (our loader's choice of the chain: joint names and order, locked
joints, tool link). Only the standard library is imported at module level; the engines (and
``pinocchio`` / ``mujoco``) are imported when an instance is created.
"""

from __future__ import annotations

import importlib
import math
import os
import sys

from pythonfmu.enums import Fmi2Status

from .robot_json import joint_summary
from .slave_base import (
    INITIALIZATION_MODE,
    MAX_SUBSTEPS_PER_STEP,
    PLANT_PARAMETER_CHECKS,
    REQUIREMENTS,
    STEP_COMPLETE,
    FmuParameterError,
    FmuRequirementError,
    TableSlave,
    escape_log,
    fmi_call,
    missing_requirements,
    requirement_message,
    time_tolerance,
)
from .variables import INTEGRATORS, MUJOCO_INTEGRATORS, engine_plant_variables

#: File name of the robot's URDF inside an engine plant FMU's resources.
URDF_FILE = "robot.urdf"
#: The plant-contract parameter checks done by the slave (q0, qd0, gravity: by the engine).
_CHECKED_HERE = tuple(c for c in PLANT_PARAMETER_CHECKS
                      if c[0] in ("mass_factor", "viscous_friction", "coulomb_friction"))

#: Python packages each engine needs: engine -> ((import name, minimum version, pip name), ...).
ENGINE_REQUIREMENTS = {"pinocchio": (("pinocchio", "2.6", "pin"),), "mujoco": (("mujoco", "3.0", "mujoco"),)}
#: robopid modules an engine plant imports (loaded at module import, see :func:`preload_engine_modules`).
ENGINE_MODULES = ("robopid.engines", "robopid.engines.base", "robopid.engines.pinocchio_engine",
                  "robopid.engines.mujoco_engine", "robopid.engines.rodrigues_engine")
_OUTPUT_GROUPS = ("q", "qd", "qdd")


def engine_requirements_txt(engine: str) -> str:
    """Lines to add to ``requirements.txt`` of an engine plant FMU (pip names)."""
    return "".join(f"{pip}>={version}\n" for _, version, pip in ENGINE_REQUIREMENTS[engine])


def preload_engine_modules() -> None:
    """Import the engine modules now (while this FMU's code folder exists), if numpy is there."""
    if missing_requirements():
        return
    for name in ENGINE_MODULES:
        importlib.import_module(name)


class EnginePlantSlave(TableSlave):
    """Plant FMU on a :class:`~robopid.engines.base.PlantEngine` (subclasses set ``engine``).

    Outputs are computed once per change of state or inputs and cached. Before
    initialization ends the state is (``q0``, ``qd0``).
    """

    kind = "plant"
    engine = "engine"
    description = "robopid plant on a third-party rigid-body engine"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        problems = missing_requirements([(name, version) for name, version, _ in ENGINE_REQUIREMENTS[self.engine]])
        if problems:
            message = escape_log(requirement_message(self.modelName, problems).replace(
                " ".join(f"{n}>={v}" for n, v in REQUIREMENTS),
                " ".join(f"{pip}>={v}" for _, v, pip in ENGINE_REQUIREMENTS[self.engine])))
            self.log(message, Fmi2Status.fatal)
            raise FmuRequirementError(message)
        import numpy as np

        from .robot_json import chain_from_dict

        self._np = np
        resources = self.resources or os.path.dirname(os.path.abspath(sys.modules[type(self).__module__].__file__))
        self._urdf_path = os.path.join(resources, URDF_FILE)
        self._chain = chain_from_dict(self.robot_description)
        self._n = self._chain.n
        self._engine = None
        self._engine_key = None
        self._out = [0.0] * (3 * self._n + 3)
        self._stale = True

    def variable_table(self, robot_description):
        names, types, gravity, _ = joint_summary(robot_description)
        return engine_plant_variables(self.engine, names, types, gravity)

    # -- engine --------------------------------------------------------------------------------
    def engine_options(self) -> dict:
        """Constructor options of the engine from the parameters (checked; errors name them)."""
        raise NotImplementedError

    def _check_positive(self, name: str) -> float:
        value = self.value(name)
        if not (value > 0 and math.isfinite(value)):
            raise FmuParameterError(f"parameter {name} = {value!r}; expected a finite value > 0")
        return float(value)

    def _check_code(self, codes: dict) -> str:
        code = self.value("integrator")
        if code not in codes:
            raise FmuParameterError(f"parameter integrator = {code!r}; expected one of "
                             + ", ".join(f"{k} ({v})" for k, v in codes.items()))
        return codes[code]

    def _prepared_engine(self):
        """The engine with the current parameters (rebuilt only when an option changed)."""
        from ...engines import create_engine

        options = self.engine_options()
        key = tuple(sorted(options.items()))
        if key != self._engine_key:
            self._engine = create_engine(self.engine, self._urdf_path, chain=self._chain, **options)
            self._engine_key = key
        problems = self.group_problems(_CHECKED_HERE)
        if problems:
            raise FmuParameterError(f"{len(problems)} invalid parameter value(s): " + "; ".join(problems))
        try:
            self._engine.set_friction(self.values["viscous_friction"], self.values["coulomb_friction"])
        except ValueError as exc:  # EngineError: friction the engine cannot model (Coulomb on MuJoCo)
            raise FmuParameterError(str(exc)) from None
        self._engine.set_mass_factors(self.values["mass_factor"])
        self._engine.set_gravity(self.values["gravity"])
        return self._engine

    # -- outputs -------------------------------------------------------------------------------
    def output_getter(self, var):
        n = len(self.values["q0"])  # called from TableSlave.__init__, before self._n is set
        k = 3 * n + var.index if var.group == "ee" else _OUTPUT_GROUPS.index(var.group) * n + var.index

        def getter():
            if self._stale:
                self._refresh()
            return self._out[k]

        return getter

    def _refresh(self):
        """Recompute [q, qd, qdd, ee] at the current state and inputs (qdd has direct feedthrough)."""
        np = self._np
        if not self.initialized:  # state (q0, qd0) with the current parameters
            engine = self._prepared_engine()
            engine.reset(self.values["q0"], self.values["qd0"])
        engine = self._engine
        q, qd = engine.q, engine.qd
        tau = np.add(self.values["tau"], self.values["tau_dist"])
        qdd = engine.forward_dynamics(q, qd, tau)
        self._out = np.concatenate((q, qd, qdd, engine.end_effector())).tolist()
        self._stale = False

    def on_input_set(self, group):
        self._stale = True

    # -- FMI hooks -----------------------------------------------------------------------------
    @fmi_call("fmi2ExitInitializationMode")
    def exit_initialization_mode(self):
        self.require_phase("fmi2ExitInitializationMode", INITIALIZATION_MODE)
        engine = self._prepared_engine()
        engine.reset(self.values["q0"], self.values["qd0"])
        substep = getattr(engine, "max_substep_s", None) or getattr(engine, "timestep_s", None)
        self._max_step_s = MAX_SUBSTEPS_PER_STEP * substep if substep else math.inf
        self.phase = STEP_COMPLETE
        self._stale = True

    def do_step(self, current_time, step_size):
        if (self._refused or self.phase is not STEP_COMPLETE or not (0.0 <= step_size <= self._max_step_s)
                or step_size == math.inf or not (abs(current_time - self.time) <= time_tolerance(current_time, step_size))):
            return self.refuse_step(current_time, step_size)
        np = self._np
        tau = np.add(self.values["tau"], self.values["tau_dist"])
        try:
            self._engine.step(tau, step_size)
        except (ArithmeticError, ValueError) as exc:
            self.log_discard(f"doStep from t = {current_time:.16g} s over h = {step_size:.16g} s failed: {exc}")
            return False
        self._stale = True
        if not (np.all(np.isfinite(self._engine.q)) and np.all(np.isfinite(self._engine.qd))):
            self.log_discard(f"doStep from t = {current_time:.16g} s over h = {step_size:.16g} s: the state "
                             f"became non-finite (tau + tau_dist = {tau.tolist()}); check tau and the parameters")
            return False
        self.time = current_time + step_size
        return True

    # -- FMU state -----------------------------------------------------------------------------
    def internal_state(self):
        return {"engine": self._engine.get_state() if self.initialized else None}

    def restore_internal_state(self, state):
        self._stale = True
        if state.get("engine") is not None:
            self._prepared_engine().set_state(state["engine"])


class PinocchioPlantSlave(EnginePlantSlave):
    """Plant FMU on Pinocchio's articulated-body algorithm with our plant's integrators."""

    engine = "pinocchio"
    description = "robopid plant on Pinocchio (articulated-body algorithm) with robopid's integrators"

    def engine_options(self):
        return {"integrator": self._check_code(INTEGRATORS), "max_substep_s": self._check_positive("max_substep"),
                "tolerance": self._check_positive("tolerance")}


class MujocoPlantSlave(EnginePlantSlave):
    """Plant FMU on MuJoCo (its model from the URDF, its integrators, contact-free)."""

    engine = "mujoco"
    description = "robopid plant on MuJoCo (contact-free joint model, MuJoCo's integrators)"

    def engine_options(self):
        return {"integrator": self._check_code(MUJOCO_INTEGRATORS), "timestep_s": self._check_positive("timestep")}


#: Engine name -> slave class.
ENGINE_SLAVES = {"pinocchio": PinocchioPlantSlave, "mujoco": MujocoPlantSlave}

preload_engine_modules()
