"""robopid (URDF loader + Rodrigues dynamics) against Pinocchio built from the same URDF file.

Pinocchio reads the file with its own parser and merges fixed links itself, so this checks
the conversion to the paper convention (rpy frames, axes, inertial origins, merging, locked
branches) together with the dynamics: A(q), C(q, q̇) q̇, Q^g(q), forward dynamics and the
end effector, to 1e-9 relative (max-norm) at random states.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from reference.pinocchio_ref import PinocchioReference  # noqa: E402
from robopid.robots import builtin_urdf_path, load_chain_model, load_robot  # noqa: E402

URDF_DIR = Path(__file__).resolve().parent / "urdf"
RTOL = 1e-9


def assert_rel(actual, expected, what, rtol=RTOL, floor=1e-12):
    """max|actual − expected| ≤ rtol · max(max|expected|, floor).

    ``floor`` is the quantity's natural magnitude, for entries that vanish identically
    (C q̇ of a one-joint chain is exactly zero).
    """
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} vs {expected.shape}"
    scale = max(float(np.max(np.abs(expected))), floor)
    error = float(np.max(np.abs(actual - expected))) / scale
    assert error <= rtol, f"{what}: relative error {error:.3g} > {rtol:g}"


def compare(robot, reference, rng, states=4, what=""):
    """Compare every quantity at ``states`` random states."""
    n = robot.n
    for k in range(states):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.uniform(-2.0, 2.0, n)
        tau = rng.uniform(-5.0, 5.0, n)
        tag = f"{what} state {k}"
        inertia = reference.inertia(q)
        assert_rel(robot.inertia(q), inertia, f"A(q) {tag}")
        size = float(np.max(np.abs(inertia)))
        assert_rel(robot.coriolis(q, qd) @ qd, reference.coriolis_force(q, qd), f"C qd {tag}",
                   floor=size * float(np.max(np.abs(qd))) ** 2)
        assert_rel(robot.gravity(q), reference.gravity(q), f"gravity {tag}", floor=size)
        assert_rel(robot.forward_dynamics(q, qd, tau), reference.forward_dynamics(q, qd, tau), f"qdd {tag}")
        assert_rel(
            robot.end_effector(q), reference.frame_position(q, robot.model.tool_name), f"end effector {tag}"
        )


# --------------------------------------------------------------------------- random URDFs


def _fmt(values):
    return " ".join(repr(float(v)) for v in values)


def _random_inertial(rng, mass=None):
    """A physical inertia: I = tr(S)·1 − S for a random second-moment matrix S ≻ 0."""
    mass = float(rng.uniform(0.1, 3.0) if mass is None else mass)
    factor = rng.normal(size=(3, 3)) * rng.uniform(0.02, 0.2)
    second_moment = mass * (factor @ factor.T + 1e-4 * np.eye(3))
    inertia = np.trace(second_moment) * np.eye(3) - second_moment
    return (
        f'<inertial><origin xyz="{_fmt(rng.uniform(-0.2, 0.2, 3))}" rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/>'
        f'<mass value="{mass!r}"/><inertia ixx="{float(inertia[0, 0])!r}" ixy="{float(inertia[0, 1])!r}" '
        f'ixz="{float(inertia[0, 2])!r}" iyy="{float(inertia[1, 1])!r}" iyz="{float(inertia[1, 2])!r}" '
        f'izz="{float(inertia[2, 2])!r}"/></inertial>'
    )


def _origin(rng):
    return f'<origin xyz="{_fmt(rng.uniform(-0.3, 0.3, 3))}" rpy="{_fmt(rng.uniform(-np.pi, np.pi, 3))}"/>'


def _joint(name, kind, parent, child, rng):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    limit = '<limit lower="-4" upper="4" effort="10" velocity="3"/>' if kind != "continuous" else ""
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'{_origin(rng)}<axis xyz="{_fmt(axis)}"/>{limit}</joint>'
    )


def random_chain_urdf(path, n, rng, side_branches=True):
    """Random n-joint chain; returns (path, needs_tip, default_tool).

    Adds fixed intermediate links, fixed side branches and (if ``side_branches``) moving side
    branches, which must be locked with tip="tool". The chain ends tool_fixed → "tool", which
    is the default tool (no tip): the end of the fixed path, or, when link<n> also has a fixed
    side branch, the standard tool frame among its fixed leaves.
    """
    parts = ['<link name="world"/>', '<joint name="world_fixed" type="fixed"><parent link="world"/>'
             f'<child link="base"/>{_origin(rng)}</joint>', f'<link name="base">{_random_inertial(rng)}</link>']
    parent = "base"
    moving_branch = False
    for i in range(1, n + 1):
        if rng.random() < 0.3:  # a fixed intermediate link (massive or a massless frame)
            middle = f"mid{i}"
            body = _random_inertial(rng) if rng.random() < 0.6 else ""
            parts += [f'<joint name="fix{i}" type="fixed"><parent link="{parent}"/><child link="{middle}"/>'
                      f"{_origin(rng)}</joint>", f'<link name="{middle}">{body}</link>']
            parent = middle
        kind = rng.choice(["revolute", "revolute", "continuous", "prismatic"])
        child = f"link{i}"
        parts += [_joint(f"joint{i}", kind, parent, child, rng), f'<link name="{child}">{_random_inertial(rng)}</link>']
        if rng.random() < 0.3:  # a fixed side branch with mass
            parts += [f'<joint name="side_fixed{i}" type="fixed"><parent link="{child}"/>'
                      f'<child link="side{i}"/>{_origin(rng)}</joint>', f'<link name="side{i}">{_random_inertial(rng)}</link>']
        if side_branches and rng.random() < 0.3:  # a moving side branch (locked by tip=)
            kind_b = rng.choice(["revolute", "prismatic", "continuous"])
            parts += [_joint(f"branch{i}", kind_b, child, f"branch_link{i}", rng),
                      f'<link name="branch_link{i}">{_random_inertial(rng)}</link>']
            moving_branch = True
        parent = child
    parts += [f'<joint name="tool_fixed" type="fixed"><parent link="{parent}"/><child link="tool"/>'
              f"{_origin(rng)}</joint>", '<link name="tool"/>']
    path.write_text('<?xml version="1.0"?>\n<robot name="random_chain">\n' + "\n".join(parts) + "\n</robot>\n")
    return path, moving_branch, "tool"


@pytest.mark.parametrize("n", range(1, 8))
def test_random_chains_match_pinocchio(tmp_path, n):
    rng = np.random.default_rng(1000 + n)
    for trial in range(3):
        path, needs_tip, default_tool = random_chain_urdf(tmp_path / f"chain{n}_{trial}.urdf", n, rng)
        tip = "tool" if needs_tip else None
        robot = load_robot(path, tip=tip)
        assert robot.n == n
        assert robot.model.tool_name == ("tool" if needs_tip else default_tool)
        assert bool(robot.model.locked_joints) == needs_tip
        reference = PinocchioReference(path, robot.joint_names, locked=robot.model.locked_joints)
        compare(robot, reference, rng, states=3, what=f"n={n} trial {trial}")


def test_random_chain_other_gravity(tmp_path):
    rng = np.random.default_rng(7)
    path, _, _ = random_chain_urdf(tmp_path / "chain.urdf", 4, rng, side_branches=False)
    gravity = (1.0, -2.0, -9.0)
    robot = load_robot(path, tip="tool", gravity=gravity)
    reference = PinocchioReference(path, robot.joint_names, gravity=gravity)
    compare(robot, reference, rng, states=3, what="gravity (1, -2, -9)")


# --------------------------------------------------------------------------- built-ins, vendor files


@pytest.mark.parametrize("name", ["neuroarm3", "neuroarm6"])
def test_builtin_robots_match_pinocchio(name):
    robot = load_robot(name)
    reference = PinocchioReference(builtin_urdf_path(name), robot.joint_names)
    compare(robot, reference, np.random.default_rng(3), states=5, what=name)


def test_neuroarm3_is_neuroarm6_with_wrist_locked():
    """neuroarm3 (wrist joints fixed) == Pinocchio's neuroarm6 reduced at q4 = q5 = q6 = 0."""
    robot = load_robot("neuroarm3")
    reference = PinocchioReference(
        builtin_urdf_path("neuroarm6"), robot.joint_names, locked=("wrist_roll", "wrist_pitch", "tool_roll")
    )
    compare(robot, reference, np.random.default_rng(4), states=5, what="neuroarm3 vs reduced neuroarm6")


