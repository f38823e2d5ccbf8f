"""Complete the modelDescription.xml that ``pythonfmu build`` writes, from the variable table.

pythonfmu's ``Real`` has no unit and its ModelStructure lists outputs without dependencies;
:func:`complete_model_description` adds what a commercial tool expects: UnitDefinitions with
base-unit exponents and display units, ``unit``/``displayUnit``/``description`` on every
variable, DefaultExperiment, ModelStructure (outputs with dependencies, InitialUnknowns),
capability flags and the model's metadata. :func:`rewrite_fmu` applies it inside an FMU file.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from ...files import publish_zip
from ..runtime.variables import UNITS

#: Capability flags set on the CoSimulation element.
CAPABILITIES = {
    "canHandleVariableCommunicationStepSize": "true",
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
    "canInterpolateInputs": "false",
    "canBeInstantiatedOnlyOncePerProcess": "false",
}

#: Order of the children of fmiModelDescription in the FMI 2.0 schema.
_ORDER = ("ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions", "LogCategories",
          "DefaultExperiment", "VendorAnnotations", "ModelVariables", "ModelStructure")


class ModelDescriptionMismatch(RuntimeError):
    """The XML written by pythonfmu does not list the variables of the table, in its order."""


def _unit_definitions(used_units) -> ET.Element:
    node = ET.Element("UnitDefinitions")
    for name in sorted(used_units):
        exponents, displays = UNITS[name]
        unit = ET.SubElement(node, "Unit", {"name": name})
        ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in exponents.items()})
        for display, (factor, offset) in displays.items():
            ET.SubElement(unit, "DisplayUnit",
                          {"name": display, "factor": repr(float(factor)), "offset": repr(float(offset))})
    return node


def complete_model_description(root: ET.Element, variables, *, description: str, author: str,
                               version: str, license: str, generation_tool: str,
                               default_experiment=(0.0, 20.0, 0.001), annotations=None) -> ET.Element:
    """Complete a pythonfmu modelDescription (``root``, modified in place) from ``variables``.

    Parameters:
        root: parsed ``fmiModelDescription`` element.
        variables: the FMU's :class:`~robopid.fmus.runtime.variables.Variable` table, in
            value-reference order (as the slave registered it).
        description, author, version, license, generation_tool: model metadata.
        default_experiment: (startTime, stopTime, stepSize), s.
        annotations: optional attributes of ``<VendorAnnotations><Tool name="robopid"><Chain .../>``
            (the robot chain the FMU models: base, tip, joints, locked joints).

    Returns:
        ``root``.

    Raises:
        ModelDescriptionMismatch: the XML's variables are not the table's (name or order).
    """
    root.set("description", description)
    root.set("author", author)
    root.set("version", version)
    root.set("license", license)
    root.set("generationTool", generation_tool)
    root.set("variableNamingConvention", "structured")

    cs = root.find("CoSimulation")
    for key, value in CAPABILITIES.items():
        cs.set(key, value)

    model_variables = root.find("ModelVariables")
    xml_vars = list(model_variables.findall("ScalarVariable"))
    names = [v.get("name") for v in xml_vars]
    expected = [v.name for v in variables]
    if names != expected:
        raise ModelDescriptionMismatch(
            f"modelDescription lists variables {names[:6]}... ({len(names)}), the table "
            f"{expected[:6]}... ({len(expected)})")
    index = {v.name: i + 1 for i, v in enumerate(variables)}
    used_units = set()
    for node, var in zip(xml_vars, variables):
        node.set("description", var.description)
        if var.initial:
            node.set("initial", var.initial)
        typed = node.find(var.type)
        if typed is None:
            raise ModelDescriptionMismatch(f"variable {var.name!r}: expected a {var.type} element")
        if var.unit:
            typed.set("unit", var.unit)
            used_units.add(var.unit)
            if var.display_unit:
                typed.set("displayUnit", var.display_unit)
        if var.start is not None:
            typed.set("start", repr(float(var.start)) if var.type == "Real" else str(var.start))
        elif "start" in typed.attrib:
            del typed.attrib["start"]

    for tag in ("UnitDefinitions", "DefaultExperiment", "ModelStructure") + (("VendorAnnotations",) if annotations else ()):
        old = root.find(tag)
        if old is not None:
            root.remove(old)
    start, stop, step = default_experiment
    new = {
        "UnitDefinitions": _unit_definitions(used_units),
        "DefaultExperiment": ET.Element("DefaultExperiment", {
            "startTime": repr(float(start)), "stopTime": repr(float(stop)), "stepSize": repr(float(step))}),
        "ModelStructure": _model_structure(variables, index),
    }
    if annotations:
        vendor = ET.Element("VendorAnnotations")
        tool = ET.SubElement(vendor, "Tool", {"name": "robopid"})
        ET.SubElement(tool, "Chain", {key: str(value) for key, value in annotations.items()})
        new["VendorAnnotations"] = vendor
    children = list(root) + list(new.values())
    for child in list(root):
        root.remove(child)
    for child in sorted(children, key=lambda c: _ORDER.index(c.tag)):
        root.append(child)
    return root


def _model_structure(variables, index) -> ET.Element:
    node = ET.Element("ModelStructure")
    outputs = ET.SubElement(node, "Outputs")
    for var in variables:
        if var.causality == "output":
            deps = " ".join(str(index[d]) for d in var.depends_on)
            ET.SubElement(outputs, "Unknown", {"index": str(index[var.name]), "dependencies": deps})
    initial = ET.SubElement(node, "InitialUnknowns")
    for var in variables:
        if var.causality == "calculatedParameter":
            deps = " ".join(str(index[d]) for d in var.depends_on)
            ET.SubElement(initial, "Unknown", {"index": str(index[var.name]), "dependencies": deps})
        elif var.causality == "output" and var.initial in (None, "calculated", "approx"):
            # initial values depend on parameters and inputs: no dependencies attribute means
            # "depends on all knowns", which is always correct
            ET.SubElement(initial, "Unknown", {"index": str(index[var.name])})
    return node


def rewrite_fmu(fmu_path, variables, files=None, **metadata) -> None:
    """Replace modelDescription.xml inside ``fmu_path`` by its completed version.

    ``files``: optional callable ``{name: bytes} -> {name: bytes}`` applied to the other
    archive entries (e.g. to wrap the binary). ``metadata`` are the keyword arguments of
    :func:`complete_model_description`.
    """
    fmu_path = Path(fmu_path)
    with zipfile.ZipFile(fmu_path) as zin:
        originals = {item.filename: item for item in zin.infolist()}
        entries = [(item.filename, zin.read(item.filename)) for item in zin.infolist()]
    if files is not None:
        entries = list(files(dict(entries)).items())
    root = ET.fromstring(dict(entries)["modelDescription.xml"])
    complete_model_description(root, variables, **metadata)
    for element in root.iter():
        if element.text is not None and not element.text.strip():
            element.text = None
        element.tail = None
    ET.indent(root, space="  ")
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    # the file and its members with the user's file mode (mkstemp and writestr make them 0600;
    # an FMU and the files a tool extracts from it are for other tools and users)
    publish_zip(fmu_path, [(name, xml if name == "modelDescription.xml" else data) for name, data in entries],
                originals)
