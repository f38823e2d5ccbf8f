"""A ChainModel as JSON: the robot description an FMU carries in ``resources/robot.json``.

JSON keeps the FMU independent of the URDF parser (no yourdfpy at run time) and is exact:
floats are written with ``repr`` and read back bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import math

#: Version tag of the JSON layout.
ROBOT_FORMAT = "robopid-chain-model/1"


def _plain(value):
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, tuple):
        value = list(value)
    return value


def chain_to_dict(model) -> dict:
    """The fields of a :class:`~robopid.dynamics.model.ChainModel` as JSON-ready values."""
    data = {"format": ROBOT_FORMAT}
    for field in dataclasses.fields(model):
        data[field.name] = _plain(getattr(model, field.name))
    data["n"] = model.n
    return data


def chain_to_json(model) -> str:
    """:func:`chain_to_dict` as a JSON text (``Infinity`` for absent limits)."""
    return json.dumps(chain_to_dict(model), indent=1, allow_nan=True)


def chain_from_dict(data: dict):
    """Rebuild the ChainModel written by :func:`chain_to_dict` (validated by ChainModel)."""
    import numpy as np

    from ...dynamics.model import ChainModel
    from ...errors import RobotDescriptionError

    if data.get("format") != ROBOT_FORMAT:
        raise RobotDescriptionError(
            f"robot description: format {data.get('format')!r}, expected {ROBOT_FORMAT!r}")
    kwargs = {}
    for field in dataclasses.fields(ChainModel):
        if field.name not in data:
            continue
        value = data[field.name]
        if isinstance(value, list) and field.name not in ("joint_names", "link_names",
                                                          "joint_types", "locked_joints"):
            value = np.array(value, dtype=float)
        kwargs[field.name] = value
    return ChainModel(**kwargs)


def joint_summary(data: dict) -> tuple:
    """(joint_names, joint_types, gravity, effort) from a robot dict, stdlib only."""
    effort = data.get("effort") or [math.inf] * len(data["joint_names"])
    return (tuple(data["joint_names"]), tuple(data["joint_types"]),
            tuple(data.get("gravity", (0.0, 0.0, -9.81))), tuple(float(e) for e in effort))
