"""Metrics tables: a results table (``results.csv`` or the master's Results) split per variant and
joint, and :func:`metrics_table` of the step metrics of every variant × joint.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robopid.metrics.signals import MetricsError
from robopid.metrics.step import StepMetrics, step_metrics

__all__ = ["MetricsRow", "metrics_table", "joint_columns", "split_variants", "per_joint", "per_joint_unit",
           "read_results_csv", "DEFAULT_UNIT", "DEFAULT_TORQUE_UNIT"]


@dataclass(frozen=True)
class MetricsRow:
    """One row of a metrics table: a variant's label, the joint index (1-based) and its metrics."""

    variant: str
    joint: int
    reference: float
    metrics: StepMetrics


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
