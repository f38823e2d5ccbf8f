"""run_campaign: every run of a campaign through a pool of long-lived workers (local or Dask),
each finished run into the table at once, then the worst runs' traces, the maps and summary.md.

The output folder (docs/campaigns.md):

* ``runs.csv``: one row per run (:mod:`robopid.campaign.table`);
* ``traces/NNNN-<label>.csv``: the full signals of the runs ``[traces]`` selects, in the results
  file format (docs/architecture.md);
* ``summary.md`` and the PNG maps (:mod:`robopid.reports.maps`);
* ``.robopid-campaign.json``: the campaign and scenario files and their SHA-256 (what ``--resume``
  and the ownership check read).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from robopid import interrupts
from robopid.files import file_sha256, foreign_folder, read_manifest, write_text_atomic

from .measure import AGGREGATE_METRICS, PER_JOINT_METRICS, STATUSES, measure_spec
from .table import RunTable

__all__ = ["run_campaign", "CampaignReport", "MANIFEST_NAME", "TASK"]

MANIFEST_NAME = ".robopid-campaign.json"
MANIFEST_FORMAT = "robopid-campaign/1"
#: The worker task of a campaign run (robopid.runs.pool: "module:function").
TASK = "robopid.campaign.measure:simulate_and_measure"


@dataclass(frozen=True)
class CampaignReport:
    """What `run_campaign` wrote: the table, the summary and figures, the counts by status."""

    out_dir: Path
    table: Path
    summary_md: Path
    figures: tuple[Path, ...]
    rows: tuple = ()
    counts: dict = field(default_factory=dict)
    resumed: int = 0
    interrupted_by: str | None = None
    wall_time_s: float = 0.0
    #: the master's step loops of the runs of this call, summed, s (measured in the workers)
    stepping_time_s: float = 0.0

    @property
    def exit_code(self) -> int:
        """0 every run done; 1 a run failed; 3 none failed but one diverged or is unstable by the
        analysis; 130 / 143 after SIGINT / SIGTERM (every finished run kept)."""
        if self.interrupted_by is not None:
            return 143 if self.interrupted_by == "SIGTERM" else 130
        if self.counts.get("failed"):
            return 1
        if self.counts.get("diverged") or any(row.get("unstable") for row in self.rows):
            return 3
        return 0


def table_columns(campaign, points, joints) -> list[str]:
    """The run table's columns: index, label, sample, seed, the varied values, status, the
    analysis (λ, h, Ms, Mn), the metrics, the per-joint metrics, message."""
    varied = list(points[0].values) if points else []
    columns = ["index", "label", "sample", "seed", *varied, "status", "unstable", "lambda_s", "step_s",
               "ms_sampled", "ms_ideal", "mn", *AGGREGATE_METRICS, "settled"]
    columns += [f"{name}[{j}]" for name in PER_JOINT_METRICS for j in joints]
    columns += ["attempts", "message"]
    return columns


def _joints(resolved) -> list[int]:
    from robopid.profiles.robot_pid import signal_units

    spec = resolved.scenario.metrics
    if spec.joints:
        return list(spec.joints)
    return sorted(signal_units(resolved, spec.signal))


class _Figures:
    """λ, h, Ms and Mn of a job, computed once per (λ, h).

    :meth:`prefetch` computes them for a list of jobs in a background thread, while the pool's
    workers start (the analysis imports scipy.optimize, about a second, which would otherwise
    take a core from the workers when the first run ends). A figure the thread has not made (or
    could not: the error is raised here) is computed in the calling thread.
    """

    def __init__(self):
        self.cache: dict = {}
        self._thread = None

    @staticmethod
    def _key(job):
        from robopid.profiles.robot_pid import controller_lambda

        component, lam = controller_lambda(job)
        if component is None:
            return None
        multiple = next(int(c["step_multiple"]) for c in job["components"] if c["name"] == component)
        return lam, float(job["experiment"]["step"]) * multiple

    def prefetch(self, jobs) -> None:
        import threading

        keys = list(dict.fromkeys(k for k in map(self._key, jobs) if k is not None))

        def compute() -> None:
            from robopid.profiles.robot_pid import loop_figures

            for key in keys:
                try:
                    self.cache.setdefault(key, loop_figures(*key))
                except Exception:  # noqa: BLE001 - raised again, in the caller's thread, by __call__
                    return

        self._thread = threading.Thread(target=compute, name="robopid-campaign-analysis", daemon=True)
        self._thread.start()

    def __call__(self, job) -> dict:
        from robopid.profiles.robot_pid import loop_figures

        key = self._key(job)
        if key is None:
            return {}
        if key not in self.cache and self._thread is not None:
            self._thread.join()
        if key not in self.cache:
            self.cache[key] = loop_figures(*key)
        figures = self.cache[key]
        return {"lambda_s": key[0], "step_s": key[1], "ms_sampled": figures["ms"], "ms_ideal": figures["ms_ideal"],
                "mn": figures["mn"]}


def _refuse(campaign, message: str):
    from robopid.scenario import Problem

    from .model import CampaignError

    raise CampaignError([Problem(str(campaign.path), "", message)])


def _check_owner(out_dir: Path, campaign, force: bool) -> dict:
    """The previous manifest; refuse a folder that holds another campaign file's runs (unless forced)."""
    previous = read_manifest(out_dir / MANIFEST_NAME)
    if not force:
        problem = foreign_folder(out_dir, previous, previous.get("campaign_file"), str(Path(campaign.path).resolve()),
                                 out_dir / "runs.csv", "runs", "campaign file", "campaign")
        if problem:
            _refuse(campaign, problem)
    return previous


