"""A pool of long-lived worker processes for campaigns of many runs (:class:`LocalPool`).

Each worker is a ``python -c`` process (never multiprocessing, never a pickle) started once: it
imports a *task* ``"module:function"`` and keeps one :class:`~robopid.cosim.fmu.InstanceCache`,
so a run after the first pays neither process start, imports nor FMU instantiation. A job is
plain JSON data sent as one line on the worker's stdin; the task is called as
``task(job, cache) -> (value, arrays)`` (``value``: JSON-compatible dict; ``arrays``: dict of
numpy arrays or None); the value comes back as one JSON line on the worker's stdout, the arrays as
``.npz`` in the worker's private temporary folder (read with ``allow_pickle=False``).

Workers get the environment of :mod:`robopid.runs.executors`: one BLAS/OpenMP thread
(``SINGLE_THREAD_ENV`` unless set), the package on ``PYTHONPATH``, SIGTERM when the pool's thread
dies (``PR_SET_PDEATHSIG``), SIGINT ignored (Ctrl-C is the parent's to decide), ``TMPDIR`` a
folder of their own inside one temporary folder of the pool, removed when the pool closes.

:func:`make_pool` picks this pool or :class:`robopid.runs.dask_pool.DaskPool` (same interface).
"""

from __future__ import annotations

import importlib
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from robopid import interrupts
from robopid.errors import RobopidError

from .executors import SINGLE_THREAD_ENV, _die_with_parent

__all__ = ["RunResult", "PoolError", "LocalPool", "make_pool", "simulate_job", "echo_job", "load_task", "check_task_spec", "checked_result", "MAX_ATTEMPTS"]

#: Attempts of a job whose worker dies under it (a crash, SIGKILL): the first and one retry.
MAX_ATTEMPTS = 2
#: Default task: one scenario variant (`robopid.runs.jobs.variant_job`) through the master.
DEFAULT_TASK = "robopid.runs.pool:simulate_job"


class PoolError(RobopidError, RuntimeError):
    """The pool cannot run jobs: a worker cannot start or import its task, the pool is closed."""


@dataclass
class RunResult:
    """How one job ended.

    ``index``: the job's position in ``run(jobs)``; ``status``: "done" or "failed";
    ``value``: the task's JSON value (done) or None; ``arrays``: the task's arrays or None;
    ``message``: the failure (``"ExcType: message"``) or ""; ``attempts``: number of times the job
    was started (2 when its first worker died); ``worker``: id of the worker that ended it (-1 when
    none is known: a job that is not JSON data, a Dask job ended by the scheduler).
    """

    index: int
    status: str
    value: dict | None = None
    arrays: dict | None = None
    message: str = ""
    attempts: int = 1
    worker: int = -1


def check_task_spec(task: str) -> None:
    """Refuse a task that is not ``"module:function"`` before any process starts."""
    module_name, sep, name = str(task).partition(":")
    if not isinstance(task, str) or not sep or not module_name or not name:
        raise PoolError(f"task {task!r}: expected 'module:function'")


def load_task(spec: str) -> Callable:
    """The function named by ``"module:function"`` (raises PoolError naming what is wrong)."""
    check_task_spec(spec)
    module_name, _, name = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - reported as one line
        raise PoolError(f"task {spec!r}: cannot import module {module_name!r}: {type(exc).__name__}: {exc}") from None
    task = getattr(module, name, None)
    if not callable(task):
        raise PoolError(f"task {spec!r}: module {module_name!r} has no function {name!r}")
    return task


def simulate_job(job: Mapping, cache):
    """Default task: simulate a `robopid.runs.jobs.variant_job` with the worker's kept FMU instances.

    Returns ``({"rows": n_rows}, {"time": (n_rows,), "values": (n_rows, n_names), "names": (n_names,) str})``,
    float64 arrays, the same bytes as `robopid.runs.executors.simulate_inline`.
    """
    import numpy as np

    from robopid.cosim.master import simulate

    from .jobs import system_from_job

    system, experiment = system_from_job(job)
    results = simulate(system, experiment, record=job["record"], record_every=job["record_every"], instances=cache)
    return {"rows": len(results)}, {"time": np.asarray(results.time, dtype=np.float64),
                                    "values": np.asarray(results.values, dtype=np.float64),
                                    "names": np.asarray(list(results.names), dtype=str)}


