"""summary.md of a scenario run: components, stimuli, variants and their status, tuning, metrics,
figures, failures."""

from __future__ import annotations

from pathlib import Path

from robopid.profiles.robot_pid import tuning_lines as _tuning_lines
from robopid.scenario.resolve import ResolvedScenario


def _columns(runs) -> dict:
    """``[(label, Results)]`` -> results.csv-like columns ``variant``, ``time``, names."""
    import numpy as np

    names = runs[0][1].names
    cols: dict = {"variant": np.concatenate([np.full(len(r.time), lab, dtype=object) for lab, r in runs]).astype(str),
                  "time": np.concatenate([r.time for _, r in runs])}
    for n in names:
        cols[n] = np.concatenate([r[n] for _, r in runs])
    return cols




def _partial_labels(path: Path) -> set:
    """Variant labels present in a partial.csv (empty when unreadable)."""
    import csv

    try:
        with path.open(newline="", encoding="utf-8") as fh:
            return {row[0] for row in csv.reader(fh) if row}
    except OSError:
        return set()


def _summary(resolved: ResolvedScenario, rows, failures, completed, figures, out_dir: Path, resumed=(),
             interrupted: str | None = None, partial_csv: Path | None = None, interrupted_by: str = "SIGINT") -> str:
    from robopid.markdown import md_code, md_line
    from robopid.metrics import format_metrics_markdown

    sc = resolved.scenario
    ex = sc.experiment
    lines = [f"# {sc.name}", ""]
    if sc.info.description:
        lines += [sc.info.description, ""]
    lines += [f"Scenario file: `{sc.path}`", "",
              f"Experiment: t = {ex.start:g} … {ex.stop:g} s, step h = {ex.step:g} s, {ex.algorithm}, "
              f"recorded every {sc.record.every} step(s).", ""]
    lines += ["## Components", ""]
    for name, comp in sc.components.items():
        vals = ", ".join(f"{k} = {v!r}" for k, v in {**comp.parameters, **comp.start}.items()) or "defaults"
        lines.append(f"- `{name}`: `{comp.fmu.name}` (step multiple {comp.step_multiple}); {vals}")
    lines += ["", "## Stimuli", ""]
    for s in resolved.stimuli:
        lines.append(f"- `{s.target}`: {s.kind} " + ", ".join(f"{k} = {v!r}" for k, v in s.fields.items()))
    lines += ["", "## Variants", ""]
    if resumed:
        lines += [f"Resumed (`--resume`): {len(resumed)} variant(s) kept from the previous run, not re-run: "
                  + ", ".join(md_code(lab) for lab in resumed), ""]
    if interrupted is not None:
        missing = [v.label for v in sc.variants if v.label not in completed and v.label not in failures]
        lines += [f"**INTERRUPTED** ({interrupted_by}) during variant {md_code(interrupted)}: results.csv holds the "
                  f"completed variants only"
                  + (f"; the rows of {md_code(interrupted)} recorded before the signal are in `partial.csv`"
                     if partial_csv is not None and interrupted in _partial_labels(partial_csv) else "")
                  + ". Missing: " + ", ".join(md_code(lab) for lab in missing)
                  + "; run again with `--resume` to finish.", ""]
    for v in sc.variants:
        if v.label in resumed:
            status = "completed (previous run, resumed)"
        elif v.label in completed:
            status = "completed"
        elif v.label == interrupted:
            status = f"**INTERRUPTED** ({interrupted_by}; its partial rows are not in results.csv)"
        elif interrupted is not None and v.label not in failures:
            status = "not run (interrupted)"
        else:
            status = f"**FAILED**: {md_line(failures.get(v.label, 'not run'))}"
        ov = ", ".join([f"{k} FMU = {f.name}" for k, f in v.fmus.items()]
                       + [f"{k} = {val!r}" for k, val in v.overrides.items()]) or "no overrides"
        lines.append(f"- {md_code(v.label)}: {md_line(ov)} — {status}")
    tuning = _tuning_lines(resolved)
    if tuning:
        lines += ["", "## Controller tuning (eq 25), Ms (eq 27), Mn (eq 26)", ""] + tuning
    lines += ["", "## Metrics", ""]
    m = sc.metrics
    if rows:
        lines.append(f"Signal `{m.signal}[i]`, torque `{m.torque}[i]`, band ±{100 * m.tolerance:g} % of the step"
                     + (f", disturbance at t = {m.disturbance_time:g} s" if m.disturbance_time is not None else "")
                     + ". Times in s, errors and peaks in the signal's unit (rad), IAE in rad·s, torque in N·m; "
                       "'not reached': not within the band by the end of the window.")
        lines += ["", format_metrics_markdown(rows)]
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


