"""An SSP archive as one fmpy container FMU."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from .common import SspError
from .read import read_ssp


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
