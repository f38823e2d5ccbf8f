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
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from robopid.errors import RobopidError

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


class MetricsError(RobopidError, ValueError):
    """Signals that the metrics cannot be computed from (wrong shape, non-monotone time, ...)."""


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


@dataclass(frozen=True)
class MetricsRow:
    """One row of a metrics table: a variant's label, the joint index (1-based) and its metrics."""

    variant: str
    joint: int
    reference: float
    metrics: StepMetrics


def _check_signal(t, y, name: str) -> tuple[np.ndarray, np.ndarray]:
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


def _first_crossing(t: np.ndarray, x: np.ndarray, level: float) -> float:
    """First time x(t) >= level, linearly interpolated; inf if never."""
    above = np.nonzero(x >= level)[0]
    if above.size == 0:
        return math.inf
    k = int(above[0])
    if k == 0:
        return float(t[0])
    x0, x1 = x[k - 1], x[k]
    return float(t[k - 1] + (level - x0) * (t[k] - t[k - 1]) / (x1 - x0))


def _last_entry(t: np.ndarray, a: np.ndarray, band: float) -> float:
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


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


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
    t, y = _check_signal(t, y, "y")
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

    iae = _trapezoid(np.abs(r - ya), ta)
    if tau is not None:
        _, tau_arr = _check_signal(t, tau, "tau")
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
        t10 = _first_crossing(tw, yn, 0.1)
        t90 = _first_crossing(tw, yn, 0.9)
        rise = t90 - t10 if math.isfinite(t90) else math.inf
        entry = _last_entry(tw, np.abs(r - yw), band)
        settling = entry - t_step if math.isfinite(entry) else math.inf
    settled = not math.isinf(settling)
    sse = r - y_pre if settled else nan

    if t_d is None:
        dist_peak = recovery = nan
    else:
        after = ta >= t_d
        dev = ya[after] - y_pre
        k = int(np.argmax(np.abs(dev)))
        dist_peak = float(dev[k])
        if math.isnan(band):
            recovery = nan
        else:
            entry = _last_entry(ta[after], np.abs(dev), band)
            recovery = entry - t_d if math.isfinite(entry) else math.inf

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


# ---------------------------------------------------------------------------------------
# results tables

_INDEXED = re.compile(r"^(?P<base>.+)\[(?P<index>\d+)\]$")


def joint_columns(columns, prefix: str) -> list[int]:
    """Sorted joint indices i for which a column ``f"{prefix}[i]"`` exists (e.g. prefix ``plant.q``)."""
    out = []
    for name in columns:
        m = _INDEXED.match(name)
        if m and m.group("base") == prefix:
            out.append(int(m.group("index")))
    return sorted(out)


def split_variants(results: Mapping[str, Sequence]) -> list[tuple[str, dict[str, np.ndarray]]]:
    """Split a results table into ``[(label, columns), ...]`` in order of first appearance.

    Parameters
    ----------
    results : mapping of column name to array, shape (N,) each
        As read from ``results.csv``: a ``variant`` column (labels) and ``time`` (s).
        Without a ``variant`` column the whole table is one variant labelled ``""``.
        A mapping ``{label: Results}`` of the master's result objects is accepted too.
    """
    if results and all(hasattr(v, "names") and hasattr(v, "time") for v in results.values()):
        # {label: robopid.cosim Results}, as returned by robopid.cosim.recorders.read_results_csv
        return [(str(lab), {"time": np.asarray(r.time, dtype=np.float64),
                            **{n: np.asarray(r[n], dtype=np.float64) for n in r.names}})
                for lab, r in results.items()]
    if "time" not in results:
        raise MetricsError(f"results table has no 'time' column; columns: {sorted(results)}")
    n = len(results["time"])
    for name, col in results.items():
        if len(col) != n:
            raise MetricsError(f"results column {name!r} has {len(col)} rows, 'time' has {n}")
    if "variant" not in results:
        return [("", {k: np.asarray(v, dtype=np.float64) for k, v in results.items()})]
    labels = np.asarray(results["variant"]).astype(str)
    order: list[str] = []
    for lab in labels:
        if not order or order[-1] != lab:
            if lab in order:
                raise MetricsError(f"rows of variant {lab!r} are not contiguous in the results table")
            order.append(lab)
    out = []
    for lab in order:
        mask = labels == lab
        cols = {k: np.asarray(v)[mask].astype(np.float64) for k, v in results.items() if k != "variant"}
        out.append((str(lab), cols))
    return out


