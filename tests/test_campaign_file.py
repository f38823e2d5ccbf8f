"""Campaign files: format and validation, grid and Monte Carlo points, the job of a point.

The job of a point is checked against an independent reference: a scenario file written with
a variant (or an experiment / stimulus) that sets the same values, through the scenario
package's own parsing and resolution (`variant_job(resolve_scenario(...), label)`).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from robopid.campaign import (
    CampaignError,
    RunPoint,
    campaign_job,
    load_campaign,
    run_points,
    sample_values,
    uniform_draws,
)
from robopid.runs.jobs import variant_job
from robopid.scenario import ScenarioError, load_scenario, resolve_scenario

pytestmark = pytest.mark.fmu


def scenario_text(fmus: dict, *, step: float = 0.001, every: int = 2, disturbance_after: float = 1.0,
                  q_ref: str = "[1.0, 1.0, 1.0]", extra_variant: str = "") -> str:
    """paper_fig6.toml with the given FMUs (and the pieces the references change)."""
    return f"""
[scenario]
name = "fig6_copy"

[components.plant]
fmu = "{fmus['plant']}"
[components.plant.parameters]
q0 = [0.0, 0.7853981633974483, 0.0]
qd0 = [0.0, 0.0, 0.0]
mass_factor = [1.0, 1.0, 1.0]

[components.controller]
fmu = "{fmus['controller']}"
[components.controller.parameters]
lambda = 0.1

[[stimuli]]
target = "controller.q_ref"
kind = "constant"
value = {q_ref}

[[stimuli]]
target = "plant.tau_dist[1]"
kind = "step"
time = 2.0
before = 0.0
after = {disturbance_after!r}

[experiment]
start = 0.0
stop = 5.0
step = {step!r}
algorithm = "gauss-seidel"

[record]
variables = "all outputs"
every = {every}

[[variants]]
label = "nominal"
"plant.mass_factor" = [1.0, 1.0, 1.0]

[[variants]]
label = "+10%"
"plant.mass_factor" = [1.1, 1.1, 1.1]
{extra_variant}
[metrics]
joints = [1, 2, 3]
reference = [1.0, 1.0, 1.0]
disturbance_time = 2.0
"""


@pytest.fixture
def scenario(tmp_path, neuroarm3_fmus) -> Path:
    path = tmp_path / "scenarios" / "fig6.toml"
    path.parent.mkdir()
    path.write_text(scenario_text(neuroarm3_fmus))
    return path


def write_campaign(tmp_path: Path, body: str, header: str = 'scenario = "../scenarios/fig6.toml"') -> Path:
    """A campaign file in tmp_path/campaigns/ (its scenario path is relative to it)."""
    path = tmp_path / "campaigns" / "c.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(f"[campaign]\n{header}\n{body}")
    return path


MC_BODY = """
[monte_carlo]
samples = {samples}
seed = {seed}
method = "{method}"
[monte_carlo.parameters]
"plant.mass_factor[1]" = {{ distribution = "uniform", low = 0.7, high = 1.3 }}
"plant.mass_factor[2]" = {{ distribution = "normal", mean = 1.0, std = 0.1 }}
"plant.mass_factor[3]" = {{ distribution = "truncated_normal", mean = 1.0, std = 0.2, low = 0.7, high = 1.3 }}
"controller.nominal_mass_factor[1]" = {{ distribution = "lognormal", median = 1.0, sigma = 0.1 }}
"""


def mc_campaign(tmp_path, samples=20, seed=12345, method="random", axes=""):
    return load_campaign(write_campaign(tmp_path, axes + MC_BODY.format(samples=samples, seed=seed, method=method)))


# --- the file and its defaults ------------------------------------------------------------------

def test_defaults_and_resolved_scenario(tmp_path, scenario):
    campaign = load_campaign(write_campaign(tmp_path, ""))
    assert campaign.name == "c"
    assert campaign.description == ""
    assert campaign.scenario_path == scenario.resolve()
    assert campaign.base_variant == "nominal"  # the scenario's first variant
    assert campaign.axes == () and campaign.monte_carlo is None
    assert (campaign.metrics.overshoot_limit_pct, campaign.metrics.settling_limit_s,
            campaign.metrics.divergence_bound) == (5.0, 1.0, 1000.0)
    assert (campaign.traces.keep_worst, campaign.traces.by) == (5, "overshoot_pct")
    assert campaign.resolved.scenario.path == scenario.resolve()
    points = run_points(campaign)
    assert points == [RunPoint(0, "nominal", {}, None, None)]
    reference = variant_job(resolve_scenario(load_scenario(scenario)), "nominal")
    assert campaign_job(campaign, points[0]) == reference


def test_settings_are_read(tmp_path, scenario):
    campaign = load_campaign(write_campaign(tmp_path, """
