"""Monte Carlo draws and the run points of a campaign (docs/campaigns.md).

Both methods share one code path: uniform draws in [0, 1)^d (``random``: a numpy
``Generator(seed)``; ``latin_hypercube``: ``scipy.stats.qmc.LatinHypercube`` seeded by that
generator) mapped through each distribution's inverse CDF (``scipy.stats`` ``ppf``)."""

from __future__ import annotations

import itertools

import numpy as np

from .model import Campaign, MonteCarlo, RunPoint, SampledParameter


def distribution(parameter: SampledParameter):
    """The frozen ``scipy.stats`` distribution of a sampled parameter."""
    from scipy import stats

    f = parameter.fields
    if parameter.distribution == "uniform":
        return stats.uniform(loc=f["low"], scale=f["high"] - f["low"])
    if parameter.distribution == "normal":
        return stats.norm(loc=f["mean"], scale=f["std"])
    if parameter.distribution == "truncated_normal":
        return stats.truncnorm((f["low"] - f["mean"]) / f["std"], (f["high"] - f["mean"]) / f["std"],
                               loc=f["mean"], scale=f["std"])
    if parameter.distribution == "lognormal":
        return stats.lognorm(s=f["sigma"], scale=f["median"])
    raise ValueError(f"unknown distribution {parameter.distribution!r}")


def uniform_draws(monte_carlo: MonteCarlo) -> np.ndarray:
    """The uniform draws in [0, 1), shape (samples, number of parameters): column j belongs to
    ``monte_carlo.parameters[j]``; the same seed gives the same bits."""
    from scipy.stats import qmc

    rng = np.random.default_rng(monte_carlo.seed)
    shape = (monte_carlo.samples, len(monte_carlo.parameters))
    if monte_carlo.method == "latin_hypercube":
        return qmc.LatinHypercube(d=shape[1], seed=rng).random(shape[0])
    return rng.random(shape)


def sample_values(monte_carlo: MonteCarlo) -> np.ndarray:
    """The sampled parameter values (each in its parameter's unit), shape (samples, parameters)."""
    u = np.maximum(uniform_draws(monte_carlo), np.finfo(np.float64).tiny)  # ppf(0) is -inf for unbounded laws
    return np.column_stack([distribution(p).ppf(u[:, j]) for j, p in enumerate(monte_carlo.parameters)])


def _format(value) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(_format(v) for v in value) + "]"
    return f"{value:.12g}"


def run_points(campaign: Campaign) -> list[RunPoint]:
    """Every run of ``campaign``: the grid in axis order (last axis fastest) × the samples (sample
    fastest).  Every grid point gets the same samples (common random numbers).  Without axes
    and Monte Carlo: one point, the base variant."""
    grid = list(itertools.product(*(axis.values for axis in campaign.axes)))
    mc = campaign.monte_carlo
    samples = sample_values(mc) if mc is not None else None
    sample_indices = range(mc.samples) if mc is not None else (None,)
    points = []
    for grid_values in grid:
        values = {axis.parameter: v for axis, v in zip(campaign.axes, grid_values)}
        grid_label = ", ".join(f"{name}={_format(v)}" for name, v in values.items())
        for s in sample_indices:
            point_values = dict(values)
            if s is not None:
                point_values.update({p.parameter: float(samples[s, j]) for j, p in enumerate(mc.parameters)})
            parts = [grid_label] if grid_label else []
            if s is not None:
                parts.append(f"sample {s}")
            points.append(RunPoint(index=len(points), label=", ".join(parts) or campaign.base_variant,
                                   values=point_values, sample=s, seed=None if mc is None else mc.seed))
    return points
