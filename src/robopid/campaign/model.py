"""The campaign data model: frozen dataclasses, one per table of a campaign file
(docs/campaigns.md), the run points and `CampaignError`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from robopid.scenario import Problem, ResolvedScenario, ScenarioError


class CampaignError(ScenarioError):
    """A campaign file with one or more problems; ``problems`` lists them all (`Problem`), each
    ``FILE: key.path: message`` (problems of the campaign's scenario file name that file)."""

    def __init__(self, problems: Sequence[Problem]):
        self.problems = list(problems)
        body = "\n  ".join(str(p) for p in self.problems)
        Exception.__init__(self, f"{len(self.problems)} problem(s) in campaign:\n  {body}")


@dataclass(frozen=True)
class ParameterTarget:
    """Where a campaign parameter's value goes in a job.

    ``kind`` is ``"variable"`` (``component``; ``names``: the FMU's scalar variables, several for
    a vector such as ``mass_factor[1..n]``; ``sections``: ``"parameters"`` or ``"start"`` per
    name, as in the job), ``"stimulus"`` (``stimuli``: positions in the resolved scenario's
    stimuli, one per element; ``field``) or ``"experiment"`` (``field`` = ``"step"``).
    ``integer``: the variable takes integers only.  ``vector``: the name has no index but
    stands for several elements, so a value may be one number (every element) or one per element.
    """

    kind: str
    component: str = ""
    names: tuple[str, ...] = ()
    sections: tuple[str, ...] = ()
    stimuli: tuple[int, ...] = ()
    field: str = ""
    integer: bool = False
    vector: bool = False

    @property
    def size(self) -> int:
        """Number of scalar elements the name stands for."""
        return len(self.names) if self.kind == "variable" else len(self.stimuli) if self.kind == "stimulus" else 1

    def elements(self) -> tuple[str, ...]:
        """One id per scalar element set (to find a parameter set twice)."""
        if self.kind == "variable":
            return tuple(f"{self.component}.{n}" for n in self.names)
        if self.kind == "stimulus":
            return tuple(f"stimulus {i}.{self.field}" for i in self.stimuli)
        return (f"experiment.{self.field}",)


Value = float | int | tuple[float, ...]


@dataclass(frozen=True)
class Axis:
    """``[[axes]]``: a parameter (as written in the file) and its grid values in file order
    (a number, or a tuple with one number per element of a vector)."""

    parameter: str
    values: tuple[Value, ...]
    target: ParameterTarget = field(compare=False, repr=False)


#: distribution -> its fields (all required), in the order of docs/campaigns.md
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "truncated_normal": ("mean", "std", "low", "high"),
    "lognormal": ("median", "sigma"),
}
SAMPLING_METHODS = ("random", "latin_hypercube")


@dataclass(frozen=True)
class SampledParameter:
    """One entry of ``[monte_carlo.parameters]``: a parameter, its distribution and the
    distribution's fields (``DISTRIBUTIONS``), in the parameter's unit."""

    parameter: str
    distribution: str
    fields: Mapping[str, float]
    target: ParameterTarget = field(compare=False, repr=False)


@dataclass(frozen=True)
class MonteCarlo:
    """``[monte_carlo]``: ``samples`` draws of ``parameters`` (file order) from ``seed``;
    ``method`` ``"random"`` or ``"latin_hypercube"``."""

    samples: int
    seed: int
    method: str
    parameters: tuple[SampledParameter, ...]


@dataclass(frozen=True)
class CampaignMetrics:
    """``[metrics]``: pass/fail limits of a run: overshoot (%), 2 % settling time (s); a run
    whose |signal| exceeds ``divergence_bound`` (rad, or m for a prismatic joint) diverged."""

    overshoot_limit_pct: float = 5.0
    settling_limit_s: float = 1.0
    divergence_bound: float = 1e3


@dataclass(frozen=True)
class TraceSelection:
    """``[traces]``: keep the full time series of the ``keep_worst`` runs worst ``by`` a metric."""

    keep_worst: int = 5
    by: str = "overshoot_pct"


@dataclass(frozen=True)
class Campaign:
    """A parsed and checked campaign file (docs/campaigns.md), with its resolved scenario."""

    path: Path
    name: str
    description: str
    scenario_path: Path
    base_variant: str
    axes: tuple[Axis, ...]
    monte_carlo: MonteCarlo | None
    metrics: CampaignMetrics
    traces: TraceSelection
    resolved: ResolvedScenario = field(repr=False)


@dataclass(frozen=True)
class RunPoint:
    """One run of a campaign: its position ``index`` (0-based) in `run_points`' order, a label,
    the value of every axis and sampled parameter (keyed by the name as written in the file),
    the sample index (0-based; None without Monte Carlo) and the campaign's seed (None without)."""

    index: int
    label: str
    values: dict[str, Value]
    sample: int | None = None
    seed: int | None = None