[metrics]
overshoot_limit_pct = 2.5
settling_limit_s = 0.4
divergence_bound = 50.0
[traces]
keep_worst = 0
by = "iae"
""", header='name = "map"\ndescription = "a map"\nscenario = "../scenarios/fig6.toml"\nvariant = "+10%"'))
    assert (campaign.name, campaign.description, campaign.base_variant) == ("map", "a map", "+10%")
    assert (campaign.metrics.overshoot_limit_pct, campaign.metrics.settling_limit_s,
            campaign.metrics.divergence_bound) == (2.5, 0.4, 50.0)
    assert (campaign.traces.keep_worst, campaign.traces.by) == (0, "iae")


# --- the grid ------------------------------------------------------------------------------------

def test_grid_order_and_size(tmp_path, scenario):
    campaign = load_campaign(write_campaign(tmp_path, """
[[axes]]
parameter = "controller.lambda"
values = [0.05, 0.1, 0.2]
[[axes]]
parameter = "plant.mass_factor"
values = [1.0, [1.1, 1.2, 1.3]]
[[axes]]
parameter = "stimuli.plant.tau_dist[1].after"
values = [0.5, 1.0]
"""))
    points = run_points(campaign)
    expected = list(itertools.product([0.05, 0.1, 0.2], [1.0, (1.1, 1.2, 1.3)], [0.5, 1.0]))  # last fastest
    assert len(points) == 12
    assert [p.index for p in points] == list(range(12))
    assert [(p.values["controller.lambda"], p.values["plant.mass_factor"],
             p.values["stimuli.plant.tau_dist[1].after"]) for p in points] == expected
    assert all(list(p.values) == ["controller.lambda", "plant.mass_factor", "stimuli.plant.tau_dist[1].after"]
               for p in points)
    assert all(p.sample is None and p.seed is None for p in points)
    assert len({p.label for p in points}) == 12


def test_linspace_and_logspace_values(tmp_path, scenario):
    campaign = load_campaign(write_campaign(tmp_path, """
[[axes]]
parameter = "controller.lambda"
logspace = [0.01, 1.0, 5]
[[axes]]
parameter = "plant.mass_factor[2]"
linspace = [0.7, 1.3, 7]
[[axes]]
parameter = "plant.mass_factor[3]"
linspace = [0.9, 1.9, 1]
"""))
    lam, mass2, mass3 = (a.values for a in campaign.axes)
    np.testing.assert_allclose(lam, np.logspace(-2.0, 0.0, 5), rtol=1e-13)  # end values, geometric spacing
    np.testing.assert_allclose(mass2, [0.7 + 0.1 * k for k in range(7)], rtol=1e-13)
    assert lam[0] == 0.01 and lam[-1] == 1.0 and mass2[0] == 0.7 and mass2[-1] == 1.3
    assert mass3 == (0.9,)
    assert len(run_points(campaign)) == 5 * 7


# --- Monte Carlo ----------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["random", "latin_hypercube"])
def test_same_seed_same_points_other_seed_other_points(tmp_path, scenario, method):
    first = run_points(mc_campaign(tmp_path, method=method))
    again = run_points(mc_campaign(tmp_path, method=method))
    other = run_points(mc_campaign(tmp_path, seed=12346, method=method))
    assert first == again  # floats compared exactly: bitwise the same
    assert [p.values for p in first] != [p.values for p in other]
    assert all(p.seed == 12345 for p in first) and all(p.seed == 12346 for p in other)
    assert [p.sample for p in first] == list(range(20))
    # every sampled value differs from the other seed's
    a = np.array([list(p.values.values()) for p in first])
    b = np.array([list(p.values.values()) for p in other])
    assert np.all(a != b)


def test_grid_times_samples_share_the_samples(tmp_path, scenario):
    campaign = mc_campaign(tmp_path, samples=5, axes="""