def _tool_position_singular_values(reference, q):
    """Singular values (m/rad, descending) of Pinocchio's tool0 position Jacobian at q."""
    model, data = reference.model, reference.data
    fid = model.getFrameId("tool0", pin.FrameType.BODY)
    jacobian = pin.computeFrameJacobian(
        model, data, reference.configuration(np.asarray(q, float)), fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    )[:3]
    return np.linalg.svd(jacobian, compute_uv=False)


def test_neuroarm3_start_configuration_singularities():
    """Stretched-up arm: q = 0 has rank 1, q0 = (0, π/4, 0) rank 2, (1, 1, 1) full rank.

    Independent reference: at q3 = 0 the arm is a straight line of length 0.61 m from the
    shoulder to tool0 (elbow 0.28 m from the shoulder, tool0 0.33 m beyond the elbow), so the
    shoulder and elbow columns are parallel (0.61 n and 0.33 n, n ⊥ the arm) → σ = √(0.61² + 0.33²);
    the base yaw column is the horizontal reach 0.61 sin q2 along y.
    """
    robot = load_robot("neuroarm3")
    reference = PinocchioReference(builtin_urdf_path("neuroarm3"), robot.joint_names)
    q0 = np.array([0.0, np.pi / 4, 0.0])
    assert np.linalg.eigvalsh(robot.inertia(q0))[0] > 1e-2  # A(q0) well positive definite
    stretched = np.hypot(0.61, 0.33)
    np.testing.assert_allclose(_tool_position_singular_values(reference, [0, 0, 0]), [stretched, 0, 0], atol=1e-12)
    # q2 = π/4 moves the tool off the base axis (the paper's reason), the elbow stays stretched
    np.testing.assert_allclose(
        _tool_position_singular_values(reference, q0), [stretched, 0.61 * np.sin(np.pi / 4), 0], atol=1e-12
    )
    assert _tool_position_singular_values(reference, [1, 1, 1])[-1] > 0.1  # m/rad: regular target


