"""Third-party rigid-body engines behind the plant-engine contract (see docs/engines.md).

``PinocchioEngine`` (articulated-body algorithm, our integrators) and ``MujocoEngine``
(MuJoCo's model and integrators) load the same URDF as our Rodrigues plant and expose
:class:`~robopid.engines.base.PlantEngine`, so plant FMU slaves can wrap them unchanged;
``RodriguesEngine`` is our own plant (Rodrigues dynamics, our integrators) behind the same
interface. The engines import ``pinocchio`` / ``mujoco`` only when constructed.

>>> import robopid
>>> from robopid.engines import create_engine
>>> engine = create_engine("pinocchio", robopid.builtin_urdf_path("neuroarm3"), max_substep_s=1e-3)
>>> engine.joint_names
('base_yaw', 'shoulder_pitch', 'elbow_pitch')
"""

from __future__ import annotations

from .base import EngineError, EngineStateError, PlantEngine, substep_count
from .mujoco_engine import MujocoEngine
from .pinocchio_engine import PinocchioEngine
from .rodrigues_engine import RodriguesEngine

__all__ = ["ENGINES", "EngineError", "EngineStateError", "MujocoEngine", "PinocchioEngine", "PlantEngine",
           "RodriguesEngine", "create_engine", "substep_count"]

#: Engine name (``PlantEngine.engine_name``) → class.
ENGINES = {cls.engine_name: cls for cls in (RodriguesEngine, PinocchioEngine, MujocoEngine)}


def create_engine(kind: str, urdf_path, **options) -> PlantEngine:
    """Build the engine named ``kind`` ("rodrigues", "pinocchio" or "mujoco") for a URDF.

    ``options`` are the engine class's keyword arguments (``tip``, ``gravity``, ``integrator``,
    ``max_substep_s``/``tolerance`` or ``timestep_s``, ``chain``).

    Raises
    ------
    EngineError
        Unknown ``kind`` (the message lists the engines), or an option the engine rejects.
    """
    cls = ENGINES.get(kind)
    if cls is None:
        raise EngineError(f"engine kind = {kind!r}; expected one of {', '.join(ENGINES)}")
    try:
        return cls(urdf_path, **options)
    except TypeError as exc:
        raise EngineError(f"{cls.__name__}: {exc}") from exc