[[axes]]
parameter = "controller.lambda"
values = [0.05, 0.1]
""")
    points = run_points(campaign)
    assert len(points) == 2 * 5
    assert [(p.values["controller.lambda"], p.sample) for p in points] == [
        (lam, s) for lam in (0.05, 0.1) for s in range(5)]  # sample fastest
    sampled = [{k: v for k, v in p.values.items() if k != "controller.lambda"} for p in points]
    assert sampled[:5] == sampled[5:]  # common random numbers across grid points


def test_latin_hypercube_strata(tmp_path, scenario):
    n = 64
    campaign = mc_campaign(tmp_path, samples=n, method="latin_hypercube")
    u = uniform_draws(campaign.monte_carlo)
    assert u.shape == (n, 4)
    for j in range(4):  # each of the n equal strata of each marginal holds exactly one draw
        assert sorted(np.floor(u[:, j] * n).astype(int)) == list(range(n))
    # the uniform parameter's values inherit it: one sample per 1/n of [low, high]
    x = np.array([p.values["plant.mass_factor[1]"] for p in run_points(campaign)])
    assert sorted(np.floor((x - 0.7) / 0.6 * n).astype(int)) == list(range(n))


@pytest.mark.parametrize("method", ["random", "latin_hypercube"])
def test_sample_distributions_against_scipy(tmp_path, scenario, method):
    campaign = mc_campaign(tmp_path, samples=2000, seed=7, method=method)
    x = sample_values(campaign.monte_carlo)
    points = run_points(campaign)
    assert np.array_equal(x[:, 2], [p.values["plant.mass_factor[3]"] for p in points])
    references = [
        stats.uniform(0.7, 0.6),
        stats.norm(1.0, 0.1),
        stats.truncnorm(-1.5, 1.5, loc=1.0, scale=0.2),  # (0.7 - 1) / 0.2, (1.3 - 1) / 0.2
        stats.lognorm(0.1, scale=1.0),                  # median 1 = exp(mu), sigma 0.1
    ]
    for j, reference in enumerate(references):
        assert stats.kstest(x[:, j], reference.cdf).pvalue > 1e-3, j
    assert np.all((x[:, 2] >= 0.7) & (x[:, 2] <= 1.3))
    assert np.all(x[:, 3] > 0)
    assert abs(np.median(x[:, 3]) - 1.0) < 0.01


# --- validation: one line per problem, naming the key ---------------------------------------------

LAMBDA_AXIS = "[[axes]]\nparameter = 'controller.lambda'\n"
MC_HEAD = "[monte_carlo]\nsamples = 2\nseed = 1\n[monte_carlo.parameters]\n"
GOOD_MC = '"plant.mass_factor[2]" = { distribution = "uniform", low = 0.7, high = 1.3 }'

ERRORS = [
    # (body, key, words in the message)
    ("[metric]\n", "metric", "did you mean 'metrics'"),
    ("[traces]\nkeepworst = 1\n", "traces.keepworst", "did you mean 'keep_worst'"),
    ("[[axes]]\nparameter = 'controller.lambda'\nvalues = [0.1]\nvalue = 1\n", "axes[1].value",
     "did you mean 'values'"),
    ("[[axes]]\nparameter = 'controller.lambd'\nvalues = [0.1]\n", "axes[1].parameter", "did you mean 'lambda'"),
    ("[[axes]]\nparameter = 'controler.lambda'\nvalues = [0.1]\n", "axes[1].parameter",
     "did you mean 'controller'"),
    ("[[axes]]\nparameter = 'lambda'\nvalues = [0.1]\n", "axes[1].parameter", "component.variable"),
    ("[[axes]]\nparameter = 'controller.kp'\nvalues = [1.0]\n", "axes[1].parameter", "cannot be set"),
    ("[[axes]]\nparameter = 'plant.q[1]'\nvalues = [1.0]\n", "axes[1].parameter", "causality output"),
    ("[[axes]]\nparameter = 'controller.q_ref[2]'\nvalues = [1.0]\n", "axes[1].parameter", "driven by"),
    ("[[axes]]\nparameter = 'controller.lambda'\nvalues = [[0.1, 0.2]]\n", "axes[1].values[1]", "scalar"),
    ("[[axes]]\nparameter = 'plant.mass_factor'\nvalues = [[1.0, 1.1]]\n", "axes[1].values[1]",
     "expected 3 values"),
    ("[[axes]]\nparameter = 'plant.mass_factor[4]'\nvalues = [1.0]\n", "axes[1].parameter", "index out of range"),
    ("[[axes]]\nparameter = 'controller.lambda'\nvalues = ['fast']\n", "axes[1].values[1]", "finite number"),
    ("[[axes]]\nparameter = 'controller.lambda'\nlinspace = [0.1, 0.2, 0]\n", "axes[1].linspace", "num must be >= 1"),
    ("[[axes]]\nparameter = 'controller.lambda'\nlinspace = [0.1, 0.2]\n", "axes[1].linspace", "[start, stop, num]"),
    ("[[axes]]\nparameter = 'controller.lambda'\nlogspace = [0.0, 0.2, 3]\n", "axes[1].logspace", "> 0"),
    ("[[axes]]\nparameter = 'controller.lambda'\nlogspace = [0.1, -0.2, 3]\n", "axes[1].logspace", "> 0"),
    ("[[axes]]\nparameter = 'controller.lambda'\nvalues = []\n", "axes[1].values", "empty"),
    ("[[axes]]\nparameter = 'controller.lambda'\n", "axes[1]", "exactly one of values, linspace, logspace"),
    ("[[axes]]\nparameter = 'controller.lambda'\nvalues = [0.1]\nlinspace = [0.1, 0.2, 2]\n", "axes[1]",
     "exactly one"),
    ("[[axes]]\nparameter = 'controller.lambda'\nvalues = [0.1, 0.2, 0.1]\n", "axes[1].values[3]", "duplicate"),
    ("[axes]\nparameter = 'controller.lambda'\nvalues = [0.1]\n", "axes", "array of tables"),
    (LAMBDA_AXIS + "values = [0.1]\n" + LAMBDA_AXIS + "values = [0.2]\n", "axes[2].parameter", "axes[1]"),
    ("[[axes]]\nparameter = 'plant.mass_factor'\nvalues = [1.0]\n" + MC_HEAD + GOOD_MC, 'monte_carlo.parameters."plant.mass_factor[2]"', "axes[1]"),
    ("[[axes]]\nparameter = 'experiment.step'\nvalues = [0.003]\n", "axes[1].values[1]", "does not divide"),
    ("[[axes]]\nparameter = 'experiment.step'\nvalues = [0.001, 0.0]\n", "axes[1].values[2]", "> 0"),
    ("[[axes]]\nparameter = 'experiment.step'\nvalues = [-0.001]\n", "axes[1].values[1]", "> 0"),
    ("[[axes]]\nparameter = 'experiment.step'\nvalues = [0.0008]\n", "axes[1].values[1]", "recording interval"),
    ("[[axes]]\nparameter = 'experiment.stop'\nvalues = [4.0]\n", "axes[1].parameter", "experiment.step only"),
    ("[[axes]]\nparameter = 'stimuli.plant.tau_dist[2].after'\nvalues = [1.0]\n", "axes[1].parameter",
     "no stimulus on 'plant.tau_dist[2]'"),
    ("[[axes]]\nparameter = 'stimuli.plant.tau_dist[1].aftr'\nvalues = [1.0]\n", "axes[1].parameter",
     "did you mean 'after'"),
    ("[[axes]]\nparameter = 'stimuli.plant.tau_dist[1].after'\nvalues = [[1.0, 2.0]]\n", "axes[1].values[1]",
     "scalar"),
    ("[monte_carlo]\nsamples = 0\nseed = 1\n[monte_carlo.parameters]\n" + GOOD_MC, "monte_carlo.samples", ">= 1"),
    ("[monte_carlo]\nsamples = 2\n[monte_carlo.parameters]\n" + GOOD_MC, "monte_carlo.seed", "missing"),
    ("[monte_carlo]\nsamples = 2\nseed = -3\n[monte_carlo.parameters]\n" + GOOD_MC, "monte_carlo.seed", ">= 0"),
    ("[monte_carlo]\nsamples = 2\nseed = 1\nmethod = 'latin_hypercub'\n[monte_carlo.parameters]\n" + GOOD_MC,
     "monte_carlo.method", "did you mean 'latin_hypercube'"),
    ("[monte_carlo]\nsamples = 2\nseed = 1\n[monte_carlo.parameters]\n", "monte_carlo.parameters",
     "no parameters"),
    (MC_HEAD + "'plant.mass_factor[2]' = { distribution = 'unifrom', low = 0.7, high = 1.3 }",
     'monte_carlo.parameters."plant.mass_factor[2]".distribution', "did you mean 'uniform'"),
    (MC_HEAD + "'plant.mass_factor[2]' = { distribution = 'normal', mean = 1.0 }",
     'monte_carlo.parameters."plant.mass_factor[2]".std', "missing"),
    (MC_HEAD + "'plant.mass_factor[2]' = { distribution = 'uniform', low = 0.7, high = 1.3, mean = 1.0 }",
     'monte_carlo.parameters."plant.mass_factor[2]".mean', "unknown field of a uniform distribution"),
    (MC_HEAD + "'plant.mass_factor[2]' = { distribution = 'uniform', low = 1.3, high = 1.3 }",
     'monte_carlo.parameters."plant.mass_factor[2]".low', "< high"),
    (MC_HEAD + "'plant.mass_factor[2]' = { distribution = 'truncated_normal', mean = 1.0, std = 0.1, low = 2.0, high = 1.3 }",
     'monte_carlo.parameters."plant.mass_factor[2]".low', "< high"),
    (MC_HEAD + "'plant.mass_factor[2]' = { distribution = 'normal', mean = 1.0, std = 0.0 }",
     'monte_carlo.parameters."plant.mass_factor[2]".std', "> 0"),
    (MC_HEAD + "'plant.mass_factor[2]' = { distribution = 'lognormal', median = 1.0, sigma = -0.1 }",
     'monte_carlo.parameters."plant.mass_factor[2]".sigma', "> 0"),
    (MC_HEAD + "'plant.mass_factr[2]' = { distribution = 'uniform', low = 0.7, high = 1.3 }",
     'monte_carlo.parameters."plant.mass_factr[2]"', "did you mean 'mass_factor'"),
    (MC_HEAD + "'experiment.step' = { distribution = 'uniform', low = 0.001, high = 0.002 }",
     'monte_carlo.parameters."experiment.step"', "make it an axis"),
    ("[monte_carlo]\nsamples = 2\nseed = 1\n[monte_carlo.parameters]\n'plant.mass_factor[2]' = 1.0\n",
     'monte_carlo.parameters."plant.mass_factor[2]"', "expected a table"),
    ("[metrics]\nsettling_limit_s = 0.0\n", "metrics.settling_limit_s", "> 0"),
    ("[metrics]\ndivergence_bound = -1.0\n", "metrics.divergence_bound", "> 0"),
    ("[metrics]\novershoot_limit_pct = -1.0\n", "metrics.overshoot_limit_pct", ">= 0"),
    ("[traces]\nkeep_worst = -1\n", "traces.keep_worst", ">= 0"),
    ("[traces]\nby = 'overshoot'\n", "traces.by", "did you mean 'overshoot_pct'"),
]


@pytest.mark.parametrize(("body", "key", "words"), ERRORS, ids=[f"{k}:{w}" for _, k, w in ERRORS])
def test_each_problem_is_one_line_naming_its_key(tmp_path, scenario, body, key, words):
    path = write_campaign(tmp_path, body)
    with pytest.raises(CampaignError) as info:
        load_campaign(path)
    exc = info.value
    assert isinstance(exc, ScenarioError)  # refused as bad input, like a scenario
    assert len(exc.problems) == 1, str(exc)
    (problem,) = exc.problems
    assert problem.key == key, str(exc)
    assert words in problem.message, str(exc)
    lines = str(exc).splitlines()
    assert lines[1].strip() == f"{path}: {key}: {problem.message}"


@pytest.mark.parametrize(("header", "key", "words"), [
    ('scenario = "../scenarios/nope.toml"', "campaign.scenario", "scenario file not found"),
    ('scenario = "../scenarios/fig6.toml"\nvariant = "+11%"', "campaign.variant", "did you mean '+10%'"),
    ('scenario = "../scenarios/fig6.toml"\nscenaro = "x"', "campaign.scenaro", "did you mean 'scenario'"),
    ('scenario = 3', "campaign.scenario", "expected a string"),
    ('name = "x"', "campaign.scenario", "missing required"),
])
def test_campaign_table_problems(tmp_path, scenario, header, key, words):
    with pytest.raises(CampaignError) as info:
        load_campaign(write_campaign(tmp_path, "", header=header))
    assert [(p.key, words in p.message) for p in info.value.problems] == [(key, True)], str(info.value)


def test_all_problems_at_once(tmp_path, scenario):
    body = "\n".join(b for b, _, _ in ERRORS[:4]) + "\n[traces]\nby = 'overshoot'\n"
    with pytest.raises(CampaignError) as info:
        load_campaign(write_campaign(tmp_path, body.replace("[traces]\nkeepworst = 1\n", "")))
    keys = [p.key for p in info.value.problems]
    assert keys == ["metric", "axes[1].value", "axes[2].parameter", "traces.by"], str(info.value)
    assert str(info.value).startswith("4 problem(s) in campaign:")


def test_missing_and_broken_files(tmp_path, scenario, neuroarm3_fmus):
    with pytest.raises(CampaignError, match="campaign file not found"):
        load_campaign(tmp_path / "none.toml")
    path = write_campaign(tmp_path, "[[axes]\n")
    with pytest.raises(CampaignError, match="invalid TOML"):
        load_campaign(path)
    # the scenario's own problems come with it, each naming the scenario file
    scenario.write_text(scenario_text(neuroarm3_fmus).replace("stop = 5.0", "stpo = 5.0"))
    with pytest.raises(CampaignError) as info:
        load_campaign(write_campaign(tmp_path, "[traces]\nby = 'iae'\n"))
    problems = info.value.problems
    assert problems[0].key == "campaign.scenario" and problems[0].file == str(path)
    assert any(p.file == str(scenario.resolve()) and p.key == "experiment.stpo" for p in problems[1:])


# --- the job of a point: against a scenario that sets the same values ---------------------------

def reference_job(tmp_path: Path, fmus: dict, name: str, **scenario_changes) -> dict:
    """`variant_job` of variant "ref" of a scenario file written with the given changes."""
    path = tmp_path / "reference" / f"{name}.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(scenario_text(fmus, **scenario_changes))
    job = variant_job(resolve_scenario(load_scenario(path)), "ref")
    job.pop("label")
    return job


def job_without_label(campaign, point) -> dict:
    job = campaign_job(campaign, point)
    assert job["label"] == point.label
    job.pop("label")
    return job


def test_job_of_parameter_points_equals_a_variant_that_sets_them(tmp_path, scenario, neuroarm3_fmus):
    campaign = load_campaign(write_campaign(tmp_path, """
