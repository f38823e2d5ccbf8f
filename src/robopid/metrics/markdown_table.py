"""The metrics rows as a markdown table (:func:`format_metrics_markdown`; cell rules in
:mod:`robopid.metrics`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict

from robopid.metrics.table import DEFAULT_TORQUE_UNIT, DEFAULT_UNIT, MetricsRow, per_joint_unit

__all__ = ["format_metrics_markdown", "NOT_SETTLED"]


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
