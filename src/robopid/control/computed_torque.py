"""Computed-torque controller (eq 10) around the λ-PID outer loop (eq 13): the runtime law of the controller FMU.

Inner loop, mode ``"computed_torque"`` (eq 10, with the *nominal* model)::

    tau = A_N(q) u + C_N(q, qd) qd - Q^g_N(q)

mode ``"pid_gravity"`` (for plants whose model is not trusted)::

    tau = diag(A_N(q_0)) u - Q^g_N(q)

where ``diag(A_N(q_0))`` is the inertia diagonal at the reset position, fixed for the run, so that
the same λ-gains give roughly the same per-joint bandwidth (each joint is seen as a double
integrator with the inertia it had at the start; coupling, Coriolis terms and inertia changes
are left to the PID's robustness).

Beyond the paper (see docs/controller.md):

* torque limits ``|tau_i| ≤ tau_max_i`` with anti-windup by conditional integration;
* an optional controller sample time (sample-and-hold);
* the whole state as a JSON-serialisable dict (:meth:`ComputedTorqueController.get_state`).
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from robopid.control.pid import (
    ControllerError,
    LambdaPID,
    _float_list,
    check_finite,
    check_step,
)
from robopid.errors import check_vector

__all__ = ["MODES", "NominalRobot", "ComputedTorqueController"]

#: Valid values of ``mode``.
MODES = ("computed_torque", "pid_gravity")

#: Relative tolerance (fraction of the sample time) for deciding that a sample instant is reached:
#: a communication point within ``SAMPLE_TIME_RTOL * sample_time_s`` of ``m * sample_time_s`` is
#: that sample instant.
SAMPLE_TIME_RTOL = 1e-6

_STATE_FORMAT = "robopid.ComputedTorqueController/1"


class NominalRobot(Protocol):
    """What the controller needs from a robot model (e.g. :class:`robopid.dynamics.rodrigues.Robot`).

    ``coriolis_force`` may be replaced by ``coriolis`` (then ``C(q, qd) @ qd`` is used).
    """

    n: int

    def inertia(self, q: np.ndarray) -> np.ndarray: ...  # A(q), (n, n), kg·m²

    def coriolis_force(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray: ...  # C(q, qd) qd, (n,)

    def gravity(self, q: np.ndarray) -> np.ndarray: ...  # Q^g, (n,), sign of eq 8


class ComputedTorqueController:
    """Computed-torque (or PID + gravity) controller with the λ-PID outer loop, n joints.

    Call :meth:`reset` once at the start, then at each communication point ``t_k``:
    :meth:`output` (pure; any number of times) and :meth:`advance` to ``t_k + h``.

    Parameters
    ----------
    nominal_robot : NominalRobot
        Model used by the inner loop (attributes ``n``, ``inertia``, ``gravity`` and
        ``coriolis_force`` or ``coriolis``; ``with_mass_factors`` if ``nominal_mass_factor`` is given).
    gains : object with kp (1/s²), ki (1/s³), kd (1/s), Tf (s), optionally lam (s)
        Outer-loop gains, e.g. ``lambda_tuning(0.5)``.
    tau_max : float or array_like, shape (n,), optional
        Torque limits, N·m (N for prismatic joints), ≥ 0; ``inf`` (default) means no limit.
    mode : {"computed_torque", "pid_gravity"}
        Inner loop: eq 10 with the nominal model, or ``diag(A_N(q_0)) u - Q^g_N(q)``.
    sample_time_s : float
        Controller sample time, s. 0 (default): the law is evaluated at every communication
        point. > 0: evaluated at ``t_0 + m * sample_time_s`` only, output held in between.
    anti_windup : bool
        Conditional integration while the torque saturates (default True).
    nominal_mass_factor : array_like, shape (n,), optional
        If given, the nominal model is ``nominal_robot.with_mass_factors(nominal_mass_factor)``.

    Raises
    ------
    ControllerError
        Invalid gains (λ ≤ 0, ...), negative or nan ``tau_max``, unknown ``mode``, negative or
        non-finite ``sample_time_s``, a robot lacking a needed method.
    DimensionError
        Arrays of the wrong size.
    """

    def __init__(
        self,
        nominal_robot: NominalRobot,
        gains: Any,
        tau_max: Any = None,
        mode: str = "computed_torque",
        sample_time_s: float = 0.0,
        anti_windup: bool = True,
        nominal_mass_factor: Any = None,
    ) -> None:
        if mode not in MODES:
            raise ControllerError(f"unknown controller mode {mode!r}; expected one of {', '.join(map(repr, MODES))}")
        for name in ("n", "inertia", "gravity"):
            if not hasattr(nominal_robot, name):
                raise ControllerError(f"nominal_robot {nominal_robot!r} has no attribute {name!r}")
        if not (hasattr(nominal_robot, "coriolis_force") or hasattr(nominal_robot, "coriolis")):
            raise ControllerError(f"nominal_robot {nominal_robot!r} has neither 'coriolis_force' nor 'coriolis'")
        n = int(nominal_robot.n)
        if nominal_mass_factor is not None:
            factor = check_finite("nominal_mass_factor", nominal_mass_factor, n)
            if np.any(factor < 0.0):
                i = int(np.flatnonzero(factor < 0.0)[0])
                raise ControllerError(f"nominal_mass_factor[{i + 1}] must be ≥ 0, got {float(factor[i])!r}")
            if not hasattr(nominal_robot, "with_mass_factors"):
                raise ControllerError(f"nominal_robot {nominal_robot!r} has no 'with_mass_factors' method")
            nominal_robot = nominal_robot.with_mass_factors(factor)
        self.robot = nominal_robot
        self.n = n
        self.mode = mode
        self.pid = LambdaPID(gains, n)
        self.gains = gains
        self.tau_max = self._check_tau_max(tau_max, n)
        try:
            ts = float(sample_time_s)
        except (TypeError, ValueError):
            raise ControllerError(f"sample_time_s must be a finite number of seconds ≥ 0, got {sample_time_s!r}") from None
        if not (math.isfinite(ts) and ts >= 0.0):
            raise ControllerError(f"sample_time_s must be a finite number of seconds ≥ 0, got {sample_time_s!r}")
        self.sample_time_s = ts
        if not isinstance(anti_windup, (bool, np.bool_)):
            raise ControllerError(f"anti_windup must be True or False, got {anti_windup!r}")
        self.anti_windup = bool(anti_windup)
        self._coriolis_force = getattr(nominal_robot, "coriolis_force", None)
        # run state (see get_state)
        self._initialised = False
        self._time_s = 0.0
        self._time_comp_s = 0.0  # Neumaier compensation of the clock sum
        self._next_sample = 0
        self._tau_held = np.zeros(n)
        self._u_held = np.zeros(n)
        self._saturated = np.zeros(n, dtype=bool)
        self._integral_held = np.zeros(n, dtype=bool)
        self._inertia_diag = np.ones(n)

    @staticmethod
    def _check_tau_max(tau_max: Any, n: int) -> np.ndarray:
        if tau_max is None:
            return np.full(n, np.inf)
        arr = np.asarray(tau_max, dtype=np.float64)
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        arr = check_vector("tau_max", arr, n)
        for i, v in enumerate(arr):
            if math.isnan(v) or v < 0.0:
                raise ControllerError(f"tau_max[{i + 1}] (joint {i + 1}) must be ≥ 0 (inf = no limit), got {float(v)!r}")
        return arr.copy()

    # -- inner loop -------------------------------------------------------------------------
    def _torque(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Unlimited torque of the inner loop for the command u (rad/s²), shape (n,)."""
        g = np.asarray(self.robot.gravity(q), dtype=np.float64)
        if self.mode == "pid_gravity":
            return self._inertia_diag * u - g
        A = np.asarray(self.robot.inertia(q), dtype=np.float64)
        if self._coriolis_force is not None:
            cqd = np.asarray(self._coriolis_force(q, qd), dtype=np.float64)
        else:
            cqd = np.asarray(self.robot.coriolis(q, qd), dtype=np.float64) @ qd
        return A @ u + cqd - g

    def _law(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(tau, u, tau_unlimited)`` from the current state and inputs."""
        u = self.pid._output(q)
        tau_free = self._torque(q, qd, u)
        if not np.all(np.isfinite(tau_free)):
            i = int(np.flatnonzero(~np.isfinite(tau_free))[0])
            raise ControllerError(f"computed torque tau[{i + 1}] is {float(tau_free[i])!r} (nominal model returned non-finite values)")
        tau = np.clip(tau_free, -self.tau_max, self.tau_max)
        return tau, u, tau_free

    def _sample(self, q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, h: float) -> None:
        """Evaluate the law at this instant, hold its output, advance the PID state by h (s)."""
        tau, u, tau_free = self._law(q, qd)
        upper = tau_free > self.tau_max
        lower = tau_free < -self.tau_max
        hold = np.zeros(self.n, dtype=bool)
        if self.anti_windup and (upper.any() or lower.any()):
            # d tau_i / d z_i = ki A_ii > 0 (A positive definite): an increment dz_i > 0 raises tau_i.
            _, dz = self.pid.increments(q, q_ref, h)
            hold = (upper & (dz > 0.0)) | (lower & (dz < 0.0))
        self.pid.advance(q, q_ref, h, hold_integral=hold)
        self._tau_held = tau
        self._u_held = u
        self._saturated = upper | lower
        self._integral_held = hold

    def _check_inputs(self, q: Any, qd: Any, q_ref: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return check_finite("q", q, self.n), check_finite("qd", qd, self.n), check_finite("q_ref", q_ref, self.n)

    def _require_reset(self, what: str) -> None:
        if not self._initialised:
            raise ControllerError(f"ComputedTorqueController.{what}() called before reset(q, qd, q_ref)")

    def _sample_due(self) -> bool:
        """True if a sample instant coincides with the current time (always, if sample_time_s = 0)."""
        ts = self.sample_time_s
        return ts == 0.0 or self._next_sample * ts <= self._now() + SAMPLE_TIME_RTOL * ts

    def _now(self) -> float:
        return self._time_s + self._time_comp_s

    def _tick(self, h: float) -> None:
        """Add h to the clock with compensated (Neumaier) summation: no drift over millions of steps."""
        s = self._time_s
        t = s + h
        if abs(s) >= abs(h):
            self._time_comp_s += (s - t) + h
        else:
            self._time_comp_s += (h - t) + s
        self._time_s = t

    # -- public API -----------------------------------------------------------------------
    def reset(self, q: Any, qd: Any, q_ref: Any) -> None:
        """Start at time 0 at rest on the measured position (bumpless: ``u = 0``).

        Parameters
        ----------
        q, qd, q_ref : array_like, shape (n,)
            Measured position (rad), velocity (rad/s) and set point (rad) at the start.
            In mode ``"pid_gravity"`` the inertia diagonal ``diag(A_N(q))`` is fixed here.
        """
        q, qd, q_ref = self._check_inputs(q, qd, q_ref)
        self.pid.reset(q, q_ref)
        diag = np.diag(np.asarray(self.robot.inertia(q), dtype=np.float64)).copy()
        if diag.shape != (self.n,) or not np.all(np.isfinite(diag)) or np.any(diag <= 0.0):
            raise ControllerError(f"nominal inertia diagonal at q = {q.tolist()} must be positive and finite, got {diag.tolist()}")
        self._inertia_diag = diag
        self._time_s = 0.0
        self._time_comp_s = 0.0
        self._next_sample = 0
        self._initialised = True
        tau, u, tau_free = self._law(q, qd)
        self._tau_held, self._u_held = tau, u
        self._saturated = (tau_free > self.tau_max) | (tau_free < -self.tau_max)
        self._integral_held = np.zeros(self.n, dtype=bool)

    def output(self, q: Any, qd: Any, q_ref: Any) -> tuple[np.ndarray, np.ndarray]:
        """Torque and outer-loop command at the current instant (pure: no state change).

        Parameters
        ----------
        q, qd, q_ref : array_like, shape (n,)
            Measured position (rad), velocity (rad/s) and set point (rad) at this instant.

        Returns
        -------
        tau : ndarray, shape (n,)
            Motor torque command, N·m, limited to ``±tau_max``.
        u : ndarray, shape (n,)
            Outer-loop acceleration command of eq 13, rad/s² (before the torque limit).

        With ``sample_time_s > 0`` the law is evaluated only if this instant is a sample instant;
        otherwise the output held from the last sample is returned (inputs still validated).
        """
        self._require_reset("output")
        q, qd, q_ref = self._check_inputs(q, qd, q_ref)
        if self._sample_due():
            tau, u, _ = self._law(q, qd)
            return tau, u
        return self._tau_held.copy(), self._u_held.copy()

    def advance(self, q: Any, qd: Any, q_ref: Any, h: float) -> None:
        """Advance from the current time ``t`` to ``t + h`` with the inputs held (zero-order hold).

        Parameters
        ----------
        q, qd, q_ref : array_like, shape (n,)
            Inputs at ``t`` (rad, rad/s, rad); the master holds them over the step.
        h : float
            Communication step, s (≥ 0, may vary).

        With ``sample_time_s = 0`` the law is sampled at ``t`` and the PID state advanced by ``h``.
        With ``sample_time_s = Ts > 0`` every sample instant ``m Ts`` in ``[t, t + h)`` is taken,
        in order, with these inputs, and the PID state is advanced by ``Ts`` per sample.
        """
        self._require_reset("advance")
        q, qd, q_ref = self._check_inputs(q, qd, q_ref)
        h = check_step(h)
        ts = self.sample_time_s
        if ts == 0.0:
            if h > 0.0:
                self._sample(q, qd, q_ref, h)
                self._tick(h)
            return
        t_end = self._now() + h
        tol = SAMPLE_TIME_RTOL * ts
        while self._next_sample * ts < t_end - tol:
            self._sample(q, qd, q_ref, ts)
            self._next_sample += 1
        self._tick(h)

    @property
    def saturated(self) -> np.ndarray:
        """Joints whose unlimited torque exceeded ``tau_max`` at the last sample, bool (n,)."""
        return self._saturated.copy()

    @property
    def integral_held(self) -> np.ndarray:
        """Joints whose integral the anti-windup did not advance at the last sample, bool (n,)."""
        return self._integral_held.copy()

    @property
    def time_s(self) -> float:
        """Controller clock, s since :meth:`reset` (compensated sum of the steps)."""
        return self._now()

    # -- state --------------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """The whole internal state as a JSON-serialisable dict of lists/floats (copies).

        Keys: ``format``, ``n``, ``mode``, ``initialised``, ``q_f`` (rad), ``z`` (rad·s),
        ``tau_held`` (N·m), ``u_held`` (rad/s²), ``time_s`` and ``time_compensation_s`` (s; the clock
        is their sum), ``next_sample`` (index of the next sample instant), ``saturated``, ``integral_held`` (bools), ``inertia_diag`` (kg·m²).
        ``json.loads(json.dumps(state))`` restores it bitwise with :meth:`set_state`.
        """
        pid = self.pid.get_state()
        return {
            "format": _STATE_FORMAT,
            "n": self.n,
            "mode": self.mode,
            "initialised": self._initialised,
            "q_f": pid["q_f"],
            "z": pid["z"],
            "tau_held": [float(v) for v in self._tau_held],
            "u_held": [float(v) for v in self._u_held],
            "time_s": float(self._time_s),
            "time_compensation_s": float(self._time_comp_s),
            "next_sample": int(self._next_sample),
            "saturated": [bool(v) for v in self._saturated],
            "integral_held": [bool(v) for v in self._integral_held],
            "inertia_diag": [float(v) for v in self._inertia_diag],
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state produced by :meth:`get_state` (validated; raises ControllerError)."""
        if not isinstance(state, dict):
            raise ControllerError(f"controller state must be a dict, got {type(state).__name__}")
        expected = set(self.get_state())
        missing = expected - set(state)
        if missing:
            raise ControllerError(f"controller state lacks keys {sorted(missing)}")
        if state["format"] != _STATE_FORMAT:
            raise ControllerError(f"controller state format {state['format']!r}; expected {_STATE_FORMAT!r}")
        if state["n"] != self.n:
            raise ControllerError(f"controller state is for n = {state['n']!r} joints; this controller has n = {self.n}")
        if state["mode"] != self.mode:
            raise ControllerError(f"controller state is for mode {state['mode']!r}; this controller has mode {self.mode!r}")
        n = self.n
        bools = {}
        for key in ("saturated", "integral_held"):
            value = state[key]
            if not isinstance(value, (list, tuple)) or len(value) != n or not all(isinstance(v, bool) for v in value):
                raise ControllerError(f"state entry {key!r} must be a list of {n} bools, got {value!r}")
            bools[key] = np.array(value, dtype=bool)
        time_s = state["time_s"]
        if isinstance(time_s, bool) or not isinstance(time_s, (int, float)) or not math.isfinite(time_s) or time_s < 0:
            raise ControllerError(f"state entry 'time_s' must be a finite float ≥ 0, got {time_s!r}")
        comp = state["time_compensation_s"]
        if isinstance(comp, bool) or not isinstance(comp, (int, float)) or not math.isfinite(comp):
            raise ControllerError(f"state entry 'time_compensation_s' must be a finite float, got {comp!r}")
        nxt = state["next_sample"]
        if isinstance(nxt, bool) or not isinstance(nxt, int) or nxt < 0:
            raise ControllerError(f"state entry 'next_sample' must be an integer ≥ 0, got {nxt!r}")
        if not isinstance(state["initialised"], bool):
            raise ControllerError(f"state entry 'initialised' must be a bool, got {state['initialised']!r}")
        tau_held = _float_list("tau_held", state["tau_held"], n)
        u_held = _float_list("u_held", state["u_held"], n)
        diag = _float_list("inertia_diag", state["inertia_diag"], n)
        self.pid.set_state({"q_f": state["q_f"], "z": state["z"]})
        self._tau_held = np.array(tau_held, dtype=np.float64)
        self._u_held = np.array(u_held, dtype=np.float64)
        self._inertia_diag = np.array(diag, dtype=np.float64)
        self._time_s = float(time_s)
        self._time_comp_s = float(comp)
        self._next_sample = nxt
        self._saturated = bools["saturated"]
        self._integral_held = bools["integral_held"]
        self._initialised = state["initialised"]
