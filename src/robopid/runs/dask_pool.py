"""The pool interface of :class:`robopid.runs.pool.LocalPool` on a Dask cluster (:class:`DaskPool`).

Without a scheduler address the pool starts a ``distributed.LocalCluster`` of ``workers``
processes with one thread each (closed at the end, with its folders); with one it connects a
``Client`` to that scheduler and leaves the cluster running. Every Dask worker keeps one
:class:`~robopid.cosim.fmu.InstanceCache` (a worker plugin; freed when the worker closes).

A task exception is a "failed" result, not retried. A worker lost under a job (crash, SIGKILL):
the job is started once more, on another worker, and is "failed" if that worker is lost too.
The pool counts the *starts* of each job on the scheduler (a job records its start there before it
runs, and a third start returns at once as lost): Dask's own count (``allowed-failures``) also
counts the jobs that only waited on a lost worker. The local cluster's scheduler is given a
large ``allowed-failures`` for that reason; a scheduler started by hand keeps its own (default 3).
Jobs and values go through Dask's own serialization (the pool has no control over it on a remote
cluster); the workers import the task by its ``"module:function"`` name, and the scheduler (which
unpickles the task graph) and the workers need this package on their path.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
import uuid
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from distributed.diagnostics.plugin import WorkerPlugin
from distributed.scheduler import KilledWorker

from robopid import interrupts

from .executors import SINGLE_THREAD_ENV
from .pool import (
    DEFAULT_TASK,
    MAX_ATTEMPTS,
    PoolError,
    RunResult,
    check_task_spec,
    checked_result,
    failure_text,
    load_task,
)

__all__ = ["DaskPool", "InstanceCachePlugin", "QUIET_WORKER_CONFIG", "quiet_worker_env", "worker_settings"]

#: Attribute of a ``distributed.Worker`` that holds its InstanceCache.
CACHE_ATTRIBUTE = "robopid_instance_cache"
PLUGIN_NAME = "robopid-instance-cache"
#: Scheduler setting of the local cluster: the pool, not Dask, ends a job after MAX_ATTEMPTS
#: lost workers (Dask counts every job assigned to a lost worker, also one that had not started).
SCHEDULER_CONFIG = {"distributed.scheduler.allowed-failures": 10 * MAX_ATTEMPTS}
#: Worker settings of the local cluster (docs/campaigns.md, "Dask"): a Dask worker's periodic
#: callbacks (the statistical profiler every 10 ms, the event-loop tick every 20 ms, the memory
#: and system monitors) take the GIL from the thread that steps the FMUs, which calls into
#: ctypes at every FMI call: with Dask's defaults a run stepped 10-20 % slower than in a local
#: pool worker, with these as fast (benchmarks/bench_campaign.py). Give the workers of a
#: cluster started by hand the same settings (environment variables in the docs).
QUIET_WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def quiet_worker_env() -> dict[str, str]:
    """:data:`QUIET_WORKER_CONFIG` as the environment variables of ``dask worker`` processes
    started by hand (``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``, ...)."""
    return {"DASK_" + key.upper().replace(".", "__").replace("-", "_"): str(value)
            for key, value in QUIET_WORKER_CONFIG.items()}


def worker_settings(dask_worker=None) -> dict:
    """What a worker runs with (``client.run(worker_settings)``): {setting: value} of
    :data:`QUIET_WORKER_CONFIG`, and whether its profiler's periodic callback exists."""
    import dask

    settings = {key: dask.config.get(key) for key in QUIET_WORKER_CONFIG}
    settings["profiler running"] = "profile" in getattr(dask_worker, "periodic_callbacks", {})
    return settings


def _worker_cache():  # runs on a Dask worker
    from distributed import get_worker

    from robopid.cosim.fmu import InstanceCache

    worker = get_worker()
    cache = getattr(worker, CACHE_ATTRIBUTE, None)
    if cache is None:  # the plugin's setup has not run (yet): same thing
        cache = InstanceCache()
        setattr(worker, CACHE_ATTRIBUTE, cache)
    return worker, cache


def _start_counters():
    """``(note_start(key), note_end(key), forget(keys))`` to run on the scheduler (made here, so
    that they travel by value). Per job: how often it started and how often it ended (returned);
    a start without an end is a worker lost under the job. A job whose result was lost with its
    worker after it ended is computed again by Dask: that is not held against it."""

    def note_start(key, dask_scheduler=None):
        counts = dask_scheduler.__dict__.setdefault("robopid_job_starts", {}).setdefault(key, [0, 0])
        lost = counts[0] - counts[1]
        counts[0] += 1
        return lost + 1  # this attempt

    def note_end(key, dask_scheduler=None):
        counts = dask_scheduler.__dict__.setdefault("robopid_job_starts", {}).setdefault(key, [0, 0])
        counts[1] += 1

    def forget(keys, dask_scheduler=None):
        starts = dask_scheduler.__dict__.get("robopid_job_starts", {})
        lost = {}
        for key in keys:
            started, ended = starts.pop(key, (0, 0))
            lost[key] = started - ended  # workers lost under the job
        return lost

    return note_start, note_end, forget


