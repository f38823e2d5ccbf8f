"""The FMI side shared by the plant and controller slaves (no physics here).

:class:`TableSlave` is a pythonfmu ``Fmi2Slave`` that

* checks its Python requirements at instantiation and fails with a message naming what is
  missing (the host sees a failed ``fmi2Instantiate`` and that log line, not a crash);
* reads the robot description (a serialized ChainModel, JSON) from the FMU's resources;
* registers its variables from a :mod:`robopid.fmu.variables` table, storing each group in a
  per-instance array (nothing is shared between instances);
* implements whole-state get/set and JSON serialization (no pickle).

Only the standard library and pythonfmu are imported at module level, so that a missing numpy
or numba is reported clearly instead of as an ImportError traceback.
"""

from __future__ import annotations

import importlib
import json
import os
import sys

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Integer, Real, String

from ..errors import RobopidError

#: Python packages the FMUs need at run time: (import name, minimum version).
REQUIREMENTS = (("numpy", "1.24"), ("numba", "0.58"))
#: Optional packages: needed only by some parameter settings (checked when selected).
OPTIONAL_REQUIREMENTS = (("scipy", "1.10"),)
#: Oldest supported Python.
PYTHON_MIN = (3, 10)
#: Format tag stored in every serialized FMU state.
STATE_FORMAT = "robopid-fmu-state/1"
#: File name of the robot description inside the FMU's resources.
ROBOT_FILE = "robot.json"


class FmuRequirementError(RobopidError, RuntimeError):
    """A Python package (or the Python version) the FMU needs is missing on this machine."""


class FmuStateError(RobopidError, ValueError):
    """An FMU state that does not belong to this FMU (wrong format, robot or size)."""


def escape_log(message: str) -> str:
    """``message`` with ``%`` doubled: pythonfmu passes log messages as C format strings."""
    return str(message).replace("%", "%%")


def requirements_txt() -> str:
    """Content of ``resources/requirements.txt`` (read by ``pythonfmu deploy``)."""
    reqs = REQUIREMENTS + OPTIONAL_REQUIREMENTS
    return "".join(f"{name}>={version}\n" for name, version in reqs)


def _version_tuple(text: str) -> tuple:
    parts = []
    for piece in str(text).split(".")[:3]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        if not digits:
            break
        parts.append(int(digits))
    return tuple(parts)


def missing_requirements(requirements=None) -> list:
    """Problems with the running Python and ``requirements`` (default :data:`REQUIREMENTS`).

    Returns [] when everything is there; each entry names the package (or Python) and what
    was found.
    """
    if requirements is None:
        requirements = REQUIREMENTS
    problems = []
    if sys.version_info[:2] < PYTHON_MIN:
        problems.append(
            f"Python {PYTHON_MIN[0]}.{PYTHON_MIN[1]} or newer is needed, the host runs "
            f"Python {sys.version_info[0]}.{sys.version_info[1]} ({sys.executable})")
    for name, minimum in requirements:
        try:
            module = importlib.import_module(name)
        except Exception as exc:  # ImportError, or a broken installation
            problems.append(f"Python package '{name}' (>= {minimum}) cannot be imported: "
                            f"{type(exc).__name__}: {exc}")
            continue
        found = getattr(module, "__version__", "0")
        if _version_tuple(found) < _version_tuple(minimum):
            problems.append(f"Python package '{name}' is version {found}, need >= {minimum}")
    return problems


def requirement_message(fmu_name: str, problems) -> str:
    """The log message of a failed requirement check: what is missing and how to fix it."""
    return (
        f"{fmu_name}: cannot instantiate, the Python environment of the host lacks what the "
        f"FMU needs: " + "; ".join(problems) + ". Fix: install the FMU's requirements into the "
        f"Python the host uses ({sys.executable}), e.g. 'pythonfmu deploy -f {fmu_name}.fmu' "
        f"or 'python -m pip install " + " ".join(f"{n}>={v}" for n, v in REQUIREMENTS) + "'."
    )


#: Every robopid module an FMU slave imports, loaded by :func:`preload_modules`.
RUNTIME_MODULES = (
    "robopid.errors", "robopid.dynamics.model", "robopid.dynamics.kernels",
    "robopid.dynamics.rodrigues", "robopid.dynamics.integrators", "robopid.control.pid",
    "robopid.control.tuning", "robopid.control.computed_torque", "robopid.fmu.robot_json",
    "robopid.fmu.variables", "robopid.fmu.plant", "robopid.fmu.controller",
)


def preload_modules() -> None:
    """Import every module the slaves need, now, if the requirements are met.

    All robopid FMUs in one process share the module name ``robopid``: the first FMU loaded
    provides the code. Importing everything while its resources folder exists keeps a later
    FMU working after the first one is freed and its folder deleted. With a requirement
    missing nothing is imported; instantiation then fails with a clear message.
    """
    if missing_requirements():
        return
    for name in RUNTIME_MODULES:
        importlib.import_module(name)


