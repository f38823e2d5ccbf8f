"""Step-response metrics of one recorded signal: overshoot, rise, settling, steady-state error,
IAE and peak torque, plus the load-disturbance metrics after t_d (:mod:`.disturbance`).

Definitions in :mod:`robopid.metrics` (package docstring); pure numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robopid.metrics.disturbance import disturbance_metrics
from robopid.metrics.signals import MetricsError, check_signal, first_crossing, last_entry, trapezoid

__all__ = ["StepMetrics", "step_metrics"]


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one joint's step response (see the module docstring for definitions).

    Times in s; ``steady_state_error``, ``disturbance_peak`` in the signal's unit (rad, or m
    for a prismatic joint); ``iae`` in unit·s; ``peak_torque`` in N·m (N); ``settled``:
    within the band at the end of the reference window (``steady_state_error`` is NaN if not).
    """

    overshoot_pct: float
    rise_time_s: float
    settling_time_s: float
    steady_state_error: float
    iae: float
    disturbance_peak: float
    recovery_time_s: float
    peak_torque: float
    settled: bool


def step_metrics(
    t,
    y,
    y0: float | None = None,
    reference: float = 1.0,
    disturbance_time: float | None = None,
    tau=None,
    t_step: float | None = None,
    tolerance: float = 0.02,
    ss_fraction: float = 0.05,
) -> StepMetrics:
    """Step-response and disturbance metrics of one signal.

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing time, s.
    y : array_like, shape (N,)
        Response (e.g. a joint angle, rad).
    y0 : float, optional
        Initial value the step starts from; default ``y`` at ``t_step``.
    reference : float
        Set point r (same unit as y).
    disturbance_time : float, optional
        Instant t_d the load disturbance starts, s; ``None`` for none.
    tau : array_like, shape (N,), optional
        Torque signal (N·m) for ``peak_torque``.
    t_step : float, optional
        Instant of the reference step, s, in ``[t[0], t[-1])``; default ``t[0]``. Every
        metric is measured from it (samples before it are ignored).
    tolerance : float
        Relative half-width of the settling/recovery band (0.02 = 2 % of the step).
    ss_fraction : float
        Fraction of the reference window (at its end) averaged for the steady value.

    Returns
    -------
    StepMetrics
        See the module docstring for the exact definitions.
    """
    t, y = check_signal(t, y, "y")
    if not np.all(np.isfinite(y)):
        raise MetricsError("response y contains non-finite values (diverged simulation?)")
    if not 0.0 < tolerance < 1.0:
        raise MetricsError(f"tolerance must be in (0, 1), got {tolerance!r}")
    if not 0.0 < ss_fraction <= 1.0:
        raise MetricsError(f"ss_fraction must be in (0, 1], got {ss_fraction!r}")
    t_step = float(t[0]) if t_step is None else float(t_step)
    if not t[0] <= t_step < t[-1]:
        raise MetricsError(f"t_step = {t_step:.16g} s outside the signal's time range [{t[0]:.16g}, {t[-1]:.16g}) s")
    # the window starts exactly at t_step: its value interpolated when between two samples
    active = t > t_step
    ta = np.concatenate(([t_step], t[active]))
    ya = np.concatenate(([np.interp(t_step, t, y)], y[active]))
    if y0 is None:
        y0 = float(ya[0])
    r = float(reference)
    step = r - float(y0)

    if disturbance_time is not None:
        t_d = float(disturbance_time)
        if not ta[0] < t_d <= ta[-1]:
            raise MetricsError(
                f"disturbance_time = {t_d:.16g} s outside the signal's time range ({ta[0]:.16g}, {ta[-1]:.16g}] s"
            )
        ref_win = ta < t_d
    else:
        t_d = None
        ref_win = np.ones(ta.shape, dtype=bool)
    if np.count_nonzero(ref_win) < 2:
        raise MetricsError("fewer than 2 samples before the disturbance: cannot evaluate the step response")
    tw, yw = ta[ref_win], ya[ref_win]

    # steady value: mean over the last ss_fraction of the reference window
    t_end = t_d if t_d is not None else float(tw[-1])
    ss_start = t_end - ss_fraction * (t_end - float(tw[0]))
    ss_mask = tw >= ss_start
    if not np.any(ss_mask):
        ss_mask[-1] = True
    y_pre = float(np.mean(yw[ss_mask]))

    iae = trapezoid(np.abs(r - ya), ta)
    if tau is not None:
        _, tau_arr = check_signal(t, tau, "tau")
        peak_torque = float(max(abs(np.interp(t_step, t, tau_arr)), np.max(np.abs(tau_arr[active]))))
    else:
        peak_torque = math.nan

    nan = math.nan
    if step == 0.0:
        overshoot = rise = settling = nan
        band = nan
    else:
        band = tolerance * abs(step)
        yn = (yw - float(y0)) / step
        overshoot = 100.0 * max(0.0, float(np.max(yn)) - 1.0)
        t10 = first_crossing(tw, yn, 0.1)
        t90 = first_crossing(tw, yn, 0.9)
        rise = t90 - t10 if math.isfinite(t90) else math.inf
        entry = last_entry(tw, np.abs(r - yw), band)
        settling = entry - t_step if math.isfinite(entry) else math.inf
    settled = not math.isinf(settling)
    sse = r - y_pre if settled else nan

    dist_peak, recovery = disturbance_metrics(ta, ya, t_d, y_pre, band)

    return StepMetrics(
        overshoot_pct=overshoot,
        rise_time_s=rise,
        settling_time_s=settling,
        steady_state_error=sse,
        iae=iae,
        disturbance_peak=dist_peak,
        recovery_time_s=recovery,
        peak_torque=peak_torque,
        settled=settled,
    )
