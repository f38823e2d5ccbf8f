"""URDF (or xacro) → :class:`~robopid.dynamics.model.ChainModel` (the paper's Rodrigues convention).

A xacro file is first expanded (:mod:`robopid.robots.xacro_expand`). The URDF text is parsed by
the maintained parser ``yourdfpy`` (meshes are never read). The loader then

1. checks the link/joint graph (one root, one parent per link, no loops, known links);
2. picks the chain: without ``tip`` the moving joints must form a single chain, and the tip is
   the end of the fixed links below it or, where several hang there, the standard tool frame
   among them (:data:`STANDARD_TOOL_FRAMES`); with ``tip="link"`` the chain is root → tip and
   every moving joint off it is locked at zero (its subtree becomes a rigid part of the body it
   hangs from). ``ChainModel.tip_choice`` says how the tip was chosen;
3. computes every link frame at q = 0 from the joint origins (xyz + rpy, URDF convention
   R = Rz(yaw)·Ry(pitch)·Rx(roll)) and expresses joint axes e_i, joint points O_i, the tool
   point O_{n+1}, the centres of mass C_i and the inertia tensors J_Ci in the base frame;
4. merges every link rigidly attached to body i (fixed joints, locked joints) into body i:
   total mass, common centre of mass, tensor about it (rotated tensors + parallel axis theorem).

Every rejection raises :class:`~robopid.errors.RobotDescriptionError` naming the file and the
joint/link at fault.
"""

from __future__ import annotations

import difflib
import io
import os
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass, replace

import numpy as np

from ..dynamics.model import PRISMATIC, REVOLUTE, ChainModel, check_inertia
from ..errors import RobotDescriptionError

__all__ = ["load_chain_model", "read_chain", "LoadedChain", "BranchingChainError", "description_text"]

MOVING_TYPES = ("revolute", "continuous", "prismatic")
UNSUPPORTED_TYPES = ("floating", "planar")
KNOWN_TYPES = MOVING_TYPES + UNSUPPORTED_TYPES + ("fixed",)
INERTIA_ATTRIBUTES = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
XACRO_NAMESPACE = "http://www.ros.org/wiki/xacro"


class BranchingChainError(RobotDescriptionError):
    """The moving joints branch and no tip was given; ``tips`` lists the possible tips."""

    def __init__(self, message: str, tips=(), fork=None):
        super().__init__(message)
        self.tips = list(tips)
        self.fork = fork


@dataclass
class _Tree:
    """The URDF graph as yourdfpy parsed it (links/joints by name)."""

    where: str
    name: str
    links: dict  # name -> yourdfpy Link
    joints: dict  # name -> yourdfpy Joint, in file order
    parent_joint: dict  # child link name -> Joint
    child_joints: dict  # link name -> list of Joint (file order)
    root: str


def load_chain_model(path, tip: str | None = None, gravity=(0.0, 0.0, -9.81), *, xacro_args=None,
                     package_dirs=None) -> ChainModel:
    """Load a URDF (or xacro) file as an open kinematic chain in the paper's convention.

    Parameters
    ----------
    path : str or os.PathLike
        URDF file, or a xacro file (``*.xacro``, or a file using xacro elements), expanded
        with :func:`robopid.robots.xacro_expand.expand_xacro`.
    tip : str, optional
        Name of the chain's tip link. The chain runs from the root link to ``tip``; moving
        joints off that path are locked at q = 0 (their names end up in
        ``ChainModel.locked_joints``). The tool point O_{n+1} is the origin of ``tip``.
        Required when the moving joints branch (e.g. a gripper with two finger joints).
        Without it the tip is the end of the single moving chain: the child link of the last
        moving joint, extended to the last link of its fixed descendants when these form a
        single path (``flange`` → ``tool0``); with several fixed leaves it stays the child
        link of the last moving joint.
    gravity : array_like, shape (3,)
        Gravitational acceleration in the URDF base (root link) frame, m/s².
    xacro_args : dict, optional
        xacro files only: values of the file's ``<xacro:arg>`` (name → value).
    package_dirs : dict, optional
        xacro files only: package name → folder, for ``$(find NAME)`` and ``package://NAME``.

    Returns
    -------
    ChainModel
        n = number of moving joints on the chain; ``continuous`` joints become revolute
        joints without position limits. Fixed and locked links are merged into the body
        they are attached to; the root link's own rigid group (the fixed stand) is dropped.

    Raises
    ------
    RobotDescriptionError
        Missing or malformed file; graph errors (a link with two parents, a loop, several
        roots, undefined links, duplicate names); moving branches without ``tip``;
        unknown ``tip``; unknown, ``floating``/``planar`` or ``mimic`` joints on the chain;
        a moving joint that moves no mass; a non-physical inertia.
    """
    return read_chain(path, tip, gravity, xacro_args=xacro_args, package_dirs=package_dirs).model