def _number(value, name: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise MetricsError(f"{name} = {value!r} is not a number") from None


def per_joint(value, joints: Sequence[int], name: str) -> dict[int, float | None]:
    """A per-joint value (None, a scalar, a {joint: value} mapping or a sequence) as {joint: float|None}."""
    if value is None:
        return {j: None for j in joints}
    if np.isscalar(value):
        return {j: _number(value, name) for j in joints}
    if isinstance(value, Mapping):
        return {j: (None if value.get(j) is None else _number(value[j], f"{name}[{j}]")) for j in joints}
    arr = list(value)
    if len(arr) != len(joints):
        raise MetricsError(f"{name} has {len(arr)} values, expected one per joint ({len(joints)}: {list(joints)})")
    return {j: None if v is None else _number(v, f"{name}[{j}]") for j, v in zip(joints, arr)}


#: Unit of a joint's signal and of its torque when no ``units`` / ``torque_units`` are given.
DEFAULT_UNIT, DEFAULT_TORQUE_UNIT = "rad", "N·m"


def per_joint_unit(units, joints: Sequence[int], default: str, name: str) -> dict[int, str]:
    """``{joint: unit}`` for ``joints`` from a ``{joint index: unit string}`` mapping (or None).

    Joints the mapping does not name get ``default``; keys that are no joint index (an int
    >= 1) and values that are no non-empty string raise :class:`MetricsError` naming them.
    """
    if units is None:
        return {j: default for j in joints}
    if not isinstance(units, Mapping):
        raise MetricsError(f"{name} must be a mapping joint index -> unit, e.g. {{1: 'rad', 3: 'm'}}; "
                           f"got {units!r}")
    for key, unit in units.items():
        if isinstance(key, bool) or not isinstance(key, (int, np.integer)) or key < 1:
            raise MetricsError(f"{name}: key {key!r} is not a joint index (an int >= 1)")
        if not isinstance(unit, str) or not unit.strip():
            raise MetricsError(f"{name}[{key}] = {unit!r}: expected a unit string such as 'rad' or 'm'")
    return {j: units.get(j, default) for j in joints}


def metrics_table(
    results: Mapping[str, Sequence],
    reference,
    joints: Sequence[int] | None = None,
    disturbance_time: float | None = None,
    signal: str = "plant.q",
    torque: str | None = "controller.tau",
    y0=None,
    tolerance: float = 0.02,
    *,
    step_time_s=None,
) -> list[MetricsRow]:
    """Metrics per variant × joint of a results table.

    Parameters
    ----------
    results : mapping of column name to array, shape (N,) each
        Columns ``variant``, ``time`` (s), ``f"{signal}[i]"``, optionally ``f"{torque}[i]"``.
    reference : float or sequence of float (one per joint) or mapping joint -> float
        Set points r_i (rad).
    joints : sequence of int, optional
        1-based joint indices; default every index with a ``signal`` column.
    disturbance_time : float, optional
        Start of the load disturbance, s.
    signal, torque : str
        Column prefixes of the response and the torque (``torque=None``: no peak torque).
    y0 : float or sequence, optional
        Initial values; default each variant's first sample.
    tolerance : float
        Relative band for settling and recovery (0.02 = 2 %).
    step_time_s : float or sequence of float (one per joint) or mapping joint -> float, optional
        Instant of each joint's set-point step, s (``t_step`` of `step_metrics`): rise,
        settling, overshoot, IAE and peak torque are measured from it. Default (``None``, or a
        joint the mapping does not name): each variant's first sample.

    Returns
    -------
    list of MetricsRow
        Variants in order of appearance, joints ascending within each variant.
    """
    variants = split_variants(results)
    if joints is None:
        joints = joint_columns(variants[0][1].keys() if variants else (), signal)
        if not joints:
            raise MetricsError(f"results table has no column {signal}[i]; columns: {sorted(variants[0][1])}")
    joints = [int(j) for j in joints]
    refs = per_joint(reference, joints, "reference")
    starts = per_joint(y0, joints, "y0")
    step_times = per_joint(step_time_s, joints, "step_time_s")
    rows = []
    for label, cols in variants:
        for j in joints:
            name = f"{signal}[{j}]"
            if name not in cols:
                raise MetricsError(f"results table has no column {name!r} (variant {label!r})")
            if refs[j] is None:
                raise MetricsError(f"no reference value for joint {j}")
            tau_col = None if torque is None else cols.get(f"{torque}[{j}]")
            try:
                m = step_metrics(
                    cols["time"],
                    cols[name],
                    y0=starts[j],
                    reference=refs[j],
                    disturbance_time=disturbance_time,
                    tau=tau_col,
                    t_step=step_times[j],
                    tolerance=tolerance,
                )
            except MetricsError as exc:
                raise MetricsError(f"variant {label!r}, joint {j}: {exc}") from None
            rows.append(MetricsRow(variant=label, joint=j, reference=refs[j], metrics=m))
    return rows


_HEADERS = {
    "overshoot_pct": "overshoot %",
    "rise_time_s": "rise 10-90 % (s)",
    "settling_time_s": "settling 2 % (s)",
    "steady_state_error": "ss error",
    "iae": "IAE",
    "disturbance_peak": "dist. peak",
    "recovery_time_s": "recovery (s)",
    "peak_torque": "peak |tau|",
}


NOT_SETTLED = "not settled"


def _fmt(x: float, unit: str | None = None) -> str:
    if math.isnan(x):
        return "–"
    if math.isinf(x):
        return "not reached"
    return f"{x:.4g}" if unit is None else f"{x:.4g} {unit}"


def format_metrics_markdown(rows: Sequence[MetricsRow], joint_symbol: str = "q", *, units=None,
                            torque_units=None) -> str:
    """Render metrics rows as a GitHub-flavoured markdown table (one line per variant × joint).

    Parameters
    ----------
    rows : sequence of MetricsRow
    joint_symbol : str
        Prefix of the joint cell (``q`` → ``q3``).
    units : mapping joint index (int, 1-based) -> str, optional
        Unit of each joint's signal, e.g. ``{1: "rad", 3: "m"}``; joints not named: rad.
    torque_units : mapping joint index -> str, optional
        Unit of each joint's torque (generalised force), e.g. ``{1: "N.m", 3: "N"}``;
        joints not named: N·m.

    With ``units`` or ``torque_units`` given, each cell in a physical unit shows it after the
    number (ss error and disturbance peak in the unit, IAE in unit·s, peak torque in the
    torque unit); without either, the table is unit-free as before (rad, rad·s, N·m implied).
    A joint that is not settled shows ``not settled`` in its settling and ss-error cells.
    """
    from robopid.markdown import md_cell

    names = list(_HEADERS)
    joints = sorted({row.joint for row in rows})
    with_units = units is not None or torque_units is not None
    unit_of = per_joint_unit(units, joints, DEFAULT_UNIT, "units")
    torque_unit_of = per_joint_unit(torque_units, joints, DEFAULT_TORQUE_UNIT, "torque_units")
    head = "| variant | joint | " + " | ".join(md_cell(_HEADERS[n]) for n in names) + " |"
    sep = "|" + "---|" * (len(names) + 2)
    lines = [head, sep]
    for row in rows:
        vals = asdict(row.metrics)
        cell_unit = dict.fromkeys(names)
        if with_units:
            u = unit_of[row.joint]
            cell_unit.update(steady_state_error=u, disturbance_peak=u, iae=f"{u}·s",
                             peak_torque=torque_unit_of[row.joint])
        cells = []
        for n in names:
            if n in ("settling_time_s", "steady_state_error") and not row.metrics.settled:
                cells.append(NOT_SETTLED)
            else:
                cells.append(md_cell(_fmt(vals[n], cell_unit[n])))
        lines.append(f"| {md_cell(row.variant)} | {joint_symbol}{row.joint} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def read_results_csv(path) -> dict[str, np.ndarray]:
    """Read a ``results.csv`` into ``{column: array}``: ``variant`` as str, every other column float64."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader)
            data = list(reader)
    except FileNotFoundError:
        raise MetricsError(f"results file not found: {path}") from None
    except StopIteration:
        raise MetricsError(f"results file is empty: {path}") from None
    out: dict[str, np.ndarray] = {}
    for k, name in enumerate(header):
        col = [row[k] for row in data]
        if name == "variant":
            out[name] = np.asarray(col, dtype=str)
        else:
            try:
                out[name] = np.asarray(col, dtype=np.float64)
            except ValueError as exc:
                raise MetricsError(f"{path}: column {name!r} is not numeric ({exc})") from None
    return out
