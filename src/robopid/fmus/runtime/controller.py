"""Controller slave: computed torque (eq 10) + λ-PID (eq 13) as an FMI 2.0 CS slave.

A thin adapter around :class:`robopid.control.computed_torque.ComputedTorqueController`; per
step it calls the controller's fused compiled kernels (:mod:`robopid.control.kernels`) directly
on preallocated arrays.

Timing (no hidden delay): the outputs ``tau``, ``u`` are computed lazily from the inputs set at
the current communication point — setting ``q``, ``qd`` or ``q_ref`` marks them stale, the next
``fmi2GetReal`` recomputes them — so a master that sets the inputs and reads the outputs at
``t_k`` gets ``tau(t_k)`` without a step (direct feedthrough, declared in ModelStructure).
``fmi2DoStep(t_k, h)`` advances the filter and integral over ``[t_k, t_k + h]`` with the
inputs at ``t_k`` held (exact discretisation for that step). The law is evaluated once per
state and input: doStep reuses the output already computed at ``t_k`` for bit-identical inputs.

Hot path (per macro step): ``fmi2SetReal`` of inputs writes into one float64 array
``[q, qd, q_ref]`` (``self.values["q"]`` etc. are views of it) and raises a dirty flag;
``fmi2GetReal`` of outputs returns from a list refreshed by one kernel call when the flag is up;
doStep is one kernel call. Calls that include any other variable take pythonfmu's generic
per-variable path (the registered getter/setter closures index the same arrays). Inputs are
checked for finiteness inside the kernels, once per call; a bad one is named (``q[2] (joint 2)
is nan``) in the error.

Failures (docs/reliability.md): invalid parameters (lambda <= 0, non-positive or non-finite
nominal mass factors, negative torque limits, negative sample time, unknown mode) are refused
when initialization ends, all named with their values; an input that is not finite or beyond
``POSITION_BOUND`` (= ``VELOCITY_BOUND``) is refused at fmi2SetReal and the next doStep returns
fmi2Discard until it is replaced.

Bumpless start: when initialization ends, the filter and integral states are set from the
inputs present then (the measured state and the set point), so the loop is at rest at the
initial position.
"""

from __future__ import annotations

import math

from .robot_json import joint_summary
from .slave_base import (
    INITIALIZATION_MODE,
    MAX_SUBSTEPS_PER_STEP,
    POSITION_BOUND,
    STEP_COMPLETE,
    ArrayIOSlave,
    FmuCallError,
    FmuParameterError,
    fmi_call,
)
from .variables import MODES, controller_variables

_INF = math.inf

#: Position of each input group in the input array, in units of n.
_INPUT_SLOT = {"q": 0, "qd": 1, "q_ref": 2}