@dataclass(frozen=True)
class LoadedChain:
    """What :func:`read_chain` found: the model and the description facts around it."""

    model: ChainModel
    #: The URDF text the model was read from (a xacro file's expansion).
    urdf_text: str
    #: Links merged into each moving body i (tuple per body, the body's own link first).
    body_links: tuple
    #: Links of the fixed stand (the root's rigid group), not moved by any joint.
    stand_links: tuple
    #: Mass of the stand, kg.
    stand_mass: float
    #: Mass of every link of the file, kg.
    total_mass: float


def read_chain(path, tip: str | None = None, gravity=(0.0, 0.0, -9.81), *, xacro_args=None,
               package_dirs=None) -> LoadedChain:
    """:func:`load_chain_model` with the facts a robot summary shows (:class:`LoadedChain`)."""
    where = os.fspath(path)
    gravity = np.asarray(gravity, dtype=float)
    if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
        raise RobotDescriptionError(
            f"gravity: expected 3 finite values (m/s²), got {np.asarray(gravity).tolist()!r}"
        )
    text = description_text(path, xacro_args=xacro_args, package_dirs=package_dirs)
    urdf = _parse(where, text)
    tree = _build_tree(where, urdf)
    chain, tool, choice = _select_chain(tree, tip)
    chain_names = {j.name for j in chain}
    locked = [j for j in tree.joints.values() if j.type != "fixed" and j.name not in chain_names]
    _check_chain_joints(tree, chain)
    _check_locked_joints(tree, locked, chain)
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is refused by name in _assemble
        poses, bodies = _poses_and_bodies(tree, chain, locked)
        model = replace(_assemble(tree, chain, tool, locked, poses, bodies, gravity), tip_choice=choice)
    groups = [[] for _ in range(len(chain) + 1)]
    for name in tree.links:
        groups[bodies[name]].append(name)
    for i, joint in enumerate(chain):  # the body's own link first
        groups[i + 1].sort(key=lambda name, own=joint.child: name != own)
    masses = {name: _link_inertial(tree, name, poses[name])[0] for name in tree.links}
    return LoadedChain(model=model, urdf_text=text, body_links=tuple(tuple(g) for g in groups[1:]),
                       stand_links=tuple(groups[0]), stand_mass=float(sum(masses[n] for n in groups[0])),
                       total_mass=float(sum(masses.values())))


# --------------------------------------------------------------------------- parsing


def description_text(path, xacro_args=None, package_dirs=None) -> str:
    """The URDF text of ``path``: the file itself, or its xacro expansion.

    Raises RobotDescriptionError for a missing file, or xacro options on a plain URDF.
    """
    from .xacro_expand import expand_xacro, is_xacro_file

    where = os.fspath(path)
    kind = "xacro" if where.lower().endswith(".xacro") else "URDF"
    if not os.path.exists(where):
        raise RobotDescriptionError(f"{where}: {kind} file not found")
    if not os.path.isfile(where):
        raise RobotDescriptionError(f"{where}: not a file (expected a {kind} file)")
    if is_xacro_file(where):
        return expand_xacro(where, xacro_args=xacro_args, package_dirs=package_dirs)
    if xacro_args:
        raise RobotDescriptionError(
            f"{where}: xacro arguments {', '.join(sorted(xacro_args))} given, but the file is a plain URDF "
            "(no xacro elements)")
    with open(where, "rb") as handle:
        return handle.read().decode("utf-8", errors="replace")


