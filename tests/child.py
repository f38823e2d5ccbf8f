"""Running a child Python process from a test (test-only helper, one for the whole suite).

Every child gets a clean environment (`clean_env`: no PYTHON* or VIRTUAL_ENV variable of the
caller, ``PYTHONPATH`` = this repository's ``src`` and ``tests``), a timeout, and its own process
group, which is killed (SIGKILL) when the child outlives its timeout or the test fails or is
interrupted while waiting, so no grandchild (an FMU's process, a variant's worker) is left behind.
After a normal exit nothing is killed: a grandchild left behind then is the code's bug, for the
tests that look for one to see.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent
SRC = TESTS.parent / "src"

#: Variables that would change which Python code a child imports or how it starts.
_CALLER_ONLY = ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "PYTHONSAFEPATH", "PYTHONINSPECT",
                "PYTHONUSERBASE", "VIRTUAL_ENV")


def clean_env(extra: dict | None = None, pythonpath: bool = True) -> dict:
    """The caller's environment without `_CALLER_ONLY`, plus ``PYTHONPATH`` = src:tests (when
    ``pythonpath``; a foreign venv that must not see robopid gets none) and ``extra``."""
    env = {key: value for key, value in os.environ.items() if key not in _CALLER_ONLY}
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join((str(SRC), str(TESTS)))
    env.update(extra or {})
    return env


def run_process(argv: list, *, env: dict | None = None, timeout: float = 600, cwd=None,
                stdin=subprocess.DEVNULL) -> subprocess.CompletedProcess:
    """``argv`` run to completion in its own process group; (returncode, stdout, stderr as text).

    ``env`` is used as given (default: `clean_env`). On a timeout (raised as
    `subprocess.TimeoutExpired`), an exception or Ctrl-C, the whole group is killed and reaped.
    """
    proc = subprocess.Popen([str(a) for a in argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=clean_env() if env is None else env, cwd=cwd, stdin=stdin, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except BaseException:
        _kill_group(proc)
        raise
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    if proc.poll() is None:
        proc.kill()
    proc.communicate()


def run_python(code: str, *args, **kwargs) -> subprocess.CompletedProcess:
    """``python -c code *args`` with this interpreter, through `run_process` (same keywords)."""
    return run_process([sys.executable, "-c", code, *args], **kwargs)


def run_case(module: str, case: str, *args, env: dict | None = None, timeout: float = 600, tail: int = 3000):
    """``<module>._case_<case>(*args)`` in a fresh Python (cwd tests/); its JSON result.

    ``args`` travel as JSON; the case prints its result after ``RESULT=``. A child that exits
    with a non-zero status fails the calling test with the last ``tail`` characters of its output.
    """
    code = (f"import json, sys; import {module} as m; "
            f"print('RESULT=' + json.dumps(m._case_{case}(*json.loads(sys.argv[1]))))")
    proc = run_python(code, json.dumps(args), env=clean_env(env), timeout=timeout, cwd=TESTS)
    assert proc.returncode == 0, (f"case {case} failed (rc {proc.returncode}):\n"
                                  f"{proc.stdout[-tail:]}\n{proc.stderr[-tail:]}")
    return result_line(proc.stdout)


def result_line(stdout: str, prefix: str = "RESULT="):
    """The JSON after the last line of ``stdout`` starting with ``prefix``."""
    line = [ln for ln in stdout.splitlines() if ln.startswith(prefix)][-1]
    return json.loads(line[len(prefix):])
