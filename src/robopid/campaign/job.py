"""A run point as a job: the base variant's `robopid.runs.jobs.variant_job` with the point's
values applied (plain JSON data, what the executors run)."""

from __future__ import annotations

from robopid.runs.jobs import variant_job
from robopid.scenario import Problem

from .model import Campaign, CampaignError, ParameterTarget, RunPoint
from .targets import record_every_for_step


def _targets(campaign: Campaign) -> dict[str, ParameterTarget]:
    out = {axis.parameter: axis.target for axis in campaign.axes}
    if campaign.monte_carlo is not None:
        out.update({p.parameter: p.target for p in campaign.monte_carlo.parameters})
    return out


def _element(value, k: int):
    return value[k] if isinstance(value, tuple) else value


def campaign_job(campaign: Campaign, point: RunPoint) -> dict:
    """The job of ``point``: `variant_job` of the campaign's base variant with each value set
    (FMU parameters and start values, stimulus fields, the communication step and the
    ``record_every`` that keeps the recorded interval, docs/campaigns.md); ``label`` = the point's."""
    targets = _targets(campaign)
    job = variant_job(campaign.resolved, campaign.base_variant)
    components = {c["name"]: c for c in job["components"]}
    for name, value in point.values.items():
        target = targets.get(name)
        if target is None or (isinstance(value, tuple) and len(value) != target.size):
            raise CampaignError([Problem(str(campaign.path), "", f"run point {point.index} ({point.label!r}): "
                                         f"{name!r} = {value!r} is not a parameter of this campaign")])
        if target.kind == "variable":
            comp = components[target.component]
            for k, (var, section) in enumerate(zip(target.names, target.sections)):
                comp[section][var] = _element(value, k)
        elif target.kind == "stimulus":
            for k, i in enumerate(target.stimuli):
                job["stimuli"][i]["fields"][target.field] = _element(value, k)
        else:
            job["experiment"]["step"] = value
            job["record_every"] = record_every_for_step(value, campaign.resolved)
    job["label"] = point.label
    return job
