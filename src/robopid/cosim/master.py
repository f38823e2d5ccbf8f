"""The co-simulation execution: components, experiment, system, :func:`simulate`.

The parts follow libcosim's split: the *algorithm* (:mod:`robopid.cosim.algorithm`: ordering,
data transfer, stepping), *stimuli* sampled before the run (:mod:`robopid.cosim.stimuli`), and
*observers* (recording into preallocated arrays, :mod:`robopid.cosim.recorders`, plus callbacks
named after events).  :func:`simulate` composes them and guarantees every FMU is terminated and
freed (``try/finally``), also when a run fails.
"""

from __future__ import annotations

import ctypes
import math
import os
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping, Protocol, Sequence

import numpy as np

from robopid import interrupts
from robopid.cosim.algorithm import (
    CouplingScheme,
    FixedStepAlgorithm,
    feedthrough_order,
)
from robopid.cosim.checks import value_problems
from robopid.cosim.connections import (
    SUPPORTED_TYPES,
    Connection,
    check_connections,
    split_name,
)
from robopid.cosim.errors import (
    CosimError,
    ExperimentError,
    FmuFileError,
    SystemCheckError,
)
from robopid.cosim.fmu import FmiCallFailed, FmuDescription, FmuInstance, InstanceCache, load_fmu
from robopid.cosim.recorders import Recorder, Results
from robopid.cosim.stimuli import Signal

_GET_FUNCTION = {"Real": "get_real", "Integer": "get_integer", "Enumeration": "get_integer", "Boolean": "get_boolean"}


#: Share of the machine's memory one run may allocate before its first step (see run_memory_limit).
MEMORY_SHARE = 0.5


