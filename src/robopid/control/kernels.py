"""Fused, compiled per-step path of :class:`robopid.control.computed_torque.ComputedTorqueController`.

One compiled call evaluates the whole law at an instant (:func:`output`) or advances the
controller over a communication step (:func:`advance`); everything lives in four plain float64
arrays, no Python object is touched inside:

* ``P`` (n + 1, 20): the nominal robot's packed parameters (``Robot.packed``, see
  :mod:`robopid.dynamics.kernels`); the inner loop calls ``inverse_dynamics(P, q, qd, u)``
  (eq 10) or ``gravity(P, q)`` (``pid_gravity`` mode) compiled into the same call;
* ``C`` (:func:`config_size` (n),): parameters, written once (:func:`make_config`);
* ``S`` (:func:`state_size` (n),): the whole run state (layout below), what ``get_state`` serialises;
* ``x`` (3n,): inputs ``[q, qd, q_ref]`` (rad, rad/s, rad) at this instant;
* ``out`` (:func:`out_size` (n),): ``[tau (n), u (n), tau_free (n), x_used (3n), valid]``.

Memo (the law is evaluated once per step): ``out`` holds ``law(S, x_used)`` while ``valid = 1``.
:func:`output` and :func:`advance` reuse it when the inputs are bit-identical to ``x_used``
(signed zeros distinguished) and the state has not been advanced since; every change of the
filter/integral state clears ``valid``. A caller that changes ``S`` by other means (restoring a
state) must clear it too (:func:`invalidate`).

State layout of ``S`` (n joints)::

    [0n:1n] q_f (rad)        [1n:2n] z (rad·s)          [2n:3n] tau_held (N·m)
    [3n:4n] u_held (rad/s²)  [4n:5n] saturated (0/1)    [5n:6n] integral_held (0/1)
    [6n:7n] inertia_diag (kg·m²)
    [7n] time_s  [7n+1] time_compensation_s  [7n+2] next_sample  [7n+3] initialised (0/1)

Every kernel returns an int status: 0 on success, else ``kind + 8 * index`` with ``kind`` one of
:data:`ERR_INPUT` (``x[index]`` not finite), :data:`ERR_TORQUE` (``tau_free[index]`` not finite),
:data:`ERR_INERTIA` (inertia diagonal entry ``index`` not positive and finite, the diagonal left in
``out[0:n]``), :data:`ERR_STEP` (h not finite and ≥ 0), :data:`ERR_NOT_RESET`.
:func:`status_error` turns a status into a :class:`~robopid.control.pid.ControllerError` naming the
variable, the joint and the value.

The arithmetic is written in the same order as the reference Python path (``_reference_*`` in
``computed_torque.py``) so that the filter and integral agree bitwise; the torque differs from
separately evaluated ``A u + C qd − Q^g`` by rounding only.
"""

from __future__ import annotations

import hashlib
import math
import os

import numpy as np

from robopid.control.pid import ControllerError
from robopid.dynamics import kernels as _dyn

try:
    from numba import njit as _numba_njit

    def njit(func):
        return _numba_njit(cache=True, nogil=True)(func)

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - only on hosts without numba (then plain Python)

    def njit(func):
        return func

    HAVE_NUMBA = False

__all__ = [
    "ERR_INERTIA", "ERR_INPUT", "ERR_NOT_RESET", "ERR_STEP", "ERR_TORQUE", "MODE_COMPUTED_TORQUE",
    "MODE_PID_GRAVITY", "SAMPLE_TIME_RTOL", "advance", "config_size", "invalidate", "make_config",
    "out_size", "output", "reset", "state_size", "status_error",
]

#: Relative tolerance (fraction of the sample time) for "a sample instant is reached".
SAMPLE_TIME_RTOL = 1e-6

MODE_COMPUTED_TORQUE = 0
MODE_PID_GRAVITY = 1

