"""SSP 1.0 export and import of a scenario variant (System Structure and Parameterization).

``export_ssp(scenario, out, variant)`` writes one ``.ssp`` archive:

* ``SystemStructure.ssd`` — one ``ssd:Component`` per FMU (the FMU files under ``resources/``),
  connectors with their type and unit (``ssd:Units`` with the SI base-unit exponents), one
  ``ssd:Connection`` per scalar connection (``ssc:LinearTransformation factor/offset`` where the
  scenario gives a gain or offset), on each component an ``ssd:ParameterBinding`` with the
  variant's parameters and start values inline (``ssd:ParameterValues/ssv:ParameterSet`` named
  after the variant, names without the component prefix: what libcosim and other C/C++ engines
  apply), the same set for the whole system in ``resources/parameters.ssv`` (names
  ``component.variable``: fmpy's ``simulate_ssp(..., parameter_set=read_ssv(archive,
  "resources/parameters.ssv"))``), and ``ssd:DefaultExperiment startTime/stopTime`` with a
  ``org.robopid.experiment`` annotation that holds what SSP 1.0 has no attribute for (step size,
  coupling scheme, recorded names) and the Open Simulation Platform's ``osp:FixedStepAlgorithm``
  annotation (its ``baseStepSize``, read by libcosim). Archives of earlier versions bound the
  values at system level (names ``component.variable``); :func:`read_ssp` reads both.
* Stimuli: a ``constant`` stimulus becomes a start-value binding of its input.  Time-varying
  stimuli (step, ramp, sine, table) cannot be written in plain SSP; they become outputs of a
  generated pythonfmu source FMU ``resources/RobopidStimuli.fmu`` (component ``stimuli``) connected
  to the targets.  It holds the stimuli sampled on the experiment grid (exactly the values the
  master would apply) and outputs, at its current time ``t``, the sample of the grid point at or
  before ``t`` (``floor((t - t0)/h + 1e-6)``, clamped), so accumulated float time in other tools
  does not move a step by one point.  ``noise`` stimuli (added to a connection) and
  ``step_multiple > 1`` have no SSP equivalent and are refused with :class:`SspError`.

Connectors are declared for parameters that are bound (kind ``parameter``), for connected inputs
and outputs, and for the recorded outputs.  Inputs that are only given a start value (constant
stimuli) get *no* connector: fmpy's SSP loop sets every declared input connector before every
step (0.0 when unconnected), which would overwrite the start value.

``read_ssp(path)`` reads such an archive (or any flat SSP 1.0 archive of FMI 2.0 co-simulation
FMUs with system- or component-level inline/``.ssv`` parameter bindings) back into the master's
``System`` and ``Experiment``; ``robopid run OUT.ssp`` runs it (:func:`run_ssp`).

``simulate_fmpy_semantics`` runs a system with our master under the exact loop semantics of
``fmpy.ssp.simulation.simulate_ssp`` (see its docstring) — used to check the export against fmpy.
"""

from __future__ import annotations

import atexit
import json
import math
import re
import shutil
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from robopid.errors import RobopidError

__all__ = [
    "SspError",
    "SspSystem",
    "export_ssp",
    "read_ssp",
    "run_ssp",
    "simulate_fmpy_semantics",
    "container_fmu",
    "STIMULUS_COMPONENT",
    "PARAMETER_SET_FILE",
]

STIMULUS_COMPONENT = "stimuli"
_STIM_MODEL = "RobopidStimuli"
_ANNOTATION_TYPE = "org.robopid.experiment"
_NS_ROBOPID = "urn:robopid:ssp:1"
#: The Open Simulation Platform's SSP annotations (libcosim reads its fixed step from them).
_NS_OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: The whole system's parameter set in the archive, names ``component.variable`` (for fmpy).
PARAMETER_SET_FILE = "resources/parameters.ssv"
_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}


class SspError(RobopidError, ValueError):
    """A scenario that cannot be exported to SSP, or an SSP archive that cannot be run."""


