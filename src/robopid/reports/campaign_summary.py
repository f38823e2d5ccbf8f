"""summary.md of a campaign: what was varied, how the runs ended, where the limits are crossed,
the Monte Carlo percentiles and unstable fraction, the worst runs, the figures."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from .campaign_stats import MAP_METRICS, axis_value_key, grid_point_label, percentiles, unstable_fraction

__all__ = ["campaign_summary"]


def _g(value, digits: int = 4) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "—"
        if math.isinf(value):
            return "∞"
        return f"{value:.{digits}g}"
    return str(value)


def _axis_text(axis) -> str:
    values = list(axis.values)
    text = [(" ".join(f"{float(x):g}" for x in v) if isinstance(v, (tuple, list)) else f"{float(v):g}") for v in values]
    if len(values) <= 6:
        return ", ".join(text)
    return f"{text[0]} … {text[-1]} ({len(values)} values)"


def _crossings(rows: Sequence[Mapping], campaign) -> list[str]:
    done = [r for r in rows if r.get("status") == "done"]
    limit_os = campaign.metrics.overshoot_limit_pct
    limit_ts = campaign.metrics.settling_limit_s
    over = sum(1 for r in done if r.get("overshoot_pct") is not None and r["overshoot_pct"] > limit_os)
    slow = sum(1 for r in done if r.get("settling_time_s") is None or r["settling_time_s"] > limit_ts)
    unstable = sum(1 for r in rows if r.get("unstable") or r.get("status") == "diverged")
    return [f"- overshoot above {limit_os:g} %: **{over}** of {len(done)} finished runs",
            f"- not settled within {limit_ts:g} s (2 % band, from the step): **{slow}** of {len(done)}",
            f"- diverged, or unstable by the sampled-loop analysis: **{unstable}** of {len(rows)}"]


def _grid_table(rows, axis_names) -> list[str]:
    groups: dict = {}
    for row in rows:
        groups.setdefault(tuple(row.get(n) for n in axis_names), []).append(row)
    head = "| " + " | ".join(axis_names) + " | runs | worst overshoot (%) | worst settling (s) | worst IAE (rad·s) " \
           "| peak |τ| (N·m) | Ms sampled | unstable |"
    lines = [head, "|" + "---|" * (len(axis_names) + 7)]
    for key in sorted(groups, key=lambda k: tuple(axis_value_key(v) for v in k)):
        cell = groups[key]
        done = [r for r in cell if r.get("status") == "done"]

        def worst(name):
            values = [math.inf if r.get(name) is None else float(r[name]) for r in done]
            return max(values) if values else None

        ms = [r.get("ms_sampled") for r in cell if r.get("ms_sampled") is not None]
        bad = sum(1 for r in cell if r.get("unstable") or r.get("status") == "diverged")
        lines.append("| " + " | ".join(_g(v) for v in key) + f" | {len(cell)} | {_g(worst('overshoot_pct'))} | "
                     f"{_g(worst('settling_time_s'))} | {_g(worst('iae'))} | {_g(worst('peak_torque'))} | "
                     f"{_g(max(ms) if ms else None)} | {bad} |")
    return lines


def _monte_carlo(rows, axis_names) -> list[str]:
    groups: dict = {}
    for row in rows:
        groups.setdefault(grid_point_label(row, axis_names), []).append(row)
    lines = ["Over the finished runs of each grid point; a run without a value (a joint that did not settle) "
             "counts as ∞.", "", "| grid point | metric | P50 | P95 | P99 | max |", "|---|---|---|---|---|---|"]
    for group, cell in groups.items():
        for key, (label, unit) in MAP_METRICS.items():
            values = [None if r.get(key) is None else float(r[key]) for r in cell if r.get("status") == "done"]
            pc = percentiles(values)
            worst = max((math.inf if v is None else v for v in values), default=None)
            lines.append(f"| {group} | {label} ({unit}) | {_g(pc[50])} | {_g(pc[95])} | {_g(pc[99])} | {_g(worst)} |")
    lines += ["", "| grid point | unstable or diverged | fraction | 95 % interval (Wilson) |", "|---|---|---|---|"]
    for group, cell in groups.items():
        k, n, fraction, (low, high) = unstable_fraction(cell)
        lines.append(f"| {group} | {k} of {n} | {_g(fraction, 3)} | [{_g(low, 3)}, {_g(high, 3)}] |")
    return lines


def campaign_summary(campaign, points, rows, counts: Mapping[str, int], figures: Sequence[Path],
                     problems: Sequence[str], out_dir: Path, *, resumed: int = 0, interrupted_by: str | None = None,
                     wall_time_s: float = 0.0, traces: Sequence[int] = ()) -> str:
    """The markdown text of a campaign's summary.md."""
    from robopid.markdown import md_cell

    out_dir = Path(out_dir)
    axis_names = [a.parameter for a in campaign.axes]
    lines = [f"# Campaign `{campaign.name}`", ""]
    if campaign.description:
        lines += [campaign.description, ""]
    lines += [f"Scenario: `{campaign.scenario_path.name}`, variant `{campaign.base_variant}`; "
              f"{len(points)} runs, {len(rows)} in the table: {counts.get('done', 0)} done, "
              f"{counts.get('diverged', 0)} diverged, {counts.get('failed', 0)} failed"
              + (f" ({resumed} kept from an earlier run, --resume)" if resumed else "")
              + f"; {wall_time_s:.1f} s of wall time.", ""]
    if interrupted_by:
        lines += [f"**Interrupted ({interrupted_by})**: the table holds the {len(rows)} finished runs; "
                  "continue with `--resume`. No maps were drawn.", ""]
    if campaign.axes:
        lines += ["## Grid", "", "| axis | values |", "|---|---|"]
        lines += [f"| `{a.parameter}` | {_axis_text(a)} |" for a in campaign.axes]
        lines.append("")
    mc = campaign.monte_carlo
    if mc is not None:
        lines += ["## Monte Carlo", "", f"{mc.samples} samples per grid point ({mc.method}, seed {mc.seed}); "
                  "every grid point gets the same samples.", "", "| parameter | distribution |", "|---|---|"]
        for sampled in mc.parameters:
            fields = ", ".join(f"{k} = {float(v):g}" for k, v in sampled.fields.items())
            lines.append(f"| `{sampled.parameter}` | {sampled.distribution} ({fields}) |")
        lines.append("")
    if rows:
        lines += ["## Limits", ""] + _crossings(rows, campaign) + [""]
        n_cells = len({tuple(r.get(n) for n in axis_names) for r in rows})
        if axis_names and n_cells <= 60:
            lines += ["## Per grid point", "", "Worst over the samples of each grid point.", ""]
            lines += _grid_table(rows, axis_names) + [""]
        elif axis_names:
            lines += [f"{n_cells} grid points: see the maps and `runs.csv`.", ""]
        if mc is not None:
            lines += ["## Monte Carlo percentiles", ""] + _monte_carlo(rows, axis_names) + [""]
    if traces:
        lines += ["## Runs with full traces", "", "| run | label | status | overshoot (%) | settling (s) | "
                  "peak |τ| (N·m) | trace |", "|---|---|---|---|---|---|---|"]
        by_index = {r["index"]: r for r in rows}
        for index in traces:
            row = by_index.get(index, {})
            files = sorted((out_dir / "traces").glob(f"{index:04d}-*.csv"))
            link = f"[{files[0].name}](traces/{files[0].name})" if files else "—"
            lines.append(f"| {index} | {md_cell(row.get('label', ''))} | {row.get('status', '')} | "
                         f"{_g(row.get('overshoot_pct'))} | {_g(row.get('settling_time_s'))} | "
                         f"{_g(row.get('peak_torque'))} | {link} |")
        lines.append("")
    failed = [r for r in rows if r.get("status") == "failed"]
    if failed:
        lines += ["## Failed runs", ""]
        lines += [f"- run {r['index']} ({md_cell(r.get('label', ''))}): {md_cell(r.get('message', ''))}"
                  for r in failed[:20]]
        if len(failed) > 20:
            lines.append(f"- … and {len(failed) - 20} more (see `runs.csv`)")
        lines.append("")
    if problems:
        lines += ["## Figures not drawn", ""] + [f"- {md_cell(p)}" for p in problems] + [""]
    if figures:
        lines += ["## Figures", ""] + [f"![{Path(p).stem}]({Path(p).name})" for p in figures] + [""]
    lines += ["The table: `runs.csv`, one row per run (docs/campaigns.md lists its columns).", ""]
    return "\n".join(lines)