ERR_INPUT = 1
ERR_TORQUE = 2
ERR_INERTIA = 3
ERR_STEP = 4
ERR_NOT_RESET = 5

# indices into C
_KP, _KI, _KD, _TF, _MODE, _TS, _AW = 0, 1, 2, 3, 4, 5, 6
_C_TAU_MAX = 8


def config_size(n: int) -> int:
    """Length of the parameter array C for n joints."""
    return _C_TAU_MAX + n


def state_size(n: int) -> int:
    """Length of the state array S for n joints."""
    return 7 * n + 4


def out_size(n: int) -> int:
    """Length of the output/memo array for n joints."""
    return 6 * n + 1


def make_config(kp: float, ki: float, kd: float, Tf: float, mode: int, sample_time_s: float,
                anti_windup: bool, tau_max: np.ndarray) -> np.ndarray:
    """The parameter array C (validated values: gains 1/s², 1/s³, 1/s, s; Ts s; tau_max (n,) N·m)."""
    n = len(tau_max)
    C = np.zeros(config_size(n))
    C[_KP], C[_KI], C[_KD], C[_TF] = kp, ki, kd, Tf
    C[_MODE] = float(mode)
    C[_TS] = sample_time_s
    C[_AW] = 1.0 if anti_windup else 0.0
    C[_C_TAU_MAX:] = tau_max
    return C


def invalidate(out: np.ndarray) -> None:
    """Forget the memoised law (call after changing S other than through these kernels)."""
    out[-1] = 0.0


# ---------------------------------------------------------------------------------------------
# pieces (compiled into the entry points)


@njit
def _check_inputs(x):
    for k in range(x.shape[0]):
        if not math.isfinite(x[k]):
            return ERR_INPUT + 8 * k
    return 0


@njit
def _memo_valid(x, out, n):
    """out holds law(S, x): valid flag set and x bit-identical to x_used."""
    if out[6 * n] != 1.0:
        return False
    for k in range(3 * n):
        a = x[k]
        b = out[3 * n + k]
        if a != b:
            return False
        if a == 0.0 and math.copysign(1.0, a) != math.copysign(1.0, b):
            return False
    return True


@njit
def _law(P, C, S, x, out, n):
    """out[0:3n] = (tau, u, tau_free) at the current state for inputs x; sets the memo."""
    kp = C[_KP]
    ki = C[_KI]
    kd = C[_KD]
    Tf = C[_TF]
    for i in range(n):
        q_f = S[i]
        qd_f = (x[i] - q_f) / Tf
        out[n + i] = -kp * q_f - kd * qd_f + ki * S[n + i]
    u = out[n:2 * n]
    if C[_MODE] == MODE_PID_GRAVITY:
        g = _dyn.gravity(P, x[0:n])
        for i in range(n):
            out[2 * n + i] = S[6 * n + i] * out[n + i] - g[i]
    else:
        tf = _dyn.inverse_dynamics(P, x[0:n], x[n:2 * n], u)
        for i in range(n):
            out[2 * n + i] = tf[i]
    for i in range(n):
        t = out[2 * n + i]
        if not math.isfinite(t):
            out[6 * n] = 0.0
            return ERR_TORQUE + 8 * i
        lim = C[_C_TAU_MAX + i]
        if t > lim:
            t = lim
        elif t < -lim:
            t = -lim
        out[i] = t
    for k in range(3 * n):
        out[3 * n + k] = x[k]
    out[6 * n] = 1.0
    return 0


