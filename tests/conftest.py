"""Shared pytest fixtures."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

# A pythonfmu FMU run in-process puts its resources/ folder on sys.path and imports the copy of
# pythonfmu embedded there (without the binaries).  Importing the installed pythonfmu first keeps
# that copy from shadowing it, so FMUs built in-process later in the session still get binaries.
import pythonfmu.builder  # noqa: E402,F401

FMUS_SRC = Path(__file__).parent / "fmus_src"

_SESSION_TMP = []


def pytest_configure(config):
    """One temporary folder for everything the session and its child processes put in the temp
    folder (fmpy's FMU extractions, crashed children's leftovers), removed when the session ends:
    a test run leaves nothing in /tmp but pytest's own tmp_path folders."""
    import os
    import tempfile

    folder = tempfile.mkdtemp(prefix="robopid-tests-")
    _SESSION_TMP.append(folder)
    os.environ["TMPDIR"] = folder  # inherited by every child process
    tempfile.tempdir = folder


def pytest_unconfigure(config):
    import shutil
    import tempfile

    for folder in _SESSION_TMP:
        shutil.rmtree(folder, ignore_errors=True)
    tempfile.tempdir = None


@pytest.fixture(scope="session")
def test_fmu_dir(tmp_path_factory) -> Path:
    """Directory with the master's small test FMUs, built once per session with ``pythonfmu build``.

    Every ``tests/fmus_src/<Name>.py`` whose name starts with an upper-case letter is one FMU
    (``<Name>.fmu``); the lower-case ``*.py`` files there are helpers shipped with each of them.
    """
    out = tmp_path_factory.mktemp("test_fmus")
    helpers = sorted(str(p) for p in FMUS_SRC.glob("*.py") if p.name[0].islower())
    for script in sorted(FMUS_SRC.glob("*.py")):
        if not script.name[0].isupper():
            continue
        result = subprocess.run(
            [sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(out), *helpers],
            capture_output=True,
            text=True,
        )
        if result.returncode != 0 or not (out / f"{script.stem}.fmu").is_file():
            pytest.fail(f"pythonfmu build of {script.name} failed:\n{result.stdout}\n{result.stderr}")
    return out


@pytest.fixture(scope="session")
def neuroarm3_fmus(tmp_path_factory) -> dict:
    """The project's NeuroArm3 plant and controller FMUs, built once per session with
    `robopid.fmus.build.builder.build_robot_fmus`:
    ``{"plant": Path, "controller": Path, "dir": Path}``."""
    from robopid.fmus.build.builder import build_robot_fmus

    out = tmp_path_factory.mktemp("neuroarm3_fmus")
    plant, controller = build_robot_fmus("neuroarm3", "NeuroArm3", dest_dir=out)
    return {"plant": Path(plant), "controller": Path(controller), "dir": out}


_SIMULATE_CHILD = """
import pickle, sys
from robopid.cosim import simulate
with open(sys.argv[1], "rb") as fh:
    system, experiment, kwargs = pickle.load(fh)
try:
    outcome = ("done", simulate(system, experiment, **kwargs))
except Exception as exc:
    outcome = ("error", exc.__class__.__name__, str(exc),
               {k: getattr(exc, k, None) for k in ("component", "function", "time_s", "partial_results")})
with open(sys.argv[2], "wb") as fh:
    pickle.dump(outcome, fh)
"""


class IsolatedRunError(Exception):
    """`robopid.cosim.simulate` raised in the child: ``kind`` (class name), ``message`` and the
    attributes ``component``, ``function``, ``time_s``, ``partial_results`` of the error (or None)."""

    def __init__(self, kind, message, attrs):
        super().__init__(f"{kind}: {message}")
        self.kind = kind
        self.message = message
        for key, value in attrs.items():
            setattr(self, key, value)


@pytest.fixture(scope="session")
def simulate_isolated(tmp_path_factory):
    """``f(system, experiment, **simulate_kwargs) -> Results``: `robopid.cosim.simulate` in a fresh
    Python process (nothing of one run, such as the modules of a first-loaded FMU, can reach
    another; re-instantiation in one process works, see tests/test_foreign_hosts.py).

    An exception of ``simulate`` comes back as `IsolatedRunError` with the error's attributes.
    """
    import pickle

    src = str(Path(__file__).resolve().parents[1] / "src")
    counter = [0]

    def run(system, experiment, **kwargs):
        counter[0] += 1
        work = tmp_path_factory.mktemp(f"sim{counter[0]}")
        job, result = work / "job.pickle", work / "result.pickle"
        job.write_bytes(pickle.dumps((system, experiment, kwargs)))
        proc = subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {src!r})\n" + _SIMULATE_CHILD,
                               str(job), str(result)], capture_output=True, text=True, timeout=900)
        if not result.is_file():
            pytest.fail(f"simulation child exited with code {proc.returncode} without a result:\n"
                        f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
        outcome = pickle.loads(result.read_bytes())
        if outcome[0] == "done":
            return outcome[1]
        raise IsolatedRunError(*outcome[1:])

    return run
