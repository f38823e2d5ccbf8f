"""Controller slave: computed torque (eq 10) + λ-PID (eq 13) as an FMI 2.0 CS slave.

A thin adapter around :class:`robopid.control.computed_torque.ComputedTorqueController`.

Timing (no hidden delay): the outputs ``tau``, ``u`` are computed lazily from the inputs set at
the current communication point — setting ``q``, ``qd`` or ``q_ref`` marks them stale, the next
``fmi2GetReal`` recomputes them — so a master that sets the inputs and reads the outputs at
``t_k`` gets ``tau(t_k)`` without a step (direct feedthrough, declared in ModelStructure).
``fmi2DoStep(t_k, h)`` advances the filter and integral over ``[t_k, t_k + h]`` with the
inputs at ``t_k`` held (exact discretisation for that step).

Bumpless start: when initialization ends, the filter and integral states are set from the
inputs present then (the measured state and the set point), so the loop is at rest at the
initial position.
"""

from __future__ import annotations

import math

from .robot_json import joint_summary
from .slave_base import TableSlave
from .variables import MODES, controller_variables


class ControllerSlave(TableSlave):
    """The controller FMU (see docs/fmus.md for its variables)."""

    kind = "controller"
    description = ("robopid controller: computed torque with the nominal model (eq 10) and the "
                   "lambda-tuned PID outer loop (eqs 13, 25)")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        import numpy as np

        from ..control.computed_torque import ComputedTorqueController
        from ..control.tuning import lambda_tuning
        from ..dynamics.rodrigues import Robot
        from .robot_json import chain_from_dict

        self._np = np
        self._law_class = ComputedTorqueController
        self._lambda_tuning = lambda_tuning
        self._described = Robot(chain_from_dict(self.robot_description))
        n = self._described.n
        self._law = None
        self._law_key = None
        self._gains_cache = (None, None)
        self._tau = np.zeros(n)
        self._u = np.zeros(n)
        self._stale = True

    def variable_table(self, robot_description):
        names, types, _, effort = joint_summary(robot_description)
        tau_max = [e if math.isfinite(e) and e > 0 else 0.0 for e in effort]
        return controller_variables(names, types, tau_max)

    # -- outputs and calculated parameters ------------------------------------------------------
    def output_getter(self, var):
        i = var.index
        if var.group == "tau":
            return lambda: self._outputs()[0][i]
        if var.group == "u":
            return lambda: self._outputs()[1][i]
        if var.group in ("kp", "ki", "kd", "Tf"):
            name = var.group
            return lambda: getattr(self._gains(), name)
        raise KeyError(f"controller output {var.name!r} has no getter")

    def _gains(self):
        lam = self.value("lambda")
        if self._gains_cache[0] != lam:
            self._gains_cache = (lam, self._lambda_tuning(lam))
        return self._gains_cache[1]

    def _inputs(self):
        np = self._np
        return (np.array(self.values["q"]), np.array(self.values["qd"]),
                np.array(self.values["q_ref"]))

    def _make_law(self):
        """The control law for the current parameters (rebuilt only when they change)."""
        np = self._np
        key = (self.value("lambda"), tuple(self.values["nominal_mass_factor"]),
               tuple(self.values["tau_max"]), self.value("sample_time"), self.value("mode"))
        if key != self._law_key:
            mode = key[4]
            if mode not in MODES:
                raise ValueError(f"parameter mode = {mode!r}; expected one of "
                                 + ", ".join(f"{k} ({v})" for k, v in MODES.items()))
            tau_max = np.array(key[2], dtype=float)
            tau_max = np.where(tau_max == 0.0, np.inf, tau_max)
            self._law = self._law_class(
                self._described, self._gains(), tau_max=tau_max, mode=MODES[mode],
                sample_time_s=key[3], nominal_mass_factor=np.array(key[1]))
            self._law_key = key
        return self._law

    def _outputs(self):
        if self._stale:
            q, qd, q_ref = self._inputs()
            if not self.initialized:
                self._make_law().reset(q, qd, q_ref)
            self._tau, self._u = self._law.output(q, qd, q_ref)
            self._stale = False
        return self._tau, self._u

    def on_input_set(self, group):
        self._stale = True

    # -- FMI hooks ----------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.time = float(start_time)

    def exit_initialization_mode(self):
        q, qd, q_ref = self._inputs()
        self._make_law().reset(q, qd, q_ref)
        self.initialized = True
        self._stale = True

    def do_step(self, current_time, step_size):
        q, qd, q_ref = self._inputs()
        try:
            self._law.advance(q, qd, q_ref, step_size)
        except (ArithmeticError, ValueError) as exc:
            self.log_error(f"doStep from t = {current_time:.16g} s over h = {step_size:.16g} s "
                           f"failed: {exc}")
            return False
        self.time = current_time + step_size
        self._stale = True
        return True

    # -- FMU state ----------------------------------------------------------------------------
    def internal_state(self):
        return {"law": None if self._law is None or not self.initialized else self._law.get_state()}

    def restore_internal_state(self, state):
        self._stale = True
        if state["law"] is not None:
            self._make_law().set_state(state["law"])
