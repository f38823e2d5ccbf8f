"""Robustness analysis of the λ-tuned PID loop: Ms (eq 27), Mn (eq 26), closed-loop responses.

The loop is one feedback-linearised joint, ``G(s) = 1/s²`` (eq 14), with the controller
``C(s) = (kd s² + kp s + ki) / (s (Tf s + 1))`` (eq 15). Two versions of the loop are analysed:

* the *ideal* (continuous) loop, ``step_size_s = 0``;
* the *sampled* loop, ``step_size_s = h > 0``: the plant preceded by a zero-order hold and
  sampled at h, ``G(z) = h² (z + 1) / (2 (z - 1)²)``, with the controller law the controller
  FMU implements (:func:`robopid.control.tuning.discrete_controller_tf`) and an optional
  extra delay of ``delay_steps`` whole steps in the loop (a master that feeds the plant the
  controller output of the previous step).

With the gains of eq 25 the loop transfer ``L(s) = C(s) G(s)`` is a function of ``λ s`` alone,
so the ideal-loop Ms is the same for every λ (≈ 1.431), while ``Mn = kd / Tf = 6 / λ²``.
The sampled-loop Ms depends on ``h / λ`` only and grows with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.special import gammainc

from robopid.control.tuning import (
    PIDGains,
    _check_lambda,
    _x_minus_one_minus_exp,
    lambda_tuning,
)
from robopid.errors import TuningError

__all__ = [
    "LoopFunctions",
    "loop_functions",
    "closed_loop_poles",
    "is_closed_loop_stable",
    "Peak",
    "sensitivity_peak",
    "max_sensitivity",
    "noise_sensitivity",
    "reference_transfer_function",
    "load_disturbance_transfer_function",
    "reference_step_response",
    "load_disturbance_step_response",
    "SpecificationError",
    "LambdaChoice",
    "choose_lambda",
]


class SpecificationError(TuningError):
    """A tuning specification that no λ can meet; ``parameter`` names the offending argument."""

    def __init__(self, parameter: str, message: str):
        super().__init__(message)
        self.parameter = parameter


# ----------------------------------------------------------------------------- validation


def _check_step_or_zero(step_size_s) -> float:
    try:
        h = float(step_size_s)
    except (TypeError, ValueError):
        raise TuningError(f"step_size_s must be a finite number of seconds >= 0, got {step_size_s!r}") from None
    if not math.isfinite(h) or h < 0.0:
        raise TuningError(f"step_size_s must be a finite number of seconds >= 0, got {step_size_s!r}")
    return h


def _check_delay(delay_steps, h: float) -> int:
    if isinstance(delay_steps, bool) or not isinstance(delay_steps, (int, np.integer)) or delay_steps < 0:
        raise TuningError(f"delay_steps must be an integer >= 0, got {delay_steps!r}")
    if delay_steps > 0 and h == 0.0:
        raise TuningError(
            f"delay_steps={delay_steps} needs a sampled loop: step_size_s must be > 0, got {h!r}"
        )
    return int(delay_steps)


def _check_gains(gains) -> PIDGains:
    if not isinstance(gains, PIDGains):
        raise TuningError(f"gains must be a PIDGains (e.g. lambda_tuning(lam)), got {type(gains).__name__}")
    return gains


# ----------------------------------------------------------------------------- loop functions


@dataclass(frozen=True)
class LoopFunctions:
    """Transfer functions of the loop of Fig. 3, as callables of complex ``s`` (or ``z``).

    For ``step_size_s == 0`` every method takes the Laplace variable ``s`` (complex array, any
    shape); for ``step_size_s = h > 0`` it takes the z-transform variable ``z``. Use
    :meth:`point` to map angular frequencies ω (rad/s) to ``s = iω`` or ``z = exp(iωh)``, or
    :meth:`frequency_response` to evaluate directly at frequencies (more accurate near ω = 0
    for the sampled loop). Outputs have the shape of the input.

    Sign conventions: negative feedback ``u = -C q`` (plus the set point through the integral),
    the load disturbance ``d`` (rad/s²) adds to the plant input after any loop delay, the
    measurement noise ``n`` (rad) adds to ``q`` at the controller input.

    Attributes
    ----------
    gains : PIDGains
    step_size_s : float
        0 for the ideal loop, else the sample period h, s.
    delay_steps : int
        Extra loop delay in whole steps (sampled loop only).
    """

    gains: PIDGains
    step_size_s: float = 0.0
    delay_steps: int = 0

    def __post_init__(self) -> None:
        _check_gains(self.gains)
        h = _check_step_or_zero(self.step_size_s)
        object.__setattr__(self, "step_size_s", h)
        object.__setattr__(self, "delay_steps", _check_delay(self.delay_steps, h))

    # -- internal: numerator/denominator factors with L = Q / P -------------------------------
    def _sampled_coefficients(self):
        # numerator N(z) of discrete_controller_tf written in w = z - 1 (no cancellation for h ≪ Tf):
        # N(1 + w) = D w² + (b kp + ki g) w + ki b h,  b = 1 - exp(-h/Tf),  g = h - Tf b
        g = self.gains
        h = self.step_size_s
        b = -math.expm1(-h / g.Tf)
        gg = g.Tf * _x_minus_one_minus_exp(h / g.Tf)
        return h, b, (g.kd / g.Tf, b * g.kp + g.ki * gg, g.ki * b * h)

    def _pq_continuous(self, s):
        g = self.gains
        P = s**3 * (g.Tf * s + 1.0)
        Q = (g.kd * s + g.kp) * s + g.ki
        return P, Q

    def _pq_sampled(self, w):
        h, b, (n2, n1, n0) = self._sampled_coefficients()
        N = (n2 * w + n1) * w + n0
        P = 2.0 * (w + b) * w**3 * (1.0 + w) ** self.delay_steps
        Q = h * h * (w + 2.0) * N
        return P, Q, N, b

    def _evaluate(self, name: str, x, is_w: bool):
        x = np.asarray(x, dtype=complex)
        if self.step_size_s == 0.0:
            s = x
            P, Q = self._pq_continuous(s)
            g = self.gains
            values = {
                "plant": lambda: 1.0 / s**2,
                "controller": lambda: Q / (s * (g.Tf * s + 1.0)),
                "loop": lambda: Q / P,
                "sensitivity": lambda: P / (P + Q),
                "complementary_sensitivity": lambda: Q / (P + Q),
                "load_disturbance": lambda: s * (g.Tf * s + 1.0) / (P + Q),
                "noise": lambda: -(s**2) * Q / (P + Q),
            }
        else:
            w = x if is_w else x - 1.0
            h = self.step_size_s
            P, Q, N, b = self._pq_sampled(w)
            d = self.delay_steps
            values = {
                "plant": lambda: h * h * (w + 2.0) / (2.0 * w**2),
                "controller": lambda: N / ((w + b) * w),
                "loop": lambda: Q / P,
                "sensitivity": lambda: P / (P + Q),
                "complementary_sensitivity": lambda: Q / (P + Q),
                "load_disturbance": lambda: h * h * (w + 2.0) * (w + b) * w * (1.0 + w) ** d / (P + Q),
                "noise": lambda: -2.0 * N * w**2 * (1.0 + w) ** d / (P + Q),
            }
        if name not in values:
            raise TuningError(f"unknown loop function {name!r}: expected one of {sorted(values)}")
        return values[name]()

    # -- public callables ----------------------------------------------------------------------
    def plant(self, x):
        """``G``: 1/s², or the ZOH-sampled ``h² (z + 1) / (2 (z - 1)²)``."""
        return self._evaluate("plant", x, False)

    def controller(self, x):
        """``C`` of eq 15, or its sampled law ``C_d(z)`` (delay not included)."""
        return self._evaluate("controller", x, False)

    def loop(self, x):
        """Loop transfer ``L = C G`` (times ``z^-delay_steps`` for the sampled loop)."""
        return self._evaluate("loop", x, False)

    def sensitivity(self, x):
        """Sensitivity ``S = 1 / (1 + L)``."""
        return self._evaluate("sensitivity", x, False)

    def complementary_sensitivity(self, x):
        """Complementary sensitivity ``T = L / (1 + L)``."""
        return self._evaluate("complementary_sensitivity", x, False)

    def load_disturbance(self, x):
        """Load-disturbance response ``G_d = G / (1 + L)`` (eq 16), q (rad) per d (rad/s²)."""
        return self._evaluate("load_disturbance", x, False)

    def noise(self, x):
        """Measurement noise to control output, ``-C / (1 + L)`` (eq 26), u (rad/s²) per n (rad)."""
        return self._evaluate("noise", x, False)

    def point(self, omega):
        """``s = iω`` (ideal loop) or ``z = exp(iωh)`` (sampled loop) for ω in rad/s."""
        omega = np.asarray(omega, dtype=float)
        if self.step_size_s == 0.0:
            return 1j * omega
        return np.exp(1j * omega * self.step_size_s)

    def frequency_response(self, name: str, omega):
        """Evaluate the loop function ``name`` (a method name above) at frequencies ω (rad/s).

        For the sampled loop ``z - 1 = 2i sin(ωh/2) exp(iωh/2)`` is formed without
        cancellation, so values near ω = 0 keep full relative accuracy.
        """
        omega = np.asarray(omega, dtype=float)
        if self.step_size_s == 0.0:
            return self._evaluate(name, 1j * omega, False)
        theta = omega * self.step_size_s
        w = 2j * np.sin(theta / 2.0) * np.exp(0.5j * theta)
        return self._evaluate(name, w, True)

    @property
    def nyquist_frequency(self) -> float:
        """π / h (rad/s) for the sampled loop, ``inf`` for the ideal loop."""
        return math.inf if self.step_size_s == 0.0 else math.pi / self.step_size_s


def loop_functions(gains: PIDGains, step_size_s: float = 0.0, delay_steps: int = 0) -> LoopFunctions:
    """The loop's transfer functions (L, S, T, G_d, noise) for the ideal or sampled loop.

    Parameters
    ----------
    gains : PIDGains
        Controller gains (e.g. ``lambda_tuning(lam)``).
    step_size_s : float, optional
        0 (default) for the continuous loop, else the sample period h, s.
    delay_steps : int, optional
        Extra loop delay in whole steps; needs ``step_size_s > 0``.

    Returns
    -------
    LoopFunctions
        Callables of complex ``s`` (ideal) or ``z`` (sampled); see :class:`LoopFunctions`.

    Examples
    --------
    >>> lf = loop_functions(lambda_tuning(0.5))
    >>> round(float(abs(lf.sensitivity(2j / 0.5))), 4)  # the peak, at ω = 2/λ
    1.4311
    """
    return LoopFunctions(gains=gains, step_size_s=step_size_s, delay_steps=delay_steps)


def _characteristic_polynomial(lf: LoopFunctions) -> np.ndarray:
    """``P + Q`` in descending powers of s (ideal) or of ``w = z - 1`` (sampled)."""
    g = lf.gains
    if lf.step_size_s == 0.0:
        return np.array([g.Tf, 1.0, g.kd, g.kp, g.ki])
    h, b, (n2, n1, n0) = lf._sampled_coefficients()
    delay = np.array([1.0])
    for _ in range(lf.delay_steps):
        delay = np.polymul(delay, [1.0, 1.0])  # (1 + w)^d
    P = 2.0 * np.polymul([1.0, b, 0.0, 0.0, 0.0], delay)  # 2 (w + b) w³ (1 + w)^d
    Q = h * h * np.polymul([1.0, 2.0], [n2, n1, n0])
    return np.polyadd(P, Q)


def closed_loop_poles(gains: PIDGains, step_size_s: float = 0.0, delay_steps: int = 0) -> np.ndarray:
    """Closed-loop poles: roots in s (ideal loop, 1/s) or in z (sampled loop).

    The sampled loop's characteristic polynomial is formed and solved in ``w = z - 1``: the
    four poles cluster near ``z = 1`` when ``h ≪ λ`` and are well resolved only there.
    (A fourfold pole is resolved to about ``eps**(1/4)`` relative, ~1e-4, by any root finder.)

    Parameters
    ----------
    gains : PIDGains
        Controller gains.
    step_size_s : float, optional
        0: ideal loop; h > 0: loop sampled at h, s.
    delay_steps : int, optional
        Extra loop delay in whole steps (sampled loop).

    Returns
    -------
    ndarray of complex, shape (4,) or (4 + delay_steps,)
    """
    lf = loop_functions(gains, step_size_s, delay_steps)
    roots = np.roots(_characteristic_polynomial(lf))
    return roots if lf.step_size_s == 0.0 else 1.0 + roots


def is_closed_loop_stable(gains: PIDGains, step_size_s: float = 0.0, delay_steps: int = 0) -> bool:
    """True when every closed-loop pole is in the open left half plane (or open unit disc).

    Parameters
    ----------
    gains : PIDGains
        Controller gains.
    step_size_s : float, optional
        0: ideal loop; h > 0: loop sampled at h, s.
    delay_steps : int, optional
        Extra loop delay in whole steps (sampled loop).

    Returns
    -------
    bool
    """
    lf = loop_functions(gains, step_size_s, delay_steps)
    roots = np.roots(_characteristic_polynomial(lf))
    if lf.step_size_s == 0.0:
        return bool(np.all(roots.real < 0.0))
    # |1 + w| < 1  <=>  2 Re w + |w|² < 0, evaluated without forming 1 + w
    return bool(np.all(2.0 * roots.real + np.abs(roots) ** 2 < 0.0))


# ----------------------------------------------------------------------------- peak search


@dataclass(frozen=True)
class Peak:
    """Supremum of a loop function's magnitude over frequency.

    Attributes
    ----------
    value : float
        The supremum (``inf`` for an unstable closed loop).
    omega : float
        Frequency of the peak, rad/s (``inf`` if the supremum is the limit ω → ∞).
    """

    value: float
    omega: float


def _frequency_scale(lf: LoopFunctions) -> tuple[float, float]:
    """Smallest and largest characteristic frequency (rad/s) of the continuous loop."""
    g = lf.gains
    freqs = [1.0 / g.Tf]
    for coeffs in ([g.Tf, 1.0, g.kd, g.kp, g.ki], [g.kd, g.kp, g.ki]):
        r = np.abs(np.roots(np.trim_zeros(np.asarray(coeffs, dtype=float), "f")))
        freqs.extend(r[r > 0.0].tolist())
    return min(freqs), max(freqs)


def _peak(lf: LoopFunctions, name: str, limit_at_infinity: float | None) -> Peak:
    """Supremum of ``|name(iω)|`` over ω in (0, ∞) or ω in (0, π/h]: grid, then Brent refinement."""
    w_lo, w_hi = _frequency_scale(lf)
    h = lf.step_size_s
    if h == 0.0:
        grid = np.logspace(math.log10(w_lo) - 3.0, math.log10(w_hi) + 3.0, 3001)
        upper = grid[-1]
    else:
        upper = math.pi / h
        lo = max(min(w_lo * 1e-3, upper * 1e-6), upper * 1e-12)
        grid = np.union1d(np.geomspace(lo, upper, 3001), np.linspace(upper / 3001.0, upper, 1001))

    def mag(omega):
        return np.abs(lf.frequency_response(name, omega))

    values = mag(grid)
    if not np.all(np.isfinite(values)):
        return Peak(math.inf, math.nan)
    best = Peak(float(values.max()), float(grid[values.argmax()]))
    interior = np.flatnonzero((values[1:-1] >= values[:-2]) & (values[1:-1] >= values[2:])) + 1
    candidates = sorted(interior, key=lambda i: -values[i])[:4]
    if values[-1] >= values[-2]:
        candidates.append(len(grid) - 1)
    for i in candidates:
        a_, b_ = math.log(grid[max(i - 1, 0)]), math.log(grid[min(i + 1, len(grid) - 1)])
        res = minimize_scalar(
            lambda x: -float(mag(math.exp(x))),
            bounds=(a_, b_),
            method="bounded",
            options={"xatol": 1e-11, "maxiter": 500},
        )
        for x in (res.x, a_, b_):
            v = float(mag(math.exp(x)))
            if v > best.value:
                best = Peak(v, math.exp(x))
    if limit_at_infinity is not None and limit_at_infinity >= best.value:
        best = Peak(float(limit_at_infinity), math.inf)
    return best


def sensitivity_peak(gains: PIDGains, step_size_s: float = 0.0, delay_steps: int = 0) -> Peak:
    """Ms and the frequency where it occurs (see :func:`max_sensitivity`).

    Parameters
    ----------
    gains : PIDGains
        Controller gains.
    step_size_s : float, optional
        0: ideal loop; h > 0: loop sampled at h, s.
    delay_steps : int, optional
        Extra loop delay in whole steps (sampled loop).

    Returns
    -------
    Peak
        ``value`` (Ms, ``inf`` if unstable) and ``omega`` (rad/s).
    """
    lf = loop_functions(gains, step_size_s, delay_steps)
    if not is_closed_loop_stable(gains, lf.step_size_s, lf.delay_steps):
        return Peak(math.inf, math.nan)
    return _peak(lf, "sensitivity", 1.0 if lf.step_size_s == 0.0 else None)


def max_sensitivity(gains: PIDGains, step_size_s: float = 0.0, delay_steps: int = 0) -> float:
    """Maximum sensitivity Ms (eq 27) of the ideal or the sampled loop.

    ``Ms = max_ω |1 / (1 + L(iω))|`` over ω > 0 for the ideal loop (``step_size_s = 0``), and
    ``max |1 / (1 + L(exp(iωh)))|`` over ω in (0, π/h] for the sampled loop (ZOH plant
    ``h² (z + 1) / (2 (z - 1)²)``, controller :func:`~robopid.control.tuning.discrete_controller_tf`,
    times ``z^-delay_steps``). The maximum is found on a 3000-point log grid (plus a linear one
    up to Nyquist for h > 0) and refined at the largest local maxima by bounded Brent search
    to ``1e-11`` in log ω; the peak value is then accurate to about machine precision.

    Parameters
    ----------
    gains : PIDGains
        Controller gains.
    step_size_s : float, optional
        0 (default): ideal loop; h > 0: loop sampled at h, s.
    delay_steps : int, optional
        Extra delay of whole steps in the sampled loop (a master feeding the plant the
        previous step's torque uses 1).

    Returns
    -------
    float
        Ms >= 1; ``inf`` if the closed loop is unstable. With the gains of eq 25 the ideal-loop
        value is the same for every λ (≈ 1.4311, at ω ≈ 2/λ).

    Examples
    --------
    >>> round(max_sensitivity(lambda_tuning(0.5)), 4)
    1.4311
    """
    return sensitivity_peak(gains, step_size_s, delay_steps).value


def noise_sensitivity(
    gains: PIDGains, step_size_s: float = 0.0, evaluated: bool = False, delay_steps: int = 0
) -> float:
    """Sensitivity of the control output to measurement noise, Mn (eq 26).

    Parameters
    ----------
    gains : PIDGains
        Controller gains.
    step_size_s : float, optional
        Sample period h, s; used only with ``evaluated=True`` (0: ideal loop).
    evaluated : bool, optional
        False (default): the high-frequency limit of eq 26, ``kd / Tf`` (1/s²); exact for the
        ideal loop, where ``|C / (1 + C G)|`` grows monotonically to it; ``6/λ²`` for eq 25.
        True: the supremum over frequency of ``|C / (1 + L)|`` (ideal loop: ω > 0 including the
        limit ω → ∞; sampled loop: ω up to π/h with the sampled controller and plant).
    delay_steps : int, optional
        Extra loop delay in steps (sampled loop, ``evaluated=True`` only).

    Returns
    -------
    float
        Mn in (rad/s²)/rad; ``inf`` for an unstable loop when ``evaluated=True``.

    Examples
    --------
    >>> noise_sensitivity(lambda_tuning(0.5))
    24.0
    """
    gains = _check_gains(gains)
    lf = loop_functions(gains, step_size_s, delay_steps)
    if not evaluated:
        return gains.kd / gains.Tf
    if not is_closed_loop_stable(gains, lf.step_size_s, lf.delay_steps):
        return math.inf
    return _peak(lf, "noise", gains.kd / gains.Tf if lf.step_size_s == 0.0 else None).value


# ----------------------------------------------------------------------------- time responses


def _char_den(lam: float) -> np.ndarray:
    return np.array([lam**4, 4.0 * lam**3, 6.0 * lam**2, 4.0 * lam, 1.0])  # (λs + 1)^4


def reference_transfer_function(lam: float) -> tuple[np.ndarray, np.ndarray]:
    """``q / q_ref = (λ s / 4 + 1) / (λ s + 1)⁴`` of the ideal λ-tuned loop (set point via the integral).

    Parameters
    ----------
    lam : float
        Closed-loop time constant λ, s.

    Returns
    -------
    num, den : ndarray
        Coefficients in descending powers of s, shapes (2,) and (5,).
    """
    lam = _check_lambda(lam)
    return np.array([lam / 4.0, 1.0]), _char_den(lam)


def load_disturbance_transfer_function(lam: float) -> tuple[np.ndarray, np.ndarray]:
    """``q / d = λ³ s (λ s + 4) / (λ s + 1)⁴`` (eq 16 = eq 23 with k_u = 1), d in rad/s².

    Parameters
    ----------
    lam : float
        Closed-loop time constant λ, s.

    Returns
    -------
    num, den : ndarray
        Coefficients in descending powers of s, shapes (3,) and (5,).
    """
    lam = _check_lambda(lam)
    return np.array([lam**4, 4.0 * lam**3, 0.0]), _char_den(lam)


def _normalised_time(lam, t, t_step):
    lam = _check_lambda(lam)
    t = np.asarray(t, dtype=float)
    try:
        t0 = float(t_step)
    except (TypeError, ValueError):
        raise TuningError(f"t_step must be a finite time in s, got {t_step!r}") from None
    if not math.isfinite(t0):
        raise TuningError(f"t_step must be a finite time in s, got {t_step!r}")
    if not np.all(np.isfinite(t)):
        raise TuningError("t must contain finite times in s, got a non-finite value")
    tau = np.maximum(t - t0, 0.0) / lam
    return lam, tau


def _check_amplitude(amplitude) -> float:
    try:
        value = float(amplitude)
    except (TypeError, ValueError):
        raise TuningError(f"amplitude must be a finite number, got {amplitude!r}") from None
    if not math.isfinite(value):
        raise TuningError(f"amplitude must be a finite number, got {amplitude!r}")
    return value


def reference_step_response(
    lam: float, t, *, amplitude: float = 1.0, t_step: float = 0.0, derivative: bool = False
) -> np.ndarray:
    """Closed-form response of the ideal λ-tuned loop to a set-point step.

    With the set point entering only through the integral (eq 13) the closed loop is
    ``q / q_ref = (λs/4 + 1) / (λs + 1)⁴``; partial fractions of the fourfold pole give, with
    ``τ = (t - t_step) / λ``::

        q(t)  = A [1 - e^-τ (1 + τ + τ²/2 + τ³/8)] = A [P(4, τ) + τ³ e^-τ / 24]
        qd(t) = A e^-τ τ² (1 + τ) / (8 λ)

    (``P`` the regularised lower incomplete gamma function, used to avoid cancellation at
    small τ). The response is monotone (no overshoot) and starts as ``A τ³/24``.
    From a rest state ``q0`` (controller at equilibrium) to ``q1`` use ``A = q1 - q0`` and add q0.

    Parameters
    ----------
    lam : float
        Closed-loop time constant λ, s.
    t : array_like
        Times, s, any shape.
    amplitude : float, optional
        Step height A, rad.
    t_step : float, optional
        Time of the step, s; the response is 0 before it.
    derivative : bool, optional
        Return the velocity qd (rad/s) instead of q (rad).

    Returns
    -------
    ndarray
        Same shape as ``t``.
    """
    lam, tau = _normalised_time(lam, t, t_step)
    amplitude = _check_amplitude(amplitude)
    if derivative:
        return amplitude * np.exp(-tau) * tau**2 * (1.0 + tau) / (8.0 * lam)
    return amplitude * (gammainc(4.0, tau) + tau**3 * np.exp(-tau) / 24.0)


def load_disturbance_step_response(
    lam: float, t, *, amplitude: float = 1.0, t_step: float = 0.0, derivative: bool = False
) -> np.ndarray:
    """Closed-form response of the ideal λ-tuned loop to a step of acceleration disturbance.

    A step ``d = A`` (rad/s²) at the input of ``1/s²`` gives ``q = λ³ (λs + 4) / (λs + 1)⁴ · A``
    (``G_d / s``, eq 16/23); with ``τ = (t - t_step) / λ``::

        q(t)  = A λ² e^-τ τ² (1 + τ) / 2
        qd(t) = A λ e^-τ τ (2 + 2τ - τ²) / 2

    The deviation peaks at ``τ = 1 + √3`` with ``q ≈ 0.906527 A λ²`` and returns to 0
    (integral action).

    Parameters
    ----------
    lam : float
        Closed-loop time constant λ, s.
    t : array_like
        Times, s, any shape.
    amplitude : float, optional
        Disturbance step A, rad/s² (for the robot: torque step divided by the joint's inertia).
    t_step : float, optional
        Time of the step, s; the response is 0 before it.
    derivative : bool, optional
        Return the velocity qd (rad/s) instead of q (rad).

    Returns
    -------
    ndarray
        Same shape as ``t``.
    """
    lam, tau = _normalised_time(lam, t, t_step)
    amplitude = _check_amplitude(amplitude)
    if derivative:
        return amplitude * lam * np.exp(-tau) * tau * (2.0 + 2.0 * tau - tau**2) / 2.0
    return amplitude * lam**2 * np.exp(-tau) * tau**2 * (1.0 + tau) / 2.0


# ----------------------------------------------------------------------------- inverse problem


@dataclass(frozen=True)
class LambdaChoice:
    """Result of :func:`choose_lambda`.

    Attributes
    ----------
    lam : float
        The chosen λ, s.
    gains : PIDGains
        ``lambda_tuning(lam)``.
    Ms : float
        Maximum sensitivity at ``lam`` (of the sampled loop when ``step_size_s > 0``).
    Mn : float
        Noise sensitivity ``kd / Tf`` at ``lam``.
    active_constraint : str
        ``"max_ms"`` or ``"max_mn"``: the constraint that sets λ (tight within ~1e-9).
    step_size_s : float
    delay_steps : int
    """

    lam: float
    gains: PIDGains
    Ms: float
    Mn: float
    active_constraint: str
    step_size_s: float
    delay_steps: int


_IDEAL_MS: float | None = None


def _ideal_ms() -> float:
    global _IDEAL_MS
    if _IDEAL_MS is None:
        _IDEAL_MS = max_sensitivity(lambda_tuning(1.0))
    return _IDEAL_MS


def _check_limit(name: str, value, lower: float) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SpecificationError(name, f"{name} must be a finite number > {lower:g}, got {value!r}") from None
    if not math.isfinite(v) or v <= lower:
        raise SpecificationError(name, f"{name} must be a finite number > {lower:g}, got {value!r}")
    return v


def _smallest_lambda(metric: Callable[[float], float], limit: float, lam_start: float) -> float | None:
    """Smallest λ with ``metric(λ) <= limit`` for a metric nonincreasing in λ (bisection in log λ).

    Returns None if ``metric(λ) > limit`` even at ``λ = lam_start * 1e9``.
    """
    hi = lam_start
    for _ in range(40):
        if metric(hi) <= limit:
            break
        hi *= 2.0
    else:
        return None
    lo = hi / 2.0
    for _ in range(200):
        if metric(lo) > limit:
            break
        hi, lo = lo, lo / 2.0
    else:
        return lo  # satisfied down to a vanishing λ
    # invariant: metric(lo) > limit >= metric(hi)
    while hi - lo > 1e-12 * hi:
        mid = math.sqrt(lo * hi)
        if metric(mid) <= limit:
            hi = mid
        else:
            lo = mid
    return hi


def choose_lambda(
    max_ms: float | None = None,
    max_mn: float | None = None,
    step_size_s: float = 0.0,
    delay_steps: int = 0,
) -> LambdaChoice:
    """Smallest (fastest) λ whose loop meets ``Ms <= max_ms`` and ``Mn <= max_mn``.

    Both indices are nonincreasing in λ, so the feasible set is ``λ >= max(λ_ms, λ_mn)``:

    * ``Mn = kd/Tf = 6/λ²`` gives ``λ_mn = sqrt(6 / max_mn)`` in closed form;
    * the ideal-loop Ms does not depend on λ (≈ 1.4311): either every λ meets ``max_ms`` or
      none does;
    * the sampled-loop Ms depends on ``h/λ`` only and grows with it (the hold and any extra
      delay cost phase ∝ h/λ at the crossover ≈ 1/λ); it tends to the ideal value as
      ``λ/h → ∞``. ``λ_ms`` is found by bisection in log λ to 1e-12 relative.

    Parameters
    ----------
    max_ms : float, optional
        Upper bound on Ms (> 1).
    max_mn : float, optional
        Upper bound on Mn = kd/Tf, 1/s² (> 0).
    step_size_s : float, optional
        0: ideal loop; h > 0: Ms of the loop sampled at h, s.
    delay_steps : int, optional
        Extra loop delay in whole steps (sampled loop).

    Returns
    -------
    LambdaChoice
        λ, gains, Ms, Mn and the active constraint.

    Raises
    ------
    SpecificationError
        (a TuningError) naming the parameter: no constraint given; a bound out of range;
        ``max_ms`` below the ideal-loop Ms (infeasible for every λ); ``max_ms`` alone on the
        ideal loop (met by every λ, so no smallest λ exists).

    Examples
    --------
    >>> choice = choose_lambda(max_mn=24.0)
    >>> round(choice.lam, 12), choice.active_constraint
    (0.5, 'max_mn')
    """
    max_ms = _check_limit("max_ms", max_ms, 1.0)
    max_mn = _check_limit("max_mn", max_mn, 0.0)
    h = _check_step_or_zero(step_size_s)
    d = _check_delay(delay_steps, h)
    if max_ms is None and max_mn is None:
        raise SpecificationError("max_ms", "choose_lambda needs max_ms or max_mn (or both), got neither")

    lam_mn = math.sqrt(6.0 / max_mn) if max_mn is not None else 0.0
    lam_ms = 0.0
    if max_ms is not None:
        ideal = _ideal_ms()
        if max_ms < ideal:
            raise SpecificationError(
                "max_ms",
                f"max_ms={max_ms:g} is infeasible: Ms >= {ideal:.6f} for every λ "
                "(the ideal loop's Ms is λ-invariant and the sampled loop's is larger)",
            )
        if h == 0.0:
            if max_mn is None:
                raise SpecificationError(
                    "max_ms",
                    f"max_ms={max_ms:g} alone does not bound λ on the ideal loop: Ms = {ideal:.6f} "
                    "for every λ; give max_mn or step_size_s",
                )
        else:
            found = _smallest_lambda(lambda lam: max_sensitivity(lambda_tuning(lam), h, d), max_ms, 10.0 * h)
            if found is None:
                raise SpecificationError(
                    "max_ms",
                    f"max_ms={max_ms:g} is too close to the ideal-loop Ms {ideal:.6f}: not met even at "
                    f"λ = {10.0 * h * 2.0**39:g} s with step_size_s={h:g}",
                )
            lam_ms = found
    if lam_ms >= lam_mn:
        lam, active = lam_ms, "max_ms"
    else:
        lam, active = lam_mn, "max_mn"
    gains = lambda_tuning(lam)
    return LambdaChoice(
        lam=lam,
        gains=gains,
        Ms=max_sensitivity(gains, h, d),
        Mn=noise_sensitivity(gains),
        active_constraint=active,
        step_size_s=h,
        delay_steps=d,
    )
