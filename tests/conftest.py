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
