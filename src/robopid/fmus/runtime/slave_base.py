"""The FMI side shared by the plant and controller slaves (no physics here).

:class:`TableSlave` is a pythonfmu ``Fmi2Slave`` that

* checks its Python requirements at instantiation and fails with a message naming what is
  missing (the host sees a failed ``fmi2Instantiate`` and that log line, not a crash);
* reads the robot description (a serialized ChainModel, JSON) from the FMU's resources;
* registers its variables from a :mod:`robopid.fmus.runtime.variables` table, storing each group
  in a per-instance array (nothing is shared between instances);
* implements whole-state get/set and JSON serialization (no pickle);
* answers every bad call with a message naming the variable and value (docs/reliability.md).

How a refusal reaches the host depends on the binary in front of the slave (docs/reliability.md):

* **with the status shim** (:mod:`robopid.fmus.runtime.status_shim`, the default on Linux): a
  call returns the most severe status the slave *logged* during it. A refused parameter, a call
  in the wrong state, an unknown value reference or a refused input logs an error and returns
  normally: the host gets ``fmi2Error``, the instance stays alive (``fmi2Reset``, ``fmi2SetFMUstate``,
  ``fmi2FreeInstance`` work). A step that can be retried logs at discard level and returns
  False: ``fmi2Discard``.
* **with pythonfmu 0.7's binary alone**: ``do_step`` returning False gives ``fmi2Discard`` and
  *any* exception gives ``fmi2Fatal`` (the wrapper logs ``repr(exception)`` and releases its
  references to the instance); ``fmi2Error`` cannot be returned. So a refusal raises
  (``fmi2Fatal``; :func:`fatal_error` keeps the instance alive so that ``fmi2FreeInstance``
  stays safe) and a refused input is logged, not stored, and fails the next ``fmi2DoStep``.

An unexpected exception (a bug) is ``fmi2Fatal`` either way. Every message goes through
:func:`escape_log`: the wrapper hands it to the host's logger as the C *format* string.

Only the standard library and pythonfmu are imported at module level, so that a missing numpy
or numba is reported clearly instead of as an ImportError traceback.
"""

from __future__ import annotations

import functools
import importlib
import json
import math
import os
import sys

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Integer, Real, String

from ...errors import RobopidError, RobotDescriptionError
from .status_shim import shim_loaded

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


class FmuParameterError(RobotDescriptionError):
    """FMU parameter values the FMU cannot run with (each named with its value).

    A ``ValueError``; a :class:`RobotDescriptionError` because the parameters complete the
    robot description (masses, gravity, initial state).
    """


class FmuCallError(RobopidError, RuntimeError):
    """An FMI call the FMU refuses: wrong state, unknown value reference, wrong type."""


#: The FMI 2.0 Co-Simulation states a slave tracks (standard, section 4.2.4), in order.
PHASES = INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE, TERMINATED = (
    "instantiated", "initializationMode", "stepComplete", "terminated")

#: Exceptions that mean "this call is refused" (fmi2Error through the shim), not "a bug".
REFUSALS = (FmuCallError, FmuParameterError, FmuStateError)


#: Largest accepted |value| of a position-like input or state (rad or m).
POSITION_BOUND = 1e6
#: Largest accepted |value| of a velocity-like input or state (rad/s or m/s).
VELOCITY_BOUND = 1e6
#: Largest accepted |value| of a torque input (N.m or N).
TORQUE_BOUND = 1e9

#: Per-joint parameter groups of the plant contract: (group, what is expected, check of a value).
PLANT_PARAMETER_CHECKS = (
    ("mass_factor", "finite and > 0", lambda v: v > 0 and math.isfinite(v)),
    ("viscous_friction", "finite and >= 0", lambda v: v >= 0 and math.isfinite(v)),
    ("coulomb_friction", "finite and >= 0", lambda v: v >= 0 and math.isfinite(v)),
    ("q0", f"finite with |q0| <= {POSITION_BOUND:g}", lambda v: abs(v) <= POSITION_BOUND),
    ("qd0", f"finite with |qd0| <= {VELOCITY_BOUND:g}", lambda v: abs(v) <= VELOCITY_BOUND),
    ("gravity", "finite", math.isfinite),
)

#: Most internal steps (RK4 substeps, engine steps, controller samples) one fmi2DoStep may take;
#: a longer communication step is discarded with a message (retry with a smaller h): 100 s at
#: the default 1 ms substep. Bounds the work of one call (docs/reliability.md).
MAX_SUBSTEPS_PER_STEP = 100_000
#: Wall-clock budget of one fmi2DoStep of the adaptive integrator, s (then: discarded).
STEP_WORK_BUDGET_S = 1.0


