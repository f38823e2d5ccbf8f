"""Where variants run: in this process, or each isolated in its own Python process, at most
``workers`` at a time (an FMU that crashes cannot take the caller or another variant down).

:func:`run_variants` is the one entry: it runs jobs (:func:`robopid.runs.jobs.variant_job`) and
hands each :class:`Outcome` to a callback in the calling thread as soon as the variant ends, in
completion order. Results do not depend on the number of workers: each variant is computed
alone, from its job only, in a process of its own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

from robopid import interrupts
from robopid.errors import RobopidError

from .jobs import _load_results, _save_results, system_from_job

__all__ = ["Outcome", "VariantFailed", "run_variants", "default_workers", "simulate_isolated", "simulate_inline"]

#: Environment of the variant processes when the user has not set these: one BLAS/OpenMP thread
#: each, so that N variant processes on N cores do not oversubscribe them.
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                     "NUMBA_NUM_THREADS": "1"}


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class VariantFailed(RobopidError):
    """A variant's simulation failed (in a child process); ``time_s`` when the master knew it.

    ``partial_results`` holds the rows recorded before an FMU error (`robopid.cosim.Results`), or None.
    """

    def __init__(self, kind: str, message: str, time_s: float | None = None, partial_results=None):
        self.kind = kind
        self.time_s = time_s
        self.partial_results = partial_results
        super().__init__(f"{kind}: {message}")


@dataclass
class Outcome:
    """How one variant ended: ``status`` "done", "failed" or "interrupted".

    ``results``: the recorded rows (done); ``partial``: rows recorded before a failure or the
    interruption, or None; ``message``: the failure, with the simulation time when known;
    ``error``: the exception of a failure (`VariantFailed` for an isolated variant, with its
    ``kind``, the master's error class name), for callers that tell kinds of failure apart.
    """

    label: str
    status: str
    results: object = None
    partial: object = None
    message: str = ""
    error: Exception | None = None


# ----------------------------------------------------------------------------- the child process


def _variant_worker_main(job_file: str, result_file: str) -> int:  # pragma: no cover - runs in a child
    """Child process: simulate the JSON job, print progress lines, write the outcome.

    The outcome is ``result_file`` (JSON: status "done", "error" or "interrupted", error kind,
    message, time) and, for "done" (or partial rows), ``result_file + ".npz"``. SIGINT is ignored
    here: Ctrl-C in a terminal reaches the whole process group, and the parent decides (it ends
    this process with SIGTERM, on which it stops between two steps and keeps its rows).
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    with open(job_file, encoding="utf-8") as fh:
        job = json.load(fh)
    outcome: dict = {"status": "done"}
    try:
        from robopid.cosim.master import simulate

        def progress(k, n):
            print(f"progress {k} {n}", flush=True)

        system, experiment = system_from_job(job)
        with interrupts.interruptible(deferred=True):
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to decide
            results = simulate(system, experiment, record=job["record"], record_every=job["record_every"],
                               progress=progress)
        _save_results(results, result_file + ".npz")
    except KeyboardInterrupt as exc:
        outcome = {"status": "interrupted", "signal": getattr(exc, "signal_number", signal.SIGTERM)}
        partial = getattr(exc, "partial_results", None)
        if partial is not None and len(partial):
            _save_results(partial, result_file + ".npz")
            outcome["partial_rows"] = len(partial)
    except Exception as exc:  # reported to the parent, which lists it as the variant's failure
        outcome = {"status": "error", "kind": type(exc).__name__, "message": str(exc),
                   "time_s": getattr(exc, "time_s", None)}
        partial = getattr(exc, "partial_results", None)
        if partial is not None and len(partial):
            _save_results(partial, result_file + ".npz")
            outcome["partial_rows"] = len(partial)
    tmp = result_file + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(outcome, fh)
    os.replace(tmp, result_file)
    return 0


def _die_with_parent() -> None:  # pragma: no cover - runs in a child
    """Linux: have the kernel send SIGTERM to this process when the thread that started it dies
    (a killed ``robopid run`` must not leave a simulation running)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, 15, 0, 0, 0)  # PR_SET_PDEATHSIG, SIGTERM
        if os.getppid() == 1:  # the parent died before the call: nobody to report to
            os._exit(1)
    except (OSError, AttributeError):
        pass


# ----------------------------------------------------------------------------- one isolated variant


class VariantProcess:
    """One variant in a fresh ``python -c`` process (never multiprocessing: the caller's
    ``__main__`` is not re-imported). The job travels as JSON, the result as JSON + ``.npz`` read
    with ``allow_pickle=False``, in a temporary folder that also holds the child's own temporary
    files (FMU extractions), so a crash leaves nothing behind. :meth:`stop` may be called from
    any thread."""

    def __init__(self, job: Mapping, progress: Callable[[int, int], None] | None = None):
        self.job = job
        self.progress = progress
        self._proc: subprocess.Popen | None = None
        self._lock = threading.Lock()
        self._stopped = False

    def run(self):
        """Simulate; return the Results. Raises VariantFailed, or RunInterrupted (with the rows
        so far) when stopped."""
        import robopid

        package_root = str(Path(robopid.__file__).resolve().parents[1])
        env = {**SINGLE_THREAD_ENV, **os.environ}
        env["PYTHONPATH"] = package_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        with tempfile.TemporaryDirectory(prefix="robopid-variant-") as tmp:
            job_file, result = os.path.join(tmp, "job.json"), os.path.join(tmp, "result.json")
            env["TMPDIR"] = tmp
            with open(job_file, "w", encoding="utf-8") as fh:
                json.dump(self.job, fh)
            # SIGINT ignored before anything is imported: Ctrl-C in a terminal reaches this child too
            code = ("import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); import sys; "
                    "from robopid.runs.executors import _variant_worker_main as m; "
                    "sys.exit(m(sys.argv[1], sys.argv[2]))")
            with self._lock:
                if self._stopped:
                    raise interrupts.RunInterrupted()
                self._proc = subprocess.Popen([sys.executable, "-c", code, job_file, result],
                                              stdout=subprocess.PIPE, text=True, env=env)
            try:
                for line in self._proc.stdout:
                    parts = line.split()
                    if len(parts) == 3 and parts[0] == "progress":
                        if self.progress is not None:
                            self.progress(int(parts[1]), int(parts[2]))
                    else:
                        sys.stdout.write(line)  # anything else the FMUs print
            except BaseException as exc:  # SIGINT/SIGTERM here (one worker in the main thread): end the child first
                self.stop()
                if isinstance(exc, KeyboardInterrupt):  # with the rows the child recorded before it stopped
                    stopped = interrupts.as_run_interrupted(exc)
                    if os.path.exists(result) and os.path.exists(result + ".npz"):
                        stopped.partial_results = _load_results(result + ".npz")
                    if stopped is not exc:
                        raise stopped from None
                raise
            finally:
                self._proc.stdout.close()
                returncode = self._proc.wait()
            if not os.path.exists(result):
                if self._stopped:
                    raise interrupts.RunInterrupted()
                raise VariantFailed("ProcessDied", f"the simulation process exited with code {returncode} "
                                    "without a result (FMU crash?)")
            with open(result, encoding="utf-8") as fh:
                outcome = json.load(fh)
            rows = _load_results(result + ".npz") if os.path.exists(result + ".npz") else None
        if outcome["status"] == "done":
            return rows
        if outcome["status"] == "interrupted":
            raise interrupts.RunInterrupted(partial_results=rows)
        raise VariantFailed(outcome["kind"], outcome["message"], outcome.get("time_s"), rows)

    def stop(self) -> None:
        """SIGTERM the child (it stops between two steps and saves its rows), then wait: 10 s,
        then SIGKILL. Never leaves it running."""
        with self._lock:
            self._stopped = True
            proc = self._proc
        if proc is None or proc.poll() is not None:
            return
        with interrupts.interruptible(deferred=True):  # a second Ctrl-C must not abandon the child
            try:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            finally:
                interrupts.clear()


def simulate_isolated(job: Mapping, progress=None):
    """One variant in its own process (:class:`VariantProcess`); returns its Results."""
    return VariantProcess(job, progress).run()


def simulate_inline(job: Mapping, progress=None):
    """One variant in this process. A signal is noted and raised between two steps, never inside an
    FMU call (it would come back as fmi2Fatal)."""
    from robopid.cosim.master import simulate

    system, experiment = system_from_job(job)
    with interrupts.interruptible(deferred=True):
        return simulate(system, experiment, record=job["record"], record_every=job["record_every"], progress=progress)


# ----------------------------------------------------------------------------- many variants


def _failure(exc: BaseException) -> str:
    time_s = getattr(exc, "time_s", None)
    where = f" at t = {time_s:.6g} s" if time_s is not None else ""
    kind = exc.kind if isinstance(exc, VariantFailed) else type(exc).__name__
    message = str(exc).split(": ", 1)[1] if isinstance(exc, VariantFailed) else str(exc)
    return f"{kind}{where}: {message}"


def _outcome(label: str, call: Callable) -> Outcome:
    """Run ``call()`` and describe how it ended (an interrupt is re-raised, with its outcome)."""
    try:
        return Outcome(label, "done", results=call())
    except KeyboardInterrupt as exc:
        exc.outcome = Outcome(label, "interrupted", partial=getattr(exc, "partial_results", None))
        raise
    except Exception as exc:  # a failing variant must not lose the others
        partial = getattr(exc, "partial_results", None)
        return Outcome(label, "failed", partial=partial if partial is not None and len(partial) else None,
                       message=_failure(exc), error=exc)


def run_variants(jobs: Sequence[Mapping], on_outcome: Callable[[Outcome], None], *, workers: int = 1,
                 isolate: bool = True, on_start: Callable[[str], None] | None = None,
                 progress_for: Callable[[str], Callable[[int, int], None] | None] | None = None) -> None:
    """Run ``jobs`` (at most ``workers`` at a time when ``isolate``; one after another in this
    process otherwise) and call ``on_outcome`` in this thread as each ends.

    On SIGINT/SIGTERM (KeyboardInterrupt in this thread) every running variant is stopped and
    reported as "interrupted" with its rows so far, the ones not started are not run, and the
    KeyboardInterrupt is re-raised.
    """
    labels = [str(job["label"]) for job in jobs]
    if not isolate or workers <= 1 or len(jobs) <= 1:
        run = simulate_isolated if isolate else simulate_inline
        for label, job in zip(labels, jobs):
            if on_start is not None:
                on_start(label)
            progress = progress_for(label) if progress_for is not None else None
            try:
                outcome = _outcome(label, lambda: run(job, progress))
            except KeyboardInterrupt as exc:
                on_outcome(exc.outcome)
                raise
            on_outcome(outcome)
        return
    live: dict[str, VariantProcess] = {}
    lock = threading.Lock()
    stopping = threading.Event()

    def task(label, job):
        process = VariantProcess(job, None)
        with lock:  # registered and checked under one lock: a variant starting now is stopped too
            if stopping.is_set():
                return Outcome(label, "interrupted")
            live[label] = process
        try:
            return _outcome(label, process.run)
        except KeyboardInterrupt as exc:  # stopped by the main thread
            return exc.outcome
        finally:
            with lock:
                live.pop(label, None)

    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="robopid-variant")
    futures: dict = {}
    reported: set = set()
    started: set = set()

    def report(future) -> None:
        reported.add(future)
        on_outcome(future.result())

    try:
        for label, job in zip(labels, jobs):
            futures[pool.submit(task, label, job)] = label
        while len(reported) < len(futures):
            done, _ = wait([f for f in futures if f not in reported], timeout=0.2, return_when=FIRST_COMPLETED)
            if on_start is not None:
                for future, label in futures.items():
                    if label not in started and (future.running() or future.done()):
                        started.add(label)
                        on_start(label)
            for future in sorted(done, key=lambda f: labels.index(futures[f])):
                report(future)
    except KeyboardInterrupt:
        with interrupts.interruptible(deferred=True):  # a second Ctrl-C must not abandon the children
            for future in futures:
                future.cancel()
            with lock:
                stopping.set()
                running = list(live.values())
            for process in running:
                process.stop()
            for future in futures:
                if future not in reported and not future.cancelled():
                    report(future)
            interrupts.clear()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
