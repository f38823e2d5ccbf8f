"""run_scenario: every variant of a scenario through the executors, each completed variant into
the store at once, then metrics, figures and the summary."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from robopid.files import write_text_atomic
from robopid.scenario import (
    Problem,
    Scenario,
    ScenarioError,
    load_scenario,
    resolve_scenario,
)
from robopid.scenario.model import _frozen

from .executors import Outcome, default_workers, run_variants
from .jobs import variant_job
from .store import RunStore

__all__ = ["run_scenario", "RunReport", "EXIT_INTERRUPTED", "EXIT_TERMINATED", "EXIT_UNSTABLE"]

#: exit code of ``robopid run`` after Ctrl-C / SIGINT (the shell convention 128 + SIGINT)
EXIT_INTERRUPTED = 130
#: exit code of ``robopid run`` after SIGTERM (128 + 15)
EXIT_TERMINATED = 143
#: exit code of ``robopid run`` when every variant ran but one is unstable: the sampled-loop
#: analysis says so (Ms = inf at the communication step) or its response diverged
EXIT_UNSTABLE = 3


@dataclass(frozen=True)
class RunReport:
    """What `run_scenario` wrote and found.

    ``failures`` maps a failed variant's label to its error message; ``metrics`` holds
    `robopid.metrics.MetricsRow` for the variants that completed; ``unstable`` maps a variant's
    label to why it is unstable; ``warnings`` are the checks' warnings (also in summary.md).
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
    interrupted_variants: tuple[str, ...] = ()
    unstable: Mapping[str, str] = field(default_factory=lambda: _frozen({}))
    warnings: tuple[str, ...] = ()
    #: {joint: unit} of the metrics signal and torque as the FMUs declare them (None: rad, N·m)
    units: Mapping[int, str] | None = None
    torque_units: Mapping[int, str] | None = None

    @property
    def exit_code(self) -> int:
        """0 all completed; 1 a variant failed; 3 all ran but one is unstable; 130 / 143 after
        SIGINT / SIGTERM."""
        if self.interrupted is not None:
            return EXIT_TERMINATED if self.interrupted_by == "SIGTERM" else EXIT_INTERRUPTED
        if any(not k.startswith("metrics:") for k in self.failures):
            return 1
        return EXIT_UNSTABLE if self.unstable else 0


def run_scenario(scenario, out_dir, progress: bool = True, resume: bool = False, isolate: bool = True,
                 workers: int | None = None, force: bool = False) -> RunReport:
    """Run every variant of a scenario and write ``results.csv``, ``summary.md`` and figures.

    Parameters
    ----------
    scenario : Scenario or str or Path
        A parsed scenario or the path of a scenario file.
    out_dir : str or Path
        Output directory (created). It belongs to the scenario file that first wrote it: a
        folder holding another scenario file's results is refused unless ``force``.
    progress : bool
        Show tqdm progress bars on stderr (variants; with one worker on a terminal, steps too).
    resume : bool
        Keep the variants completed by a previous run of the *same* scenario file content
        (checked by its SHA-256 and each variant's checksum) and run only the others; each kept
        variant is named on stderr, in ``summary.md`` and in ``RunReport.resumed``.
    isolate : bool
        Simulate each variant in its own Python process (default): an FMU that crashes or
        cannot be instantiated twice in one process cannot affect the other variants.
    workers : int, optional
        Variants run at the same time (isolated runs only); default: the number of cores.
        Results are byte-identical whatever the number.
    force : bool
        Write into a folder that holds another scenario file's results.

    Returns
    -------
    RunReport
        Paths written, metrics rows, failures and unstable variants. A variant that fails does
        not stop the others: they complete and are written, the failure is listed in
        ``summary.md`` and ``exit_code`` is 1; rows recorded before an error go to ``partial.csv``.
        SIGINT / SIGTERM stop the run: the completed variants stay (``results.csv``,
        ``variants/``), the running ones' rows go to ``partial.csv``, ``summary.md`` says so and
        ``exit_code`` is 130 / 143. Every file is written atomically.

    Raises
    ------
    ScenarioError
        Before anything runs, for any problem of the scenario, its FMUs or the output folder.
    """
    from robopid.files import FolderInUse, folder_lock

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    resolved = resolve_scenario(scenario, require_binaries=True)
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        raise ScenarioError([Problem(str(scenario.path), "", f"workers = {workers!r}; expected an integer >= 1")])
    from robopid.profiles import robot_pid

    problems = robot_pid.limit_problems(resolved)  # before anything is created or locked
    if problems:
        raise ScenarioError(problems)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        lock = folder_lock(out_dir).__enter__()
    except FolderInUse as exc:
        raise ScenarioError([Problem(str(scenario.path), "", str(exc))]) from None
    try:
        store = RunStore.for_scenario(out_dir, scenario)
        store.check_owner(force)
        return _run(resolved, store, progress, resume, isolate, workers or default_workers())
    finally:
        lock.__exit__(None, None, None)


