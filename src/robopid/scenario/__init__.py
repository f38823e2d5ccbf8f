"""Scenario files (TOML) → validated frozen dataclasses, resolved against their FMUs.

A scenario names its FMU components, how they are connected, the stimuli, the experiment,
what is recorded, the variants (parameter overrides, e.g. the paper's mass variations),
the metrics and the figures.  The format is documented key by key in
``docs/scenario-format.md``; the layers are in ``docs/architecture.md``.

Everything is validated before anything runs and *all* problems are reported at once
in one `ScenarioError`, each naming the file and the key path
(``components.plant.parameters.mass_factr``) and, for unknown keys, the likely intended
one.  When a component's FMU file exists its modelDescription is read (``fmpy``) and every
variable name in the scenario is checked against it.

Running a scenario is :func:`robopid.runs.run_scenario`.
"""

from .model import (
                    STIMULUS_FIELDS,
                    ComponentSpec,
                    ConnectionSpec,
                    FiguresSpec,
                    MetricsSpec,
                    RecordSpec,
                    Scenario,
                    ScenarioInfo,
                    StimulusSpec,
                    Value,
                    VariantSpec,
)
from .parse import KEYS, load_scenario, parse_scenario
from .problems import Problem, ScenarioError
from .resolve import ResolvedScenario, resolve_scenario, variant_fmu

__all__ = [
    "ScenarioError",
    "Problem",
    "Scenario",
    "ScenarioInfo",
    "ComponentSpec",
    "ConnectionSpec",
    "StimulusSpec",
    "RecordSpec",
    "VariantSpec",
    "MetricsSpec",
    "FiguresSpec",
    "ResolvedScenario",
    "Value",
    "load_scenario",
    "parse_scenario",
    "resolve_scenario",
    "variant_fmu",
    "STIMULUS_FIELDS",
    "KEYS",
]
