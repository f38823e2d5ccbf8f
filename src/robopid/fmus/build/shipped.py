"""Exactly what of the robopid package ships inside every FMU (copied by :data:`SHIPPED_FILES`).

An FMU's ``resources/robopid/`` holds these files and nothing else: the slaves and every module
they import, at module level or inside a function (the import closure of :data:`SLAVE_MODULES`),
that is the package ``robopid.fmus.runtime`` and what it needs, never ``robopid.fmus.build``
(the builder, this list, the status shim's build side and C source, ``fmu-env``, the Python
record) nor anything above the master. ``tests/test_fmu_slaves.py`` recomputes the closure
from the sources and checks it equals this list, so moving a module or adding an import cannot
change silently what an FMU carries. All robopid FMUs of one process share the first one's
package, so every FMU carries the files of every slave (the engine plants' too).
"""

from __future__ import annotations

#: The slave modules an FMU's script imports (robopid.fmus.build.builder).
SLAVE_MODULES = (
    "robopid.fmus.runtime.plant", "robopid.fmus.runtime.controller", "robopid.fmus.runtime.engine_plant",
)

#: Package files (relative to the robopid package folder) every FMU carries.
SHIPPED_FILES = (
    "__init__.py", "errors.py", "py.typed",
    # control/analysis.py: robopid/__init__'s lazy names (robopid.max_sensitivity) point at it
    "control/__init__.py", "control/analysis.py", "control/computed_torque.py", "control/kernels.py",
    "control/pid.py", "control/tuning.py",
    "dynamics/__init__.py", "dynamics/integrators.py", "dynamics/kernels.py", "dynamics/model.py",
    "dynamics/rodrigues.py",
    "engines/__init__.py", "engines/base.py", "engines/mujoco_engine.py", "engines/pinocchio_engine.py",
    "engines/rodrigues_engine.py",
    "fmus/__init__.py", "fmus/runtime/__init__.py", "fmus/runtime/controller.py",
    "fmus/runtime/engine_plant.py", "fmus/runtime/plant.py", "fmus/runtime/robot_json.py",
    "fmus/runtime/slave_base.py", "fmus/runtime/status_shim.py", "fmus/runtime/variables.py",
    # engines.base loads a URDF when no chain is given (never inside an FMU, which passes its chain)
    "robots/__init__.py", "robots/urdf.py", "robots/xacro_expand.py",
)
