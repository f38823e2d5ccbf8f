"""Campaign TOML → :class:`~robopid.campaign.model.Campaign`, every problem of the file (and of
its scenario file) collected in one :class:`~robopid.campaign.model.CampaignError`."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import numpy as np

from robopid.scenario import (
    Problem,
    ResolvedScenario,
    ScenarioError,
    load_scenario,
    resolve_scenario,
)
from robopid.scenario.problems import (
    _Checker,
    _is_int,
    _is_number,
    _suggest,
    _type_name,
)

from .model import (
    DISTRIBUTIONS,
    SAMPLING_METHODS,
    Axis,
    Campaign,
    CampaignError,
    CampaignMetrics,
    MonteCarlo,
    SampledParameter,
    TraceSelection,
)
from .targets import check_step, check_value, replaced_fmus, resolve_target

SECTIONS = ("campaign", "axes", "monte_carlo", "metrics", "traces")
#: the keys each table accepts
KEYS: dict[str, tuple[str, ...]] = {
    "campaign": ("name", "scenario", "variant", "description"),
    "axes": ("parameter", "values", "linspace", "logspace"),
    "monte_carlo": ("samples", "seed", "method", "parameters"),
    "metrics": ("overshoot_limit_pct", "settling_limit_s", "divergence_bound"),
    "traces": ("keep_worst", "by"),
}
_GRID_FORMS = ("values", "linspace", "logspace")


def _metric_names() -> tuple[str, ...]:
    """The numeric per-joint metrics of `robopid.metrics.StepMetrics` (what ``traces.by`` may name)."""
    from robopid.metrics import StepMetrics

    return tuple(f.name for f in dataclasses.fields(StepMetrics) if f.type in ("float", float))


def _quoted(name: str) -> str:
    """A TOML key as written in a key path: bare when it can be, else quoted."""
    return name if name.replace("_", "").replace("-", "").isalnum() else f'"{name}"'


def _scenario(t: dict, ck: _Checker, base: Path, require_binaries: bool
              ) -> tuple[Path | None, ResolvedScenario | None]:
    file = ck.get(t, "scenario", "campaign", "string", required=True)
    if not file:
        return None, None
    path = (base / file).resolve()
    if not path.is_file():
        ck.add("campaign.scenario", f"scenario file not found: {path}")
        return path, None
    try:
        resolved = resolve_scenario(load_scenario(path), require_binaries=require_binaries)
    except ScenarioError as exc:
        ck.add("campaign.scenario", f"the scenario {path.name} has {len(exc.problems)} problem(s), listed below")
        ck.problems.extend(exc.problems)
        return path, None
    return path, resolved


def _grid_values(t: dict, path: str, ck: _Checker) -> tuple[str, list] | None:
    """(key the values came from, the values as written or generated); None after a problem."""
    given = [k for k in _GRID_FORMS if k in t]
    if len(given) != 1:
        ck.add(path, f"give exactly one of values, linspace, logspace{'' if not given else ', got ' + ', '.join(given)}")
        return None
    form = given[0]
    v = t[form]
    key = f"{path}.{form}"
    if not isinstance(v, list):
        ck.add(key, f"expected an array, got {_type_name(v)} {v!r}")
        return None
    if form == "values":
        if not v:
            ck.add(key, "empty array: an axis needs at least one value")
            return None
        return form, v
    if len(v) != 3 or not (_is_number(v[0]) and _is_number(v[1]) and _is_int(v[2])):
        ck.add(key, f"expected [start, stop, num] (two numbers and an integer), got {v!r}")
        return None
    start, stop, num = float(v[0]), float(v[1]), v[2]
    ok = True
    if not (math.isfinite(start) and math.isfinite(stop)):
        ck.add(key, f"start and stop must be finite, got {v!r}")
        ok = False
    if num < 1:
        ck.add(key, f"num must be >= 1, got {num}")
        ok = False
    if form == "logspace" and (start <= 0 or stop <= 0):
        ck.add(key, f"logspace needs start and stop > 0 (geometric spacing of the end values), got {v!r}")
        ok = False
    if not ok:
        return None
    space = np.linspace if form == "linspace" else np.geomspace
    return form, [float(x) for x in space(start, stop, num)]


def _axes(doc: dict, ck: _Checker, resolved: ResolvedScenario | None, replaced) -> list[Axis]:
    raw = doc.get("axes", [])
    if isinstance(raw, dict):
        ck.add("axes", "expected an array of tables ([[axes]]), got a table ([axes])")
        return []
    if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
        ck.add("axes", f"expected an array of tables ([[axes]]), got {_type_name(raw)}")
        return []
    out = []
    for k, t in enumerate(raw, start=1):
        path = f"axes[{k}]"
        ck.unknown_keys(t, KEYS["axes"], path)
        name = ck.get(t, "parameter", path, "string", required=True)
        target = (resolve_target(name, resolved, f"{path}.parameter", ck, replaced=replaced)
                  if name and resolved else None)
        grid = _grid_values(t, path, ck)
        if grid is None or target is None:
            continue
        form, raw_values = grid
        values = []
        for j, v in enumerate(raw_values, start=1):
            key = f"{path}.{form}[{j}]" if form == "values" else f"{path}.{form}"
            value = check_value(v, target, name, key, ck)
            if value is None:
                continue
            if target.kind == "experiment" and not check_step(value, resolved, key, ck):
                continue
            if value in values:
                ck.add(key, f"duplicate value {v!r} (also {path}.{form}[{values.index(value) + 1}])")
                continue
            values.append(value)
        if len(values) == len(raw_values):
            out.append(Axis(name, tuple(values), target))
    return out


def _distribution(entry, path: str, ck: _Checker) -> tuple[str, dict[str, float]] | None:
    if not isinstance(entry, dict):
        ck.add(path, f"expected a table {{ distribution = ..., ... }}, got {_type_name(entry)} {entry!r}")
        return None
    dist = ck.get(entry, "distribution", path, "string", required=True)
    if dist is None:
        return None
    if dist not in DISTRIBUTIONS:
        ck.add(f"{path}.distribution", f"unknown distribution {dist!r}; expected one of "
               f"{', '.join(DISTRIBUTIONS)}{_suggest(dist, DISTRIBUTIONS)}")
        return None
    wanted = DISTRIBUTIONS[dist]
    ck.unknown_keys(entry, ("distribution", *wanted), path, what=f"field of a {dist} distribution")
    fields = {}
    for f in wanted:
        v = ck.get(entry, f, path, "number", required=True)
        if v is not None and not math.isfinite(v):
            ck.add(f"{path}.{f}", f"must be finite, got {v!r}")
            v = None
        fields[f] = v
    if any(v is None for v in fields.values()):
        return None
    ok = True
    for f in ("std", "sigma"):
        if f in fields and fields[f] <= 0:
            ck.add(f"{path}.{f}", f"must be > 0, got {fields[f]!r}")
            ok = False
    if "median" in fields and fields["median"] <= 0:
        ck.add(f"{path}.median", f"must be > 0 (a lognormal variable is positive), got {fields['median']!r}")
        ok = False
    if "low" in fields and fields["low"] >= fields["high"]:
        ck.add(f"{path}.low", f"must be < high = {fields['high']!r}, got {fields['low']!r}")
        ok = False
    return (dist, fields) if ok else None


def _monte_carlo(doc: dict, ck: _Checker, resolved: ResolvedScenario | None, replaced) -> MonteCarlo | None:
    if "monte_carlo" not in doc:
        return None
    t = ck.get(doc, "monte_carlo", "", "table", default={}) or {}
    p = "monte_carlo"
    ck.unknown_keys(t, KEYS["monte_carlo"], p)
    samples = ck.get(t, "samples", p, "integer", required=True)
    if samples is not None and samples < 1:
        ck.add(f"{p}.samples", f"must be >= 1, got {samples}")
    seed = ck.get(t, "seed", p, "integer", required=True)
    if seed is not None and seed < 0:
        ck.add(f"{p}.seed", f"must be >= 0, got {seed}")
    method = ck.get(t, "method", p, "string", default="random")
    if method is not None and method not in SAMPLING_METHODS:
        ck.add(f"{p}.method", f"expected one of {', '.join(repr(m) for m in SAMPLING_METHODS)}, got {method!r}"
               f"{_suggest(method, SAMPLING_METHODS)}")
    params = ck.get(t, "parameters", p, "table", required=True, default={}) or {}
    if "parameters" in t and isinstance(t["parameters"], dict) and not params:
        ck.add(f"{p}.parameters", "no parameters to sample")
    out = []
    entries = _flatten(params)
    for name, entry in entries:
        path = f"{p}.parameters.{_quoted(name)}"
        dist = _distribution(entry, path, ck)
        target = (resolve_target(name, resolved, path, ck, allow_experiment=False, replaced=replaced)
                  if resolved is not None else None)
        if dist is None or target is None:
            continue
        if target.integer:
            ck.add(path, f"{name} is an Integer variable; Monte Carlo samples real numbers")
            continue
        out.append(SampledParameter(name, dist[0], dist[1], target))
    return MonteCarlo(samples or 1, seed or 0, method or "random", tuple(out))


def _flatten(params: dict, prefix: str = "") -> list[tuple[str, object]]:
    """``(name, entry)`` pairs; an unquoted dotted key (``controller.lambda = {...}``) parses as nested
    tables and is joined back to ``"controller.lambda"``."""
    out = []
    for k, v in params.items():
        name = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict) and "distribution" not in v and v and all(isinstance(e, dict) for e in v.values()):
            out.extend(_flatten(v, name))
        else:
            out.append((name, v))
    return out


def _check_overlaps(axes, monte_carlo, ck: _Checker) -> None:
    """A scalar element set by two axes, or by an axis and a sampled parameter."""
    owners: dict[str, tuple[str, str]] = {}
    named = [(f"axes[{k}].parameter", a.parameter, a.target) for k, a in enumerate(axes, start=1)]
    if monte_carlo is not None:
        named += [(f"monte_carlo.parameters.{_quoted(s.parameter)}", s.parameter, s.target)
                  for s in monte_carlo.parameters]
    for key, name, target in named:
        for element in target.elements():
            if element in owners:
                other_key, other_name = owners[element]
                ck.add(key, f"{name!r} sets what {other_key} ({other_name!r}) already sets"
                       + ("" if element.startswith("stimulus") else f" ({element})"))
                break
        else:
            for element in target.elements():
                owners[element] = (key, name)


def _number_setting(t: dict, key: str, p: str, ck: _Checker, default: float, positive: bool) -> float:
    v = ck.get(t, key, p, "number", default=default)
    if v is None:
        return default
    if not math.isfinite(v) or (v <= 0 if positive else v < 0):
        ck.add(f"{p}.{key}", f"must be a finite number {'> 0' if positive else '>= 0'}, got {v!r}")
        return default
    return v


def parse_campaign(text: str, path="<string>", require_binaries: bool = False) -> Campaign:
    """Parse and check campaign TOML ``text``; the scenario path is relative to ``path``'s directory.

    The scenario file is loaded and resolved against its FMUs (`robopid.scenario.resolve_scenario`,
    with ``require_binaries``), and every parameter name is checked against its variables and stimuli.

    Raises
    ------
    CampaignError
        With every problem found (the campaign's and its scenario's), one line each naming the key.
    """
    path = Path(path)
    file = str(path)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError([Problem(file, "", f"invalid TOML: {exc}")]) from None
    ck = _Checker(file)
    ck.unknown_keys(doc, SECTIONS, "", what="section")
    base = path.parent if path.name != "<string>" else Path.cwd()
    info = ck.get(doc, "campaign", "", "table", required=True, default={}) or {}
    ck.unknown_keys(info, KEYS["campaign"], "campaign")
    name = ck.get(info, "name", "campaign", "string", default=path.stem)
    description = ck.get(info, "description", "campaign", "string", default="")
    scenario_path, resolved = _scenario(info, ck, base, require_binaries) if "campaign" in doc else (None, None)
    variant = ck.get(info, "variant", "campaign", "string", default=None)
    if resolved is not None:
        labels = [v.label for v in resolved.scenario.variants]
        if variant is None:
            variant = labels[0]
        elif variant not in labels:
            ck.add("campaign.variant", f"the scenario has no variant {variant!r} (its variants: "
                   f"{', '.join(repr(label) for label in labels)}){_suggest(variant, labels)}")
    replaced = replaced_fmus(resolved, variant, ck) if resolved is not None else {}
    axes = _axes(doc, ck, resolved, replaced)
    monte_carlo = _monte_carlo(doc, ck, resolved, replaced)
    _check_overlaps(axes, monte_carlo, ck)

    m = ck.get(doc, "metrics", "", "table", default={}) or {}
    ck.unknown_keys(m, KEYS["metrics"], "metrics")
    defaults = CampaignMetrics()
    metrics = CampaignMetrics(
        overshoot_limit_pct=_number_setting(m, "overshoot_limit_pct", "metrics", ck, defaults.overshoot_limit_pct,
                                            False),
        settling_limit_s=_number_setting(m, "settling_limit_s", "metrics", ck, defaults.settling_limit_s, True),
        divergence_bound=_number_setting(m, "divergence_bound", "metrics", ck, defaults.divergence_bound, True),
    )
    tr = ck.get(doc, "traces", "", "table", default={}) or {}
    ck.unknown_keys(tr, KEYS["traces"], "traces")
    keep = ck.get(tr, "keep_worst", "traces", "integer", default=TraceSelection.keep_worst)
    if keep is not None and keep < 0:
        ck.add("traces.keep_worst", f"must be >= 0, got {keep}")
    by = ck.get(tr, "by", "traces", "string", default=TraceSelection.by)
    metric_names = _metric_names()
    if by is not None and by not in metric_names:
        ck.add("traces.by", f"unknown metric {by!r}; expected one of {', '.join(metric_names)}"
               f"{_suggest(by, metric_names)}")
    if ck.problems:
        raise CampaignError(ck.problems)
    return Campaign(path=path, name=name, description=description, scenario_path=scenario_path,
                    base_variant=variant, axes=tuple(axes), monte_carlo=monte_carlo, metrics=metrics,
                    traces=TraceSelection(keep, by), resolved=resolved)


def load_campaign(path, require_binaries: bool = False) -> Campaign:
    """Read and check the campaign file at ``path`` (see `parse_campaign`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CampaignError([Problem(str(path), "", "campaign file not found")]) from None
    except UnicodeDecodeError as exc:
        raise CampaignError([Problem(str(path), "", f"not UTF-8 text: {exc}")]) from None
    return parse_campaign(text, path, require_binaries=require_binaries)
