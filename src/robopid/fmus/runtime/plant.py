"""Plant slave: the Rodrigues dynamics of a robot with its true masses, as an FMI 2.0 CS slave.

A thin adapter: :class:`~robopid.dynamics.rodrigues.Robot` computes, the integrators in
:mod:`robopid.dynamics.integrators` integrate over a communication step with the torque held
(zero-order hold of ``tau + tau_dist``); this module only maps FMI calls onto them.

Timing: ``q``, ``qd``, ``ee`` are the state at the current communication point (no direct
feedthrough); ``qdd`` is the acceleration at that state *and the current inputs* (direct
feedthrough from ``tau`` and ``tau_dist``). Before initialization ends the state is
(``q0``, ``qd0``). Variable communication step sizes are accepted.

Failures (docs/reliability.md): invalid parameters are refused when initialization ends (all
of them named with their values); an input that is not finite or exceeds ``TORQUE_BOUND`` is
refused at fmi2SetReal; a step whose result is not finite or leaves the sane range
(``|q| <= POSITION_BOUND``, ``|qd| <= VELOCITY_BOUND``) returns fmi2Discard with the state as
before the step, so the host can retry with a smaller step or other inputs.
"""

from __future__ import annotations

import math

from .robot_json import joint_summary
from .slave_base import (
    INITIALIZATION_MODE,
    MAX_SUBSTEPS_PER_STEP,
    OPTIONAL_REQUIREMENTS,
    PLANT_PARAMETER_CHECKS,
    POSITION_BOUND,
    STEP_COMPLETE,
    STEP_WORK_BUDGET_S,
    TORQUE_BOUND,
    VELOCITY_BOUND,
    ArrayIOSlave,
    FmuCallError,
    FmuParameterError,
    fmi_call,
    missing_requirements,
)
from .variables import INTEGRATORS, plant_variables

_INF = math.inf
_BOUND = POSITION_BOUND
assert POSITION_BOUND == VELOCITY_BOUND  # one check over [q, qd] in do_step

#: The parameter checks of what the model itself is built from (the masses and gravity).
_MODEL_PARAMETER_CHECKS = tuple(c for c in PLANT_PARAMETER_CHECKS if c[0] in ("mass_factor", "gravity"))
#: Offsets of the output groups in the output array [q, qd, qdd, ee] (in units of n; ee at 3n).
_OUTPUT_GROUPS = ("q", "qd", "qdd")


