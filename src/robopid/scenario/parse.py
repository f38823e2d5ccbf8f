"""Scenario TOML → :class:`~robopid.scenario.model.Scenario`, every problem of the file collected
in one :class:`~robopid.scenario.problems.ScenarioError`."""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from robopid.cosim.algorithm import CouplingScheme
from robopid.cosim.connections import Connection
from robopid.cosim.master import Experiment
from robopid.cosim.stimuli import Constant, Step, StimulusError, signal_from_plain

from .model import (
    _CHOICES,
    _EXPANDABLE,
    STIMULUS_FIELDS,
    ComponentSpec,
    ConnectionSpec,
    FiguresSpec,
    MetricsSpec,
    RecordSpec,
    Scenario,
    ScenarioInfo,
    StimulusSpec,
    Value,
    VariantSpec,
    _frozen,
)
from .problems import (
    _INDEXED,
    _VARNAME,
    Problem,
    ScenarioError,
    _Checker,
    _expand_value,
    _is_int,
    _is_number,
    _suggest,
    _type_name,
)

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
    "metrics": ("joints", "reference", "step_time", "disturbance_time", "signal", "torque", "tolerance"),
    "figures": ("responses", "torques", "dpi", "title"),
}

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
            out.append(ConnectionSpec(Connection.between(src, dst, gain, offset), path))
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
                _add_stimulus(out, f"{target}[{i + 1}]", kind, fi, path, ck)
        else:
            _add_stimulus(out, target, kind, fields_, path, ck)
    return out


def _add_stimulus(out: list, target: str, kind: str, fields_: dict, path: str, ck: _Checker) -> None:
    """The master's signal of a checked ``[[stimuli]]`` entry onto ``out`` (or its problem under ``path``)."""
    try:
        out.append(StimulusSpec(target, signal_from_plain(kind, fields_, source=path), path))
    except StimulusError as exc:
        ck.add(path, str(exc))


def _parse_experiment(doc, ck: _Checker) -> Experiment:
    """``[experiment]`` → the master's `Experiment`; ``algorithm`` parsed into a `CouplingScheme` here, once."""
    t = ck.get(doc, "experiment", "", "table", required=True, default={}) or {}
    p = "experiment"
    ck.unknown_keys(t, KEYS["experiment"], p)
    start = ck.get(t, "start", p, "number", default=0.0)
    stop = ck.get(t, "stop", p, "number", required="experiment" in doc)
    step = ck.get(t, "step", p, "number", required="experiment" in doc)
    algorithm = ck.get(t, "algorithm", p, "string", default=CouplingScheme.GAUSS_SEIDEL.value)
    choices = tuple(s.value for s in CouplingScheme)
    try:
        scheme = CouplingScheme(algorithm)
    except ValueError:
        ck.add(f"{p}.algorithm", f"expected {' or '.join(repr(c) for c in choices)}, got {algorithm!r}"
               f"{_suggest(str(algorithm), choices)}")
        scheme = CouplingScheme.GAUSS_SEIDEL
    for key, value in (("start", start), ("stop", stop), ("step", step)):
        if value is not None and not math.isfinite(value):
            ck.add(f"{p}.{key}", f"must be a finite number of seconds, got {value!r}")
    if not all(v is None or math.isfinite(v) for v in (start, stop, step)):
        return Experiment(start_s=0.0, stop_s=1.0, step_size_s=1.0, scheme=scheme)
    if step is not None and step <= 0:
        ck.add(f"{p}.step", f"must be > 0, got {step!r}")
    if stop is not None and start is not None and stop <= start:
        ck.add(f"{p}.stop", f"must be > start = {start!r}, got {stop!r}")
    if stop is not None and step is not None and step > 0 and stop > start:
        k = (stop - start) / step
        if abs(k - round(k)) > 1e-9 * max(1.0, k):
            ck.add(f"{p}.step", f"step {step!r} s does not divide the interval [{start!r}, {stop!r}] s")
    return Experiment(start_s=start or 0.0, stop_s=stop or 1.0, step_size_s=step or 1.0, scheme=scheme)


def _check_memory(experiment: Experiment, record: RecordSpec, stimuli, comps, ck: _Checker) -> None:
    """Refuse, before anything runs, a run that would allocate more than the memory limit up
    front (robopid.cosim.master.check_run_memory), naming the keys to change."""
    from robopid.cosim.errors import ExperimentError
    from robopid.cosim.master import check_run_memory

    if ck.problems or experiment.step_size_s <= 0:
        return
    n_steps = int(round((experiment.stop_s - experiment.start_s) / experiment.step_size_s))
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


