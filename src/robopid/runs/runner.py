"""run_scenario: every variant of a scenario through the executors, results into the store,
metrics, figures and the summary."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from robopid.files import write_text_atomic
from robopid.reports.summary import _columns, _summary
from robopid.scenario import (
    FiguresSpec,
    Problem,
    Scenario,
    ScenarioError,
    load_scenario,
    resolve_scenario,
)
from robopid.scenario.model import _frozen

from .executors import VariantFailed, _simulate_isolated
from .jobs import system_from_job, variant_job
from .store import STAMP_NAME, _resume_from, _variant_digest


@dataclass(frozen=True)
class RunReport:
    """What `run_scenario` wrote and found.

    ``failures`` maps a failed variant's label to its error message; ``metrics`` holds
    `robopid.metrics.MetricsRow` for the variants that completed.
    """

    out_dir: Path
    results_csv: Path | None
    summary_md: Path
    figures: tuple[Path, ...]
    metrics: tuple
    completed: tuple[str, ...]
    failures: Mapping[str, str]
    resumed: tuple[str, ...] = ()
    interrupted: str | None = None
    partial_csv: Path | None = None
    interrupted_by: str = "SIGINT"  #: "SIGINT" or "SIGTERM" when ``interrupted``

    @property
    def exit_code(self) -> int:
        """0 when every variant completed, 1 when one failed, 130 / 143 after SIGINT / SIGTERM."""
        if self.interrupted is not None:
            return EXIT_TERMINATED if self.interrupted_by == "SIGTERM" else EXIT_INTERRUPTED
        return 1 if self.failures else 0


#: exit code of ``robopid run`` after Ctrl-C / SIGINT (the shell convention 128 + SIGINT)
EXIT_INTERRUPTED = 130
#: exit code of ``robopid run`` after SIGTERM (128 + 15)
EXIT_TERMINATED = 143




def run_scenario(scenario, out_dir, progress: bool = True, resume: bool = False, isolate: bool = True) -> RunReport:
    """Run every variant of a scenario and write ``results.csv``, ``summary.md`` and figures.

    Parameters
    ----------
    scenario : Scenario or str or Path
        A parsed scenario or the path of a scenario file.
    out_dir : str or Path
        Output directory (created).
    progress : bool
        Show tqdm progress bars (variants, and steps of the running variant) on stderr.
    resume : bool
        Keep the variants already in ``out_dir/results.csv`` from a previous run of the
        *same* scenario file (checked by its SHA-256) and run only the others; each kept variant
        is named on stderr ("already completed ... skipped"), in ``summary.md`` and in
        ``RunReport.resumed``.
    isolate : bool
        Simulate each variant in its own Python process (default): an FMU that crashes or
        cannot be instantiated twice in one process cannot affect the other variants.

    Returns
    -------
    RunReport
        Paths written, metrics rows and failures.  A variant that fails does not stop the
        others: they complete and are written, the failure is listed in ``summary.md`` and
        ``RunReport.exit_code`` is 1; rows an FMU recorded before its error go to ``partial.csv``.
        KeyboardInterrupt (Ctrl-C, SIGINT) during a variant stops the run: the completed variants
        stay in ``results.csv`` (the interrupted one's rows are dropped), ``summary.md`` says so,
        ``RunReport.interrupted`` names the variant and ``exit_code`` is 130.
        ``results.csv``, ``partial.csv`` and ``summary.md`` are written atomically (temporary file
        in the same directory, then ``os.replace``).

    Raises
    ------
    ScenarioError
        Before anything runs, for any problem of the scenario or its FMUs.
    """
    from robopid.files import FolderInUse, folder_lock

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    resolved = resolve_scenario(scenario, require_binaries=True)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        lock = folder_lock(out_dir).__enter__()
    except FolderInUse as exc:
        raise ScenarioError([Problem(str(scenario.path), "", str(exc))]) from None
    try:
        return _run_scenario_in(scenario, resolved, out_dir, progress, resume, isolate)
    finally:
        lock.__exit__(None, None, None)


def _run_scenario_in(scenario, resolved, out_dir: Path, progress: bool, resume: bool, isolate: bool) -> RunReport:
    """run_scenario's work, with the output folder's lock held."""
    import hashlib
    import json

    from robopid.cosim.recorders import write_results_csv
    from robopid.metrics import MetricsError, metrics_table

    results_path = out_dir / "results.csv"
    stamp_path = out_dir / STAMP_NAME
    try:
        digest = hashlib.sha256(scenario.path.read_bytes()).hexdigest()
    except OSError:
        digest = ""
    done = _resume_from(out_dir, results_path, stamp_path, digest, scenario) if resume else {}
    digests: dict = {}
    # the stamp names the scenario that results.csv comes from: written right after results.csv
    # (a run whose variants all fail leaves an older results.csv and its own stamp alone)
    labels = [v.label for v in scenario.variants]
    failures: dict[str, str] = {}
    runs: dict = {lab: done[lab] for lab in labels if lab in done}
    resumed = tuple(runs)
    for lab in resumed:
        print(f"robopid run: variant {lab!r} already completed in {results_path} (--resume): skipped",
              file=sys.stderr, flush=True)
    partials: dict = {}
    interrupted: str | None = None
    interrupted_by = "SIGINT"

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(labels), desc=scenario.name, unit="variant", initial=len(runs))
    try:
        for label in labels:
            if label in runs:
                continue
            if bar is not None:
                bar.set_postfix_str(label)
            step_bar = None
            callback = None
            if progress:
                from tqdm import tqdm

                step_bar = tqdm(total=1, desc=f"  {label}", unit="step", leave=False,
                                disable=not sys.stderr.isatty())  # per-step bar only on a terminal

                def callback(k, n, _b=step_bar):
                    _b.total = n
                    _b.update(k - _b.n)
            try:
                job = variant_job(resolved, label)
                if isolate:
                    runs[label] = _simulate_isolated(job, callback)
                else:
                    from robopid import interrupts
                    from robopid.cosim.master import simulate

                    system, experiment = system_from_job(job)
                    # the FMUs run in this process: a signal is noted and raised between two steps,
                    # never inside an FMU call (it would come back as fmi2Fatal)
                    with interrupts.interruptible(deferred=True):
                        runs[label] = simulate(system, experiment, record=job["record"],
                                               record_every=job["record_every"], progress=callback)
            except KeyboardInterrupt as exc:  # SIGINT/SIGTERM: keep what is complete; its rows -> partial.csv
                interrupted = label
                interrupted_by = getattr(exc, "signal_name", "SIGINT")
                partial = getattr(exc, "partial_results", None)
                if partial is not None and len(partial):
                    partials[label] = partial
                break
            except Exception as exc:  # a failing variant must not lose the others
                time_s = getattr(exc, "time_s", None)
                where = f" at t = {time_s:.6g} s" if time_s is not None else ""
                kind = exc.kind if isinstance(exc, VariantFailed) else type(exc).__name__
                message = str(exc).split(": ", 1)[1] if isinstance(exc, VariantFailed) else str(exc)
                failures[label] = f"{kind}{where}: {message}"
                partial = getattr(exc, "partial_results", None)
                if partial is not None and len(partial):
                    partials[label] = partial
            finally:
                if step_bar is not None:
                    step_bar.close()
            if bar is not None:
                bar.update(1)
            ordered = [(lab, runs[lab]) for lab in labels if lab in runs]
            if ordered and label in runs:
                write_results_csv(results_path, ordered)
                for lab, r in ordered:  # each variant's checksum once, when it completed (or was kept)
                    if lab not in digests:
                        digests[lab] = _variant_digest(lab, r)
                write_text_atomic(stamp_path, json.dumps(
                    {"scenario_sha256": digest, "variants": {lab: digests[lab] for lab, _ in ordered}},
                    indent=1) + "\n")
    finally:
        if bar is not None:
            bar.close()
    if interrupted is not None:
        print(f"robopid run: interrupted ({interrupted_by}) during variant {interrupted!r}; results.csv holds "
              f"the {len(runs)} completed variant(s)" + (f", partial.csv the rows of {interrupted!r} so far"
                                                        if interrupted in partials else "")
              + "; continue with --resume", file=sys.stderr, flush=True)
    partial_path = out_dir / "partial.csv"
    if partials:
        names = next(iter(partials.values())).names
        write_results_csv(partial_path, [(lab, r) for lab, r in partials.items() if r.names == names])
    elif partial_path.exists():
        partial_path.unlink()  # stale: from a previous run

    ordered = [(lab, runs[lab]) for lab in labels if lab in runs]
    rows: list = []
    figures: list[Path] = []
    m = scenario.metrics
    if ordered:
        cols = _columns(ordered)
        if m.reference is not None:
            for lab, res in ordered:
                try:
                    rows += metrics_table(_columns([(lab, res)]), m.reference, joints=m.joints,
                                          disturbance_time=m.disturbance_time, signal=m.signal,
                                          torque=m.torque if any(n.startswith(m.torque + "[") for n in res.names)
                                          else None, tolerance=m.tolerance)
                except MetricsError as exc:
                    failures[f"metrics: {lab}"] = str(exc)
        from robopid.plots import plot_joint_responses, plot_torques

        fig = scenario.figures
        title = fig.title or scenario.name
        if interrupted is not None:  # Ctrl-C: leave quickly, no figures
            fig = FiguresSpec(responses=False, torques=False)
        try:
            if fig.responses:
                p = out_dir / "responses.png"
                plot_joint_responses(cols, p, joints=m.joints, reference=m.reference,
                                     disturbance_time=m.disturbance_time, title=title, prefix=m.signal, dpi=fig.dpi)
                figures.append(p)
            if fig.torques and any(n.startswith(m.torque + "[") for n in ordered[0][1].names):
                p = out_dir / "torques.png"
                plot_torques(cols, p, joints=m.joints, disturbance_time=m.disturbance_time, title=title,
                             prefix=m.torque, dpi=fig.dpi)
                figures.append(p)
        except MetricsError as exc:
            failures["metrics: figures"] = str(exc)
    summary = out_dir / "summary.md"
    write_text_atomic(summary, _summary(resolved, rows, failures, [lab for lab, _ in ordered], figures, out_dir,
                                         resumed, interrupted, partial_path if partials else None,
                                         interrupted_by))
    return RunReport(
        out_dir=out_dir,
        results_csv=results_path if ordered else None,
        summary_md=summary,
        figures=tuple(figures),
        metrics=tuple(rows),
        completed=tuple(lab for lab, _ in ordered),
        failures=_frozen(failures),
        resumed=resumed,
        interrupted=interrupted,
        partial_csv=partial_path if partials else None,
        interrupted_by=interrupted_by,
    )


