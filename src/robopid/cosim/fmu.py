"""Thin wrapper around one FMI 2.0 Co-Simulation FMU file and its running instances.

:func:`load_fmu` reads and checks the file once (modelDescription, FMI version, Co-Simulation
support, binary for this platform, archive member names) and extracts it once per file into a
private temporary directory; :class:`FmuInstance` wraps one ``fmpy.fmi2.FMU2Slave`` with its own
log-message buffer.  Nothing here knows what the FMU models.
"""

from __future__ import annotations

import atexit
import collections
import ctypes
import itertools
import os
import shutil
import tempfile
import threading
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping
from xml.etree import ElementTree

import fmpy
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from robopid.cosim.errors import FmuFileError

from ..untrusted import check_archive

_STATUS_LABELS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
LOG_BUFFER_SIZE = 200
"""Number of most recent FMU log messages kept per instance."""


@dataclass(frozen=True)
class Variable:
    """One scalar variable of an FMU as declared in its modelDescription.

    ``unit`` is the ``unit`` attribute, else the unit of the ``declaredType``, else None.
    """

    name: str
    value_reference: int
    type: str  # "Real", "Integer", "Boolean", "String", "Enumeration"
    causality: str  # "parameter", "calculatedParameter", "input", "output", "local", "independent"
    variability: str  # "constant", "fixed", "tunable", "discrete", "continuous"
    unit: str | None
    description: str | None
    start: str | None
    initial: str | None = None  # "exact", "approx", "calculated" (FMI 2.0 default filled in) or None
    min: float | None = None  # declared ``min`` (or the declaredType's), Real/Integer only
    max: float | None = None  # declared ``max`` (or the declaredType's), Real/Integer only

    @property
    def settable_before_initialization(self) -> bool:
        """True if a start value may be set after instantiation (see `robopid.cosim.checks`)."""
        from robopid.cosim.checks import settable_problem

        return settable_problem(self) is None


@dataclass(frozen=True)
class FmuDescription:
    """What the master needs to know about one FMU file (immutable, shared by its instances).

    Attributes
    ----------
    path : Path
        The FMU file.
    model_identifier, guid, model_name : str
    generation_tool : str or None
        ``generationTool`` of the modelDescription (e.g. ``"PythonFMU 0.7.0"``).
    variables : mapping of str to Variable
        By variable name.
    output_dependencies : mapping of str to tuple of str
        For every output, the inputs it depends on *directly* (ModelStructure/Outputs
        ``dependencies``; an output without that attribute depends on every input, as FMI 2.0 says).
    unzip_dir : Path
        Where the file was extracted (shared by all instances; removed at interpreter exit).
    """

    path: Path
    model_identifier: str
    guid: str
    model_name: str
    generation_tool: str | None
    variables: Mapping[str, Variable]
    output_dependencies: Mapping[str, tuple[str, ...]]
    unzip_dir: Path = field(repr=False)

    def feedthrough_inputs(self, output: str) -> tuple[str, ...]:
        """Inputs on which ``output`` depends directly (empty: no direct feedthrough)."""
        return self.output_dependencies.get(output, ())


_cache: dict[tuple[str, int, int], FmuDescription] = {}
_cache_lock = threading.Lock()
_unzip_dirs: list[Path] = []


@atexit.register
def _remove_unzip_dirs() -> None:
    for directory in _unzip_dirs:
        shutil.rmtree(directory, ignore_errors=True)


def load_fmu(path: str | os.PathLike) -> FmuDescription:
    """Read, check and extract an FMI 2.0 Co-Simulation FMU (once per file content).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.fmu`` file.

    Returns
    -------
    FmuDescription
        Cached by (resolved path, size, modification time): a second call for the same file
        returns the same object without extracting again.

    Raises
    ------
    FmuFileError
        Missing or corrupt file, unsafe archive member, FMI version other than 2.0, no
        Co-Simulation interface (Model-Exchange only), or no binary for this platform.
    """
    path = Path(path)
    try:
        stat = path.resolve().stat()
    except OSError:
        raise FmuFileError(f"{path}: no such FMU file") from None
    if not path.is_file():
        raise FmuFileError(f"{path}: not a file (expected an .fmu ZIP archive)")
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    with _cache_lock:
        cached = _cache.get(key)
        if cached is not None:
            return cached
        description = _load_uncached(path)
        _cache[key] = description
        return description


