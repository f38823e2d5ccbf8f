"""Campaign parameter names (``comp.var``, ``comp.vec``, ``comp.vec[i]``, ``experiment.step``,
``stimuli.<comp>.<input>.<field>``) → `ParameterTarget`, checked against a resolved scenario's
FMU variables and stimuli; the checks of one value against its target."""

from __future__ import annotations

import math
from collections.abc import Mapping

from robopid.scenario import STIMULUS_FIELDS, ComponentSpec, ResolvedScenario
from robopid.scenario.problems import (
    _INDEXED,
    _Checker,
    _is_int,
    _is_number,
    _suggest,
    _type_name,
)
from robopid.scenario.resolve import _expand_name, _unknown

from .model import ParameterTarget

#: stimulus fields a campaign may not vary: choices, tables, and the integer seeds and order
_FIXED_STIMULUS_FIELDS = ("interpolation", "filter", "times", "values", "seed", "order")
_EXPERIMENT_KEYS = ("step",)
_FORMS = "'component.variable', 'experiment.step' or 'stimuli.<component>.<input>.<field>'"


def _base(name: str) -> str:
    m = _INDEXED.match(name)
    return m.group("base") if m else name


def replaced_fmus(resolved: ResolvedScenario, variant: str, ck: _Checker) -> dict[str, tuple[str, Mapping]]:
    """component -> (FMU file name, its variables) for the components whose FMU the variant
    ``variant`` replaces (``fmu.<component>`` in the scenario)."""
    from robopid.scenario.resolve import _read_description

    out = {}
    for v in resolved.scenario.variants:
        if v.label != variant:
            continue
        for comp, file in v.fmus.items():
            if file.is_file():
                spec = resolved.scenario.components[comp]
                out[comp] = (file.name, _read_description(ComponentSpec(comp, file, spec.parameters, spec.start,
                                                                        spec.step_multiple), ck))
    return out


def resolve_target(name: str, resolved: ResolvedScenario, key: str, ck: _Checker,
                   allow_experiment: bool = True, replaced: Mapping[str, tuple[str, Mapping]] | None = None
                   ) -> ParameterTarget | None:
    """The target of parameter ``name`` (problems go to ``ck`` under ``key``; None after one).

    ``replaced`` (`replaced_fmus`): the base variant's replacement FMUs, which must have the
    variable too, with the same causality."""
    head, _, rest = name.partition(".")
    if not rest:
        ck.add(key, f"expected {_FORMS}, got {name!r}")
        return None
    if head == "experiment":
        if rest not in _EXPERIMENT_KEYS:
            ck.add(key, f"a campaign varies experiment.step only, got {name!r}{_suggest(rest, _EXPERIMENT_KEYS)}")
            return None
        if not allow_experiment:
            ck.add(key, f"{name} cannot be sampled (it must divide the experiment's duration); make it an axis")
            return None
        return ParameterTarget("experiment", field=rest)
    if head == "stimuli":
        return _stimulus_target(name, rest, resolved, key, ck)
    components = resolved.variables
    if head not in components:
        ck.add(key, f"unknown component {head!r} in {name!r}{_suggest(head, [*components, 'experiment', 'stimuli'])}")
        return None
    variables = components[head]
    fmu = resolved.scenario.components[head].fmu
    names = _expand_name(rest, variables)
    if names is None:
        ck.add(key, _unknown(head, rest, variables, fmu, ("parameter", "input")))
        return None
    driven = {c.destination: c.source for c in resolved.connections}
    driven.update({s.target: f"the {s.kind} stimulus {s.key}" for s in resolved.stimuli})
    sections = []
    for n in names:
        info = variables[n]
        ref = f"{head}.{n}"
        if info.causality not in ("parameter", "input") or info.variability == "constant":
            ck.add(key, f"{ref} cannot be set: causality {info.causality}, variability {info.variability}")
            return None
        if info.causality == "input" and ref in driven:
            ck.add(key, f"{ref} is an input driven by {driven[ref]}: a start value would be overwritten")
            return None
        if info.type not in ("Real", "Integer"):
            ck.add(key, f"{ref} is {info.type}; a campaign sets numbers (Real or Integer variables)")
            return None
        if replaced and head in replaced:
            file, theirs = replaced[head]
            if n not in theirs or theirs[n].causality != info.causality:
                ck.add(key, f"the base variant's {head} FMU {file} has no {info.causality} {n!r}")
                return None
        sections.append("parameters" if info.causality == "parameter" else "start")
    integer = all(variables[n].type == "Integer" for n in names)
    return ParameterTarget("variable", component=head, names=tuple(names), sections=tuple(sections),
                           integer=integer, vector=rest not in variables)