_NOTE_START, _NOTE_END, _FORGET_STARTS = _start_counters()


def _run_job(task_spec: str, job: Mapping):  # runs on a Dask worker
    """``(status, value, arrays, message, worker address, attempt)`` of one job; status "lost"
    when its workers were lost under it MAX_ATTEMPTS times already (it is not run again)."""
    from distributed import get_client

    worker, cache = _worker_cache()
    client, key = get_client(), worker.get_current_task()
    attempt = client.run_on_scheduler(_NOTE_START, key)
    if attempt > MAX_ATTEMPTS:
        client.run_on_scheduler(_NOTE_END, key)
        return "lost", None, None, "", worker.address, attempt - 1
    try:
        return _run_task(task_spec, job, cache, worker.address, attempt)
    finally:
        client.run_on_scheduler(_NOTE_END, key)


def _run_task(task_spec, job, cache, address, attempt):  # runs on a Dask worker
    try:
        value, arrays = checked_result(*load_task(task_spec)(job, cache))  # as in the local pool
        return "done", value, arrays, "", address, attempt
    except Exception as exc:  # noqa: BLE001 - the job's failure; the worker lives on
        return "failed", None, None, failure_text(exc), address, attempt


def _path_preload() -> str:
    """Worker preload (script text): this package first on ``sys.path``.

    A local cluster's workers are spawned with this process's ``sys.path``, where an FMU run in
    this process has put its ``resources/`` folder first (pythonfmu does), whose partial copy of
    the package would otherwise shadow it in the worker.
    """
    import robopid

    root = str(Path(robopid.__file__).resolve().parents[1])
    return f"import sys; sys.path.insert(0, {root!r})"


class InstanceCachePlugin(WorkerPlugin):
    """Gives each Dask worker an InstanceCache and frees its FMU instances when the worker closes."""

    name = PLUGIN_NAME

    def setup(self, worker):
        from robopid.cosim.fmu import InstanceCache

        if getattr(worker, CACHE_ATTRIBUTE, None) is None:
            setattr(worker, CACHE_ATTRIBUTE, InstanceCache())

    def teardown(self, worker):
        cache = getattr(worker, CACHE_ATTRIBUTE, None)
        if cache is not None:
            cache.close()


def _resource_tracker_pid():
    from multiprocessing import resource_tracker

    return getattr(getattr(resource_tracker, "_resource_tracker", None), "_pid", None)


#: Local clusters of this process alive now, and whether multiprocessing's resource tracker was
#: started for the first of them (then the last one to close stops it: stopping it while another
#: cluster's workers still hold its pipe would wait for them forever).
_local_clusters = {"alive": 0, "own_tracker": False}
_local_clusters_lock = threading.Lock()


def _cluster_started() -> None:
    with _local_clusters_lock:
        if _local_clusters["alive"] == 0:
            _local_clusters["own_tracker"] = _resource_tracker_pid() is None
        _local_clusters["alive"] += 1


def _cluster_closed() -> None:
    with _local_clusters_lock:
        _local_clusters["alive"] -= 1
        if _local_clusters["alive"] == 0 and _local_clusters["own_tracker"]:
            _local_clusters["own_tracker"] = False
            _stop_resource_tracker()


def _stop_resource_tracker() -> None:
    """End multiprocessing's resource-tracker process (started for the local cluster's workers;
    it would otherwise live as long as this process). Private API of CPython 3.8+: best effort."""
    from multiprocessing import resource_tracker

    stop = getattr(getattr(resource_tracker, "_resource_tracker", None), "_stop", None)
    if stop is not None:
        try:
            stop()
        except Exception:  # noqa: BLE001 - it ends with this process anyway
            pass