def echo_job(job: Mapping, cache):
    """A task that does nothing: the job comes back as the value. What a pool costs per job
    besides the job's own work (benchmarks/bench_campaign.py)."""
    return dict(job), None


def checked_result(value, arrays) -> tuple[dict, dict | None]:
    """A task's ``(value, arrays)`` as they travel back from any pool: the value as JSON data (a
    TypeError if it is not), the arrays as numpy arrays of numbers or strings (a TypeError for
    dtype object, which would need a pickle)."""
    import numpy as np

    value = json.loads(json.dumps(value))
    if arrays is not None:
        arrays = {str(k): np.asarray(v) for k, v in arrays.items()}
        for key, array in arrays.items():
            if array.dtype.hasobject:
                raise TypeError(f"array {key!r} has dtype object; expected numbers or strings")
    return value, arrays


def failure_text(exc: BaseException) -> str:
    """``"ExcType: message"`` on one line."""
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


# ----------------------------------------------------------------------------- the worker process


def _worker_main(task_spec: str, protocol_fd: int) -> int:  # pragma: no cover - runs in a child
    """Worker: announce readiness, then run one JSON job per stdin line until end of input.

    Replies go to ``protocol_fd`` (the original stdout); the process's own fd 1 is redirected to
    stderr so that what an FMU prints cannot break the protocol.
    """
    import numpy as np

    from robopid.cosim.fmu import InstanceCache

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    out = os.fdopen(protocol_fd, "w", encoding="utf-8", buffering=1)

    def reply(message: dict) -> None:
        out.write(json.dumps(message) + "\n")
        out.flush()

    try:
        task = load_task(task_spec)
    except PoolError as exc:
        reply({"ready": False, "message": str(exc)})
        return 1
    reply({"ready": True, "pid": os.getpid()})
    tmp = tempfile.gettempdir()
    with InstanceCache() as cache:
        for line in sys.stdin:
            request = json.loads(line)
            index, attempt = int(request["index"]), int(request["attempt"])
            message: dict = {"index": index, "status": "done"}
            try:
                message["value"], arrays = checked_result(*task(request["job"], cache))
                if arrays is not None:
                    path = os.path.join(tmp, f"result-{index}-{attempt}.npz")
                    with open(path, "wb") as fh:
                        np.savez(fh, **arrays)
                    message["arrays"] = path
            except Exception as exc:  # noqa: BLE001 - the job's failure; the worker lives on
                message = {"index": index, "status": "failed", "message": failure_text(exc)}
            reply(message)
    return 0


def _exit_now(code: int) -> None:  # pragma: no cover - runs in a child
    """End the worker without the interpreter's finalization (about 0.45 s with numba and two
    pythonfmu FMUs loaded, paid at every pool close): the FMU instances are freed already; the
    ``atexit`` handlers (the FMUs' extraction folders) run, the standard streams are flushed."""
    import atexit

    try:
        atexit._run_exitfuncs()
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
    finally:
        os._exit(code)


_WORKER_CODE = ("import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); import os, sys; "
                "fd = os.dup(1); os.dup2(2, 1); "
                "from robopid.runs.pool import _worker_main as m, _exit_now as e; e(m(sys.argv[1], fd))")


def _load_arrays(path: str) -> dict:
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name].copy() for name in data.files}
    finally:
        try:
            os.unlink(path)
        except OSError:
            pass


# ----------------------------------------------------------------------------- the parent side


class _Worker:
    """One worker process, its reader thread and the job it runs (parent side)."""

    def __init__(self, worker_id: int, task: str, env: dict, tmp_root: str, events: queue.Queue):
        self.id = worker_id
        self.tmp = os.path.join(tmp_root, f"worker-{worker_id}")
        os.mkdir(self.tmp)
        self.ready = False
        self.job: int | None = None  # index of the job it runs
        self.proc = subprocess.Popen([sys.executable, "-c", _WORKER_CODE, task], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, encoding="utf-8",
                                     env={**env, "TMPDIR": self.tmp})
        self.reader = threading.Thread(target=self._read, args=(events,), daemon=True,
                                       name=f"robopid-pool-reader-{worker_id}")
        self.reader.start()

    def _read(self, events: queue.Queue) -> None:
        try:
            for line in self.proc.stdout:
                try:
                    events.put((self, json.loads(line)))
                except ValueError:
                    events.put((self, {"garbled": line[:200]}))
        except (OSError, ValueError):
            pass
        events.put((self, None))  # end of output: the worker exited

    def send(self, index: int, attempt: int, job_text: str) -> bool:
        """Hand job ``index`` (its JSON text) to the worker; False if it is gone."""
        self.job = index
        try:
            self.proc.stdin.write(f'{{"index": {index}, "attempt": {attempt}, "job": {job_text}}}\n')
            self.proc.stdin.flush()
            return True
        except (OSError, ValueError):  # it died: its end of output follows
            return False

    def exit_text(self) -> str:
        code = self.proc.wait()
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            return f"killed by {name}"
        return f"exited with code {code}"


