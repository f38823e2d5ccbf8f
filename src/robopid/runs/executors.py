"""Where a variant runs: in this process, or isolated in its own Python process (an FMU that
crashes cannot take the caller down)."""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path

from robopid.errors import RobopidError

from .jobs import _load_results, _save_results, system_from_job


def _variant_worker_main(job_file: str, result_file: str) -> int:  # pragma: no cover - runs in a child
    """Child process: simulate the JSON job, print progress lines, write the outcome.

    The outcome is ``result_file`` (JSON: status "done" or "error", error kind, message,
    time) and, for "done" (or an FMU error with partial rows), ``result_file + ".npz"``.  SIGINT
    is ignored here: Ctrl-C in a terminal reaches the whole process group, and the parent
    decides (it ends this process and keeps what is complete).
    """
    import json
    import signal

    from robopid import interrupts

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
        # SIGTERM (the parent stopping the run, or the parent gone): stop between two steps and
        # hand the rows recorded so far to the parent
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
    """Linux: have the kernel send SIGTERM to this process when its parent dies (a killed
    ``robopid run`` must not leave a simulation running)."""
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


class VariantFailed(RobopidError):
    """A variant's simulation failed (in a child process); ``time_s`` when the master knew it.

    ``partial_results`` holds the rows recorded before an FMU error (`robopid.cosim.Results`), or None.
    """

    def __init__(self, kind: str, message: str, time_s: float | None = None, partial_results=None):
        self.kind = kind
        self.time_s = time_s
        self.partial_results = partial_results
        super().__init__(f"{kind}: {message}")


def _stop_child(proc) -> None:
    """SIGTERM the variant process (it stops between two steps and saves its rows), then wait:
    10 s, then SIGKILL. Never leaves it running."""
    import subprocess

    from robopid import interrupts

    with interrupts.interruptible(deferred=True):  # a second Ctrl-C must not abandon the child
        try:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        finally:
            interrupts._state["pending"] = None


def _simulate_isolated(job: Mapping, progress):
    """Run `simulate` for a `variant_job` in a fresh Python process; an FMU crash cannot take the caller down.

    The child is ``python -c`` (not multiprocessing), so the caller's ``__main__`` is never
    re-imported; the job travels as JSON and the result as JSON + ``.npz`` (plain arrays, read
    with ``allow_pickle=False``) in a temporary directory: nothing is unpickled.  On
    KeyboardInterrupt (SIGINT in this process) the child is terminated and the interrupt re-raised.
    """
    import json
    import subprocess
    import tempfile

    import robopid

    package_root = str(Path(robopid.__file__).resolve().parents[1])
    env = dict(os.environ)
    env["PYTHONPATH"] = package_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    with tempfile.TemporaryDirectory(prefix="robopid-variant-") as tmp:
        job_file, result = os.path.join(tmp, "job.json"), os.path.join(tmp, "result.json")
        # the child's own temporary folders (FMU extractions) go inside this one, so they are
        # removed with it even when an FMU crashes the child before its exit handlers run
        env["TMPDIR"] = tmp
        with open(job_file, "w", encoding="utf-8") as fh:
            json.dump(job, fh)
        # SIGINT ignored before anything is imported: Ctrl-C in a terminal reaches this child too
        code = ("import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); import sys; "
                "from robopid.runs.executors import _variant_worker_main as m; sys.exit(m(sys.argv[1], sys.argv[2]))")
        proc = subprocess.Popen([sys.executable, "-c", code, job_file, result], stdout=subprocess.PIPE, text=True,
                                env=env)
        try:
            for line in proc.stdout:
                parts = line.split()
                if len(parts) == 3 and parts[0] == "progress":
                    if progress is not None:
                        progress(int(parts[1]), int(parts[2]))
                else:
                    sys.stdout.write(line)  # anything else the FMUs print
        except BaseException as exc:  # SIGINT/SIGTERM (or a failing progress callback): end the child first
            _stop_child(proc)
            if isinstance(exc, KeyboardInterrupt):  # with the rows the child recorded before it stopped
                from robopid.interrupts import as_run_interrupted

                stopped = as_run_interrupted(exc)
                if os.path.exists(result) and os.path.exists(result + ".npz"):
                    stopped.partial_results = _load_results(result + ".npz")
                if stopped is not exc:
                    raise stopped from None
            raise
        finally:
            proc.stdout.close()
            returncode = proc.wait()
        if not os.path.exists(result):
            raise VariantFailed("ProcessDied", f"the simulation process exited with code {returncode} "
                                "without a result (FMU crash?)")
        with open(result, encoding="utf-8") as fh:
            outcome = json.load(fh)
        rows = _load_results(result + ".npz") if os.path.exists(result + ".npz") else None
    if outcome["status"] == "done":
        return rows
    raise VariantFailed(outcome["kind"], outcome["message"], outcome.get("time_s"), rows)


