"""``robopid run X.ssp``: an archive run through ``runs/`` like a scenario variant: the output
folder owned by the archive (:class:`robopid.runs.store.RunStore`), the variant simulated in an
isolated process (:func:`robopid.runs.executors.run_variants`) from its job
(:func:`robopid.runs.jobs.job_from_system`), then the profile's metrics, figures and summary."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import SspError
from .read import extractions_removed_after, read_ssp


def _is_config_error(kind: str) -> bool:
    """True when ``kind`` (an error class name from the variant process) is one of the master's
    configuration errors (refused before the first step: bad input)."""
    from robopid.cosim.errors import CosimConfigError
    from robopid.cosim.stimuli import StimulusError  # noqa: F401  (a subclass, registered by the import)

    todo, names = [CosimConfigError], set()
    while todo:
        cls = todo.pop()
        names.add(cls.__name__)
        todo.extend(cls.__subclasses__())
    return kind in names


def run_ssp(path, out_dir=None, progress: bool = True, allow_external_sources: bool = False, *,
            resume: bool = False, force: bool = False, workers: int | None = None) -> Path:
    """``robopid run OUT.ssp``: simulate an SSP archive with the master, write ``results.csv``.

    The archive owns its output folder as a scenario file does (docs/architecture.md, "How a run
    goes"): ``variants/001-<label>.csv`` and the manifest the moment the variant completes,
    ``results.csv`` then, ``summary.md``, metrics and figures as a scenario run writes them.

    Parameters
    ----------
    path : str or Path
        The archive.
    out_dir : str or Path, optional
        Output directory (default ``results/<SSD name>``, the name made one safe folder name).
        A folder holding another file's results is refused unless ``force``.
    progress : bool
        tqdm progress bar of the steps on stderr.
    allow_external_sources : bool
        See :func:`read_ssp`.
    resume : bool
        Keep the variant when a previous run of this archive's content completed it in
        ``out_dir`` (checked by the archive's SHA-256 and the variant's checksum), not running it again.
    force : bool
        Write into a folder that holds another file's results.
    workers : int, optional
        Variants run at the same time (an archive has one); accepted for a uniform command line.

    Returns
    -------
    Path
        The ``results.csv`` written (column ``variant`` = the bound variant's label).

    Raises
    ------
    SspError
        Before the run: the archive, the output folder (another file's, in use, another version
        of the archive with ``resume``), ``workers``; and the master's configuration errors.
    robopid.runs.VariantFailed
        The simulation failed (its rows so far in ``partial.csv``; summary.md says so).
    robopid.interrupts.RunInterrupted
        SIGINT / SIGTERM: the rows so far in ``partial.csv`` (attribute ``partial_csv``, or None).
    """
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        raise SspError(f"workers = {workers!r}; expected an integer >= 1")
    from robopid.files import FolderInUse, folder_lock
    from robopid.scenario.problems import ScenarioError
    from robopid.untrusted import safe_path_component

    with extractions_removed_after():
        ssp = read_ssp(path, allow_external_sources=allow_external_sources)
        # the name comes from the archive (anyone's): one safe folder name under results/, never a path
        out = Path(out_dir) if out_dir else Path("results") / safe_path_component(ssp.name, "ssp")
        out.mkdir(parents=True, exist_ok=True)
        try:
            lock = folder_lock(out).__enter__()
        except FolderInUse as exc:
            raise SspError(str(exc)) from None
        try:
            from robopid.runs.store import RunStore

            store = RunStore(out, path, [ssp.variant], kind="SSP archive")
            try:
                store.check_owner(force)
                kept = store.kept_for_resume() if resume else {}
            except ScenarioError as exc:
                raise SspError("; ".join(str(p) for p in exc.problems)) from None
            store.start(resume)
            return _run(path, ssp, store, kept, progress, workers or 1)
        finally:
            lock.__exit__(None, None, None)


def _run(path, ssp, store, kept: dict, progress: bool, workers: int) -> Path:
    """run_ssp's work with the folder's lock held: the variant (or the kept one), then the files."""
    from robopid import interrupts
    from robopid.runs.executors import run_variants
    from robopid.runs.jobs import job_from_system

    label = ssp.variant
    outcomes = []
    resumed = label in kept
    if resumed:
        print(f"robopid run: variant {label!r} already completed in {store.out_dir} (--resume): skipped",
              file=sys.stderr, flush=True)
    else:
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=1, desc=label, unit="step", file=sys.stderr)

        def steps(_label):
            if bar is None:
                return None

            def callback(done, total):
                bar.total = total
                bar.n = done
                bar.refresh()
            return callback

        def on_outcome(outcome):
            outcomes.append(outcome)
            if outcome.status == "done":  # on disk the moment it completes (variants/001-<label>.csv)
                store.save_variant(1, label, outcome.results)

        job = job_from_system(ssp.system, ssp.experiment, label, ssp.record, ssp.record_every)
        try:
            run_variants([job], on_outcome, workers=workers, isolate=True, progress_for=steps)
        except KeyboardInterrupt as exc:  # the rows so far -> partial.csv, then the interrupt goes on
            stopped = interrupts.as_run_interrupted(exc)
            rows = next((o.partial for o in outcomes if o.status == "interrupted"), None)
            stopped.partial_csv = store.write_partial({label: rows} if rows is not None and len(rows) else {})
            _write_ssp_summary(store.out_dir, path, ssp, f"**INTERRUPTED** ({stopped.signal_name})", rows)
            if stopped is exc:
                raise
            raise stopped from None
        finally:
            if bar is not None:
                bar.close()
        outcome = outcomes[-1]
        if outcome.status == "failed":  # its rows so far -> partial.csv
            rows = outcome.partial
            store.write_partial({label: rows} if rows is not None else {})
            _write_ssp_summary(store.out_dir, path, ssp, f"**FAILED**: {outcome.message}", rows)
            error = outcome.error
            if _is_config_error(getattr(error, "kind", "")):
                raise SspError(f"{path}: {error}") from None
            raise error
        kept = {label: outcome.results}
    results = kept[label]
    written = store.write_results([(label, results)])
    store.write_partial({})  # a stale one, from an earlier run into this folder
    _write_ssp_summary(store.out_dir, path, ssp, "completed", results, report=_report(ssp, results, store.out_dir),
                       resumed=resumed)
    return written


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


def _write_ssp_summary(out: Path, path, ssp, status: str, rows, report=None, resumed: bool = False) -> None:
    """``summary.md`` of an SSP run: the archive, the experiment, how the run ended, what is kept;
    for a completed run the same tuning, stability, metrics and figures as a scenario run."""
    from robopid.files import write_text_atomic as _write_text_atomic
    from robopid.markdown import md_code, md_line

    ex = ssp.experiment
    lines = [f"# {md_line(ssp.name)}", "", f"SSP archive: {md_code(path)}", "",
             f"Experiment: t = {ex.start_s:g} … {ex.stop_s:g} s, step h = {ex.step_size_s:g} s, {ex.scheme.value}, "
             f"recorded every {ssp.record_every} step(s).", "", "## Variant", "",
             f"- {md_code(ssp.variant)}: {md_line(status)}" + (" (previous run, resumed)" if resumed else "")]
    if resumed:
        lines += ["", f"Resumed (`--resume`): 1 variant(s) kept from the previous run, not re-run: {md_code(ssp.variant)}."]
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
