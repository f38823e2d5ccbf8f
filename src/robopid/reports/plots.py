"""Figures of a results table in the paper's layout (Figs 5 and 6): one subplot per joint.

Uses matplotlib's object-oriented API with the Agg canvas only (no pyplot, no window,
no global figure state), so it runs headless and in parallel.

Each figure has one legend, below the subplots (none inside them, where it would cover the
curves). Curves of two variants that are identical in a subplot (equal to 1e-12 of the
subplot's range) would hide each other: the later variant's legend entry says so, e.g.
``+10% (identical to nominal)``, or ``+10% (identical to nominal in $q_{2}$)`` when they
coincide in some subplots only.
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
    per_joint_unit,
    split_variants,
)
from robopid.metrics import per_joint as _per_joint

__all__ = ["plot_joint_responses", "plot_torques", "plot_signals", "identical_curves"]

#: Two curves of a subplot are identical when they differ by at most this fraction of the
#: subplot's range (max - min of every curve drawn in it).
IDENTICAL_RELATIVE = 1e-12


def identical_curves(curves: Sequence[tuple[np.ndarray, np.ndarray]]) -> dict[int, int]:
    """``{k: i}``: curve ``k`` is identical to the earlier curve ``i`` (the first such one).

    ``curves``: ``[(time, values), ...]`` with arrays of shape (N_k,) each. Identical means the
    same time samples and values equal to ``IDENTICAL_RELATIVE`` times the range of all the
    values (``np.array_equal``, NaNs equal, when the range is 0 or not finite).
    """
    finite = [v[np.isfinite(v)] for _, v in curves]
    finite = [v for v in finite if v.size]
    span = float(np.max([v.max() for v in finite]) - np.min([v.min() for v in finite])) if finite else 0.0
    tol = IDENTICAL_RELATIVE * span if np.isfinite(span) else 0.0
    out: dict[int, int] = {}
    for k, (tk, vk) in enumerate(curves):
        for i in range(k):
            ti, vi = curves[i]
            if ti.shape != tk.shape or vi.shape != vk.shape or not np.array_equal(ti, tk):
                continue
            if np.array_equal(vi, vk, equal_nan=True) or (
                    tol > 0.0 and np.all(np.isnan(vi) == np.isnan(vk))
                    and np.nanmax(np.abs(vi - vk), initial=0.0) <= tol):
                out[k] = i
                break
    return out


def _identical_note(label: str, partners: dict[int, str], drawn: Sequence[int], symbol: str) -> str:
    """Legend text of a variant drawn in subplots ``drawn`` that is identical to the variants
    ``partners[j]`` in subplot (joint) j."""
    if not partners:
        return label
    if set(partners) == set(drawn) and len(set(partners.values())) == 1:
        return f"{label} (identical to {next(iter(partners.values()))})"
    by_partner: dict[str, list[int]] = {}
    for j, other in partners.items():
        by_partner.setdefault(other, []).append(j)
    parts = [f"{other} in " + ", ".join(f"${symbol}_{{{j}}}$" for j in js) for other, js in by_partner.items()]
    return f"{label} (identical to " + "; to ".join(parts) + ")"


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
        The figure (axes ``fig.axes[k]`` for joint ``joints[k]``, one legend in
        ``fig.legends``); already saved unless ``out_png`` is None.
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
    handles: dict[tuple, object] = {}  # legend entries: one per variant, reference, disturbance
    partners: dict[int, dict[int, str]] = {k: {} for k in range(len(variants))}  # k -> {joint: label}
    for ax, j in zip(axes, joints):
        name = f"{prefix}[{j}]"
        for k, (label, cols) in enumerate(variants):
            if name not in cols:
                raise MetricsError(f"results table has no column {name!r} (variant {label!r})")
            (line,) = ax.plot(cols["time"], cols[name], lw=1.3, label=label or "response")
            handles.setdefault(("variant", k), line)
        same = identical_curves([(cols["time"], cols[name]) for _, cols in variants])
        for k, i in same.items():
            partners[k][j] = variants[i][0] or "response"
        if refs[j] is not None:
            (line,) = ax.plot([t_min, t_max], [refs[j], refs[j]], "k--", lw=1.0, label="reference")
            handles.setdefault(("reference",), line)
        if disturbance_time is not None:
            t_d = float(disturbance_time)
            handles.setdefault(("disturbance",), ax.axvline(t_d, color="0.4", ls=":", lw=1.0, label="disturbance"))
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
    axes[-1].set_xlabel("time (s)")
    texts = []
    for key in handles:
        if key[0] == "variant":
            label = variants[key[1]][0] or "response"
            texts.append(_identical_note(label, partners[key[1]], joints, symbol))
        else:
            texts.append(key[0])
    fig.legend(list(handles.values()), texts, loc="outside lower center", ncols=min(len(texts), 4),
               fontsize="small")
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