def _format_value(value) -> str:
    """A sweep value for a label: numbers with repr's shortest form (0.5, not 0.50000), arrays bracketed."""
    if isinstance(value, list):
        return "[" + ", ".join(_format_value(v) for v in value) + "]"
    return f"{value:.12g}" if _is_number(value) else str(value).lower() if isinstance(value, bool) else str(value)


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
                    # the variable's name without its component, unless that is ambiguous
                    short = param.split(".", 1)[1]
                    label = labels[k - 1] if labels else f"{short} = {_format_value(v)}"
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
    """{joint: set point} from the ``constant`` and ``step`` stimuli on ``signal_input[i]``."""
    ref = {}
    for s in stimuli:
        comp, var = s.target.split(".", 1)
        m = _INDEXED.match(var)
        if m and m.group("base") == signal_input:
            if isinstance(s.signal, Constant):
                ref[int(m.group("index"))] = float(s.signal.value)
            elif isinstance(s.signal, Step):
                ref[int(m.group("index"))] = float(s.signal.after)
    return ref


def _deduce_step_time(stimuli: Sequence[StimulusSpec], signal_input: str = "q_ref") -> dict[int, float]:
    """{joint: instant of the set-point step, s} from the ``step`` stimuli on ``signal_input[i]``."""
    times = {}
    for s in stimuli:
        comp, var = s.target.split(".", 1)
        m = _INDEXED.match(var)
        if m and m.group("base") == signal_input and isinstance(s.signal, Step):
            times[int(m.group("index"))] = float(s.signal.time_s)
    return times


def _per_joint_numbers(t: Mapping, key: str, p: str, ck: _Checker, joints, expected: str):
    """``t[key]``: a number, or an array of numbers (one per joint of ``joints``); None when absent
    or after a problem."""
    value = t.get(key)
    if value is None:
        return None
    if _is_number(value):
        return float(value)
    if isinstance(value, list) and value and all(_is_number(e) for e in value):
        if joints is not None and len(value) != len(joints):
            ck.add(f"{p}.{key}", f"{len(value)} values for {len(joints)} joints {list(joints)}")
        return tuple(float(e) for e in value)
    ck.add(f"{p}.{key}", f"expected {expected}, got {value!r}")
    return None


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
    reference = _per_joint_numbers(t, "reference", p, ck, joints, "a number or an array of numbers")
    if "reference" not in t:
        deduced = _deduce_reference(stimuli)
        if deduced:
            want = joints or tuple(sorted(deduced))
            missing = [j for j in want if j not in deduced]
            if missing:
                ck.add(f"{p}.reference", f"missing, and no q_ref stimulus for joint(s) {missing}")
            else:
                reference = tuple(deduced[j] for j in want)
                joints = tuple(want)
    step_time = _per_joint_numbers(t, "step_time", p, ck, joints, "a time in s or an array of them")
    if "step_time" not in t:
        deduced = _deduce_step_time(stimuli)
        if deduced and joints is not None:
            step_time = tuple(deduced.get(j, 0.0) for j in joints)
        elif deduced:
            step_time = dict(sorted(deduced.items()))
    dist = ck.get(t, "disturbance_time", p, "number", default=None)
    tol = ck.get(t, "tolerance", p, "number", default=0.02)
    if tol is not None and not 0 < tol < 1:
        ck.add(f"{p}.tolerance", f"must be in (0, 1), got {tol!r}")
        tol = 0.02
    return MetricsSpec(
        joints=joints,
        reference=reference,
        disturbance_time=dist,
        step_time=step_time,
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
    before = len(ck.problems)
    experiment = _parse_experiment(doc, ck)
    # the checks that need the experiment's times run only when they are the file's, never against
    # the placeholders a broken [experiment] leaves
    experiment_ok = len(ck.problems) == before
    record = _parse_record(doc, ck, comps)
    variants = _parse_variants(doc, ck, comps, base)
    metrics = _parse_metrics(doc, ck, stimuli)
    figures = _parse_figures(doc, ck)
    if experiment_ok:
        _check_memory(experiment, record, stimuli, comps, ck)
    if (experiment_ok and metrics.disturbance_time is not None
            and not experiment.start_s < metrics.disturbance_time < experiment.stop_s):
        ck.add("metrics.disturbance_time",
               f"{metrics.disturbance_time!r} s outside the experiment ({experiment.start_s!r}, {experiment.stop_s!r}) s")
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
    if check_fmus:  # the FMU-variable problems too, in the same pass as the file's own
        from .resolve import _read_description, _resolve

        file_problems = list(ck.problems)
        descriptions = {}
        for name, c in comps.items():
            if c.fmu.is_file():
                descriptions[name] = _read_description(c, ck)
        if descriptions and len(ck.problems) == len(file_problems):  # every FMU readable
            try:
                _resolve(scenario, descriptions, ck)
            except Exception:  # noqa: BLE001 - the file's own problems left values the resolver cannot use
                if not file_problems:
                    raise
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