# ----------------------------------------------------------------------------- units

_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED = {"N": {"kg": 1, "m": 1, "s": -2}, "Hz": {"s": -1}, "J": {"kg": 1, "m": 2, "s": -2},
            "W": {"kg": 1, "m": 2, "s": -3}, "g": {"kg": 1}}
_FACTOR = {"g": 1e-3}


def _base_unit(unit: str) -> tuple[dict[str, int], float] | None:
    """SI base exponents and factor of a unit string like ``N.m``, ``rad/s2``, ``1/s`` (None: unknown)."""
    exps: dict[str, int] = {}
    factor = 1.0
    parts = unit.split("/")
    if len(parts) > 2:
        return None
    for sign, part in zip((1, -1), parts):
        for token in part.split("."):
            if token in ("1", ""):
                continue
            m = re.fullmatch(r"([A-Za-z]+)(-?\d+)?", token)
            if m is None:
                return None
            name, power = m.group(1), int(m.group(2) or 1)
            if name in _BASE:
                exps[name] = exps.get(name, 0) + sign * power
            elif name in _DERIVED:
                for b, e in _DERIVED[name].items():
                    exps[b] = exps.get(b, 0) + sign * power * e
                factor *= _FACTOR.get(name, 1.0) ** (sign * power)
            else:
                return None
    return {k: v for k, v in exps.items() if v}, factor


# ----------------------------------------------------------------------------- export


_STIM_SCRIPT = '''"""Source FMU generated by robopid.ssp: the scenario's time-varying stimuli, sampled on its grid."""

import json
import math
import os
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

NAMES = {names!r}
UNITS = {units!r}
# pythonfmu 0.7's loader releases one reference to this module's globals per fmi2Instantiate
# (a borrowed reference): keep some, and one more per instance (robopid.fmu.builder does the same)
_GLOBALS_REFS = [globals() for _ in range(16)]


class {model}(Fmi2Slave):
    author = "robopid"
    description = "time-varying stimuli of a robopid scenario (table on the experiment grid, held)"

    def __init__(self, **kwargs):
        _GLOBALS_REFS.append(globals())
        super().__init__(**kwargs)
        with open(os.path.join(self.resources, "stimuli.json")) as fh:
            spec = json.load(fh)
        self._t0 = float(spec["start"])
        self._h = float(spec["step"])
        self._table = spec["values"]
        self._last = len(self._table[0]) - 1
        self._k = 0
        for i, name in enumerate(NAMES):
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda i=i: self._table[i][self._k]))

    def _at(self, t):
        k = math.floor((t - self._t0) / self._h + 1e-6)
        self._k = min(max(k, 0), self._last)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._at(start_time)

    def do_step(self, current_time, step_size):
        self._at(current_time + step_size)
        return True

    def to_xml(self, model_options=None):
        root = super().to_xml(model_options or {{}})
        position = list(root).index(root.find("CoSimulation")) + 1
        defs = Element("UnitDefinitions")
        for unit in sorted(set(u for u in UNITS if u)):
            SubElement(defs, "Unit", name=unit)
        if len(defs):
            root.insert(position, defs)
        index_of = {{}}
        for index, sv in enumerate(root.find("ModelVariables"), start=1):
            index_of[sv.get("name")] = index
            if sv.get("name") in NAMES and UNITS[NAMES.index(sv.get("name"))]:
                sv.find("Real").set("unit", UNITS[NAMES.index(sv.get("name"))])
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        initial = Element("InitialUnknowns")
        for unknown in outputs:
            unknown.set("dependencies", "")
            SubElement(initial, "Unknown", index=unknown.get("index"), dependencies="")
        structure.insert(list(structure).index(outputs) + 1, initial)
        return root
'''


