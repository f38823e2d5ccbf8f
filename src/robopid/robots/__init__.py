"""Robot descriptions: the built-in URDF files and the URDF loader.

>>> import robopid
>>> robot = robopid.load_robot("neuroarm3")          # doctest: +SKIP
>>> robot = robopid.load_robot("arm.urdf", tip="tool0")   # doctest: +SKIP
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import RobotDescriptionError
from .urdf import load_chain_model

__all__ = ["load_robot", "load_chain_model", "builtin_robots", "builtin_urdf_path"]

_HERE = Path(__file__).resolve().parent
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)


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


def _resolve(name_or_path) -> Path:
    """A built-in name or an existing path → URDF path."""
    if isinstance(name_or_path, os.PathLike):
        return Path(name_or_path)
    text = str(name_or_path)
    has_directory = os.sep in text or "/" in text
    if os.path.exists(text) or has_directory:
        return Path(text)
    if text.lower().endswith((".urdf", ".xml")):
        key = text[: -len(".urdf")].lower() if text.lower().endswith(".urdf") else None
        # "neuroarm3.urdf" means the built-in unless such a file exists here.
        return builtin_urdf_path(key) if key in builtin_robots() else Path(text)
    return builtin_urdf_path(text)


def load_robot(name_or_path, tip: str | None = None, gravity=None):
    """Load a robot: a built-in name (``"neuroarm3"``, ``"neuroarm6"``) or a URDF path.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        Built-in robot name (see :func:`builtin_robots`) or path to a URDF file.
    tip : str, optional
        Tip link of the chain; moving joints off the root → tip path are locked at zero
        (see :func:`robopid.robots.urdf.load_chain_model`).
    gravity : array_like, shape (3,), optional
        Gravitational acceleration in the URDF base frame, m/s²; default (0, 0, −9.81).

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

    path = _resolve(name_or_path)
    model = load_chain_model(path, tip=tip, gravity=DEFAULT_GRAVITY if gravity is None else gravity)
    robot = Robot(model)
    check_inertia_matrix(robot, str(path))
    return robot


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