def test_vendor_arm_matches_pinocchio():
    path = URDF_DIR / "vendor_arm.urdf"
    robot = load_robot(path)
    compare(robot, PinocchioReference(path, robot.joint_names), np.random.default_rng(5), what="vendor_arm")


@pytest.mark.parametrize("tip", ["ee_link", "hand", "left_finger", "right_finger", "camera_optical_frame"])
def test_gripper_arm_tips_match_reduced_pinocchio(tip):
    path = URDF_DIR / "gripper_arm.urdf"
    robot = load_robot(path, tip=tip)
    reference = PinocchioReference(path, robot.joint_names, locked=robot.model.locked_joints)
    compare(robot, reference, np.random.default_rng(6), what=f"gripper_arm tip={tip}")


def test_off_chain_mimic_locked_at_its_offset(tmp_path):
    """A mimic finger off the chain is locked where it sits when its master is at zero."""
    text = (URDF_DIR / "gripper_arm.urdf").read_text().replace(
        '<axis xyz="0 -1 0"/>', '<axis xyz="0 -1 0"/><mimic joint="left_finger_joint" multiplier="1" offset="0.03"/>'
    )
    path = tmp_path / "gripper_mimic.urdf"
    path.write_text(text)
    robot = load_robot(path, tip="ee_link")
    assert robot.model.locked_joints == ("left_finger_joint", "right_finger_joint")
    reference = PinocchioReference(
        path, robot.joint_names, locked={"left_finger_joint": 0.0, "right_finger_joint": 0.03}
    )
    compare(robot, reference, np.random.default_rng(8), what="mimic finger at offset")
    # and it differs from locking it at zero (the offset matters):
    at_zero = PinocchioReference(path, robot.joint_names, locked=robot.model.locked_joints)
    q = np.array([0.1, 0.4, -0.3])
    assert not np.allclose(robot.inertia(q), at_zero.inertia(q), rtol=1e-6, atol=0)