def time_tolerance(current_time: float, step_size: float) -> float:
    """Largest accepted |currentCommunicationPoint - the FMU's time|, s: 1e-6 h plus 1e-9 of the
    time (a host's accumulated floating-point time). NaN for a NaN time (then refused)."""
    return 1e-6 * step_size + 1e-9 * (abs(current_time) + 1.0)


#: Instances an exception left (see :func:`fatal_error`): kept alive for the rest of the process.
_FATAL_REFS = []


def escape_log(message: str) -> str:
    """``message`` with ``%`` doubled: pythonfmu passes log messages as C format strings."""
    return str(message).replace("%", "%%")


def fatal_error(slave, function: str, exc: BaseException) -> BaseException:
    """Prepare ``exc`` for leaving ``slave`` through pythonfmu (the host sees ``fmi2Fatal``).

    Logs ``function: exc`` for the host, escapes ``%`` in the exception's text (the wrapper
    logs ``repr(exc)`` as a C format string) and keeps the instance, its log queue and class
    alive: pythonfmu 0.7 releases its references to them both when the exception arrives and
    again in ``fmi2FreeInstance``, which would otherwise free live objects.
    Returns ``exc`` (re-raise it).
    """
    text = str(exc) if str(exc).startswith(function) else f"{function}: {exc}"
    if not getattr(exc, "_robopid_escaped", False):
        try:
            slave.log(f"{getattr(slave, 'instance_name', '?')}: {text}", Fmi2Status.error)
        except Exception:  # pragma: no cover - logging must never mask the error
            pass
        exc.args = (escape_log(text),)
        try:
            exc._robopid_escaped = True
        except AttributeError:  # pragma: no cover - exceptions without a __dict__
            pass
        _FATAL_REFS.append((slave, getattr(slave, "log_queue", None), type(slave)))
    return exc


def refuse_call(slave, function: str, exc: BaseException, result=None):
    """Answer a refused call (an exception of :data:`REFUSALS`): returns ``result`` or raises.

    With the status shim loaded the refusal is logged as an error and ``result`` returned (the
    host gets ``fmi2Error``, the instance lives on); without it ``exc`` leaves through
    :func:`fatal_error` (``fmi2Fatal``).
    """
    if isinstance(exc, REFUSALS) and getattr(slave, "reports_status", False):
        text = str(exc) if str(exc).startswith(function) else f"{function}: {exc}"
        slave.log_error(text)
        return result
    raise fatal_error(slave, function, exc) from None


def fmi_call(function: str, refused=None):
    """Decorator of an FMI entry point: a refusal goes through :func:`refuse_call`.

    ``refused``: callable of the call's arguments giving the value returned with ``fmi2Error``
    (e.g. NaNs for ``get_real``); None returns None. Any other exception is ``fmi2Fatal``.
    """

    def decorate(method):
        @functools.wraps(method)
        def entry(self, *args, **kwargs):
            try:
                return method(self, *args, **kwargs)
            except Exception as exc:
                return refuse_call(self, function, exc, refused(*args) if refused else None)

        return entry

    return decorate


def _nans(vrs, *_):
    return [math.nan] * len(vrs)


def _zeros(vrs, *_):
    return [0] * len(vrs)


def _falses(vrs, *_):
    return [False] * len(vrs)


def _empties(vrs, *_):
    return [""] * len(vrs)


