"""Robot descriptions: the built-in URDF files, the URDF/xacro loader and the robot summary.

>>> import robopid
>>> robot = robopid.load_robot("neuroarm3")          # doctest: +SKIP
>>> robot = robopid.load_robot("arm.urdf", tip="tool0")   # doctest: +SKIP
>>> robot = robopid.load_robot("arm.urdf.xacro", xacro_args={"prefix": "l_"})   # doctest: +SKIP
"""

from __future__ import annotations

import logging
import os
import warnings
from pathlib import Path

from ..errors import RobotDescriptionError
from .urdf import load_chain_model

__all__ = ["load_robot", "load_chain_model", "builtin_robots", "builtin_urdf_path", "chain_line",
           "TipChoiceWarning", "default_fmu_name", "resolve_robot_path", "BUILTIN_FMU_PREFIX"]

_HERE = Path(__file__).resolve().parent
_LOG = logging.getLogger("robopid.robots")
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
#: FMU name prefixes of the built-in robots (the one place they are spelled): robot -> prefix.
BUILTIN_FMU_PREFIX = {"neuroarm3": "NeuroArm3", "neuroarm6": "NeuroArm6"}


def builtin_robots() -> list[str]:
    """Names of the robots shipped with robopid (their URDF files in this package), sorted."""
    return sorted(p.stem for p in _HERE.glob("*.urdf"))


def builtin_urdf_path(name: str) -> Path:
    """Path of the URDF file of the built-in robot ``name`` (case-insensitive).

    Raises
    ------
    RobotDescriptionError
        ``name`` is not a built-in robot; the message lists the built-ins.
    """
    key = str(name).lower()
    if key.endswith(".urdf"):
        key = key[: -len(".urdf")]
    if key not in builtin_robots():
        raise RobotDescriptionError(
            f"unknown robot {name!r}: expected a path to a URDF file or one of the built-in "
            f"robots {', '.join(builtin_robots())}"
        )
    return _HERE / f"{key}.urdf"


def default_fmu_name(name_or_path) -> str:
    """FMU name prefix derived from a robot file: ``ur5.urdf`` → ``Ur5``, ``my-arm_v2.urdf.xacro``
    → ``MyArmV2``, a built-in name → its prefix in :data:`BUILTIN_FMU_PREFIX` (``NeuroArm3``)."""
    import re

    text = str(name_or_path)
    stem = Path(text).name
    for suffix in (".xacro", ".urdf", ".xml"):
        if stem.lower().endswith(suffix):
            stem = stem[: -len(suffix)]
    parts = [p for p in re.split(r"[^0-9A-Za-z]+", stem) if p]
    builtin = BUILTIN_FMU_PREFIX.get("".join(parts).lower())
    if builtin:
        return builtin
    name = "".join(p[:1].upper() + p[1:] for p in parts) or "Robot"
    if not name[0].isalpha():
        name = "Robot" + name
    return name


def resolve_robot_path(name_or_path) -> Path:
    """A built-in robot name or a path → the robot file's path (not checked to exist)."""
    if isinstance(name_or_path, os.PathLike):
        return Path(name_or_path)
    text = str(name_or_path)
    has_directory = os.sep in text or "/" in text
    if os.path.exists(text) or has_directory:
        return Path(text)
    if text.lower().endswith((".urdf", ".xml", ".xacro")):
        key = text[: -len(".urdf")].lower() if text.lower().endswith(".urdf") else None
        # "neuroarm3.urdf" means the built-in unless such a file exists here.
        return builtin_urdf_path(key) if key in builtin_robots() else Path(text)
    return builtin_urdf_path(text)


def load_robot(name_or_path, tip: str | None = None, gravity=None, *, xacro_args=None, package_dirs=None):
    """Load a robot: a built-in name (``"neuroarm3"``, ``"neuroarm6"``), a URDF or a xacro path.

    The chain chosen (base → tip link, locked joints, why this tip) is logged on the
    ``robopid.robots`` logger at INFO and kept in ``robot.model`` (``base_name``, ``tool_name``,
    ``tip_choice``, ``locked_joints``); when the tip was a guess among several fixed links, a
    :class:`TipChoiceWarning` says which was picked and how to choose another.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        Built-in robot name (see :func:`builtin_robots`), or path to a URDF or xacro file.
    tip : str, optional
        Tip link of the chain; moving joints off the root → tip path are locked at zero
        (see :func:`robopid.robots.urdf.load_chain_model`).
    gravity : array_like, shape (3,), optional
        Gravitational acceleration in the URDF base frame, m/s²; default (0, 0, −9.81).
    xacro_args : dict, optional
        xacro files: values of ``<xacro:arg>`` (name → value), as ``name:=value`` on xacro's
        command line.
    package_dirs : dict, optional
        xacro files: package name → folder, for ``$(find NAME)`` and ``package://NAME``.

    Returns
    -------
    robopid.dynamics.rodrigues.Robot
        The Rodrigues dynamics of the chain, ``robot.n`` actuated joints.

    Raises
    ------
    RobotDescriptionError
        Unknown built-in name (the message lists the built-ins) or a description the
        loader rejects.
    """
    from ..dynamics.rodrigues import Robot

    path = resolve_robot_path(name_or_path)
    model = load_chain_model(path, tip=tip, gravity=DEFAULT_GRAVITY if gravity is None else gravity,
                             xacro_args=xacro_args, package_dirs=package_dirs)
    robot = Robot(model)
    check_inertia_matrix(robot, str(path))
    _LOG.info("%s: %s", path, chain_line(model))
    if "choose another" in model.tip_choice:
        warnings.warn(f"{path}: tip link {model.tool_name!r} is {model.tip_choice}", TipChoiceWarning, stacklevel=2)
    return robot


class TipChoiceWarning(UserWarning):
    """The chain's tip link was picked among several candidates without ``tip``."""


def chain_line(model) -> str:
    """One line saying which chain a ChainModel is: base → tip, joints, locked joints, why this tip."""
    locked = ", ".join(model.locked_joints) if model.locked_joints else "none"
    return (f"chain {model.base_name or '?'} → {model.tool_name} ({model.n} joints: {', '.join(model.joint_names)}); "
            f"tip {model.tool_name!r}: {model.tip_choice or 'chosen by the caller'}; locked joints: {locked}")


def check_inertia_matrix(robot, where: str) -> None:
    """Refuse a chain whose A(q) is not positive definite at q = 0 and at three seeded
    configurations within the joint limits, naming the joint that moves no inertia (the one
    with the largest share of the null direction)."""
    import numpy as np

    from ..errors import RobotDescriptionError

    model = robot.model
    rng = np.random.default_rng(20261217)
    lower = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    upper = np.where(np.isfinite(model.upper), model.upper, np.pi)
    for q in [np.zeros(model.n)] + [rng.uniform(lower, upper) for _ in range(3)]:
        inertia = robot.inertia(q)
        values, vectors = np.linalg.eigh(0.5 * (inertia + inertia.T))
        scale = max(float(np.max(np.abs(np.diag(inertia)))), 1e-300)
        if not values[0] > 1e-12 * scale:
            joint = model.joint_names[int(np.argmax(np.abs(vectors[:, 0])))]
            raise RobotDescriptionError(
                f"{where}: the inertia matrix A(q) is singular at q = {np.round(q, 4).tolist()} (smallest "
                f"eigenvalue {values[0]:.3g}): joint {joint!r} moves no inertia there (a thin rod turning "
                f"about its own axis, or point masses on the axis); give the links it moves an inertia "
                f"about that axis")