def _parse(where: str, text: str):
    """Parse the URDF ``text`` (read from ``where``) with yourdfpy after strict XML checks."""
    _strict_xml_checks(where, text)
    import yourdfpy

    try:
        with np.errstate(all="ignore"):  # non-finite origins are refused by name later, not warned about
            return yourdfpy.URDF.load(
                io.BytesIO(text.encode("utf-8")),
                build_scene_graph=False,
                build_collision_scene_graph=False,
                load_meshes=False,
                load_collision_meshes=False,
            )
    except (ValueError, KeyError, AttributeError, TypeError, IndexError) as exc:
        raise RobotDescriptionError(f"{where}: cannot read URDF ({type(exc).__name__}: {exc})") from exc


def _strict_xml_checks(where: str, text: str) -> None:
    """Checks yourdfpy does not make (it silently repairs or defaults these).

    yourdfpy re-parses broken XML in lxml's *recover* mode (so a truncated file loads as a
    truncated robot) and defaults a missing ``ixx``/``iyy``/``izz`` to 1.0 kg·m² and a missing
    mass value to 0; hence this one strict pass with the standard library's ElementTree.
    """
    try:
        root = ElementTree.fromstring(text.encode("utf-8"))
    except ElementTree.ParseError as exc:
        raise RobotDescriptionError(f"{where}: malformed XML ({exc})") from exc
    if root.tag != "robot":
        raise RobotDescriptionError(f"{where}: root element is <{root.tag}>, expected <robot>")
    for element in root.iter():
        if isinstance(element.tag, str) and element.tag.startswith("{" + XACRO_NAMESPACE):
            raise RobotDescriptionError(
                f"{where}: xacro element <{element.tag.split('}')[1]}> left after expansion")
    for link in root.findall("link"):
        name = link.get("name")
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass = inertial.find("mass")
        if mass is None or mass.get("value") is None:
            raise RobotDescriptionError(
                f"{where}: link {name!r}: <inertial> needs <mass value=...>"
            )
        inertia = inertial.find("inertia")
        if inertia is not None:
            missing = [a for a in INERTIA_ATTRIBUTES if inertia.get(a) is None]
            if missing:
                raise RobotDescriptionError(
                    f"{where}: link {name!r}: <inertia> lacks attribute(s) {', '.join(missing)} "
                    f"(URDF requires all of {', '.join(INERTIA_ATTRIBUTES)})"
                )