def is_finite(value) -> bool:
    """True for a finite float (``x - x`` is exactly 0.0 only for finite x)."""
    return not (value - value)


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
    "robopid.control.tuning", "robopid.control.computed_torque", "robopid.fmus.runtime.robot_json",
    "robopid.fmus.runtime.variables", "robopid.fmus.runtime.plant", "robopid.fmus.runtime.controller",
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
            message = requirement_message(self.modelName, problems)
            self.log(message, Fmi2Status.fatal)
            raise FmuRequirementError(escape_log(message))
        resources = self.resources or os.path.dirname(os.path.abspath(sys.modules[type(self).__module__].__file__))
        self.robot_description = read_robot_file(resources)
        self.table = self.variable_table(self.robot_description)
        self.values = {}
        for var in self.table:
            if var.causality in ("input", "parameter"):
                store = self.values.setdefault(var.group, [])
                store.append(var.start)
        #: The FMI state: INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE or TERMINATED.
        self.phase = INSTANTIATED
        #: Longest communication step one fmi2DoStep takes, s (MAX_SUBSTEPS_PER_STEP substeps).
        self._max_step_s = math.inf
        #: True when the status shim carries this instance's statuses (fmi2Error possible).
        self.reports_status = shim_loaded(self.resources, self.modelName)
        self.time = 0.0
        self._refused = {}  # value reference -> (name, value) of inputs refused at fmi2SetReal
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

        by_name = {var.name: var for var in self.table}
        self._table_of = {vr: by_name[v.name] for vr, v in self.vars.items()}

    #: Largest accepted |input| (in the inputs' units); larger or non-finite ones are refused.
    input_bound = math.inf

    @property
    def initialized(self) -> bool:
        """True once fmi2ExitInitializationMode succeeded (also after fmi2Terminate)."""
        return self.phase is STEP_COMPLETE or self.phase is TERMINATED

    def group_problems(self, checks) -> list:
        """'parameter group[i] = value; expected ...' for every value failing its check in
        ``checks`` ((group, expected, ok) tuples, e.g. :data:`PLANT_PARAMETER_CHECKS`)."""
        return [f"parameter {group}[{i + 1}] = {value!r}; expected {expected}"
                for group, expected, ok in checks for i, value in enumerate(self.values[group]) if not ok(value)]

    def require_phase(self, function: str, *allowed) -> None:
        """Raise FmuCallError (a refusal) unless the FMI state is one of ``allowed``."""
        if self.phase not in allowed:
            raise FmuCallError(f"{function} in state {self.phase} (allowed in: {', '.join(allowed)}); "
                               f"call order: fmi2SetupExperiment, fmi2EnterInitializationMode, "
                               f"fmi2ExitInitializationMode, fmi2DoStep ..., fmi2Terminate")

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

        slave = self
        fixed = var.variability == "fixed"
        name = var.name

        def setter(value):
            if fixed and slave.initialized:
                raise FmuCallError(f"{name} is a fixed parameter: it can be set only before "
                                   f"fmi2ExitInitializationMode (tried {value!r} at t = {slave.time!r} s)")
            store[i] = cast(value)
            notify(group)

        return getter, setter

    def refuse_input(self, vr: int, value) -> None:
        """Refuse a non-finite or absurd input: keep the old value, log, fail the next doStep."""
        var = self._table_of[vr]
        self._refused[vr] = (var.name, value)
        self.log_error(f"fmi2SetReal at t = {self.time!r} s: input {var.name} = {value!r} refused "
                       f"(expected a finite value with |{var.name}| <= {self.input_bound:g}); "
                       f"the previous value {float(self.values[var.group][var.index])!r} is kept and "
                       f"fmi2DoStep returns fmi2Discard until a valid value is set")

    def accept_inputs(self, vrs) -> None:
        """Forget refusals of inputs in ``vrs`` that were set to valid values since."""
        for vr in vrs:
            self._refused.pop(vr, None)

    def step_refusal(self, current_time, step_size):
        """Why a doStep from ``current_time`` over ``step_size`` cannot run: (status, message),
        or None if it can. Status error: the call itself is wrong (wrong state, bad h);
        discard: the step can be retried once the refused inputs are replaced."""
        if self.phase is TERMINATED:
            return Fmi2Status.error, f"doStep at t = {current_time!r} s after fmi2Terminate"
        if not self.initialized:
            return Fmi2Status.error, f"doStep at t = {current_time!r} s before fmi2ExitInitializationMode"
        if not (step_size >= 0.0 and step_size - step_size == 0.0):
            return (Fmi2Status.error, f"doStep from t = {current_time!r} s: step size h = {step_size!r} s; "
                                      f"expected a finite h >= 0")
        if not (abs(current_time - self.time) <= time_tolerance(current_time, step_size)):
            return (Fmi2Status.error, f"doStep from t = {current_time!r} s, but this FMU is at t = {self.time!r} s "
                                      f"(FMI 2.0: currentCommunicationPoint continues from the previous step, or "
                                      f"from the start time or a restored state)")
        if step_size > self._max_step_s:
            return (Fmi2Status.discard, f"doStep from t = {current_time!r} s over h = {step_size!r} s: more than "
                                        f"{MAX_SUBSTEPS_PER_STEP} internal steps in one call; retry with h <= "
                                        f"{self._max_step_s:g} s")
        if self._refused:
            names = ", ".join(f"{name} = {value!r}" for name, value in self._refused.values())
            return (Fmi2Status.discard, f"doStep from t = {current_time!r} s: refused input(s) {names} not "
                                        f"replaced by a valid value (finite, |value| <= {self.input_bound:g})")
        return None

    def refuse_step(self, current_time, step_size) -> bool:
        """Log why this doStep cannot run (see :meth:`step_refusal`) and return False."""
        status, message = self.step_refusal(current_time, step_size) or (
            Fmi2Status.error, f"doStep from t = {current_time!r} s: step size h = {step_size!r} s; "
                              f"expected a finite h >= 0")
        self.log(f"{self.instance_name}: {message}", status)
        return False

    def _variables(self, vrs, kind, function):
        """The table entries of ``vrs``, checked to exist and be of ``kind`` (else FmuCallError)."""
        table = self._table_of
        out = []
        for vr in vrs:
            var = table.get(vr)
            if var is None:
                raise FmuCallError(f"{function}: unknown value reference {vr!r} (this FMU has "
                                   f"value references 0..{len(table) - 1})")
            if var.type != kind:
                raise FmuCallError(f"{function}: {var.name} (value reference {vr}) is a {var.type} "
                                   f"variable, not {kind}")
            out.append(var)
        return out

    def _set_checked(self, vrs, values, kind, function):
        self.require_phase(function, INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE)
        vrs, values = list(vrs), list(values)
        for var in self._variables(vrs, kind, function):
            if var.causality not in ("input", "parameter"):
                raise FmuCallError(f"{function}: {var.name} is {'an' if var.causality[0] in 'aeiou' else 'a'} "
                                   f"{var.causality} and cannot be set")
        for vr, value in zip(vrs, values):
            var = self._table_of[vr]
            if var.causality == "input" and kind == "Real" and not (-self.input_bound <= value <= self.input_bound):
                self.refuse_input(vr, value)
            else:
                self.vars[vr].setter(value)
                self._refused.pop(vr, None)

    # -- generic fmi2Get/Set (the slaves' fast paths fall back to these) ---------------------------
    @fmi_call("fmi2GetReal", refused=_nans)
    def get_real(self, vrs):
        self._variables(vrs, "Real", "fmi2GetReal")
        return [float(self.vars[vr].getter()) for vr in vrs]

    @fmi_call("fmi2GetInteger", refused=_zeros)
    def get_integer(self, vrs):
        self._variables(vrs, "Integer", "fmi2GetInteger")
        return [int(self.vars[vr].getter()) for vr in vrs]

    @fmi_call("fmi2GetBoolean", refused=_falses)
    def get_boolean(self, vrs):
        self._variables(vrs, "Boolean", "fmi2GetBoolean")
        return [bool(self.vars[vr].getter()) for vr in vrs]

    @fmi_call("fmi2GetString", refused=_empties)
    def get_string(self, vrs):
        self._variables(vrs, "String", "fmi2GetString")
        return [str(self.vars[vr].getter()) for vr in vrs]

    @fmi_call("fmi2SetReal")
    def set_real(self, vrs, values):
        self._set_checked(vrs, values, "Real", "fmi2SetReal")

    @fmi_call("fmi2SetInteger")
    def set_integer(self, vrs, values):
        self._set_checked(vrs, values, "Integer", "fmi2SetInteger")

    @fmi_call("fmi2SetBoolean")
    def set_boolean(self, vrs, values):
        self._set_checked(vrs, values, "Boolean", "fmi2SetBoolean")

    @fmi_call("fmi2SetString")
    def set_string(self, vrs, values):
        self._set_checked(vrs, values, "String", "fmi2SetString")

    @fmi_call("fmi2SetupExperiment")
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.require_phase("fmi2SetupExperiment", INSTANTIATED)
        self.time = float(start_time)
        if not getattr(self, "_said_python", False):
            # Informational (shown with logging on): which interpreter runs this FMU. Not logged
            # in __init__: pythonfmu 0.7 delivers messages queued there only when the instance is
            # freed, after its logger is gone (a crash in fmi2FreeInstance).
            import numpy

            self._said_python = True
            self.log(f"{self.instance_name}: {self.modelName} runs in Python {sys.version.split()[0]} "
                     f"({sys.executable}), numpy {numpy.__version__} from {os.path.dirname(numpy.__file__)}")

    @fmi_call("fmi2EnterInitializationMode")
    def enter_initialization_mode(self):
        self.require_phase("fmi2EnterInitializationMode", INSTANTIATED)
        self.phase = INITIALIZATION_MODE

    @fmi_call("fmi2Terminate")
    def terminate(self):
        self.require_phase("fmi2Terminate", STEP_COMPLETE)
        self.phase = TERMINATED

    def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
        """Queue ``msg`` for the host's logger, ``%`` escaped (it is used as a C format string)."""
        super().log(escape_log(msg), status, category)

    def value(self, group: str):
        """Scalar parameter value of ``group``."""
        return self.values[group][0]

    def log_error(self, message: str) -> None:
        """Log an error for the host (``%`` escaped by :meth:`log`); with the status shim the
        current call returns ``fmi2Error``."""
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)

    def log_discard(self, message: str) -> None:
        """Log why a step is discarded (retry possible): ``fmi2Discard``, also with the shim."""
        self.log(f"{self.instance_name}: {message}", Fmi2Status.discard)

    # -- FMU state -------------------------------------------------------------------------------
    @fmi_call("fmi2GetFMUstate")
    def _get_fmu_state(self):
        return {
            "format": STATE_FORMAT,
            "model": self.modelName,
            "robot": self.robot_description.get("name"),
            "values": {group: list(store) for group, store in self.values.items()},
            "initialized": self.initialized,
            "phase": self.phase,
            "time": self.time,
            "internal": self.internal_state(),
        }

    @fmi_call("fmi2SetFMUstate")
    def _set_fmu_state(self, state):
        if isinstance(state, dict) and "unreadable" in state:
            raise FmuStateError(f"{self.instance_name}: serialized FMU state not readable: {state['unreadable']}")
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
        phase = state.get("phase", STEP_COMPLETE if state["initialized"] else INSTANTIATED)
        if phase not in PHASES:
            raise FmuStateError(f"{self.instance_name}: FMU state with phase {phase!r}; expected one of "
                                f"{', '.join(PHASES)}")
        self.phase = PHASES[PHASES.index(phase)]  # the module's own string objects (compared with 'is')
        self.time = float(state["time"])
        self._refused.clear()
        self.restore_internal_state(state["internal"])

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return json.dumps(state, allow_nan=True, separators=(",", ":")).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        # a static method has no instance to keep alive (fatal_error): never raise here, let
        # fmi2SetFMUstate refuse the result instead
        try:
            return json.loads(bytes(state).decode("utf-8"))
        except Exception as exc:
            return {"unreadable": f"{type(exc).__name__}: {exc}"}