def _stimulus_target(name: str, rest: str, resolved: ResolvedScenario, key: str, ck: _Checker
                     ) -> ParameterTarget | None:
    target, _, field = rest.rpartition(".")
    if not target or "." not in target:
        ck.add(key, f"expected 'stimuli.<component>.<input>.<field>', got {name!r}")
        return None
    stimuli = resolved.stimuli
    on_target = [i for i, s in enumerate(stimuli) if target in (s.target, _base(s.target))]
    if not on_target:
        targets = sorted({t for s in stimuli for t in (s.target, _base(s.target))})
        ck.add(key, f"the scenario has no stimulus on {target!r}{_suggest(target, targets)}")
        return None
    kinds = {stimuli[i].kind for i in on_target}
    fields_of = {k: (*STIMULUS_FIELDS[k][0], *STIMULUS_FIELDS[k][1]) for k in kinds}
    with_field = [i for i in on_target if field in fields_of[stimuli[i].kind]]
    if not with_field:
        known = sorted({f for fs in fields_of.values() for f in fs})
        ck.add(key, f"the {'/'.join(sorted(kinds))} stimulus on {target} has no field {field!r}{_suggest(field, known)}")
        return None
    entries = sorted({stimuli[i].key for i in with_field})
    if len(entries) > 1:
        ck.add(key, f"{field!r} is a field of several stimuli on {target} ({', '.join(entries)}); "
               "name an indexed target")
        return None
    if field in _FIXED_STIMULUS_FIELDS:
        ck.add(key, f"the {field!r} field of a stimulus is not a number a campaign can vary")
        return None
    return ParameterTarget("stimulus", stimuli=tuple(with_field), field=field, vector=len(with_field) > 1)


def check_value(value, target: ParameterTarget, name: str, key: str, ck: _Checker):
    """``value`` from the file as a float/int or a tuple (one per element); None after a problem."""
    if isinstance(value, list):
        if not target.vector:
            ck.add(key, f"{name} is a scalar: expected a number, got an array {value!r}")
            return None
        if len(value) != target.size:
            ck.add(key, f"expected {target.size} values (one per element of {name}) or one number, got {len(value)}")
            return None
        out = tuple(_number(v, target, name, key, ck) for v in value)
        return None if any(v is None for v in out) else out
    return _number(value, target, name, key, ck)


def _number(value, target: ParameterTarget, name: str, key: str, ck: _Checker):
    if not _is_number(value) or not math.isfinite(value):
        ck.add(key, f"expected a finite number, got {_type_name(value)} {value!r}")
        return None
    if target.integer:
        if not (_is_int(value) or float(value).is_integer()):
            ck.add(key, f"{name} is an Integer variable, got {value!r}")
            return None
        return int(value)
    value = float(value)
    if target.kind == "stimulus":
        positive = {"frequency_hz": "> 0", "cutoff_hz": "> 0", "std": ">= 0"}.get(target.field)
        if positive == "> 0" and value <= 0 or positive == ">= 0" and value < 0:
            ck.add(key, f"the stimulus field {target.field} must be {positive}, got {value!r}")
            return None
    return value


def record_every_for_step(step_s: float, resolved: ResolvedScenario) -> int | None:
    """The ``record_every`` that keeps the scenario's recording interval (``record.every`` ×
    ``experiment.step``, s) at communication step ``step_s``: ``interval / step_s`` when that is an
    integer, 1 when ``step_s`` ≥ the interval; None when ``step_s`` is finer but does not divide it."""
    sc = resolved.scenario
    interval = sc.record.every * sc.experiment.step_size_s
    k = interval / step_s
    if abs(k - round(k)) <= 1e-9 * max(1.0, k) and round(k) >= 1:
        return round(k)
    if k < 1:
        return 1
    return None


def check_step(step_s: float, resolved: ResolvedScenario, key: str, ck: _Checker) -> bool:
    """A communication step value of an ``experiment.step`` axis (s): > 0, divides the experiment,
    gives a recording interval (`record_every_for_step`) and fits the memory limit."""
    from robopid.cosim.errors import ExperimentError
    from robopid.cosim.master import check_run_memory

    ex = resolved.scenario.experiment
    if step_s <= 0:
        ck.add(key, f"the communication step must be > 0 s, got {step_s!r}")
        return False
    k = (ex.stop_s - ex.start_s) / step_s
    if abs(k - round(k)) > 1e-9 * max(1.0, k):
        ck.add(key, f"step {step_s!r} s does not divide the experiment [{ex.start_s!r}, {ex.stop_s!r}] s")
        return False
    every = record_every_for_step(step_s, resolved)
    if every is None:
        interval = resolved.scenario.record.every * ex.step_size_s
        ck.add(key, f"step {step_s!r} s does not divide the scenario's recording interval {interval!r} s "
               f"(record.every × experiment.step): the recorded time grid would change")
        return False
    try:
        check_run_memory(round(k), len(resolved.record), every, len(resolved.stimuli))
    except ExperimentError as exc:
        ck.add(key, str(exc))
        return False
    return True
