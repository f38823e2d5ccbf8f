"""A parsed scenario against its FMUs: variable names, types, causalities and units checked, array
names expanded, per-variant values computed (:class:`ResolvedScenario`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from robopid.cosim.checks import connection_problems, value_problems
from robopid.cosim.connections import Connection
from robopid.cosim.fmu import Variable
from robopid.cosim.stimuli import GaussianNoise

from .model import ComponentSpec, Scenario, StimulusSpec, Value, _frozen
from .problems import (
    _INDEXED,
    ScenarioError,
    _Checker,
    _suggest,
)


@dataclass(frozen=True)
class ResolvedScenario:
    """A scenario with every name expanded and checked against the FMUs.

    ``parameters[variant_label][component]`` are the values to set before initialization
    (the component's parameters and start values, then the variant's overrides);
    ``connections`` explicit + by name; ``stimuli`` with indexed targets; ``record`` the
    ``component.variable`` names to record.
    """

    scenario: Scenario
    variables: Mapping[str, Mapping[str, Variable]]
    parameters: Mapping[str, Mapping[str, Mapping[str, Value]]]
    connections: tuple[Connection, ...]
    stimuli: tuple[StimulusSpec, ...]
    record: tuple[str, ...]


def _read_description(comp: ComponentSpec, ck: _Checker, require_binary: bool = False) -> dict[str, Variable]:
    from robopid.cosim.errors import FmuFileError
    from robopid.cosim.fmu import check_fmu, variables_of

    try:  # the master's own checks (FMI 2.0, Co-Simulation, binary for this platform), before any run
        md = check_fmu(comp.fmu, require_binary=require_binary)
    except FmuFileError as exc:
        ck.add(f"components.{comp.name}.fmu", str(exc))
        return {}
    return variables_of(md)


def _indices(base: str, variables: Mapping[str, Variable]) -> list[str]:
    """``base[1..n]`` names present in ``variables`` in index order."""
    found = []
    for name in variables:
        m = _INDEXED.match(name)
        if m and m.group("base") == base:
            found.append((int(m.group("index")), name))
    return [n for _, n in sorted(found)]


def _expand_name(var: str, variables: Mapping[str, Variable]) -> list[str] | None:
    """``var`` itself, or ``var[1..n]`` when only the indexed form exists; None if unknown."""
    if var in variables:
        return [var]
    return _indices(var, variables) or None


def _unknown(comp: str, var: str, variables: Mapping[str, Variable], fmu: Path, allowed=None) -> str:
    pool = [n for n, v in variables.items() if allowed is None or v.causality in allowed]
    bases = {(_INDEXED.match(n).group("base") if _INDEXED.match(n) else n) for n in pool}
    m = _INDEXED.match(var)
    if m and m.group("base") in bases:
        n = len(_indices(m.group("base"), variables))
        return f"{var}: index out of range, {fmu.name} has {m.group('base')}[1..{n}]"
    word = m.group("base") if m else var
    return f"{fmu.name} has no variable {word!r}{_suggest(word, sorted(bases))}"


_SETTABLE = ("parameter", "input")


def _check_value(name: str, value, info: Variable, path: str, ck: _Checker) -> None:
    """The master's own check (`robopid.cosim.checks.value_problems`), its problems under ``path``."""
    for problem in value_problems(info, value):
        ck.add(path, f"{name} {problem}")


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


def _resolve(scenario: Scenario, descriptions: Mapping[str, Mapping[str, Variable]], ck: _Checker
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

    # connections: explicit, then equal names (the master's Connection, one per element)
    connections: list[Connection] = []
    targets: dict[str, str] = {}
    for spec in scenario.connections:
        c, key = spec.connection, spec.key
        src = lookup(c.source, f"{key}.from", ("output",))
        dst = lookup(c.destination, f"{key}.to", ("input",))
        if src is None or dst is None:
            continue
        if len(src) != len(dst):
            ck.add(key, f"{c.source} has {len(src)} elements, {c.destination} has {len(dst)}")
            continue
        for s, d in zip(src, dst):
            if d in targets:
                ck.add(f"{key}.to", f"{d} is already driven by {targets[d]}")
                continue
            s_info = known[s.split(".", 1)[0]].get(s.split(".", 1)[1]) if s.split(".", 1)[0] in known else None
            d_info = known[d.split(".", 1)[0]].get(d.split(".", 1)[1]) if d.split(".", 1)[0] in known else None
            if s_info is not None and d_info is not None:  # the master's own check
                for problem in connection_problems(s, s_info, d, d_info, c.gain, c.offset):
                    ck.add(key, problem)
            targets[d] = s
            connections.append(Connection.between(s, d, c.gain, c.offset))
    stim_targets = set()
    stimuli: list[StimulusSpec] = []
    for s in scenario.stimuli:
        names = lookup(s.target, f"{s.key}.target", ("input",))
        if names is None:
            continue
        for i, n in enumerate(names):
            signal = s.signal
            if isinstance(signal, GaussianNoise) and len(names) > 1:  # independent channels for an expanded target
                signal = dataclasses.replace(signal, seed=signal.seed + i)
            stimuli.append(StimulusSpec(n, signal, s.key))
            if not isinstance(signal, GaussianNoise):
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
                    connections.append(Connection.between(f"{sources[0]}.{vname}", ref))
                elif len(sources) > 1:
                    ck.add("connections", f"input {ref} matches outputs of several components {sources}; "
                           "connect it explicitly and set scenario.connect_by_name = false")
    for s in stimuli:
        if isinstance(s.signal, GaussianNoise) and s.target not in targets and len(known) == len(comps):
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
            used = {ref.split(".", 1)[1] for c in connections for ref in (c.source, c.destination)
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


def _build_command(fmu_path) -> str:
    from robopid.fmus.build.builder import build_command

    return build_command(fmu_path)