def run_campaign(campaign, out_dir, *, workers: int | None = None, executor: str = "local",
                 scheduler_address: str | None = None, resume: bool = False, force: bool = False,
                 progress: bool = True, figures: bool = True) -> CampaignReport:
    """Run a campaign (a :class:`robopid.campaign.Campaign` or the path of its file).

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created); it belongs to the campaign file that first wrote it.
    workers : int, optional
        Worker processes (default: the number of cores). Any number gives the same table.
    executor : "local" or "dask"
        Long-lived local worker processes, or a Dask cluster (``scheduler_address``, or a
        LocalCluster of ``workers`` processes when None).
    resume : bool
        Keep the rows of an earlier run of the same campaign and scenario files (by SHA-256) and
        run only the missing and the failed ones.
    figures : bool
        Draw the maps and plots (summary.md and the table are always written).

    Returns
    -------
    CampaignReport
        SIGINT / SIGTERM end the campaign with every finished run in the table, the summary
        written and ``exit_code`` 130 / 143.

    Raises
    ------
    CampaignError
        Before anything runs, for a bad campaign file, its scenario or the output folder.
    """
    from robopid.files import FolderInUse, folder_lock

    from . import load_campaign, run_points

    if not hasattr(campaign, "axes"):
        campaign = load_campaign(campaign)
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        _refuse(campaign, f"workers = {workers!r}; expected an integer >= 1")
    if executor not in ("local", "dask"):
        _refuse(campaign, f"executor = {executor!r}; expected 'local' or 'dask'")
    points = run_points(campaign)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        lock = folder_lock(out_dir).__enter__()
    except FolderInUse as exc:
        _refuse(campaign, str(exc))
    try:
        previous = _check_owner(out_dir, campaign, force)
        return _run(campaign, points, out_dir, previous, workers, executor, scheduler_address, resume, progress,
                    figures)
    finally:
        lock.__exit__(None, None, None)


