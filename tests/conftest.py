"""Shared pytest fixtures."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

# A pythonfmu FMU run in-process puts its resources/ folder on sys.path and imports the copy of
# pythonfmu embedded there (without the binaries).  Importing the installed pythonfmu first keeps
# that copy from shadowing it, so FMUs built in-process later in the session still get binaries.
import pythonfmu.builder  # noqa: E402,F401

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
    """Directory with the master's small test FMUs (``tests/fmus_src``, `toy_fmus.build_fmus_src`),
    built once per session with ``pythonfmu build``: ``<Name>.fmu`` for each ``<Name>.py``."""
    from toy_fmus import build_fmus_src

    try:
        return build_fmus_src(tmp_path_factory.mktemp("test_fmus"))
    except RuntimeError as exc:
        pytest.fail(str(exc))


@pytest.fixture(scope="session")
def toy(tmp_path_factory) -> Path:
    """Folder with ``RelPlant.fmu`` (`toy_fmus.RELIABILITY_PLANT`) and ``RelController.fmu`` (the PD
    toy controller), built once per session (tests/test_reliability_scenario.py, tests/test_runs.py)."""
    pytest.importorskip("pythonfmu")
    from toy_fmus import RELIABILITY_PLANT, build_toy_pair

    return build_toy_pair(tmp_path_factory.mktemp("rel_toy"), ("RelPlant", RELIABILITY_PLANT), "RelController")


@pytest.fixture(scope="session")
def toy_fmus(tmp_path_factory) -> Path:
    """Folder with ``ToyPlant.fmu`` (`toy_fmus.SCENARIO_PLANT`) and ``ToyController.fmu``, built once
    per session (tests/test_scenario.py)."""
    pytest.importorskip("pythonfmu")
    from toy_fmus import SCENARIO_PLANT, build_toy_pair

    return build_toy_pair(tmp_path_factory.mktemp("toy"), ("ToyPlant", SCENARIO_PLANT), "ToyController")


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

    from child import run_python

    counter = [0]

    def run(system, experiment, **kwargs):
        counter[0] += 1
        work = tmp_path_factory.mktemp(f"sim{counter[0]}")
        job, result = work / "job.pickle", work / "result.pickle"
        job.write_bytes(pickle.dumps((system, experiment, kwargs)))
        proc = run_python(_SIMULATE_CHILD, job, result, timeout=900)
        if not result.is_file():
            pytest.fail(f"simulation child exited with code {proc.returncode} without a result:\n"
                        f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
        outcome = pickle.loads(result.read_bytes())
        if outcome[0] == "done":
            return outcome[1]
        raise IsolatedRunError(*outcome[1:])

    return run


def _second_interpreter() -> str:
    """An interpreter other than the one running the tests where the machine has one (a
    distribution's python3 besides ours), else ours (the venv is still a separate installation)."""
    import os

    mine = os.path.realpath(sys.base_prefix)
    for candidate in ("/usr/bin/python3", "/usr/local/bin/python3"):
        if not os.path.exists(candidate):
            continue
        proc = subprocess.run([candidate, "-c", "import sys, venv; print(sys.base_prefix, sys.version_info[:2])"],
                              capture_output=True, text=True, timeout=60)
        if proc.returncode == 0 and os.path.realpath(proc.stdout.split()[0]) != mine \
                and "(3, 1" in proc.stdout:
            return candidate
    return os.path.join(sys.base_prefix, "bin", "python3")


@pytest.fixture(scope="session")
def fresh_venv(tmp_path_factory):
    """``f() -> Path``: the python of ONE virtualenv per session without robopid and without numba
    (made with a second interpreter where the machine has one, else with ours), holding only fmpy
    and pythonfmu (and their dependencies, numpy among them).

    For tests/test_fmu_deploy.py and tests/test_foreign_hosts.py, which both install the FMUs'
    requirements into it: each call first uninstalls numba again, so every caller starts from
    "numba is missing" (both tests assert that state before they install).
    """
    from child import clean_env, run_process

    env = clean_env(pythonpath=False)
    venv = tmp_path_factory.mktemp("fresh-venv") / "venv"
    interpreters = list(dict.fromkeys([_second_interpreter(), os.path.join(sys.base_prefix, "bin", "python3")]))
    problems = []
    for interpreter in interpreters:
        made = run_process([interpreter, "-m", "venv", "--clear", str(venv)], env=env, timeout=300)
        if made.returncode == 0:
            break
        problems.append(f"{interpreter}: {made.stderr.strip()[-300:]}")
    else:
        pytest.skip(f"no interpreter can make a virtualenv here: {'; '.join(problems)}")
    python = venv / "bin" / "python"
    pip = [python, "-m", "pip", "--disable-pip-version-check"]
    installed = run_process([*pip, "install", "--quiet", "fmpy", "pythonfmu"], env=env, timeout=900)
    assert installed.returncode == 0, installed.stderr[-3000:]

    def get() -> Path:
        dropped = run_process([*pip, "uninstall", "--quiet", "--yes", "numba"], env=env, timeout=300)
        assert dropped.returncode == 0, dropped.stderr[-3000:]  # pip: "skipping" when not installed
        return python

    return get