@njit
def _sample(C, S, x, out, h, n):
    """Hold the law in out, advance the filter and integral by h (s) with anti-windup."""
    Tf = C[_TF]
    r = h / Tf
    a = math.exp(-r)
    one_minus_a = -math.expm1(-r)
    aw = C[_AW] != 0.0
    for i in range(n):
        q = x[i]
        tf = out[2 * n + i]
        lim = C[_C_TAU_MAX + i]
        upper = tf > lim
        lower = tf < -lim
        dev = S[i] - q
        dz = h * (x[2 * n + i] - q) - Tf * one_minus_a * dev
        hold = aw and ((upper and dz > 0.0) or (lower and dz < 0.0))
        S[i] = q + a * dev
        S[n + i] = S[n + i] + (0.0 if hold else dz)  # as z + where(hold, 0, dz): same bits
        S[2 * n + i] = out[i]
        S[3 * n + i] = out[n + i]
        S[4 * n + i] = 1.0 if (upper or lower) else 0.0
        S[5 * n + i] = 1.0 if hold else 0.0
    out[6 * n] = 0.0  # the state moved: the memo no longer applies


@njit
def _tick(S, h, n):
    """Compensated (Neumaier) clock sum."""
    s = S[7 * n]
    t = s + h
    if abs(s) >= abs(h):
        S[7 * n + 1] += (s - t) + h
    else:
        S[7 * n + 1] += (h - t) + s
    S[7 * n] = t


# ---------------------------------------------------------------------------------------------
# entry points


@njit
def reset(P, C, S, x, out):
    """Bumpless start at t = 0 on ``x = [q, qd, q_ref]``: q_f = q, z = kp q / ki; law held; status."""
    n = x.shape[0] // 3
    status = _check_inputs(x)
    if status != 0:
        return status
    kp = C[_KP]
    ki = C[_KI]
    for i in range(n):
        S[i] = x[i]
        S[n + i] = kp * x[i] / ki
    A = _dyn.inertia(P, x[0:n])
    for i in range(n):
        d = A[i, i]
        if not (math.isfinite(d) and d > 0.0):
            for k in range(n):
                out[k] = A[k, k]
            out[6 * n] = 0.0
            return ERR_INERTIA + 8 * i
    for i in range(n):
        S[6 * n + i] = A[i, i]
    S[7 * n] = 0.0
    S[7 * n + 1] = 0.0
    S[7 * n + 2] = 0.0
    S[7 * n + 3] = 1.0
    status = _law(P, C, S, x, out, n)
    if status != 0:
        return status
    for i in range(n):
        tf = out[2 * n + i]
        lim = C[_C_TAU_MAX + i]
        S[2 * n + i] = out[i]
        S[3 * n + i] = out[n + i]
        S[4 * n + i] = 1.0 if (tf > lim or tf < -lim) else 0.0
        S[5 * n + i] = 0.0
    return 0


@njit
def output(P, C, S, x, out):
    """Outputs at the current instant into out[0:2n] (tau N·m, u rad/s²); the state is not changed.

    At a sample instant (always, if Ts = 0) the law is evaluated (or its memo reused); otherwise
    the held output is copied. Returns the status.
    """
    n = x.shape[0] // 3
    status = _check_inputs(x)
    if status != 0:
        return status
    if S[7 * n + 3] == 0.0:
        return ERR_NOT_RESET
    ts = C[_TS]
    if ts == 0.0 or S[7 * n + 2] * ts <= (S[7 * n] + S[7 * n + 1]) + SAMPLE_TIME_RTOL * ts:
        if not _memo_valid(x, out, n):
            return _law(P, C, S, x, out, n)
        return 0
    for i in range(2 * n):
        out[i] = S[2 * n + i]
    out[6 * n] = 0.0
    return 0


