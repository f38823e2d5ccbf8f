"""Shared base of the master's test FMUs: adds units and output dependencies to the modelDescription.

pythonfmu 0.7 writes neither ``unit`` attributes nor ``dependencies`` in ModelStructure (an output
without ``dependencies`` depends on *all* inputs in FMI 2.0), nor ModelStructure/InitialUnknowns.  Each test slave declares them once in
``UNITS`` / ``DECLARED_TYPES`` / ``DEPENDENCIES`` and this base patches the XML at build time.
"""

from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Slave


class CosimTestSlave(Fmi2Slave):
    """Abstract base (no ``do_step``): never selected by the pythonfmu builder itself."""

    UNITS: dict = {}            # variable name -> unit
    DECLARED_TYPES: dict = {}   # variable name -> (type name, unit) declared in TypeDefinitions
    DEPENDENCIES: dict = {}     # output name -> list of input names it depends on directly

    def to_xml(self, model_options=None):
        root = super().to_xml(model_options or {})
        units = sorted(set(self.UNITS.values()) | {u for _, u in self.DECLARED_TYPES.values()})
        position = list(root).index(root.find("CoSimulation")) + 1
        unit_defs = Element("UnitDefinitions")
        for unit in units:
            SubElement(unit_defs, "Unit", name=unit)
        root.insert(position, unit_defs)
        if self.DECLARED_TYPES:
            type_defs = Element("TypeDefinitions")
            for type_name, unit in sorted(set(self.DECLARED_TYPES.values())):
                simple = SubElement(type_defs, "SimpleType", name=type_name)
                SubElement(simple, "Real", unit=unit)
            root.insert(position + 1, type_defs)
        index_of = {}
        for index, sv in enumerate(root.find("ModelVariables"), start=1):
            name = sv.get("name")
            index_of[name] = index
            real = sv.find("Real")
            if real is None:
                continue
            if name in self.UNITS:
                real.set("unit", self.UNITS[name])
            if name in self.DECLARED_TYPES:
                real.set("declaredType", self.DECLARED_TYPES[name][0])
        outputs = root.find("ModelStructure/Outputs")
        if outputs is not None:  # FMI 2.0: outputs with initial="calculated" are InitialUnknowns too
            initial = Element("InitialUnknowns")
            for unknown in outputs:
                SubElement(initial, "Unknown", index=unknown.get("index"))
            structure = root.find("ModelStructure")
            structure.insert(list(structure).index(outputs) + 1, initial)
        for unknown in outputs if outputs is not None else []:
            sv = root.find("ModelVariables")[int(unknown.get("index")) - 1]
            deps = self.DEPENDENCIES.get(sv.get("name"))
            if deps is not None:
                unknown.set("dependencies", " ".join(str(index_of[d]) for d in deps))
                unknown.set("dependenciesKind", " ".join("fixed" for _ in deps))
        return root
