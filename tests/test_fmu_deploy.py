"""A copied FMU works in a fresh Python environment without robopid, after ``pythonfmu deploy``
(slow: pip-installs into the session's fresh virtualenv, tests/conftest.py; marked ``fmu``)."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from child import clean_env, run_process

pytestmark = pytest.mark.fmu

SCRIPT = r"""
import importlib.util, json, sys
from fmpy import simulate_fmu
path = sys.argv[1]
robopid_installed = importlib.util.find_spec("robopid") is not None
if sys.argv[2] == "probe":
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="probe")
    try:
        fmu.instantiate(loggingOn=True)   # fmpy prints the FMU log messages
        ok = True
    except Exception as exc:
        ok = False
    print("RESULT=" + json.dumps({"ok": ok, "out": None, "robopid_installed": robopid_installed}))
    sys.exit(0)
try:
    result = simulate_fmu(path, stop_time=0.5, step_size=1e-3, output_interval=0.1,
                          start_values={"q0[2]": 0.7853981633974483},
                          output=["q[2]", "qd[3]", "ee[3]"])
    out = {name: result[name].tolist() for name in result.dtype.names}
    ok = True
except Exception as exc:
    out, ok = str(exc), False
print("RESULT=" + json.dumps({"ok": ok, "out": out,
                              "robopid_installed": robopid_installed}))
"""


def _venv_run(python, fmu, mode="run"):
    proc = run_python_in(python, fmu, mode)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT=")]
    assert lines, f"no result (rc {proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    result = json.loads(lines[-1][len("RESULT="):])
    result["log"] = proc.stdout + proc.stderr  # fmpy's default logger prints the FMU's log
    return result


def run_python_in(python, fmu, mode):
    """SCRIPT with ``python`` (no PYTHONPATH: a foreign venv must not see robopid), cwd the FMU's folder."""
    return run_process([python, "-c", SCRIPT, fmu, mode], env=clean_env(pythonpath=False), timeout=600,
                       cwd=str(Path(fmu).parent))


def test_copied_fmu_runs_in_a_fresh_venv_after_deploy(neuroarm3_fmus, fresh_venv, tmp_path):
    plant = neuroarm3_fmus["plant"]
    far = tmp_path / "elsewhere"
    far.mkdir()
    fmu = Path(shutil.copy2(plant, far / plant.name))
    python = fresh_venv()  # fmpy and pythonfmu, no numba, no robopid (tests/conftest.py)
    env = clean_env(pythonpath=False)

    # before deploy: numba is missing -> instantiation fails with a message naming it (no crash)
    before = _venv_run(python, fmu, "probe")
    assert not before["robopid_installed"]
    assert not before["ok"]
    log = before["log"]
    assert "numba" in log and "pythonfmu deploy -f NeuroArm3Plant.fmu" in log, log[-2000:]

    deploy = run_process([python.parent / "pythonfmu", "deploy", "-f", fmu], timeout=1200, env=env)
    assert deploy.returncode == 0, deploy.stderr[-2000:]

    after = _venv_run(python, fmu)
    assert not after["robopid_installed"]
    assert after["ok"], after
    # same numbers as in the development environment (own process: see test_fmu_built.py)
    here = _venv_run(sys.executable, plant)
    assert here["ok"], here
    for name in ("q[2]", "qd[3]", "ee[3]"):
        assert np.allclose(after["out"][name], here["out"][name], rtol=1e-12, atol=1e-12)
