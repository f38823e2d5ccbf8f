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


from .common import PARAMETER_SET_FILE, STIMULUS_COMPONENT, SspError
from .container import container_fmu
from .export import export_ssp
from .read import SspSystem, read_ssp, simulate_fmpy_semantics
from .run import run_ssp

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
