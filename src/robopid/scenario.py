"""Scenario files (TOML) → validated frozen dataclasses → runs.

A scenario names its FMU components, how they are connected, the stimuli, the experiment,
what is recorded, the variants (parameter overrides, e.g. the paper's mass variations),
the metrics and the figures.  The format is documented key by key in
``docs/scenario-format.md``.

Everything is validated before anything runs and *all* problems are reported at once
in one `ScenarioError`, each naming the file and the key path
(``components.plant.parameters.mass_factr``) and, for unknown keys, the likely intended
one.  When a component's FMU file exists its modelDescription is read (``fmpy``) and every
variable name in the scenario is checked against it.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import sys
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robopid.errors import RobopidError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "ScenarioError",
    "Problem",
    "Scenario",
    "ScenarioInfo",
    "ComponentSpec",
    "ConnectionSpec",
    "StimulusSpec",
    "ExperimentSpec",
    "RecordSpec",
    "VariantSpec",
    "MetricsSpec",
    "FiguresSpec",
    "ResolvedScenario",
    "load_scenario",
    "parse_scenario",
    "resolve_scenario",
    "STIMULUS_FIELDS",
    "KEYS",
    "RunReport",
    "build_system",
    "variant_job",
    "system_from_job",
    "EXIT_INTERRUPTED",
    "run_scenario",
    "run_command",
]

Value = float | int | bool | str


@dataclass(frozen=True)
class Problem:
    """One problem of a scenario file: ``file``, dotted ``key`` path and a message."""

    file: str
    key: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.key}: {self.message}" if self.key else f"{self.file}: {self.message}"


class ScenarioError(RobopidError, ValueError):
    """A scenario file with one or more problems; ``problems`` lists them all (`Problem`)."""

    def __init__(self, problems: Sequence[Problem]):
        self.problems = list(problems)
        body = "\n  ".join(str(p) for p in self.problems)
        super().__init__(f"{len(self.problems)} problem(s) in scenario:\n  {body}")


# ---------------------------------------------------------------------------------------
# the data model


def _frozen(d: Mapping) -> Mapping:
    return types.MappingProxyType(dict(d))


@dataclass(frozen=True)
class ScenarioInfo:
    """``[scenario]``: name, description and whether equal names are connected automatically."""

    name: str
    description: str = ""
    connect_by_name: bool = True


@dataclass(frozen=True)
class ComponentSpec:
    """``[components.<name>]``: an FMU and the values set before initialization.

    ``parameters`` and ``start`` map variable names (array values already expanded to
    ``name[1..n]``; a scalar for an array name is broadcast when the FMU is read) to values.
    """

    name: str
    fmu: Path
    parameters: Mapping[str, Value] = field(default_factory=lambda: _frozen({}))
    start: Mapping[str, Value] = field(default_factory=lambda: _frozen({}))
    step_multiple: int = 1


@dataclass(frozen=True)
class ConnectionSpec:
    """``[[connections]]``: ``target = gain * source + offset`` (``component.variable`` names).

    ``gain = None`` means 1 and asks the master to check that the two units are equal.
    """

    source: str
    target: str
    gain: float | None = None
    offset: float = 0.0


#: kind -> (required fields, optional fields with defaults); values in SI units
STIMULUS_FIELDS: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "constant": (("value",), {}),
    "step": (("time", "after"), {"before": 0.0}),
    "ramp": (("slope",), {"start_time": 0.0, "stop_time": math.inf, "offset": 0.0}),
    "sine": (("amplitude", "frequency_hz"), {"phase": 0.0, "offset": 0.0}),
    "table": (("times", "values"), {"interpolation": "linear"}),
    "noise": (("std",), {"cutoff_hz": None, "seed": 0, "mean": 0.0, "filter": "first_order", "order": 2}),
}
#: fields that may be lists (one value per index) when the target has no index
_EXPANDABLE = {
    "constant": ("value",),
    "step": ("time", "after", "before"),
    "ramp": ("slope", "start_time", "stop_time", "offset"),
    "sine": ("amplitude", "frequency_hz", "phase", "offset"),
    "table": (),
    "noise": ("std", "cutoff_hz", "seed", "mean"),
}
_CHOICES = {"interpolation": ("linear", "previous"), "filter": ("first_order", "butterworth", "none")}


@dataclass(frozen=True)
class StimulusSpec:
    """``[[stimuli]]``: a signal on an input (``noise``: added to the input's connection)."""

    target: str
    kind: str
    fields: Mapping[str, Any] = field(default_factory=lambda: _frozen({}))
    key: str = field(default="", compare=False)  # the [[stimuli]] entry it came from, e.g. "stimuli[2]"


@dataclass(frozen=True)
class ExperimentSpec:
    """``[experiment]``: times in s; ``algorithm`` "gauss-seidel" or "jacobi"."""

    stop: float
    step: float
    start: float = 0.0
    algorithm: str = "gauss-seidel"


@dataclass(frozen=True)
class RecordSpec:
    """``[record]``: ``variables`` = ``"all outputs"`` or ``component.variable`` names; every k-th step."""

    variables: str | tuple[str, ...] = "all outputs"
    every: int = 1


@dataclass(frozen=True)
class VariantSpec:
    """``[[variants]]``: a label, overrides ``component.variable -> value`` (arrays expanded) and
    ``fmus``: component -> FMU file replacing the component's ``fmu`` in this variant."""

    label: str
    overrides: Mapping[str, Value] = field(default_factory=lambda: _frozen({}))
    description: str = ""
    fmus: Mapping[str, Path] = field(default_factory=lambda: _frozen({}))


@dataclass(frozen=True)
class MetricsSpec:
    """``[metrics]``: which joints, set points (rad), disturbance instant (s), signal names."""

    joints: tuple[int, ...] | None = None
    reference: tuple[float, ...] | float | None = None
    disturbance_time: float | None = None
    signal: str = "plant.q"
    torque: str = "controller.tau"
    tolerance: float = 0.02


@dataclass(frozen=True)
class FiguresSpec:
    """``[figures]``: which PNGs to write into the output directory."""

    responses: bool = True
    torques: bool = True
    dpi: int = 120
    title: str | None = None


@dataclass(frozen=True)
class Scenario:
    """A parsed and checked scenario file (see ``docs/scenario-format.md``)."""

    path: Path
    info: ScenarioInfo
    components: Mapping[str, ComponentSpec]
    connections: tuple[ConnectionSpec, ...]
    stimuli: tuple[StimulusSpec, ...]
    experiment: ExperimentSpec
    record: RecordSpec
    variants: tuple[VariantSpec, ...]
    metrics: MetricsSpec
    figures: FiguresSpec

    @property
    def name(self) -> str:
        return self.info.name


# ---------------------------------------------------------------------------------------
# low-level checking helpers

_SECTIONS = ("scenario", "components", "connections", "stimuli", "experiment", "record", "variants", "sweep",
             "metrics", "figures")
#: the keys each table accepts (``[[variants]]`` also takes ``"component.variable"`` overrides;
#: ``[[stimuli]]`` takes ``target``, ``kind`` and the fields of `STIMULUS_FIELDS`)
KEYS: dict[str, tuple[str, ...]] = {
    "scenario": ("name", "description", "connect_by_name"),
    "components.<name>": ("fmu", "parameters", "start", "step_multiple"),
    "connections": ("from", "to", "gain", "offset"),
    "stimuli": ("target", "kind"),
    "experiment": ("start", "stop", "step", "algorithm"),
    "record": ("variables", "every"),
    "variants": ("label", "description", "fmu"),
    "sweep": ("parameter", "values", "labels"),
    "metrics": ("joints", "reference", "disturbance_time", "signal", "torque", "tolerance"),
    "figures": ("responses", "torques", "dpi", "title"),
}
_VARNAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*(\[[1-9][0-9]*\])?$")
_INDEXED = re.compile(r"^(?P<base>.+)\[(?P<index>[1-9][0-9]*)\]$")


def _type_name(v) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "array"
    if isinstance(v, dict):
        return "table"
    return type(v).__name__


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _suggest(word: str, candidates) -> str:
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""


class _Checker:
    """Collects problems of one file."""

    def __init__(self, file: str):
        self.file = file
        self.problems: list[Problem] = []

    def add(self, key: str, message: str) -> None:
        p = Problem(self.file, key, message)
        if p not in self.problems:  # an array value expands to several names with the same problem
            self.problems.append(p)

    def unknown_keys(self, table: Mapping, allowed, path: str, what: str = "key") -> None:
        for k in table:
            if k not in allowed:
                self.add(f"{path}.{k}" if path else k, f"unknown {what}{_suggest(k, allowed)}")

    def get(self, table: Mapping, key: str, path: str, kind: str, required: bool = False, default=None):
        """Value of ``table[key]`` checked against ``kind``; default (or None after a problem)."""
        full = f"{path}.{key}" if path else key
        if key not in table:
            if required:
                self.add(full, f"missing required {kind} value")
            return default
        v = table[key]
        ok = {
            "string": isinstance(v, str),
            "boolean": isinstance(v, bool),
            "integer": _is_int(v),
            "number": _is_number(v),
            "table": isinstance(v, dict),
            "array": isinstance(v, list),
        }[kind]
        if not ok:
            self.add(full, f"expected a {kind}, got {_type_name(v)} {v!r}")
            return default
        return float(v) if kind == "number" else v

    def name_ref(self, value: str, path: str, components: Mapping | None) -> tuple[str, str] | None:
        """Split ``component.variable`` and check the component exists."""
        if "." not in value:
            self.add(path, f"expected 'component.variable', got {value!r}")
            return None
        comp, var = value.split(".", 1)
        if not _VARNAME.match(var):
            self.add(path, f"invalid variable name {var!r} in {value!r}")
            return None
        if components is not None and comp not in components:
            self.add(path, f"unknown component {comp!r} in {value!r}{_suggest(comp, components)}")
            return None
        return comp, var


def _expand_value(name: str, value, path: str, ck: _Checker) -> dict[str, Value] | None:
    """``name = [a, b]`` -> ``{name[1]: a, name[2]: b}``; scalars unchanged; checks element types."""
    if isinstance(value, list):
        if _INDEXED.match(name):
            ck.add(path, f"array value for the indexed name {name!r}")
            return None
        if not value:
            ck.add(path, "empty array")
            return None
        out = {}
        for k, v in enumerate(value, start=1):
            if not (_is_number(v) or isinstance(v, bool)):
                ck.add(f"{path}[{k}]", f"expected a number or boolean, got {_type_name(v)} {v!r}")
                return None
            out[f"{name}[{k}]"] = v
        return out
    if isinstance(value, (bool, int, float, str)):
        return {name: value}
    ck.add(path, f"expected a number, boolean, string or array, got {_type_name(value)}")
    return None


# ---------------------------------------------------------------------------------------
# sections


def _parse_info(doc, ck: _Checker, default_name: str) -> ScenarioInfo:
    t = ck.get(doc, "scenario", "", "table", default={}) or {}
    ck.unknown_keys(t, KEYS["scenario"], "scenario")
    return ScenarioInfo(
        name=ck.get(t, "name", "scenario", "string", default=default_name),
        description=ck.get(t, "description", "scenario", "string", default=""),
        connect_by_name=ck.get(t, "connect_by_name", "scenario", "boolean", default=True),
    )


def _parse_components(doc, ck: _Checker, base: Path) -> dict[str, ComponentSpec]:
    comps = ck.get(doc, "components", "", "table", required=True, default={}) or {}
    if not comps and "components" in doc:
        ck.add("components", "no components defined")
    out = {}
    for name, t in comps.items():
        path = f"components.{name}"
        if not isinstance(t, dict):
            ck.add(path, f"expected a table, got {_type_name(t)}")
            continue
        if not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", name):
            ck.add(path, "component names are identifiers (letters, digits, _)")
        ck.unknown_keys(t, KEYS["components.<name>"], path)
        fmu = ck.get(t, "fmu", path, "string", required=True)
        values = {}
        for section in ("parameters", "start"):
            tab = ck.get(t, section, path, "table", default={}) or {}
            vals: dict[str, Value] = {}
            for k, v in tab.items():
                kp = f"{path}.{section}.{k}"
                if not _VARNAME.match(k):
                    ck.add(kp, f"invalid variable name {k!r}")
                    continue
                expanded = _expand_value(k, v, kp, ck)
                if expanded:
                    vals.update(expanded)
            values[section] = vals
        step_multiple = ck.get(t, "step_multiple", path, "integer", default=1)
        if step_multiple is not None and step_multiple < 1:
            ck.add(f"{path}.step_multiple", f"must be >= 1, got {step_multiple}")
        out[name] = ComponentSpec(
            name=name,
            fmu=(base / fmu).resolve() if fmu else base,
            parameters=_frozen(values["parameters"]),
            start=_frozen(values["start"]),
            step_multiple=step_multiple or 1,
        )
    return out


def _array_of_tables(doc, key: str, ck: _Checker) -> list[tuple[str, dict]]:
    v = doc.get(key, [])
    if isinstance(v, dict):
        ck.add(key, f"expected an array of tables ([[{key}]]), got a table ([{key}])")
        return []
    if not isinstance(v, list) or not all(isinstance(e, dict) for e in v):
        ck.add(key, f"expected an array of tables ([[{key}]]), got {_type_name(v)}")
        return []
    return [(f"{key}[{k}]", e) for k, e in enumerate(v, start=1)]


def _parse_connections(doc, ck: _Checker, comps) -> list[ConnectionSpec]:
    out = []
    for path, t in _array_of_tables(doc, "connections", ck):
        ck.unknown_keys(t, KEYS["connections"], path)
        src = ck.get(t, "from", path, "string", required=True)
        dst = ck.get(t, "to", path, "string", required=True)
        gain = ck.get(t, "gain", path, "number", default=None)
        offset = ck.get(t, "offset", path, "number", default=0.0)
        ok = True
        for val, key in ((src, "from"), (dst, "to")):
            if val is not None and ck.name_ref(val, f"{path}.{key}", comps) is None:
                ok = False
        if src and dst and ok:
            out.append(ConnectionSpec(src, dst, gain, offset))
    return out


def _parse_stimuli(doc, ck: _Checker, comps) -> list[StimulusSpec]:
    out = []
    for path, t in _array_of_tables(doc, "stimuli", ck):
        kind = ck.get(t, "kind", path, "string", required=True)
        target = ck.get(t, "target", path, "string", required=True)
        if kind is not None and kind not in STIMULUS_FIELDS:
            ck.add(f"{path}.kind", f"unknown stimulus kind {kind!r}; expected one of "
                   f"{', '.join(STIMULUS_FIELDS)}{_suggest(kind, STIMULUS_FIELDS)}")
            kind = None
        ref = ck.name_ref(target, f"{path}.target", comps) if target else None
        if kind is None:
            continue
        required, optional = STIMULUS_FIELDS[kind]
        ck.unknown_keys(t, ("kind", "target", *required, *optional), path, what=f"field of a {kind} stimulus")
        fields_: dict[str, Any] = dict(optional)
        bad = False
        lists: dict[str, int] = {}
        for f in (*required, *optional):
            if f not in t:
                if f in required:
                    ck.add(f"{path}.{f}", f"missing required field of a {kind} stimulus")
                    bad = True
                continue
            v = t[f]
            fp = f"{path}.{f}"
            if f in _CHOICES:
                if v not in _CHOICES[f]:
                    ck.add(fp, f"expected one of {', '.join(repr(c) for c in _CHOICES[f])}, got {v!r}"
                           f"{_suggest(str(v), _CHOICES[f])}")
                    bad = True
                fields_[f] = v
                continue
            if kind == "table":
                if not isinstance(v, list) or not v or not all(_is_number(e) for e in v):
                    ck.add(fp, f"expected a non-empty array of numbers, got {v!r}")
                    bad = True
                    continue
                fields_[f] = tuple(float(e) for e in v)
                continue
            want_int = f in ("seed", "order")
            elem_ok = _is_int if want_int else _is_number
            if isinstance(v, list) and f in _EXPANDABLE[kind]:
                if not v or not all(elem_ok(e) for e in v):
                    ck.add(fp, f"expected {'integers' if want_int else 'numbers'}, got {v!r}")
                    bad = True
                    continue
                lists[f] = len(v)
                fields_[f] = tuple(v)
            elif elem_ok(v):
                fields_[f] = v if want_int else float(v)
            else:
                ck.add(fp, f"expected {'an integer' if want_int else 'a number'}, got {_type_name(v)} {v!r}")
                bad = True
        if kind == "table" and not bad:
            ts, vs = fields_["times"], fields_["values"]
            if len(ts) != len(vs):
                ck.add(f"{path}.values", f"{len(vs)} values for {len(ts)} times")
                bad = True
            elif any(b <= a for a, b in zip(ts, ts[1:])):
                ck.add(f"{path}.times", "times must be strictly increasing")
                bad = True
        for f in ("std", "cutoff_hz", "frequency_hz"):
            vals = fields_.get(f)
            if vals is not None and any(x <= 0 for x in (vals if isinstance(vals, tuple) else (vals,))):
                if not (f == "std" and all(x >= 0 for x in (vals if isinstance(vals, tuple) else (vals,)))):
                    ck.add(f"{path}.{f}", f"must be > 0, got {vals!r}")
                    bad = True
        if kind == "noise" and fields_.get("order") is not None and fields_["order"] < 1:
            ck.add(f"{path}.order", f"must be >= 1, got {fields_['order']}")
            bad = True
        if kind == "ramp" and not bad and not lists and fields_["stop_time"] <= fields_["start_time"]:
            ck.add(f"{path}.stop_time", f"must be > start_time = {fields_['start_time']!r}")
            bad = True
        if bad or ref is None:
            continue
        if lists:
            if _INDEXED.match(target):
                ck.add(path, f"array field(s) {sorted(lists)} need a target without index, got {target!r}")
                continue
            sizes = set(lists.values())
            if len(sizes) > 1:
                ck.add(path, f"array fields have different lengths: {lists}")
                continue
            (n,) = sizes
            for i in range(n):
                fi = {f: (v[i] if isinstance(v, tuple) and f in lists else v) for f, v in fields_.items()}
                if kind == "noise" and "seed" not in lists:
                    fi["seed"] = int(fields_["seed"]) + i
                out.append(StimulusSpec(f"{target}[{i + 1}]", kind, _frozen(fi), path))
        else:
            out.append(StimulusSpec(target, kind, _frozen(fields_), path))
    return out


def _parse_experiment(doc, ck: _Checker) -> ExperimentSpec:
    t = ck.get(doc, "experiment", "", "table", required=True, default={}) or {}
    p = "experiment"
    ck.unknown_keys(t, KEYS["experiment"], p)
    start = ck.get(t, "start", p, "number", default=0.0)
    stop = ck.get(t, "stop", p, "number", required="experiment" in doc)
    step = ck.get(t, "step", p, "number", required="experiment" in doc)
    algorithm = ck.get(t, "algorithm", p, "string", default="gauss-seidel")
    if algorithm not in ("gauss-seidel", "jacobi"):
        ck.add(f"{p}.algorithm", f"expected 'gauss-seidel' or 'jacobi', got {algorithm!r}"
               f"{_suggest(str(algorithm), ('gauss-seidel', 'jacobi'))}")
        algorithm = "gauss-seidel"
    for key, value in (("start", start), ("stop", stop), ("step", step)):
        if value is not None and not math.isfinite(value):
            ck.add(f"{p}.{key}", f"must be a finite number of seconds, got {value!r}")
    if not all(v is None or math.isfinite(v) for v in (start, stop, step)):
        return ExperimentSpec(stop=1.0, step=1.0, start=0.0, algorithm=algorithm)
    if step is not None and step <= 0:
        ck.add(f"{p}.step", f"must be > 0, got {step!r}")
    if stop is not None and start is not None and stop <= start:
        ck.add(f"{p}.stop", f"must be > start = {start!r}, got {stop!r}")
    if stop is not None and step is not None and step > 0 and stop > start:
        k = (stop - start) / step
        if abs(k - round(k)) > 1e-9 * max(1.0, k):
            ck.add(f"{p}.step", f"step {step!r} s does not divide the interval [{start!r}, {stop!r}] s")
    return ExperimentSpec(stop=stop or 1.0, step=step or 1.0, start=start or 0.0, algorithm=algorithm)


def _check_memory(experiment: ExperimentSpec, record: RecordSpec, stimuli, comps, ck: _Checker) -> None:
    """Refuse, before anything runs, a run that would allocate more than the memory limit up
    front (robopid.cosim.master.check_run_memory), naming the keys to change."""
    from robopid.cosim.errors import ExperimentError
    from robopid.cosim.master import check_run_memory

    if ck.problems or experiment.step <= 0:
        return
    n_steps = int(round((experiment.stop - experiment.start) / experiment.step))
    # "all outputs": at least one per component is known without the FMUs; 64 is a fair guess
    n_recorded = len(record.variables) if isinstance(record.variables, tuple) else max(64, 8 * len(comps))
    try:
        check_run_memory(n_steps, n_recorded, max(1, int(record.every)), len(stimuli))
    except ExperimentError as exc:
        ck.add("experiment.step", str(exc))


def _parse_record(doc, ck: _Checker, comps) -> RecordSpec:
    t = ck.get(doc, "record", "", "table", default={}) or {}
    p = "record"
    ck.unknown_keys(t, KEYS["record"], p)
    every = ck.get(t, "every", p, "integer", default=1)
    if every is not None and every < 1:
        ck.add(f"{p}.every", f"must be >= 1, got {every}")
        every = 1
    v = t.get("variables", "all outputs")
    if isinstance(v, str):
        if v != "all outputs":
            ck.add(f"{p}.variables", f"expected \"all outputs\" or an array of 'component.variable', got {v!r}")
            v = "all outputs"
        return RecordSpec(v, every)
    if not isinstance(v, list) or not all(isinstance(e, str) for e in v):
        ck.add(f"{p}.variables", f"expected \"all outputs\" or an array of strings, got {v!r}")
        return RecordSpec("all outputs", every)
    for k, name in enumerate(v, start=1):
        ck.name_ref(name, f"{p}.variables[{k}]", comps)
    return RecordSpec(tuple(v), every)


def _overrides(t: Mapping, path: str, ck: _Checker, comps, skip=("label", "description", "fmu")) -> dict[str, Value]:
    out: dict[str, Value] = {}
    for k, v in t.items():
        if k in skip:
            continue
        if isinstance(v, dict):  # unquoted dotted key: plant.mass_factor = ... -> {"plant": {...}}
            if k not in comps:
                ck.add(f"{path}.{k}", f"unknown component {k!r}{_suggest(k, comps)}")
                continue
            items = [(f"{k}.{var}", val) for var, val in v.items()]
        else:
            items = [(k, v)]
        for name, val in items:
            kp = f"{path}.{name}"
            ref = ck.name_ref(name, kp, comps)
            if ref is None:
                continue
            if isinstance(val, dict):
                ck.add(kp, "expected a value, got a table")
                continue
            expanded = _expand_value(name, val, kp, ck)
            if expanded:
                out.update(expanded)
    return out


def _variant_fmus(t: Mapping, path: str, ck: _Checker, comps, base: Path) -> dict[str, Path]:
    """A variant's ``fmu = { component = "file.fmu" }`` table: component -> resolved path."""
    table = ck.get(t, "fmu", path, "table", default={}) or {}
    out = {}
    for name, file in table.items():
        if name not in comps:
            ck.add(f"{path}.fmu.{name}", f"unknown component {name!r}{_suggest(name, comps)}")
        elif not isinstance(file, str) or not file:
            ck.add(f"{path}.fmu.{name}", f"expected an FMU file name (string), got {_type_name(file)} {file!r}")
        else:
            out[name] = (base / file).resolve()
    return out


def _parse_variants(doc, ck: _Checker, comps, base: Path | None = None) -> list[VariantSpec]:
    out = []
    if "variants" in doc and "sweep" in doc:
        ck.add("sweep", "use either [[variants]] or [sweep], not both")
    for path, t in _array_of_tables(doc, "variants", ck):
        label = ck.get(t, "label", path, "string", required=True)
        desc = ck.get(t, "description", path, "string", default="")
        ov = _overrides(t, path, ck, comps)
        fmus = _variant_fmus(t, path, ck, comps, base if base is not None else Path.cwd())
        if label is not None:
            out.append(VariantSpec(label, _frozen(ov), desc or "", _frozen(fmus)))
    if "sweep" in doc:
        t = ck.get(doc, "sweep", "", "table", default={}) or {}
        ck.unknown_keys(t, KEYS["sweep"], "sweep")
        param = ck.get(t, "parameter", "sweep", "string", required=True)
        values = ck.get(t, "values", "sweep", "array", required=True) or []
        labels = ck.get(t, "labels", "sweep", "array", default=None)
        if labels is not None and (len(labels) != len(values) or not all(isinstance(s, str) for s in labels)):
            ck.add("sweep.labels", f"expected {len(values)} strings (one per value), got {labels!r}")
            labels = None
        if param and ck.name_ref(param, "sweep.parameter", comps) is not None:
            for k, v in enumerate(values, start=1):
                expanded = _expand_value(param, v, f"sweep.values[{k}]", ck)
                if expanded:
                    label = labels[k - 1] if labels else f"{param}={v}"
                    out.append(VariantSpec(label, _frozen(expanded)))
    seen: dict[str, int] = {}
    for k, v in enumerate(out, start=1):
        if v.label in seen:
            ck.add(f"variants[{k}].label", f"duplicate label {v.label!r} (also variants[{seen[v.label]}])")
        seen.setdefault(v.label, k)
    if not out and "variants" not in doc and "sweep" not in doc:
        out.append(VariantSpec("nominal"))
    return out


def _deduce_reference(stimuli: Sequence[StimulusSpec], signal_input: str = "q_ref") -> dict[int, float]:
    ref = {}
    for s in stimuli:
        comp, var = s.target.split(".", 1)
        m = _INDEXED.match(var)
        if m and m.group("base") == signal_input:
            if s.kind == "constant":
                ref[int(m.group("index"))] = float(s.fields["value"])
            elif s.kind == "step":
                ref[int(m.group("index"))] = float(s.fields["after"])
    return ref


def _parse_metrics(doc, ck: _Checker, stimuli) -> MetricsSpec:
    t = ck.get(doc, "metrics", "", "table", default={}) or {}
    p = "metrics"
    ck.unknown_keys(t, KEYS["metrics"], p)
    joints = ck.get(t, "joints", p, "array", default=None)
    if joints is not None:
        if not joints or not all(_is_int(j) and j >= 1 for j in joints):
            ck.add(f"{p}.joints", f"expected an array of joint indices >= 1, got {joints!r}")
            joints = None
        else:
            joints = tuple(joints)
    reference = t.get("reference")
    if reference is not None:
        if _is_number(reference):
            reference = float(reference)
        elif isinstance(reference, list) and reference and all(_is_number(e) for e in reference):
            reference = tuple(float(e) for e in reference)
            if joints is not None and len(reference) != len(joints):
                ck.add(f"{p}.reference", f"{len(reference)} values for {len(joints)} joints {list(joints)}")
        else:
            ck.add(f"{p}.reference", f"expected a number or an array of numbers, got {reference!r}")
            reference = None
    else:
        deduced = _deduce_reference(stimuli)
        if deduced:
            want = joints or tuple(sorted(deduced))
            missing = [j for j in want if j not in deduced]
            if missing:
                ck.add(f"{p}.reference", f"missing, and no q_ref stimulus for joint(s) {missing}")
            else:
                reference = tuple(deduced[j] for j in want)
                joints = tuple(want)
    dist = ck.get(t, "disturbance_time", p, "number", default=None)
    tol = ck.get(t, "tolerance", p, "number", default=0.02)
    if tol is not None and not 0 < tol < 1:
        ck.add(f"{p}.tolerance", f"must be in (0, 1), got {tol!r}")
        tol = 0.02
    return MetricsSpec(
        joints=joints,
        reference=reference,
        disturbance_time=dist,
        signal=ck.get(t, "signal", p, "string", default="plant.q"),
        torque=ck.get(t, "torque", p, "string", default="controller.tau"),
        tolerance=tol,
    )


def _parse_figures(doc, ck: _Checker) -> FiguresSpec:
    t = ck.get(doc, "figures", "", "table", default={}) or {}
    p = "figures"
    ck.unknown_keys(t, KEYS["figures"], p)
    dpi = ck.get(t, "dpi", p, "integer", default=120)
    if dpi is not None and not 20 <= dpi <= 1200:
        ck.add(f"{p}.dpi", f"expected 20..1200, got {dpi}")
        dpi = 120
    return FiguresSpec(
        responses=ck.get(t, "responses", p, "boolean", default=True),
        torques=ck.get(t, "torques", p, "boolean", default=True),
        dpi=dpi,
        title=ck.get(t, "title", p, "string", default=None),
    )


def parse_scenario(text: str, path="<string>", check_fmus: bool = True) -> Scenario:
    """Parse and check scenario TOML ``text``; FMU paths are relative to ``path``'s directory.

    Parameters
    ----------
    text : str
        TOML source.
    path : str or Path
        File the text came from (names problems, anchors relative FMU paths).
    check_fmus : bool
        Check variable names against each FMU's modelDescription when the FMU file exists.

    Raises
    ------
    ScenarioError
        With every problem found (key path and message each).
    """
    path = Path(path)
    file = str(path)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([Problem(file, "", f"invalid TOML: {exc}")]) from None
    ck = _Checker(file)
    ck.unknown_keys(doc, _SECTIONS, "", what="section")
    base = path.parent if path.name != "<string>" else Path.cwd()
    info = _parse_info(doc, ck, path.stem)
    comps = _parse_components(doc, ck, base)
    connections = _parse_connections(doc, ck, comps)
    stimuli = _parse_stimuli(doc, ck, comps)
    experiment = _parse_experiment(doc, ck)
    record = _parse_record(doc, ck, comps)
    variants = _parse_variants(doc, ck, comps, base)
    metrics = _parse_metrics(doc, ck, stimuli)
    figures = _parse_figures(doc, ck)
    _check_memory(experiment, record, stimuli, comps, ck)
    if metrics.disturbance_time is not None and not experiment.start < metrics.disturbance_time < experiment.stop:
        ck.add("metrics.disturbance_time",
               f"{metrics.disturbance_time!r} s outside the experiment ({experiment.start!r}, {experiment.stop!r}) s")
    scenario = Scenario(
        path=path,
        info=info,
        components=_frozen(comps),
        connections=tuple(connections),
        stimuli=tuple(stimuli),
        experiment=experiment,
        record=record,
        variants=tuple(variants),
        metrics=metrics,
        figures=figures,
    )
    if check_fmus and not ck.problems:
        descriptions = {}
        for name, c in comps.items():
            if c.fmu.is_file():
                descriptions[name] = _read_description(c, ck)
        if descriptions and not ck.problems:
            _resolve(scenario, descriptions, ck)
    if ck.problems:
        raise ScenarioError(ck.problems)
    return scenario


def load_scenario(path, check_fmus: bool = True) -> Scenario:
    """Read and check the scenario file at ``path`` (see `parse_scenario`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError([Problem(str(path), "", "scenario file not found")]) from None
    except UnicodeDecodeError as exc:
        raise ScenarioError([Problem(str(path), "", f"not UTF-8 text: {exc}")]) from None
    return parse_scenario(text, path, check_fmus=check_fmus)


# ---------------------------------------------------------------------------------------
# resolution against the FMUs' model descriptions


@dataclass(frozen=True)
class VariableInfo:
    """What the scenario needs to know of one FMU variable."""

    name: str
    causality: str
    variability: str
    type: str
    unit: str = ""  # declared unit ("" when none)


def _declared_unit(v) -> str:
    unit = getattr(v, "unit", None)
    if not unit and getattr(v, "declaredType", None) is not None:
        unit = getattr(v.declaredType, "unit", None)
    return unit or ""


@dataclass(frozen=True)
class ResolvedScenario:
    """A scenario with every name expanded and checked against the FMUs.

    ``parameters[variant_label][component]`` are the values to set before initialization
    (the component's parameters and start values, then the variant's overrides);
    ``connections`` explicit + by name; ``stimuli`` with indexed targets; ``record`` the
    ``component.variable`` names to record.
    """

    scenario: Scenario
    variables: Mapping[str, Mapping[str, VariableInfo]]
    parameters: Mapping[str, Mapping[str, Mapping[str, Value]]]
    connections: tuple[ConnectionSpec, ...]
    stimuli: tuple[StimulusSpec, ...]
    record: tuple[str, ...]


def _read_description(comp: ComponentSpec, ck: _Checker, require_binary: bool = False) -> dict[str, VariableInfo]:
    from robopid.cosim.errors import FmuFileError
    from robopid.cosim.fmu import check_fmu

    try:  # the master's own checks (FMI 2.0, Co-Simulation, binary for this platform), before any run
        md = check_fmu(comp.fmu, require_binary=require_binary)
    except FmuFileError as exc:
        ck.add(f"components.{comp.name}.fmu", str(exc))
        return {}
    return {
        v.name: VariableInfo(v.name, v.causality or "local", v.variability or "continuous", v.type,
                             _declared_unit(v))
        for v in md.modelVariables
    }


def _indices(base: str, variables: Mapping[str, VariableInfo]) -> list[str]:
    """``base[1..n]`` names present in ``variables`` in index order."""
    found = []
    for name in variables:
        m = _INDEXED.match(name)
        if m and m.group("base") == base:
            found.append((int(m.group("index")), name))
    return [n for _, n in sorted(found)]


def _expand_name(var: str, variables: Mapping[str, VariableInfo]) -> list[str] | None:
    """``var`` itself, or ``var[1..n]`` when only the indexed form exists; None if unknown."""
    if var in variables:
        return [var]
    return _indices(var, variables) or None


def _unknown(comp: str, var: str, variables: Mapping[str, VariableInfo], fmu: Path, allowed=None) -> str:
    pool = [n for n, v in variables.items() if allowed is None or v.causality in allowed]
    bases = {(_INDEXED.match(n).group("base") if _INDEXED.match(n) else n) for n in pool}
    m = _INDEXED.match(var)
    if m and m.group("base") in bases:
        n = len(_indices(m.group("base"), variables))
        return f"{var}: index out of range, {fmu.name} has {m.group('base')}[1..{n}]"
    word = m.group("base") if m else var
    return f"{fmu.name} has no variable {word!r}{_suggest(word, sorted(bases))}"


_SETTABLE = ("parameter", "input")


def _check_value(name: str, value, info: VariableInfo, path: str, ck: _Checker) -> None:
    ok = {
        "Real": _is_number(value),
        "Integer": _is_int(value),
        "Enumeration": _is_int(value),
        "Boolean": isinstance(value, bool),
        "String": isinstance(value, str),
    }.get(info.type, True)
    if not ok:
        ck.add(path, f"{name} is {info.type}, got {_type_name(value)} {value!r}")
    if info.causality not in _SETTABLE or info.variability == "constant":
        ck.add(path, f"{name} cannot be set: causality {info.causality}, variability {info.variability}")


def _resolve_values(comp: ComponentSpec, values: Mapping[str, Value], prefix: str, variables, ck: _Checker,
                    parameter_only: bool) -> dict[str, Value]:
    out: dict[str, Value] = {}
    for name, value in values.items():
        # problems name the TOML key: the array's base name for expanded array values
        m = _INDEXED.match(name)
        key = f"{prefix}.{m.group('base') if m else name}"
        names = _expand_name(name, variables)
        if names is None:
            allowed = ("parameter",) if parameter_only else _SETTABLE
            ck.add(key, _unknown(comp.name, name, variables, comp.fmu, allowed))
            continue
        for n in names:
            info = variables[n]
            if parameter_only and info.causality != "parameter":
                ck.add(key, f"{n} is not a parameter of {comp.fmu.name} (causality {info.causality}); "
                       "set it under start")
                continue
            _check_value(n, value, info, key, ck)
            out[n] = value
    return out


def _resolve(scenario: Scenario, descriptions: Mapping[str, Mapping[str, VariableInfo]], ck: _Checker
             ) -> ResolvedScenario:
    comps = scenario.components
    known = {n: d for n, d in descriptions.items()}

    def lookup(ref: str, path: str, causalities) -> list[str] | None:
        comp, var = ref.split(".", 1)
        if comp not in known:
            return [ref]  # FMU not available: checked at run time
        names = _expand_name(var, known[comp])
        if names is None:
            ck.add(path, _unknown(comp, var, known[comp], comps[comp].fmu, causalities))
            return None
        bad = [n for n in names if known[comp][n].causality not in causalities]
        if bad:
            ck.add(path, f"{comp}.{bad[0]} has causality {known[comp][bad[0]].causality}; expected "
                   f"{' or '.join(causalities)}")
            return None
        return [f"{comp}.{n}" for n in names]

    # values per component, then per variant
    base_values: dict[str, dict[str, Value]] = {}
    for name, c in comps.items():
        vals: dict[str, Value] = {}
        if name in known:
            vals.update(_resolve_values(c, c.parameters, f"components.{name}.parameters", known[name], ck, True))
            vals.update(_resolve_values(c, c.start, f"components.{name}.start", known[name], ck, False))
        else:
            vals.update(c.parameters)
            vals.update(c.start)
        base_values[name] = vals
    per_variant: dict[str, dict[str, Mapping[str, Value]]] = {}
    for k, v in enumerate(scenario.variants, start=1):
        vals = {n: dict(b) for n, b in base_values.items()}
        for ref, value in v.overrides.items():
            comp, var = ref.split(".", 1)
            if comp in known:
                vals[comp].update(_resolve_values(comps[comp], {var: value}, f"variants[{k}].{comp}", known[comp],
                                                  ck, False))
            else:
                vals[comp][var] = value
        per_variant[v.label] = {n: _frozen(d) for n, d in vals.items()}

    # connections: explicit, then equal names
    connections: list[ConnectionSpec] = []
    targets: dict[str, str] = {}
    for k, c in enumerate(scenario.connections, start=1):
        src = lookup(c.source, f"connections[{k}].from", ("output",))
        dst = lookup(c.target, f"connections[{k}].to", ("input",))
        if src is None or dst is None:
            continue
        if len(src) != len(dst):
            ck.add(f"connections[{k}]", f"{c.source} has {len(src)} elements, {c.target} has {len(dst)}")
            continue
        for s, d in zip(src, dst):
            if d in targets:
                ck.add(f"connections[{k}].to", f"{d} is already driven by {targets[d]}")
                continue
            s_info = known[s.split(".", 1)[0]].get(s.split(".", 1)[1])
            d_info = known[d.split(".", 1)[0]].get(d.split(".", 1)[1])
            if s_info is not None and d_info is not None:
                if s_info.type != d_info.type:
                    ck.add(f"connections[{k}]", f"type mismatch: {s} is {s_info.type}, {d} is {d_info.type}")
                elif c.gain is None and s_info.unit and d_info.unit and s_info.unit != d_info.unit:
                    ck.add(f"connections[{k}]", f"unit mismatch: {s} is in {s_info.unit}, {d} in {d_info.unit}; "
                           "give a gain (and offset) that converts, e.g. gain = 1.0 if the units are "
                           "really the same")
            targets[d] = s
            connections.append(ConnectionSpec(s, d, c.gain, c.offset))
    stim_targets = set()
    stimuli: list[StimulusSpec] = []
    for s in scenario.stimuli:
        names = lookup(s.target, f"{s.key}.target", ("input",))
        if names is None:
            continue
        for i, n in enumerate(names):
            fields_ = s.fields
            if s.kind == "noise" and len(names) > 1:  # independent channels for an expanded target
                fields_ = _frozen({**s.fields, "seed": int(s.fields["seed"]) + i})
            stimuli.append(StimulusSpec(n, s.kind, fields_, s.key))
            if s.kind != "noise":
                if n in targets:
                    ck.add(f"{s.key}.target", f"{n} is driven by the connection from {targets[n]}; "
                           "only a noise stimulus can be added to a connection")
                stim_targets.add(n)
    if scenario.info.connect_by_name and len(known) == len(comps):
        outputs: dict[str, list[str]] = {}
        for cname, vars_ in known.items():
            for vname, info in vars_.items():
                if info.causality == "output":
                    outputs.setdefault(vname, []).append(cname)
        for cname, vars_ in known.items():
            for vname, info in vars_.items():
                ref = f"{cname}.{vname}"
                if info.causality != "input" or ref in targets or ref in stim_targets:
                    continue
                sources = [o for o in outputs.get(vname, []) if o != cname]
                if len(sources) == 1:
                    targets[ref] = f"{sources[0]}.{vname}"
                    connections.append(ConnectionSpec(f"{sources[0]}.{vname}", ref))
                elif len(sources) > 1:
                    ck.add("connections", f"input {ref} matches outputs of several components {sources}; "
                           "connect it explicitly and set scenario.connect_by_name = false")
    for s in stimuli:
        if s.kind == "noise" and s.target not in targets and len(known) == len(comps):
            ck.add(f"{s.key}.target", f"noise on {s.target}: the input has no connection to add the noise to")

    # recorded variables
    if scenario.record.variables == "all outputs":
        record = tuple(f"{c}.{n}" for c, vars_ in known.items() for n, i in vars_.items() if i.causality == "output")
    else:
        rec: list[str] = []
        for k, ref in enumerate(scenario.record.variables, start=1):
            names = lookup(ref, f"record.variables[{k}]", ("output", "input", "parameter", "calculatedParameter",
                                                           "local"))
            rec.extend(names or [])
        record = tuple(rec)
    # metrics signals must be recorded
    m = scenario.metrics
    for what, prefix in (("signal", m.signal), ("torque", m.torque)):
        comp, var = prefix.split(".", 1) if "." in prefix else ("", prefix)
        if comp in known and not _indices(var, known[comp]):
            ck.add(f"metrics.{what}", f"{comp} has no variables {var}[i] in {comps[comp].fmu.name}")
    _check_variant_fmus(scenario, known, connections, stimuli, record, per_variant, ck)
    return ResolvedScenario(
        scenario=scenario,
        variables=_frozen({n: _frozen(d) for n, d in known.items()}),
        parameters=_frozen(per_variant),
        connections=tuple(connections),
        stimuli=tuple(stimuli),
        record=record,
    )


def _check_variant_fmus(scenario: Scenario, known, connections, stimuli, record, per_variant, ck: _Checker) -> None:
    """A variant's replacement FMU (``fmu = {component = ...}``) must have every variable of its
    component that the scenario uses (connections, stimuli, record, values), same causality."""
    for k, v in enumerate(scenario.variants, start=1):
        for name, file in v.fmus.items():
            if name not in known or not file.is_file():
                continue  # missing files: reported by resolve_scenario
            spec = scenario.components[name]
            replacement = _read_description(ComponentSpec(name, file, spec.parameters, spec.start,
                                                          spec.step_multiple), ck)
            used = {ref.split(".", 1)[1] for c in connections for ref in (c.source, c.target)
                    if ref.split(".", 1)[0] == name}
            used |= {s.target.split(".", 1)[1] for s in stimuli if s.target.split(".", 1)[0] == name}
            used |= {ref.split(".", 1)[1] for ref in record if ref.split(".", 1)[0] == name}
            used |= set(per_variant[v.label][name])
            for var in sorted(used):
                mine, theirs = known[name].get(var), replacement.get(var)
                if theirs is None:
                    ck.add(f"variants[{k}].fmu.{name}", f"{file.name} has no variable {var!r}, which the "
                           f"scenario uses (from {spec.fmu.name})")
                elif mine is not None and mine.causality != theirs.causality:
                    ck.add(f"variants[{k}].fmu.{name}", f"{file.name}: {var} has causality {theirs.causality}, "
                           f"{spec.fmu.name} has {mine.causality}")


def variant_fmu(scenario: Scenario, label: str, component: str) -> Path:
    """The FMU file of ``component`` in the variant ``label`` (its ``fmu`` override, else the component's)."""
    for v in scenario.variants:
        if v.label == label and component in v.fmus:
            return v.fmus[component]
    return scenario.components[component].fmu


def resolve_scenario(scenario: Scenario, require_binaries: bool = False) -> ResolvedScenario:
    """Expand and check every name of ``scenario`` against its FMUs, which must all exist.

    Every FMU goes through the master's file checks (`robopid.cosim.fmu.check_fmu`: ZIP
    archive, safe member names, FMI 2.0, Co-Simulation); with ``require_binaries`` (what
    `run_scenario` asks) also a binary for this platform, so that nothing runs when one is missing.
    A variant's replacement FMU (``fmu.<component> = "file.fmu"``) is checked when present: it
    must have every variable of the component the scenario uses, with the same causality; with
    ``require_binaries`` it must exist.

    Raises
    ------
    ScenarioError
        Missing or unreadable FMU files, unknown variables, wrong types, conflicting connections.
    """
    ck = _Checker(str(scenario.path))
    descriptions = {}
    for name, c in scenario.components.items():
        if not c.fmu.is_file():
            ck.add(f"components.{name}.fmu", f"FMU file not found: {c.fmu} (build it with `{_build_command(c.fmu)}`)")
        else:
            descriptions[name] = _read_description(c, ck, require_binaries)
    for k, v in enumerate(scenario.variants, start=1):  # variant FMUs: checked when present, required to run
        for name, file in v.fmus.items():
            if not file.is_file():
                if require_binaries:
                        ck.add(f"variants[{k}].fmu.{name}",
                           f"FMU file not found: {file} (build it with `{_build_command(file)}`)")
            else:
                _read_description(ComponentSpec(name, file), ck, require_binaries)
    if ck.problems:
        raise ScenarioError(ck.problems)
    resolved = _resolve(scenario, descriptions, ck)
    if ck.problems:
        raise ScenarioError(ck.problems)
    return resolved


# ---------------------------------------------------------------------------------------
# running a scenario


@dataclass(frozen=True)
class RunReport:
    """What `run_scenario` wrote and found.

    ``failures`` maps a failed variant's label to its error message; ``metrics`` holds
    `robopid.metrics.MetricsRow` for the variants that completed.
    """

    out_dir: Path
    results_csv: Path | None
    summary_md: Path
    figures: tuple[Path, ...]
    metrics: tuple
    completed: tuple[str, ...]
    failures: Mapping[str, str]
    resumed: tuple[str, ...] = ()
    interrupted: str | None = None
    partial_csv: Path | None = None
    interrupted_by: str = "SIGINT"  #: "SIGINT" or "SIGTERM" when ``interrupted``

    @property
    def exit_code(self) -> int:
        """0 when every variant completed, 1 when one failed, 130 / 143 after SIGINT / SIGTERM."""
        if self.interrupted is not None:
            return EXIT_TERMINATED if self.interrupted_by == "SIGTERM" else EXIT_INTERRUPTED
        return 1 if self.failures else 0


#: exit code of ``robopid run`` after Ctrl-C / SIGINT (the shell convention 128 + SIGINT)
EXIT_INTERRUPTED = 130
#: exit code of ``robopid run`` after SIGTERM (128 + 15)
EXIT_TERMINATED = 143


def _write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file next to ``path``, then rename it over ``path``."""
    import tempfile

    from robopid.files import publish

    with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.", suffix=".tmp", delete=False,
                                     encoding="utf-8") as fh:
        tmp = fh.name
        try:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        except BaseException:
            fh.close()
            os.unlink(tmp)
            raise
    publish(tmp, path)


def _signal(stim: StimulusSpec):
    from robopid.cosim import stimuli as st

    f = stim.fields
    if stim.kind == "constant":
        return st.Constant(float(f["value"]))
    if stim.kind == "step":
        return st.Step(time_s=float(f["time"]), before=float(f["before"]), after=float(f["after"]))
    if stim.kind == "ramp":
        return st.Ramp(slope=float(f["slope"]), start_s=float(f["start_time"]), offset=float(f["offset"]),
                       stop_s=float(f["stop_time"]))
    if stim.kind == "sine":
        return st.Sine(amplitude=float(f["amplitude"]), frequency_hz=float(f["frequency_hz"]),
                       phase_rad=float(f["phase"]), offset=float(f["offset"]))
    if stim.kind == "table":
        return st.Table(tuple(f["times"]), tuple(f["values"]), f["interpolation"], source=stim.key or stim.target)
    filt = None if f["filter"] == "none" else f["filter"]
    return st.GaussianNoise(std=float(f["std"]), cutoff_hz=None if f["cutoff_hz"] is None else float(f["cutoff_hz"]),
                            seed=int(f["seed"]), filter=filt, order=int(f["order"]), mean=float(f["mean"]))


def _plain(value):
    """Tuples -> lists, recursively (the job is JSON)."""
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


def variant_job(resolved: ResolvedScenario, label: str) -> dict:
    """Everything needed to simulate variant ``label``, as plain JSON-compatible data.

    Keys: ``components`` (name, fmu path, parameters, start values, step_multiple),
    ``connections``, ``stimuli`` (target, kind, fields), ``experiment`` (start, stop, step in s,
    algorithm), ``record`` and ``record_every``.  `system_from_job` builds the master's objects
    from it; the isolated child process receives exactly this (as JSON, never a pickle).
    """
    sc = resolved.scenario
    components = []
    for name, comp in sc.components.items():
        values = resolved.parameters[label][name]
        variables = resolved.variables[name]
        components.append({
            "name": name,
            "fmu": str(variant_fmu(sc, label, name)),
            "parameters": {k: v for k, v in values.items() if variables[k].causality == "parameter"},
            "start": {k: v for k, v in values.items() if variables[k].causality != "parameter"},
            "step_multiple": comp.step_multiple,
        })
    ex = sc.experiment
    return _plain({
        "label": label,
        "components": components,
        "connections": [{"source": c.source, "target": c.target, "gain": c.gain, "offset": c.offset}
                        for c in resolved.connections],
        "stimuli": [{"target": s.target, "kind": s.kind, "key": s.key, "fields": dict(s.fields)}
                    for s in resolved.stimuli],
        "experiment": {"start": ex.start, "stop": ex.stop, "step": ex.step, "algorithm": ex.algorithm},
        "record": list(resolved.record),
        "record_every": sc.record.every,
    })


def system_from_job(job: Mapping):
    """The master's ``(System, Experiment)`` from a `variant_job` dictionary."""
    from robopid.cosim.algorithm import CouplingScheme
    from robopid.cosim.connections import Connection
    from robopid.cosim.master import Component, Experiment, System

    components = [Component(c["name"], Path(c["fmu"]), dict(c["parameters"]), dict(c["start"]),
                            int(c["step_multiple"])) for c in job["components"]]
    connections = [Connection.between(c["source"], c["target"], c["gain"], c["offset"]) for c in job["connections"]]
    stimuli = [(s["target"], _signal(StimulusSpec(s["target"], s["kind"], _frozen(s["fields"]), s.get("key", ""))))
               for s in job["stimuli"]]
    ex = job["experiment"]
    scheme = CouplingScheme.JACOBI if ex["algorithm"] == "jacobi" else CouplingScheme.GAUSS_SEIDEL
    experiment = Experiment(float(ex["start"]), float(ex["stop"]), float(ex["step"]), scheme)
    return System(components, connections, stimuli), experiment


def _build_command(fmu_path) -> str:
    from .fmu.builder import build_command

    return build_command(fmu_path)


def build_system(resolved: ResolvedScenario, label: str):
    """The master's ``(System, Experiment)`` for the variant ``label`` of a resolved scenario."""
    return system_from_job(variant_job(resolved, label))


def _save_results(results, path: str) -> None:
    """Results -> ``.npz`` of plain float arrays and a name array (read back with allow_pickle=False)."""
    import numpy as np

    with open(path, "wb") as fh:
        np.savez(fh, time=np.asarray(results.time, dtype=np.float64),
                 values=np.asarray(results.values, dtype=np.float64), names=np.asarray(list(results.names), dtype=str))


def _load_results(path: str):
    import numpy as np

    from robopid.cosim.recorders import Results

    with np.load(path, allow_pickle=False) as data:
        return Results(data["time"].copy(), [str(n) for n in data["names"]], data["values"].copy())


def _variant_worker_main(job_file: str, result_file: str) -> int:  # pragma: no cover - runs in a child
    """Child process: simulate the JSON job, print progress lines, write the outcome.

    The outcome is ``result_file`` (JSON: status "done" or "error", error kind, message,
    time) and, for "done" (or an FMU error with partial rows), ``result_file + ".npz"``.  SIGINT
    is ignored here: Ctrl-C in a terminal reaches the whole process group, and the parent
    decides (it ends this process and keeps what is complete).
    """
    import json
    import signal

    from robopid import interrupts

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    with open(job_file, encoding="utf-8") as fh:
        job = json.load(fh)
    outcome: dict = {"status": "done"}
    try:
        from robopid.cosim.master import simulate

        def progress(k, n):
            print(f"progress {k} {n}", flush=True)

        system, experiment = system_from_job(job)
        # SIGTERM (the parent stopping the run, or the parent gone): stop between two steps and
        # hand the rows recorded so far to the parent
        with interrupts.interruptible(deferred=True):
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to decide
            results = simulate(system, experiment, record=job["record"], record_every=job["record_every"],
                               progress=progress)
        _save_results(results, result_file + ".npz")
    except KeyboardInterrupt as exc:
        outcome = {"status": "interrupted", "signal": getattr(exc, "signal_number", signal.SIGTERM)}
        partial = getattr(exc, "partial_results", None)
        if partial is not None and len(partial):
            _save_results(partial, result_file + ".npz")
            outcome["partial_rows"] = len(partial)
    except Exception as exc:  # reported to the parent, which lists it as the variant's failure
        outcome = {"status": "error", "kind": type(exc).__name__, "message": str(exc),
                   "time_s": getattr(exc, "time_s", None)}
        partial = getattr(exc, "partial_results", None)
        if partial is not None and len(partial):
            _save_results(partial, result_file + ".npz")
            outcome["partial_rows"] = len(partial)
    tmp = result_file + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(outcome, fh)
    os.replace(tmp, result_file)
    return 0


def _die_with_parent() -> None:  # pragma: no cover - runs in a child
    """Linux: have the kernel send SIGTERM to this process when its parent dies (a killed
    ``robopid run`` must not leave a simulation running)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, 15, 0, 0, 0)  # PR_SET_PDEATHSIG, SIGTERM
        if os.getppid() == 1:  # the parent died before the call: nobody to report to
            os._exit(1)
    except (OSError, AttributeError):
        pass


class VariantFailed(RobopidError):
    """A variant's simulation failed (in a child process); ``time_s`` when the master knew it.

    ``partial_results`` holds the rows recorded before an FMU error (`robopid.cosim.Results`), or None.
    """

    def __init__(self, kind: str, message: str, time_s: float | None = None, partial_results=None):
        self.kind = kind
        self.time_s = time_s
        self.partial_results = partial_results
        super().__init__(f"{kind}: {message}")


def _stop_child(proc) -> None:
    """SIGTERM the variant process (it stops between two steps and saves its rows), then wait:
    10 s, then SIGKILL. Never leaves it running."""
    import subprocess

    from robopid import interrupts

    with interrupts.interruptible(deferred=True):  # a second Ctrl-C must not abandon the child
        try:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        finally:
            interrupts._state["pending"] = None


def _simulate_isolated(job: Mapping, progress):
    """Run `simulate` for a `variant_job` in a fresh Python process; an FMU crash cannot take the caller down.

    The child is ``python -c`` (not multiprocessing), so the caller's ``__main__`` is never
    re-imported; the job travels as JSON and the result as JSON + ``.npz`` (plain arrays, read
    with ``allow_pickle=False``) in a temporary directory: nothing is unpickled.  On
    KeyboardInterrupt (SIGINT in this process) the child is terminated and the interrupt re-raised.
    """
    import json
    import subprocess
    import tempfile

    import robopid

    package_root = str(Path(robopid.__file__).resolve().parents[1])
    env = dict(os.environ)
    env["PYTHONPATH"] = package_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    with tempfile.TemporaryDirectory(prefix="robopid-variant-") as tmp:
        job_file, result = os.path.join(tmp, "job.json"), os.path.join(tmp, "result.json")
        # the child's own temporary folders (FMU extractions) go inside this one, so they are
        # removed with it even when an FMU crashes the child before its exit handlers run
        env["TMPDIR"] = tmp
        with open(job_file, "w", encoding="utf-8") as fh:
            json.dump(job, fh)
        # SIGINT ignored before anything is imported: Ctrl-C in a terminal reaches this child too
        code = ("import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); import sys; "
                "from robopid.scenario import _variant_worker_main as m; sys.exit(m(sys.argv[1], sys.argv[2]))")
        proc = subprocess.Popen([sys.executable, "-c", code, job_file, result], stdout=subprocess.PIPE, text=True,
                                env=env)
        try:
            for line in proc.stdout:
                parts = line.split()
                if len(parts) == 3 and parts[0] == "progress":
                    if progress is not None:
                        progress(int(parts[1]), int(parts[2]))
                else:
                    sys.stdout.write(line)  # anything else the FMUs print
        except BaseException as exc:  # SIGINT/SIGTERM (or a failing progress callback): end the child first
            _stop_child(proc)
            if isinstance(exc, KeyboardInterrupt):  # with the rows the child recorded before it stopped
                from robopid.interrupts import as_run_interrupted

                stopped = as_run_interrupted(exc)
                if os.path.exists(result) and os.path.exists(result + ".npz"):
                    stopped.partial_results = _load_results(result + ".npz")
                if stopped is not exc:
                    raise stopped from None
            raise
        finally:
            proc.stdout.close()
            returncode = proc.wait()
        if not os.path.exists(result):
            raise VariantFailed("ProcessDied", f"the simulation process exited with code {returncode} "
                                "without a result (FMU crash?)")
        with open(result, encoding="utf-8") as fh:
            outcome = json.load(fh)
        rows = _load_results(result + ".npz") if os.path.exists(result + ".npz") else None
    if outcome["status"] == "done":
        return rows
    raise VariantFailed(outcome["kind"], outcome["message"], outcome.get("time_s"), rows)


def _columns(runs) -> dict:
    """``[(label, Results)]`` -> results.csv-like columns ``variant``, ``time``, names."""
    import numpy as np

    names = runs[0][1].names
    cols: dict = {"variant": np.concatenate([np.full(len(r.time), lab, dtype=object) for lab, r in runs]).astype(str),
                  "time": np.concatenate([r.time for _, r in runs])}
    for n in names:
        cols[n] = np.concatenate([r[n] for _, r in runs])
    return cols


def _tuning_lines(resolved: ResolvedScenario) -> list[str]:
    """Gains, Ms and Mn for every distinct controller λ of the variants (markdown lines)."""
    from robopid.markdown import md_cell

    lambdas: dict[float, list[str]] = {}
    for label, comps in resolved.parameters.items():
        for name, values in comps.items():
            if "lambda" in values and _is_number(values["lambda"]):
                lambdas.setdefault(float(values["lambda"]), []).append(label)
    if not lambdas:
        return []
    try:
        from robopid.control.analysis import max_sensitivity, noise_sensitivity
        from robopid.control.tuning import lambda_tuning
    except ImportError as exc:  # pragma: no cover - the control package is part of robopid
        return [f"(controller gains unavailable: {exc})"]
    h = resolved.scenario.experiment.step
    lines = ["| λ (s) | kp (1/s²) | ki (1/s³) | kd (1/s) | Tf (s) | Ms ideal | Ms sampled at h | Mn = kd/Tf (1/s²) "
             "| variants |", "|---|---|---|---|---|---|---|---|---|"]
    for lam, labels in sorted(lambdas.items(), reverse=True):
        try:
            g = lambda_tuning(lam)
            ms0, msh, mn = max_sensitivity(g), max_sensitivity(g, h), noise_sensitivity(g)
        except RobopidError as exc:
            lines.append(f"| {lam:g} | {md_cell(exc)} | | | | | | | {md_cell(', '.join(labels))} |")
            continue
        lines.append(f"| {lam:g} | {g.kp:.6g} | {g.ki:.6g} | {g.kd:.6g} | {g.Tf:.6g} | {ms0:.4f} | {msh:.4f} "
                     f"| {mn:.6g} | {md_cell(', '.join(labels))} |")
    lines.append("")
    lines.append(f"Ms sampled: the loop sampled at the communication step h = {h:g} s (ZOH).")
    return lines


def _partial_labels(path: Path) -> set:
    """Variant labels present in a partial.csv (empty when unreadable)."""
    import csv

    try:
        with path.open(newline="", encoding="utf-8") as fh:
            return {row[0] for row in csv.reader(fh) if row}
    except OSError:
        return set()


def _summary(resolved: ResolvedScenario, rows, failures, completed, figures, out_dir: Path, resumed=(),
             interrupted: str | None = None, partial_csv: Path | None = None, interrupted_by: str = "SIGINT") -> str:
    from robopid.markdown import md_code, md_line
    from robopid.metrics import format_metrics_markdown

    sc = resolved.scenario
    ex = sc.experiment
    lines = [f"# {sc.name}", ""]
    if sc.info.description:
        lines += [sc.info.description, ""]
    lines += [f"Scenario file: `{sc.path}`", "",
              f"Experiment: t = {ex.start:g} … {ex.stop:g} s, step h = {ex.step:g} s, {ex.algorithm}, "
              f"recorded every {sc.record.every} step(s).", ""]
    lines += ["## Components", ""]
    for name, comp in sc.components.items():
        vals = ", ".join(f"{k} = {v!r}" for k, v in {**comp.parameters, **comp.start}.items()) or "defaults"
        lines.append(f"- `{name}`: `{comp.fmu.name}` (step multiple {comp.step_multiple}); {vals}")
    lines += ["", "## Stimuli", ""]
    for s in resolved.stimuli:
        lines.append(f"- `{s.target}`: {s.kind} " + ", ".join(f"{k} = {v!r}" for k, v in s.fields.items()))
    lines += ["", "## Variants", ""]
    if resumed:
        lines += [f"Resumed (`--resume`): {len(resumed)} variant(s) kept from the previous run, not re-run: "
                  + ", ".join(md_code(lab) for lab in resumed), ""]
    if interrupted is not None:
        missing = [v.label for v in sc.variants if v.label not in completed and v.label not in failures]
        lines += [f"**INTERRUPTED** ({interrupted_by}) during variant {md_code(interrupted)}: results.csv holds the "
                  f"completed variants only"
                  + (f"; the rows of {md_code(interrupted)} recorded before the signal are in `partial.csv`"
                     if partial_csv is not None and interrupted in _partial_labels(partial_csv) else "")
                  + ". Missing: " + ", ".join(md_code(lab) for lab in missing)
                  + "; run again with `--resume` to finish.", ""]
    for v in sc.variants:
        if v.label in resumed:
            status = "completed (previous run, resumed)"
        elif v.label in completed:
            status = "completed"
        elif v.label == interrupted:
            status = f"**INTERRUPTED** ({interrupted_by}; its partial rows are not in results.csv)"
        elif interrupted is not None and v.label not in failures:
            status = "not run (interrupted)"
        else:
            status = f"**FAILED**: {md_line(failures.get(v.label, 'not run'))}"
        ov = ", ".join([f"{k} FMU = {f.name}" for k, f in v.fmus.items()]
                       + [f"{k} = {val!r}" for k, val in v.overrides.items()]) or "no overrides"
        lines.append(f"- {md_code(v.label)}: {md_line(ov)} — {status}")
    tuning = _tuning_lines(resolved)
    if tuning:
        lines += ["", "## Controller tuning (eq 25), Ms (eq 27), Mn (eq 26)", ""] + tuning
    lines += ["", "## Metrics", ""]
    m = sc.metrics
    if rows:
        lines.append(f"Signal `{m.signal}[i]`, torque `{m.torque}[i]`, band ±{100 * m.tolerance:g} % of the step"
                     + (f", disturbance at t = {m.disturbance_time:g} s" if m.disturbance_time is not None else "")
                     + ". Times in s, errors and peaks in the signal's unit (rad), IAE in rad·s, torque in N·m; "
                       "'not reached': not within the band by the end of the window.")
        lines += ["", format_metrics_markdown(rows)]
    else:
        lines.append("No metrics (no completed variant, or no reference values).")
    for label, msg in failures.items():
        if label.startswith("metrics:"):
            lines.append(f"- {md_line(label)}: {md_line(msg)}")
    if figures:
        lines += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures]
    run_failures = {k: v for k, v in failures.items() if not k.startswith("metrics:")}
    if run_failures:
        lines += ["", "## Failures", ""] + [f"- {md_code(k)}: {md_line(v)}" for k, v in run_failures.items()]
    if partial_csv is not None:
        lines += ["", f"Rows recorded before a failure or the interruption are in `{partial_csv.name}` "
                  "(not in results.csv)."]
    return "\n".join(lines) + "\n"


def run_scenario(scenario, out_dir, progress: bool = True, resume: bool = False, isolate: bool = True) -> RunReport:
    """Run every variant of a scenario and write ``results.csv``, ``summary.md`` and figures.

    Parameters
    ----------
    scenario : Scenario or str or Path
        A parsed scenario or the path of a scenario file.
    out_dir : str or Path
        Output directory (created).
    progress : bool
        Show tqdm progress bars (variants, and steps of the running variant) on stderr.
    resume : bool
        Keep the variants already in ``out_dir/results.csv`` from a previous run of the
        *same* scenario file (checked by its SHA-256) and run only the others; each kept variant
        is named on stderr ("already completed ... skipped"), in ``summary.md`` and in
        ``RunReport.resumed``.
    isolate : bool
        Simulate each variant in its own Python process (default): an FMU that crashes or
        cannot be instantiated twice in one process cannot affect the other variants.

    Returns
    -------
    RunReport
        Paths written, metrics rows and failures.  A variant that fails does not stop the
        others: they complete and are written, the failure is listed in ``summary.md`` and
        ``RunReport.exit_code`` is 1; rows an FMU recorded before its error go to ``partial.csv``.
        KeyboardInterrupt (Ctrl-C, SIGINT) during a variant stops the run: the completed variants
        stay in ``results.csv`` (the interrupted one's rows are dropped), ``summary.md`` says so,
        ``RunReport.interrupted`` names the variant and ``exit_code`` is 130.
        ``results.csv``, ``partial.csv`` and ``summary.md`` are written atomically (temporary file
        in the same directory, then ``os.replace``).

    Raises
    ------
    ScenarioError
        Before anything runs, for any problem of the scenario or its FMUs.
    """
    from robopid.files import FolderInUse, folder_lock

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    resolved = resolve_scenario(scenario, require_binaries=True)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        lock = folder_lock(out_dir).__enter__()
    except FolderInUse as exc:
        raise ScenarioError([Problem(str(scenario.path), "", str(exc))]) from None
    try:
        return _run_scenario_in(scenario, resolved, out_dir, progress, resume, isolate)
    finally:
        lock.__exit__(None, None, None)


#: The run's stamp in its output folder: the scenario's digest, and the row count and SHA-256 of
#: each completed variant's block of results.csv (checked by --resume).
STAMP_NAME = ".robopid-run.json"


def _variant_digest(label: str, results) -> dict:
    import hashlib

    from robopid.cosim.recorders import _format_block

    return {"rows": len(results), "sha256": hashlib.sha256(_format_block(str(label), results).encode()).hexdigest()}


def _resume_from(out_dir: Path, results_path: Path, stamp_path: Path, digest: str, scenario) -> dict:
    """The variants of results.csv that --resume may keep: the stamp names this scenario and
    each block still has its recorded row count and checksum. Anything else is run again, with
    a message; a corrupted file is never a traceback."""
    import json

    from robopid.cosim.recorders import read_results_csv

    if not results_path.is_file():
        return {}
    try:
        stamp = json.loads(stamp_path.read_text(encoding="utf-8")) if stamp_path.is_file() else {}
    except (OSError, ValueError):
        stamp = {}
    if not isinstance(stamp, dict) or stamp.get("scenario_sha256") != digest:
        raise ScenarioError([Problem(str(scenario.path), "", f"cannot resume in {out_dir}: its results.csv "
                                     "comes from another version of this scenario (or none); run without "
                                     "--resume")])
    try:
        done = read_results_csv(results_path)
    except (OSError, ValueError, IndexError, StopIteration, UnicodeDecodeError) as exc:
        print(f"robopid run: {results_path} cannot be read ({type(exc).__name__}: {exc}); running every variant "
              "again", file=sys.stderr, flush=True)
        return {}
    recorded = stamp.get("variants", {})
    kept = {}
    for label, results in done.items():
        if recorded.get(label) == _variant_digest(label, results):
            kept[label] = results
        else:
            print(f"robopid run: variant {label!r} in {results_path} does not match the rows and checksum recorded "
                  "when it completed (changed or corrupted): running it again", file=sys.stderr, flush=True)
    return kept


def _run_scenario_in(scenario, resolved, out_dir: Path, progress: bool, resume: bool, isolate: bool) -> RunReport:
    """run_scenario's work, with the output folder's lock held."""
    import hashlib
    import json

    from robopid.cosim.recorders import write_results_csv
    from robopid.metrics import MetricsError, metrics_table

    results_path = out_dir / "results.csv"
    stamp_path = out_dir / STAMP_NAME
    try:
        digest = hashlib.sha256(scenario.path.read_bytes()).hexdigest()
    except OSError:
        digest = ""
    done = _resume_from(out_dir, results_path, stamp_path, digest, scenario) if resume else {}
    digests: dict = {}
    # the stamp names the scenario that results.csv comes from: written right after results.csv
    # (a run whose variants all fail leaves an older results.csv and its own stamp alone)
    labels = [v.label for v in scenario.variants]
    failures: dict[str, str] = {}
    runs: dict = {lab: done[lab] for lab in labels if lab in done}
    resumed = tuple(runs)
    for lab in resumed:
        print(f"robopid run: variant {lab!r} already completed in {results_path} (--resume): skipped",
              file=sys.stderr, flush=True)
    partials: dict = {}
    interrupted: str | None = None
    interrupted_by = "SIGINT"

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(labels), desc=scenario.name, unit="variant", initial=len(runs))
    try:
        for label in labels:
            if label in runs:
                continue
            if bar is not None:
                bar.set_postfix_str(label)
            step_bar = None
            callback = None
            if progress:
                from tqdm import tqdm

                step_bar = tqdm(total=1, desc=f"  {label}", unit="step", leave=False,
                                disable=not sys.stderr.isatty())  # per-step bar only on a terminal

                def callback(k, n, _b=step_bar):
                    _b.total = n
                    _b.update(k - _b.n)
            try:
                job = variant_job(resolved, label)
                if isolate:
                    runs[label] = _simulate_isolated(job, callback)
                else:
                    from robopid.cosim.master import simulate

                    from robopid import interrupts

                    system, experiment = system_from_job(job)
                    # the FMUs run in this process: a signal is noted and raised between two steps,
                    # never inside an FMU call (it would come back as fmi2Fatal)
                    with interrupts.interruptible(deferred=True):
                        runs[label] = simulate(system, experiment, record=job["record"],
                                               record_every=job["record_every"], progress=callback)
            except KeyboardInterrupt as exc:  # SIGINT/SIGTERM: keep what is complete; its rows -> partial.csv
                interrupted = label
                interrupted_by = getattr(exc, "signal_name", "SIGINT")
                partial = getattr(exc, "partial_results", None)
                if partial is not None and len(partial):
                    partials[label] = partial
                break
            except Exception as exc:  # a failing variant must not lose the others
                time_s = getattr(exc, "time_s", None)
                where = f" at t = {time_s:.6g} s" if time_s is not None else ""
                kind = exc.kind if isinstance(exc, VariantFailed) else type(exc).__name__
                message = str(exc).split(": ", 1)[1] if isinstance(exc, VariantFailed) else str(exc)
                failures[label] = f"{kind}{where}: {message}"
                partial = getattr(exc, "partial_results", None)
                if partial is not None and len(partial):
                    partials[label] = partial
            finally:
                if step_bar is not None:
                    step_bar.close()
            if bar is not None:
                bar.update(1)
            ordered = [(lab, runs[lab]) for lab in labels if lab in runs]
            if ordered and label in runs:
                write_results_csv(results_path, ordered)
                for lab, r in ordered:  # each variant's checksum once, when it completed (or was kept)
                    if lab not in digests:
                        digests[lab] = _variant_digest(lab, r)
                _write_text_atomic(stamp_path, json.dumps(
                    {"scenario_sha256": digest, "variants": {lab: digests[lab] for lab, _ in ordered}},
                    indent=1) + "\n")
    finally:
        if bar is not None:
            bar.close()
    if interrupted is not None:
        print(f"robopid run: interrupted ({interrupted_by}) during variant {interrupted!r}; results.csv holds "
              f"the {len(runs)} completed variant(s)" + (f", partial.csv the rows of {interrupted!r} so far"
                                                        if interrupted in partials else "")
              + "; continue with --resume", file=sys.stderr, flush=True)
    partial_path = out_dir / "partial.csv"
    if partials:
        names = next(iter(partials.values())).names
        write_results_csv(partial_path, [(lab, r) for lab, r in partials.items() if r.names == names])
    elif partial_path.exists():
        partial_path.unlink()  # stale: from a previous run

    ordered = [(lab, runs[lab]) for lab in labels if lab in runs]
    rows: list = []
    figures: list[Path] = []
    m = scenario.metrics
    if ordered:
        cols = _columns(ordered)
        if m.reference is not None:
            for lab, res in ordered:
                try:
                    rows += metrics_table(_columns([(lab, res)]), m.reference, joints=m.joints,
                                          disturbance_time=m.disturbance_time, signal=m.signal,
                                          torque=m.torque if any(n.startswith(m.torque + "[") for n in res.names)
                                          else None, tolerance=m.tolerance)
                except MetricsError as exc:
                    failures[f"metrics: {lab}"] = str(exc)
        from robopid.plots import plot_joint_responses, plot_torques

        fig = scenario.figures
        title = fig.title or scenario.name
        if interrupted is not None:  # Ctrl-C: leave quickly, no figures
            fig = FiguresSpec(responses=False, torques=False)
        try:
            if fig.responses:
                p = out_dir / "responses.png"
                plot_joint_responses(cols, p, joints=m.joints, reference=m.reference,
                                     disturbance_time=m.disturbance_time, title=title, prefix=m.signal, dpi=fig.dpi)
                figures.append(p)
            if fig.torques and any(n.startswith(m.torque + "[") for n in ordered[0][1].names):
                p = out_dir / "torques.png"
                plot_torques(cols, p, joints=m.joints, disturbance_time=m.disturbance_time, title=title,
                             prefix=m.torque, dpi=fig.dpi)
                figures.append(p)
        except MetricsError as exc:
            failures["metrics: figures"] = str(exc)
    summary = out_dir / "summary.md"
    _write_text_atomic(summary, _summary(resolved, rows, failures, [lab for lab, _ in ordered], figures, out_dir,
                                         resumed, interrupted, partial_path if partials else None,
                                         interrupted_by))
    return RunReport(
        out_dir=out_dir,
        results_csv=results_path if ordered else None,
        summary_md=summary,
        figures=tuple(figures),
        metrics=tuple(rows),
        completed=tuple(lab for lab, _ in ordered),
        failures=_frozen(failures),
        resumed=resumed,
        interrupted=interrupted,
        partial_csv=partial_path if partials else None,
        interrupted_by=interrupted_by,
    )


def run_command(argv: Sequence[str] | None = None) -> int:
    """``robopid run SCENARIO.toml [--out DIR] [--resume] [--no-progress]``; returns the exit code.

    Prints the metrics table; 0 when every variant completed, 1 when one failed,
    2 for an invalid scenario (all problems printed to stderr), 130 after Ctrl-C / SIGINT
    (results of the completed variants written; continue with ``--resume``).
    """
    import argparse

    parser = argparse.ArgumentParser(prog="robopid run", description="Run a scenario file.")
    configure_run_parser(parser)
    args = parser.parse_args(argv)
    return run_from_args(args)


def configure_run_parser(parser) -> None:
    """Declare the options of ``robopid run`` on an argparse parser."""
    parser.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file (docs/scenario-format.md)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (default: results/<scenario name>)")
    parser.add_argument("--resume", action="store_true",
                        help="keep the variants already in DIR/results.csv and run only the others")
    parser.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    parser.add_argument("--max-memory-mb", type=float, metavar="MB", default=None,
                        help="largest memory one run may allocate before its first step (default: half the "
                             "machine's memory; also ROBOPID_MAX_MEMORY_MB)")
    limits = parser.add_argument_group("untrusted archives (FMUs, SSP; see robopid.untrusted)")
    limits.add_argument("--max-extract-mb", type=float, metavar="MB", default=None,
                        help="largest uncompressed size of one archive (default 2048 MiB)")
    limits.add_argument("--max-compression-ratio", type=float, metavar="R", default=None,
                        help="largest compression ratio of a member above 1 MiB (default 200)")
    limits.add_argument("--max-archive-members", type=int, metavar="N", default=None,
                        help="most members in one archive (default 20000)")
    limits.add_argument("--allow-external-fmu", action="store_true",
                        help="SSP only: load components whose source lies outside the archive (warned)")


def apply_archive_options(args) -> None:
    """The archive and memory limits of ``robopid run`` for this process (ValueError for a bad value)."""
    from robopid.untrusted import set_extract_limits

    set_extract_limits(max_extract_mb=args.max_extract_mb, max_ratio=args.max_compression_ratio,
                       max_members=args.max_archive_members)
    if args.max_memory_mb is not None:
        if not (args.max_memory_mb > 0 and math.isfinite(args.max_memory_mb)):
            raise ValueError(f"--max-memory-mb {args.max_memory_mb!r}; expected a number of MiB > 0")
        os.environ["ROBOPID_MAX_MEMORY_MB"] = repr(float(args.max_memory_mb))  # the variant processes too


def run_from_args(args) -> int:
    """Implementation of ``robopid run`` for parsed arguments (see `configure_run_parser`)."""
    from robopid import interrupts
    from robopid.metrics import format_metrics_markdown

    from robopid.untrusted import safe_path_component

    try:
        apply_archive_options(args)
    except ValueError as exc:
        print(f"robopid run: {exc}", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario)
        # the name comes from the file: one safe folder name under results/, never a path
        out = Path(args.out) if args.out else Path("results") / safe_path_component(scenario.name, "scenario")
        # SIGINT and SIGTERM end the run the same way: raised here at once (the FMUs run in the
        # variant processes, which stop between two steps and hand over their rows)
        with interrupts.interruptible():
            report = run_scenario(scenario, out, progress=args.progress, resume=args.resume)
    except ScenarioError as exc:
        print(f"robopid run: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # outside a variant (loading, metrics): whatever was written stays
        stopped = interrupts.as_run_interrupted(exc)
        print(f"robopid run: interrupted ({stopped.signal_name})", file=sys.stderr)
        return stopped.exit_code
    except OSError as exc:  # output directory not writable, disk full: the previous files stay intact
        print(f"robopid run: cannot write the results: {exc}", file=sys.stderr)
        return 1
    if report.metrics:
        print(format_metrics_markdown(report.metrics), end="")
    for label, message in report.failures.items():
        print(f"robopid run: variant {label!r} failed: {message}", file=sys.stderr)
    print(f"wrote {report.summary_md}" + (f", {report.results_csv}" if report.results_csv else "")
          + "".join(f", {p}" for p in report.figures))
    return report.exit_code
