"""robopid: robust λ-tuned PID / computed-torque control of robot manipulators.

Public API (see docs/architecture.md):

    robot = robopid.load_robot("neuroarm3")
    gains = robopid.lambda_tuning(0.5)
    robopid.max_sensitivity(gains), robopid.noise_sensitivity(gains)
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_LAZY = {
    "load_robot": "robopid.robots",
    "builtin_robots": "robopid.robots",
    "builtin_urdf_path": "robopid.robots",
    "load_chain_model": "robopid.robots.urdf",
    "Robot": "robopid.dynamics.rodrigues",
    "ChainModel": "robopid.dynamics.model",
    "lambda_tuning": "robopid.control.tuning",
    "PIDGains": "robopid.control.tuning",
    "max_sensitivity": "robopid.control.analysis",
    "noise_sensitivity": "robopid.control.analysis",
    "choose_lambda": "robopid.control.analysis",
    "loop_functions": "robopid.control.analysis",
    "ComputedTorqueController": "robopid.control.computed_torque",
    "LambdaPID": "robopid.control.pid",
    "RobopidError": "robopid.errors",
    "RobotDescriptionError": "robopid.errors",
}

__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'robopid' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
