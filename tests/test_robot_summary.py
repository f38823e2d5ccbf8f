"""``robopid robot FILE`` (issue #12 item 3): every number of the summary against Pinocchio built
from the same file (its own parser, its own merging of fixed links, CRBA and RNEA)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from child import run_process

from reference.pinocchio_ref import PinocchioReference
from robopid.cli import main
from robopid.robots.summary import format_summary, robot_summary
from robopid.robots.xacro_expand import expand_xacro

HERE = Path(__file__).resolve().parent
URDF_DIR = HERE / "urdf"
XACRO = URDF_DIR / "xacro_arm" / "demo_arm_description" / "urdf" / "demo_arm.urdf.xacro"
PACKAGES = {"demo_tools": URDF_DIR / "xacro_arm" / "demo_tools"}

PRISMATIC_ARM = """<?xml version="1.0"?>
<robot name="lift_arm">
  <link name="base"><inertial><mass value="3"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <joint name="turn" type="revolute"><parent link="base"/><child link="column"/><origin xyz="0 0 0.2"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="30" velocity="2"/></joint>
  <link name="column"><inertial><origin xyz="0.02 0 0.1"/><mass value="2"/>
    <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.025" iyz="0" izz="0.01"/></inertial></link>
  <joint name="lift" type="prismatic"><parent link="column"/><child link="carriage"/><origin xyz="0.1 0 0.3" rpy="0.3 0 0"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="0.5" effort="200" velocity="0.4"/></joint>
  <link name="carriage"><inertial><origin xyz="0.05 0.01 0"/><mass value="1.2"/>
    <inertia ixx="0.004" ixy="0" ixz="0.0005" iyy="0.005" iyz="0" izz="0.006"/></inertial></link>
