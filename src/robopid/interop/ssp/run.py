"""``robopid run X.ssp``: an archive run with our master into an output folder."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import SspError
from .read import read_ssp


def run_ssp(path, out_dir=None, progress: bool = True, allow_external_sources: bool = False) -> Path:
    """``robopid run OUT.ssp``: simulate an SSP archive with the master, write ``results.csv``.

    Parameters
    ----------
    path : str or Path
        The archive.
    out_dir : str or Path, optional
        Output directory (default ``results/<SSD name>``, the name made one safe folder name).
    allow_external_sources : bool
        See :func:`read_ssp`.
    progress : bool
        tqdm progress bar on stderr.

    Returns
    -------
    Path
        The ``results.csv`` written (column ``variant`` = the bound variant's label).
    """
    from robopid.cosim import simulate
    from robopid.cosim.errors import CosimError
    from robopid.results import write_results_csv
    from robopid.untrusted import safe_path_component

    ssp = read_ssp(path, allow_external_sources=allow_external_sources)
    # the name comes from the archive (anyone's): one safe folder name under results/, never a path
    out = Path(out_dir) if out_dir else Path("results") / safe_path_component(ssp.name, "ssp")
    out.mkdir(parents=True, exist_ok=True)
    bar = None
    cb = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=1, desc=ssp.variant, unit="step", file=sys.stderr)

        def cb(done, total):
            bar.total = total
            bar.n = done
            bar.refresh()

    from robopid import interrupts
    from robopid.files import FolderInUse, folder_lock

    partial = out / "partial.csv"
    try:
        lock = folder_lock(out).__enter__()
    except FolderInUse as exc:
        raise SspError(str(exc)) from None
    try:
        try:
            # the FMUs run in this process: SIGINT/SIGTERM are noted and raised between two steps
            with interrupts.interruptible(deferred=True):
                results = simulate(ssp.system, ssp.experiment, record=ssp.record, record_every=ssp.record_every,
                                   progress=cb)
        except KeyboardInterrupt as exc:  # the rows so far -> partial.csv, then the interrupt goes on
            stopped = interrupts.as_run_interrupted(exc)
            rows = stopped.partial_results
            if rows is not None and len(rows):
                write_results_csv(partial, {ssp.variant: rows})
                stopped.partial_csv = partial
            _write_ssp_summary(out, path, ssp, f"**INTERRUPTED** ({stopped.signal_name})", rows)
            if stopped is exc:
                raise
            raise stopped from None
        except CosimError as exc:  # an FMU failed: its rows so far -> partial.csv
            if exc.partial_results is not None and len(exc.partial_results):
                write_results_csv(partial, {ssp.variant: exc.partial_results})
            _write_ssp_summary(out, path, ssp, f"**FAILED**: {exc}", exc.partial_results)
            raise
        finally:
            if bar is not None:
                bar.close()
        if partial.exists():
            partial.unlink()  # stale, from an earlier run into this folder
        written = write_results_csv(out / "results.csv", {ssp.variant: results})
        _write_ssp_summary(out, path, ssp, "completed", results, report=_report(ssp, results, out))
        return written
    finally:
        lock.__exit__(None, None, None)


def _lambdas(ssp) -> dict:
    """{λ in s: [variant]} of the components that set a ``lambda`` parameter; and {λ: step h, s}."""
    found, steps = {}, {}
    for component in ssp.system.components:
        value = dict(component.parameters).get("lambda")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            found.setdefault(float(value), []).append(ssp.variant)
            steps[float(value)] = ssp.experiment.step_size_s * component.step_multiple
    return found, steps


def _report(ssp, results, out: Path) -> dict:
    """Metrics, figures, tuning and stability of a completed SSP run, as a scenario run reports
    them (robopid.profiles.robot_pid), from the exporting scenario's [metrics] and [figures]."""

    from robopid.profiles.robot_pid import (
        metrics_and_figures,
        sampled_loop_unstable,
        tuning_table,
    )
    from robopid.scenario.model import FiguresSpec, MetricsSpec

    spec = ssp.report.get("metrics", {})
    try:
        metrics = MetricsSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in spec.items()
                                 if k in MetricsSpec.__dataclass_fields__})
        if isinstance(metrics.step_time, dict):
            metrics = MetricsSpec(**{**metrics.__dict__, "step_time": {int(k): v for k, v in metrics.step_time.items()}})
        figures = FiguresSpec(**{k: v for k, v in ssp.report.get("figures", {}).items()
                                 if k in FiguresSpec.__dataclass_fields__})
    except (TypeError, ValueError) as exc:
        return {"problems": {"metrics: report": f"the archive's report annotation cannot be used: {exc}"}}
    rows, paths, problems = metrics_and_figures([(ssp.variant, results)], metrics, figures, ssp.name, out)
    lambdas, steps = _lambdas(ssp)
    unstable = {}
    for lam, h in steps.items():
        why = sampled_loop_unstable(lam, h)
        if why:
            unstable[ssp.variant] = why
    h = ssp.experiment.step_size_s
    return {"rows": rows, "figures": paths, "problems": problems, "tuning": tuning_table(lambdas, h),
            "unstable": unstable, "metrics": metrics}


def _write_ssp_summary(out: Path, path, ssp, status: str, rows, report=None) -> None:
    """``summary.md`` of an SSP run: the archive, the experiment, how the run ended, what is kept;
    for a completed run the same tuning, stability, metrics and figures as a scenario run."""
    from robopid.files import write_text_atomic as _write_text_atomic
    from robopid.markdown import md_code, md_line

    ex = ssp.experiment
    lines = [f"# {md_line(ssp.name)}", "", f"SSP archive: {md_code(path)}", "",
             f"Experiment: t = {ex.start_s:g} … {ex.stop_s:g} s, step h = {ex.step_size_s:g} s, {ex.scheme.value}, "
             f"recorded every {ssp.record_every} step(s).", "", "## Variant", "",
             f"- {md_code(ssp.variant)}: {md_line(status)}"]
    if status != "completed":
        last = float(rows.time[-1]) if rows is not None and len(rows) else None
        lines += ["", ("Rows recorded before that are in `partial.csv` (t = "
                       f"{float(rows.time[0]):g} … {last:g} s); missing: t > {last:g} s. `results.csv` is not written."
                       if last is not None else "Nothing was recorded; `results.csv` is not written.")]
    report = report or {}
    if report.get("unstable"):
        lines += ["", "## Stability", "", "**UNSTABLE** variants (their metrics describe a diverging response):", ""]
        lines += [f"- {md_code(label)}: {md_line(why)}" for label, why in report["unstable"].items()]
    if report.get("tuning"):
        lines += ["", "## Controller tuning (eq 25), Ms (eq 27), Mn (eq 26)", ""] + report["tuning"]
    if report.get("rows"):
        from robopid.metrics import format_metrics_markdown

        m = report["metrics"]
        lines += ["", "## Metrics", "", f"Signal `{m.signal}[i]`, torque `{m.torque}[i]`, band ±{100 * m.tolerance:g} % "
                  "of the step" + (f", disturbance at t = {m.disturbance_time:g} s" if m.disturbance_time is not None
                                   else "") + ". Times in s from the set-point step; 'not settled': still outside the "
                  "band at the end of the window.", "", format_metrics_markdown(report["rows"])]
    for key, message in report.get("problems", {}).items():
        lines.append(f"- {md_line(key)}: {md_line(message)}")
    if report.get("figures"):
        lines += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in report["figures"]]
    _write_text_atomic(out / "summary.md", "\n".join(lines) + "\n")
