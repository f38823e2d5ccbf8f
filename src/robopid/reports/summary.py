"""summary.md of a scenario run: components, stimuli, variants and their status, tuning, metrics,
figures, failures."""

from __future__ import annotations

from pathlib import Path

from robopid.scenario.resolve import ResolvedScenario


def _partial_labels(path: Path) -> set:
    """Variant labels present in a partial.csv (empty when unreadable)."""
    import csv

    try:
        with path.open(newline="", encoding="utf-8") as fh:
            return {row[0] for row in csv.reader(fh) if row}
    except OSError:
        return set()


def _times(step_time) -> str:
    """The set-point step instant(s) for the metrics sentence."""
    if isinstance(step_time, (int, float)):
        return f"{step_time:g}"
    items = step_time.items() if isinstance(step_time, dict) else enumerate(step_time, start=1)
    values = {f"{t:g}" for _, t in items}
    return values.pop() if len(values) == 1 else ", ".join(f"{t:g} (joint {j})" for j, t in (
        step_time.items() if isinstance(step_time, dict) else enumerate(step_time, start=1)))


def summary_markdown(resolved: ResolvedScenario, rows, failures, completed, figures, out_dir: Path, resumed=(),
                     interrupted: str | None = None, partial_csv: Path | None = None, interrupted_by: str = "SIGINT",
                     *, interrupted_variants=(), unstable=None, warnings=(), units=None, torque_units=None,
                     tuning=()) -> str:
    """summary.md of a run: ``rows`` metrics rows, ``failures`` {label: message}, ``completed``
    labels, ``figures`` paths, ``unstable`` {label: why}, ``warnings`` of the checks before the run,
    ``units`` / ``torque_units`` {joint: unit} of the metrics table (None: rad, N·m), ``tuning``
    the profile's Markdown lines of the controller tuning (empty: no such section)."""
    from robopid.markdown import md_code, md_line
    from robopid.metrics import format_metrics_markdown

    sc = resolved.scenario
    ex = sc.experiment
    lines = [f"# {sc.name}", ""]
    if sc.info.description:
        lines += [sc.info.description, ""]
    lines += [f"Scenario file: `{sc.path}`", "",
              f"Experiment: t = {ex.start_s:g} … {ex.stop_s:g} s, step h = {ex.step_size_s:g} s, {ex.scheme.value}, "
              f"recorded every {sc.record.every} step(s).", ""]
    lines += ["## Components", ""]
    for name, comp in sc.components.items():
        vals = ", ".join(f"{k} = {v!r}" for k, v in {**comp.parameters, **comp.start}.items()) or "defaults"
        lines.append(f"- `{name}`: `{comp.fmu.name}` (step multiple {comp.step_multiple}); {vals}")
    lines += ["", "## Stimuli", ""]
    for s in resolved.stimuli:
        plain = s.signal.to_plain()
        lines.append(f"- `{s.target}`: {plain['kind']} " + ", ".join(f"{k} = {v!r}" for k, v in plain["fields"].items()))
    lines += ["", "## Variants", ""]
    if resumed:
        lines += [f"Resumed (`--resume`): {len(resumed)} variant(s) kept from the previous run, not re-run: "
                  + ", ".join(md_code(lab) for lab in resumed), ""]
    unstable = dict(unstable or {})
    stopped = tuple(interrupted_variants) or ((interrupted,) if interrupted is not None else ())
    if warnings:
        lines += ["**Warnings** (checks before the run):", ""] + [f"- {md_line(w)}" for w in warnings] + [""]
    if interrupted is not None:
        missing = [v.label for v in sc.variants if v.label not in completed and v.label not in failures]
        kept = [lab for lab in stopped if partial_csv is not None and lab in _partial_labels(partial_csv)]
        lines += [f"**INTERRUPTED** ({interrupted_by}) during variant{'s' if len(stopped) > 1 else ''} "
                  f"{', '.join(md_code(lab) for lab in stopped)}: "
                  f"results.csv holds the completed variants only"
                  + (f"; the rows of {', '.join(md_code(lab) for lab in kept)} recorded before the signal are in "
                     "`partial.csv`" if kept else "")
                  + ". Missing: " + ", ".join(md_code(lab) for lab in missing)
                  + "; run again with `--resume` to finish.", ""]
    for v in sc.variants:
        if v.label in resumed:
            status = "completed (previous run, resumed)"
        elif v.label in completed:
            status = "completed" + (f" — **UNSTABLE**: {md_line(unstable[v.label])}" if v.label in unstable else "")
        elif v.label in stopped:
            status = f"**INTERRUPTED** ({interrupted_by}; its partial rows are not in results.csv)"
        elif interrupted is not None and v.label not in failures:
            status = "not run (interrupted)"
        else:
            status = f"**FAILED**: {md_line(failures.get(v.label, 'not run'))}"
        ov = ", ".join([f"{k} FMU = {f.name}" for k, f in v.fmus.items()]
                       + [f"{k} = {val!r}" for k, val in v.overrides.items()]) or "no overrides"
        lines.append(f"- {md_code(v.label)}: {md_line(ov)} — {status}")
    if unstable:
        lines += ["", "## Stability", "", "**UNSTABLE** variants (their metrics describe a diverging response):", ""]
        lines += [f"- {md_code(lab)}: {md_line(why)}" for lab, why in unstable.items()]
    if tuning:
        lines += ["", "## Controller tuning (eq 25), Ms (eq 27), Mn (eq 26)", ""] + list(tuning)
    lines += ["", "## Metrics", ""]
    m = sc.metrics
    if rows:
        lines.append(f"Signal `{m.signal}[i]`, torque `{m.torque}[i]`, band ±{100 * m.tolerance:g} % of the step"
                     + (f", disturbance at t = {m.disturbance_time:g} s" if m.disturbance_time is not None else "")
                     + (f", set-point step at t = {_times(m.step_time)} s" if m.step_time is not None else "")
                     + ". Times in s from the set-point step; errors and peaks in the signal's unit, IAE in its unit·s, "
                       "torque in N·m or N, as the FMUs declare them (rad and N·m unless a cell says otherwise); "
                       "'not settled': still outside the band at the end of the window (no steady-state error then); "
                       "'not reached': 90 % of the step (rise) or the band after the disturbance (recovery) not "
                       "reached by the end of the window.")
        lines += ["", format_metrics_markdown(rows, units=units, torque_units=torque_units)]
    else:
        lines.append("No metrics (no completed variant, or no reference values).")
    for label, msg in failures.items():
        if label.startswith("metrics:"):
            lines.append(f"- {md_line(label)}: {md_line(msg)}")
    if figures:
        lines += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures]
    run_failures = {k: v for k, v in failures.items() if not k.startswith("metrics:")}
    if run_failures:
        lines += ["", "## Failures", ""] + [f"- {md_code(k)}: {md_line(v)}" for k, v in run_failures.items()]
    if partial_csv is not None:
        lines += ["", f"Rows recorded before a failure or the interruption are in `{partial_csv.name}` "
                  "(not in results.csv)."]
    return "\n".join(lines) + "\n"


