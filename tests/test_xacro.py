"""xacro input (issue #12 item 2): a small self-contained xacro arm (args, properties, math, a
macro, includes relative to its folder, from its own package and from a second package) against
its hand-expanded URDF and against Pinocchio; the errors of the expansion name file and line."""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import pytest

from child import run_process

from reference.pinocchio_ref import PinocchioReference
from robopid.errors import RobotDescriptionError
from robopid.robots import load_chain_model, load_robot
from robopid.robots.xacro_expand import expand_xacro, parse_package_dir, parse_xacro_arg

HERE = Path(__file__).resolve().parent
ARM_DIR = HERE / "urdf" / "xacro_arm"
XACRO = ARM_DIR / "demo_arm_description" / "urdf" / "demo_arm.urdf.xacro"
EXPANDED = ARM_DIR / "demo_arm_expanded.urdf"
PACKAGES = {"demo_tools": ARM_DIR / "demo_tools"}
ARRAYS = ("axis", "first_joint_origin", "joint_to_next", "joint_to_com", "mass", "inertia_com", "gravity",
          "lower", "upper", "effort", "velocity")


def assert_same_chain(ours, reference, names=None):
    """Same joints (renamed by ``names``) and the same numbers to 1e-12 (relative to the largest)."""
    names = names or (lambda name: name)
    assert ours.joint_names == tuple(names(j) for j in reference.joint_names)
    assert ours.link_names == tuple(names(n) for n in reference.link_names)
    assert ours.tool_name == names(reference.tool_name)
    assert ours.joint_types == reference.joint_types
    for field in ARRAYS:
        a, b = getattr(ours, field), getattr(reference, field)
        scale = max(float(np.max(np.abs(b[np.isfinite(b)]), initial=0.0)), 1e-300)
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=field)
        assert np.max(np.abs(a[np.isfinite(a)] - b[np.isfinite(b)]), initial=0.0) <= 1e-12 * scale, field


def _expanded_with_payload(tmp_path, payload_kg) -> Path:
    """The hand-expanded URDF with the flange payload mass edited (the payload_kg argument)."""
    root = ElementTree.parse(EXPANDED).getroot()
    for link in root.iter("link"):
        if link.get("name") == "flange":
            link.find("inertial/mass").set("value", repr(float(payload_kg)))
    path = tmp_path / "expanded_payload.urdf"
    path.write_text(ElementTree.tostring(root, encoding="unicode"))
    return path


def test_xacro_arm_equals_its_hand_expanded_urdf():
    ours = load_chain_model(XACRO, package_dirs=PACKAGES)
    assert_same_chain(ours, load_chain_model(EXPANDED))
    assert ours.tool_name == "tool0"  # the standard tool frame of the two fixed leaves (tool0, ee_link)


def test_xacro_args_override_defaults(tmp_path):
    ours = load_chain_model(XACRO, package_dirs=PACKAGES, xacro_args={"prefix": "left_", "payload_kg": 1.5})
    reference = load_chain_model(_expanded_with_payload(tmp_path, 1.5))
    assert_same_chain(ours, reference, names=lambda name: f"left_{name}")
    assert ours.mass[2] == pytest.approx(1.0 + 1.5, rel=1e-15)


