"""Third-party rigid-body engines behind the plant-engine contract (see docs/engines.md).

``PinocchioEngine`` (articulated-body algorithm, our integrators) and ``MujocoEngine``
(MuJoCo's model and integrators) load the same URDF as our Rodrigues plant and expose
:class:`~robopid.engines.base.PlantEngine`, so plant FMU slaves can wrap them unchanged;
``RodriguesEngine`` is our own plant (Rodrigues dynamics, our integrators) behind the same
interface.
The engines import ``pinocchio`` / ``mujoco`` only when constructed.
"""

from __future__ import annotations

from .base import EngineError, EngineStateError, PlantEngine, substep_count
from .mujoco_engine import MujocoEngine
from .pinocchio_engine import PinocchioEngine
from .rodrigues_engine import RodriguesEngine

__all__ = ["EngineError", "EngineStateError", "MujocoEngine", "PinocchioEngine", "PlantEngine",
           "RodriguesEngine", "substep_count"]
