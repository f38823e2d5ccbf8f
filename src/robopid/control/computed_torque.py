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

Two implementations of the same law share one state array (layout in
:mod:`robopid.control.kernels`):

* the *fused* compiled path, for a :class:`robopid.dynamics.rodrigues.Robot` nominal model: one
  numba call per ``output`` / ``advance``, the law evaluated once per step (memoised on the
  state and the bit pattern of the inputs);
* the *reference* Python path (``_reference_*`` methods), for any duck-typed :class:`NominalRobot`
  (A, C qd and Q^g evaluated by the robot's methods); it is also the reference the fused path is
  tested against (tests/test_controller_kernels.py).
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from robopid.control import kernels as _k
from robopid.control.pid import (
    ControllerError,
    LambdaPID,
    _float_list,
    check_finite,
    check_step,
)
from robopid.errors import DimensionError, check_vector

__all__ = ["MODES", "NominalRobot", "ComputedTorqueController"]

#: Valid values of ``mode``.
MODES = ("computed_torque", "pid_gravity")

#: Relative tolerance (fraction of the sample time) for deciding that a sample instant is reached:
#: a communication point within ``SAMPLE_TIME_RTOL * sample_time_s`` of ``m * sample_time_s`` is
#: that sample instant.
SAMPLE_TIME_RTOL = _k.SAMPLE_TIME_RTOL

_STATE_FORMAT = "robopid.ComputedTorqueController/1"


class NominalRobot(Protocol):
    """What the controller needs from a robot model (e.g. :class:`robopid.dynamics.rodrigues.Robot`).

    ``coriolis_force`` may be replaced by ``coriolis`` (then ``C(q, qd) @ qd`` is used).
    """

    n: int

    def inertia(self, q: np.ndarray) -> np.ndarray: ...  # A(q), (n, n), kg·m²

    def coriolis_force(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray: ...  # C(q, qd) qd, (n,)

    def gravity(self, q: np.ndarray) -> np.ndarray: ...  # Q^g, (n,), sign of eq 8


def _packed_parameters(robot: Any, n: int) -> np.ndarray | None:
    """``robot.packed`` if the robot is a plain :class:`~robopid.dynamics.rodrigues.Robot` (fused path), else None."""
    try:
        from robopid.dynamics.rodrigues import Robot
    except ImportError:  # pragma: no cover - the dynamics package is part of robopid
        return None
    if not isinstance(robot, Robot):
        return None
    cls = type(robot)
    if not (cls.inertia is Robot.inertia and cls.gravity is Robot.gravity
            and cls.coriolis_force is Robot.coriolis_force and cls.inverse_dynamics is Robot.inverse_dynamics):
        return None  # a subclass changing the model: use its methods
    P = robot.packed
    if not (isinstance(P, np.ndarray) and P.dtype == np.float64 and P.shape == (n + 1, 20) and P.flags.c_contiguous):
        return None
    return P


class ComputedTorqueController:
    """Computed-torque (or PID + gravity) controller with the λ-PID outer loop, n joints.

    Call :meth:`reset` once at the start, then at each communication point ``t_k``:
    :meth:`output` (pure; any number of times) and :meth:`advance` to ``t_k + h``.

    Parameters
    ----------
    nominal_robot : NominalRobot
        Model used by the inner loop (attributes ``n``, ``inertia``, ``gravity`` and
        ``coriolis_force`` or ``coriolis``; ``with_mass_factors`` if ``nominal_mass_factor`` is given).
        A :class:`robopid.dynamics.rodrigues.Robot` runs the fused compiled path (:attr:`fused`).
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
        self._mode = mode
        self._pid = LambdaPID(gains, n)
        self.gains = gains
        self._tau_max = self._check_tau_max(tau_max, n)
        self._tau_max.setflags(write=False)
        try:
            ts = float(sample_time_s)
        except (TypeError, ValueError):
            raise ControllerError(f"sample_time_s must be a finite number of seconds ≥ 0, got {sample_time_s!r}") from None
        if not (math.isfinite(ts) and ts >= 0.0):
            raise ControllerError(f"sample_time_s must be a finite number of seconds ≥ 0, got {sample_time_s!r}")
        self._sample_time_s = ts
        if not isinstance(anti_windup, (bool, np.bool_)):
            raise ControllerError(f"anti_windup must be True or False, got {anti_windup!r}")
        self._anti_windup = bool(anti_windup)
        self._coriolis_force = getattr(nominal_robot, "coriolis_force", None)
        self._packed = _packed_parameters(nominal_robot, n)
        pid = self._pid
        mode_code = _k.MODE_PID_GRAVITY if mode == "pid_gravity" else _k.MODE_COMPUTED_TORQUE
        self._C = _k.make_config(pid.kp, pid.ki, pid.kd, pid.Tf, mode_code, ts, self.anti_windup, self.tau_max)
        # run state (layout: robopid.control.kernels; see get_state), inputs and output memo
        self._S = np.zeros(_k.state_size(n))
        self._S[6 * n:7 * n] = 1.0  # inertia_diag before reset
        self._x = np.zeros(3 * n)
        self._out = np.zeros(_k.out_size(n))

    # parameters are fixed at construction (the kernels hold a copy of them)
    @property
    def mode(self) -> str:
        """Inner-loop mode, ``"computed_torque"`` or ``"pid_gravity"``."""
        return self._mode

    @property
    def tau_max(self) -> np.ndarray:
        """Torque limits, N·m, shape (n,), read-only (inf = no limit)."""
        return self._tau_max

    @property
    def sample_time_s(self) -> float:
        """Controller sample time, s (0: every communication point)."""
        return self._sample_time_s

    @property
    def anti_windup(self) -> bool:
        """Conditional integration while saturated."""
        return self._anti_windup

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

    # -- inputs ---------------------------------------------------------------------------------
    def _inputs(self, q: Any, qd: Any, q_ref: Any) -> np.ndarray:
        """``[q, qd, q_ref]`` copied into the (3n,) input buffer; sizes checked (finiteness: the kernels).

        Errors come in the order of the arguments: a non-finite entry of an earlier argument is
        reported before a wrong size of a later one.
        """
        n = self.n
        x = self._x
        for k, (name, value) in enumerate((("q", q), ("qd", qd), ("q_ref", q_ref))):
            try:
                x[k * n:(k + 1) * n] = check_vector(name, value, n)
            except DimensionError:
                for j, earlier in enumerate(("q", "qd", "q_ref")[:k]):
                    check_finite(earlier, x[j * n:(j + 1) * n], n)
                raise
        return x

    def _require_reset(self, what: str) -> None:
        if self._S[7 * self.n + 3] == 0.0:
            raise ControllerError(f"ComputedTorqueController.{what}() called before reset(q, qd, q_ref)")

    # -- reference Python path (any NominalRobot) ------------------------------------------------
    def _reference_torque(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Unlimited torque of the inner loop for the command u (rad/s²), shape (n,)."""
        g = np.asarray(self.robot.gravity(q), dtype=np.float64)
        if self.mode == "pid_gravity":
            n = self.n
            return self._S[6 * n:7 * n] * u - g
        A = np.asarray(self.robot.inertia(q), dtype=np.float64)
        if self._coriolis_force is not None:
            cqd = np.asarray(self._coriolis_force(q, qd), dtype=np.float64)
        else:
            cqd = np.asarray(self.robot.coriolis(q, qd), dtype=np.float64) @ qd
        return A @ u + cqd - g

    def _reference_law(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(tau, u, tau_unlimited)`` from the current state and inputs."""
        n, S, pid = self.n, self._S, self._pid
        q_f, z = S[0:n], S[n:2 * n]
        qd_f = (q - q_f) / pid.Tf
        u = -pid.kp * q_f - pid.kd * qd_f + pid.ki * z
        tau_free = self._reference_torque(q, qd, u)
        if not np.all(np.isfinite(tau_free)):
            i = int(np.flatnonzero(~np.isfinite(tau_free))[0])
            raise ControllerError(f"computed torque tau[{i + 1}] is {float(tau_free[i])!r} (nominal model returned non-finite values)")
        tau = np.clip(tau_free, -self.tau_max, self.tau_max)
        return tau, u, tau_free

    def _reference_sample(self, q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, h: float) -> None:
        """Evaluate the law at this instant, hold its output, advance the filter and integral by h (s)."""
        n, S, Tf = self.n, self._S, self._pid.Tf
        tau, u, tau_free = self._reference_law(q, qd)
        upper = tau_free > self.tau_max
        lower = tau_free < -self.tau_max
        # exact step of the filter and the integral with q, q_ref held (LambdaPID.increments)
        x = h / Tf
        a = math.exp(-x)
        one_minus_a = -math.expm1(-x)
        dev = S[0:n] - q
        q_f_new = q + a * dev
        dz = h * (q_ref - q) - Tf * one_minus_a * dev
        hold = np.zeros(n, dtype=bool)
        if self.anti_windup and (upper.any() or lower.any()):
            # d tau_i / d z_i = ki A_ii > 0 (A positive definite): an increment dz_i > 0 raises tau_i.
            hold = (upper & (dz > 0.0)) | (lower & (dz < 0.0))
        S[0:n] = q_f_new
        S[n:2 * n] = S[n:2 * n] + np.where(hold, 0.0, dz)
        S[2 * n:3 * n] = tau
        S[3 * n:4 * n] = u
        S[4 * n:5 * n] = upper | lower
        S[5 * n:6 * n] = hold

    def _reference_tick(self, h: float) -> None:
        """Add h to the clock with compensated (Neumaier) summation: no drift over millions of steps."""
        S, i = self._S, 7 * self.n
        s = S[i]
        t = s + h
        if abs(s) >= abs(h):
            S[i + 1] += (s - t) + h
        else:
            S[i + 1] += (h - t) + s
        S[i] = t

    def _reference_sample_due(self) -> bool:
        ts, S, i = self.sample_time_s, self._S, 7 * self.n
        return ts == 0.0 or S[i + 2] * ts <= (S[i] + S[i + 1]) + SAMPLE_TIME_RTOL * ts

    def _reference_reset(self, q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray) -> None:
        n, S, pid = self.n, self._S, self._pid
        S[0:n] = q
        S[n:2 * n] = pid.kp * q / pid.ki
        diag = np.diag(np.asarray(self.robot.inertia(q), dtype=np.float64)).copy()
        if diag.shape != (n,) or not np.all(np.isfinite(diag)) or np.any(diag <= 0.0):
            raise ControllerError(f"nominal inertia diagonal at q = {q.tolist()} must be positive and finite, got {diag.tolist()}")
        S[6 * n:7 * n] = diag
        S[7 * n:7 * n + 3] = 0.0
        S[7 * n + 3] = 1.0
        tau, u, tau_free = self._reference_law(q, qd)
        S[2 * n:3 * n] = tau
        S[3 * n:4 * n] = u
        S[4 * n:5 * n] = (tau_free > self.tau_max) | (tau_free < -self.tau_max)
        S[5 * n:6 * n] = 0.0

    def _reference_output(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._reference_sample_due():
            tau, u, _ = self._reference_law(q, qd)
            return tau, u
        n = self.n
        return self._S[2 * n:3 * n].copy(), self._S[3 * n:4 * n].copy()

    def _reference_advance(self, q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, h: float) -> None:
        ts = self.sample_time_s
        if ts == 0.0:
            if h > 0.0:
                self._reference_sample(q, qd, q_ref, h)
                self._reference_tick(h)
            return
        S, i = self._S, 7 * self.n
        t_end = (S[i] + S[i + 1]) + h
        tol = SAMPLE_TIME_RTOL * ts
        while S[i + 2] * ts < t_end - tol:
            self._reference_sample(q, qd, q_ref, ts)
            S[i + 2] += 1.0
        self._reference_tick(h)

    # -- public API -----------------------------------------------------------------------
    @property
    def fused(self) -> bool:
        """True if the compiled fused path (:mod:`robopid.control.kernels`) evaluates the law."""
        return self._packed is not None

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(P, C, S, out)`` for calling :mod:`robopid.control.kernels` directly (fused path only).

        The arrays are the controller's own (not copies): ``S`` is its state, ``out`` its output
        memo. After writing ``S`` yourself call ``kernels.invalidate(out)``.

        Raises
        ------
        ControllerError
            If the nominal robot is not a :class:`~robopid.dynamics.rodrigues.Robot` (no fused path).
        """
        if self._packed is None:
            raise ControllerError(f"nominal robot {self.robot!r} has no packed model: no fused kernel path")
        return self._packed, self._C, self._S, self._out

    def reset(self, q: Any, qd: Any, q_ref: Any) -> None:
        """Start at time 0 at rest on the measured position (bumpless: ``u = 0``).

        Parameters
        ----------
        q, qd, q_ref : array_like, shape (n,)
            Measured position (rad), velocity (rad/s) and set point (rad) at the start.
            In mode ``"pid_gravity"`` the inertia diagonal ``diag(A_N(q))`` is fixed here.
        """
        x = self._inputs(q, qd, q_ref)
        if self._packed is not None:
            status = _k.reset(self._packed, self._C, self._S, x, self._out)
            if status:
                raise _k.status_error(status, x, self._out, what="ComputedTorqueController.reset")
            return
        n = self.n
        for k, name in enumerate(("q", "qd", "q_ref")):
            check_finite(name, x[k * n:(k + 1) * n], n)
        self._reference_reset(x[:n].copy(), x[n:2 * n].copy(), x[2 * n:].copy())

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
        On the fused path the result is memoised: a following :meth:`advance` with the same
        inputs reuses it.
        """
        self._require_reset("output")
        x = self._inputs(q, qd, q_ref)
        n = self.n
        if self._packed is not None:
            out = self._out
            status = _k.output(self._packed, self._C, self._S, x, out)
            if status:
                raise _k.status_error(status, x, out, what="ComputedTorqueController.output")
            return out[:n].copy(), out[n:2 * n].copy()
        for k, name in enumerate(("q", "qd", "q_ref")):
            check_finite(name, x[k * n:(k + 1) * n], n)
        return self._reference_output(x[:n].copy(), x[n:2 * n].copy())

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
        x = self._inputs(q, qd, q_ref)
        n = self.n
        if self._packed is not None:
            try:
                h_s = float(h)
            except (TypeError, ValueError):
                h_s = math.nan  # the kernel reports the inputs first, then the step
            status = _k.advance(self._packed, self._C, self._S, x, h_s, self._out)
            if status:
                if status % 8 == _k.ERR_STEP:
                    check_step(h)  # raises, naming h as given
                raise _k.status_error(status, x, self._out, h_s)
            return
        for k, name in enumerate(("q", "qd", "q_ref")):
            check_finite(name, x[k * n:(k + 1) * n], n)
        h = check_step(h)
        self._reference_advance(x[:n].copy(), x[n:2 * n].copy(), x[2 * n:].copy(), h)

    @property
    def saturated(self) -> np.ndarray:
        """Joints whose unlimited torque exceeded ``tau_max`` at the last sample, bool (n,)."""
        n = self.n
        return self._S[4 * n:5 * n] != 0.0

    @property
    def integral_held(self) -> np.ndarray:
        """Joints whose integral the anti-windup did not advance at the last sample, bool (n,)."""
        n = self.n
        return self._S[5 * n:6 * n] != 0.0

    @property
    def time_s(self) -> float:
        """Controller clock, s since :meth:`reset` (compensated sum of the steps)."""
        i = 7 * self.n
        return float(self._S[i] + self._S[i + 1])

    @property
    def pid(self) -> LambdaPID:
        """The outer loop (gains and current filter/integral state) as a :class:`LambdaPID` (a copy)."""
        n = self.n
        self._pid.q_f = self._S[0:n].copy()
        self._pid.z = self._S[n:2 * n].copy()
        return self._pid

    # -- state --------------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """The whole internal state as a JSON-serialisable dict of lists/floats (copies).

        Keys: ``format``, ``n``, ``mode``, ``initialised``, ``q_f`` (rad), ``z`` (rad·s),
        ``tau_held`` (N·m), ``u_held`` (rad/s²), ``time_s`` and ``time_compensation_s`` (s; the clock
        is their sum), ``next_sample`` (index of the next sample instant), ``saturated``, ``integral_held`` (bools), ``inertia_diag`` (kg·m²).
        ``json.loads(json.dumps(state))`` restores it bitwise with :meth:`set_state`.
        """
        n, S = self.n, self._S
        return {
            "format": _STATE_FORMAT,
            "n": n,
            "mode": self.mode,
            "initialised": bool(S[7 * n + 3] != 0.0),
            "q_f": S[0:n].tolist(),
            "z": S[n:2 * n].tolist(),
            "tau_held": S[2 * n:3 * n].tolist(),
            "u_held": S[3 * n:4 * n].tolist(),
            "time_s": float(S[7 * n]),
            "time_compensation_s": float(S[7 * n + 1]),
            "next_sample": int(S[7 * n + 2]),
            "saturated": (S[4 * n:5 * n] != 0.0).tolist(),
            "integral_held": (S[5 * n:6 * n] != 0.0).tolist(),
            "inertia_diag": S[6 * n:7 * n].tolist(),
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
            bools[key] = value
        time_s = state["time_s"]
        if isinstance(time_s, bool) or not isinstance(time_s, (int, float)) or not math.isfinite(time_s) or time_s < 0:
            raise ControllerError(f"state entry 'time_s' must be a finite float ≥ 0, got {time_s!r}")
        comp = state["time_compensation_s"]
        if isinstance(comp, bool) or not isinstance(comp, (int, float)) or not math.isfinite(comp):
            raise ControllerError(f"state entry 'time_compensation_s' must be a finite float, got {comp!r}")
        nxt = state["next_sample"]
        if isinstance(nxt, bool) or not isinstance(nxt, int) or nxt < 0 or nxt > 2**53:
            raise ControllerError(f"state entry 'next_sample' must be an integer in [0, 2**53], got {nxt!r}")
        if not isinstance(state["initialised"], bool):
            raise ControllerError(f"state entry 'initialised' must be a bool, got {state['initialised']!r}")
        tau_held = _float_list("tau_held", state["tau_held"], n)
        u_held = _float_list("u_held", state["u_held"], n)
        diag = _float_list("inertia_diag", state["inertia_diag"], n)
        q_f = _float_list("q_f", state["q_f"], n)
        z = _float_list("z", state["z"], n)
        S = self._S
        S[0:n] = q_f
        S[n:2 * n] = z
        S[2 * n:3 * n] = tau_held
        S[3 * n:4 * n] = u_held
        S[4 * n:5 * n] = bools["saturated"]
        S[5 * n:6 * n] = bools["integral_held"]
        S[6 * n:7 * n] = diag
        S[7 * n] = float(time_s)
        S[7 * n + 1] = float(comp)
        S[7 * n + 2] = float(nxt)
        S[7 * n + 3] = 1.0 if state["initialised"] else 0.0
        _k.invalidate(self._out)
