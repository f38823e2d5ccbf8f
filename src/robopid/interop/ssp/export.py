"""Scenario variant → SSP 1.0 archive (SystemStructure.ssd, FMUs, parameter sets)."""

from __future__ import annotations

import json
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from robopid.cosim.algorithm import CouplingScheme

from .common import (
    _ANNOTATION_TYPE,
    _NS,
    _NS_OSP,
    _NS_ROBOPID,
    _STIM_MODEL,
    PARAMETER_SET_FILE,
    STIMULUS_COMPONENT,
    SspError,
)
from .stimulus_fmu import _build_stimulus_fmu, _stim_output_name
from .units import _base_unit


def _fmt_value(type_name: str, value) -> str:
    if type_name == "Real":
        return repr(float(value))
    if type_name in ("Integer", "Enumeration"):
        return str(int(value))
    if type_name == "Boolean":
        return "true" if bool(value) else "false"
    return str(value)


@dataclass(frozen=True)
class _Conn:
    source: str
    target: str
    gain: float | None
    offset: float


def export_ssp(scenario, out, variant: str | None = None) -> Path:
    """Write one variant of a scenario as an SSP 1.0 archive.

    Parameters
    ----------
    scenario : Scenario or str or Path
        A parsed scenario (:func:`robopid.scenario.load_scenario`) or a scenario file.
    out : str or Path
        The ``.ssp`` file to write (its directory is created; written atomically).
    variant : str, optional
        Label of the variant whose values are bound (default: the first variant, or
        ``nominal`` when the scenario has none).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ScenarioError
        The scenario is invalid or an FMU is missing.
    SspError
        Unknown ``variant``; a ``noise`` stimulus or ``step_multiple > 1`` (no SSP equivalent).
    """
    from robopid.cosim.fmu import load_fmu
    from robopid.cosim.stimuli import Constant
    from robopid.runs import build_system
    from robopid.scenario import Scenario, load_scenario, resolve_scenario

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    resolved = resolve_scenario(sc)
    labels = list(resolved.parameters)
    label = labels[0] if variant is None else variant
    if label not in resolved.parameters:
        raise SspError(f"scenario '{sc.name}' has no variant {label!r}; expected one of {labels}")
    system, experiment = build_system(resolved, label)
    out = Path(out)
    if out.suffix != ".ssp":
        raise SspError(f"output file {str(out)!r} must end in '.ssp'")

    descriptions = {c.name: load_fmu(c.fmu_path) for c in system.components}
    for comp in system.components:
        if comp.step_multiple != 1:
            raise SspError(f"component '{comp.name}' has step_multiple = {comp.step_multiple}; "
                           "SSP 1.0 has no multi-rate communication, expected 1")
    if STIMULUS_COMPONENT in descriptions:
        raise SspError(f"component name '{STIMULUS_COMPONENT}' is reserved for the stimulus FMU")

    connections = [_Conn(c.source, c.destination, c.gain, c.offset) for c in system.connections]
    connected = {c.target for c in connections}
    bindings: dict[str, tuple[str, object]] = {}  # "comp.var" -> (type, value)
    for comp in system.components:
        for var, value in {**comp.parameters, **comp.start_values}.items():
            bindings[f"{comp.name}.{var}"] = (descriptions[comp.name].variables[var].type, value)

    dynamic: list[tuple[str, object]] = []
    for target, signal in system.stimulus_list():
        kind = type(signal).__name__
        if kind == "GaussianNoise":
            raise SspError(f"the noise stimulus on {target!r} is added to a connection; "
                           "SSP 1.0 cannot express it (remove it from the scenario to export)")
        if target in connected:
            raise SspError(f"stimulus on {target!r} adds to a connection; SSP cannot express it")
        if isinstance(signal, Constant):
            comp, var = target.split(".", 1)
            bindings[target] = (descriptions[comp].variables[var].type, float(signal.value))
        else:
            dynamic.append((target, signal))

    n_steps = int(round((experiment.stop_s - experiment.start_s) / experiment.step_size_s))
    times = experiment.start_s + experiment.step_size_s * np.arange(n_steps + 1)
    record = list(resolved.record)

    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="robopid-ssp-") as tmp:
        stim_fmu = None
        stim_units: list[str | None] = []
        if dynamic:
            targets = [t for t, _ in dynamic]
            for t in targets:
                comp, var = t.split(".", 1)
                stim_units.append(descriptions[comp].variables[var].unit)
            samples = np.array([np.asarray(s.sample(times, experiment.step_size_s), dtype=float)
                                for _, s in dynamic])
            stim_fmu = _build_stimulus_fmu(targets, stim_units, times, samples, experiment.start_s,
                                           experiment.step_size_s, Path(tmp))
            for t in targets:
                connections.append(_Conn(f"{STIMULUS_COMPONENT}.{_stim_output_name(t)}", t, None, 0.0))
            stim_desc = load_fmu(stim_fmu)
        if dynamic:
            descriptions = {**descriptions, STIMULUS_COMPONENT: stim_desc}
        ssd = _ssd_xml(sc.name, system, descriptions, connections, bindings, experiment, record,
                       sc.record.every, stim_desc if dynamic else None, label, report=_report_json(sc))
        tmp_out = out.with_name(out.name + ".tmp")
        with zipfile.ZipFile(tmp_out, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", ssd)
            z.writestr(PARAMETER_SET_FILE, _ssv_xml(label, bindings))
            for comp in system.components:
                z.write(comp.fmu_path, f"resources/{comp.name}.fmu")
            if stim_fmu is not None:
                z.write(stim_fmu, f"resources/{_STIM_MODEL}.fmu")
        from robopid.files import publish

        publish(tmp_out, out)
    return out


def _connector(name: str, kind: str, var) -> str:
    type_name = var.type
    if type_name == "Real":
        unit = f" unit={quoteattr(var.unit)}" if var.unit else ""
        body = f"<ssc:Real{unit}/>"
    elif type_name == "Enumeration":
        body = "<ssc:Integer/>"
    else:
        body = f"<ssc:{type_name}/>"
    return f'          <ssd:Connector name={quoteattr(name)} kind="{kind}">{body}</ssd:Connector>\n'


def _parameter_set_xml(label: str, bound: dict, indent: str) -> str:
    """An ``ssv:ParameterSet`` named ``label`` of ``{name: (type, value)}``."""
    rows = []
    for ref, (type_name, value) in bound.items():
        t = "Integer" if type_name == "Enumeration" else type_name
        rows.append(f'{indent}    <ssv:Parameter name={quoteattr(ref)}><ssv:{t} '
                    f'value={quoteattr(_fmt_value(type_name, value))}/></ssv:Parameter>\n')
    return (f'{indent}<ssv:ParameterSet version="1.0" name={quoteattr(label)}>\n{indent}  <ssv:Parameters>\n'
            + "".join(rows) + f"{indent}  </ssv:Parameters>\n{indent}</ssv:ParameterSet>\n")


def _ssv_xml(label: str, bindings: dict) -> str:
    """The whole system's set as a stand-alone ``.ssv`` file, names ``component.variable``:
    what fmpy's ``simulate_ssp(..., parameter_set=read_ssv(archive, PARAMETER_SET_FILE))`` applies."""
    body = _parameter_set_xml(label, bindings, "")
    head, _, rest = body.partition(">")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            + head.replace("<ssv:ParameterSet", f'<ssv:ParameterSet xmlns:ssv="{_NS["ssv"]}"', 1) + ">" + rest)


