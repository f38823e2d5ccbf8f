"""Step-response and load-disturbance metrics of recorded signals (pure numpy, no FMI).

Definitions (all times in s, measured from the step instant ``t_step``, default ``t[0]``;
samples before ``t_step`` are ignored, and a ``t_step`` between two samples starts the
window with the linearly interpolated value at ``t_step``; ``step = r - y0``; the *band* is
``tolerance * |step|``, 2 % by default):

overshoot_pct
    ``100 * max(0, max((y - y0) / step) - 1)`` over the reference window
    ``[t_step, t_d)`` (``[t_step, t[-1]]`` when there is no disturbance).
rise_time_s
    time from the first crossing of 10 % to the first crossing of 90 % of the step
    after ``t_step`` (linear interpolation between samples); ``inf`` when 90 % is never
    reached.
settling_time_s
    time from ``t_step`` to the instant the error ``r - y`` enters the band for the last
    time within the reference window (interpolated), i.e. the last time it leaves
    ``±band`` going backwards; ``0`` when it never leaves, ``inf`` when still outside at
    the window end.
settled
    ``False`` when the settling time is ``inf`` (outside the band at the end of the
    reference window), ``True`` otherwise -- also for a zero step, which has no band.
steady_state_error
    ``r - mean(y)`` over the last ``ss_fraction`` (5 %) of the reference window
    (the window ends at ``t_d`` when there is a disturbance, at ``t[-1]`` otherwise);
    NaN when not ``settled`` (the mean of a signal still moving is no steady value).
disturbance_peak
    the signed deviation ``y - y_pre`` of largest magnitude for ``t >= t_d``, where
    ``y_pre`` is the pre-disturbance steady value (the mean used for the
    steady-state error); NaN without a disturbance.
recovery_time_s
    time from ``t_d`` until ``|y - y_pre|`` enters the band (same width as for
    settling) for the last time; ``0`` when it never leaves the band, ``inf`` when
    it has not recovered at ``t[-1]``; NaN without a disturbance.
iae
    ``∫ |r - y| dt`` over ``[t_step, t[-1]]`` by the trapezoid rule (rad·s for a joint angle).
peak_torque
    ``max |tau|`` over ``[t_step, t[-1]]``; NaN when no torque signal is given.

Metrics that need a non-zero step (overshoot, rise, settling, recovery) are NaN when
``step == 0``.

Markdown table (:func:`format_metrics_markdown`): NaN prints ``–``; a joint that is not
``settled`` prints ``not settled`` in both its settling and its steady-state-error cell; an
``inf`` rise or recovery time prints ``not reached``. Values are in the signal's unit (rad
by default; ``units=`` per joint, e.g. m for a prismatic joint), IAE in unit·s, the peak
torque in N·m (``torque_units=`` per joint, e.g. N); with either mapping given, each cell
carries its unit.

Modules: :mod:`~robopid.metrics.signals` (the error, signal checks, crossings, integrals),
:mod:`~robopid.metrics.step` (:func:`step_metrics`), :mod:`~robopid.metrics.disturbance`
(the load-disturbance part), :mod:`~robopid.metrics.table` (results tables per variant ×
joint, ``results.csv``), :mod:`~robopid.metrics.markdown_table` (the markdown table).
"""

# Importable from here as before the split; per_joint, per_joint_unit, DEFAULT_UNIT,
# DEFAULT_TORQUE_UNIT, NOT_SETTLED and disturbance_metrics are not in __all__.
from robopid.metrics.disturbance import disturbance_metrics  # noqa: F401
from robopid.metrics.markdown_table import NOT_SETTLED, format_metrics_markdown  # noqa: F401
from robopid.metrics.signals import MetricsError
from robopid.metrics.step import StepMetrics, step_metrics
from robopid.metrics.table import (DEFAULT_TORQUE_UNIT, DEFAULT_UNIT, MetricsRow,  # noqa: F401
                                   joint_columns, metrics_table, per_joint, per_joint_unit,
                                   read_results_csv, split_variants)

__all__ = [
    "MetricsError",
    "StepMetrics",
    "MetricsRow",
    "step_metrics",
    "metrics_table",
    "format_metrics_markdown",
    "read_results_csv",
    "split_variants",
    "joint_columns",
]