def _stim_output_name(target: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", target).strip("_")


def _build_stimulus_fmu(targets: Sequence[str], units: Sequence[str | None], times: np.ndarray,
                        samples: np.ndarray, start_s: float, step_s: float, dest_dir: Path) -> Path:
    """Build the source FMU of the time-varying stimuli (pythonfmu) into ``dest_dir``."""
    from pythonfmu.builder import FmuBuilder

    names = [_stim_output_name(t) for t in targets]
    with tempfile.TemporaryDirectory(prefix="robopid-stim-") as tmp:
        script = Path(tmp) / f"{_STIM_MODEL}.py"
        script.write_text(_STIM_SCRIPT.format(names=names, units=list(units), model=_STIM_MODEL))
        data = Path(tmp) / "stimuli.json"
        data.write_text(json.dumps({"start": start_s, "step": step_s, "targets": list(targets),
                                    "values": [[float(v) for v in row] for row in samples]}))
        fmu = FmuBuilder.build_FMU(script, dest=dest_dir, project_files=[data])
    from robopid.fmu.builder import put_status_shim

    put_status_shim(fmu, _STIM_MODEL)  # so that it runs in hosts without Python too
    return Path(fmu)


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
                       sc.record.every, stim_desc if dynamic else None, label)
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


def _ssd_xml(name, system, descriptions, connections, bindings, experiment, record, every, stim_desc, label) -> str:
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
    scheme = experiment.scheme.value if hasattr(experiment.scheme, "value") else str(experiment.scheme)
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
        f'parameterSet="{PARAMETER_SET_FILE}" record={quoteattr(rec)}/></ssc:Annotation>\n'
        # libcosim's fixed-step master: it reads the step from here (a Jacobi scheme)
        f'      <ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>'
        f'<osp:FixedStepAlgorithm baseStepSize="{experiment.step_size_s!r}"/></osp:Algorithm></ssc:Annotation>\n'
        "    </ssd:Annotations>\n"
        "  </ssd:DefaultExperiment>\n"
        "</ssd:SystemStructureDescription>\n"
    )


# ----------------------------------------------------------------------------- import


@dataclass(frozen=True)
class SspSystem:
    """An SSP archive read back for the master.

    ``system`` and ``experiment`` as for :func:`robopid.cosim.simulate`; ``record`` the names
    to record (from the robopid annotation, else every output); ``record_every`` its stride;
    ``name`` the SSD name; ``variant`` the bound variant's label (or the SSD name).
    """

    name: str
    variant: str
    system: object
    experiment: object
    record: tuple[str, ...] | None
    record_every: int


_extract_dirs: list[str] = []


@atexit.register
def _remove_extract_dirs() -> None:
    for d in _extract_dirs:
        shutil.rmtree(d, ignore_errors=True)


def _parse_value(type_name: str, text: str, where: str):
    try:
        if type_name == "Real":
            return float(text)
        if type_name in ("Integer", "Enumeration"):
            return int(text)
        if type_name == "Boolean":
            if text.lower() in ("true", "1"):
                return True
            if text.lower() in ("false", "0"):
                return False
            raise ValueError(text)
    except (TypeError, ValueError):
        raise SspError(f"{where}: value {text!r} is not a valid {type_name}") from None
    return text


def _attribute(path, element, name: str, convert, expected: str, default=None):
    """Attribute ``name`` of an SSD element converted, or an SspError naming it and the value."""
    text = element.get(name, default)
    try:
        return convert(text)
    except (TypeError, ValueError):
        raise SspError(f"{path}: <{element.tag.split('}')[-1]} {name}={text!r}>: expected {expected}") from None