class PlantSlave(ArrayIOSlave):
    """The plant FMU (see docs/fmus.md for its variables).

    Per-step data lives in numpy arrays: the state ``[q, qd]``, the inputs ``[tau, tau_dist]``
    (``self.values["tau"]`` and ``["tau_dist"]`` are views into it) and the outputs
    ``[q, qd, qdd, ee]``, refreshed by one compiled call when the inputs change or after a step.
    fmi2SetReal/fmi2GetReal of inputs and outputs go straight to these arrays.
    """

    kind = "plant"
    input_bound = TORQUE_BOUND
    description = "robopid plant: Rodrigues-approach rigid-body dynamics of a robot manipulator"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        import numpy as np

        from ...dynamics import integrators, kernels
        from ...dynamics.rodrigues import Robot
        from .robot_json import chain_from_dict

        self._np = np
        self._integrators = integrators
        self._kernels = kernels
        self._described = Robot(chain_from_dict(self.robot_description))
        n = self._described.n
        self._n = n
        self._robot = None
        self._robot_key = None
        self._x = np.zeros(2 * n)  # [q, qd] after initialization
        # inputs: the value store of tau / tau_dist becomes a view into one array
        self._inputs = np.zeros(2 * n)
        self._inputs[:n] = self.values["tau"]
        self._inputs[n:] = self.values["tau_dist"]
        self.values["tau"] = self._inputs[:n]
        self.values["tau_dist"] = self._inputs[n:]
        self._out = np.zeros(3 * n + 3)
        self._out_list = self._out.tolist()
        self._stale = True
        self._viscous = np.zeros(n)
        self._coulomb = np.zeros(n)
        self._integrator_code = 1
        self._max_substep = 1e-3
        self._committed = self._x.tolist()  # starts with [q, qd] of self._x (restored after a failed step)
        self._n2 = 2 * n
        self._plant_step = kernels.plant_step
        self._coulomb_velocity = integrators.COULOMB_VELOCITY
        vr_of = {v.name: vr for vr, v in self.vars.items()}
        self._input_slot = {}
        self._output_slot = {}
        for var in self.table:
            if var.group in ("tau", "tau_dist"):
                self._input_slot[vr_of[var.name]] = var.index + (0 if var.group == "tau" else n)
            elif var.group in _OUTPUT_GROUPS or var.group == "ee":
                offset = 3 * n if var.group == "ee" else _OUTPUT_GROUPS.index(var.group) * n
                self._output_slot[vr_of[var.name]] = offset + var.index

    def variable_table(self, robot_description):
        names, types, gravity, _ = joint_summary(robot_description)
        return plant_variables(names, types, gravity)

    def _accessors(self, var):
        if var.group in ("tau", "tau_dist"):
            # the stores become views into self._inputs after __init__: index through self.values
            group, i = var.group, var.index

            def getter():
                return float(self.values[group][i])

            def setter(value):
                self.values[group][i] = float(value)
                self._stale = True

            return getter, setter
        return super()._accessors(var)

    # -- fast path for the per-step calls ------------------------------------------------------
    # fmi2SetReal/GetReal fast path: ArrayIOSlave on these arrays
    _fast_inputs = property(lambda self: self._inputs)
    _fast_outputs = property(lambda self: self._out_list)

    # -- outputs -------------------------------------------------------------------------------
    def output_getter(self, var):
        n = len(self.values["q0"])
        offset = 3 * n if var.group == "ee" else _OUTPUT_GROUPS.index(var.group) * n
        k = offset + var.index

        def getter():
            if self._stale:
                self._refresh()
            return self._out_list[k]

        return getter

    def _state_array(self):
        if self.initialized:
            return self._x
        return self._np.concatenate((self.values["q0"], self.values["qd0"])).astype(float)

    def _refresh(self):
        """Recompute [q, qd, qdd, ee] at the current state and inputs (qdd has direct feedthrough)."""
        np = self._np
        if self.initialized:
            viscous, coulomb = self._viscous, self._coulomb
        else:
            viscous = np.array(self.values["viscous_friction"], dtype=float)
            coulomb = np.array(self.values["coulomb_friction"], dtype=float)
        state = self._state_array()
        ok = self._kernels.plant_outputs(self._true_robot().packed, state, self._inputs,
                                         viscous, coulomb, self._integrators.COULOMB_VELOCITY, self._out)
        if not (ok and np.all(np.isfinite(self._out))):
            n = self._n
            raise FmuCallError(f"outputs at t = {self.time!r} s are not finite (q, qd, qdd, ee = "
                               f"{self._out.tolist()}) at q = {state[:n].tolist()}, qd = "
                               f"{state[n:].tolist()}, tau + tau_dist = "
                               f"{(self._inputs[:n] + self._inputs[n:]).tolist()}; check the "
                               f"parameters (mass_factor, q0, qd0, gravity) and tau")
        self._out_list = self._out.tolist()
        self._stale = False

    def _true_robot(self):
        np = self._np
        key = (tuple(self.values["mass_factor"]), tuple(self.values["gravity"]))
        if key != self._robot_key:
            # also read in initialization mode, before fmi2ExitInitializationMode checks every
            # parameter: a value the model cannot take is a refusal (fmi2Error), named
            problems = self.group_problems(_MODEL_PARAMETER_CHECKS)
            if problems:
                raise FmuParameterError("; ".join(problems))
            robot = self._described.with_mass_factors(np.array(key[0]))
            self._robot = robot.with_gravity(np.array(key[1]))
            self._robot_key = key
        return self._robot

    def on_input_set(self, group):
        self._stale = True

    # -- FMI hooks -----------------------------------------------------------------------------
    def parameter_problems(self) -> list:
        """Every parameter value the plant cannot run with, as 'name = value; expected ...'."""
        problems = []
        code = self.value("integrator")
        if code not in INTEGRATORS:
            problems.append(f"parameter integrator = {code!r}; expected one of "
                            + ", ".join(f"{k} ({v})" for k, v in INTEGRATORS.items()))
        elif code == 2:
            missing = missing_requirements(OPTIONAL_REQUIREMENTS)
            if missing:
                problems.append("parameter integrator = 2 (adaptive) needs scipy: " + "; ".join(missing))
        for name in ("max_substep", "tolerance"):
            value = self.value(name)
            if not (value > 0 and math.isfinite(value)):
                problems.append(f"parameter {name} = {value!r}; expected a finite value > 0")
        return problems + self.group_problems(PLANT_PARAMETER_CHECKS)

    def _prepare(self):
        """Check the parameters and derive what doStep needs from them."""
        np = self._np
        problems = self.parameter_problems()
        if problems:
            raise FmuParameterError(f"{len(problems)} invalid parameter value(s): " + "; ".join(problems))
        code = self.value("integrator")
        self._viscous = np.array(self.values["viscous_friction"], dtype=float)
        self._coulomb = np.array(self.values["coulomb_friction"], dtype=float)
        self._integrator_code = code
        self._max_substep = float(self.value("max_substep"))
        self._max_step_s = MAX_SUBSTEPS_PER_STEP * self._max_substep
        self._true_robot()

    @fmi_call("fmi2ExitInitializationMode")
    def exit_initialization_mode(self):
        self.require_phase("fmi2ExitInitializationMode", INITIALIZATION_MODE)
        np = self._np
        self._prepare()
        n = self._n
        self._x[:n] = np.asarray(self.values["q0"], dtype=float)
        self._x[n:] = np.asarray(self.values["qd0"], dtype=float)
        self._committed = self._x.tolist()
        self.phase = STEP_COMPLETE
        self._stale = True

    def do_step(self, current_time, step_size):
        """fmi2DoStep: True (fmi2OK) or False (fmi2Discard, state unchanged, message logged)."""
        if (self._refused or self.phase is not STEP_COMPLETE or not (0.0 <= step_size <= self._max_step_s)
                or not (abs(current_time - self.time) <= 1e-6 * step_size + 1e-9 * (abs(current_time) + 1.0))):
            return self.refuse_step(current_time, step_size)  # (slave_base.time_tolerance, inline)
        try:
            if self._integrator_code == 1:  # the hot path, inline
                if self._plant_step(self._robot.packed, self._x, self._inputs, self._viscous, self._coulomb,
                                    self._coulomb_velocity, step_size, self._max_substep, self._out):
                    out = self._out.tolist()
                    if max(out) > _BOUND or min(out) < -_BOUND:  # rare: then look at [q, qd] only
                        state = out[:self._n2]
                        if max(state) > _BOUND or min(state) < -_BOUND:  # POSITION_BOUND = VELOCITY_BOUND
                            return self._out_of_range(current_time, step_size, state)
                    self._out_list = self._committed = out
                    self._stale = False
                    self.time = current_time + step_size
                    return True
            return self._step(current_time, step_size)
        except Exception as exc:  # never leave through pythonfmu (fmi2Fatal): discard the step
            self._x[:] = self._committed[:2 * self._n]
            self._stale = True
            self.log_discard(f"doStep from t = {current_time!r} s over h = {step_size!r} s failed "
                             f"({type(exc).__name__}: {exc}); state unchanged")
            return False

    def _step(self, current_time, step_size):
        """The step outside the hot path: RK4 that failed (ok False) or the adaptive integrator."""
        n = self._n
        if self._integrator_code == 1:
            ok = False  # do_step's RK4 call returned a non-finite result
        else:
            np = self._np
            tol = self.value("tolerance")
            try:
                q, qd, _ = self._integrators.integrate_adaptive(
                    self._robot, self._x[:n], self._x[n:], self._inputs[:n] + self._inputs[n:],
                    step_size, rtol=tol, atol=tol, viscous=self._viscous, coulomb=self._coulomb,
                    budget_s=STEP_WORK_BUDGET_S)
            except (ArithmeticError, ValueError) as exc:
                self.log_discard(f"doStep from t = {current_time:.16g} s over h = {step_size:.16g} s "
                                 f"failed: {exc}")
                return False
            ok = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(qd)))
            if ok:
                state = list(q) + list(qd)
                if max(state) > POSITION_BOUND or min(state) < -POSITION_BOUND:
                    return self._out_of_range(current_time, step_size, state)
                self._x[:n], self._x[n:] = q, qd
                self._committed = self._x.tolist()
                self._stale = True
        if not ok:
            self._stale = True
            self.log_discard(f"doStep from t = {current_time!r} s over h = {step_size!r} s: "
                             f"the state became non-finite (q = {self._x[:n].tolist()}, "
                             f"qd = {self._x[n:].tolist()} before the step, tau + tau_dist = "
                             f"{(self._inputs[:n] + self._inputs[n:]).tolist()}); state unchanged, "
                             f"retry with a smaller step or max_substep, or check tau and the parameters")
            return False
        self.time = current_time + step_size
        return True

    def _out_of_range(self, current_time, step_size, state):
        """Discard a step whose state left the sane range: restore the state, name the variable."""
        n = self._n
        self._x[:] = self._committed[:2 * n]
        self._stale = True
        k = max(range(2 * n), key=lambda j: abs(state[j]))
        name = f"q[{k + 1}]" if k < n else f"qd[{k - n + 1}]"
        bound = POSITION_BOUND if k < n else VELOCITY_BOUND
        self.log_discard(f"doStep from t = {current_time!r} s over h = {step_size!r} s: {name} would "
                         f"become {state[k]!r}, beyond the sane bound {bound:g} (numerical blow-up: "
                         f"step too large for the integrator, or absurd tau + tau_dist = "
                         f"{(self._inputs[:n] + self._inputs[n:]).tolist()}); state unchanged, "
                         f"retry with a smaller step or max_substep")
        return False

    # -- FMU state -----------------------------------------------------------------------------
    def internal_state(self):
        n = self._n
        return {"q": self._x[:n].tolist(), "qd": self._x[n:].tolist()}

    def restore_internal_state(self, state):
        n = self._n
        self._x[:n] = state["q"]
        self._x[n:] = state["qd"]
        self._committed = self._x.tolist()
        self._stale = True
        if self.initialized:
            self._prepare()