class _Bar:
    """Runs done and failed, with an ETA (tqdm on stderr)."""

    def __init__(self, name: str, total: int, done: int, enabled: bool):
        self.bar = None
        self.counts = dict.fromkeys(STATUSES, 0)
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, desc=name, unit="run", dynamic_ncols=True)

    def update(self, status: str) -> None:
        self.counts[status] = self.counts.get(status, 0) + 1
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(diverged=self.counts["diverged"], failed=self.counts["failed"], refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _run(campaign, points, out_dir: Path, previous: dict, workers, executor, scheduler_address, resume,
         progress, figures) -> CampaignReport:
    from robopid.runs.executors import default_workers
    from robopid.runs.pool import make_pool

    started = time.perf_counter()
    resolved = campaign.resolved
    joints = _joints(resolved)
    columns = table_columns(campaign, points, joints)
    table = RunTable(out_dir, columns)
    digests = {"campaign_sha256": file_sha256(campaign.path), "scenario_sha256": file_sha256(campaign.scenario_path)}
    kept: dict = {}
    if resume:
        if {k: previous.get(k) for k in digests} != digests:
            _refuse(campaign, f"cannot resume in {out_dir}: its runs come from another version of this campaign or "
                    "its scenario file (or none); run without --resume")
        kept = {i: row for i, row in table.read_previous().items() if row.get("status") in ("done", "diverged")}
    write_text_atomic(out_dir / MANIFEST_NAME, json.dumps({
        "format": MANIFEST_FORMAT, "campaign_file": str(Path(campaign.path).resolve()),
        "scenario_file": str(Path(campaign.scenario_path).resolve()), **digests, "runs": len(points)},
        indent=1) + "\n")
    table.start({p.index: kept[p.index] for p in points if p.index in kept})
    traces_dir = out_dir / "traces"
    for old in traces_dir.glob("*.csv") if traces_dir.is_dir() else ():
        old.unlink()
    if kept:
        print(f"robopid campaign: {len(kept)} of {len(points)} runs already in {table.path} (--resume): skipped",
              file=sys.stderr, flush=True)
    workers = workers or default_workers()
    todo = [p for p in points if p.index not in kept]
    jobs = [_job(campaign, point) for point in todo]
    figures_of = _Figures()
    figures_of.prefetch(jobs)
    bar = _Bar(campaign.name, len(points), len(kept), progress)
    interrupted_by = None
    traces: dict = {}
    stepping_s = 0.0

    def on_result(result) -> None:
        nonlocal stepping_s
        point = todo[result.index]
        value = dict(result.value or {})
        stepping_s += float(value.get("stepping_wall_s") or 0.0)
        if result.status != "done":  # the worker died twice, or the task could not run
            value = {"status": "failed", "message": result.message}
        row = {"index": point.index, "label": point.label, "sample": point.sample, "seed": point.seed,
               **point.values, **figures_of(jobs[result.index]), **value, "attempts": result.attempts}
        # diverged, or the sampled loop is not stable by the analysis (Ms not finite)
        row["unstable"] = row["status"] == "diverged" or ("ms_sampled" in row and not math.isfinite(row["ms_sampled"]))
        table.append({k: v for k, v in row.items() if k in columns})
        bar.update(row["status"])

    try:
        with interrupts.interruptible():
            with make_pool(executor, workers, TASK, scheduler_address=scheduler_address) as pool:
                if jobs:
                    pool.run(jobs, on_result)
                traces = _keep_traces(campaign, points, table, pool)
    except KeyboardInterrupt as exc:
        interrupted_by = interrupts.as_run_interrupted(exc).signal_name
        print(f"robopid campaign: interrupted ({interrupted_by}); {table.path} holds the {len(table.rows)} finished "
              "run(s); continue with --resume", file=sys.stderr, flush=True)
    finally:
        bar.close()
        table.finish()
    report = _report(campaign, points, out_dir, table, traces, len(kept), interrupted_by,
                     time.perf_counter() - started, joints, figures)
    return dataclasses.replace(report, stepping_time_s=stepping_s)


def _job(campaign, point, keep_trace: bool = False) -> dict:
    """The worker's job of a run point: the point's job (robopid.campaign.job) and what to measure."""
    from . import campaign_job

    job = campaign_job(campaign, point)
    job["measure"] = measure_spec(campaign.resolved.scenario.metrics, campaign.metrics.divergence_bound, keep_trace)
    return job


def _keep_traces(campaign, points, table: RunTable, pool) -> dict:
    """Run again, with their signals kept, the runs ``[traces]`` selects (the worst ``keep_worst``
    finished runs by its metric, and the first diverged one); write ``traces/NNNN-label.csv``.
    A run's signals depend on its job only, so they are those of the run in the table.
    Returns {index: Results} in the order of ``select_traces`` (worst first)."""
    from robopid.cosim.recorders import Results
    from robopid.results import write_results_csv
    from robopid.untrusted import safe_path_component

    chosen = select_traces(table.rows, campaign.traces.by, campaign.traces.keep_worst)
    if not chosen:
        return {}
    by_index = {p.index: p for p in points}
    jobs = [_job(campaign, by_index[index], keep_trace=True) for index in chosen]
    found: dict = {}

    def on_result(result) -> None:
        if result.arrays is not None:
            a = result.arrays
            found[chosen[result.index]] = Results(a["time"], [str(n) for n in a["names"]], a["values"])

    pool.run(jobs, on_result)
    folder = table.path.parent / "traces"
    folder.mkdir(exist_ok=True)
    for index in chosen:
        if index in found:
            label = by_index[index].label
            write_results_csv(folder / f"{index:04d}-{safe_path_component(label, 'run')}.csv", [(label, found[index])])
    return {index: found[index] for index in chosen if index in found}  # worst first, not in finishing order


def select_traces(rows: dict, by: str, keep_worst: int) -> list[int]:
    """Indices of the runs whose traces are kept: the ``keep_worst`` finished runs with the
    largest ``by`` (a run without a value counts as worst, e.g. one that did not settle), then
    the first diverged run, in table order."""
    done = [row for row in rows.values() if row.get("status") == "done"]
    worst_first = sorted(done, key=lambda r: (-(math.inf if r.get(by) is None else float(r[by])), r["index"]))
    chosen = [row["index"] for row in worst_first[:max(0, keep_worst)]]
    diverged = sorted(row["index"] for row in rows.values() if row.get("status") == "diverged")
    if diverged and keep_worst > 0:
        chosen.append(diverged[0])
    return chosen


def _report(campaign, points, out_dir, table, traces, resumed, interrupted_by, wall_time_s, joints,
            draw: bool = True) -> CampaignReport:
    from robopid.reports.campaign_summary import campaign_summary

    rows = [table.rows[p.index] for p in points if p.index in table.rows]
    counts = {status: sum(1 for r in rows if r.get("status") == status) for status in STATUSES}
    figures: list = []
    problems: list[str] = []
    if rows and interrupted_by is None and draw:
        from robopid.reports.maps import campaign_figures  # matplotlib: only to draw

        figures, problems = campaign_figures(campaign, rows, traces, out_dir, joints)
    summary = out_dir / "summary.md"
    write_text_atomic(summary, campaign_summary(campaign, points, rows, counts, figures, problems, out_dir,
                                                resumed=resumed, interrupted_by=interrupted_by,
                                                wall_time_s=wall_time_s, traces=sorted(traces)))
    return CampaignReport(out_dir=out_dir, table=table.path, summary_md=summary, figures=tuple(figures),
                          rows=tuple(rows), counts=counts, resumed=resumed, interrupted_by=interrupted_by,
                          wall_time_s=wall_time_s)