def check_fmu(path: str | os.PathLike, require_binary: bool = True):
    """Check an FMU file without extracting it; return fmpy's ``ModelDescription``.

    The same checks as `load_fmu` (file exists and is a sound ZIP archive, safe member names,
    a well-formed ``modelDescription.xml`` of FMI 2.0 with a Co-Simulation interface, a binary
    for this platform), for callers that only need the variables (scenario validation).

    Raises
    ------
    FmuFileError
        One line naming the file and what is wrong.
    """
    path = Path(path)
    if not path.exists():
        raise FmuFileError(f"{path}: no such FMU file")
    if not path.is_file():
        raise FmuFileError(f"{path}: not a file (expected an .fmu ZIP archive)")
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            # names, symlinks, sizes and ratios before anything is decompressed (robopid.untrusted)
            check_archive(path, archive, FmuFileError, what="FMU")
            corrupt = archive.testzip()
    except FmuFileError:
        raise
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:  # ValueError/EOFError: truncated members
        raise FmuFileError(f"{path}: not a valid FMU (corrupt or not a ZIP archive: {exc})") from None
    if corrupt is not None:
        raise FmuFileError(f"{path}: corrupt archive member {corrupt!r}")
    if "modelDescription.xml" not in names:
        raise FmuFileError(f"{path}: no modelDescription.xml in the archive")
    try:  # the version first: FMI 1.0/3.0 descriptions are not 2.0 documents to validate
        with zipfile.ZipFile(path) as archive:
            root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    except ElementTree.ParseError as exc:
        raise FmuFileError(f"{path}: modelDescription.xml is not well-formed XML: {exc}") from None
    version = root.get("fmiVersion")
    if version != "2.0":
        raise FmuFileError(f"{path}: FMI version {version}, expected 2.0 (FMI 2.0 Co-Simulation)")
    if root.find("CoSimulation") is None:
        what = "Model Exchange only" if root.find("ModelExchange") is not None else "no interface element"
        raise FmuFileError(f"{path}: no Co-Simulation interface ({what}); the master needs FMI 2.0 CS")
    try:
        md = read_model_description(str(path), validate=True)
    except Exception as exc:  # fmpy raises bare Exception / ValidationError / lxml errors
        detail = " ".join(str(exc).split())
        raise FmuFileError(f"{path}: invalid modelDescription.xml: {detail}") from None
    if md.fmiVersion != "2.0":
        raise FmuFileError(f"{path}: FMI version {md.fmiVersion}, expected 2.0")
    if md.coSimulation is None:
        raise FmuFileError(
            f"{path}: no Co-Simulation interface (Model Exchange only); the master needs FMI 2.0 CS"
        )
    identifier = md.coSimulation.modelIdentifier
    binary = f"binaries/{fmpy.platform}/{identifier}{fmpy.sharedLibraryExtension}"
    if require_binary and binary not in names:
        platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise FmuFileError(
            f"{path}: no binary for this platform ({binary} missing; has: {', '.join(platforms) or 'none'})"
        )
    return md


def _declared(sv, attribute: str):
    """``sv.<attribute>``, else that of its declaredType, else None."""
    value = getattr(sv, attribute, None)
    if value is None and sv.declaredType is not None:
        value = getattr(sv.declaredType, attribute, None)
    return value


def _bound(sv, attribute: str) -> float | None:
    value = _declared(sv, attribute) if sv.type in ("Real", "Integer") else None
    try:
        return None if value is None else float(value)
    except (TypeError, ValueError):
        return None


def variables_of(model_description) -> dict[str, Variable]:
    """{name: Variable} of an fmpy ``ModelDescription``, in declaration order.

    The one table of an FMU's variables for the master and for callers that only read the
    modelDescription (`check_fmu`: scenario validation); FMI 2.0 defaults of ``causality``,
    ``variability`` and ``initial`` filled in.
    """
    variables: dict[str, Variable] = {}
    for sv in model_description.modelVariables:
        causality = sv.causality or "local"
        variability = sv.variability or "continuous"
        variables[sv.name] = Variable(
            name=sv.name,
            value_reference=int(sv.valueReference),
            type=sv.type,
            causality=causality,
            variability=variability,
            unit=_declared(sv, "unit") or None,
            description=sv.description,
            start=sv.start,
            initial=sv.initial or _default_initial(causality, variability),
            min=_bound(sv, "min"),
            max=_bound(sv, "max"),
        )
    return variables