@dataclass
class _Progress:
    """The variants bar (and, with one worker on a terminal, a bar of the running variant's steps)."""

    name: str
    total: int
    done: int
    enabled: bool
    per_step: bool

    def __post_init__(self):
        self.bar = None
        self.step_bar = None
        self.running: list[str] = []
        if self.enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, desc=self.name, unit="variant", initial=self.done)

    def started(self, label: str) -> None:
        self.running.append(label)
        if self.bar is not None:
            self.bar.set_postfix_str(", ".join(self.running))

    def steps(self, label: str):
        if not (self.enabled and self.per_step and sys.stderr.isatty()):
            return None
        from tqdm import tqdm

        self.step_bar = tqdm(total=1, desc=f"  {label}", unit="step", leave=False)

        def callback(k, n, bar=self.step_bar):
            bar.total = n
            bar.update(k - bar.n)
        return callback

    def ended(self, label: str) -> None:
        if label in self.running:
            self.running.remove(label)
        if self.step_bar is not None:
            self.step_bar.close()
            self.step_bar = None
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix_str(", ".join(self.running))

    def close(self) -> None:
        for bar in (self.step_bar, self.bar):
            if bar is not None:
                bar.close()


def _run(resolved, store: RunStore, progress: bool, resume: bool, isolate: bool, workers: int) -> RunReport:
    """run_scenario's work, with the output folder's lock held."""
    from robopid.profiles import robot_pid

    scenario = resolved.scenario
    labels = [v.label for v in scenario.variants]
    index = {label: k for k, label in enumerate(labels, start=1)}
    runs: dict = store.kept_for_resume() if resume else {}
    store.start(resume)
    resumed = tuple(label for label in labels if label in runs)
    for label in resumed:
        print(f"robopid run: variant {label!r} already completed in {store.out_dir} (--resume): skipped",
              file=sys.stderr, flush=True)
    warnings = robot_pid.preflight(resolved)
    for line in warnings:
        print(f"robopid run: warning: {line}", file=sys.stderr, flush=True)
    failures: dict[str, str] = {}
    partials: dict = {}
    interrupted: list[str] = []
    interrupted_by = "SIGINT"
    todo = [label for label in labels if label not in runs]
    bars = _Progress(scenario.name, len(labels), len(resumed), progress, per_step=workers == 1 or not isolate)

    def on_outcome(outcome: Outcome) -> None:
        if outcome.status == "done":
            runs[outcome.label] = outcome.results
            store.save_variant(index[outcome.label], outcome.label, outcome.results)
        elif outcome.status == "failed":
            failures[outcome.label] = outcome.message
        else:
            interrupted.append(outcome.label)
        if outcome.partial is not None and len(outcome.partial):
            partials[outcome.label] = outcome.partial
        bars.ended(outcome.label)

    try:
        run_variants([variant_job(resolved, label) for label in todo], on_outcome, workers=workers,
                     isolate=isolate, on_start=bars.started, progress_for=bars.steps)
    except KeyboardInterrupt as exc:  # SIGINT/SIGTERM: keep what is complete; the running ones' rows -> partial.csv
        interrupted_by = getattr(exc, "signal_name", "SIGINT")
        if not interrupted:
            interrupted.append(next((label for label in todo if label not in runs and label not in failures),
                                    todo[-1] if todo else ""))
    finally:
        bars.close()
    interrupted.sort(key=lambda label: index.get(label, 0))
    if interrupted:
        which = ", ".join(repr(label) for label in interrupted)
        print(f"robopid run: interrupted ({interrupted_by}) during variant{'s' if len(interrupted) > 1 else ''} "
              f"{which}; results.csv holds the {len(runs)} completed variant(s)"
              + (", partial.csv the rows recorded so far" if any(label in partials for label in interrupted) else "")
              + "; continue with --resume", file=sys.stderr, flush=True)
    ordered = [(label, runs[label]) for label in labels if label in runs]
    results_path = store.write_results(ordered)
    partial_path = store.write_partial({label: partials[label] for label in labels if label in partials})
    return _report(resolved, store, ordered, failures, resumed, interrupted, interrupted_by, partial_path,
                   results_path, warnings)


def _report(resolved, store, ordered, failures, resumed, interrupted, interrupted_by, partial_path, results_path,
            warnings) -> RunReport:
    """Metrics, figures and summary.md of the completed variants; the RunReport."""
    from robopid.profiles import robot_pid
    from robopid.reports.summary import summary_markdown

    rows, figures, unstable = [], [], {}
    units, torque_units = robot_pid.metric_units(resolved)
    if ordered:
        rows, figures, problems, unstable = robot_pid.analyse(resolved, ordered, store.out_dir,
                                                             figures=not interrupted, units=(units, torque_units))
        failures.update(problems)
    summary = store.out_dir / "summary.md"
    interrupted_label = interrupted[0] if interrupted else None
    write_text_atomic(summary, summary_markdown(
        resolved, rows, failures, [label for label, _ in ordered], figures, store.out_dir, resumed,
        interrupted_label, partial_path, interrupted_by, interrupted_variants=tuple(interrupted), unstable=unstable,
        warnings=warnings, units=units, torque_units=torque_units, tuning=robot_pid.tuning_lines(resolved)))
    return RunReport(
        out_dir=store.out_dir, results_csv=results_path, summary_md=summary, figures=tuple(figures),
        metrics=tuple(rows), completed=tuple(label for label, _ in ordered), failures=_frozen(failures),
        resumed=resumed, interrupted=interrupted_label, partial_csv=partial_path, interrupted_by=interrupted_by,
        interrupted_variants=tuple(interrupted), unstable=_frozen(unstable), warnings=tuple(warnings),
        units=units, torque_units=torque_units)
