"""URDF loader: conversion to the paper convention, fixed-link merging, chain choice, rejections.

Expected values are computed by hand in the tests (rotations, parallel axis theorem) or taken
from the URDF text; the dynamics cross-checks against Pinocchio are in test_vs_pinocchio.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robopid.errors import RobotDescriptionError
from robopid.robots import builtin_robots, builtin_urdf_path, load_chain_model
from robopid.robots import urdf as urdf_module

HERE = Path(__file__).resolve().parent
URDF_DIR = HERE / "urdf"


# --------------------------------------------------------------------------- URDF builder


def inertial(mass=1.0, diag=(0.01, 0.02, 0.025), xyz="0 0 0", rpy="0 0 0", off=(0, 0, 0)):
    ixx, iyy, izz = diag
    ixy, ixz, iyz = off
    return (
        f'<inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{mass!r}"/>'
        f'<inertia ixx="{ixx!r}" ixy="{ixy!r}" ixz="{ixz!r}" iyy="{iyy!r}" iyz="{iyz!r}" izz="{izz!r}"/>'
        "</inertial>"
    )


def link(name, body=None):
    """A link; ``body`` = inertial XML, None for a massless frame link."""
    return f'<link name="{name}">{body or ""}</link>'


def joint(name, kind, parent, child, xyz="0 0 0", rpy="0 0 0", axis="0 0 1", extra=""):
    limit = '<limit lower="-2" upper="2" effort="10" velocity="3"/>' if kind in ("revolute", "prismatic") else ""
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{limit}{extra}</joint>'
    )


def write(tmp_path, *elements, name="test_robot", filename="robot.urdf"):
    path = tmp_path / filename
    path.write_text(f'<?xml version="1.0"?>\n<robot name="{name}">\n' + "\n".join(elements) + "\n</robot>\n")
    return path


def two_link(tmp_path, **kwargs):
    """base → j1 (revolute z) → l1 → j2 (revolute y) → l2."""
    return write(
        tmp_path,
        link("base"),
        joint("j1", "revolute", "base", "l1"),
        link("l1", inertial()),
        joint("j2", "revolute", "l1", "l2", xyz="0 0 0.3", axis="0 1 0"),
        link("l2", inertial(xyz="0.1 0 0")),
        **kwargs,
    )


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# --------------------------------------------------------------------------- built-ins


def test_builtin_robots_listed_and_loadable():
    assert builtin_robots() == ["neuroarm3", "neuroarm6"]
    for name in builtin_robots():
        path = builtin_urdf_path(name)
        assert path.is_file() and path.suffix == ".urdf"
        model = load_chain_model(path)
        assert model.name == name
        assert model.tool_name == "tool0"
        assert model.locked_joints == ()
    assert builtin_urdf_path("NeuroArm3") == builtin_urdf_path("neuroarm3")


def test_unknown_builtin_lists_builtins():
    with pytest.raises(RobotDescriptionError, match="neuroarm7.*neuroarm3, neuroarm6"):
        builtin_urdf_path("neuroarm7")


def test_neuroarm3_structure():
    model = load_chain_model(builtin_urdf_path("neuroarm3"))
    assert model.n == 3
    assert model.joint_names == ("base_yaw", "shoulder_pitch", "elbow_pitch")
    assert model.joint_types == ("revolute",) * 3
    np.testing.assert_array_equal(model.axis, [[0, 0, 1], [0, 1, 0], [0, 1, 0]])
    np.testing.assert_allclose(model.first_joint_origin, [0, 0, 0.10])
    # O1O2, O2O3 from the URDF; O3 → tool0 = forearm 0.20 + wrist roll 0.05 + 0.03 + 0.05 (flange),
    # all along +z: at q = 0 the arm is stretched straight up.
    np.testing.assert_allclose(model.joint_to_next, [[0, 0, 0.10], [0, 0, 0.28], [0, 0, 0.33]], atol=1e-15)
    np.testing.assert_allclose(model.effort, [20, 30, 15])
    np.testing.assert_allclose(model.velocity, [3, 3, 3])
    np.testing.assert_allclose(model.upper, [2.9671, 1.7453, 2.0944])
    np.testing.assert_allclose(model.lower, [-2.9671, -1.7453, -2.0944])
    np.testing.assert_allclose(model.gravity, [0, 0, -9.81])


def _cylinder_z(m, r, length):
    """(I_transverse, I_axial) of a uniform solid cylinder with its axis along z, kg·m²."""
    return m * (3 * r**2 + length**2) / 12, m * r**2 / 2


def _merge_on_z(parts):
    """Lump parts (mass, COM z, I_transverse, I_axial), all COMs on the z axis, by hand.

    Returns (mass, COM z, I_transverse, I_axial) about the common COM (parallel axis theorem).
    """
    m = sum(p[0] for p in parts)
    z = sum(p[0] * p[1] for p in parts) / m
    transverse = sum(p[2] + p[0] * (p[1] - z) ** 2 for p in parts)
    axial = sum(p[3] for p in parts)  # all COMs on the z axis: no transfer term about z
    return m, z, transverse, axial


def test_neuroarm3_upper_arm_is_tube_plus_shoulder_counterweight():
    """Upper arm = 1.2 kg tube (0 … 0.28 m) + 1.6 kg counterweight 0.30 m below the shoulder axis."""
    model = load_chain_model(builtin_urdf_path("neuroarm3"))
    m, z, it, ia = _merge_on_z([
        (1.2, 0.14, *_cylinder_z(1.2, 0.03, 0.28)),
        (1.6, -0.30, *_cylinder_z(1.6, 0.04, 0.05)),
    ])
    assert m == pytest.approx(2.8, rel=1e-14)
    assert z == pytest.approx(-0.312 / 2.8, rel=1e-14)
    assert model.mass[1] == pytest.approx(m, rel=1e-14)
    # the URDF stores the hand-merged COM and tensor to 9 significant digits
    np.testing.assert_allclose(model.joint_to_com[1], [0, 0, z], rtol=1e-8, atol=1e-15)
    np.testing.assert_allclose(model.inertia_com[1], np.diag([it, it, ia]), rtol=1e-8, atol=1e-18)


def test_neuroarm3_forearm_merges_wrist_links_by_hand():
    """Forearm body = forearm tube + elbow counterweight + wrist_roll_link + wrist_pitch_link + flange."""
    model = load_chain_model(builtin_urdf_path("neuroarm3"))
    # (mass, COM z from the elbow axis, I_transverse, I_axial) of the five parts, the elementary
    # values typed from their shapes (not from the merged forearm inertial in the URDF).
    parts = [
        (0.6, 0.10, *_cylinder_z(0.6, 0.025, 0.20)),           # forearm tube
        (0.3, -0.25, *_cylinder_z(0.3, 0.03, 0.04)),           # elbow counterweight
        (0.15, 0.20 + 0.025, *_cylinder_z(0.15, 0.02, 0.05)),  # wrist roll housing
    ]
    m, z, it, ia = _merge_on_z(parts)
    # the two boxes have different moments about x and y: lump them separately
    boxes = [  # (mass, COM z, Ixx, Iyy, Izz): box a (x) × b (y) × c (z)
        (0.12, 0.25 + 0.015, 0.12 * (0.04**2 + 0.03**2) / 12, 0.12 * (0.04**2 + 0.03**2) / 12,
         0.12 * (0.04**2 + 0.04**2) / 12),                      # wrist pitch block 0.04 × 0.04 × 0.03
        (0.2, 0.28 + 0.025, 0.2 * (0.06**2 + 0.05**2) / 12, 0.2 * (0.03**2 + 0.05**2) / 12,
         0.2 * (0.03**2 + 0.06**2) / 12),                       # flange + gripper 0.03 × 0.06 × 0.05
    ]
    mass = m + sum(b[0] for b in boxes)
    com = (m * z + sum(b[0] * b[1] for b in boxes)) / mass
    transfer = m * (z - com) ** 2 + sum(b[0] * (b[1] - com) ** 2 for b in boxes)
    ixx = it + transfer + sum(b[2] for b in boxes)
    iyy = it + transfer + sum(b[3] for b in boxes)
    izz = ia + sum(b[4] for b in boxes)  # all COMs on the z axis: no transfer term about z
    assert mass == pytest.approx(1.37, rel=1e-14)
    # the three wrist parts of the loaded body: 0.47 kg with COM ≈ 0.07 m beyond the wrist roll
    # joint (the lumped wrist the counterbalance was designed with)
    wrist_com = (model.mass[2] * model.joint_to_com[2][2] - 0.9 * (-0.015 / 0.9)) / 0.47 - 0.20
    assert 0.068 < wrist_com < 0.071
    np.testing.assert_allclose(model.mass, [0.8, 2.8, mass], rtol=1e-14)
    # rtol 1e-8: the forearm inertial in the URDF is hand-merged and rounded to 9 digits, the
    # elementary wrist tensors to 6
    np.testing.assert_allclose(model.joint_to_com[2], [0, 0, com], rtol=1e-8, atol=1e-15)
    np.testing.assert_allclose(model.inertia_com[2], np.diag([ixx, iyy, izz]), rtol=1e-6, atol=1e-18)
    np.testing.assert_allclose(model.joint_to_com[0], [0, 0, 0.05], atol=1e-15)


def test_neuroarm6_spherical_wrist_axes_intersect():
    model = load_chain_model(builtin_urdf_path("neuroarm6"))
    assert model.n == 6
    points = model.first_joint_origin + np.vstack([np.zeros(3), np.cumsum(model.joint_to_next, axis=0)])
    wrist = points[3:6]
    axes = model.axis[3:6]
    centre = points[4]  # joint 5 sits in the wrist centre
    for origin, axis in zip(wrist, axes):
        offset = centre - origin
        # distance from the wrist centre to each wrist axis line
        assert np.linalg.norm(offset - (offset @ axis) * axis) < 1e-15
    # stretched straight up at q = 0: shoulder at 0.20 m, elbow 0.48 m, W 0.73 m, tool0 0.81 m
    np.testing.assert_allclose(centre, [0, 0, 0.73], atol=1e-15)
    np.testing.assert_allclose(points[6], [0, 0, 0.81], atol=1e-15)
    np.testing.assert_array_equal(axes, [[0, 0, 1], [0, 1, 0], [0, 0, 1]])


# --------------------------------------------------------------------------- conversion


def test_rotated_joint_frames_to_base_axes(tmp_path):
    """Axes, joint points and COMs follow the rpy chain (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    r1, p1, y1 = 0.3, -0.4, 0.7
    r2, p2, y2 = -1.1, 0.2, 2.5
    path = write(
        tmp_path,
        link("base"),
        joint("j1", "revolute", "base", "l1", xyz="0.1 0.2 0.3", rpy=f"{r1!r} {p1!r} {y1!r}", axis="0 0 1"),
        link("l1", inertial(mass=2.0, xyz="0.05 -0.02 0.1", rpy="0.2 0.1 -0.3")),
        joint("j2", "prismatic", "l1", "l2", xyz="0.0 0.4 0.1", rpy=f"{r2!r} {p2!r} {y2!r}", axis="1 0 0"),
        link("l2", inertial(mass=1.0, xyz="0.2 0 0")),
        joint("tip", "fixed", "l2", "tool", xyz="0 0 0.15"),
        link("tool"),
    )
    model = load_chain_model(path)
    R1 = rot_z(y1) @ rot_y(p1) @ rot_x(r1)
    R2 = R1 @ rot_z(y2) @ rot_y(p2) @ rot_x(r2)
    O1 = np.array([0.1, 0.2, 0.3])
    O2 = O1 + R1 @ [0.0, 0.4, 0.1]
    tool = O2 + R2 @ [0, 0, 0.15]
    np.testing.assert_allclose(model.first_joint_origin, O1, atol=1e-15)
    np.testing.assert_allclose(model.axis, [R1 @ [0, 0, 1], R2 @ [1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(model.joint_to_next, [O2 - O1, tool - O2], atol=1e-15)
    np.testing.assert_allclose(model.joint_to_com[0], R1 @ [0.05, -0.02, 0.1], atol=1e-15)
    np.testing.assert_allclose(model.joint_to_com[1], R2 @ [0.2, 0, 0], atol=1e-15)
    Rc = R1 @ rot_z(-0.3) @ rot_y(0.1) @ rot_x(0.2)
    np.testing.assert_allclose(model.inertia_com[0], Rc @ np.diag([0.01, 0.02, 0.025]) @ Rc.T, atol=1e-16)
    assert model.joint_types == ("revolute", "prismatic")


def test_fixed_child_with_rotations_merged_by_hand(tmp_path):
    """Parent rod rotated by its inertial rpy; fixed child rotated by its joint rpy."""
    a, b, c = 0.001, 0.004, 0.0045  # parent principal moments
    d, e, f = 0.0002, 0.0003, 0.0004  # child principal moments
    path = write(
        tmp_path,
        link("base"),
        joint("j1", "revolute", "base", "l1", axis="0 0 1"),
        link("l1", inertial(mass=2.0, diag=(a, b, c), xyz="0.1 0 0", rpy="0 0 1.5707963267948966")),
        joint("weld", "fixed", "l1", "l1b", xyz="0.3 0 0", rpy="1.5707963267948966 0 0"),
        link("l1b", inertial(mass=0.5, diag=(d, e, f), xyz="0 0 0.1")),
    )
    model = load_chain_model(path)
    # parent: rotation about z by 90° swaps x and y moments; COM at (0.1, 0, 0).
    # child: frame rotated 90° about x; its local (0, 0, 0.1) points along −y: COM (0.3, −0.1, 0);
    # rotation about x swaps y and z moments.
    m = 2.5
    com = (2.0 * np.array([0.1, 0, 0]) + 0.5 * np.array([0.3, -0.1, 0])) / m
    d1 = np.array([0.1, 0, 0]) - com
    d2 = np.array([0.3, -0.1, 0]) - com

    def transfer(mass, dv):
        return mass * ((dv @ dv) * np.eye(3) - np.outer(dv, dv))

    expected = np.diag([b, a, c]) + transfer(2.0, d1) + np.diag([d, f, e]) + transfer(0.5, d2)
    assert model.n == 1
    assert model.mass[0] == pytest.approx(m)
    np.testing.assert_allclose(model.joint_to_com[0], com, atol=1e-15)
    np.testing.assert_allclose(model.inertia_com[0], expected, rtol=1e-12, atol=1e-17)
    # several fixed leaves? no: l1b is the single fixed descendant → it is the tool link.
    assert model.tool_name == "l1b"
    np.testing.assert_allclose(model.joint_to_next[0], [0.3, 0, 0], atol=1e-15)


def test_axis_normalized_default_and_continuous(tmp_path):
    path = write(
        tmp_path,
        link("base"),
        joint("j1", "continuous", "base", "l1", axis="0 0 2",
              extra='<limit effort="7" velocity="0"/>'),
        link("l1", inertial()),
        '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>'
        '<limit lower="-1" upper="1.5" effort="0" velocity="2"/></joint>',
        link("l2", inertial()),
    )
    model = load_chain_model(path)
    np.testing.assert_array_equal(model.axis, [[0, 0, 1], [1, 0, 0]])  # default axis is x
    assert model.joint_types == ("revolute", "revolute")
    np.testing.assert_array_equal(model.lower, [-np.inf, -1])
    np.testing.assert_array_equal(model.upper, [np.inf, 1.5])
    # effort/velocity 0 mean "unknown" in generated URDFs: stored as no limit.
    np.testing.assert_array_equal(model.effort, [7, np.inf])
    np.testing.assert_array_equal(model.velocity, [np.inf, 2])


def test_gravity_argument(tmp_path):
    model = load_chain_model(two_link(tmp_path), gravity=(0, -9.81, 0))
    np.testing.assert_array_equal(model.gravity, [0, -9.81, 0])
    with pytest.raises(RobotDescriptionError, match="gravity"):
        load_chain_model(two_link(tmp_path), gravity=(0, 9.81))


def _leaves_robot(tmp_path, *leaves):
    """base -j1-> l1, with fixed leaves (name, x offset m) hanging from l1."""
    elements = [link("base"), joint("j1", "revolute", "base", "l1"), link("l1", inertial())]
    for k, (name, x) in enumerate(leaves):
        elements += [joint(f"f{k}", "fixed", "l1", name, xyz=f"{x} 0 0"), link(name)]
    return write(tmp_path, *elements)


def test_several_fixed_leaves_take_the_standard_tool_frame(tmp_path):
    """Issue #12 item 4: with several fixed leaves below the last moving joint the standard tool
    frame is the tip (not silently the last moving link), and the choice is recorded."""
    path = _leaves_robot(tmp_path, ("camera", 0.1), ("tool0", 0.2))
    model = load_chain_model(path)
    assert model.tool_name == "tool0"
    assert "standard tool frame" in model.tip_choice and "'camera'" in model.tip_choice
    np.testing.assert_allclose(model.joint_to_next, [[0.2, 0, 0]])
    model = load_chain_model(path, tip="camera")
    assert (model.tool_name, model.tip_choice) == ("camera", "given as the tip")
    np.testing.assert_allclose(model.joint_to_next, [[0.1, 0, 0]])


@pytest.mark.parametrize("leaves, expected", [
    ((("ee_link", 0.1), ("tcp", 0.2)), "tcp"),              # tcp ranks above ee_link
    ((("left_camera", 0.1), ("left_tool0", 0.2)), "left_tool0"),  # a prefixed name
    ((("a_tool0", 0.1), ("b_tool0", 0.2), ("ee_link", 0.3)), "ee_link"),  # two tool0: not a unique choice
])
def test_standard_tool_frame_ranking(tmp_path, leaves, expected):
    assert load_chain_model(_leaves_robot(tmp_path, *leaves)).tool_name == expected


def test_ur5_style_flange_tool0_and_ee_link_take_tool0(tmp_path):
    """The ROS-Industrial UR layout: wrist_3_link → ee_link and wrist_3_link → flange → tool0,
    and a fixed 'base' under base_link. The tip is tool0 (it used to be wrist_3_link)."""
    path = write(
        tmp_path,
        link("base_link"), joint("base_link-base", "fixed", "base_link", "base"), link("base"),
        joint("shoulder_pan_joint", "revolute", "base_link", "wrist_3_link", xyz="0 0 0.089"),
        link("wrist_3_link", inertial()),
        joint("ee_fixed_joint", "fixed", "wrist_3_link", "ee_link", xyz="0 0.0823 0", rpy="0 0 1.5708"),
        link("ee_link"),
        joint("wrist_3-flange", "fixed", "wrist_3_link", "flange", xyz="0 0.0823 0"), link("flange"),
        joint("flange-tool0", "fixed", "flange", "tool0", xyz="0 0 0.01"), link("tool0"),
    )
    model = load_chain_model(path)
    assert model.tool_name == "tool0"
    np.testing.assert_allclose(model.joint_to_next, [[0, 0.0823, 0.01]])


def test_no_standard_tool_frame_keeps_the_last_moving_link_and_warns(tmp_path):
    from robopid.robots import TipChoiceWarning, load_robot

    path = _leaves_robot(tmp_path, ("camera", 0.1), ("marker", 0.2))
    assert load_chain_model(path).tool_name == "l1"
    with pytest.warns(TipChoiceWarning, match=r"'l1'.*'camera', 'marker'.*--tip LINK"):
        load_robot(path)


def test_load_robot_logs_the_chain(tmp_path, caplog):
    import logging

    from robopid.robots import load_robot

    with caplog.at_level(logging.INFO, logger="robopid.robots"):
        load_robot(_leaves_robot(tmp_path, ("camera", 0.1), ("tool0", 0.2)))
    assert "chain base → tool0 (1 joints: j1)" in caplog.text and "locked joints: none" in caplog.text


def test_massless_intermediate_body_accepted(tmp_path):
    """A massless link between two joints is fine while something distal has mass."""
    path = write(
        tmp_path,
        link("base"),
        joint("j1", "revolute", "base", "l1"),
        link("l1"),
        joint("j2", "revolute", "l1", "l2", axis="0 1 0", xyz="0 0 0.2"),
        link("l2", inertial(xyz="0.1 0 0")),
    )
    model = load_chain_model(path)
    np.testing.assert_array_equal(model.mass, [0, 1])
    np.testing.assert_array_equal(model.inertia_com[0], np.zeros((3, 3)))


# --------------------------------------------------------------------------- vendor-shaped files


def test_vendor_arm_loads_without_meshes(monkeypatch):
    import trimesh

    def no_mesh_loading(*args, **kwargs):
        raise AssertionError("the loader must not read meshes")

    monkeypatch.setattr(trimesh, "load", no_mesh_loading)
    monkeypatch.setattr(trimesh, "load_mesh", no_mesh_loading)
    model = load_chain_model(URDF_DIR / "vendor_arm.urdf")
    assert model.name == "vendor_arm"
    assert model.n == 6
    assert model.joint_names == (
        "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
        "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
    )
    assert model.tool_name == "tool0"  # wrist_3_link → flange → tool0 is a single fixed path
    assert model.upper[5] == np.inf  # continuous
    # O_1: world_joint (0.1, −0.2, 0.05), yaw 0.3 then π, then 0.1519 up: only z changes.
    np.testing.assert_allclose(model.first_joint_origin, [0.1, -0.2, 0.05 + 0.1519], atol=1e-15)
    # shoulder_pan axis is the base z (rotations about z only above it).
    np.testing.assert_allclose(model.axis[0], [0, 0, 1], atol=1e-15)
    # shoulder_lift frame: yaw 0.3 + π, then roll π/2: its z axis is Rz(0.3+π) Rx(π/2) e_z.
    np.testing.assert_allclose(
        model.axis[1], rot_z(0.3 + np.pi) @ rot_x(1.570796327) @ [0, 0, 1], atol=1e-15
    )
    # the base's 4 kg (base_link_inertia) belongs to the fixed stand: not in any body.
    np.testing.assert_allclose(model.mass, [2.0, 3.42, 1.26, 0.8, 0.8, 0.35])


def test_gripper_requires_tip_and_lists_branch_tips():
    with pytest.raises(RobotDescriptionError) as info:
        load_chain_model(URDF_DIR / "gripper_arm.urdf")
    message = str(info.value)
    assert "gripper_arm.urdf" in message
    for name in ("left_finger_joint", "right_finger_joint", "'left_finger'", "'right_finger'", "'hand'"):
        assert name in message


def test_gripper_tip_picks_arm_and_locks_fingers():
    model = load_chain_model(URDF_DIR / "gripper_arm.urdf", tip="ee_link")
    assert model.joint_names == ("rail", "shoulder", "wrist")
    assert model.joint_types == ("prismatic", "revolute", "revolute")
    assert model.locked_joints == ("left_finger_joint", "right_finger_joint")
    assert model.tool_name == "ee_link"
    # camera (fixed side branch) merged into the arm body, fingers (locked) into the hand.
    np.testing.assert_allclose(model.mass, [1.5, 1.0 + 0.1, 0.4 + 0.05 + 0.05])
    np.testing.assert_allclose(np.linalg.norm(model.axis, axis=1), 1.0)
    np.testing.assert_allclose(model.effort, [200, 30, 5])


def test_gripper_tip_on_a_finger():
    model = load_chain_model(URDF_DIR / "gripper_arm.urdf", tip="left_finger")
    assert model.joint_names == ("rail", "shoulder", "wrist", "left_finger_joint")
    assert model.locked_joints == ("right_finger_joint",)
    np.testing.assert_allclose(model.mass, [1.5, 1.1, 0.45, 0.05])


def test_tip_before_a_moving_joint_locks_it():
    model = load_chain_model(URDF_DIR / "gripper_arm.urdf", tip="camera_optical_frame")
    assert model.joint_names == ("rail", "shoulder")
    assert model.locked_joints == ("wrist", "left_finger_joint", "right_finger_joint")
    np.testing.assert_allclose(model.mass, [1.5, 1.0 + 0.1 + 0.4 + 0.05 + 0.05])


def test_unknown_tip_suggests_close_names():
    with pytest.raises(RobotDescriptionError, match=r"tip link 'eelink' is not defined.*'ee_link'"):
        load_chain_model(URDF_DIR / "gripper_arm.urdf", tip="eelink")


# --------------------------------------------------------------------------- rejections


def expect_error(path, *fragments, tip=None):
    with pytest.raises(RobotDescriptionError) as info:
        load_chain_model(path, tip=tip)
    message = str(info.value)
    assert str(path) in message, message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


def test_missing_file(tmp_path):
    expect_error(tmp_path / "nope.urdf", "not found")


def test_directory_instead_of_file(tmp_path):
    expect_error(tmp_path, "not a file")


def test_malformed_xml(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text('<robot name="r"><link name="a"></robot>')
    expect_error(path, "malformed XML", "line 1")


def test_root_element_must_be_robot(tmp_path):
    path = tmp_path / "sdf.urdf"
    path.write_text('<sdf version="1.6"><model name="m"/></sdf>')
    expect_error(path, "<sdf>", "<robot>")


def test_two_parents(tmp_path):
    path = write(
        tmp_path,
        link("base"),
        joint("j1", "revolute", "base", "l1"),
        link("l1", inertial()),
        joint("j2", "revolute", "l1", "l2"),
        link("l2", inertial()),
        joint("loop", "fixed", "base", "l2"),
    )
    expect_error(path, "link 'l2' has two parents", "'j2'", "'loop'", "closed")


def test_closed_loop_without_root(tmp_path):
    path = write(
        tmp_path,
        link("a", inertial()),
        link("b", inertial()),
        joint("ab", "revolute", "a", "b"),
        joint("ba", "revolute", "b", "a"),
    )
    expect_error(path, "closed loop")


def test_loop_detached_from_root(tmp_path):
    path = write(
        tmp_path,
        link("base"),
        joint("j1", "revolute", "base", "l1"),
        link("l1", inertial()),
        link("a", inertial()),
        link("b", inertial()),
        joint("ab", "revolute", "a", "b"),
        joint("ba", "revolute", "b", "a"),
    )
    expect_error(path, "'a'", "'b'", "not connected", "loop")


def test_several_roots(tmp_path):
    path = write(tmp_path, link("base"), joint("j1", "revolute", "base", "l1"), link("l1", inertial()), link("stray"))
    expect_error(path, "2 root links", "'base'", "'stray'")


def test_undefined_link(tmp_path):
    path = write(tmp_path, link("base"), joint("j1", "revolute", "base", "link1"), link("link_1", inertial()))
    expect_error(path, "joint 'j1'", "child link 'link1' is not defined", "'link_1'")


def test_duplicate_link(tmp_path):
    path = write(tmp_path, link("base"), joint("j1", "revolute", "base", "l1"), link("l1", inertial()), link("l1"))
    expect_error(path, "link 'l1' is defined twice")


def test_duplicate_joint(tmp_path):
    path = write(
        tmp_path, link("base"), joint("j1", "revolute", "base", "l1"), link("l1", inertial()),
        joint("j1", "revolute", "l1", "l2"), link("l2", inertial()),
    )
    expect_error(path, "joint 'j1' is defined twice")


def test_moving_branches_without_tip(tmp_path):
    path = write(
        tmp_path,
        link("base"),
        joint("j1", "revolute", "base", "l1"),
        link("l1", inertial()),
        joint("ja", "revolute", "l1", "arm_a"),
        link("arm_a", inertial()),
        joint("jb", "prismatic", "l1", "arm_b"),
        link("arm_b", inertial()),
        joint("jb_tool", "fixed", "arm_b", "tool_b"),
        link("tool_b"),
    )
    expect_error(path, "'ja'", "'jb'", "tip=", "'arm_a'", "'tool_b'", "'l1'")


@pytest.mark.parametrize("kind", ["floating", "planar"])
def test_floating_and_planar_rejected(tmp_path, kind):
    path = write(
        tmp_path, link("world"), joint("base_joint", kind, "world", "base"), link("base", inertial()),
        joint("j1", "revolute", "base", "l1"), link("l1", inertial()),
    )
    expect_error(path, "joint 'base_joint'", repr(kind))


def test_unknown_joint_type(tmp_path):
    path = write(tmp_path, link("base"), joint("j1", "ball", "base", "l1"), link("l1", inertial()))
    expect_error(path, "joint 'j1'", "unknown type 'ball'")


def test_mimic_on_chain_rejected(tmp_path):
    path = write(
        tmp_path, link("base"), joint("j1", "revolute", "base", "l1"), link("l1", inertial()),
        joint("j2", "revolute", "l1", "l2", extra='<mimic joint="j1" multiplier="2"/>'), link("l2", inertial()),
    )
    expect_error(path, "joint 'j2'", "mimic", "'j1'")


def test_off_chain_mimic_of_chain_joint_rejected(tmp_path):
    path = write(
        tmp_path, link("base"), joint("j1", "revolute", "base", "l1"), link("l1", inertial()),
        joint("j2", "revolute", "l1", "l2"), link("l2", inertial()),
        joint("j3", "revolute", "l1", "l3", extra='<mimic joint="j2"/>'), link("l3", inertial()),
    )
    expect_error(path, "joint 'j3'", "mimic", "'j2'", tip="l2")


def test_joint_moving_no_mass(tmp_path):
    path = write(
        tmp_path, link("base"), joint("j1", "revolute", "base", "l1"), link("l1", inertial()),
        joint("j2", "revolute", "l1", "l2"), link("l2"),
        joint("j2_tool", "fixed", "l2", "tool0"), link("tool0"),
    )
    expect_error(path, "joint 'j2' moves no mass", "'l2'")


def test_zero_axis(tmp_path):
    path = write(tmp_path, link("base"), joint("j1", "revolute", "base", "l1", axis="0 0 0"), link("l1", inertial()))
    expect_error(path, "joint 'j1'", "axis")


def test_no_moving_joint(tmp_path):
    path = write(tmp_path, link("base"), joint("f", "fixed", "base", "l1"), link("l1", inertial()))
    expect_error(path, "no moving joint")
    expect_error(path, "no moving joint", "'l1'", tip="l1")


@pytest.mark.parametrize(
    "body, fragments",
    [
        (inertial(diag=(-0.01, 0.02, 0.025)), ("link 'l2'", "negative principal moment")),
        (inertial(diag=(0.01, 0.01, 0.05)), ("link 'l2'", "triangle inequality")),
        (inertial(diag=(0.01, 0.02, 0.025), off=(0.03, 0, 0)), ("link 'l2'", "negative principal moment")),
        (inertial(mass=-1.0), ("link 'l2'", "mass")),
        (inertial(mass=0.0), ("link 'l2'", "massless body has a non-zero inertia")),
        ('<inertial><mass value="1"/></inertial>', ("link 'l2'", "no <inertia>")),
        ('<inertial><mass value="1"/><inertia ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>',
         ("link 'l2'", "ixx")),
        ('<inertial><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>', ("link 'l2'", "<mass")),
        ('<inertial><mass value="heavy"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>',
         ("cannot read URDF", "heavy")),
    ],
)
def test_non_physical_inertial(tmp_path, body, fragments):
    path = write(
        tmp_path, link("base"), joint("j1", "revolute", "base", "l1"), link("l1", inertial()),
        joint("j2", "revolute", "l1", "l2"), link("l2", body),
    )
    expect_error(path, *fragments)


def test_bad_inertia_off_chain_is_rejected_too():
    """A locked branch still contributes mass, so its inertia is checked."""
    text = (URDF_DIR / "gripper_arm.urdf").read_text().replace(
        '<inertia ixx="0.000002" ixy="0" ixz="0" iyy="0.000003" iyz="0" izz="0.000004"/>',
        '<inertia ixx="0.000002" ixy="0" ixz="0" iyy="0.000003" iyz="0" izz="0.00001"/>',
        1,
    )
    assert "0.00001" in text
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "gripper_bad.urdf"
        path.write_text(text)
        expect_error(path, "link 'left_finger'", "triangle", tip="ee_link")


def test_errors_are_value_errors(tmp_path):
    with pytest.raises(ValueError):
        load_chain_model(tmp_path / "nope.urdf")


def test_module_exports():
    assert set(urdf_module.__all__) == {"load_chain_model", "read_chain", "LoadedChain", "BranchingChainError",
                                        "description_text"}
    assert all(hasattr(urdf_module, name) for name in urdf_module.__all__)


# --------------------------------------------------------------------------- load_robot


def test_load_robot_by_name_and_path_agree():
    from robopid.robots import load_robot

    by_name = load_robot("neuroarm3")
    by_path = load_robot(builtin_urdf_path("neuroarm3"))
    by_str = load_robot(str(builtin_urdf_path("neuroarm3")))
    assert by_name.n == by_path.n == by_str.n == 3
    q = np.array([0.2, 0.7, -0.4])
    np.testing.assert_array_equal(by_name.inertia(q), by_path.inertia(q))
    np.testing.assert_array_equal(by_name.gravity(q), by_str.gravity(q))
    assert load_robot("neuroarm6").n == 6


def test_load_robot_through_package_api():
    import robopid

    robot = robopid.load_robot("neuroarm3", gravity=(0, 0, -1.62))
    np.testing.assert_array_equal(robot.model.gravity, [0, 0, -1.62])
    assert "neuroarm3" in robopid.builtin_robots()


def test_load_robot_tip_and_errors(tmp_path):
    from robopid.robots import load_robot

    robot = load_robot(URDF_DIR / "gripper_arm.urdf", tip="ee_link")
    assert robot.n == 3
    with pytest.raises(RobotDescriptionError, match="unknown robot 'ur5'.*neuroarm3, neuroarm6"):
        load_robot("ur5")
    with pytest.raises(RobotDescriptionError, match="not found"):
        load_robot(tmp_path / "missing.urdf")
    with pytest.raises(RobotDescriptionError, match="not found"):
        load_robot("does/not/exist.urdf")


def test_builtin_file_name_resolves_to_builtin(tmp_path, monkeypatch):
    from robopid.robots import load_robot

    monkeypatch.chdir(tmp_path)
    assert load_robot("neuroarm3.urdf").model.name == "neuroarm3"
    # a local file of that name wins over the built-in
    write(tmp_path, link("base"), joint("j1", "revolute", "base", "l1"), link("l1", inertial()),
          name="local", filename="neuroarm3.urdf")
    assert load_robot("neuroarm3.urdf").model.name == "local"


# -- non-finite model data and limits (issue: hardening) -----------------------------------------
@pytest.mark.parametrize("xyz, fragment", [("0 0 1e308", "exceeds 1e+06 m"), ("0 0 2e6", "exceeds 1e+06 m"),
                                           ("0 0 nan", "not finite"), ("0 0 inf", "not finite")])
def test_non_finite_or_absurd_origins_are_refused_at_load_naming_the_joint(tmp_path, xyz, fragment):
    path = write(tmp_path, link("base"), joint("j1", "revolute", "base", "l1"), link("l1", inertial()),
                 joint("j2", "revolute", "l1", "l2", xyz=xyz, axis="0 1 0"), link("l2", inertial(xyz="0.1 0 0")))
    expect_error(path, "joint 'j2': its position in the base frame", fragment)


def test_a_centre_of_mass_far_away_names_the_link(tmp_path):
    # finite numbers whose parallel-axis inertia would overflow in A(q): m d² with d = 1e200 m
    path = write(tmp_path, link("base"), joint("j1", "revolute", "base", "l1"),
                 link("l1", inertial(xyz="1e200 0 0")))
    expect_error(path, "link 'l1' (moved by joint 'j1'): the centre of mass", "exceeds")


@pytest.mark.parametrize("attribute", ["lower", "upper", "effort", "velocity"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_joint_limits_are_refused(tmp_path, attribute, value):
    limit = {"lower": "-2", "upper": "2", "effort": "10", "velocity": "3", attribute: value}
    extra = "<limit " + " ".join(f'{k}="{v}"' for k, v in limit.items()) + "/>"
    path = write(tmp_path, link("base"), joint("j1", "continuous", "base", "l1").replace(
        'type="continuous"', 'type="revolute"').replace("</joint>", extra + "</joint>"), link("l1", inertial()))
    expect_error(path, "joint 'j1'", f"<limit {attribute}>", "expected a finite number")


def test_the_fmu_builder_refuses_a_model_whose_inertia_overflows(tmp_path):
    """A ChainModel refuses non-finite data itself; finite but absurd data (built in Python, not
    from a URDF) that overflows A(q) is refused by the builder, naming the joint."""
    import dataclasses

    from robopid.fmus.build.builder import FmuBuildError, build_fmu

    model = load_chain_model(two_link(tmp_path))
    far = np.array(model.joint_to_com, dtype=float)
    far[1] = [1e200, 0.0, 0.0]
    with pytest.raises(FmuBuildError, match=r"A\(q = 0\) is not finite in the row\(s\) of joint\(s\) .*'j2'"):
        build_fmu("plant", dataclasses.replace(model, joint_to_com=far), "Bad", tmp_path / "out")
    assert not (tmp_path / "out" / "Bad.fmu").exists()
    with pytest.raises(RobotDescriptionError, match="non-finite"):
        dataclasses.replace(model, mass=np.array([1.0, np.nan]))
