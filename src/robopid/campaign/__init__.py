"""Robustness campaigns (docs/campaigns.md): a campaign file names a scenario file and its base
variant, adds grid axes and Monte Carlo sampling over parameters, and each run is that
variant with one point's values applied.

``load_campaign`` parses and checks the file against the resolved scenario (every problem at
once, in one `CampaignError`); ``run_points`` lists the runs in a fixed order; ``campaign_job``
turns one into the plain-JSON job the executors run (`robopid.runs.jobs.variant_job`'s format).
"""

from .job import campaign_job
from .model import (
                    DISTRIBUTIONS,
                    SAMPLING_METHODS,
                    Axis,
                    Campaign,
                    CampaignError,
                    CampaignMetrics,
                    MonteCarlo,
                    ParameterTarget,
                    RunPoint,
                    SampledParameter,
                    TraceSelection,
)
from .parse import KEYS, SECTIONS, load_campaign, parse_campaign
from .sampling import distribution, run_points, sample_values, uniform_draws
from .targets import record_every_for_step

__all__ = [
                    "DISTRIBUTIONS",
                    "KEYS",
                    "SAMPLING_METHODS",
                    "SECTIONS",
                    "Axis",
                    "Campaign",
                    "CampaignError",
                    "CampaignMetrics",
                    "MonteCarlo",
                    "ParameterTarget",
                    "RunPoint",
                    "SampledParameter",
                    "TraceSelection",
                    "campaign_job",
                    "distribution",
                    "load_campaign",
                    "parse_campaign",
                    "record_every_for_step",
                    "run_points",
                    "sample_values",
                    "uniform_draws",
]
