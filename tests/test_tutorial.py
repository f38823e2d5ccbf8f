"""docs/tutorial/README.md works as written (marked ``fmu``).

The tutorial's ```sh blocks are extracted from the markdown and run, in order, with bash
(``set -e``) in a temporary copy of the repository's files (what ``git ls-files`` lists: a
fresh clone of the working tree, without built FMUs or results), with this environment's
``python`` and ``robopid`` first on the PATH. Then the tutorial's claims are checked against
the files it made: every FMU validates, the nominal loop meets the analytic response, and the
Pinocchio plant agrees with ours.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from child import run_process

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parent.parent
TUTORIAL = ROOT / "docs" / "tutorial" / "README.md"


def shell_blocks(text: str) -> list[str]:
    """The contents of the ```sh fenced blocks of a markdown text, in order."""
    return re.findall(r"^```sh\n(.*?)^```", text, re.S | re.M)


def _repo_copy(dest: Path) -> None:
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout.split("\n")
    for name in filter(None, listed):
        source = ROOT / name
        if source.is_file() and not name.startswith(("fmus/", "results/")):
            target = dest / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)


@pytest.fixture(scope="module")
def tutorial_run(tmp_path_factory):
    """Run every shell block in a repo copy; (copy dir, [(block, stdout)])."""
    work = tmp_path_factory.mktemp("tutorial")
    _repo_copy(work)
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    outputs = []
    for block in shell_blocks(TUTORIAL.read_text(encoding="utf-8")):
        proc = run_process(["bash", "-e", "-c", block], cwd=work, env=env, timeout=600)
        assert proc.returncode == 0, (f"tutorial block failed (rc {proc.returncode}):\n{block}\n"
                                      f"stdout:\n{proc.stdout[-3000:]}\nstderr:\n{proc.stderr[-3000:]}")
        outputs.append((block, proc.stdout))
    return work, outputs


def test_tutorial_has_the_documented_steps():
    blocks = shell_blocks(TUTORIAL.read_text(encoding="utf-8"))
    joined = "\n".join(blocks)
    assert "python build_fmus.py --robot docs/tutorial/scara.urdf --name Scara" in joined
    assert "robopid run scenarios/scara_step.toml" in joined
    assert len(blocks) >= 4


def test_tutorial_commands_build_valid_fmus_and_results(tutorial_run):
    from fmpy.validation import validate_fmu

    work, outputs = tutorial_run
    for name in ("ScaraPlant", "ScaraController", "ScaraPinocchioPlant"):
        path = work / "fmus" / f"{name}.fmu"
        assert path.is_file(), path
        assert validate_fmu(str(path)) == [], name
    out = work / "results" / "scara_step"
    for name in ("results.csv", "summary.md", "responses.png", "torques.png"):
        assert (out / name).is_file(), name
    assert "max |q_ours - q_pinocchio| =" in outputs[-1][1]


def test_tutorial_claims_hold(tutorial_run):
    """Nominal: (λs/4+1)/(λs+1)⁴ within 1 % of each step (revolute and prismatic); Pinocchio = ours."""
    from scipy import signal

    from robopid.results import read_results_csv

    work, _ = tutorial_run
    runs = read_results_csv(work / "results" / "scara_step" / "results.csv")
    assert set(runs) == {"nominal", "+20% masses", "Pinocchio plant"}
    lam, ref = 0.2, (0.5, -0.5, 0.05, 1.0)
    nominal = runs["nominal"]
    before = nominal.time < 2.0
    num, den = [lam / 4, 1.0], np.polynomial.polynomial.polypow([1.0, lam], 4)[::-1]
    _, y = signal.step(signal.lti(num, den), T=nominal.time[before])
    for j in range(4):
        err = np.abs(nominal[f"plant.q[{j + 1}]"][before] - ref[j] * y).max() / abs(ref[j])
        assert err < 0.01, f"joint {j + 1}: {err:.3%} of the step"
        dq = np.abs(nominal[f"plant.q[{j + 1}]"] - runs["Pinocchio plant"][f"plant.q[{j + 1}]"]).max()
        assert dq < 1e-8, f"joint {j + 1}: Pinocchio plant differs by {dq:.3e}"
    # the mass variation shows up in the quill (gravity compensation 20 % short)
    assert np.abs(runs["+20% masses"]["plant.q[3]"] - nominal["plant.q[3]"]).max() > 1e-3