@njit
def advance(P, C, S, x, h, out):
    """Advance from the current time t to t + h (s) with the inputs x held; returns the status.

    Ts = 0: the law at t (memo reused when valid) is held and the state advanced by h (h = 0 is a
    no-op). Ts > 0: every sample instant m Ts in [t, t + h) is taken in order with these inputs.
    """
    n = x.shape[0] // 3
    status = _check_inputs(x)
    if status != 0:
        return status
    if not (h >= 0.0 and h < math.inf):
        return ERR_STEP
    if S[7 * n + 3] == 0.0:
        return ERR_NOT_RESET
    ts = C[_TS]
    if ts == 0.0:
        if h > 0.0:
            if not _memo_valid(x, out, n):
                status = _law(P, C, S, x, out, n)
                if status != 0:
                    return status
            _sample(C, S, x, out, h, n)
            _tick(S, h, n)
        return 0
    t_end = (S[7 * n] + S[7 * n + 1]) + h
    tol = SAMPLE_TIME_RTOL * ts
    while S[7 * n + 2] * ts < t_end - tol:
        if not _memo_valid(x, out, n):
            status = _law(P, C, S, x, out, n)
            if status != 0:
                return status
        _sample(C, S, x, out, ts, n)
        S[7 * n + 2] += 1.0
    _tick(S, h, n)
    return 0


# ---------------------------------------------------------------------------------------------
# cache guard


def _guard_cache() -> None:
    """Drop these kernels' numba cache when ``robopid/dynamics/kernels.py`` has changed.

    numba invalidates a cached function only when *its own* source file changes, but these
    kernels compile the dynamics kernels into themselves: without this guard an edit of the
    dynamics would go unnoticed here until this file changes. The source hash of the dynamics is
    kept next to the cache; best effort (a read-only or unusual cache location skips the guard).
    """
    if not HAVE_NUMBA:
        return
    try:
        with open(_dyn.__file__, "rb") as handle:
            stamp = hashlib.sha256(handle.read()).hexdigest()
        caches = [f._cache for f in (_check_inputs, _memo_valid, _law, _sample, _tick, reset, output, advance)]
        marker = os.path.join(caches[0].cache_path, "robopid.control.kernels.dependencies")
        try:
            with open(marker, encoding="ascii") as handle:
                if handle.read() == stamp:
                    return
        except OSError:
            pass
        for cache in caches:
            cache.flush()
        os.makedirs(os.path.dirname(marker), exist_ok=True)
        with open(marker, "w", encoding="ascii") as handle:
            handle.write(stamp)
    except (OSError, AttributeError, TypeError):  # pragma: no cover - unusual numba or file system
        pass


_guard_cache()


# ---------------------------------------------------------------------------------------------
# status -> exception


def status_error(status: int, x: np.ndarray, out: np.ndarray, h: float = math.nan,
                 names: tuple = ("q", "qd", "q_ref"), what: str = "ComputedTorqueController.advance") -> ControllerError:
    """The :class:`ControllerError` for a non-zero kernel status (names the variable, joint, value).

    Parameters
    ----------
    status : int
        Return value of :func:`reset`, :func:`output` or :func:`advance`.
    x, out : ndarray
        The input (3n,) and output (:func:`out_size`,) arrays of that call.
    h : float
        The step of that call, s (for :data:`ERR_STEP`).
    names : tuple of 3 str
        Names of the input groups, for the message.
    what : str
        The called method, for :data:`ERR_NOT_RESET`.
    """
    n = x.shape[0] // 3
    kind, index = status % 8, status // 8
    if kind == ERR_INPUT:
        name, i = names[index // n], index % n
        return ControllerError(f"{name}[{i + 1}] (joint {i + 1}) is {float(x[index])!r}; expected a finite value")
    if kind == ERR_TORQUE:
        return ControllerError(f"computed torque tau[{index + 1}] is {float(out[2 * n + index])!r} "
                               f"(nominal model returned non-finite values)")
    if kind == ERR_INERTIA:
        return ControllerError(f"nominal inertia diagonal at q = {x[:n].tolist()} must be positive and finite, "
                               f"got {out[:n].tolist()}")
    if kind == ERR_STEP:
        return ControllerError(f"step size h must be a finite number of seconds ≥ 0, got {float(h)!r}")
    if kind == ERR_NOT_RESET:
        return ControllerError(f"{what}() called before reset(q, qd, q_ref)")
    return ControllerError(f"controller kernel returned the unknown status {status!r}")