def test_non_unit_axis_is_normalized(tmp_path):
    """Scaling an axis in the file changes nothing (the loader normalizes it)."""
    text = (URDF_DIR / "gripper_arm.urdf").read_text()
    scaled = text.replace('<axis xyz="0 0.6 0.8"/>', '<axis xyz="0 3 4"/>')
    assert scaled != text
    (tmp_path / "scaled.urdf").write_text(scaled)
    a = load_chain_model(URDF_DIR / "gripper_arm.urdf", tip="ee_link")
    b = load_chain_model(tmp_path / "scaled.urdf", tip="ee_link")
    np.testing.assert_allclose(b.axis, a.axis, atol=1e-15)


# --------------------------------------------------------------------------- degenerate but physical bodies
# A thin rod (moments I, I, 0), a point mass (zero tensor, mass > 0) and a flat plate (I1 + I2 = I3)
# are physical: they load and agree with Pinocchio from the same URDF (issue: real robot files).
_DEGENERATE = {
    "thin rod along z": '<inertia ixx="1.2e-4" ixy="0" ixz="0" iyy="1.2e-4" iyz="0" izz="0"/>',
    "point mass": '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>',
    "flat plate in xy": '<inertia ixx="2e-3" ixy="0" ixz="0" iyy="3e-3" iyz="0" izz="5e-3"/>',
}


def _three_links(path, middle_inertia):
    """base -> j1 (z) -> l1 -> j2 (y) -> l2 [the body under test, mass 0.3 kg] -> j3 (y) -> l3."""
    regular = '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.008"/>'
    def inertial(xyz, mass, tensor):
        return f'<inertial><origin xyz="{xyz}" rpy="0.1 -0.2 0.3"/><mass value="{mass}"/>{tensor}</inertial>'
    def joint(name, parent, child, xyz, axis):
        return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/>'
                f'<limit lower="-3" upper="3" effort="10" velocity="3"/></joint>')
    path.write_text(
        '<?xml version="1.0"?><robot name="degenerate"><link name="base"/>'
        + joint("j1", "base", "l1", "0 0 0.1", "0 0 1") + f'<link name="l1">{inertial("0 0 0.05", 1.0, regular)}</link>'
        + joint("j2", "l1", "l2", "0 0 0.2", "0 1 0") + f'<link name="l2">{inertial("0.1 0 0", 0.3, middle_inertia)}</link>'
        + joint("j3", "l2", "l3", "0.25 0 0", "0 1 0") + f'<link name="l3">{inertial("0.1 0 0", 0.5, regular)}</link>'
        + '</robot>')
    return path


@pytest.mark.parametrize("body", list(_DEGENERATE))
def test_thin_rods_point_masses_and_flat_plates_load_and_match_pinocchio(tmp_path, body):
    path = _three_links(tmp_path / "arm.urdf", _DEGENERATE[body])
    robot = load_robot(path)
    reference = PinocchioReference(path, robot.joint_names)
    compare(robot, reference, np.random.default_rng(12), states=4, what=body)


def test_a_chain_whose_joint_moves_no_inertia_is_refused_naming_the_joint(tmp_path):
    """Physical bodies, singular chain: a single point mass on the axis of the first joint."""
    path = tmp_path / "spinning_point.urdf"
    path.write_text(
        '<?xml version="1.0"?><robot name="spin"><link name="base"/>'
        '<joint name="spin" type="revolute"><parent link="base"/><child link="dot"/><origin xyz="0 0 0.1"/>'
        '<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
        '<link name="dot"><inertial><origin xyz="0 0 0.05"/><mass value="0.2"/>'
        '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link></robot>')
    from robopid.errors import RobotDescriptionError

    with pytest.raises(RobotDescriptionError, match=r"spinning_point\.urdf: the inertia matrix A\(q\) is singular .*"
                                                    r"joint 'spin' moves no inertia"):
        load_robot(path)