def _build_tree(where: str, urdf) -> _Tree:
    """Check the link/joint graph of a parsed URDF and index it."""
    robot = urdf.robot
    links: dict = {}
    for link in robot.links:
        if link.name in links:
            raise RobotDescriptionError(f"{where}: link {link.name!r} is defined twice")
        links[link.name] = link
    if not links:
        raise RobotDescriptionError(f"{where}: the robot has no <link>")
    joints: dict = {}
    parent_joint: dict = {}
    child_joints: dict = {name: [] for name in links}
    for joint in robot.joints:
        if joint.name in joints:
            raise RobotDescriptionError(f"{where}: joint {joint.name!r} is defined twice")
        joints[joint.name] = joint
        if joint.type not in KNOWN_TYPES:
            raise RobotDescriptionError(
                f"{where}: joint {joint.name!r} has unknown type {joint.type!r}; "
                f"expected one of {', '.join(KNOWN_TYPES)}"
            )
        for role, link in (("parent", joint.parent), ("child", joint.child)):
            if link not in links:
                raise RobotDescriptionError(
                    f"{where}: joint {joint.name!r}: {role} link {link!r} is not defined"
                    + _suggest(link, links)
                )
        if joint.parent == joint.child:
            raise RobotDescriptionError(
                f"{where}: joint {joint.name!r} connects link {joint.child!r} to itself (closed loop)"
            )
        if joint.child in parent_joint:
            raise RobotDescriptionError(
                f"{where}: link {joint.child!r} has two parents (joints "
                f"{parent_joint[joint.child].name!r} and {joint.name!r}): closed kinematic loops "
                "are not supported"
            )
        parent_joint[joint.child] = joint
        child_joints[joint.parent].append(joint)
    roots = [name for name in links if name not in parent_joint]
    if not roots:
        raise RobotDescriptionError(
            f"{where}: every link has a parent joint, so the joints form a closed loop"
        )
    if len(roots) > 1:
        raise RobotDescriptionError(
            f"{where}: the links do not form one tree: {len(roots)} root links "
            f"({', '.join(repr(r) for r in roots)}); connect them with joints"
        )
    root = roots[0]
    # Everything reachable from the root? (a loop elsewhere leaves links unreachable)
    seen = set()
    stack = [root]
    while stack:
        link = stack.pop()
        seen.add(link)
        stack.extend(j.child for j in child_joints[link])
    unreachable = [name for name in links if name not in seen]
    if unreachable:
        raise RobotDescriptionError(
            f"{where}: links {', '.join(repr(u) for u in unreachable)} are not connected to "
            f"the root link {root!r} (closed kinematic loop)"
        )
    return _Tree(where, robot.name, links, joints, parent_joint, child_joints, root)


def _suggest(name, candidates) -> str:
    close = difflib.get_close_matches(str(name), list(candidates), n=3, cutoff=0.5)
    return f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""


# --------------------------------------------------------------------------- chain


def _path_joints(tree: _Tree, link: str) -> list:
    """Joints on the path root → ``link``, root first."""
    path = []
    while link in tree.parent_joint:
        joint = tree.parent_joint[link]
        path.append(joint)
        link = joint.parent
    return path[::-1]


#: Names of the standard tool frame, most preferred first (ROS-Industrial's tool0 first). A link
#: matches a name exactly or as a suffix after "_" (``panda_tcp``, ``left_tool0``).
STANDARD_TOOL_FRAMES = ("tool0", "tcp", "tool_center_point", "tool_frame", "tool", "ee_link", "end_effector",
                        "end_effector_link", "ee", "flange")


def _fixed_subtree(tree: _Tree, link: str) -> list:
    """Every link rigidly attached below ``link`` by fixed joints, ``link`` first."""
    links, stack = [], [link]
    while stack:
        current = stack.pop(0)
        links.append(current)
        stack.extend(j.child for j in tree.child_joints[current] if not _moving(j))
    return links


def _standard_tool(links) -> str | None:
    """The link of ``links`` named as the most preferred standard tool frame, if exactly one."""
    for frame in STANDARD_TOOL_FRAMES:
        named = [link for link in links if link.lower() == frame or link.lower().endswith("_" + frame)]
        if len(named) == 1:
            return named[0]
    return None


def _default_tool(tree: _Tree, link: str) -> tuple:
    """(tool link, how it was chosen) for a chain whose last moving joint's child is ``link``.

    One fixed path below ``link``: its end (``flange`` → ``tool0``). Several fixed leaves: the
    standard tool frame among the fixed links below (:data:`STANDARD_TOOL_FRAMES`), else ``link``.
    """
    below = _fixed_subtree(tree, link)
    leaves = [name for name in below if not tree.child_joints[name]]
    if below == [link]:
        return link, "the child link of the last moving joint"
    if len(leaves) == 1 and all(len(tree.child_joints[name]) <= 1 for name in below):
        return leaves[0], f"the end of the fixed links below {link!r}"
    standard = _standard_tool(below[1:])
    listed = ", ".join(repr(leaf) for leaf in leaves)
    if standard is not None:
        return standard, f"the standard tool frame among the fixed links below {link!r} ({listed})"
    return link, (f"the child link of the last moving joint, because several fixed links hang below it "
                  f"({listed}) and none is a standard tool frame; choose another with --tip LINK "
                  f"(Python: tip=...)")