class DaskPool:
    """``task`` on JSON jobs on a Dask cluster; the interface of `robopid.runs.pool.LocalPool`.

    Parameters
    ----------
    workers : int
        Worker processes of the local cluster (ignored with ``scheduler_address``).
    task : str
        ``"module:function"``, importable on every worker.
    scheduler_address : str, optional
        ``"tcp://host:port"`` of a running scheduler; default: a local cluster of this pool.
    """

    def __init__(self, workers: int = 1, task: str = DEFAULT_TASK, scheduler_address: str | None = None,
                 stop_timeout_s: float = 10.0):
        if not isinstance(workers, int) or workers < 1:
            raise PoolError(f"workers = {workers!r}; expected an integer >= 1")
        check_task_spec(task)
        self.workers = workers
        self.task = task
        self.scheduler_address = scheduler_address
        self.stop_timeout_s = float(stop_timeout_s)
        self._client = None
        self._cluster = None
        self._tmp_root: str | None = None
        self._worker_ids: dict[str, int] = {}
        self._counted = False

    def __enter__(self) -> "DaskPool":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        """Start the local cluster (or connect to the scheduler) and install the worker plugin."""
        if self._client is not None:
            return
        import dask
        from distributed import Client, LocalCluster

        try:
            if self.scheduler_address is None:
                _cluster_started()
                self._counted = True
                self._tmp_root = tempfile.mkdtemp(prefix="robopid-dask-")
                worker_tmp = os.path.join(self._tmp_root, "tmp")
                os.mkdir(worker_tmp)
                env = {k: os.environ.get(k, v) for k, v in SINGLE_THREAD_ENV.items()}
                env["TMPDIR"] = worker_tmp
                # read when the cluster is made (its nannies hand this process's configuration to
                # the worker processes); the scheduler's scratch folder too goes into the pool's folder
                with dask.config.set({**SCHEDULER_CONFIG, **QUIET_WORKER_CONFIG, "temporary-directory": self._tmp_root}):
                    # no dashboard; the scheduler's HTTP server (health, metrics) on a free port of
                    # localhost, not on 8787 of every interface (taken by a second cluster: a warning)
                    self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                                 dashboard_address=None, local_directory=self._tmp_root, env=env,
                                                 preload=[_path_preload()],
                                                 scheduler_kwargs={"dashboard": False,
                                                                   "dashboard_address": "127.0.0.1:0"})
                self._client = Client(self._cluster)
            else:
                self._client = Client(self.scheduler_address, timeout=30)
            self._client.register_plugin(InstanceCachePlugin(), name=PLUGIN_NAME)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Close the client and the local cluster (its workers and folders). Idempotent."""
        with interrupts.interruptible(deferred=True):  # a second Ctrl-C must not abandon the workers
            try:
                if self._client is not None:
                    client, self._client = self._client, None
                    try:
                        client.close(timeout=self.stop_timeout_s)
                    except Exception:  # noqa: BLE001 - the cluster is closed next anyway
                        pass
                if self._cluster is not None:
                    cluster, self._cluster = self._cluster, None
                    cluster.close(timeout=self.stop_timeout_s)
                if self._counted:  # the tracker its multiprocessing started: no child left
                    self._counted = False
                    _cluster_closed()
            finally:
                interrupts.clear()
                if self._tmp_root is not None:
                    shutil.rmtree(self._tmp_root, ignore_errors=True)
                    self._tmp_root = None

    def _worker_id(self, address: str) -> int:
        return self._worker_ids.setdefault(address, len(self._worker_ids))

    @staticmethod
    def _lost(index: int, attempts: int, detail: str) -> str:
        return (f"WorkerDied: the Dask worker was lost while running job {index}, on each of {attempts} "
                f"attempts{detail}")

    def run(self, jobs: Sequence[Mapping], on_result: Callable[[RunResult], None]) -> None:
        """Run every job (indexed by position); ``on_result`` in this thread as each ends.

        On KeyboardInterrupt (SIGINT, SIGTERM) the jobs not ended are cancelled and the pool
        closed (a local cluster's workers end), then it is re-raised.
        """
        from distributed import as_completed

        self.start()
        client = self._client
        futures = {}
        try:
            with interrupts.interruptible():
                run_id = uuid.uuid4().hex[:12]
                for index, job in enumerate(jobs):
                    future = client.submit(_run_job, self.task, job, pure=False, retries=0,
                                           key=f"robopid-job-{run_id}-{index}")
                    futures[future.key] = (index, future)
                for future, outcome in as_completed([f for _, f in futures.values()], with_results=True,
                                                    raise_errors=False):
                    index = futures[future.key][0]
                    if future.status == "finished":
                        status, value, arrays, message, address, attempts = outcome
                        if status == "lost":
                            status, message = "failed", self._lost(index, attempts, "")
                        on_result(RunResult(index, status, value=value, arrays=arrays, message=message,
                                            attempts=attempts, worker=self._worker_id(address)))
                    else:
                        exc = outcome if isinstance(outcome, BaseException) else future.exception()
                        attempts = client.run_on_scheduler(_FORGET_STARTS, [future.key]).get(future.key, 0)
                        message = (self._lost(index, attempts, f" ({failure_text(exc)})")
                                   if isinstance(exc, KilledWorker) else failure_text(exc))
                        on_result(RunResult(index, "failed", message=message, attempts=attempts))
                    future.release()
                client.run_on_scheduler(_FORGET_STARTS, list(futures))
        except BaseException:
            with interrupts.interruptible(deferred=True):
                try:
                    client.cancel([f for _, f in futures.values()], force=True)
                except Exception:  # noqa: BLE001 - closing follows
                    pass
                interrupts.clear()
            self.close()
            raise