def test_xacro_arm_matches_pinocchio(tmp_path):
    """Our loader and dynamics from the xacro file against Pinocchio from its expansion."""
    robot = load_robot(XACRO, package_dirs=PACKAGES, xacro_args={"payload_kg": "0.8"})
    expansion = tmp_path / "expanded.urdf"
    expansion.write_text(expand_xacro(XACRO, xacro_args={"payload_kg": "0.8"}, package_dirs=PACKAGES))
    reference = PinocchioReference(expansion, robot.joint_names)
    rng = np.random.default_rng(12)
    for _ in range(5):
        q, qd, tau = rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 3), rng.uniform(-5, 5, 3)
        np.testing.assert_allclose(robot.inertia(q), reference.inertia(q), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(robot.gravity(q), reference.gravity(q), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(robot.coriolis_force(q, qd), reference.coriolis_force(q, qd),
                                   rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(robot.forward_dynamics(q, qd, tau), reference.forward_dynamics(q, qd, tau),
                                   rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(robot.end_effector(q), reference.frame_position(q, "tool0"), atol=1e-13)


def test_meshes_are_never_needed():
    """The arm's visual meshes are package:// files that do not exist; loading does not care."""
    text = expand_xacro(XACRO, package_dirs=PACKAGES)
    assert "package://demo_arm_description/meshes/shoulder_link.stl" in text
    assert not (ARM_DIR / "demo_arm_description" / "meshes").exists()


# --------------------------------------------------------------------------- errors


def _arm_copy(tmp_path, replace=None, name="demo_arm.urdf.xacro") -> Path:
    """A copy of the demo arm's package tree with ``replace`` = (old, new) applied to ``name``."""
    import shutil

    shutil.copytree(ARM_DIR, tmp_path / "arm")
    target = next((tmp_path / "arm").rglob(name))
    if replace:
        text = target.read_text()
        assert replace[0] in text
        target.write_text(text.replace(*replace, 1))
    return tmp_path / "arm" / "demo_arm_description" / "urdf" / "demo_arm.urdf.xacro"


def _line_of(path: Path, fragment: str) -> int:
    return next(k for k, line in enumerate(path.read_text().splitlines(), start=1)
                if fragment in line and "<!--" not in line)


def _packages(tmp_path):
    return {"demo_tools": tmp_path / "arm" / "demo_tools"}


def test_undefined_property_names_file_and_line(tmp_path):
    path = _arm_copy(tmp_path, ('velocity="3.14"/>\n  </joint>\n  <joint name="${prefix}elbow_joint"',
                                'velocity="${max_speed}"/>\n  </joint>\n  <joint name="${prefix}elbow_joint"'))
    with pytest.raises(RobotDescriptionError) as info:
        load_chain_model(path, package_dirs=_packages(tmp_path))
    assert f"{path}, line {_line_of(path, '${max_speed}')}: xacro:" in str(info.value)
    assert "max_speed" in str(info.value)


def test_error_inside_an_included_macro_names_the_included_file(tmp_path):
    path = _arm_copy(tmp_path, ("${mass * radius**2 / 2}", "${mass * radus**2 / 2}"), name="link_macros.xacro")
    macros = path.parent / "link_macros.xacro"
    with pytest.raises(RobotDescriptionError) as info:
        load_chain_model(path, package_dirs=_packages(tmp_path))
    assert f"{macros}, line {_line_of(macros, 'radus')}: xacro:" in str(info.value)


def test_malformed_included_file_names_file_and_line(tmp_path):
    path = _arm_copy(tmp_path, ('<link name="${prefix}tool0"/>', '<link name="${prefix}tool0">'), name="tool.xacro")
    tool = tmp_path / "arm" / "demo_tools" / "urdf" / "tool.xacro"
    with pytest.raises(RobotDescriptionError, match=rf"{tool}, line \d+: malformed XML .*included from {path}"):
        load_chain_model(path, package_dirs=_packages(tmp_path))


def test_missing_package_says_how_to_name_it():
    with pytest.raises(RobotDescriptionError) as info:
        load_chain_model(XACRO)
    message = str(info.value)
    line = _line_of(XACRO, 'filename="$(find demo_tools)')
    assert f"{XACRO}, line {line}:" in message
    assert "package 'demo_tools' not found" in message and "--package-dir demo_tools=PATH" in message


def test_missing_include_file_is_named(tmp_path):
    path = _arm_copy(tmp_path, ('filename="link_macros.xacro"', 'filename="link_macro.xacro"'))
    with pytest.raises(RobotDescriptionError, match=rf"{path}.*link_macro\.xacro"):
        load_chain_model(path, package_dirs=_packages(tmp_path))


def test_undeclared_xacro_argument_lists_the_declared_ones():
    with pytest.raises(RobotDescriptionError, match=r"'payload' not declared.*declared: payload_kg, prefix"):
        load_chain_model(XACRO, package_dirs=PACKAGES, xacro_args={"payload": "1"})


def test_argument_used_without_declaration_is_required(tmp_path):
    """``$(arg payload_kg)`` with no ``<xacro:arg>`` declaring it: an error naming the line that uses
    it, unless given (xacro accepts arguments that are used but not declared)."""
    path = _arm_copy(tmp_path, ('<xacro:arg name="payload_kg" default="0.5"/>', ''))
    with pytest.raises(RobotDescriptionError) as info:
        load_chain_model(path, package_dirs=_packages(tmp_path))
    assert f"{path}, line {_line_of(path, '$(arg payload_kg)')}: xacro:" in str(info.value)
    assert "payload_kg" in str(info.value)
    assert load_chain_model(path, package_dirs=_packages(tmp_path), xacro_args={"payload_kg": 2}).mass[2] == 3.0


def test_xacro_arguments_on_a_plain_urdf_are_refused():
    with pytest.raises(RobotDescriptionError, match=r"demo_arm_expanded\.urdf: xacro arguments prefix given"):
        load_chain_model(EXPANDED, xacro_args={"prefix": "a_"})


def test_command_line_forms():
    assert parse_xacro_arg("prefix:=left_") == ("prefix", "left_")
    assert parse_xacro_arg("empty:=") == ("empty", "")
    for bad in ("prefix", "prefix=left", ":=x"):
        with pytest.raises(RobotDescriptionError, match="expected NAME:=VALUE"):
            parse_xacro_arg(bad)
    assert parse_package_dir(f"demo_tools={ARM_DIR / 'demo_tools'}") == ("demo_tools", ARM_DIR / "demo_tools")
    with pytest.raises(RobotDescriptionError, match="is not a folder"):
        parse_package_dir("demo_tools=/nowhere/at/all")
    with pytest.raises(RobotDescriptionError, match="expected NAME=PATH"):
        parse_package_dir("/just/a/path")


def test_robot_command_takes_xacro_options():
    """``robopid robot`` with --xacro-arg/--package-dir; bad forms are one-line usage errors (2)."""
    from robopid.cli import main

    def run(*args):
        return run_process([sys.executable, "-m", "robopid.cli", *args], timeout=120)

    proc = run("robot", str(XACRO), "--package-dir", f"demo_tools={ARM_DIR / 'demo_tools'}",
               "--xacro-arg", "prefix:=r_", "--json")
    assert proc.returncode == 0, proc.stderr
    import json

    summary = json.loads(proc.stdout)
    assert summary["xacro_args"] == {"prefix": "r_"} and summary["chain"]["tip"] == "r_tool0"
    assert main(["robot", str(XACRO), "--xacro-arg", "prefix"]) == 2
    proc = run("robot", str(XACRO), "--xacro-arg", "prefix")
    assert proc.returncode == 2 and "expected NAME:=VALUE" in proc.stderr and "Traceback" not in proc.stderr
    proc = run("robot", str(XACRO))
    assert proc.returncode == 2 and "--package-dir demo_tools=PATH" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


# --------------------------------------------------------------------------- FMUs from a xacro file


@pytest.mark.fmu
def test_build_fmus_from_xacro_runs_like_pinocchio(tmp_path):
    """``build_fmus.py --robot X.urdf.xacro`` (name derived from the file, --xacro-arg,
    --package-dir): the chain is printed and recorded in the modelDescription, the engine plant
    carries the expansion, and our plant FMU and the Pinocchio plant FMU built from it agree."""
    import json
    import zipfile

    from fmpy import simulate_fmu

    root = HERE.parent
    proc = run_process(
        [sys.executable, root / "build_fmus.py", "--robot", XACRO, "--out", tmp_path,
         "--xacro-arg", "payload_kg:=0.7", "--package-dir", f"demo_tools={ARM_DIR / 'demo_tools'}",
         "--engines", "pinocchio", "--status-shim", "off"], timeout=600, cwd=str(root))
    assert proc.returncode == 0, proc.stderr
    assert "chain base_link → tool0 (3 joints: shoulder_pan_joint, shoulder_lift_joint, elbow_joint)" in proc.stdout
    assert "locked joints: none" in proc.stdout
    names = sorted(p.name for p in tmp_path.glob("*.fmu"))
    assert names == ["DemoArmController.fmu", "DemoArmPinocchioPlant.fmu", "DemoArmPlant.fmu"]
    model = load_chain_model(XACRO, package_dirs=PACKAGES, xacro_args={"payload_kg": "0.7"})
    for name in names:
        with zipfile.ZipFile(tmp_path / name) as archive:
            description = ElementTree.fromstring(archive.read("modelDescription.xml"))
            chain = description.find("VendorAnnotations/Tool[@name='robopid']/Chain")
            assert chain.get("tip") == "tool0" and chain.get("base") == "base_link"
            assert chain.get("joints") == " ".join(model.joint_names) and chain.get("lockedJoints") == ""
            assert "chain base_link -> tool0, locked joints: none" in description.get("description")
            carried = json.loads(archive.read("resources/robot.json"))
            np.testing.assert_array_equal(carried["mass"], model.mass)
            if "Pinocchio" in name:
                urdf = archive.read("resources/robot.urdf").decode()
                assert "xacro" not in urdf.split("-->")[-1] and 'value="0.7"' in urdf

    inputs = np.array([(0.0, 1.0, -2.0, 0.5)], dtype=[("time", float), ("tau[1]", float), ("tau[2]", float),
                                                     ("tau[3]", float)])
    runs = [simulate_fmu(str(tmp_path / name), stop_time=0.2, output_interval=1e-3, input=inputs,
                         output=["q[1]", "q[2]", "q[3]"], start_values={"q0[2]": 0.3})
            for name in ("DemoArmPlant.fmu", "DemoArmPinocchioPlant.fmu")]
    for joint in ("q[1]", "q[2]", "q[3]"):
        np.testing.assert_allclose(runs[0][joint], runs[1][joint], rtol=0, atol=1e-7)
    assert np.ptp(runs[0]["q[2]"]) > 0.01  # the arm moved