def _moving(joint) -> bool:
    return joint.type != "fixed"


def _select_chain(tree: _Tree, tip: str | None):
    """Return (chain joints root first, tool link name)."""
    where = tree.where
    if tip is not None:
        if tip not in tree.links:
            raise RobotDescriptionError(
                f"{where}: tip link {tip!r} is not defined" + _suggest(tip, tree.links)
            )
        chain = [j for j in _path_joints(tree, tip) if _moving(j)]
        if not chain:
            raise RobotDescriptionError(
                f"{where}: no moving joint between the root link {tree.root!r} and tip {tip!r}"
            )
        return chain, tip, "given as the tip"
    moving = [j for j in tree.joints.values() if _moving(j)]
    if not moving:
        raise RobotDescriptionError(f"{where}: the robot has no moving joint")
    # A moving leaf: a moving joint with no moving joint below it.
    below = set()
    for joint in moving:
        for ancestor in _path_joints(tree, joint.parent):
            below.add(ancestor.name)
    leaves = [j for j in moving if j.name not in below]
    if len(leaves) > 1:
        tips = sorted(_default_tool(tree, j.child)[0] for j in leaves)
        paths = [[j.parent for j in _path_joints(tree, leaf.child)] for leaf in leaves]
        fork = tree.root
        for links in zip(*paths):
            if len(set(links)) > 1:
                break
            fork = links[0]
        hint = ""
        if any(_moving(j) for j in _path_joints(tree, fork)):
            hint = f" (or {fork!r}, where they fork, to lock all branches)"
        raise BranchingChainError(
            f"{where}: the moving joints branch ({', '.join(repr(j.name) for j in leaves)} "
            f"end different branches); choose the chain with --tip LINK (Python: tip=...), one of "
            f"{', '.join(repr(t) for t in tips)}{hint}", tips=tips, fork=fork if hint else None)
    last = leaves[0]
    chain = [j for j in _path_joints(tree, last.child) if _moving(j)]
    tool, choice = _default_tool(tree, last.child)
    return chain, tool, choice


def _check_chain_joints(tree: _Tree, chain: list) -> None:
    where = tree.where
    for joint in chain:
        if joint.type in UNSUPPORTED_TYPES:
            raise RobotDescriptionError(
                f"{where}: joint {joint.name!r} is {joint.type!r}; robopid models fixed-base "
                "chains of revolute/prismatic joints (attach the robot with a fixed joint)"
            )
        if joint.mimic is not None:
            raise RobotDescriptionError(
                f"{where}: joint {joint.name!r} mimics joint {joint.mimic.joint!r}; coupled "
                "(mimic) joints cannot be generalized coordinates of the chain"
            )
        axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=float)
        norm = float(np.linalg.norm(axis)) if axis.shape == (3,) else 0.0
        if not np.isfinite(norm) or norm < 1e-12:
            raise RobotDescriptionError(
                f"{where}: joint {joint.name!r}: axis {axis.tolist()!r} is not a non-zero 3-vector"
            )


def _check_locked_joints(tree: _Tree, locked: list, chain: list) -> None:
    where = tree.where
    chain_names = {j.name for j in chain}
    for joint in locked:
        if joint.mimic is not None and joint.mimic.joint in chain_names:
            raise RobotDescriptionError(
                f"{where}: joint {joint.name!r} (off the chain, locked) mimics chain joint "
                f"{joint.mimic.joint!r}; coupled (mimic) joints are not supported"
            )
        if joint.type in MOVING_TYPES:
            axis = np.asarray(joint.axis, dtype=float)
            if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-12:
                raise RobotDescriptionError(
                    f"{where}: joint {joint.name!r}: axis {axis.tolist()!r} is not a non-zero 3-vector"
                )


# --------------------------------------------------------------------------- geometry


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation matrix about unit ``axis`` by ``angle`` rad."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _locked_value(joint) -> float:
    """Position at which an off-chain joint is locked: 0, or a mimic joint's offset."""
    return float(joint.mimic.offset) if joint.mimic is not None else 0.0


