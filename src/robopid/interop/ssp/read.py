"""SSP 1.0 archive → the master's System and Experiment (:func:`read_ssp`)."""

from __future__ import annotations

import atexit
import json
import math
import shutil
import tempfile
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from .common import _ANNOTATION_TYPE, _NS, _NS_OSP, _NS_ROBOPID, SspError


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
    #: The exporting scenario's [metrics] and [figures] (robopid archives; {} otherwise).
    report: dict = field(default_factory=dict)


_extract_dirs: list[str] = []


@atexit.register
def _remove_extract_dirs() -> None:
    for d in _extract_dirs:
        shutil.rmtree(d, ignore_errors=True)


@contextmanager
def extractions_removed_after():
    """Remove, on leaving (however it is left), the folders :func:`read_ssp` extracted archives
    to meanwhile; without it they stay until this process exits (their FMUs are used there)."""
    before = len(_extract_dirs)
    try:
        yield
    finally:
        made = _extract_dirs[before:]
        del _extract_dirs[before:]
        for folder in made:
            shutil.rmtree(folder, ignore_errors=True)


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
    report: dict = {}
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
            if ann.get("report"):
                try:
                    report = json.loads(ann.get("report"))
                except ValueError:
                    raise SspError(f"{path}: {_ANNOTATION_TYPE} report is not JSON") from None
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
                     Experiment(start, stop, step, scheme), record, every, report if isinstance(report, dict) else {})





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
