"""Figures of a results table in the paper's layout (Figs 5 and 6): one subplot per joint.

Uses matplotlib's object-oriented API with the Agg canvas only (no pyplot, no window,
no global figure state), so it runs headless and in parallel.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from robopid.metrics import (
    DEFAULT_TORQUE_UNIT,
    DEFAULT_UNIT,
    MetricsError,
    joint_columns,
    per_joint as _per_joint,
    per_joint_unit,
    split_variants,
)

__all__ = ["plot_joint_responses", "plot_torques", "plot_signals"]


def plot_signals(
    results: Mapping[str, Sequence],
    out_png,
    prefix: str,
    symbol: str,
    unit: str,
    joints: Sequence[int] | None = None,
    reference=None,
    disturbance_time: float | None = None,
    title: str | None = None,
    dpi: int = 120,
    *,
    units: Mapping[int, str] | None = None,
) -> Figure:
    """Plot ``f"{prefix}[i]"`` of every variant vs time, one subplot per joint, and save a PNG.

    Parameters
    ----------
    results : mapping of column name to array, shape (N,) each
        Columns ``variant``, ``time`` (s) and ``f"{prefix}[i]"``.
    out_png : path or None
        Output file (parent directories are created); ``None``: build the figure only.
    prefix, symbol, unit : str
        Column prefix (``"plant.q"``), the y-label symbol (``"q"``), the unit (``"rad"``).
    units : mapping joint index (int, 1-based) -> str, optional
        Unit per joint where it differs from ``unit``, e.g. ``{3: "m"}`` for a prismatic
        joint 3 (y label ``$q_{3}$ (m)``).
    joints : sequence of int, optional
        1-based joint indices; default every index with a column.
    reference : float or sequence (one per joint) or mapping, optional
        Set points drawn as dashed horizontal lines labelled ``reference``.
    disturbance_time : float, optional
        Instant marked by a vertical dotted line labelled ``disturbance``, s.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (axes ``fig.axes[k]`` for joint ``joints[k]``); already saved unless
        ``out_png`` is None.
    """
    variants = split_variants(results)
    if joints is None:
        joints = joint_columns(variants[0][1].keys() if variants else (), prefix)
        if not joints:
            raise MetricsError(f"results table has no column {prefix}[i]")
    joints = [int(j) for j in joints]
    refs = _per_joint(reference, joints, "reference")
    unit_of = per_joint_unit(units, joints, unit, "units")
    n = len(joints)
    fig = Figure(figsize=(7.0, 1.0 + 2.2 * n), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    t_min = min(float(cols["time"][0]) for _, cols in variants)
    t_max = max(float(cols["time"][-1]) for _, cols in variants)
    for ax, j in zip(axes, joints):
        name = f"{prefix}[{j}]"
        for label, cols in variants:
            if name not in cols:
                raise MetricsError(f"results table has no column {name!r} (variant {label!r})")
            ax.plot(cols["time"], cols[name], lw=1.3, label=label or "response")
        if refs[j] is not None:
            ax.plot([t_min, t_max], [refs[j], refs[j]], "k--", lw=1.0, label="reference")
        if disturbance_time is not None:
            t_d = float(disturbance_time)
            ax.axvline(t_d, color="0.4", ls=":", lw=1.0, label="disturbance")
            ax.annotate(
                f" disturbance, t = {t_d:g} s",
                xy=(t_d, 1.0),
                xycoords=("data", "axes fraction"),
                va="top",
                ha="left",
                fontsize="x-small",
                color="0.3",
            )
        ax.set_ylabel(f"${symbol}_{{{j}}}$ ({unit_of[j]})")
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t_min, t_max)
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    if out_png is not None:
        out_png = Path(out_png)
        out_png.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out_png, dpi=dpi)
    return fig


def plot_joint_responses(
    results: Mapping[str, Sequence],
    out_png,
    joints: Sequence[int] | None = None,
    reference=None,
    disturbance_time: float | None = None,
    title: str | None = None,
    prefix: str = "plant.q",
    dpi: int = 120,
    *,
    units: Mapping[int, str] | None = None,
) -> Figure:
    """Joint positions q_i of every variant vs time (s), the paper's Fig 5/6 layout; see `plot_signals`.

    ``units``: ``{joint index: unit}``, e.g. ``{3: "m"}`` for a prismatic joint 3; joints not
    named: rad.
    """
    return plot_signals(results, out_png, prefix, "q", DEFAULT_UNIT, joints, reference, disturbance_time, title,
                        dpi, units=units)


def plot_torques(
    results: Mapping[str, Sequence],
    out_png,
    joints: Sequence[int] | None = None,
    disturbance_time: float | None = None,
    title: str | None = None,
    prefix: str = "controller.tau",
    dpi: int = 120,
    *,
    torque_units: Mapping[int, str] | None = None,
) -> Figure:
    """Controller torques tau_i of every variant vs time (s), one subplot per joint; see `plot_signals`.

    ``torque_units``: ``{joint index: unit}``, e.g. ``{3: "N"}`` for the force of a prismatic
    joint 3; joints not named: N·m.
    """
    return plot_signals(results, out_png, prefix, r"\tau", DEFAULT_TORQUE_UNIT, joints, None, disturbance_time,
                        title, dpi, units=torque_units)