[[axes]]
parameter = "controller.lambda"
values = [0.05, 0.2]
[[axes]]
parameter = "controller.nominal_mass_factor"
values = [0.9, [1.0, 1.1, 1.2]]
[monte_carlo]
samples = 3
seed = 99
method = "latin_hypercube"
[monte_carlo.parameters]
"plant.mass_factor[2]" = { distribution = "truncated_normal", mean = 1.1, std = 0.1, low = 0.9, high = 1.3 }
"plant.q0" = { distribution = "uniform", low = -0.1, high = 0.1 }
""", header='scenario = "../scenarios/fig6.toml"\nvariant = "+10%"'))
    points = run_points(campaign)
    assert len(points) == 2 * 2 * 3
    for point in points:
        v = point.values
        nominal = v["controller.nominal_mass_factor"]
        nominal = list(nominal) if isinstance(nominal, tuple) else [nominal] * 3
        q0 = v["plant.q0"]
        variant = f"""
[[variants]]
label = "ref"
"plant.mass_factor" = [1.1, {v['plant.mass_factor[2]']!r}, 1.1]
"plant.q0" = [{q0!r}, {q0!r}, {q0!r}]
"controller.lambda" = {v['controller.lambda']!r}
"controller.nominal_mass_factor" = {nominal!r}
"""
        expected = reference_job(tmp_path, neuroarm3_fmus, f"p{point.index}", extra_variant=variant)
        assert job_without_label(campaign, point) == expected, point


def test_job_of_step_and_stimulus_points_equals_a_scenario_that_sets_them(tmp_path, scenario, neuroarm3_fmus):
    campaign = load_campaign(write_campaign(tmp_path, """