def _report_json(scenario) -> str:
    """The scenario's [metrics] and [figures] as JSON, for ``robopid run X.ssp`` to report like a
    scenario run (robopid annotation attribute ``report``)."""
    import dataclasses

    def plain(value):
        if isinstance(value, dict):
            return {str(k): plain(v) for k, v in value.items()}
        if isinstance(value, (tuple, list)):
            return [plain(v) for v in value]
        return value

    return json.dumps({"metrics": plain(dataclasses.asdict(scenario.metrics)),
                       "figures": plain(dataclasses.asdict(scenario.figures))}, separators=(",", ":"))


def _ssd_xml(name, system, descriptions, connections, bindings, experiment, record, every, stim_desc, label,
             report: str = "") -> str:
    comps = [(c.name, f"resources/{c.name}.fmu", descriptions[c.name]) for c in system.components]
    if stim_desc is not None:
        comps.append((STIMULUS_COMPONENT, f"resources/{_STIM_MODEL}.fmu", stim_desc))
    used: dict[str, set[str]] = {n: set() for n, _, _ in comps}
    for c in connections:
        for ref in (c.source, c.target):
            comp, var = ref.split(".", 1)
            used[comp].add(var)
    for ref in record:
        comp, var = ref.split(".", 1)
        if descriptions[comp].variables[var].causality == "output":
            used[comp].add(var)
    for ref, _ in bindings.items():
        comp, var = ref.split(".", 1)
        if descriptions[comp].variables[var].causality == "parameter":
            used[comp].add(var)
    units: set[str] = set()
    lines = []
    for cname, source, desc in comps:
        lines.append(f'      <ssd:Component name={quoteattr(cname)} type="application/x-fmu-sharedlibrary" '
                     f'source={quoteattr(source)}>\n        <ssd:Connectors>\n')
        for var in desc.variables.values():  # modelDescription order
            if var.name not in used[cname] or var.type == "String":
                continue
            kind = {"parameter": "parameter", "input": "input", "output": "output",
                    "calculatedParameter": "calculatedParameter"}.get(var.causality, "unspecified")
            lines.append(_connector(var.name, kind, var))
            if var.type == "Real" and var.unit:
                units.add(var.unit)
        lines.append("        </ssd:Connectors>\n")
        own = {ref.split(".", 1)[1]: bound for ref, bound in bindings.items() if ref.split(".", 1)[0] == cname}
        if own:  # component-level, names without the prefix: what libcosim and most C/C++ readers apply
            lines.append("        <ssd:ParameterBindings>\n          <ssd:ParameterBinding>\n"
                         "            <ssd:ParameterValues>\n"
                         + _parameter_set_xml(label, own, "              ")
                         + "            </ssd:ParameterValues>\n          </ssd:ParameterBinding>\n"
                         "        </ssd:ParameterBindings>\n")
        lines.append("      </ssd:Component>\n")
    conn_lines = []
    for c in connections:
        se, sc_ = c.source.split(".", 1)
        ee, ec = c.target.split(".", 1)
        attrs = f"startElement={quoteattr(se)} startConnector={quoteattr(sc_)} endElement={quoteattr(ee)} endConnector={quoteattr(ec)}"
        if c.gain is None and c.offset == 0.0:
            conn_lines.append(f"      <ssd:Connection {attrs}/>\n")
        else:
            factor = 1.0 if c.gain is None else float(c.gain)
            conn_lines.append(f'      <ssd:Connection {attrs} suppressUnitConversion="true">'
                              f'<ssc:LinearTransformation factor="{factor!r}" offset="{float(c.offset)!r}"/>'
                              "</ssd:Connection>\n")
    unit_lines = []
    for unit in sorted(units):
        base = _base_unit(unit)
        if base is None:
            unit_lines.append(f"    <ssc:Unit name={quoteattr(unit)}><ssc:BaseUnit/></ssc:Unit>\n")
            continue
        exps, factor = base
        attrs = "".join(f' {k}="{v}"' for k, v in exps.items()) + (f' factor="{factor!r}"' if factor != 1.0 else "")
        unit_lines.append(f"    <ssc:Unit name={quoteattr(unit)}><ssc:BaseUnit{attrs}/></ssc:Unit>\n")
    scheme = CouplingScheme(experiment.scheme).value
    rec = " ".join(record)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<ssd:SystemStructureDescription xmlns:ssd="{_NS["ssd"]}" xmlns:ssc="{_NS["ssc"]}" '
        f'xmlns:ssv="{_NS["ssv"]}" xmlns:osp="{_NS_OSP}" version="1.0" name={quoteattr(name)} '
        f'description={quoteattr(f"robopid scenario {name}, variant {label}")} generationTool="robopid">\n'
        f'  <ssd:System name="root">\n'
        "    <ssd:Elements>\n" + "".join(lines) + "    </ssd:Elements>\n"
        + ("    <ssd:Connections>\n" + "".join(conn_lines) + "    </ssd:Connections>\n" if conn_lines else "")
        + "  </ssd:System>\n"
        + ("  <ssd:Units>\n" + "".join(unit_lines) + "  </ssd:Units>\n" if unit_lines else "")
        + f'  <ssd:DefaultExperiment startTime="{experiment.start_s!r}" stopTime="{experiment.stop_s!r}">\n'
        f'    <ssd:Annotations>\n      <ssc:Annotation type="{_ANNOTATION_TYPE}">'
        f'<robopid:Experiment xmlns:robopid="{_NS_ROBOPID}" stepSize="{experiment.step_size_s!r}" '
        f'algorithm="{scheme}" variant={quoteattr(label)} recordEvery="{int(every)}" '
        f'parameterSet="{PARAMETER_SET_FILE}" record={quoteattr(rec)}'
        + (f" report={quoteattr(report)}" if report else "") + '/></ssc:Annotation>\n'
        # libcosim's fixed-step master: it reads the step from here (a Jacobi scheme)
        f'      <ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>'
        f'<osp:FixedStepAlgorithm baseStepSize="{experiment.step_size_s!r}"/></osp:Algorithm></ssc:Annotation>\n'
        "    </ssd:Annotations>\n"
        "  </ssd:DefaultExperiment>\n"
        "</ssd:SystemStructureDescription>\n"
    )