def _joint_motion(joint, value: float) -> np.ndarray:
    """Homogeneous motion of a 1-DOF joint at ``value`` (rad or m) in its own frame."""
    motion = np.eye(4)
    if value == 0.0 or joint.type not in MOVING_TYPES:
        return motion
    axis = np.asarray(joint.axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    if joint.type == "prismatic":
        motion[:3, 3] = value * axis
    else:
        motion[:3, :3] = _rotation(axis, value)
    return motion


def _poses_and_bodies(tree: _Tree, chain: list, locked: list):
    """World pose (4×4) of every link frame at q = 0 and the body index it belongs to.

    Body 0 is the fixed stand (the root's rigid group); body i ≥ 1 is moved by chain joint i.
    """
    index = {j.name: i + 1 for i, j in enumerate(chain)}
    locked_names = {j.name for j in locked}
    poses = {tree.root: np.eye(4)}
    bodies = {tree.root: 0}
    stack = [tree.root]
    while stack:
        link = stack.pop()
        for joint in tree.child_joints[link]:
            origin = joint.origin if joint.origin is not None else np.eye(4)
            pose = poses[link] @ np.asarray(origin, dtype=float)
            if joint.name in locked_names:
                pose = pose @ _joint_motion(joint, _locked_value(joint))
            poses[joint.child] = pose
            bodies[joint.child] = index.get(joint.name, bodies[link])
            stack.append(joint.child)
    return poses, bodies


def _link_inertial(tree: _Tree, name: str, pose: np.ndarray):
    """(mass kg, COM (3,) m, inertia about COM (3, 3) kg·m²) of a link, in base axes at q = 0."""
    link = tree.links[name]
    inertial = link.inertial
    if inertial is None or inertial.mass is None:
        return 0.0, pose[:3, 3].copy(), np.zeros((3, 3))
    mass = float(inertial.mass)
    inertia = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(inertial.inertia, float)
    where = f"{tree.where}: link {name!r}"
    if inertial.inertia is None and mass > 0.0:
        raise RobotDescriptionError(f"{where}: <inertial> has a mass of {mass:g} kg but no <inertia>")
    check_inertia(where, mass, inertia)
    frame = pose @ (np.asarray(inertial.origin, float) if inertial.origin is not None else np.eye(4))
    rotation = frame[:3, :3]
    return mass, frame[:3, 3].copy(), rotation @ inertia @ rotation.T


def _merge(parts):
    """Combine rigid parts [(m, c, J_c)] into (m, c, J_c) (parallel axis theorem)."""
    mass = sum(m for m, _, _ in parts)
    if mass == 0.0:
        return 0.0, None, np.zeros((3, 3))
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, tensor in parts:
        d = c - com
        inertia += tensor + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return mass, com, 0.5 * (inertia + inertia.T)


def _limit(value, default: float, where: str) -> float:
    """A joint limit attribute: ``default`` when absent; a given value must be finite."""
    if value is None:
        return default
    value = float(value)
    if not np.isfinite(value):
        raise RobotDescriptionError(f"{where} = {value!r}; expected a finite number (leave the attribute out "
                                    f"for no limit)")
    return value


#: Largest accepted |coordinate| of a joint, centre of mass or tool point, m; largest mass, kg;
#: largest principal moment, kg·m². Far beyond any robot, far below where A(q) overflows.
SANE_LENGTH_M = 1e6
SANE_MASS_KG = 1e9
SANE_INERTIA = 1e15


def _check_sane(where: str, what: str, values, bound: float, unit: str) -> None:
    """Refuse non-finite or absurd model data, e.g. an origin of 1e308 (its inertia overflows)."""
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)):
        raise RobotDescriptionError(f"{where}: {what} is not finite ({array.tolist()!r}); check the origins, "
                                    f"masses and inertias")
    if np.any(np.abs(array) > bound):
        raise RobotDescriptionError(f"{where}: {what} = {array.tolist()!r} exceeds {bound:g} {unit} in magnitude; "
                                    f"check the units (m, kg, kg·m²) of the origins, masses and inertias")