def read_ssp(path, step_size_s: float | None = None, scheme=None, allow_external_sources: bool = False) -> SspSystem:
    """Read an SSP 1.0 archive into the master's System and Experiment.

    Parameters
    ----------
    path : str or Path
        The ``.ssp`` file (validated against the SSD schema by fmpy's ``read_ssd``).
    step_size_s : float, optional
        Communication step, s (default: the robopid annotation's ``stepSize``).
    scheme : CouplingScheme or str, optional
        Default: the annotation's ``algorithm``, else Jacobi (fmpy's SSP loop).
    allow_external_sources : bool
        Load components whose ``source`` lies outside the archive (absolute or ``../``), with a
        warning naming each. Default False: refused (an FMU carries native code).

    Returns
    -------
    SspSystem

    Raises
    ------
    SspError
        Not a readable SSP archive, schema-invalid SSD, nested systems, non-FMU components,
        no step size, parameter names that match no component.
    """
    from xml.etree import ElementTree as ET

    from fmpy.ssp.ssd import read_ssd

    from robopid.cosim.algorithm import CouplingScheme
    from robopid.cosim.connections import Connection
    from robopid.cosim.fmu import load_fmu
    from robopid.cosim.master import Component, Experiment, System

    path = Path(path)
    if not path.is_file():
        raise SspError(f"SSP archive {str(path)!r} does not exist")
    from robopid.untrusted import check_archive

    try:
        with zipfile.ZipFile(path) as z:
            check_archive(path, z, SspError, what="SSP archive")
            if "SystemStructure.ssd" not in z.namelist():
                raise SspError(f"{path}: no SystemStructure.ssd in the archive")
            bad = z.testzip()
            if bad is not None:
                raise SspError(f"{path}: archive member {bad!r} is corrupt (bad CRC)")
            root = ET.fromstring(z.read("SystemStructure.ssd"))
        ssd = read_ssd(str(path), validate=True)
    except SspError:
        raise
    except zipfile.BadZipFile as exc:
        raise SspError(f"{path}: not an SSP archive (not a readable ZIP file: {exc})") from None
    except KeyError as exc:  # a member the SSD names (an .ssv file) is not in the archive
        detail = exc.args[0] if exc.args else exc
        raise SspError(f"{path}: {detail} (a file the SystemStructure.ssd refers to)") from None
    except Exception as exc:  # lxml/fmpy schema errors, XML syntax errors
        raise SspError(f"{path}: {exc}") from None

    top = ssd.system
    from fmpy.ssp.ssd import Component as SsdComponent

    for el in top.elements:
        if not isinstance(el, SsdComponent):
            raise SspError(f"{path}: element '{el.name}' is a {type(el).__name__}; only flat systems of FMU components are supported")
        if el.type not in (None, "application/x-fmu-sharedlibrary"):
            raise SspError(f"{path}: component '{el.name}' has type {el.type!r}; expected application/x-fmu-sharedlibrary")

    from robopid.untrusted import check_archive, is_inside

    tmp = tempfile.mkdtemp(prefix="robopid-ssp-")
    _extract_dirs.append(tmp)
    try:
        with zipfile.ZipFile(path) as z:
            check_archive(path, z, SspError, what="SSP archive")
            z.extractall(tmp)
    except SspError:
        raise
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:  # a bad CRC, a truncated member
        raise SspError(f"{path}: the archive cannot be extracted: {exc}") from None

    descs = {}
    for el in top.elements:
        source = str(el.source or "")
        if source.startswith("file:"):
            source = source[5:].lstrip("/") if not source.startswith("file:/") else source[5:]
        inside = not (source.startswith("/") or "\\" in source) and is_inside(tmp, Path(tmp) / source)
        if not inside:
            if not allow_external_sources:
                raise SspError(f"{path}: component '{el.name}': source {el.source!r} lies outside the archive; an "
                               f"FMU carries native code, so robopid loads only the archive's own FMUs (pass "
                               f"allow_external_sources=True / --allow-external-fmu to load it anyway)")
            import warnings

            fmu_path = Path(source) if Path(source).is_absolute() else (Path(path).parent / source)
            warnings.warn(f"{path}: component '{el.name}' loads the FMU {str(fmu_path.resolve())!r} from outside "
                          f"the archive (allowed by the caller)", RuntimeWarning, stacklevel=2)
        else:
            fmu_path = Path(tmp) / source
        if not fmu_path.is_file():
            raise SspError(f"{path}: component '{el.name}': source {el.source!r} is not in the archive")
        descs[el.name] = (fmu_path, load_fmu(fmu_path))

    values: dict[str, dict[str, object]] = {n: {} for n in descs}

    def bind(bindings, prefix_component: str | None):
        for b in bindings:
            prefix = b.prefix or ""
            for pset in b.parameterValues:
                for p in pset.parameters:
                    full = prefix + p.name
                    if prefix_component is not None:
                        comp, var = prefix_component, full
                    else:
                        comp, _, var = full.partition(".")
                    where = f"{path}: parameter {full!r}"
                    if comp not in descs:
                        raise SspError(f"{where}: no component '{comp}'; expected one of {sorted(descs)}")
                    variables = descs[comp][1].variables
                    if var not in variables:
                        raise SspError(f"{where}: {descs[comp][0].name} has no variable {var!r}")
                    values[comp][var] = _parse_value(variables[var].type, p.value, where)

    bind(top.parameterBindings, None)
    for el in top.elements:
        bind(el.parameterBindings, el.name)

    components = []
    for el in top.elements:
        fmu_path, desc = descs[el.name]
        params = {k: v for k, v in values[el.name].items() if desc.variables[k].causality == "parameter"}
        starts = {k: v for k, v in values[el.name].items() if desc.variables[k].causality != "parameter"}
        components.append(Component(el.name, fmu_path, params, starts))
    # fmpy 0.3.32's reader looks for ssd:LinearTransformation; the schema's is ssc:LinearTransformation
    transforms = {}
    for c in root.findall("ssd:System/ssd:Connections/ssd:Connection", _NS):
        lt = c.find("ssc:LinearTransformation", _NS)
        if lt is None:
            lt = c.find("ssd:LinearTransformation", _NS)
        if lt is not None:
            key = (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
            transforms[key] = (float(lt.get("factor", 1.0)), float(lt.get("offset", 0.0)))
    connections = []
    for c in top.connections:
        if c.startElement is None or c.endElement is None:
            raise SspError(f"{path}: connection {c.startConnector!r} -> {c.endConnector!r} uses a system connector; "
                           "only connections between components are supported")
        lt = transforms.get((c.startElement, c.startConnector, c.endElement, c.endConnector))
        gain = None if lt is None else lt[0]
        offset = 0.0 if lt is None else lt[1]
        connections.append(Connection.between(f"{c.startElement}.{c.startConnector}",
                                              f"{c.endElement}.{c.endConnector}", gain=gain, offset=offset))

    start, stop, step, algorithm, record, every, variant = 0.0, 1.0, None, None, None, 1, ssd.name
    exp = root.find("ssd:DefaultExperiment", _NS)
    if exp is not None:
        start = _attribute(path, exp, "startTime", float, "a time in s", default="0.0")
        stop = _attribute(path, exp, "stopTime", float, "a time in s", default="1.0")
        ann = exp.find(f"ssd:Annotations/ssc:Annotation[@type='{_ANNOTATION_TYPE}']/{{{_NS_ROBOPID}}}Experiment", _NS)
        if ann is not None:
            step = _attribute(path, ann, "stepSize", float, "a step size in s") if ann.get("stepSize") else None
            algorithm = ann.get("algorithm")
            every = _attribute(path, ann, "recordEvery", int, "a whole number >= 1", default="1")
            if every < 1:
                raise SspError(f"{path}: {_ANNOTATION_TYPE} recordEvery = {every}; expected a whole number >= 1")
            record = tuple(ann.get("record", "").split()) or None
            variant = ann.get("variant", variant)
        osp = exp.find(f"ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']/"
                       f"{{{_NS_OSP}}}Algorithm/{{{_NS_OSP}}}FixedStepAlgorithm", _NS)
        if step is None and osp is not None and osp.get("baseStepSize"):
            step = _attribute(path, osp, "baseStepSize", float, "a step size in s")
    if step_size_s is not None:
        step = float(step_size_s)
    if step is None:
        raise SspError(f"{path}: no step size (no {_ANNOTATION_TYPE} annotation); pass step_size_s")
    if not (math.isfinite(step) and step > 0):
        raise SspError(f"{path}: step size {step!r} s; expected a finite value > 0")
    if not (math.isfinite(start) and math.isfinite(stop) and stop > start):
        raise SspError(f"{path}: DefaultExperiment startTime = {start!r}, stopTime = {stop!r}; expected finite "
                       f"times with stopTime > startTime")
    if scheme is None:
        scheme = algorithm or CouplingScheme.JACOBI
    try:
        scheme = CouplingScheme(scheme)
    except ValueError:
        raise SspError(f"{path}: coupling algorithm {scheme!r}; expected one of "
                       f"{', '.join(s.value for s in CouplingScheme)}") from None
    return SspSystem(ssd.name, variant, System(components, connections),
                     Experiment(start, stop, step, scheme), record, every)


# ----------------------------------------------------------------------------- fmpy semantics

def simulate_fmpy_semantics(system, experiment, record=None):
    """Run ``system`` with our master under the loop semantics of fmpy's ``simulate_ssp``.

    fmpy 0.3 (``fmpy/ssp/simulation.py``): every connector value starts at 0.0; each FMU is
    instantiated, ``setupExperiment``, parameters set, ``enterInitializationMode`` and
    ``exitInitializationMode`` (no propagation of outputs to inputs at initialization); then at
    each point ``t``: for every component in turn set its inputs from the connector values,
    ``doStep(t, h)``, read its outputs; then copy outputs to the connected inputs.  So step 0
    uses 0.0 for every connected input and step ``k >= 1`` the outputs after step ``k - 1``:
    our Jacobi scheme from ``k = 1`` on.  This function is :func:`robopid.cosim.simulate`
    with ``scheme=JACOBI`` and ``start_inputs="zero"`` (see
    :class:`~robopid.cosim.master.Experiment`).  Connection gains/offsets are applied (fmpy
    ignores them: compare only systems without them).

    Row alignment: fmpy's row labelled ``t_k`` holds the values *after* step ``k`` (outputs at
    ``t_{k+1}``); our row ``k + 1`` holds the same outputs.

    Parameters
    ----------
    system, experiment, record
        As for :func:`robopid.cosim.simulate` (``experiment.scheme`` and
        ``experiment.start_inputs`` are replaced).

    Returns
    -------
    Results
    """
    import dataclasses

    from robopid.cosim import simulate
    from robopid.cosim.algorithm import CouplingScheme

    experiment = dataclasses.replace(experiment, scheme=CouplingScheme.JACOBI, start_inputs="zero")
    return simulate(system, experiment, record=record)


# ----------------------------------------------------------------------------- run


def run_ssp(path, out_dir=None, progress: bool = True, allow_external_sources: bool = False) -> Path:
    """``robopid run OUT.ssp``: simulate an SSP archive with the master, write ``results.csv``.

    Parameters
    ----------
    path : str or Path
        The archive.
    out_dir : str or Path, optional
        Output directory (default ``results/<SSD name>``, the name made one safe folder name).
    allow_external_sources : bool
        See :func:`read_ssp`.
    progress : bool
        tqdm progress bar on stderr.

    Returns
    -------
    Path
        The ``results.csv`` written (column ``variant`` = the bound variant's label).
    """
    from robopid.cosim import simulate
    from robopid.cosim.errors import CosimError
    from robopid.results import write_results_csv
    from robopid.untrusted import safe_path_component

    ssp = read_ssp(path, allow_external_sources=allow_external_sources)
    # the name comes from the archive (anyone's): one safe folder name under results/, never a path
    out = Path(out_dir) if out_dir else Path("results") / safe_path_component(ssp.name, "ssp")
    out.mkdir(parents=True, exist_ok=True)
    bar = None
    cb = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=1, desc=ssp.variant, unit="step", file=sys.stderr)

        def cb(done, total):
            bar.total = total
            bar.n = done
            bar.refresh()

    from robopid import interrupts
    from robopid.files import FolderInUse, folder_lock

    partial = out / "partial.csv"
    try:
        lock = folder_lock(out).__enter__()
    except FolderInUse as exc:
        raise SspError(str(exc)) from None
    try:
        try:
            # the FMUs run in this process: SIGINT/SIGTERM are noted and raised between two steps
            with interrupts.interruptible(deferred=True):
                results = simulate(ssp.system, ssp.experiment, record=ssp.record, record_every=ssp.record_every,
                                   progress=cb)
        except KeyboardInterrupt as exc:  # the rows so far -> partial.csv, then the interrupt goes on
            stopped = interrupts.as_run_interrupted(exc)
            rows = stopped.partial_results
            if rows is not None and len(rows):
                write_results_csv(partial, {ssp.variant: rows})
                stopped.partial_csv = partial
            _write_ssp_summary(out, path, ssp, f"**INTERRUPTED** ({stopped.signal_name})", rows)
            if stopped is exc:
                raise
            raise stopped from None
        except CosimError as exc:  # an FMU failed: its rows so far -> partial.csv
            if exc.partial_results is not None and len(exc.partial_results):
                write_results_csv(partial, {ssp.variant: exc.partial_results})
            _write_ssp_summary(out, path, ssp, f"**FAILED**: {exc}", exc.partial_results)
            raise
        finally:
            if bar is not None:
                bar.close()
        if partial.exists():
            partial.unlink()  # stale, from an earlier run into this folder
        written = write_results_csv(out / "results.csv", {ssp.variant: results})
        _write_ssp_summary(out, path, ssp, "completed", results)
        return written
    finally:
        lock.__exit__(None, None, None)