[[axes]]
parameter = "experiment.step"
values = [0.0005, 0.001, 0.002, 0.005]
[[axes]]
parameter = "stimuli.plant.tau_dist[1].after"
values = [0.5]
[[axes]]
parameter = "stimuli.controller.q_ref.value"
values = [[0.5, 1.0, 1.5], 2.0]
""", header='scenario = "../scenarios/fig6.toml"\nvariant = "+10%"'))
    plus10 = '\n[[variants]]\nlabel = "ref"\n"plant.mass_factor" = [1.1, 1.1, 1.1]\n'
    # the recording interval stays 2 ms (record.every = 2 at 1 ms) where the step divides it
    record_every = {0.0005: 4, 0.001: 2, 0.002: 1, 0.005: 1}
    points = run_points(campaign)
    assert len(points) == 8
    for point in points:
        v = point.values
        step = v["experiment.step"]
        q_ref = v["stimuli.controller.q_ref.value"]
        expected = reference_job(tmp_path, neuroarm3_fmus, f"p{point.index}", step=step, every=record_every[step],
                                 disturbance_after=v["stimuli.plant.tau_dist[1].after"],
                                 q_ref=repr(list(q_ref) if isinstance(q_ref, tuple) else [q_ref] * 3),
                                 extra_variant=plus10)
        assert job_without_label(campaign, point) == expected, point


def fake_scenario(tmp_path: Path, variants: str = "") -> Path:
    """A scenario of hand-written modelDescriptions (no binaries needed): a 2-joint plant with a
    parameter of its own, viscous_friction[i], and a replacement plant P2 without it."""
    from test_scenario import controller_vars, make_fmu, plant_vars

    plant = make_fmu(tmp_path / "fmus" / "P.fmu", "P", plant_vars(2) + [(f"viscous_friction[{i}]", "parameter")
                                                                         for i in (1, 2)])
    make_fmu(tmp_path / "fmus" / "P2.fmu", "P2", plant_vars(2))
    controller = make_fmu(tmp_path / "fmus" / "C.fmu", "C", controller_vars(2))
    scenario = tmp_path / "scenarios" / "fig6.toml"
    scenario.parent.mkdir(exist_ok=True)
    scenario.write_text(f"""