class LocalPool:
    """``workers`` long-lived ``python -c`` worker processes running ``task`` on JSON jobs.

    ::

        with LocalPool(workers=2, task="robopid.runs.pool:simulate_job") as pool:
            pool.run(jobs, on_result)   # on_result(RunResult) in this thread, in completion order

    A task exception is a "failed" result (the worker lives on). A worker that dies under a job
    is replaced and the job started once more, on another worker; if that worker dies too the
    job is "failed" ("WorkerDied: ..."). SIGINT/SIGTERM during :meth:`run` (KeyboardInterrupt)
    stop every worker (SIGTERM, then SIGKILL after ``stop_timeout_s``), report nothing further and
    re-raise; results delivered before stay delivered. After any ending of the ``with`` block no
    worker process and no temporary folder is left.

    Parameters
    ----------
    workers : int
        Number of worker processes (>= 1).
    task : str
        ``"module:function"`` importable in a worker (the package and ``$PYTHONPATH`` are on its path).
    stop_timeout_s : float
        How long a worker may take to exit after end of input or SIGTERM before SIGKILL.
    """

    def __init__(self, workers: int = 1, task: str = DEFAULT_TASK, stop_timeout_s: float = 10.0):
        if not isinstance(workers, int) or workers < 1:
            raise PoolError(f"workers = {workers!r}; expected an integer >= 1")
        check_task_spec(task)
        self.workers = workers
        self.task = task
        self.stop_timeout_s = float(stop_timeout_s)
        self._tmp_root: str | None = None
        self._live: list[_Worker] = []
        self._events: queue.Queue = queue.Queue()
        self._next_id = 0
        self._closed = False
        import robopid

        package_root = str(Path(robopid.__file__).resolve().parents[1])
        env = {**SINGLE_THREAD_ENV, **os.environ}
        env["PYTHONPATH"] = package_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self._env = env

    # -- life cycle

    def __enter__(self) -> "LocalPool":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        """Start the worker processes (they import the task while the caller goes on)."""
        if self._closed:
            raise PoolError("the pool is closed")
        if self._tmp_root is None:
            self._tmp_root = tempfile.mkdtemp(prefix="robopid-pool-")
        while len(self._live) < self.workers:
            self._spawn()

    def _spawn(self) -> _Worker:
        worker = _Worker(self._next_id, self.task, self._env, self._tmp_root, self._events)
        self._next_id += 1
        self._live.append(worker)
        return worker

    def close(self) -> None:
        """End every worker (end of input; SIGTERM, then SIGKILL, after ``stop_timeout_s``), remove
        the temporary folder. Idempotent; never leaves a worker running."""
        self._closed = True
        with interrupts.interruptible(deferred=True):  # a second Ctrl-C must not abandon the workers
            try:
                self._end_workers(gentle=True)
            finally:
                interrupts.clear()
                if self._tmp_root is not None:
                    shutil.rmtree(self._tmp_root, ignore_errors=True)
                    self._tmp_root = None

    def _end_workers(self, gentle: bool) -> None:
        workers, self._live = self._live, []
        for worker in workers:
            if gentle:
                try:
                    worker.proc.stdin.close()  # end of input: the worker frees its FMUs and exits
                except OSError:
                    pass
            elif worker.proc.poll() is None:
                worker.proc.terminate()
        for worker in workers:
            try:
                worker.proc.wait(timeout=self.stop_timeout_s)
            except subprocess.TimeoutExpired:
                if gentle:
                    worker.proc.terminate()
                    try:
                        worker.proc.wait(timeout=self.stop_timeout_s)
                    except subprocess.TimeoutExpired:
                        worker.proc.kill()
                else:
                    worker.proc.kill()
                worker.proc.wait()
            worker.reader.join(timeout=self.stop_timeout_s)  # it reads to the end of output, then ends
            for pipe in (worker.proc.stdin, worker.proc.stdout):
                try:
                    pipe.close()
                except OSError:
                    pass
        self._events = queue.Queue()  # what the ended workers said is not for the next run

    # -- running jobs

    def run(self, jobs: Sequence[Mapping], on_result: Callable[[RunResult], None]) -> None:
        """Run every job (indexed by position) and call ``on_result`` in this thread as each ends.

        Raises PoolError when workers cannot start (e.g. the task does not import); re-raises
        KeyboardInterrupt (SIGINT, or SIGTERM as `robopid.interrupts.RunInterrupted`) after
        stopping every worker.
        """
        self.start()
        try:
            with interrupts.interruptible():
                self._run(jobs, on_result)
        except BaseException:  # KeyboardInterrupt, PoolError, an exception of on_result
            self._closed = True
            with interrupts.interruptible(deferred=True):
                try:
                    self._end_workers(gentle=False)
                finally:
                    interrupts.clear()
            raise

    def _run(self, jobs: Sequence[Mapping], on_result: Callable[[RunResult], None]) -> None:
        pending: deque[int] = deque()
        attempts = [0] * len(jobs)
        lines: dict[int, str] = {}
        for index, job in enumerate(jobs):
            try:
                lines[index] = json.dumps(job)
            except (TypeError, ValueError) as exc:
                on_result(RunResult(index, "failed", message=f"TypeError: job {index} is not JSON data: {exc}",
                                    attempts=0))
                continue
            pending.append(index)
        remaining = len(pending)
        while remaining:
            for worker in self._live:
                if worker.ready and worker.job is None and pending:
                    index = pending.popleft()
                    attempts[index] += 1
                    worker.send(index, attempts[index], lines[index])
            try:
                worker, message = self._events.get(timeout=0.5)
            except queue.Empty:
                continue
            if worker not in self._live:
                continue
            if message is None:  # the worker died (or exited)
                self._live.remove(worker)
                index, worker.job = worker.job, None
                why = worker.exit_text()
                if not worker.ready:
                    raise PoolError(f"a pool worker could not start ({why}; its stderr has the cause)")
                if index is not None:
                    if attempts[index] < MAX_ATTEMPTS:
                        pending.appendleft(index)
                    else:
                        remaining -= 1
                        on_result(RunResult(index, "failed", attempts=attempts[index], worker=worker.id,
                                            message=f"WorkerDied: the worker process {why} while running job "
                                                    f"{index}, on each of {attempts[index]} attempts"))
                if remaining:
                    self._spawn()
                continue
            if "ready" in message:
                if not message["ready"]:
                    raise PoolError(f"a pool worker could not start: {message.get('message')}")
                worker.ready = True
                continue
            if "garbled" in message or message.get("index") != worker.job:
                raise PoolError(f"pool worker {worker.id} sent an unexpected reply: {message!r:.200}")
            index, worker.job = worker.job, None
            remaining -= 1
            if message["status"] == "done":
                arrays = _load_arrays(message["arrays"]) if message.get("arrays") else None
                on_result(RunResult(index, "done", value=message.get("value"), arrays=arrays,
                                    attempts=attempts[index], worker=worker.id))
            else:
                on_result(RunResult(index, "failed", message=str(message.get("message", "")),
                                    attempts=attempts[index], worker=worker.id))


def make_pool(executor: str, workers: int, task: str = DEFAULT_TASK, scheduler_address: str | None = None):
    """A :class:`LocalPool` (``executor="local"``) or a `robopid.runs.dask_pool.DaskPool`
    (``"dask"``; ``scheduler_address`` connects to a running scheduler, else a local cluster)."""
    if executor == "local":
        if scheduler_address is not None:
            raise PoolError("scheduler_address is for executor 'dask', not 'local'")
        return LocalPool(workers=workers, task=task)
    if executor == "dask":
        from .dask_pool import DaskPool

        return DaskPool(workers=workers, task=task, scheduler_address=scheduler_address)
    raise PoolError(f"executor = {executor!r}; expected 'local' or 'dask'")
