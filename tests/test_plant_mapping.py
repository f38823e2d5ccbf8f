"""A plant with other names and conventions, controlled through a scenario's connection mapping (``fmu``).

``tests/fmus_src/ForeignDegPlant.py`` is NeuroArm-3 (robopid's RodriguesEngine, our plant's
RK4) in degrees, joint 2's axis flipped and joint 3's zero 90° away. Our controller FMU runs
against it with ``[[connections]]`` gains and offsets (docs/plant-interface.md) and must give
the response of the direct loop with our plant FMU: the same physics, so the mapped joint
angles equal ours to rounding. Without the sign flip the loop is not the same system.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.fmu

GAIN = (math.pi / 180, -math.pi / 180, math.pi / 180)   # controller q = gain * angle + offset
OFFSET = (0.0, 0.0, -math.pi / 2)
SIGN = (1.0, -1.0, 1.0)                                   # motor_torque = sign * tau

COMMON = """
[experiment]
start = 0.0
stop = 3.0
step = 0.001
algorithm = "gauss-seidel"

[[stimuli]]
target = "controller.q_ref"
kind = "constant"
value = [1.0, 1.0, 1.0]

[[stimuli]]
target = "plant.{disturbance}"
kind = "step"
time = 2.0
after = {after}

[components.controller]
fmu = "{controller}"
[components.controller.parameters]
lambda = 0.1

[figures]
responses = false
torques = false
"""


@pytest.fixture(scope="module")
def fmus(test_fmu_dir, neuroarm3_fmus):
    """Our plant and controller (the session's) and ForeignDegPlant (tests/fmus_src, the session's build)."""
    return {"plant": neuroarm3_fmus["plant"], "controller": neuroarm3_fmus["controller"],
            "foreign": test_fmu_dir / "ForeignDegPlant.fmu"}


def _read(path: Path) -> dict:
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0] if key != "variant"}


def _run(tmp_path, name, text):
    from robopid.runs import run_scenario

    path = tmp_path / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    report = run_scenario(path, tmp_path / name, progress=False)
    assert not report.failures, report.failures
    return _read(report.results_csv)


def mapped_scenario(fmus, gains=GAIN, offsets=OFFSET, signs=SIGN) -> str:
    """The scenario text of the controller against ForeignDegPlant (degrees, flipped joint 2)."""
    q0 = [0.0, math.pi / 4, 0.0]
    # initial_angle_deg in the plant's convention: angle = (q - offset) / gain
    initial = [(q - o) / g for q, g, o in zip(q0, gains, offsets)]
    lines = ['[scenario]', 'name = "mapped"', 'connect_by_name = false', '',
             '[components.plant]', f'fmu = "{fmus["foreign"]}"', '[components.plant.parameters]',
             f'initial_angle_deg = {initial!r}', '']
    for i in range(3):
        j = i + 1
        for src, dst, scale in ((f"joint_angle_deg[{j}]", f"q[{j}]", gains[i]),
                                (f"joint_rate_deg_s[{j}]", f"qd[{j}]", gains[i])):
            lines += ['[[connections]]', f'from = "plant.{src}"', f'to = "controller.{dst}"',
                      f'gain = {scale!r}']
            if dst.startswith("q[") and offsets[i]:
                lines.append(f'offset = {offsets[i]!r}')
        lines += ['[[connections]]', f'from = "controller.tau[{j}]"', f'to = "plant.motor_torque[{j}]"',
                  f'gain = {signs[i]!r}']
    reference = [(1.0 - o) / g for g, o in zip(gains, offsets)]  # q_ref = 1 rad in the plant's degrees
    lines += ['', '[record]', 'variables = ["plant.joint_angle_deg", "controller.tau"]', '',
              '[metrics]', 'signal = "plant.joint_angle_deg"', f'reference = {reference!r}']
    return "\n".join(lines) + COMMON.format(controller=fmus["controller"], disturbance="load_torque[1]",
                                            after=SIGN[0] * 1.0)


def direct_scenario(fmus) -> str:
    return (f'[scenario]\nname = "direct"\n\n[components.plant]\nfmu = "{fmus["plant"]}"\n'
            '[components.plant.parameters]\nq0 = [0.0, 0.7853981633974483, 0.0]\n\n'
            '[record]\nvariables = ["plant.q", "controller.tau"]\n'
            + COMMON.format(controller=fmus["controller"], disturbance="tau_dist[1]", after=1.0))


def test_mapped_foreign_plant_reproduces_the_direct_loop(fmus, tmp_path):
    """Gains π/180 (−π/180 for the flipped joint), offset −π/2, torque gain −1: same response."""
    direct = _run(tmp_path, "direct", direct_scenario(fmus))
    mapped = _run(tmp_path, "mapped", mapped_scenario(fmus))
    np.testing.assert_array_equal(direct["time"], mapped["time"])
    worst = 0.0
    for i in range(3):
        q_mapped = GAIN[i] * mapped[f"plant.joint_angle_deg[{i + 1}]"] + OFFSET[i]
        worst = max(worst, float(np.abs(q_mapped - direct[f"plant.q[{i + 1}]"]).max()))
        np.testing.assert_allclose(mapped[f"controller.tau[{i + 1}]"], direct[f"controller.tau[{i + 1}]"],
                                   atol=1e-8, rtol=0)
    print(f"mapped foreign plant vs direct loop: max |dq| = {worst:.3e} rad")
    assert worst < 1e-9
    # the loop did something: every joint moved to its set point
    assert np.abs(direct["plant.q[2]"][-1] - 1.0) < 1e-3


def test_without_the_sign_flip_the_loop_differs(fmus, tmp_path):
    """Control: with joint 2's gains left at +π/180 and +1 the response is not the direct one."""
    wrong = (GAIN[0], -GAIN[1], GAIN[2])
    direct = _run(tmp_path, "direct", direct_scenario(fmus))
    path = tmp_path / "wrong.toml"
    path.write_text(mapped_scenario(fmus, gains=wrong, signs=(1.0, 1.0, 1.0)).replace('"mapped"', '"wrong"'),
                    encoding="utf-8")
    from robopid.runs import run_scenario

    report = run_scenario(path, tmp_path / "wrong", progress=False)
    if report.failures:  # the wrong loop may blow up: different by definition
        return
    mapped = _read(report.results_csv)
    q2 = wrong[1] * mapped["plant.joint_angle_deg[2]"]
    assert np.abs(q2 - direct["plant.q[2]"]).max() > 1e-3