class ControllerSlave(ArrayIOSlave):
    """The controller FMU (see docs/fmus.md for its variables)."""

    kind = "controller"
    input_bound = POSITION_BOUND  # = VELOCITY_BOUND: q, q_ref in rad (m), qd in rad/s (m/s)
    description = ("robopid controller: computed torque with the nominal model (eq 10) and the "
                   "lambda-tuned PID outer loop (eqs 13, 25)")

    def __init__(self, **kwargs):
        self._stale = True
        super().__init__(**kwargs)
        import numpy as np

        from ...control import kernels
        from ...control.computed_torque import ComputedTorqueController
        from ...control.tuning import lambda_tuning
        from ...dynamics.rodrigues import Robot
        from .robot_json import chain_from_dict

        self._np = np
        self._kernels = kernels
        self._law_class = ComputedTorqueController
        self._lambda_tuning = lambda_tuning
        self._described = Robot(chain_from_dict(self.robot_description))
        n = self._described.n
        self._n = n
        self._law = None
        self._law_key = None
        self._gains_cache = (None, None)
        self._k_output = kernels.output
        self._k_advance = kernels.advance
        self._P = self._C = self._S = self._out = None
        self._y = [0.0] * (2 * n)  # [tau, u] as Python floats, what the getters return
        self._stale = True
        # value reference -> index into the input array / into _y (fast fmi2Set/GetReal)
        vr_of = {var.name: vr for vr, var in self.vars.items()}
        self._input_slot = {vr_of[v.name]: _INPUT_SLOT[v.group] * n + v.index
                            for v in self.table if v.causality == "input"}
        self._output_slot = {vr_of[v.name]: v.index + (0 if v.group == "tau" else n)
                             for v in self.table if v.group in ("tau", "u")}

    def variable_table(self, robot_description):
        names, types, _, effort = joint_summary(robot_description)
        tau_max = [e if math.isfinite(e) and e > 0 else 0.0 for e in effort]
        return controller_variables(names, types, tau_max)

    # -- inputs: one array [q, qd, q_ref] --------------------------------------------------------
    def _input_array(self):
        """The (3n,) input array; on first use it replaces the input lists of ``self.values`` by views."""
        x = self.__dict__.get("_x")
        if x is None:
            import numpy as np

            n = len(self.values["q"])
            x = np.array(self.values["q"] + self.values["qd"] + self.values["q_ref"], dtype=np.float64)
            for group, slot in _INPUT_SLOT.items():
                self.values[group] = x[slot * n:(slot + 1) * n]
            self._x = x
        return x

    def _accessors(self, var):
        if var.causality != "input":
            return super()._accessors(var)
        x = self._input_array()
        k = _INPUT_SLOT[var.group] * len(self.values["q"]) + var.index
        slave = self

        def getter():
            return x[k]

        def setter(value):
            x[k] = value
            slave._stale = True

        return getter, setter

    # fmi2SetReal/GetReal fast path: ArrayIOSlave on these arrays
    _fast_inputs = property(lambda self: self._x)
    _fast_outputs = property(lambda self: self._y)

    # -- outputs and calculated parameters ------------------------------------------------------
    def output_getter(self, var):
        if var.group in ("tau", "u"):
            k = var.index + (0 if var.group == "tau" else len(self.values["q"]))
            slave = self

            def getter():
                if slave._stale:
                    slave._refresh()
                return slave._y[k]

            return getter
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
        n, x = self._n, self._x
        return x[:n], x[n:2 * n], x[2 * n:]

    def parameter_problems(self) -> list:
        """Every parameter value the controller cannot run with, as 'name = value; expected ...'."""
        problems = []
        lam = self.value("lambda")
        if not (lam > 0 and math.isfinite(lam)):
            problems.append(f"parameter lambda = {lam!r} s; expected a finite value > 0")
        mode = self.value("mode")
        if mode not in MODES:
            problems.append(f"parameter mode = {mode!r}; expected one of "
                            + ", ".join(f"{k} ({v})" for k, v in MODES.items()))
        ts = self.value("sample_time")
        if not (ts >= 0 and math.isfinite(ts)):
            problems.append(f"parameter sample_time = {ts!r} s; expected finite and >= 0 (0 = every step)")
        for i, value in enumerate(self.values["nominal_mass_factor"]):
            if not (value > 0 and math.isfinite(value)):
                problems.append(f"parameter nominal_mass_factor[{i + 1}] = {value!r}; expected finite and > 0")
        for i, value in enumerate(self.values["tau_max"]):
            if not value >= 0:  # +inf = no limit, like 0
                problems.append(f"parameter tau_max[{i + 1}] = {value!r} N.m; expected >= 0 (0 = no limit)")
        return problems

    def _make_law(self):
        """The control law for the current parameters (rebuilt only when they change)."""
        np = self._np
        key = (self.value("lambda"), tuple(self.values["nominal_mass_factor"]),
               tuple(self.values["tau_max"]), self.value("sample_time"), self.value("mode"))
        if key != self._law_key:
            problems = self.parameter_problems()
            if problems:
                raise FmuParameterError(f"{len(problems)} invalid parameter value(s): " + "; ".join(problems))
            mode = key[4]
            tau_max = np.array(key[2], dtype=float)
            tau_max = np.where(tau_max == 0.0, np.inf, tau_max)
            self._law = self._law_class(
                self._described, self._gains(), tau_max=tau_max, mode=MODES[mode],
                sample_time_s=key[3], nominal_mass_factor=np.array(key[1]))
            self._law_key = key
            self._P, self._C, self._S, self._out = self._law.kernel_arrays()
            self._out_tau_u = self._out[:2 * self._n]
        return self._law

    def _refresh(self):
        """Recompute the outputs from the current inputs (one kernel call; memoised there)."""
        if not self.initialized:  # outputs before the end of initialization: as if reset now
            law = self._make_law()
            law.reset(*self._inputs())
            law.output(*self._inputs())
        else:
            status = self._k_output(self._P, self._C, self._S, self._x, self._out)
            if status:
                raise FmuCallError(str(self._kernels.status_error(status, self._x, self._out, what="fmi2GetReal")))
        self._y = self._out_tau_u.tolist()
        self._stale = False

    def on_input_set(self, group):
        self._stale = True

    # -- FMI hooks ----------------------------------------------------------------------------
    @fmi_call("fmi2ExitInitializationMode")
    def exit_initialization_mode(self):
        self.require_phase("fmi2ExitInitializationMode", INITIALIZATION_MODE)
        self._make_law().reset(*self._inputs())
        sample_time = self.value("sample_time")
        self._max_step_s = MAX_SUBSTEPS_PER_STEP * sample_time if sample_time > 0 else _INF
        self.phase = STEP_COMPLETE
        self._stale = True

    def do_step(self, current_time, step_size):
        """fmi2DoStep: True (fmi2OK) or False (fmi2Discard, state unchanged, message logged)."""
        if (self._refused or self.phase is not STEP_COMPLETE or not (0.0 <= step_size <= self._max_step_s)
                or step_size == _INF
                or not (abs(current_time - self.time) <= 1e-6 * step_size + 1e-9 * (abs(current_time) + 1.0))):
            return self.refuse_step(current_time, step_size)  # (slave_base.time_tolerance, inline)
        try:
            status = self._k_advance(self._P, self._C, self._S, self._x, step_size, self._out)
        except Exception as exc:  # never leave through pythonfmu (fmi2Fatal): discard the step
            self._stale = True
            self.log_discard(f"doStep from t = {current_time!r} s over h = {step_size!r} s failed "
                             f"({type(exc).__name__}: {exc})")
            return False
        self._stale = True
        if status:
            exc = self._kernels.status_error(status, self._x, self._out, step_size)
            self.log_discard(f"doStep from t = {current_time:.16g} s over h = {step_size:.16g} s "
                             f"failed: {exc}")
            return False
        self.time = current_time + step_size
        return True

    # -- FMU state ----------------------------------------------------------------------------
    def internal_state(self):
        return {"law": None if self._law is None or not self.initialized else self._law.get_state()}

    def restore_internal_state(self, state):
        self._stale = True
        if state["law"] is not None:
            self._make_law().set_state(state["law"])
