"""The pool interface of :class:`robopid.runs.pool.LocalPool` on a Dask cluster (:class:`DaskPool`).

Without a scheduler address the pool starts a ``distributed.LocalCluster`` of ``workers``
processes with one thread each (closed at the end, with its folders); with one it connects a
``Client`` to that scheduler and leaves the cluster running. Every Dask worker keeps one
:class:`~robopid.cosim.fmu.InstanceCache` (a worker plugin; freed when the worker closes).

A task exception is a "failed" result, not retried. A worker lost under a job (crash, SIGKILL):
the scheduler starts the job once more elsewhere and gives up after that (its
``distributed.scheduler.allowed-failures`` = 1 and ``worker-saturation`` = 1.0, see
:data:`SCHEDULER_CONFIG`: set here for the local cluster; a scheduler started by hand needs
``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=1`` and
``DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION=1.0`` in its environment). Jobs and
values go through Dask's own serialization (the pool has no control over it on a remote cluster);
the workers import the task by its ``"module:function"`` name.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import uuid
from pathlib import Path
from collections.abc import Callable, Mapping, Sequence

from distributed.diagnostics.plugin import WorkerPlugin
from distributed.scheduler import KilledWorker

from robopid import interrupts

from .executors import SINGLE_THREAD_ENV
from .pool import DEFAULT_TASK, MAX_ATTEMPTS, PoolError, RunResult, failure_text, load_task, load_task_spec_shape

__all__ = ["DaskPool", "InstanceCachePlugin"]

#: Attribute of a ``distributed.Worker`` that holds its InstanceCache.
CACHE_ATTRIBUTE = "robopid_instance_cache"
PLUGIN_NAME = "robopid-instance-cache"
#: Scheduler settings of the local cluster. allowed-failures: a job is started again once after
#: its worker was lost, then failed (KilledWorker). worker-saturation 1.0: a worker holds only the
#: job it runs (with more queued on it, a lost worker would count against those jobs too).
SCHEDULER_CONFIG = {"distributed.scheduler.allowed-failures": MAX_ATTEMPTS - 1,
                    "distributed.scheduler.worker-saturation": 1.0}


def _worker_cache():  # runs on a Dask worker
    from distributed import get_worker

    from robopid.cosim.fmu import InstanceCache

    worker = get_worker()
    cache = getattr(worker, CACHE_ATTRIBUTE, None)
    if cache is None:  # the plugin's setup has not run (yet): same thing
        cache = InstanceCache()
        setattr(worker, CACHE_ATTRIBUTE, cache)
    return worker, cache


def _run_job(task_spec: str, job: Mapping):  # runs on a Dask worker
    """``(status, value, arrays, message, worker address)`` of one job."""
    import numpy as np

    worker, cache = _worker_cache()
    try:
        value, arrays = load_task(task_spec)(job, cache)
        value = json.loads(json.dumps(value))  # JSON data only, as in the local pool
        if arrays is not None:
            arrays = {str(k): np.asarray(v) for k, v in arrays.items()}
        return "done", value, arrays, "", worker.address
    except Exception as exc:  # noqa: BLE001 - the job's failure; the worker lives on
        return "failed", None, None, failure_text(exc), worker.address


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


def _suspicious(keys, dask_scheduler=None):  # runs on the scheduler
    """How often each task's worker was lost under it (attempts = 1 + that)."""
    return {key: (dask_scheduler.tasks[key].suspicious if key in dask_scheduler.tasks else 0) for key in keys}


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
        load_task_spec_shape(task)
        self.workers = workers
        self.task = task
        self.scheduler_address = scheduler_address
        self.stop_timeout_s = float(stop_timeout_s)
        self._client = None
        self._cluster = None
        self._tmp_root: str | None = None
        self._worker_ids: dict[str, int] = {}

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
                self._tmp_root = tempfile.mkdtemp(prefix="robopid-dask-")
                worker_tmp = os.path.join(self._tmp_root, "tmp")
                os.mkdir(worker_tmp)
                env = {k: os.environ.get(k, v) for k, v in SINGLE_THREAD_ENV.items()}
                env["TMPDIR"] = worker_tmp
                # read when the scheduler is made; its scratch folder too goes into the pool's folder
                with dask.config.set({**SCHEDULER_CONFIG, "temporary-directory": self._tmp_root}):
                    self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                                 dashboard_address=None, local_directory=self._tmp_root, env=env,
                                                 preload=[_path_preload()])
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
            finally:
                interrupts.clear()
                if self._tmp_root is not None:
                    shutil.rmtree(self._tmp_root, ignore_errors=True)
                    self._tmp_root = None

    def _worker_id(self, address: str) -> int:
        return self._worker_ids.setdefault(address, len(self._worker_ids))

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
                for future in as_completed([f for _, f in futures.values()]):
                    index = futures[future.key][0]
                    if future.status == "finished":
                        status, value, arrays, message, address = future.result()
                        attempts = 1 + client.run_on_scheduler(_suspicious, [future.key]).get(future.key, 0)
                        on_result(RunResult(index, status, value=value, arrays=arrays, message=message,
                                            attempts=attempts, worker=self._worker_id(address)))
                    else:
                        exc = future.exception()
                        lost = isinstance(exc, KilledWorker)
                        message = (f"WorkerDied: the Dask worker was lost while running job {index}, on each of "
                                   f"{MAX_ATTEMPTS} attempts ({failure_text(exc)})" if lost else failure_text(exc))
                        on_result(RunResult(index, "failed", message=message,
                                            attempts=MAX_ATTEMPTS if lost else 1))
                    future.release()
        except BaseException:
            with interrupts.interruptible(deferred=True):
                try:
                    client.cancel([f for _, f in futures.values()], force=True)
                except Exception:  # noqa: BLE001 - closing follows
                    pass
                interrupts.clear()
            self.close()
            raise
