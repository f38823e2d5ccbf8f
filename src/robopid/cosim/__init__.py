"""Generic FMI 2.0 Co-Simulation master on top of fmpy (knows nothing about robots).

    from robopid.cosim import Component, Connection, Experiment, System, simulate, CouplingScheme

    system = System(
        components=[Component("plant", "fmus/Plant.fmu"), Component("controller", "fmus/Ctrl.fmu")],
        connections=[Connection.between("plant.q[1]", "controller.q[1]"),
                     Connection.between("controller.tau[1]", "plant.tau[1]")],
        stimuli={"controller.q_ref[1]": Step(0.1, 0.0, 1.0)},
    )
    results = simulate(system, Experiment(0.0, 5.0, 1e-3, CouplingScheme.GAUSS_SEIDEL))
    robopid.results.write_results_csv("results.csv", {"nominal": results})   # the results file

Parts: :mod:`.fmu` (one FMU file / instance), :mod:`.connections` (checks),
:mod:`.algorithm` (coupling scheme, ordering, stepping — the semantics are documented there),
:mod:`.stimuli`, :mod:`.recorders`, :mod:`.master` (composition), :mod:`.errors`.
"""

from robopid.cosim.algorithm import (
    CouplingScheme,
    FixedStepAlgorithm,
    feedthrough_order,
)
from robopid.cosim.connections import Connection, check_connections
from robopid.cosim.errors import (
    AlgebraicLoopError,
    CosimConfigError,
    CosimError,
    ExperimentError,
    FmuFileError,
    SystemCheckError,
)
from robopid.cosim.fmu import FmuDescription, FmuInstance, Variable, check_fmu, load_fmu
from robopid.cosim.master import (
    Component,
    Experiment,
    Observer,
    System,
    default_record,
    simulate,
)
from robopid.cosim.recorders import (
    Recorder,
    Results,
)
from robopid.cosim.stimuli import (
    Constant,
    GaussianNoise,
    Ramp,
    Signal,
    Sine,
    Step,
    StimulusError,
    Table,
)

__all__ = [
    "AlgebraicLoopError",
    "Component",
    "Connection",
    "Constant",
    "CosimConfigError",
    "CosimError",
    "CouplingScheme",
    "Experiment",
    "ExperimentError",
    "FixedStepAlgorithm",
    "FmuDescription",
    "FmuFileError",
    "FmuInstance",
    "GaussianNoise",
    "Observer",
    "Ramp",
    "Recorder",
    "Results",
    "Signal",
    "Sine",
    "Step",
    "StimulusError",
    "System",
    "SystemCheckError",
    "Table",
    "Variable",
    "check_connections",
    "default_record",
    "feedthrough_order",
    "load_fmu",
    "check_fmu",
    "simulate",
]