class ArrayIOSlave(TableSlave):
    """A TableSlave whose per-step Real inputs and outputs live in arrays (the fast path).

    fmi2SetReal of inputs writes straight into ``_fast_inputs`` (index ``_input_slot[vr]``),
    refusing values outside ±``input_bound`` (see :meth:`refuse_input`); fmi2GetReal of outputs
    reads ``_fast_outputs`` (a list, index ``_output_slot[vr]``), refreshed by ``_refresh()``
    once per change. A call that touches any other variable takes the generic path.
    Subclasses set ``_input_slot``, ``_output_slot`` and provide the two properties and
    ``_refresh``.
    """

    _input_slot: dict = {}
    _output_slot: dict = {}

    def set_real(self, vrs, values):
        if self.phase is TERMINATED:
            return TableSlave.set_real(self, vrs, values)  # refused there, with the message
        slot = self._input_slot
        inputs = self._fast_inputs
        hi = self.input_bound
        lo = -hi
        try:
            for vr, value in zip(vrs, values):
                k = slot[vr]
                if lo <= value <= hi:
                    inputs[k] = value
                else:
                    self.refuse_input(vr, value)
            if self._refused:  # a valid value replaces an earlier refused one
                for vr, value in zip(vrs, values):
                    if lo <= value <= hi:
                        self._refused.pop(vr, None)
        except KeyError:  # not only inputs: the generic way (setters, type checks) for all of them
            super().set_real(vrs, values)
        except Exception as exc:  # pragma: no cover - pythonfmu passes floats
            refuse_call(self, "fmi2SetReal", exc)
        self._stale = True

    def get_real(self, vrs):
        slot = self._output_slot
        try:
            ks = [slot[vr] for vr in vrs]
        except KeyError:
            return super().get_real(vrs)
        if self._stale:
            try:
                self._refresh()
            except Exception as exc:
                return refuse_call(self, "fmi2GetReal", exc, _nans(vrs))
        out = self._fast_outputs
        return [out[k] for k in ks]
