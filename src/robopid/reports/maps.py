"""Figures of a campaign's run table: robustness maps over two grid axes, metric curves over one,
Monte Carlo histograms, and the worst run's responses.

Uses matplotlib's object-oriented API with the Agg canvas only (headless, no global state).

A map cell holds the *worst* value (the largest) of its runs: over the samples and any further
grid axes. Cells where a run diverged or the analysis says the sampled loop is unstable are
hatched, and the boundary of that region (the stability boundary) is drawn in black.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .campaign_stats import MAP_METRICS, cell_grid, grid_point_label, percentiles, value_of

__all__ = ["campaign_figures", "plot_maps", "plot_curves", "plot_histograms"]


def _is_geometric(values: Sequence[float]) -> bool:
    v = np.asarray(values, dtype=float)
    if len(v) < 3 or np.any(v <= 0):
        return False
    ratios = v[1:] / v[:-1]
    steps = np.diff(v)
    return bool(np.allclose(ratios, ratios[0], rtol=1e-6) and not np.allclose(steps, steps[0], rtol=1e-6))


def _axis_label(axis_name: str, units: Mapping[str, str]) -> str:
    unit = units.get(axis_name, "")
    return f"{axis_name} ({unit})" if unit and unit != "1" else axis_name


def _edges(values, geometric: bool) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        return np.array([v[0] * 0.9, v[0] * 1.1]) if v[0] else np.array([-0.5, 0.5])
    if geometric:
        lv = np.log(v)
        mid = (lv[1:] + lv[:-1]) / 2
        return np.exp(np.concatenate([[lv[0] - (mid[0] - lv[0])], mid, [lv[-1] + (lv[-1] - mid[-1])]]))
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _colour_scale(values, limit):
    """(norm, colourbar extend) of a map: with a limit, colours span up to 4 × the limit (the
    cells beyond take the top colour) so that the region near the limit stays readable; without
    one, a log scale when the values span more than a factor 30."""
    from matplotlib.colors import LogNorm, Normalize

    finite = np.ma.compressed(values)
    if not len(finite):
        return None, "neither"
    low, high = float(finite.min()), float(finite.max())
    if limit is not None and limit > 0 and high > 4 * limit:
        return Normalize(vmin=min(low, 0.0), vmax=4 * limit), "max"
    if limit is None and low > 0 and high / low > 30:
        return LogNorm(vmin=low, vmax=high), "neither"
    return None, "neither"


def _scale(axis, set_scale, geometric: bool, values) -> None:
    """Log scale for geometric axis values; ticks at (at most 6 of) the values, written plainly."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter, NullLocator

    set_scale("log" if geometric else "linear")
    ticks = list(values) if len(values) <= 6 else list(values[:: max(1, round(len(values) / 5))])
    axis.set_major_locator(FixedLocator(ticks))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
    axis.set_minor_locator(NullLocator())
    axis.set_minor_formatter(NullFormatter())


def _boundary(ax, x_edges, y_edges, mask) -> None:
    """Draw, along the cell edges, the boundary between the cells of ``mask`` and the others
    (and the border of the map where a masked cell touches it)."""
    rows, cols = mask.shape
    segments = []
    for i in range(rows):
        for j in range(cols):
            if not mask[i, j]:
                continue
            if j == 0 or not mask[i, j - 1]:
                segments.append([(x_edges[j], y_edges[i]), (x_edges[j], y_edges[i + 1])])
            if j == cols - 1 or not mask[i, j + 1]:
                segments.append([(x_edges[j + 1], y_edges[i]), (x_edges[j + 1], y_edges[i + 1])])
            if i == 0 or not mask[i - 1, j]:
                segments.append([(x_edges[j], y_edges[i]), (x_edges[j + 1], y_edges[i])])
            if i == rows - 1 or not mask[i + 1, j]:
                segments.append([(x_edges[j], y_edges[i + 1]), (x_edges[j + 1], y_edges[i + 1])])
    if segments:
        from matplotlib.collections import LineCollection

        ax.add_collection(LineCollection(segments, colors="black", linewidths=2.0))


