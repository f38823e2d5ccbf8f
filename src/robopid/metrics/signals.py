"""What the metrics share: their error, the signal checks, crossings and integrals of samples.

Pure numpy; the definitions that use them are in :mod:`robopid.metrics` (package docstring).
"""

from __future__ import annotations

import math

import numpy as np

from robopid.errors import RobopidError

__all__ = ["MetricsError", "check_signal", "first_crossing", "last_entry", "trapezoid"]


class MetricsError(RobopidError, ValueError):
    """Signals that the metrics cannot be computed from (wrong shape, non-monotone time, ...)."""


def check_signal(t, y, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` as float64 arrays, shape (N,), N >= 2, t finite and strictly increasing (s)."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise MetricsError(f"time must be a 1-D array with at least 2 samples, got shape {t.shape}")
    if y.shape != t.shape:
        raise MetricsError(f"wrong size of {name}: expected {t.shape} like time, got {y.shape}")
    if not np.all(np.isfinite(t)):
        raise MetricsError("time contains non-finite values")
    if np.any(np.diff(t) <= 0.0):
        k = int(np.argmax(np.diff(t) <= 0.0))
        raise MetricsError(
            f"time must be strictly increasing: t[{k}] = {t[k]:.16g} >= t[{k + 1}] = {t[k + 1]:.16g}"
        )
    return t, y


def first_crossing(t: np.ndarray, x: np.ndarray, level: float) -> float:
    """First time x(t) >= level, linearly interpolated; inf if never."""
    above = np.nonzero(x >= level)[0]
    if above.size == 0:
        return math.inf
    k = int(above[0])
    if k == 0:
        return float(t[0])
    x0, x1 = x[k - 1], x[k]
    return float(t[k - 1] + (level - x0) * (t[k] - t[k - 1]) / (x1 - x0))


def last_entry(t: np.ndarray, a: np.ndarray, band: float) -> float:
    """Time a(t) = |error| enters [0, band] for the last time (interpolated).

    Returns t[0] if a never exceeds band, inf if a[-1] > band.
    """
    outside = np.nonzero(a > band)[0]
    if outside.size == 0:
        return float(t[0])
    k = int(outside[-1])
    if k == t.size - 1:
        return math.inf
    a0, a1 = a[k], a[k + 1]
    return float(t[k] + (a0 - band) * (t[k + 1] - t[k]) / (a0 - a1))


def trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    """``∫ y dt`` over the samples by the trapezoid rule (unit of y · s)."""
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))