</robot>
"""


def _cases(tmp_path):
    """(file, tip, xacro_args, package_dirs, plain URDF for Pinocchio)."""
    lift = tmp_path / "lift_arm.urdf"
    lift.write_text(PRISMATIC_ARM)
    expansion = tmp_path / "demo_arm.urdf"
    expansion.write_text(expand_xacro(XACRO, {"payload_kg": 0.7}, PACKAGES))
    return [
        (XACRO, None, {"payload_kg": "0.7"}, PACKAGES, expansion),
        (URDF_DIR / "vendor_arm.urdf", None, None, None, URDF_DIR / "vendor_arm.urdf"),
        (URDF_DIR / "gripper_arm.urdf", "ee_link", None, None, URDF_DIR / "gripper_arm.urdf"),
        (lift, None, None, None, lift),
    ]


def _check_against_pinocchio(summary, urdf):
    reference = PinocchioReference(urdf, [j["name"] for j in summary["joints"]],
                                   locked=summary["chain"]["locked_joints"])
    q0 = np.zeros(len(summary["joints"]))
    inertia = reference.inertia(q0)
    np.testing.assert_allclose(summary["inertia_matrix_q0"], inertia, rtol=1e-12, atol=1e-14)
    assert summary["inertia_condition_number"] == pytest.approx(np.linalg.cond(inertia), rel=1e-9)
    np.testing.assert_allclose(summary["holding_torque_q0"], -reference.gravity(q0), rtol=1e-12, atol=1e-12)
    # masses: Pinocchio's full model (every link, fixed ones merged into their joint or the universe)
    full = pin.buildModelFromUrdf(str(urdf))
    assert summary["mass"]["total_kg"] == pytest.approx(sum(i.mass for i in full.inertias), rel=1e-12)
    assert summary["mass"]["moving_kg"] == pytest.approx(
        sum(reference.model.inertias[j].mass for j in range(1, reference.model.njoints)), rel=1e-12)
    # each body: mass, centre of mass in the base frame at q = 0, principal moments
    model, data = reference.model, reference.data
    pin.forwardKinematics(model, data, reference.configuration(q0))
    for body in summary["bodies"]:
        jid = model.getJointId(body["moved_by"])
        inertia_j = model.inertias[jid]
        assert body["mass_kg"] == pytest.approx(inertia_j.mass, rel=1e-12)
        np.testing.assert_allclose(body["com_m"], data.oMi[jid].act(inertia_j.lever), atol=1e-13)
        np.testing.assert_allclose(body["principal_moments_kg_m2"], np.linalg.eigvalsh(inertia_j.inertia),
                                   rtol=1e-9, atol=1e-14)


def test_summary_numbers_match_pinocchio(tmp_path):
    for file, tip, xacro_args, package_dirs, urdf in _cases(tmp_path):
        summary = robot_summary(file, tip=tip, xacro_args=xacro_args, package_dirs=package_dirs)
        _check_against_pinocchio(summary, urdf)


def test_json_output_is_the_summary(tmp_path):
    file, _, _, _, urdf = _cases(tmp_path)[3]
    proc = run_process([sys.executable, "-m", "robopid.cli", "robot", file, "--json"], timeout=120)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary == json.loads(json.dumps(robot_summary(file)))
    _check_against_pinocchio(summary, urdf)


def test_prismatic_joints_get_metres_and_newtons(tmp_path, capsys):
    file = _cases(tmp_path)[3][0]
    summary = robot_summary(file)
    lift = summary["joints"][1]
    assert (lift["type"], lift["position_unit"], lift["effort_unit"]) == ("prismatic", "m", "N")
    assert (lift["lower"], lift["upper"], lift["effort"], lift["velocity"]) == (0.0, 0.5, 200.0, 0.4)
    assert main(["robot", str(file)]) == 0
    text = capsys.readouterr().out
    row = next(line for line in text.splitlines() if " lift " in line and "prismatic" in line)
    assert row.split()[-5:] == ["m", "200", "N", "0.4", "m/s"], row


def test_text_summary_shows_chain_locked_joints_and_masses(capsys):
    assert main(["robot", str(URDF_DIR / "gripper_arm.urdf"), "--tip", "ee_link"]) == 0
    text = capsys.readouterr().out
    summary = robot_summary(URDF_DIR / "gripper_arm.urdf", tip="ee_link")
    assert text.strip() == format_summary(summary)
    assert f"-> ee_link, {len(summary['joints'])} moving joints" in text
    assert "locked joints (off the chain, held at their lock position): " + ", ".join(
        summary["chain"]["locked_joints"]) in text
    assert f"total mass {summary['mass']['total_kg']:.6g} kg" in text
    assert f"condition number {summary['inertia_condition_number']:.4g}" in text


def test_tree_robot_without_tip_lists_the_tips(capsys):
    file = URDF_DIR / "gripper_arm.urdf"
    assert main(["robot", str(file)]) == 2
    err = capsys.readouterr().err
    for tip in ("left_finger", "right_finger", "hand"):
        assert f"robopid robot {file} --tip {tip}" in err
    assert main(["robot", str(file), "--json"]) == 2
    answer = json.loads(capsys.readouterr().out)
    assert answer["tips"] == ["left_finger", "right_finger"] and answer["fork"] == "hand"
    for tip in answer["tips"] + [answer["fork"]]:
        assert main(["robot", str(file), "--tip", tip, "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["chain"]["tip"] == tip


def test_bad_files_are_one_line_errors(tmp_path, capsys):
    assert main(["robot", str(tmp_path / "nope.urdf")]) == 2
    assert capsys.readouterr().err.strip() == f"robopid robot: error: {tmp_path / 'nope.urdf'}: URDF file not found"
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="b"><link name="a"><inertial><mass value="-1"/>'
                   '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
                   '<link name="c"/><joint name="j" type="revolute"><parent link="c"/><child link="a"/>'
                   '<axis xyz="0 0 1"/></joint></robot>')
    assert main(["robot", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "link 'a'" in err[0] and "mass" in err[0]
