"""Plant slave: the Rodrigues dynamics of a robot with its true masses, as an FMI 2.0 CS slave.

A thin adapter: :class:`~robopid.dynamics.rodrigues.Robot` computes, the integrators in
:mod:`robopid.dynamics.integrators` integrate over a communication step with the torque held
(zero-order hold of ``tau + tau_dist``); this module only maps FMI calls onto them.

Timing: ``q``, ``qd``, ``ee`` are the state at the current communication point (no direct
feedthrough); ``qdd`` is the acceleration at that state *and the current inputs* (direct
feedthrough from ``tau`` and ``tau_dist``). Before initialization ends the state is
(``q0``, ``qd0``). Variable communication step sizes are accepted.
"""

from __future__ import annotations

import math

from .robot_json import joint_summary
from .slave_base import OPTIONAL_REQUIREMENTS, TableSlave, missing_requirements
from .variables import INTEGRATORS, plant_variables


class PlantSlave(TableSlave):
    """The plant FMU (see docs/fmus.md for its variables)."""

    kind = "plant"
    description = "robopid plant: Rodrigues-approach rigid-body dynamics of a robot manipulator"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        import numpy as np

        from ..dynamics import integrators, kernels
        from ..dynamics.rodrigues import Robot
        from .robot_json import chain_from_dict

        self._np = np
        self._integrators = integrators
        self._friction_torque = kernels.friction_torque
        self._described = Robot(chain_from_dict(self.robot_description))
        n = self._described.n
        self._n = n
        self._robot = None
        self._robot_key = None
        self._q = np.zeros(n)
        self._qd = np.zeros(n)
        self._qdd = np.zeros(n)
        self._qdd_valid = False
        self._ee = np.zeros(3)
        self._ee_valid = False
        self._viscous = np.zeros(n)
        self._coulomb = np.zeros(n)

    def variable_table(self, robot_description):
        names, types, gravity, _ = joint_summary(robot_description)
        return plant_variables(names, types, gravity)

    # -- outputs -------------------------------------------------------------------------------
    def output_getter(self, var):
        i = var.index
        if var.group == "q":
            return lambda: self._state()[0][i]
        if var.group == "qd":
            return lambda: self._state()[1][i]
        if var.group == "qdd":
            return lambda: self._acceleration()[i]
        if var.group == "ee":
            return lambda: self._end_effector()[i]
        raise KeyError(f"plant output {var.name!r} has no getter")

    def _state(self):
        if self.initialized:
            return self._q, self._qd
        return self.values["q0"], self.values["qd0"]

    def _true_robot(self):
        np = self._np
        key = (tuple(self.values["mass_factor"]), tuple(self.values["gravity"]))
        if key != self._robot_key:
            robot = self._described.with_mass_factors(np.array(key[0]))
            self._robot = robot.with_gravity(np.array(key[1]))
            self._robot_key = key
        return self._robot

    def _acceleration(self):
        if not self._qdd_valid:
            np = self._np
            q, qd = (np.asarray(x, dtype=float) for x in self._state())
            tau = np.add(self.values["tau"], self.values["tau_dist"])
            if self.initialized:
                viscous, coulomb = self._viscous, self._coulomb
            else:
                viscous = np.array(self.values["viscous_friction"], dtype=float)
                coulomb = np.array(self.values["coulomb_friction"], dtype=float)
            friction = self._friction_torque(
                qd, viscous, coulomb, self._integrators.COULOMB_VELOCITY)
            self._qdd = self._true_robot().forward_dynamics(q, qd, tau + friction)
            self._qdd_valid = True
        return self._qdd

    def _end_effector(self):
        if not self._ee_valid:
            q = self._np.asarray(self._state()[0], dtype=float)
            self._ee = self._true_robot().end_effector(q)
            self._ee_valid = True
        return self._ee

    def on_input_set(self, group):
        self._qdd_valid = False
        if group not in ("tau", "tau_dist"):
            self._ee_valid = False

    # -- FMI hooks -----------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.time = float(start_time)

    def _prepare(self):
        """Check the parameters and derive what doStep needs from them."""
        np = self._np
        code = self.value("integrator")
        if code not in INTEGRATORS:
            raise ValueError(f"parameter integrator = {code!r}; expected one of "
                             + ", ".join(f"{k} ({v})" for k, v in INTEGRATORS.items()))
        if code == 2:
            problems = missing_requirements(OPTIONAL_REQUIREMENTS)
            if problems:
                raise RuntimeError("integrator = 2 (adaptive) needs scipy: " + "; ".join(problems))
        for name in ("max_substep", "tolerance"):
            value = self.value(name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"parameter {name} = {value!r}; expected a finite value > 0")
        for group in ("viscous_friction", "coulomb_friction"):
            for i, value in enumerate(self.values[group]):
                if not (value >= 0 and math.isfinite(value)):
                    raise ValueError(f"parameter {group}[{i + 1}] = {value!r}; expected finite and >= 0")
        self._viscous = np.array(self.values["viscous_friction"], dtype=float)
        self._coulomb = np.array(self.values["coulomb_friction"], dtype=float)
        self._true_robot()

    def exit_initialization_mode(self):
        np = self._np
        self._prepare()
        self._q = np.array(self.values["q0"], dtype=float)
        self._qd = np.array(self.values["qd0"], dtype=float)
        self.initialized = True
        self._qdd_valid = False
        self._ee_valid = False

    def do_step(self, current_time, step_size):
        np = self._np
        tau = np.add(self.values["tau"], self.values["tau_dist"])
        try:
            if self.value("integrator") == 1:
                q, qd, qdd = self._integrators.integrate_fixed_step(
                    self._robot, self._q, self._qd, tau, step_size, self.value("max_substep"),
                    self._viscous, self._coulomb)
            else:
                tol = self.value("tolerance")
                q, qd, qdd = self._integrators.integrate_adaptive(
                    self._robot, self._q, self._qd, tau, step_size, rtol=tol, atol=tol,
                    viscous=self._viscous, coulomb=self._coulomb)
        except (ArithmeticError, ValueError) as exc:
            self.log_error(f"doStep from t = {current_time:.16g} s over h = {step_size:.16g} s "
                           f"failed: {exc}")
            return False
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            self.log_error(f"doStep from t = {current_time:.16g} s: the state became non-finite "
                           f"(q = {q}, qd = {qd}); check tau and the parameters")
            return False
        self._q, self._qd, self._qdd = q, qd, qdd
        self._qdd_valid = True
        self._ee_valid = False
        self.time = current_time + step_size
        return True

    # -- FMU state -----------------------------------------------------------------------------
    def internal_state(self):
        return {
            "q": self._q.tolist(),
            "qd": self._qd.tolist(),
            "qdd": self._qdd.tolist(),
            "qdd_valid": self._qdd_valid,
        }

    def restore_internal_state(self, state):
        np = self._np
        self._q = np.array(state["q"], dtype=float)
        self._qd = np.array(state["qd"], dtype=float)
        self._qdd = np.array(state["qdd"], dtype=float)
        self._qdd_valid = bool(state["qdd_valid"])
        self._ee_valid = False
        if self.initialized:
            self._prepare()