def _assemble(tree, chain, tool, locked, poses, bodies, gravity) -> ChainModel:
    where = tree.where
    n = len(chain)
    parts = [[] for _ in range(n + 1)]
    for name in tree.links:
        parts[bodies[name]].append(_link_inertial(tree, name, poses[name]))
    merged = [_merge(parts[i + 1]) for i in range(n)]

    origins = np.array([poses[j.child][:3, 3] for j in chain])
    tool_point = poses[tool][:3, 3]
    axes = []
    for joint in chain:
        axis = np.asarray(joint.axis, dtype=float)
        axes.append(poses[joint.child][:3, :3] @ (axis / np.linalg.norm(axis)))
    axes = np.array(axes)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)

    distal = np.cumsum([m for m, _, _ in merged][::-1])[::-1]
    for i, joint in enumerate(chain):
        if distal[i] <= 0.0:
            raise RobotDescriptionError(
                f"{where}: joint {joint.name!r} moves no mass (link {joint.child!r} and "
                "everything beyond it are massless), so the inertia matrix would be singular; "
                "give the moved links an <inertial>"
            )

    mass = np.array([m for m, _, _ in merged])
    coms = np.array([c if c is not None else origins[i] for i, (_, c, _) in enumerate(merged)])
    inertia = np.array([tensor for _, _, tensor in merged])
    next_points = np.vstack([origins[1:], tool_point[None, :]])

    for i, joint in enumerate(chain):
        _check_sane(where, f"joint {joint.name!r}: its position in the base frame at q = 0", origins[i],
                    SANE_LENGTH_M, "m")
        _check_sane(where, f"joint {joint.name!r}: its axis", axes[i], 1.0 + 1e-9, "")
        moved = f"link {joint.child!r} (moved by joint {joint.name!r})"
        _check_sane(where, f"{moved}: the mass", mass[i], SANE_MASS_KG, "kg")
        _check_sane(where, f"{moved}: the centre of mass", coms[i], SANE_LENGTH_M, "m")
        _check_sane(where, f"{moved}: the inertia about the centre of mass", inertia[i], SANE_INERTIA, "kg·m²")
    _check_sane(where, f"the tool point (link {tool!r})", tool_point, SANE_LENGTH_M, "m")

    lower, upper, effort, velocity = [], [], [], []
    for joint in chain:
        limit = joint.limit
        at = f"{where}: joint {joint.name!r}: <limit"
        if joint.type == "continuous" or limit is None:
            lower.append(-np.inf)
            upper.append(np.inf)
        else:
            lower.append(_limit(limit.lower, -np.inf, f"{at} lower>"))
            upper.append(_limit(limit.upper, np.inf, f"{at} upper>"))
        # URDF requires effort/velocity; generators write 0 for "unknown": treat ≤ 0 as absent.
        e = _limit(limit.effort, np.inf, f"{at} effort>") if limit is not None else np.inf
        v = _limit(limit.velocity, np.inf, f"{at} velocity>") if limit is not None else np.inf
        effort.append(e if e > 0 else np.inf)
        velocity.append(v if v > 0 else np.inf)

    return ChainModel(
        name=tree.name,
        joint_names=tuple(j.name for j in chain),
        link_names=tuple(j.child for j in chain),
        joint_types=tuple(PRISMATIC if j.type == "prismatic" else REVOLUTE for j in chain),
        axis=axes,
        first_joint_origin=origins[0],
        joint_to_next=next_points - origins,
        joint_to_com=coms - origins,
        mass=mass,
        inertia_com=inertia,
        gravity=gravity,
        tool_name=tool,
        lower=np.array(lower),
        upper=np.array(upper),
        effort=np.array(effort),
        velocity=np.array(velocity),
        locked_joints=tuple(j.name for j in locked),
        base_name=tree.root,
    )
