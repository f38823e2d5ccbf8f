"""Load-disturbance metrics: the peak deviation and the recovery time after a disturbance at t_d.

Definitions in :mod:`robopid.metrics` (``disturbance_peak``, ``recovery_time_s``); pure numpy.
"""

from __future__ import annotations

import math

import numpy as np

from robopid.metrics.signals import last_entry

__all__ = ["disturbance_metrics"]


def disturbance_metrics(t, y, disturbance_time: float | None, y_pre: float, band: float) -> tuple[float, float]:
    """``(disturbance_peak, recovery_time_s)`` of a response after a load disturbance.

    Parameters
    ----------
    t, y : np.ndarray, shape (N,)
        Checked time (s, strictly increasing) and response (the signal's unit).
    disturbance_time : float or None
        Instant t_d the disturbance starts, s, within ``(t[0], t[-1]]``; None: no disturbance.
    y_pre : float
        Pre-disturbance steady value (the signal's unit).
    band : float
        Half-width of the recovery band (the signal's unit); NaN for a zero step (no band).

    Returns
    -------
    (float, float)
        The signed deviation ``y - y_pre`` of largest magnitude for ``t >= t_d``, and the time
        from t_d until ``|y - y_pre|`` enters the band for the last time (``0`` if it never
        leaves, ``inf`` if not recovered at ``t[-1]``, NaN without a band); both NaN without a
        disturbance.
    """
    if disturbance_time is None:
        return math.nan, math.nan
    t_d = disturbance_time
    after = t >= t_d
    dev = y[after] - y_pre
    k = int(np.argmax(np.abs(dev)))
    dist_peak = float(dev[k])
    if math.isnan(band):
        return dist_peak, math.nan
    entry = last_entry(t[after], np.abs(dev), band)
    return dist_peak, (entry - t_d if math.isfinite(entry) else math.inf)
