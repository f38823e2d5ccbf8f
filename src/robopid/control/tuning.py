"""λ-tuning of the PID controller for the double integrator (paper, Section III.B).

The feedback-linearised joint is the plant ``G(s) = 1/s²`` (eq 14); the controller is the
parallel PID in series with a first-order noise filter (eq 15)::

    C(s) = (kd s² + kp s + ki) / (s (Tf s + 1))

and the λ-tuning rule (eq 25) is::

    kd = 3 / (2 λ),   kp = 1 / λ²,   ki = 1 / (4 λ³),   Tf = λ / 4

which places all four closed-loop poles at ``s = -1/λ``:
``Tf s⁴ + s³ + kd s² + kp s + ki = Tf (s + 1/λ)⁴``.

This module also fixes the *discrete* controller law that the controller FMU implements
(:func:`discrete_controller_ss`, :func:`discrete_controller_tf`), so that the sampled-loop
analysis in :mod:`robopid.control.analysis` and the FMU describe the same controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robopid.errors import TuningError

__all__ = [
    "PIDGains",
    "lambda_tuning",
    "DiscreteController",
    "discrete_controller_ss",
    "discrete_controller_tf",
]


@dataclass(frozen=True)
class PIDGains:
    """Gains of the filtered PID controller of eq 15.

    Attributes
    ----------
    kp : float
        Proportional gain, 1/s² (acceleration per unit position error).
    ki : float
        Integral gain, 1/s³.
    kd : float
        Derivative gain, 1/s.
    Tf : float
        Time constant of the first-order measurement filter, s.
    lam : float
        The closed-loop time constant λ the gains were tuned for, s
        (``nan`` for gains that were not produced by :func:`lambda_tuning`).
    """

    kp: float
    ki: float
    kd: float
    Tf: float
    lam: float = float("nan")

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "Tf"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)):
                raise TuningError(f"PIDGains.{name} must be a finite number, got {value!r}")
        if self.Tf <= 0.0:
            raise TuningError(f"PIDGains.Tf must be positive (s), got {self.Tf!r}")

    @property
    def noise_gain(self) -> float:
        """High-frequency controller gain ``kd / Tf`` (1/s², eq 26's approximation of Mn)."""
        return self.kd / self.Tf

    def as_dict(self) -> dict[str, float]:
        """The gains as a plain dict ``{"kp", "ki", "kd", "Tf", "lambda"}``."""
        return {"kp": self.kp, "ki": self.ki, "kd": self.kd, "Tf": self.Tf, "lambda": self.lam}


def _check_lambda(lam) -> float:
    try:
        value = float(lam)
    except (TypeError, ValueError):
        raise TuningError(f"λ (lam) must be a positive finite number of seconds, got {lam!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise TuningError(f"λ (lam) must be a positive finite number of seconds, got {lam!r}")
    return value


def lambda_tuning(lam: float) -> PIDGains:
    """PID gains of eq 25 for the closed-loop time constant λ.

    Parameters
    ----------
    lam : float
        Closed-loop time constant λ, s; must be positive and finite.

    Returns
    -------
    PIDGains
        ``kd = 3/(2λ)`` (1/s), ``kp = 1/λ²`` (1/s²), ``ki = 1/(4λ³)`` (1/s³), ``Tf = λ/4`` (s).
        With ``G = 1/s²`` the closed-loop characteristic polynomial is ``Tf (s + 1/λ)⁴``.

    Raises
    ------
    TuningError
        If λ is not a positive finite number.

    Examples
    --------
    >>> g = lambda_tuning(0.5)
    >>> (g.kp, g.ki, g.kd, g.Tf)
    (4.0, 2.0, 3.0, 0.125)
    """
    lam = _check_lambda(lam)
    return PIDGains(kp=1.0 / lam**2, ki=1.0 / (4.0 * lam**3), kd=3.0 / (2.0 * lam), Tf=lam / 4.0, lam=lam)


def _check_step(step_size_s) -> float:
    try:
        h = float(step_size_s)
    except (TypeError, ValueError):
        raise TuningError(f"step_size_s must be a positive finite number of seconds, got {step_size_s!r}") from None
    if not math.isfinite(h) or h <= 0.0:
        raise TuningError(f"step_size_s must be a positive finite number of seconds, got {step_size_s!r}")
    return h


def _one_minus_exp(x: float) -> float:
    """``1 - exp(-x)`` without cancellation."""
    return -math.expm1(-x)


def _x_minus_one_minus_exp(x: float) -> float:
    """``x - (1 - exp(-x))`` without cancellation for small x (= x²/2 - x³/6 + ...)."""
    if x < 1e-2:
        # alternating series; 9 terms give full double precision for x < 1e-2
        term, total = x * x / 2.0, 0.0
        for k in range(3, 12):
            total += term
            term *= -x / k
        return total
    return x + math.expm1(-x)


@dataclass(frozen=True)
class DiscreteController:
    """State-space form of the sampled PID law (see :func:`discrete_controller_ss`).

    State ``x = [q_f, z]`` (filtered position, rad; integral of ``q_ref - q_f``, rad·s),
    input ``[q_ref, q]`` (rad), output ``u`` (rad/s²)::

        x[k+1] = A x[k] + B [q_ref[k], q[k]]
        u[k]   = Cu x[k] + Du [q_ref[k], q[k]]

    Attributes
    ----------
    A : ndarray, shape (2, 2)
    B : ndarray, shape (2, 2)
    Cu : ndarray, shape (2,)
    Du : ndarray, shape (2,)
    step_size_s : float
        Sample period h, s.
    """

    A: np.ndarray
    B: np.ndarray
    Cu: np.ndarray
    Du: np.ndarray
    step_size_s: float

    def initial_state(self, q0: float) -> np.ndarray:
        """Equilibrium state at rest on ``q0`` (rad), shape (2,).

        ``q_f = q0`` and the integral ``z = kp q0 / ki`` so that ``u = 0`` while
        ``q = q_ref = q0``; a set-point step from ``q0`` to ``q1`` then gives
        ``q0 + (q1 - q0) * reference_step_response(λ, t)`` on the nominal loop.
        """
        q0 = float(q0)
        z0 = -(self.Cu[0] + self.Du[1]) * q0 / self.Cu[1] if self.Cu[1] != 0.0 else 0.0
        return np.array([q0, z0])

    def output(self, x: np.ndarray, q_ref: float, q: float) -> float:
        """Control output ``u[k]`` (rad/s²) from state ``x`` (shape (2,)) and the sampled inputs."""
        return float(self.Cu @ x + self.Du[0] * q_ref + self.Du[1] * q)

    def update(self, x: np.ndarray, q_ref: float, q: float) -> np.ndarray:
        """Next state ``x[k+1]`` (shape (2,)) from ``x[k]`` and the inputs held over the step."""
        return self.A @ x + self.B @ np.array([float(q_ref), float(q)])


def discrete_controller_ss(gains: PIDGains, step_size_s: float) -> DiscreteController:
    """The PID law of eq 13/15 discretised exactly for inputs held over each step.

    This is the law the controller FMU implements. Continuous form (one joint)::

        q_f' = (q - q_f) / Tf                      first-order measurement filter
        z'   = q_ref - q_f                         integral of the error on the filtered signal
        u    = -kp q_f - kd q_f' + ki z            derivative on the filtered signal
             = (kd/Tf - kp) q_f + ki z - (kd/Tf) q

    The inputs ``q`` and ``q_ref`` are sampled at ``t_k = k h`` and held constant over
    ``[t_k, t_k + h)`` (zero-order hold); the filter and the integral are then integrated
    exactly over the step (with ``a = exp(-h/Tf)``)::

        q_f[k+1] = a q_f[k] + (1 - a) q[k]
        z[k+1]   = z[k] + h q_ref[k] - Tf (1 - a) q_f[k] - (h - Tf (1 - a)) q[k]
        u[k]     = (kd/Tf - kp) q_f[k] + ki z[k] - (kd/Tf) q[k]

    ``u[k]`` is the exact value of the continuous law at ``t_k`` (direct feedthrough from
    ``q[k]``). This is the zero-order-hold equivalent of ``C(s)`` (``c2d(C, h, 'zoh')``), so the
    feedback path is :func:`discrete_controller_tf`. The set point enters only through the
    integral, as in eq 13.

    Parameters
    ----------
    gains : PIDGains
        Continuous gains (kp 1/s², ki 1/s³, kd 1/s, Tf s).
    step_size_s : float
        Sample period h, s (> 0).

    Returns
    -------
    DiscreteController
        Matrices ``A`` (2, 2), ``B`` (2, 2), ``Cu`` (2,), ``Du`` (2,) for state ``[q_f, z]``
        and inputs ``[q_ref, q]``.
    """
    h = _check_step(step_size_s)
    Tf = gains.Tf
    x = h / Tf
    a = math.exp(-x)
    b = _one_minus_exp(x)  # 1 - a
    g = Tf * _x_minus_one_minus_exp(x)  # h - Tf (1 - a)
    A = np.array([[a, 0.0], [-Tf * b, 1.0]])
    B = np.array([[0.0, b], [h, -g]])
    D = gains.kd / Tf
    Cu = np.array([D - gains.kp, gains.ki])
    Du = np.array([0.0, -D])
    for m in (A, B, Cu, Du):
        m.setflags(write=False)
    return DiscreteController(A=A, B=B, Cu=Cu, Du=Du, step_size_s=h)


def discrete_controller_tf(gains: PIDGains, step_size_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Feedback path ``C_d(z)`` of the sampled PID law: ``U(z) = -C_d(z) Q(z)`` (set point 0).

    ``C_d`` is the zero-order-hold equivalent of ``C(s)`` of eq 15 for the law documented in
    :func:`discrete_controller_ss`. With ``a = exp(-h/Tf)``, ``b = 1 - a``, ``g = h - Tf b``,
    ``D = kd/Tf`` and ``c = D - kp``::

        C_d(z) = [D (z - a)(z - 1) - c b (z - 1) + ki Tf b² + ki g (z - a)] / ((z - a)(z - 1))

    Parameters
    ----------
    gains : PIDGains
        Continuous gains.
    step_size_s : float
        Sample period h, s (> 0).

    Returns
    -------
    num, den : ndarray, shape (3,)
        Coefficients in descending powers of z (``den = [1, -(1 + a), a]``).

    Notes
    -----
    For ``h ≪ Tf`` the numerator coefficients nearly cancel (``num.sum() = ki h (1 - a)`` while
    each is of order ``kd/Tf``); to evaluate ``C_d`` near ``z = 1`` accurately, write it in
    ``w = z - 1``: ``N(1 + w) = D w² + (b kp + ki g) w + ki b h`` (as
    :class:`robopid.control.analysis.LoopFunctions` does).
    """
    h = _check_step(step_size_s)
    Tf = gains.Tf
    x = h / Tf
    a = math.exp(-x)
    b = _one_minus_exp(x)
    g = Tf * _x_minus_one_minus_exp(x)
    D = gains.kd / Tf
    c = D - gains.kp
    ki = gains.ki
    num = np.array(
        [
            D,
            -D * (1.0 + a) - c * b + ki * g,
            D * a + c * b + ki * Tf * b * b - ki * g * a,
        ]
    )
    den = np.array([1.0, -(1.0 + a), a])
    return num, den