def _load_uncached(path: Path) -> FmuDescription:
    md = check_fmu(path)
    identifier = md.coSimulation.modelIdentifier

    variables = variables_of(md)
    inputs = tuple(v.name for v in variables.values() if v.causality == "input")
    dependencies: dict[str, tuple[str, ...]] = {}
    for unknown in md.outputs:
        if unknown.dependencies is None:  # FMI 2.0: absent attribute = depends on all knowns
            dependencies[unknown.variable.name] = inputs
        else:
            dependencies[unknown.variable.name] = tuple(
                d.name for d in unknown.dependencies if d.causality == "input"
            )
    for v in variables.values():  # an output missing from ModelStructure: assume the worst
        if v.causality == "output" and v.name not in dependencies:
            dependencies[v.name] = inputs

    unzip_dir = Path(tempfile.mkdtemp(prefix=f"robopid_{identifier}_"))
    _unzip_dirs.append(unzip_dir)
    try:
        extract(str(path), unzipdir=str(unzip_dir))
    except Exception as exc:
        raise FmuFileError(f"{path}: extraction failed: {exc}") from None
    return FmuDescription(
        path=path,
        model_identifier=identifier,
        guid=md.guid,
        model_name=md.modelName,
        generation_tool=md.generationTool,
        variables=variables,
        output_dependencies=dependencies,
        unzip_dir=unzip_dir,
    )


# fmpy's native logger proxy (it formats the variadic C message) keeps ONE Python logger for the
# whole process: registering a second callbacks struct redirects every FMU's messages to the last
# one.  So all instances share one logger that dispatches on componentEnvironment (an id).
_log_ids = itertools.count(1)
_log_targets: dict[int, collections.deque] = {}


def _format_log(status, category, message) -> str:
    label = _STATUS_LABELS[status] if 0 <= status < len(_STATUS_LABELS) else str(status)
    text = message.decode("utf-8", "replace") if message else ""
    cat = category.decode("utf-8", "replace") if category else ""
    return f"[{label}] {cat}: {text}" if cat else f"[{label}] {text}"


def _dispatch_log(env, instance_name, status, category, message) -> None:
    target = _log_targets.get(env or 0)
    if target is not None:
        target.append(_format_log(status, category, message))
    else:  # an FMU not created by this module (fmpy's own default callbacks were redirected)
        fmpy.fmi1.printLogMessage(env, instance_name, status, category, message)


_shared_logger = fmi2CallbackLoggerTYPE(_dispatch_log)
_allocate = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
_free = fmi2CallbackFreeMemoryTYPE(fmpy.free)


def _make_callbacks(log_id: int) -> fmi2CallbackFunctions:
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = _shared_logger
    callbacks.allocateMemory = _allocate
    callbacks.freeMemory = _free
    callbacks.componentEnvironment = log_id
    try:
        from fmpy.logging import addLoggerProxy  # formats the variadic message in C

        addLoggerProxy(ctypes.byref(callbacks))
    except (ImportError, OSError, AttributeError):  # pragma: no cover - platform without the proxy
        pass
    return callbacks


def _default_initial(causality: str, variability: str) -> str | None:
    """FMI 2.0 default of ``initial`` (specification, table in section 2.2.7)."""
    if causality in ("input", "independent"):
        return None
    if causality == "parameter" or variability == "constant":
        return "exact"
    return "calculated"


def _release_pythonfmu_state(library) -> None:
    """Work around pythonfmu 0.7's exit-time heap corruption (double release of its PyState).

    pythonfmu's binary keeps a static ``std::shared_ptr<PyState>`` and a library destructor
    that assigns ``nullptr`` to it (exported as ``finalizePythonInterpreter``).  At process exit
    the static is destroyed first, then the destructor releases the already freed control block
    again — "corrupted double-linked list" aborts at exit (seen with valgrind: invalid read in
    ``finalizePythonInterpreter`` from ``_dl_fini``).  Calling that function while the process is
    alive empties the static in an orderly way (instances still alive keep their own reference;
    the next instantiation makes a new one), so the exit-time destructor has nothing to release.
    """
    try:
        release = library.finalizePythonInterpreter
    except AttributeError:  # not a pythonfmu FMU
        return
    release.argtypes = []
    release.restype = None
    release()


class FmiCallFailed(Exception):
    """Internal: an FMI function returned discard/error/fatal (converted to CosimError by the master)."""

    def __init__(self, function: str, status: int):
        super().__init__(function, status)
        self.function = function
        self.status = status


