"""Numbers of a campaign's run table that the summary and the figures share: the worst value of
each map cell, percentiles, and the unstable fraction with its confidence interval.

No plotting here (matplotlib is imported by :mod:`robopid.reports.maps` only, when figures are drawn).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["MAP_METRICS", "cell_grid", "percentiles", "unstable_fraction", "grid_point_label", "value_of",
           "axis_value_key", "axis_value_text"]

#: The mapped metrics, their label and unit.
MAP_METRICS = {
    "overshoot_pct": ("overshoot", "%"),
    "settling_time_s": ("settling time (2 %)", "s"),
    "iae": ("IAE, summed over joints", "rad·s"),
    "peak_torque": ("peak |τ|", "N·m"),
}


def value_of(row: Mapping, key: str) -> float:
    v = row.get(key)
    return float("nan") if v is None or isinstance(v, (str, bool)) else float(v)


def cell_grid(rows: Sequence[Mapping], x_name: str, x_values, y_name: str, y_values, key: str) -> dict:
    """The (len(y), len(x)) arrays of a map: ``worst`` (the largest ``key`` of each cell's runs;
    inf when a finished run has no value, e.g. did not settle; NaN when no run finished),
    ``unstable`` (a run diverged or the analysis says unstable), ``count`` of runs."""
    xi = {float(v): i for i, v in enumerate(x_values)}
    yi = {float(v): i for i, v in enumerate(y_values)}
    worst = np.full((len(y_values), len(x_values)), np.nan)
    unstable = np.zeros(worst.shape, dtype=bool)
    count = np.zeros(worst.shape, dtype=int)
    for row in rows:
        try:
            i, j = yi[float(row[y_name])], xi[float(row[x_name])]
        except (KeyError, TypeError, ValueError):
            continue
        count[i, j] += 1
        if row.get("unstable") or row.get("status") == "diverged":
            unstable[i, j] = True
        if row.get("status") != "done":
            continue
        v = value_of(row, key)
        v = math.inf if math.isnan(v) else v
        worst[i, j] = v if math.isnan(worst[i, j]) else max(worst[i, j], v)
    return {"worst": worst, "unstable": unstable, "count": count}


def percentiles(values: Sequence[float], q=(50, 95, 99)) -> dict:
    """{q: value} of ``values`` (None counts as +inf: a run without a value, e.g. one that did not
    settle, is worse than any; NaN when there are none). No interpolation (the inverted CDF), so
    a percentile is one of the values."""
    v = np.asarray([math.inf if x is None else float(x) for x in values], dtype=float)
    v = v[~np.isnan(v)]
    return {p: (float(np.percentile(v, p, method="inverted_cdf")) if len(v) else float("nan")) for p in q}


def unstable_fraction(rows: Sequence[Mapping], confidence: float = 0.95) -> tuple:
    """(k, n, fraction, (low, high)): runs unstable or diverged among the runs that ended
    (done or diverged), with the Wilson score interval at ``confidence``."""
    from scipy.stats import binomtest

    ended = [r for r in rows if r.get("status") in ("done", "diverged")]
    k = sum(1 for r in ended if r.get("unstable") or r.get("status") == "diverged")
    n = len(ended)
    if n == 0:
        return 0, 0, float("nan"), (float("nan"), float("nan"))
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return k, n, k / n, (float(ci.low), float(ci.high))


def axis_value_key(value) -> tuple:
    """Sort key of a grid axis value: one number, or one per element (a tuple, or the table's
    space-separated cell after ``--resume``); None sorts last."""
    if value is None:
        return (math.inf,)
    if isinstance(value, (list, tuple)):
        return tuple(float(v) for v in value)
    if isinstance(value, str):
        return tuple(float(v) for v in value.split())
    return (float(value),)


def axis_value_text(value) -> str:
    """A grid axis value for a label: ``1.25``, or ``[1, 1.25, 1]`` for one value per element."""
    numbers = axis_value_key(value)
    text = ", ".join(f"{v:g}" for v in numbers)
    return text if len(numbers) == 1 and not isinstance(value, (list, tuple)) else f"[{text}]"


def grid_point_label(row: Mapping, axis_names: Sequence[str]) -> str:
    """``name = value, ...`` of a row's grid axes ("all runs" when there are none)."""
    if not axis_names:
        return "all runs"
    return ", ".join(f"{name.split('.')[-1]} = {axis_value_text(row[name])}" for name in axis_names)