def _hatch(ax, x_edges, y_edges, mask, pattern: str, colour: str) -> None:
    """Hatch the cells (i, j) of ``mask`` (shape (len(y_edges)-1, len(x_edges)-1))."""
    from matplotlib.patches import Rectangle

    for i, j in np.argwhere(mask):
        ax.add_patch(Rectangle((x_edges[j], y_edges[i]), x_edges[j + 1] - x_edges[j], y_edges[i + 1] - y_edges[i],
                               fill=False, hatch=pattern, edgecolor=colour, linewidth=0.0))


def plot_maps(rows, x_axis, y_axis, out_png, *, units, limits: Mapping[str, float], title: str,
              lambda_name: str | None, step_name: str | None, dpi: int = 120) -> Path:
    """Four heatmaps (overshoot, settling time, IAE, peak torque) over two grid axes
    ``(name, values)``; the stability boundary, the campaign's limits as white contours, and
    the analysis's Ms(λ, h) contours when the axes are λ and h."""
    x_name, x_values = x_axis
    y_name, y_values = y_axis
    gx, gy = _is_geometric(x_values), _is_geometric(y_values)
    fig = Figure(figsize=(11.5, 8.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    xe, ye = _edges(x_values, gx), _edges(y_values, gy)
    xc, yc = np.asarray(x_values, dtype=float), np.asarray(y_values, dtype=float)
    ms_grid = None
    if {x_name, y_name} == {lambda_name, step_name} and lambda_name and step_name:
        ms_grid = cell_grid(rows, x_name, x_values, y_name, y_values, "ms_sampled")
    for ax, (key, (label, unit)) in zip(axes.flat, MAP_METRICS.items()):
        grid = cell_grid(rows, x_name, x_values, y_name, y_values, key)
        worst = grid["worst"]
        shown = np.ma.masked_invalid(np.where(np.isinf(worst), np.nan, worst))
        cmap = colormaps["viridis"].with_extremes(bad="#d9d9d9")
        norm, extend = _colour_scale(shown, limits.get(key))
        mesh = ax.pcolormesh(xe, ye, shown, cmap=cmap, shading="flat", norm=norm)
        fig.colorbar(mesh, ax=ax, label=f"{label} ({unit}), worst of the cell", extend=extend)
        _hatch(ax, xe, ye, np.isinf(worst), "..", "#555555")  # finished runs with no value (not settled)
        if grid["unstable"].any():
            _hatch(ax, xe, ye, grid["unstable"], "xx", "black")
            _boundary(ax, xe, ye, grid["unstable"])
        limit = limits.get(key)
        if limit is not None and len(xc) > 1 and len(yc) > 1 and np.isfinite(worst).any():
            z = np.where(np.isinf(worst), max(np.nanmax(np.where(np.isfinite(worst), worst, np.nan)), limit) * 2 + 1,
                         worst)  # not settled counts as beyond the limit
            if np.nanmin(z) < limit < np.nanmax(z):
                cs = ax.contour(xc, yc, np.ma.masked_invalid(z), levels=[limit], colors="white", linewidths=1.5,
                                linestyles="--")
                ax.clabel(cs, fmt=lambda v, unit=unit: f"{v:g} {unit}", fontsize=8)
        if ms_grid is not None:
            ms = ms_grid["worst"]
            if np.isfinite(ms).sum() >= 4:
                levels = [lv for lv in (1.2, 1.4, 1.6, 2.0, 3.0) if np.nanmin(ms) < lv < np.nanmax(
                    np.where(np.isfinite(ms), ms, np.nan))]
                if levels:
                    cs = ax.contour(xc, yc, np.where(np.isfinite(ms), ms, 1e3), levels=levels, colors="tab:red",
                                    linewidths=1.0)
                    ax.clabel(cs, fmt=lambda v: f"Ms={v:g}", fontsize=7)
        _scale(ax.xaxis, ax.set_xscale, gx, xc)
        _scale(ax.yaxis, ax.set_yscale, gy, yc)
        ax.set_xlabel(_axis_label(x_name, units))
        ax.set_ylabel(_axis_label(y_name, units))
        ax.set_title(label)
    notes = ["hatched ×: diverged or unstable by the analysis (black line: the boundary)",
             "dotted: not settled", "grey: no finished run", "white dashed: the campaign's limit"]
    if ms_grid is not None:
        notes.append("red: Ms(λ, h) of the sampled loop (analysis)")
    import textwrap

    fig.suptitle(title + "\n" + textwrap.fill("; ".join(notes), 150), fontsize=9)
    fig.savefig(out_png, dpi=dpi)
    return Path(out_png)


def plot_curves(rows, axis, out_png, *, units, limits, title: str, dpi: int = 120) -> Path:
    """The four metrics against one grid axis: the worst run per value (and, with samples, the
    median and the 95th percentile)."""
    name, values = axis
    fig = Figure(figsize=(11, 7), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    geometric = _is_geometric(values)
    has_samples = any(r.get("sample") is not None for r in rows)
    for ax, (key, (label, unit)) in zip(axes.flat, MAP_METRICS.items()):
        worst, median, p95, unstable = [], [], [], []
        for v in values:
            cell = [r for r in rows if r.get(name) is not None and float(r[name]) == float(v)]
            finished = [value_of(r, key) for r in cell if r.get("status") == "done"]
            finished = [math.inf if math.isnan(x) else x for x in finished]
            worst.append(max(finished) if finished else math.nan)
            pc = percentiles(finished, (50, 95))
            median.append(pc[50])
            p95.append(pc[95])
            unstable.append(any(r.get("unstable") or r.get("status") == "diverged" for r in cell))
        x = np.asarray(values, dtype=float)
        ax.plot(x, np.where(np.isinf(worst), np.nan, worst), "o-", color="black", label="worst")
        if has_samples:
            ax.plot(x, median, "s--", color="tab:blue", label="median")
            ax.plot(x, p95, "^--", color="tab:orange", label="P95")
        for xv, bad in zip(x, unstable):
            if bad:
                ax.axvline(xv, color="tab:red", alpha=0.3, linewidth=6)
        if limits.get(key) is not None:
            ax.axhline(limits[key], color="grey", linestyle=":", label="limit")
        _scale(ax.xaxis, ax.set_xscale, geometric, x)
        ax.set_xlabel(_axis_label(name, units))
        ax.set_ylabel(f"{label} ({unit})")
        ax.grid(True, alpha=0.3)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels))
    fig.suptitle(title + "\nred band: a run diverged or is unstable by the analysis", fontsize=9)
    fig.savefig(out_png, dpi=dpi)
    return Path(out_png)


def plot_histograms(groups: Mapping[str, Sequence[Mapping]], out_png, *, title: str, dpi: int = 120) -> Path:
    """Histograms of the four metrics over the Monte Carlo samples, one colour per group (grid
    point), with the P50 / P95 / P99 lines."""
    fig = Figure(figsize=(11, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
    for ax, (key, (label, unit)) in zip(axes.flat, MAP_METRICS.items()):
        per_group = {group: [None if r.get(key) is None else float(r[key]) for r in rows if r.get("status") == "done"]
                     for group, rows in groups.items()}
        finite = np.asarray([v for vs in per_group.values() for v in vs if v is not None and math.isfinite(v)])
        if not len(finite):
            continue
        low, high = float(finite.min()), float(finite.max())
        logarithmic = low > 0 and high / low > 30
        bins = (np.geomspace(low, high, 41) if logarithmic else np.histogram_bin_edges(finite, bins=40))
        for colour, (group, values) in zip(colours, per_group.items()):
            shown = [v for v in values if v is not None and math.isfinite(v)]
            missing = len(values) - len(shown)
            name = group + (f" ({missing} without a value)" if missing else "")
            if shown:
                ax.hist(shown, bins=bins, alpha=0.45, color=colour, label=name)
            pc = percentiles(values)
            for p, style in zip((50, 95, 99), ("-", "--", ":")):
                if math.isfinite(pc[p]):
                    ax.axvline(pc[p], color=colour, linestyle=style, linewidth=1.2)
        if logarithmic:
            ax.set_xscale("log")
        ax.legend(fontsize=7, loc="upper right")
        ax.set_xlabel(f"{label} ({unit})")
        ax.set_ylabel("runs")
        ax.grid(True, alpha=0.3)
    fig.suptitle(title + "\nvertical lines: P50 (solid), P95 (dashed), P99 (dotted); a run without a value "
                 "(not settled) counts as the worst in the percentiles", fontsize=9)
    fig.savefig(out_png, dpi=dpi)
    return Path(out_png)


def campaign_figures(campaign, rows, traces: Mapping, out_dir: Path, joints) -> tuple[list[Path], list[str]]:
    """Every figure of a campaign (maps / curves, histograms, the worst run); returns (paths,
    problems: a figure that could not be drawn, one line each)."""
    from robopid.metrics import MetricsError
    from robopid.reports.plots import plot_joint_responses
    from robopid.results import columns_of

    out_dir = Path(out_dir)
    # maps over the axes of one number per value (a vector axis with one value per element is
    # in the table and the summary, not on a map)
    axes = [(a.parameter, tuple(float(v) for v in a.values)) for a in campaign.axes
            if all(not isinstance(v, (tuple, list)) for v in a.values)]
    units = axis_units(campaign)
    limits = {"overshoot_pct": campaign.metrics.overshoot_limit_pct, "settling_time_s": campaign.metrics.settling_limit_s}
    lambda_name = next((a for a, _ in axes if a.endswith(".lambda")), None)
    step_name = next((a for a, _ in axes if a == "experiment.step"), None)
    paths: list[Path] = []
    problems: list[str] = []

    def attempt(what, call):
        try:
            paths.append(call())
        except (ValueError, MetricsError, RuntimeError) as exc:
            problems.append(f"{what}: {type(exc).__name__}: {exc}")

    if len(axes) >= 2:
        attempt("map", lambda: plot_maps(rows, axes[0], axes[1], out_dir / "maps.png", units=units, limits=limits,
                                         title=f"{campaign.name}: {axes[1][0]} × {axes[0][0]}",
                                         lambda_name=lambda_name, step_name=step_name))
    elif len(axes) == 1:
        attempt("curves", lambda: plot_curves(rows, axes[0], out_dir / "curves.png", units=units, limits=limits,
                                              title=f"{campaign.name}: metrics against {axes[0][0]}"))
    if campaign.monte_carlo is not None:
        names = [a.parameter for a in campaign.axes]
        groups: dict = {}
        for row in rows:
            groups.setdefault(grid_point_label(row, names), []).append(row)
        if len(groups) <= 6:
            attempt("histograms", lambda: plot_histograms(groups, out_dir / "histograms.png",
                                                          title=f"{campaign.name}: Monte Carlo, "
                                                                f"{campaign.monte_carlo.samples} samples per grid point"))
    if traces:
        spec = campaign.resolved.scenario.metrics
        worst = [i for i in traces if any(r["index"] == i and r.get("status") == "done" for r in rows)]
        index = worst[0] if worst else next(iter(traces))
        row = next(r for r in rows if r["index"] == index)
        label = f"run {index}: {row['label']}"
        columns = columns_of([(label, traces[index])])
        attempt("worst run", lambda: _plot_run(plot_joint_responses, columns, out_dir / "worst_run.png", joints,
                                               spec, f"{campaign.name}: the worst run by {campaign.traces.by}"))
    return paths, problems


def _plot_run(plot, columns, path, joints, spec, title) -> Path:
    plot(columns, path, joints=joints, reference=spec.reference, disturbance_time=spec.disturbance_time, title=title,
         prefix=spec.signal)
    return Path(path)


def axis_units(campaign) -> dict:
    """{axis or sampled parameter name: unit} as the FMUs declare them (s for experiment.step)."""
    resolved = campaign.resolved
    names = [a.parameter for a in campaign.axes]
    if campaign.monte_carlo is not None:
        names += [p.parameter for p in campaign.monte_carlo.parameters]
    units = {}
    for name in names:
        if name == "experiment.step":
            units[name] = "s"
            continue
        component, _, variable = name.partition(".")
        variables = resolved.variables.get(component, {})
        info = variables.get(variable) or variables.get(f"{variable}[1]")
        if info is not None and getattr(info, "unit", ""):
            units[name] = info.unit
    return units
