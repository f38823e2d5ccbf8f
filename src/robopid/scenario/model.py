"""The scenario data model: frozen dataclasses, one per table of a scenario file
(docs/scenario-format.md)."""

from __future__ import annotations

import math
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robopid.cosim.connections import Connection
from robopid.cosim.master import Experiment
from robopid.cosim.stimuli import Signal

Value = float | int | bool | str


def _frozen(d: Mapping) -> Mapping:
    return types.MappingProxyType(dict(d))


@dataclass(frozen=True)
class ScenarioInfo:
    """``[scenario]``: name, description and whether equal names are connected automatically."""

    name: str
    description: str = ""
    connect_by_name: bool = True


@dataclass(frozen=True)
class ComponentSpec:
    """``[components.<name>]``: an FMU and the values set before initialization.

    ``parameters`` and ``start`` map variable names (array values already expanded to
    ``name[1..n]``; a scalar for an array name is broadcast when the FMU is read) to values.
    """

    name: str
    fmu: Path
    parameters: Mapping[str, Value] = field(default_factory=lambda: _frozen({}))
    start: Mapping[str, Value] = field(default_factory=lambda: _frozen({}))
    step_multiple: int = 1


@dataclass(frozen=True)
class ConnectionSpec:
    """``[[connections]]``: the master's own `Connection` (``to = gain * from + offset``; names as
    written, an array name not yet expanded to its elements) and the entry it came from.

    ``gain = None`` means 1 and asks the master to check that the two units are equal.
    """

    connection: Connection
    key: str = field(default="", compare=False)  # the [[connections]] entry, e.g. "connections[2]"


#: kind -> (required fields, optional fields with defaults) of a scenario file; values in SI units;
#: the kinds and field names are those of `robopid.cosim.stimuli` (``Signal.to_plain``)
STIMULUS_FIELDS: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "constant": (("value",), {}),
    "step": (("time", "after"), {"before": 0.0}),
    "ramp": (("slope",), {"start_time": 0.0, "stop_time": math.inf, "offset": 0.0}),
    "sine": (("amplitude", "frequency_hz"), {"phase": 0.0, "offset": 0.0}),
    "table": (("times", "values"), {"interpolation": "linear"}),
    "noise": (("std",), {"cutoff_hz": None, "seed": 0, "mean": 0.0, "filter": "first_order", "order": 2}),
}
#: fields that may be lists (one value per index) when the target has no index
_EXPANDABLE = {
    "constant": ("value",),
    "step": ("time", "after", "before"),
    "ramp": ("slope", "start_time", "stop_time", "offset"),
    "sine": ("amplitude", "frequency_hz", "phase", "offset"),
    "table": (),
    "noise": ("std", "cutoff_hz", "seed", "mean"),
}
_CHOICES = {"interpolation": ("linear", "previous"), "filter": ("first_order", "butterworth", "none")}


@dataclass(frozen=True)
class StimulusSpec:
    """``[[stimuli]]``: the master's own signal (`robopid.cosim.stimuli`) on the input ``target``
    (``noise``: added to the input's connection), and the entry it came from for messages."""

    target: str
    signal: Signal
    key: str = field(default="", compare=False)  # the [[stimuli]] entry it came from, e.g. "stimuli[2]"

    @property
    def kind(self) -> str:
        """The ``kind`` of the scenario file ("constant", "step", ..., "noise")."""
        return self.signal.kind


@dataclass(frozen=True)
class RecordSpec:
    """``[record]``: ``variables`` = ``"all outputs"`` or ``component.variable`` names; every k-th step."""

    variables: str | tuple[str, ...] = "all outputs"
    every: int = 1


@dataclass(frozen=True)
class VariantSpec:
    """``[[variants]]``: a label, overrides ``component.variable -> value`` (arrays expanded) and
    ``fmus``: component -> FMU file replacing the component's ``fmu`` in this variant."""

    label: str
    overrides: Mapping[str, Value] = field(default_factory=lambda: _frozen({}))
    description: str = ""
    fmus: Mapping[str, Path] = field(default_factory=lambda: _frozen({}))


@dataclass(frozen=True)
class MetricsSpec:
    """``[metrics]``: which joints, set points (rad or m), the set-point step's instant (s; a number,
    one per joint, or {joint: s} deduced from the step stimuli), disturbance instant (s), signal names."""

    joints: tuple[int, ...] | None = None
    reference: tuple[float, ...] | float | None = None
    disturbance_time: float | None = None
    step_time: tuple[float, ...] | float | Mapping[int, float] | None = None
    signal: str = "plant.q"
    torque: str = "controller.tau"
    tolerance: float = 0.02


@dataclass(frozen=True)
class FiguresSpec:
    """``[figures]``: which PNGs to write into the output directory."""

    responses: bool = True
    torques: bool = True
    dpi: int = 120
    title: str | None = None


@dataclass(frozen=True)
class Scenario:
    """A parsed and checked scenario file (see ``docs/scenario-format.md``)."""

    path: Path
    info: ScenarioInfo
    components: Mapping[str, ComponentSpec]
    connections: tuple[ConnectionSpec, ...]
    stimuli: tuple[StimulusSpec, ...]
    experiment: Experiment  # the master's own: times in s, CouplingScheme
    record: RecordSpec
    variants: tuple[VariantSpec, ...]
    metrics: MetricsSpec
    figures: FiguresSpec

    @property
    def name(self) -> str:
        return self.info.name