class FmuInstance:
    """One instantiated FMU (``fmpy.fmi2.FMU2Slave``) with its own log buffer.

    The raw ctypes entry points (``get_real``, ``set_real``, ``do_step``, ...) are exposed for the
    master's inner loop; they take the C component pointer ``self.handle`` first and return the FMI
    status, which the caller must check (``> 1`` is a failure).
    """

    def __init__(self, description: FmuDescription, instance_name: str, logging_on: bool = True):
        self.description = description
        self.name = instance_name
        self.log_messages: collections.deque[str] = collections.deque(maxlen=LOG_BUFFER_SIZE)
        self.logging_on = bool(logging_on)
        self.failed = False  # returned fmi2Error or fmi2Fatal: no fmi2Terminate any more
        self.fatal = False  # returned fmi2Fatal: no FMI call at all any more (FMI 2.0, 2.1.3)
        self._log_id = next(_log_ids)
        _log_targets[self._log_id] = self.log_messages
        self._callbacks = _make_callbacks(self._log_id)
        try:
            self.slave = FMU2Slave(
                guid=description.guid,
                unzipDirectory=str(description.unzip_dir),
                modelIdentifier=description.model_identifier,
                instanceName=instance_name,
            )
        except Exception as exc:
            _log_targets.pop(self._log_id, None)
            raise FmuFileError(f"{description.path}: cannot load the FMU's binary: {exc}") from None
        self._instantiated = False
        try:
            self.slave.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        except Exception:
            self.slave.freeLibrary()
            _log_targets.pop(self._log_id, None)
            raise FmiCallFailed("fmi2Instantiate", 3) from None
        self._instantiated = True
        #: fmi2ExitInitializationMode succeeded (fmi2Terminate is allowed only after it).
        self.initialized = False
        self.handle = self.slave.component
        fast = self.slave._functions  # fmpy's ctypes functions (argtypes set), called directly
        self.get_real = fast["fmi2GetReal"]
        self.set_real = fast["fmi2SetReal"]
        self.get_integer = fast["fmi2GetInteger"]
        self.set_integer = fast["fmi2SetInteger"]
        self.get_boolean = fast["fmi2GetBoolean"]
        self.set_boolean = fast["fmi2SetBoolean"]
        self.do_step = fast["fmi2DoStep"]

    def call(self, function: str, *args):
        """Call an fmpy ``FMU2Slave`` method; raise FmiCallFailed(function, status) on failure."""
        try:
            return getattr(self.slave, function)(*args)
        except fmpy.fmi1.FMICallException as exc:
            self.note_failure(exc.status)
            raise FmiCallFailed(exc.function, exc.status) from None

    def exit_initialization_mode(self) -> None:
        """fmi2ExitInitializationMode (raises FmiCallFailed); afterwards :meth:`close` terminates."""
        self.call("exitInitializationMode")
        self.initialized = True

    def note_failure(self, status: int) -> None:
        """Remember an FMI status > warning: error/fatal restrict what may still be called."""
        self.failed = self.failed or status >= 3
        self.fatal = self.fatal or status >= 4

    def set_values(self, values: Mapping[str, object]) -> None:
        """Set start values / parameters by name (Real, Integer, Enumeration, Boolean, String)."""
        groups: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            var = self.description.variables[name]
            vrs, vals = groups.setdefault(var.type, ([], []))
            vrs.append(var.value_reference)
            vals.append(value)
        for type_name, (vrs, vals) in groups.items():
            if type_name == "Real":
                self.call("setReal", vrs, [float(v) for v in vals])
            elif type_name in ("Integer", "Enumeration"):
                self.call("setInteger", vrs, [int(v) for v in vals])
            elif type_name == "Boolean":
                self.call("setBoolean", vrs, [bool(v) for v in vals])
            else:
                self.call("setString", vrs, [str(v) for v in vals])

    def terminate(self) -> bool:
        """fmi2Terminate if initialized and not failed (FMI 2.0 allows it only then); never raises.

        Returns True if the instance is still usable afterwards (it may be reset), False after a
        failed call (the instance is then marked failed).
        """
        if not self._instantiated or self.fatal or self.failed:
            return False
        if not self.initialized:
            return True
        self.initialized = False
        try:
            self.slave.terminate()
        except fmpy.fmi1.FMICallException as exc:
            self.note_failure(max(int(exc.status), 3))
            return False
        except Exception:  # noqa: BLE001 - cleanup must go on; the FMU's log has the cause
            self.failed = True
            return False
        return True

    def reset(self) -> bool:
        """fmi2Reset: back to the state right after instantiation, ready for setupExperiment.

        Returns False (and changes nothing else) when the instance cannot be reset: it failed or
        was fatal, is closed, or the FMU refused (then marked failed or fatal); the caller must
        then :meth:`close` it. The log buffer is emptied on success.
        """
        if not self._instantiated or self.fatal or self.failed:
            return False
        try:
            self.slave.reset()
        except fmpy.fmi1.FMICallException as exc:
            self.note_failure(max(int(exc.status), 3))
            return False
        except Exception:  # noqa: BLE001 - a binary without fmi2Reset, a ctypes error
            self.failed = True
            return False
        self.initialized = False
        self.log_messages.clear()
        return True

    def close(self, abandon: bool = False) -> None:
        """Terminate (if initialized and not failed) and free the instance (library stays
        loaded); never raises. An instance still in initialization mode (another component
        failed first) is freed without fmi2Terminate, which FMI 2.0 allows only after
        initialization.

        With ``abandon`` (or after fmi2Fatal) nothing is called: FMI 2.0 forbids every further
        call after fmi2Fatal, for all instances of that FMU (and pythonfmu 0.7 would release its
        Python objects a second time in fmi2FreeInstance).  The instance is leaked.
        """
        if not self._instantiated:
            return
        if abandon or self.fatal:
            self._instantiated = False
            _log_targets.pop(self._log_id, None)
            return
        self.terminate()
        self._instantiated = False
        try:
            # fmi2FreeInstance only: the shared library stays loaded for the process (dlopen is
            # reference-counted, so a later instance reuses it); unloading a library that embeds
            # an interpreter (pythonfmu) while Python objects it created are alive is not safe.
            self.slave.fmi2FreeInstance(self.slave.component)
        except Exception:  # noqa: BLE001
            pass
        _release_pythonfmu_state(self.slave.dll)
        _log_targets.pop(self._log_id, None)