[components.plant]
fmu = "{plant}"
[components.controller]
fmu = "{controller}"
[[stimuli]]
target = "controller.q_ref"
kind = "constant"
value = 1.0
[experiment]
stop = 1.0
step = 0.01
{variants}""")
    return scenario


def test_parameters_are_generic(tmp_path):
    """No parameter list is built in: a plant with a parameter of its own (viscous_friction[i])
    is varied like any other."""
    fake_scenario(tmp_path)
    campaign = load_campaign(write_campaign(tmp_path, """
[[axes]]
parameter = "plant.viscous_friction[2]"
values = [0.0, 0.5]
[monte_carlo]
samples = 2
seed = 3
[monte_carlo.parameters]
"plant.viscous_friction[1]" = { distribution = "uniform", low = 0.1, high = 0.2 }
"""))
    points = run_points(campaign)
    assert [p.values["plant.viscous_friction[2]"] for p in points] == [0.0, 0.0, 0.5, 0.5]
    for p in points:
        params = next(c for c in campaign_job(campaign, p)["components"] if c["name"] == "plant")["parameters"]
        assert params["viscous_friction[2]"] == p.values["plant.viscous_friction[2]"]
        assert 0.1 <= params["viscous_friction[1]"] == p.values["plant.viscous_friction[1]"] < 0.2
    with pytest.raises(CampaignError, match=r"axes\[1\].parameter: .*index out of range.*viscous_friction\[1..2\]"):
        load_campaign(write_campaign(tmp_path, "[[axes]]\nparameter = 'plant.viscous_friction[3]'\nvalues = [1.0]\n"))


def test_the_documented_example(tmp_path, neuroarm3_fmus):
    """docs/campaigns.md's example loads (against a copy of paper_fig6 with the session's FMUs)."""
    import re

    docs = (Path(__file__).resolve().parents[1] / "docs" / "campaigns.md").read_text(encoding="utf-8")
    example = re.search(r"## Example\n\n```toml\n(.*?)```", docs, re.DOTALL).group(1)
    assert 'scenario = "../scenarios/paper_fig6.toml"' in example
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "paper_fig6.toml").write_text(scenario_text(neuroarm3_fmus))
    path = tmp_path / "campaigns" / "lambda_mass_map.toml"
    path.parent.mkdir()
    path.write_text(example)
    campaign = load_campaign(path)
    assert campaign.name == "lambda_mass_map" and campaign.monte_carlo.method == "latin_hypercube"
    points = run_points(campaign)
    assert len(points) == 2 * 3 * 300  # as the page says
    assert points[1].values["controller.lambda"] == 0.05 and points[1].sample == 1


def test_a_replaced_fmu_of_the_base_variant_must_have_the_parameter(tmp_path):
    fake_scenario(tmp_path, variants='[[variants]]\nlabel = "own"\n[[variants]]\nlabel = "swapped"\n'
                                     'fmu.plant = "../fmus/P2.fmu"\n')
    body = ("[[axes]]\nparameter = 'plant.viscous_friction[1]'\nvalues = [0.1]\n"
            "[[axes]]\nparameter = 'plant.q0[1]'\nvalues = [0.1]\n")
    assert load_campaign(write_campaign(tmp_path, body)).base_variant == "own"
    with pytest.raises(CampaignError) as info:
        load_campaign(write_campaign(tmp_path, body, header='scenario = "../scenarios/fig6.toml"\nvariant = "swapped"'))
    assert [(p.key, p.message) for p in info.value.problems] == [
        ("axes[1].parameter", "the base variant's plant FMU P2.fmu has no parameter 'viscous_friction[1]'")]