def read_robot_file(resources: str) -> dict:
    """The robot description stored in the FMU (``resources/robot.json``) as a dict."""
    path = os.path.join(resources, ROBOT_FILE)
    try:
        with open(path, encoding="utf-8") as handle:
            return json.load(handle)
    except (OSError, ValueError) as exc:
        raise FmuStateError(f"cannot read the robot description {path}: {exc}") from exc


_TYPES = {"Real": Real, "Integer": Integer, "String": String}


class TableSlave(Fmi2Slave):
    """Base of the robopid slaves: variables from a table, requirement check, JSON state.

    Subclasses define :meth:`variable_table`, :meth:`output_getter` (outputs and calculated
    parameters), the FMI hooks, and :meth:`internal_state` / :meth:`restore_internal_state`.
    Parameters and inputs live in ``self.values[group]`` (a list per indexed group, a
    one-element list for scalars).
    """

    author = "robopid developers"
    license = "MIT"
    kind = "component"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        problems = missing_requirements()
        if problems:
            message = escape_log(requirement_message(self.modelName, problems))
            self.log(message, Fmi2Status.fatal)
            raise FmuRequirementError(message)
        resources = self.resources or os.path.dirname(os.path.abspath(sys.modules[type(self).__module__].__file__))
        self.robot_description = read_robot_file(resources)
        self.table = self.variable_table(self.robot_description)
        self.values = {}
        for var in self.table:
            if var.causality in ("input", "parameter"):
                store = self.values.setdefault(var.group, [])
                store.append(var.start)
        self.initialized = False
        self.time = 0.0
        for var in self.table:
            getter, setter = self._accessors(var)
            self.register_variable(_TYPES[var.type](
                var.name,
                causality=Fmi2Causality[var.causality],
                variability=Fmi2Variability[var.variability],
                initial=Fmi2Initial[var.initial] if var.initial else None,
                description=var.description,
                getter=getter,
                setter=setter,
            ))

    # -- hooks for subclasses ----------------------------------------------------------------
    def variable_table(self, robot_description: dict) -> list:
        """The FMU's variable table for this robot."""
        raise NotImplementedError

    def output_getter(self, var):
        """A callable returning the value of the output / calculated parameter ``var``."""
        raise NotImplementedError

    def on_input_set(self, group: str) -> None:
        """Called after an input or parameter of ``group`` was set."""

    def internal_state(self) -> dict:
        """JSON-serializable internal state (beyond parameters and inputs)."""
        return {}

    def restore_internal_state(self, state: dict) -> None:
        """Restore what :meth:`internal_state` returned."""

    # -- variables -------------------------------------------------------------------------------
    def _accessors(self, var):
        if var.causality not in ("input", "parameter"):
            return self.output_getter(var), None
        store = self.values[var.group]
        i = 0 if var.index is None else var.index
        cast = float if var.type == "Real" else int if var.type == "Integer" else str
        group = var.group
        notify = self.on_input_set

        def getter():
            return store[i]

        def setter(value):
            store[i] = cast(value)
            notify(group)

        return getter, setter

    def value(self, group: str):
        """Scalar parameter value of ``group``."""
        return self.values[group][0]

    def log_error(self, message: str) -> None:
        """Log an error for the host (``%`` escaped)."""
        self.log(escape_log(f"{self.instance_name}: {message}"), Fmi2Status.error)

    # -- FMU state -------------------------------------------------------------------------------
    def _get_fmu_state(self):
        return {
            "format": STATE_FORMAT,
            "model": self.modelName,
            "robot": self.robot_description.get("name"),
            "values": {group: list(store) for group, store in self.values.items()},
            "initialized": self.initialized,
            "time": self.time,
            "internal": self.internal_state(),
        }

    def _set_fmu_state(self, state):
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise FmuStateError(f"{self.instance_name}: not a robopid FMU state (expected format "
                                f"{STATE_FORMAT!r}, got {type(state).__name__})")
        if state.get("model") != self.modelName:
            raise FmuStateError(f"{self.instance_name}: FMU state of {state.get('model')!r}, "
                                f"expected one of {self.modelName!r}")
        for group, values in state["values"].items():
            store = self.values.get(group)
            if store is None or len(store) != len(values):
                raise FmuStateError(f"{self.instance_name}: FMU state variable group {group!r} "
                                    f"does not match this FMU")
            store[:] = values
        self.initialized = bool(state["initialized"])
        self.time = float(state["time"])
        self.restore_internal_state(state["internal"])

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return json.dumps(state, allow_nan=True, separators=(",", ":")).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return json.loads(bytes(state).decode("utf-8"))