class InstanceCache:
    """FMU instances kept across runs: one :class:`FmuInstance` per (component name, FMU file).

    ``simulate(..., instances=cache)`` takes an instance with :meth:`acquire` (a kept one after
    fmi2Reset, else a new one) and hands them all back with :meth:`release` when the run ends: a
    healthy instance is terminated and kept; one that failed (fmi2Error), was fatal, or whose
    fmi2Terminate / fmi2Reset failed is freed (or abandoned, as :meth:`FmuInstance.close`) and
    the next run instantiates a new one.  :meth:`close` (or leaving a ``with`` block) frees all.

    An instance is kept for its :class:`FmuDescription` (a rebuilt FMU file is a new description:
    the old instance is freed) and its ``logging_on``.  ``instantiated`` and ``reused`` count the
    instances made and the resets done.  Thread-safe; an instance is never handed out twice.
    """

    def __init__(self) -> None:
        self._idle: dict[tuple[str, str], FmuInstance] = {}
        self._lock = threading.Lock()
        self.instantiated = 0
        self.reused = 0

    @staticmethod
    def _key(description: FmuDescription, instance_name: str) -> tuple[str, str]:
        return instance_name, str(Path(description.path).resolve())

    def __len__(self) -> int:
        """Number of instances kept (idle)."""
        return len(self._idle)

    def acquire(self, description: FmuDescription, instance_name: str, logging_on: bool = True) -> FmuInstance:
        """A kept instance of ``description`` named ``instance_name`` after a successful
        fmi2Reset, else a new instance (raises as :class:`FmuInstance` does)."""
        with self._lock:
            kept = self._idle.pop(self._key(description, instance_name), None)
        if kept is not None:
            if kept.description is description and kept.logging_on == bool(logging_on) and kept.reset():
                self.reused += 1
                return kept
            kept.close()  # closes without any FMI call if it turned fatal
        instance = FmuInstance(description, instance_name, logging_on)
        self.instantiated += 1
        return instance

    def release(self, instances) -> None:
        """Take back the instances of a finished run (never raises).

        Every instance of an FMU of which one instance returned fmi2Fatal, also a kept one, is
        abandoned without an FMI call (FMI 2.0).
        """
        abandon = {id(i.description) for i in instances if i.fatal}
        leftovers = []
        if abandon:
            with self._lock:
                for key in [k for k, i in self._idle.items() if id(i.description) in abandon]:
                    leftovers.append(self._idle.pop(key))
        for instance in instances:
            if id(instance.description) in abandon or not instance.terminate():
                leftovers.append(instance)
                continue
            with self._lock:
                key = self._key(instance.description, instance.name)
                if key in self._idle:
                    leftovers.append(instance)
                else:
                    self._idle[key] = instance
        for instance in leftovers:
            instance.close(abandon=id(instance.description) in abandon)

    def close(self) -> None:
        """Free every kept instance (terminated already; the FMU libraries stay loaded)."""
        with self._lock:
            idle, self._idle = list(self._idle.values()), {}
        for instance in idle:
            instance.close()

    def __enter__(self) -> "InstanceCache":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["Variable", "FmuDescription", "FmuInstance", "InstanceCache", "load_fmu", "check_fmu", "variables_of",
           "FmiCallFailed", "LOG_BUFFER_SIZE"]