def _write_ssp_summary(out: Path, path, ssp, status: str, rows) -> None:
    """``summary.md`` of an SSP run: the archive, the experiment, how the run ended, what is kept."""
    from robopid.files import write_text_atomic as _write_text_atomic
    from robopid.markdown import md_code, md_line

    ex = ssp.experiment
    lines = [f"# {md_line(ssp.name)}", "", f"SSP archive: {md_code(path)}", "",
             f"Experiment: t = {ex.start_s:g} … {ex.stop_s:g} s, step h = {ex.step_size_s:g} s, {ex.scheme.value}, "
             f"recorded every {ssp.record_every} step(s).", "", "## Variant", "",
             f"- {md_code(ssp.variant)}: {md_line(status)}"]
    if status != "completed":
        last = float(rows.time[-1]) if rows is not None and len(rows) else None
        lines += ["", ("Rows recorded before that are in `partial.csv` (t = "
                       f"{float(rows.time[0]):g} … {last:g} s); missing: t > {last:g} s. `results.csv` is not written."
                       if last is not None else "Nothing was recorded; `results.csv` is not written.")]
    _write_text_atomic(out / "summary.md", "\n".join(lines) + "\n")


# ----------------------------------------------------------------------------- fmpy container


def container_fmu(ssp_path, out, step_size_s: float | None = None) -> Path:
    """Build fmpy's FMU container (``fmpy.container_fmu``, FMI 2.0) of an SSP archive's system.

    fmpy 0.3.32's (Rust) container instantiates the archive's FMUs and sets the bound values as
    start values; at ``fmi2ExitInitializationMode`` and after each internal step (``fmi2DoStep``
    of every component) it makes one pass over the connections in list order, each a get from
    the source and a set on the destination.  A feedthrough output read in that pass is thus
    evaluated with the inputs already set earlier in the same pass.  Connections from outputs
    without direct feedthrough are listed first here, so for systems whose feedthrough paths are
    one connection long (plant -> feedthrough controller -> plant, stimulus FMU -> plant) that
    pass is exactly our **Gauss-Seidel** update, at initialization and at every step (measured:
    identical results, tests/test_ssp.py).  Exposed container variables: every Real component
    output as ``component.variable`` and every bound value as a parameter of the same name.
    Connection gains/offsets are refused (the container copies values unchanged).

    Parameters
    ----------
    ssp_path : str or Path
        The archive (read with :func:`read_ssp`).
    out : str or Path
        The container FMU to write.
    step_size_s : float, optional
        The container's fixed internal step (default: the archive's step size).

    Returns
    -------
    Path
    """
    import uuid

    import attrs
    from fmpy import read_model_description
    from fmpy.container_fmu import Configuration
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component as CComponent
    from fmpy.container_fmu.config import Connection as CConnection
    from fmpy.model_description import (
        CoSimulation,
        DefaultExperiment,
        ModelDescription,
        ModelVariable,
    )

    from robopid.cosim.fmu import load_fmu

    ssp = read_ssp(ssp_path)
    h = ssp.experiment.step_size_s if step_size_s is None else float(step_size_s)
    comps, mvars = {}, {}
    for c in ssp.system.components:
        md = read_model_description(str(c.fmu_path))
        comps[c.name] = CComponent(name=c.name, filename=Path(c.fmu_path), modelDescription=md)
        mvars[c.name] = {v.name: v for v in md.modelVariables}
    descs = {c.name: load_fmu(c.fmu_path) for c in ssp.system.components}

    def no_feedthrough(conn) -> bool:
        return not descs[conn.from_component].feedthrough_inputs(conn.from_variable)

    conns = []
    for conn in sorted(ssp.system.connections, key=lambda c: 0 if no_feedthrough(c) else 1):
        if conn.gain is not None or conn.offset != 0.0:
            raise SspError(f"container: connection {conn.source} -> {conn.destination} has a gain/offset; "
                           "fmpy's container copies values unchanged")
        # fmpy 0.3.32 writes a connection's type as the FMI 2 name ("Real"), which its container
        # then rejects (it expects "Float64"): pass the connectors with the FMI 3 type name
        src = attrs.evolve(mvars[conn.from_component][conn.from_variable], type="Float64")
        dst = attrs.evolve(mvars[conn.to_component][conn.to_variable], type="Float64")
        if mvars[conn.from_component][conn.from_variable].type != "Real":
            raise SspError(f"container: connection {conn.source} -> {conn.destination} is not Real")
        conns.append(CConnection(comps[conn.from_component], [src], comps[conn.to_component], [dst]))
    variables = [ModelVariable(type="Real", variability="continuous", causality="independent", name="time")]
    mappings = {}
    for c in ssp.system.components:
        for name, value in {**c.parameters, **c.start_values}.items():
            v = mvars[c.name][name]
            if v.type != "Real":
                raise SspError(f"container: {c.name}.{name} is {v.type}; only Real values are bound here")
            cv = ModelVariable(type="Real", variability="fixed", causality="parameter", initial="exact",
                               name=f"{c.name}.{name}", start=repr(float(value)))
            variables.append(cv)
            mappings[cv] = [(comps[c.name], v)]
        for v in mvars[c.name].values():
            if v.causality == "output" and v.type == "Real":
                cv = ModelVariable(type="Real", variability="continuous", causality="output", initial="calculated",
                                   name=f"{c.name}.{v.name}")
                variables.append(cv)
                mappings[cv] = [(comps[c.name], v)]
    md = ModelDescription(fmiVersion="2.0", modelName=f"{ssp.name}_container", instantiationToken=str(uuid.uuid4()),
                          defaultExperiment=DefaultExperiment(startTime=str(ssp.experiment.start_s),
                                                              stopTime=str(ssp.experiment.stop_s), stepSize=str(h)),
                          coSimulation=CoSimulation(fixedInternalStepSize=h), modelVariables=variables)
    md.guid = md.instantiationToken
    config = Configuration(parallelDoStep=False, modelDescription=md, components=list(comps.values()),
                           connections=conns, variableMappings=mappings)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="robopid-container-"))
    try:
        create_container_fmu(config, work, out.resolve())
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out
