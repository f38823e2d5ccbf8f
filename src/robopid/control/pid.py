"""The outer-loop λ-PID law of eq 13, discretised exactly for inputs held over each step.

Continuous law (per joint, vectorised over the n joints)::

    Tf q_f' = q - q_f                       first-order measurement filter, q_f = q / (Tf s + 1)
    qd_f    = (q - q_f) / Tf                the exact derivative of the filter state
    z'      = q_ref - q_f                   integral of the error on the filtered signal
    u       = -kp q_f - kd qd_f + ki z      eq 13

In the Laplace domain ``U = (ki/s) Q_ref - C(s) Q`` with ``C(s)`` of eq 15, so the feedback
path is exactly the paper's filtered PID and the set point enters through the integral only
(eq 13 as printed). On the double integrator ``q'' = u`` (eq 14) this gives the closed loop
``q / q_ref = (λ s / 4 + 1) / (λ s + 1)^4`` for the gains of eq 25.

Discretisation (variable step h, inputs q_k, q_ref_k held over ``[t_k, t_k + h]``, a = exp(-h/Tf))::

    u_k       = -kp q_f + ki z - kd (q_k - q_f) / Tf          (direct feedthrough from q_k)
    q_f      <- a q_f + (1 - a) q_k
    z        <- z + h (q_ref_k - q_k) - Tf (1 - a) (q_f_old - q_k)

The second and third lines are the exact solutions of the filter ODE and of the integral while
``q_f(t) = q_k + (q_f_old - q_k) exp(-(t - t_k)/Tf)`` decays toward the held input. This is the
zero-order-hold equivalent of the continuous law, identical to
:func:`robopid.control.tuning.discrete_controller_ss`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from robopid.errors import DimensionError, RobopidError, check_vector

__all__ = ["ControllerError", "LambdaPID", "check_gains", "check_finite", "check_step"]


class ControllerError(RobopidError, ValueError):
    """Invalid controller parameter, input or state (names the variable, the value and what was expected)."""


def check_gains(gains: Any) -> tuple[float, float, float, float]:
    """Validate a gains object (attributes kp, ki, kd, Tf, optional lam) and return ``(kp, ki, kd, Tf)``.

    Raises
    ------
    ControllerError
        If λ (``gains.lam``, when present and not nan) is ≤ 0, a gain is not finite, kp or kd
        is negative, or ki or Tf is not > 0 (the bumpless start needs ki > 0, the filter Tf > 0).
    """
    lam = getattr(gains, "lam", float("nan"))
    try:
        lam = float(lam)
    except (TypeError, ValueError):
        raise ControllerError(f"gains.lam (λ) must be a number of seconds, got {lam!r}") from None
    if not math.isnan(lam) and not (math.isfinite(lam) and lam > 0.0):
        raise ControllerError(f"λ (gains.lam) must be a positive finite number of seconds, got {lam!r}")
    values = []
    for name in ("kp", "ki", "kd", "Tf"):
        if not hasattr(gains, name):
            raise ControllerError(f"gains object {gains!r} has no attribute {name!r}; expected kp, ki, kd, Tf")
        try:
            value = float(getattr(gains, name))
        except (TypeError, ValueError):
            raise ControllerError(f"gains.{name} must be a number, got {getattr(gains, name)!r}") from None
        positive = name in ("ki", "Tf")  # the bumpless start divides by ki, the filter by Tf
        if not math.isfinite(value) or value < 0.0 or (positive and value == 0.0):
            expected = "> 0" if positive else "≥ 0"
            raise ControllerError(f"gains.{name} must be a finite number {expected}, got {value!r}")
        values.append(value)
    return values[0], values[1], values[2], values[3]


def check_finite(name: str, value: Any, n: int) -> np.ndarray:
    """Return ``value`` as a float64 array of shape (n,); raise naming the first bad joint (1-based).

    Raises
    ------
    DimensionError
        If the shape is not (n,).
    ControllerError
        If an entry is nan or ±inf, e.g. ``q[2] (joint 2) is nan; expected a finite value``.
    """
    arr = check_vector(name, value, n)
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ControllerError(f"{name}[{i + 1}] (joint {i + 1}) is {float(arr[i])!r}; expected a finite value")
    return arr


def check_step(h: Any) -> float:
    """Return the step ``h`` (s) as a float; raise ControllerError unless finite and ≥ 0."""
    try:
        value = float(h)
    except (TypeError, ValueError):
        raise ControllerError(f"step size h must be a finite number of seconds ≥ 0, got {h!r}") from None
    if not (math.isfinite(value) and value >= 0.0):
        raise ControllerError(f"step size h must be a finite number of seconds ≥ 0, got {value!r}")
    return value


def _float_list(name: str, value: Any, n: int) -> list[float]:
    """A state entry as a list of n finite floats (for :meth:`LambdaPID.set_state`)."""
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ControllerError(f"state entry {name!r} must be a list of {n} floats, got {value!r}")
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ControllerError(f"state entry {name}[{i + 1}] must be a finite float, got {v!r}")
        out.append(float(v))
    return out


class LambdaPID:
    """Stateful, exactly discretised λ-PID outer loop (eq 13) for n joints.

    State: the filtered position ``q_f`` (rad) and the integral ``z = ∫ (q_ref - q_f) dt``
    (rad·s), both shape (n,). Call :meth:`reset` before use; then, per step,
    :meth:`output` at ``t_k`` (pure) and :meth:`advance` from ``t_k`` to ``t_k + h``.

    Parameters
    ----------
    gains : object with attributes kp (1/s²), ki (1/s³), kd (1/s), Tf (s) and optionally lam (s)
        Usually :func:`robopid.control.tuning.lambda_tuning` ``(λ)``; the same gains for every joint.
    n : int
        Number of joints (≥ 1).

    Raises
    ------
    ControllerError
        On λ ≤ 0, non-positive or non-finite gains, or n < 1.
    """

    def __init__(self, gains: Any, n: int) -> None:
        self.kp, self.ki, self.kd, self.Tf = check_gains(gains)
        self.gains = gains
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ControllerError(f"number of joints n must be an integer ≥ 1, got {n!r}")
        self.n = int(n)
        self.q_f = np.zeros(self.n)
        self.z = np.zeros(self.n)

    # -- state ---------------------------------------------------------------------------
    def reset(self, q: Any, q_ref: Any = None) -> None:
        """Bumpless start at rest on the measured position.

        Sets ``q_f = q`` and ``z = kp q / ki`` so that ``u = 0`` while ``q`` stays at its
        initial value; if also ``q_ref = q`` the state is an equilibrium (u stays 0).

        Parameters
        ----------
        q : array_like, shape (n,)
            Measured joint position at the start, rad.
        q_ref : array_like, shape (n,), optional
            Set point at the start, rad; only validated (the start is bumpless for any set point:
            the set point acts through the integral).
        """
        q = check_finite("q", q, self.n)
        if q_ref is not None:
            check_finite("q_ref", q_ref, self.n)
        self.q_f = q.copy()
        self.z = self.kp * q / self.ki

    def get_state(self) -> dict[str, list[float]]:
        """The internal state as a JSON-serialisable dict ``{"q_f": [...], "z": [...]}`` (copies)."""
        return {"q_f": [float(v) for v in self.q_f], "z": [float(v) for v in self.z]}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state from :meth:`get_state` (bitwise exact; validated)."""
        if not isinstance(state, dict):
            raise ControllerError(f"PID state must be a dict with keys 'q_f', 'z', got {type(state).__name__}")
        missing = {"q_f", "z"} - set(state)
        if missing:
            raise ControllerError(f"PID state lacks {sorted(missing)}; expected keys 'q_f', 'z'")
        q_f = _float_list("q_f", state["q_f"], self.n)
        z = _float_list("z", state["z"], self.n)
        self.q_f = np.array(q_f, dtype=np.float64)
        self.z = np.array(z, dtype=np.float64)

    # -- law -------------------------------------------------------------------------------
    def output(self, q: Any, q_ref: Any = None) -> np.ndarray:
        """Outer-loop command ``u`` at the current instant (pure: no state change).

        Parameters
        ----------
        q : array_like, shape (n,)
            Measured joint position at this instant, rad (direct feedthrough via ``qd_f``).
        q_ref : array_like, shape (n,), optional
            Set point, rad; validated only (u at t_k does not depend on q_ref_k).

        Returns
        -------
        u : ndarray, shape (n,)
            Acceleration command, rad/s² (eq 13).
        """
        q = check_finite("q", q, self.n)
        if q_ref is not None:
            check_finite("q_ref", q_ref, self.n)
        return self._output(q)

    def _output(self, q: np.ndarray) -> np.ndarray:
        qd_f = (q - self.q_f) / self.Tf
        return -self.kp * self.q_f - self.kd * qd_f + self.ki * self.z

    def increments(self, q: np.ndarray, q_ref: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact state after a step h (s) with q, q_ref (shape (n,), rad) held: ``(q_f_new, dz)``.

        ``dz`` (rad·s) is the exact increment of the integral; the caller decides (anti-windup)
        whether to apply it. Inputs are assumed validated.
        """
        x = h / self.Tf
        a = math.exp(-x)
        one_minus_a = -math.expm1(-x)  # 1 - exp(-h/Tf) without cancellation
        dev = self.q_f - q
        q_f_new = q + a * dev
        dz = h * (q_ref - q) - self.Tf * one_minus_a * dev
        return q_f_new, dz

    def advance(self, q: Any, q_ref: Any, h: float, hold_integral: Any = None) -> None:
        """Advance the state from ``t_k`` to ``t_k + h`` with q and q_ref held (zero-order hold).

        Parameters
        ----------
        q, q_ref : array_like, shape (n,)
            Measured position and set point at ``t_k``, rad.
        h : float
            Step, s (≥ 0; may differ from step to step; 0 is a no-op).
        hold_integral : array_like of bool, shape (n,), optional
            Joints whose integral is *not* advanced this step (anti-windup); the filter is always
            advanced.
        """
        q = check_finite("q", q, self.n)
        q_ref = check_finite("q_ref", q_ref, self.n)
        h = check_step(h)
        q_f_new, dz = self.increments(q, q_ref, h)
        if hold_integral is not None:
            hold = np.asarray(hold_integral, dtype=bool)
            if hold.shape != (self.n,):
                raise DimensionError(f"wrong argument size for hold_integral: expected ({self.n},), got {hold.shape}")
            dz = np.where(hold, 0.0, dz)
        self.q_f = q_f_new
        self.z = self.z + dz