def run_memory_limit() -> int:
    """Bytes one run may allocate up front: $ROBOPID_MAX_MEMORY_MB, else MEMORY_SHARE of the
    machine's physical memory (8 GiB where that cannot be read)."""
    text = os.environ.get("ROBOPID_MAX_MEMORY_MB")
    if text:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not (value > 0 and math.isfinite(value)):
            raise ExperimentError(f"environment variable ROBOPID_MAX_MEMORY_MB = {text!r}; expected a number of MiB > 0")
        return int(value * 2**20)
    try:
        return int(MEMORY_SHARE * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8 * 2**30


def estimate_run_memory(n_steps: int, n_recorded: int, record_every: int = 1, n_stimuli: int = 0) -> int:
    """Bytes a run allocates before its first step: the time grid and each stimulus sampled on
    it (N + 1 float64 each), the recorded rows (N / every + 1, each ``n_recorded`` values plus
    time and step index)."""
    grid = (n_steps + 1) * 8 * (1 + n_stimuli)
    rows = n_steps // record_every + 2
    return grid + rows * 8 * (n_recorded + 2)


def check_run_memory(n_steps: int, n_recorded: int, record_every: int = 1, n_stimuli: int = 0,
                     limit_bytes: int | None = None) -> None:
    """Raise ExperimentError, saying what to change, when a run would allocate more than the limit."""
    need = estimate_run_memory(n_steps, n_recorded, record_every, n_stimuli)
    limit = run_memory_limit() if limit_bytes is None else int(limit_bytes)
    if need > limit:
        raise ExperimentError(
            f"this run would allocate about {need / 2**30:.3g} GiB before its first step ({n_steps} steps, "
            f"{n_recorded} recorded variables every {record_every} step(s), {n_stimuli} stimuli), more than the "
            f"limit of {limit / 2**30:.3g} GiB: shorten the run, raise the step size, record fewer variables or "
            f"record every more steps, or raise the limit (ROBOPID_MAX_MEMORY_MB, robopid run --max-memory-mb)")


@dataclass(frozen=True)
class Component:
    """One FMU instance in a system.

    Parameters
    ----------
    name : str
        Instance name (no dots), used in connections and result columns ``name.variable``.
    fmu_path : str or os.PathLike
        FMI 2.0 Co-Simulation FMU file.
    parameters : mapping of str to value
        Values of variables with causality ``parameter``.
    start_values : mapping of str to value
        Start values of other variables (inputs, states with ``initial`` exact/approx).
    step_multiple : int
        The component steps every ``step_multiple`` base steps (step size ``step_multiple*h``);
        its inputs and outputs are held in between.
    logging_on : bool
        ``loggingOn`` passed to ``fmi2Instantiate`` (some FMUs only report errors when on).
    """

    name: str
    fmu_path: str | os.PathLike
    parameters: Mapping[str, object] = field(default_factory=dict)
    start_values: Mapping[str, object] = field(default_factory=dict)
    step_multiple: int = 1
    logging_on: bool = True


#: Values of :attr:`Experiment.start_inputs`.
START_INPUTS = ("propagated", "zero")


@dataclass(frozen=True)
class Experiment:
    """Fixed-step experiment on ``[start_s, stop_s]`` with communication step ``step_size_s`` (s).

    ``(stop_s - start_s) / step_size_s`` must be an integer N (relative tolerance 1e-9); the
    communication points are ``t_k = start_s + k*step_size_s``, k = 0..N.

    ``start_inputs``: "propagated" (default) sets the connected inputs from the outputs during
    initialization; "zero" skips that and starts every connected input at 0.0 -- the semantics
    of fmpy's ``simulate_ssp`` (with ``scheme`` JACOBI only; see :mod:`robopid.cosim.algorithm`).
    """

    start_s: float = 0.0
    stop_s: float = 1.0
    step_size_s: float = 1e-3
    scheme: CouplingScheme = CouplingScheme.GAUSS_SEIDEL
    start_inputs: str = "propagated"

    @property
    def n_steps(self) -> int:
        """N, the number of base steps."""
        return _n_steps(self)

    def times(self) -> np.ndarray:
        """The communication points t_k (s), shape (N+1,)."""
        return self.start_s + self.step_size_s * np.arange(self.n_steps + 1)


def _n_steps(experiment: Experiment) -> int:
    t0, t1, h = experiment.start_s, experiment.stop_s, experiment.step_size_s
    for name, value in (("start_s", t0), ("stop_s", t1), ("step_size_s", h)):
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ExperimentError(f"experiment {name} must be a finite number, got {value!r}")
    if h <= 0:
        raise ExperimentError(f"experiment step_size_s must be > 0, got {h!r}")
    if t1 <= t0:
        raise ExperimentError(f"experiment stop_s = {t1!r} must be greater than start_s = {t0!r}")
    ratio = (t1 - t0) / h
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ExperimentError(
            f"experiment interval {t1 - t0!r} s is not an integer multiple of step_size_s = {h!r} s "
            f"(ratio {ratio:.12g})"
        )
    return int(n)


@dataclass(frozen=True)
class System:
    """Components, the connections between them, and the stimuli on their inputs.

    Parameters
    ----------
    components : sequence of Component
    connections : sequence of Connection
    stimuli : mapping of str to Signal (or sequence of Signal), or iterable of (str, Signal)
        Keyed by ``"component.input"``; the signals are summed and added to the input's
        connection value, or drive the input alone if it is not connected.
    """

    components: Sequence[Component]
    connections: Sequence[Connection] = ()
    stimuli: Mapping[str, Signal | Sequence[Signal]] | Iterable[tuple[str, Signal]] = field(default_factory=dict)

    def stimulus_list(self) -> list[tuple[str, Signal]]:
        """The stimuli as ``(target, signal)`` pairs."""
        items = self.stimuli.items() if isinstance(self.stimuli, Mapping) else self.stimuli
        out = []
        for target, signals in items:
            if isinstance(signals, Signal):
                out.append((target, signals))
            else:
                out.extend((target, s) for s in signals)
        return out


class Observer(Protocol):
    """Callbacks named after the events of a run; every method is optional."""

    def simulation_initialized(self, start_s: float, n_steps: int) -> None: ...

    def step_complete(self, step_index: int, time_s: float) -> None: ...

    def simulation_complete(self, results: Results) -> None: ...


def _check_system(system: System, descriptions: Mapping[str, FmuDescription], record: Sequence[str]) -> list[str]:
    problems: list[str] = []
    seen: set[str] = set()
    for i, comp in enumerate(system.components):
        if not comp.name or "." in comp.name:
            problems.append(f"component {i}: name {comp.name!r} must be non-empty and contain no '.'")
        if comp.name in seen:
            problems.append(f"component {i}: duplicate name {comp.name!r}")
        seen.add(comp.name)
        if not isinstance(comp.step_multiple, int) or comp.step_multiple < 1:
            problems.append(f"component '{comp.name}': step_multiple must be an integer >= 1, got {comp.step_multiple!r}")
        desc = descriptions.get(comp.name)
        if desc is None:
            continue
        for kind, values in (("parameter", comp.parameters), ("start value", comp.start_values)):
            for var_name in values:
                var = desc.variables.get(var_name)
                if var is None:
                    problems.append(f"component '{comp.name}' {kind} '{var_name}': no such variable in {desc.path.name}")
                    continue
                for problem in value_problems(var, values[var_name], parameter_only=kind == "parameter"):
                    problems.append(f"component '{comp.name}' {kind} '{var_name}': {problem}")
    problems += check_connections(system.connections, descriptions)
    def lookup(name, label, split_label):
        """The variable ``name`` names, or None after adding the problem to ``problems``."""
        try:
            comp, var_name = split_name(name)
        except ValueError as exc:
            problems.append(f"{split_label}: {exc}")
            return None
        desc = descriptions.get(comp)
        var = desc.variables.get(var_name) if desc else None
        if desc is None:
            problems.append(f"{label}: unknown component '{comp}'")
        elif var is None:
            problems.append(f"{label}: component '{comp}' has no variable '{var_name}'")
        return var

    for target, signal in system.stimulus_list():
        label = f"stimulus on {target!r}"
        if not isinstance(signal, Signal):
            problems.append(f"{label}: expected a Signal, got {type(signal).__name__}")
        var = lookup(target, label, label)
        if var is not None and (var.causality != "input" or var.type not in SUPPORTED_TYPES):
            problems.append(
                f"{label}: must be an input of type {', '.join(SUPPORTED_TYPES)}, is a {var.type} {var.causality}"
            )
    for name in record:
        var = lookup(name, f"recorded {name!r}", "recorded name")
        if var is not None and var.type not in _GET_FUNCTION:
            problems.append(f"recorded {name!r}: type {var.type} cannot be recorded (Real, Integer, Boolean only)")
    if len(set(record)) != len(record):
        problems.append(f"recorded names repeat: {sorted({n for n in record if list(record).count(n) > 1})}")
    return problems


def default_record(system: System, descriptions: Mapping[str, FmuDescription]) -> list[str]:
    """Every Real, Integer and Boolean output of every component, in declaration order."""
    names = []
    for comp in system.components:
        for var in descriptions[comp.name].variables.values():
            if var.causality == "output" and var.type in _GET_FUNCTION:
                names.append(f"{comp.name}.{var.name}")
    return names


class _RecordPlan:
    """Copies one row per record point into the recorder's preallocated array."""

    def __init__(self, algorithm: FixedStepAlgorithm, recorder: Recorder, descriptions, record):
        self.algorithm = algorithm
        self.recorder = recorder
        value_cols, value_slots = [], []
        input_cols: dict[int, tuple[np.ndarray, list[int], list[int]]] = {}
        extra: dict[tuple[int, str], tuple[list[int], list[int]]] = {}
        unit_index = {u.name: u.index for u in algorithm.units}
        for col, name in enumerate(record):
            comp, var_name = split_name(name)
            if name in algorithm.slot:
                value_cols.append(col)
                value_slots.append(algorithm.slot[name])
            elif name in algorithm.input_view:
                view, pos = algorithm.input_view[name]
                cols, positions = input_cols.setdefault(id(view), (view, [], []))[1:]
                cols.append(col)
                positions.append(pos)
            else:
                var = descriptions[comp].variables[var_name]
                kind = _GET_FUNCTION[var.type]
                cols, vrs = extra.setdefault((unit_index[comp], kind), ([], []))
                cols.append(col)
                vrs.append(var.value_reference)
        self.value_cols = np.asarray(value_cols, dtype=np.intp)
        self.value_slots = np.asarray(value_slots, dtype=np.intp)
        self.inputs = [
            (view, np.asarray(cols, dtype=np.intp), np.asarray(pos, dtype=np.intp))
            for view, cols, pos in input_cols.values()
        ]
        self.extra = []
        for (ui, kind), (cols, vrs) in extra.items():
            ctype = ctypes.c_double if kind == "get_real" else ctypes.c_int
            buffer = (ctype * len(vrs))()
            self.extra.append(
                (
                    algorithm.units[ui],
                    kind,
                    "fmi2" + {"get_real": "GetReal", "get_integer": "GetInteger", "get_boolean": "GetBoolean"}[kind],
                    (ctypes.c_uint * len(vrs))(*vrs),
                    len(vrs),
                    buffer,
                    np.frombuffer(buffer, dtype=np.float64 if kind == "get_real" else np.intc),
                    np.asarray(cols, dtype=np.intp),
                )
            )

    def __call__(self, k: int) -> None:
        # Variables not read by the algorithm are read here; a component with step_multiple m
        # is read only at its communication points (held in between, like its outputs).
        rec = self.recorder
        row = rec.values[rec.n_rows]
        row[self.value_cols] = self.algorithm.values[self.value_slots]
        for values, cols, positions in self.inputs:
            row[cols] = values[positions]
        t = self.algorithm.start_s + k * self.algorithm.step_size_s
        last = k == self.algorithm.n_steps
        for unit, kind, fname, vr, n, buffer, view, cols in self.extra:
            if k % unit.m == 0 or last:
                status = getattr(unit.instance, kind)(unit.instance.handle, vr, n, buffer)
                if status > 1:
                    self.algorithm._fail(unit, fname, status, t)
            row[cols] = view
        rec.n_rows += 1


def simulate(
    system: System,
    experiment: Experiment,
    record: Sequence[str] | None = None,
    record_every: int = 1,
    progress: Callable[[int, int], None] | None = None,
    observers: Sequence[Observer] = (),
    max_memory_bytes: int | None = None,
    instances: InstanceCache | None = None,
) -> Results:
    """Run ``system`` over ``experiment`` and return the recorded time series.

    Parameters
    ----------
    system : System
    experiment : Experiment
        Grid ``t_k = start_s + k*step_size_s`` and coupling scheme (see
        :mod:`robopid.cosim.algorithm` for the exact Gauss-Seidel / Jacobi semantics).
    record : sequence of str, optional
        ``"component.variable"`` names to record (any Real, Integer or Boolean variable);
        default: every output of every component.
    record_every : int
        Record every that many base steps (k = 0, r, 2r, ...) and always at the last point.
    progress : callable, optional
        ``progress(steps_done, n_steps)``, called about every 1 % of the run and at the end.
    observers : sequence of Observer
        Objects with any of ``simulation_initialized(start_s, n_steps)``,
        ``step_complete(step_index, time_s)`` (after every base step) and
        ``simulation_complete(results)``.
    max_memory_bytes : int, optional
        Refuse (ExperimentError) a run that would allocate more than this before its first step
        (default :func:`run_memory_limit`: ``$ROBOPID_MAX_MEMORY_MB`` or half the machine's memory).
    instances : InstanceCache, optional
        Keep the FMU instances for the next run with the same cache: a kept instance is reset
        (fmi2Reset) instead of freed and instantiated again; results are the same as with new
        instances.  Default: new instances, freed at the end of the run.

    Returns
    -------
    Results
        ``time`` shape (n_rows,), one column per recorded name.  A row at ``t_k`` holds the
        outputs at ``t_k`` and the inputs applied over ``[t_k, t_{k+1})``.

    Raises
    ------
    FmuFileError
        An FMU file cannot be used.
    SystemCheckError
        Unknown variables, wrong causality, type or unit mismatches, bad stimuli, parameters
        or recorded names — all problems at once.
    AlgebraicLoopError
        Gauss-Seidel with a cycle of direct-feedthrough outputs.
    ExperimentError
        Invalid time grid.
    CosimError
        An FMU returned discard/error/fatal; carries ``component``, ``function``, ``time_s``,
        the FMU's ``log_messages`` and ``partial_results`` (rows recorded before the failure).
    """
    scheme = CouplingScheme(experiment.scheme)
    n_steps = _n_steps(experiment)
    if experiment.start_inputs not in START_INPUTS:
        raise ExperimentError(f"experiment start_inputs = {experiment.start_inputs!r}; expected one of "
                              + ", ".join(repr(s) for s in START_INPUTS))
    if experiment.start_inputs == "zero" and scheme is not CouplingScheme.JACOBI:
        raise ExperimentError("experiment start_inputs = 'zero' (fmpy's simulate_ssp semantics) needs "
                              f"scheme = JACOBI, got {scheme.name}")
    if not isinstance(record_every, int) or record_every < 1:
        raise ExperimentError(f"record_every must be an integer >= 1, got {record_every!r}")
    descriptions: dict[str, FmuDescription] = {}
    for comp in system.components:
        try:
            descriptions[comp.name] = load_fmu(comp.fmu_path)
        except FmuFileError as exc:
            raise FmuFileError(f"component '{comp.name}': {exc}") from None
    record = list(default_record(system, descriptions) if record is None else record)
    problems = _check_system(system, descriptions, record)
    if problems:
        raise SystemCheckError(problems)

    # Outputs read at every communication point: connected sources and recorded outputs.
    read_outputs: dict[str, list[str]] = {c.name: [] for c in system.components}
    for conn in system.connections:
        if conn.from_variable not in read_outputs[conn.from_component]:
            read_outputs[conn.from_component].append(conn.from_variable)
    for name in record:
        comp, var_name = split_name(name)
        var = descriptions[comp].variables[var_name]
        if var.causality == "output" and var.type in SUPPORTED_TYPES and var_name not in read_outputs[comp]:
            read_outputs[comp].append(var_name)
    names = [c.name for c in system.components]
    deps = {n: descriptions[n].output_dependencies for n in names}
    if scheme is CouplingScheme.GAUSS_SEIDEL:
        feedthrough_order(names, read_outputs, deps, system.connections)  # raises before instantiating

    check_run_memory(n_steps, len(record), record_every, len(system.stimulus_list()), max_memory_bytes)
    times = experiment.start_s + experiment.step_size_s * np.arange(n_steps + 1)
    input_bias: dict[tuple[str, str], np.ndarray] = {}
    for target, signal in system.stimulus_list():
        key = split_name(target)
        sampled = np.asarray(signal.sample(times, experiment.step_size_s), dtype=np.float64)
        if sampled.shape != times.shape:
            raise SystemCheckError([f"stimulus on {target!r}: sample() returned shape {sampled.shape}, expected {times.shape}"])
        input_bias[key] = input_bias.get(key, 0.0) + sampled

    indices = np.arange(0, n_steps + 1, record_every, dtype=np.int64)
    if indices[-1] != n_steps:
        indices = np.append(indices, np.int64(n_steps))
    recorder = Recorder(record, indices, experiment.start_s, experiment.step_size_s)

    cache, instances = instances, []  # the caller's InstanceCache; this run's FmuInstances
    current = None
    try:
        for comp in system.components:
            current = comp.name
            if cache is None:
                instance = FmuInstance(descriptions[comp.name], comp.name, comp.logging_on)
            else:
                instance = cache.acquire(descriptions[comp.name], comp.name, comp.logging_on)
            instances.append(instance)
            instance.call("setupExperiment", None, experiment.start_s, experiment.stop_s)
            instance.set_values({**comp.parameters, **comp.start_values})
            instance.call("enterInitializationMode")
        current = None
        algorithm = FixedStepAlgorithm(
            instances,
            [c.step_multiple for c in system.components],
            system.connections,
            input_bias,
            read_outputs,
            scheme,
            experiment.start_s,
            experiment.step_size_s,
            n_steps,
            zero_start=experiment.start_inputs == "zero",
        )
        algorithm.initialize_propagation()
        for instance in instances:
            current = instance.name
            instance.exit_initialization_mode()
        current = None
        plan = _RecordPlan(algorithm, recorder, descriptions, record)
        for obs in observers:
            if hasattr(obs, "simulation_initialized"):
                obs.simulation_initialized(experiment.start_s, n_steps)
        step_complete = _step_callback(observers, progress, n_steps)
        algorithm.run(plan, record_every, step_complete)
        results = recorder.results()
        if progress is not None:
            progress(n_steps, n_steps)
        for obs in observers:
            if hasattr(obs, "simulation_complete"):
                obs.simulation_complete(results)
        return results
    except CosimError as exc:
        if exc.partial_results is None:
            exc.partial_results = recorder.results()
        raise
    except KeyboardInterrupt as exc:  # SIGINT/SIGTERM: the rows so far go with it, the FMUs are freed
        stopped = interrupts.as_run_interrupted(exc)
        stopped.partial_results = recorder.results()
        if stopped is exc:
            raise
        raise stopped from None
    except FmiCallFailed as exc:
        instance = next((i for i in instances if i.name == current), None)
        logs = list(instance.log_messages) if instance is not None else []
        raise CosimError(current or "?", exc.function, experiment.start_s, exc.status, logs, recorder.results()) from None
    finally:
        if cache is not None:  # healthy instances are kept (terminated), the others freed
            cache.release(instances)
        else:
            fatal_models = {id(i.description) for i in instances if i.fatal}
            for instance in instances:
                instance.close(abandon=id(instance.description) in fatal_models)


def _step_callback(observers, progress, n_steps):
    callbacks = [obs.step_complete for obs in observers if hasattr(obs, "step_complete")]
    deferred = interrupts.deferred_active()  # SIGINT/SIGTERM noted, raised here between steps
    if progress is None and not callbacks and not deferred:
        return None
    stride = max(1, n_steps // 100)
    check_stride = max(1, min(stride, 50))
    check = interrupts.check

    def step_complete(step_index: int, time_s: float) -> None:
        for callback in callbacks:
            callback(step_index, time_s)
        if progress is not None and step_index % stride == 0 and step_index != n_steps:
            progress(step_index, n_steps)
        if deferred and step_index % check_stride == 0:
            check()

    return step_complete


__all__ = ["Component", "Experiment", "System", "Observer", "simulate", "default_record", "estimate_run_memory",
           "check_run_memory", "run_memory_limit"]
