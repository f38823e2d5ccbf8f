"""Scenario files: parsing, all-problems validation, names checked against a modelDescription."""

from __future__ import annotations

import re
import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from robopid.cosim.stimuli import KINDS, Step
from robopid.errors import RobopidError
from robopid.scenario import ScenarioError, load_scenario, parse_scenario, resolve_scenario

ROOT = Path(__file__).resolve().parents[1]
#: The scenarios the project ships (a user's own files in scenarios/ are never treated as shipped:
#: the tutorial tells users to write theirs there). A new shipped scenario is added here.
SHIPPED_NAMES = ("mass_decrease", "neuroarm6", "noise", "paper_fig5", "paper_fig6", "swap_plants")
SHIPPED = [ROOT / "scenarios" / f"{name}.toml" for name in SHIPPED_NAMES]


# --- a hand-written FMI 2.0 CS modelDescription in a zip (no binaries: enough for the parser) -----

def _var(name, vr, causality, variability, start=None, initial=None, unit=None):
    attrs = f'name="{name}" valueReference="{vr}" causality="{causality}" variability="{variability}"'
    if initial:
        attrs += f' initial="{initial}"'
    real = "<Real" + (f' unit="{unit}"' if unit else "") + (f' start="{start}"' if start is not None else "") + "/>"
    return f"    <ScalarVariable {attrs} description=\"{name}\">{real}</ScalarVariable>\n"


def make_fmu(path: Path, model: str, variables: list[tuple]) -> Path:
    """variables: (name, causality) with causality input/output/parameter/calculatedParameter."""
    xml_vars, outputs = "", []
    for k, (name, causality) in enumerate(variables, start=1):
        if causality == "input":
            xml_vars += _var(name, k, "input", "continuous", start=0.0)
        elif causality == "output":
            xml_vars += _var(name, k, "output", "continuous")
            outputs.append(k)
        elif causality == "parameter":
            xml_vars += _var(name, k, "parameter", "fixed", start=1.0, initial="exact")
        else:
            xml_vars += _var(name, k, "calculatedParameter", "fixed", initial="calculated")
    structure = "".join(f'      <Unknown index="{i}"/>\n' for i in outputs)
    xml = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{model}" guid="{{00000000-0000-0000-0000-000000000001}}"
    variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{model}" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
{xml_vars}  </ModelVariables>
  <ModelStructure>
    <Outputs>
{structure}    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", xml)
    return path


def plant_vars(n):
    out = []
    for base, c in (("tau", "input"), ("tau_dist", "input"), ("q", "output"), ("qd", "output"),
                    ("qdd", "output"), ("mass_factor", "parameter"), ("q0", "parameter"), ("qd0", "parameter")):
        out += [(f"{base}[{i}]", c) for i in range(1, n + 1)]
    return out + [(f"ee[{i}]", "output") for i in (1, 2, 3)]


def controller_vars(n):
    out = [("lambda", "parameter")] + [(k, "calculatedParameter") for k in ("kp", "ki", "kd", "Tf")]
    for base, c in (("q", "input"), ("qd", "input"), ("q_ref", "input"), ("tau", "output"), ("u", "output"),
                    ("nominal_mass_factor", "parameter")):
        out += [(f"{base}[{i}]", c) for i in range(1, n + 1)]
    return out


@pytest.fixture()
def fmus(tmp_path):
    """tmp/fmus/NeuroArm{3,6}{Plant,Controller}.fmu and an empty tmp/scenarios directory."""
    for n in (3, 6):
        make_fmu(tmp_path / "fmus" / f"NeuroArm{n}Plant.fmu", f"NeuroArm{n}Plant", plant_vars(n))
        make_fmu(tmp_path / "fmus" / f"NeuroArm{n}Controller.fmu", f"NeuroArm{n}Controller", controller_vars(n))
    (tmp_path / "scenarios").mkdir()
    return tmp_path


BASE = """
[scenario]
name = "t"
[components.plant]
fmu = "../fmus/NeuroArm3Plant.fmu"
[components.plant.parameters]
q0 = [0.0, 0.7853981633974483, 0.0]
{plant_extra}
[components.controller]
fmu = "../fmus/NeuroArm3Controller.fmu"
[components.controller.parameters]
lambda = 0.5
[[stimuli]]
target = "controller.q_ref"
kind = "constant"
value = [1.0, 1.0, 1.0]
[experiment]
stop = 2.0
step = 0.001
{extra}
"""


def write(fmus, text, name="s.toml"):
    path = fmus / "scenarios" / name
    path.write_text(text)
    return path


def problems_of(exc_info):
    return {p.key: p.message for p in exc_info.value.problems}


# --- shipped scenarios --------------------------------------------------------------------------

def test_shipped_scenarios_exist():
    names = {p.stem for p in SHIPPED}
    assert {"paper_fig5", "paper_fig6", "mass_decrease", "noise", "neuroarm6"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenario_parses_and_resolves_against_contract_fmus(path, fmus):
    load_scenario(path)  # as shipped (FMUs may be absent)
    copy = fmus / "scenarios" / path.name
    shutil.copy(path, copy)
    scenario = load_scenario(copy)  # checked against FMUs with the docs/architecture.md variable names
    resolved = resolve_scenario(scenario)
    n = 6 if path.stem == "neuroarm6" else 3
    conns = {(c.source, c.destination) for c in resolved.connections}
    for i in range(1, n + 1):
        assert (f"plant.q[{i}]", f"controller.q[{i}]") in conns
        assert (f"plant.qd[{i}]", f"controller.qd[{i}]") in conns
        assert (f"controller.tau[{i}]", f"plant.tau[{i}]") in conns
    assert not any(t.endswith(("q_ref[1]", "tau_dist[1]")) for _, t in conns)
    assert len(resolved.connections) == 3 * n
    for label, values in resolved.parameters.items():
        assert set(values) == {"plant", "controller"}
    assert f"plant.q[{n}]" in resolved.record and f"controller.tau[{n}]" in resolved.record


def test_paper_fig5_content():
    s = load_scenario(ROOT / "scenarios" / "paper_fig5.toml")
    assert [v.label for v in s.variants] == ["nominal", "+10%", "+20%", "+30%"]
    assert s.components["controller"].parameters["lambda"] == 0.5
    assert s.components["plant"].parameters["q0[2]"] == pytest.approx(math.pi / 4, abs=1e-16)
    assert dict(s.variants[3].overrides) == {f"plant.mass_factor[{i}]": 1.3 for i in (1, 2, 3)}
    assert s.experiment.stop_s == 20.0 and s.experiment.step_size_s == 0.001
    dist = [x for x in s.stimuli if x.target == "plant.tau_dist[1]"]
    assert len(dist) == 1 and dist[0].signal == Step(time_s=10.0, before=0.0, after=1.0)
    assert s.metrics.disturbance_time == 10.0 and s.metrics.reference == (1.0, 1.0, 1.0)
    s6 = load_scenario(ROOT / "scenarios" / "paper_fig6.toml")
    assert s6.components["controller"].parameters["lambda"] == 0.1
    assert s6.metrics.disturbance_time == 2.0


def test_noise_scenario_channels_are_independent():
    s = load_scenario(ROOT / "scenarios" / "noise.toml")
    noise = [x for x in s.stimuli if x.kind == "noise"]
    assert [x.target for x in noise] == [f"controller.q[{i}]" for i in (1, 2, 3)]
    assert len({x.signal.seed for x in noise}) == 3
    assert {v.overrides["controller.lambda"] for v in s.variants} == {0.5, 0.1}


# --- problems ---------------------------------------------------------------------------------------

def test_misspelt_parameter_suggests_the_fmu_name(fmus):
    path = write(fmus, BASE.format(plant_extra="mass_factr = [1.0, 1.0, 1.0]", extra=""))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    probs = problems_of(exc)
    assert list(probs) == ["components.plant.parameters.mass_factr"]
    assert "did you mean 'mass_factor'" in probs["components.plant.parameters.mass_factr"]
    assert str(path) in str(exc.value)
    assert isinstance(exc.value, RobopidError)


def test_misspelt_keys_without_fmus_get_suggestions(tmp_path):
    text = BASE.format(plant_extra="", extra="algoritm = 'jacobi'\n[figure]\ndpi = 100\n"
                       "[[variants]]\nlabel = 'x'\n\"plnat.mass_factor\" = 1.1\ncontroler.lambda = 0.1\n")
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(text, tmp_path / "x.toml")
    probs = problems_of(exc)
    assert "did you mean 'algorithm'" in probs["experiment.algoritm"]
    assert "did you mean 'figures'" in probs["figure"]
    assert "unknown component 'plnat' in 'plnat.mass_factor'; did you mean 'plant'" in probs[
        "variants[1].plnat.mass_factor"]
    assert "did you mean 'controller'" in probs["variants[1].controler"]
    assert len(probs) == 4


def test_all_problems_reported_at_once(fmus):
    text = """
[scenario]
nme = "x"
[components.plant]
fmu = "../fmus/NeuroArm3Plant.fmu"
step_multiple = 0
[components.plant.parameters]
q0 = [0.0, 0.0, 0.0, 0.0]
[components.controller]
fmu = "../fmus/NeuroArm3Controller.fmu"
[[connections]]
from = "plnt.q[1]"
to = "controller.q[1]"
[[stimuli]]
target = "controller.q_ref[1]"
kind = "stepp"
[[stimuli]]
target = "plant.tau_dist[1]"
kind = "step"
time = 1.0
[experiment]
stop = 1.0
step = 0.3
algorithm = "gauss_seidel"
[record]
every = 0
[[variants]]
"plant.mass_factor" = 1.1
"""
    with pytest.raises(ScenarioError) as exc:
        load_scenario(write(fmus, text))
    probs = problems_of(exc)
    expected = {
        "scenario.nme": "did you mean 'name'",
        "components.plant.step_multiple": "must be >= 1",
        "connections[1].from": "unknown component 'plnt'",
        "stimuli[1].kind": "did you mean 'step'",
        "stimuli[2].after": "missing required field",
        "experiment.step": "does not divide",
        "experiment.algorithm": "did you mean 'gauss-seidel'",
        "record.every": "must be >= 1",
        "variants[1].label": "missing required",
        # and the FMU-variable problems in the same pass (issue #13): q0 has 3 entries in this FMU
        "components.plant.parameters.q0": "q0[4]: index out of range, NeuroArm3Plant.fmu has q0[1..3]",
    }
    for key, text_part in expected.items():
        assert key in probs, f"{key} not reported; got {sorted(probs)}"
        assert text_part in probs[key], (key, probs[key])
    assert len(exc.value.problems) == len(expected)
    # each problem is one line of the message, naming the file and the key path
    message = str(exc.value)
    assert f"{len(expected)} problem(s)" in message
    for key in expected:
        assert f"s.toml: {key}:" in message


def test_fmu_checks_run_when_the_rest_is_valid(fmus):
    extra = """
[[stimuli]]
target = "plant.tau_dst[1]"
kind = "step"
time = 1.0
after = 1.0
[[variants]]
label = "a"
"plant.mass_factor" = [1.1, 1.1, 1.1]
[[variants]]
label = "b"
"plant.masfactor" = [1.2, 1.2, 1.2]
[[variants]]
label = "c"
"controller.lambda" = "fast"
"""
    path = write(fmus, BASE.format(plant_extra="q0 = [0.0, 0.0, 0.0, 0.0]", extra=extra).replace(
        "q0 = [0.0, 0.7853981633974483, 0.0]\n", ""))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    probs = problems_of(exc)
    assert "index out of range" in probs["components.plant.parameters.q0"]
    assert "q0[1..3]" in probs["components.plant.parameters.q0"]
    assert "did you mean 'tau_dist'" in probs["stimuli[2].target"]
    assert "did you mean 'mass_factor'" in probs["variants[2].plant.masfactor"]
    assert "lambda is Real, got string 'fast'" in probs["variants[3].controller.lambda"]
    assert len(probs) == 4


def test_wrong_types(tmp_path):
    text = """
[scenario]
name = 3
connect_by_name = "yes"
[components.plant]
fmu = 12
[components.plant.parameters]
q0 = [0.0, "a"]
[components.controller]
fmu = "c.fmu"
step_multiple = 1.5
[experiment]
start = "0"
stop = 1.0
step = 0.1
[record]
variables = "everything"
[metrics]
joints = [0, 1]
reference = "one"
disturbance_time = true
[figures]
responses = 1
"""
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(text, tmp_path / "types.toml")
    probs = problems_of(exc)
    assert probs["scenario.name"] == "expected a string, got integer 3"
    assert probs["scenario.connect_by_name"] == "expected a boolean, got string 'yes'"
    assert probs["components.plant.fmu"] == "expected a string, got integer 12"
    assert "expected a number or boolean, got string 'a'" in probs["components.plant.parameters.q0[2]"]
    assert probs["components.controller.step_multiple"] == "expected a integer, got float 1.5" or \
        "integer" in probs["components.controller.step_multiple"]
    assert "expected a number" in probs["experiment.start"]
    assert "all outputs" in probs["record.variables"]
    assert "joint indices" in probs["metrics.joints"]
    assert "number" in probs["metrics.reference"]
    assert "expected a number, got boolean" in probs["metrics.disturbance_time"]
    assert "expected a boolean, got integer" in probs["figures.responses"]


def test_parameter_of_wrong_causality_and_connection_conflicts(fmus):
    extra = """
[[connections]]
from = "plant.q[1]"
to = "controller.q[1]"
[[connections]]
from = "plant.qd[1]"
to = "controller.q[1]"
[[connections]]
from = "controller.q_ref[1]"
to = "plant.tau[2]"
[[stimuli]]
target = "plant.tau[1]"
kind = "sine"
amplitude = 1.0
frequency_hz = 2.0
"""
    path = write(fmus, BASE.format(plant_extra="tau = [0.0, 0.0, 0.0]", extra=extra))
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    probs = problems_of(exc)
    assert "set it under start" in probs["components.plant.parameters.tau"]
    assert "already driven by plant.q[1]" in probs["connections[2].to"]
    assert "expected output" in probs["connections[3].from"]


def test_explicit_connections_gain_and_noise(fmus):
    extra = """
[[connections]]
from = "plant.q"
to = "controller.q"
gain = -1.0
offset = 0.5
[[stimuli]]
target = "controller.q"
kind = "noise"
std = 0.001
cutoff_hz = 50.0
seed = 7
[[stimuli]]
target = "plant.tau_dist"
kind = "table"
times = [0.0, 1.0]
values = [0.0, 2.0]
interpolation = "previous"
"""
    s = load_scenario(write(fmus, BASE.format(plant_extra="", extra=extra)))
    r = resolve_scenario(s)
    q = [c for c in r.connections if c.destination.startswith("controller.q[")]
    assert [(c.source, c.destination, c.gain, c.offset) for c in q] == [
        (f"plant.q[{i}]", f"controller.q[{i}]", -1.0, 0.5) for i in (1, 2, 3)]
    assert all(c.gain is None for c in r.connections if c not in q)
    noise = [x for x in r.stimuli if x.kind == "noise"]
    assert [x.signal.seed for x in noise] == [7, 8, 9]
    tables = [x for x in r.stimuli if x.kind == "table"]
    assert [x.target for x in tables] == [f"plant.tau_dist[{i}]" for i in (1, 2, 3)]
    assert r.parameters["nominal"]["plant"]["q0[2]"] == pytest.approx(math.pi / 4)


def test_noise_without_connection_is_a_problem(fmus):
    extra = """
[[stimuli]]
target = "plant.tau_dist[1]"
kind = "noise"
std = 0.1
"""
    with pytest.raises(ScenarioError, match=r"noise on plant\.tau_dist\[1\]: the input has no connection"):
        load_scenario(write(fmus, BASE.format(plant_extra="", extra=extra)))


def test_sweep_and_dotted_variant_keys(fmus):
    extra = """
[sweep]
parameter = "plant.mass_factor"
values = [1.0, [1.1, 1.2, 1.3]]
labels = ["nominal", "mixed"]
"""
    s = load_scenario(write(fmus, BASE.format(plant_extra="", extra=extra)))
    r = resolve_scenario(s)
    assert r.parameters["nominal"]["plant"]["mass_factor[3]"] == 1.0  # scalar broadcast over the array
    assert r.parameters["mixed"]["plant"]["mass_factor[3]"] == 1.3
    dotted = """
[[variants]]
label = "fast"
controller.lambda = 0.1
"""
    s2 = load_scenario(write(fmus, BASE.format(plant_extra="", extra=dotted), "d.toml"))
    assert dict(s2.variants[0].overrides) == {"controller.lambda": 0.1}
    assert resolve_scenario(s2).parameters["fast"]["controller"]["lambda"] == 0.1


def test_duplicate_labels_missing_fmu_and_bad_toml(fmus, tmp_path):
    extra = '[[variants]]\nlabel = "a"\n[[variants]]\nlabel = "a"\n'
    with pytest.raises(ScenarioError, match=r"variants\[2\]\.label: duplicate label 'a'"):
        load_scenario(write(fmus, BASE.format(plant_extra="", extra=extra)))
    s = parse_scenario(BASE.format(plant_extra="", extra=""), tmp_path / "a" / "b" / "x.toml")
    with pytest.raises(ScenarioError, match="FMU file not found.*build_fmus.py"):
        resolve_scenario(s)
    with pytest.raises(ScenarioError, match="invalid TOML"):
        parse_scenario("[scenario\nname=1", tmp_path / "bad.toml")
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(tmp_path / "missing.toml")


# --- running scenarios: two tiny pythonfmu FMUs (the `toy_fmus` fixture, tests/conftest.py) and an
# independent recursion ----------------------------------------------------------------------------

TOY = """
[scenario]
name = "toy"
description = "double integrator under PD"
[components.plant]
fmu = "{fmus}/ToyPlant.fmu"
[components.plant.parameters]
q0 = [0.25]
[components.controller]
fmu = "{fmus}/ToyController.fmu"
[components.controller.parameters]
lambda = 0.5
[[stimuli]]
target = "controller.q_ref"
kind = "constant"
value = [1.0]
[[stimuli]]
target = "plant.tau_dist[1]"
kind = "step"
time = 4.0
after = 0.5
[experiment]
stop = 8.0
step = 0.01
[record]
every = 2
{variants}
[metrics]
disturbance_time = 4.0
"""

VARIANTS = "".join(f'[[variants]]\nlabel = "{lab}"\n"plant.mass_factor" = {m}\n'
                   for lab, m in (("nominal", 1.0), ("heavy", 2.0)))


def _reference(mass, lam=0.5, q0=0.25, r=1.0, h=0.01, stop=8.0, t_d=4.0, d=0.5):
    """Gauss-Seidel semantics written out: tau_k = PD(q_k, qd_k), then the exact ZOH step."""
    n = round(stop / h)
    q, qd = q0, 0.0
    qs, taus = [], []
    for k in range(n + 1):
        tau = (r - q) / lam**2 - 2.0 * qd / lam
        qs.append(q)
        taus.append(tau)
        a = (tau + (d if k * h >= t_d - 1e-12 else 0.0)) / mass
        q, qd = q + qd * h + 0.5 * a * h * h, qd + a * h
    return np.asarray(qs), np.asarray(taus)



@pytest.mark.fmu
def test_run_scenario_matches_independent_recursion(toy_fmus, tmp_path):
    from robopid.metrics import read_results_csv, step_metrics
    from robopid.runs import run_scenario

    path = tmp_path / "toy.toml"
    path.write_text(TOY.format(fmus=toy_fmus, variants=VARIANTS))
    report = run_scenario(path, tmp_path / "out", progress=False)
    assert report.exit_code == 0 and not report.failures
    assert report.completed == ("nominal", "heavy")
    cols = read_results_csv(tmp_path / "out" / "results.csv")
    assert list(cols)[:2] == ["variant", "time"]
    assert {"plant.q[1]", "plant.qd[1]", "controller.tau[1]"} <= set(cols)
    for label, mass in (("nominal", 1.0), ("heavy", 2.0)):
        rows = cols["variant"] == label
        t = cols["time"][rows]
        np.testing.assert_allclose(t, 0.02 * np.arange(401), atol=1e-12)
        q_ref, tau_ref = _reference(mass)
        np.testing.assert_allclose(cols["plant.q[1]"][rows], q_ref[::2], atol=1e-12)
        np.testing.assert_allclose(cols["controller.tau[1]"][rows], tau_ref[::2], atol=1e-12)
        expected = step_metrics(t, q_ref[::2], reference=1.0, disturbance_time=4.0, tau=tau_ref[::2])
        got = next(m for m in report.metrics if m.variant == label).metrics
        for name in ("overshoot_pct", "settling_time_s", "iae", "disturbance_peak", "peak_torque"):
            assert getattr(got, name) == pytest.approx(getattr(expected, name), rel=1e-9, abs=1e-12)
    assert [p.name for p in report.figures] == ["responses.png", "torques.png"]
    assert all(p.stat().st_size > 5000 for p in report.figures)
    summary = report.summary_md.read_text()
    assert "| nominal | q1 |" in summary and "| heavy | q1 |" in summary
    # controller tuning from robopid.control for lambda = 0.5: the paper's kp = 4, ki = 2, kd = 3, Tf = 0.125
    assert "| 0.5 | 4 | 2 | 3 | 0.125 |" in summary
    assert "Mn" in summary and "FAILED" not in summary


@pytest.mark.fmu
def test_failing_variant_does_not_lose_the_others(toy_fmus, tmp_path, capsys):
    from robopid.metrics import read_results_csv
    from robopid.cli.run import run_command

    variants = "".join(f'[[variants]]\nlabel = "{lab}"\n"plant.mass_factor" = {m}\n'
                       for lab, m in (("a", 1.0), ("broken", 0.0), ("crash", -1.0), ("c", 2.0)))
    path = tmp_path / "toy.toml"
    path.write_text(TOY.format(fmus=toy_fmus, variants=variants))
    code = run_command([str(path), "--out", str(tmp_path / "out"), "--no-progress"])
    assert code == 1
    err = capsys.readouterr().err
    assert "variant 'broken' failed" in err and "CosimError" in err
    assert "variant 'crash' failed: ProcessDied" in err and "exited with code 3" in err
    cols = read_results_csv(tmp_path / "out" / "results.csv")
    assert list(dict.fromkeys(cols["variant"])) == ["a", "c"]
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "`broken`" in summary and "`crash`" in summary and summary.count("**FAILED**") == 2
    assert "## Failures" in summary


@pytest.mark.fmu
def test_resume_keeps_completed_variants(toy_fmus, tmp_path, monkeypatch):
    import robopid.cosim.master as master
    from robopid.runs import run_scenario

    path = tmp_path / "toy.toml"
    path.write_text(TOY.format(fmus=toy_fmus, variants=VARIANTS))
    first = run_scenario(path, tmp_path / "out", progress=False, isolate=False)
    before = (tmp_path / "out" / "results.csv").read_text()

    def no_run(*args, **kwargs):
        raise AssertionError("resume re-ran a completed variant")

    monkeypatch.setattr(master, "simulate", no_run)
    again = run_scenario(path, tmp_path / "out", progress=False, resume=True, isolate=False)
    assert again.exit_code == 0 and again.completed == first.completed
    assert (tmp_path / "out" / "results.csv").read_text() == before
    assert again.metrics == first.metrics
    path.write_text(path.read_text().replace("stop = 8.0", "stop = 6.0"))
    with pytest.raises(ScenarioError, match="cannot resume"):
        run_scenario(path, tmp_path / "out", progress=False, resume=True, isolate=False)


@pytest.mark.fmu
def test_paper_fig5_nominal_with_built_fmus_follows_the_closed_loop(tmp_path, neuroarm3_fmus):
    """Shipped scenario + the project's FMUs: nominal q_i(t) vs q0 + (r - q0) L^-1[(λs/4+1)/(s(λs+1)^4)]."""
    from robopid.metrics import read_results_csv
    from robopid.runs import run_scenario

    text = (ROOT / "scenarios" / "paper_fig5.toml").read_text()
    text = text.replace('"../fmus/', f'"{neuroarm3_fmus["dir"].as_posix()}/')
    text = text.split("[[variants]]")[0] + '[[variants]]\nlabel = "nominal"\n'  # nominal only
    text = text.replace("stop = 20.0", "stop = 6.0").replace("time = 10.0", "time = 5.0")
    text += "[metrics]\ndisturbance_time = 5.0\n[figures]\nresponses = false\ntorques = false\n"
    (tmp_path / "scenarios").mkdir()
    path = tmp_path / "scenarios" / "fig5_short.toml"
    path.write_text(text)
    report = run_scenario(path, tmp_path / "out", progress=False)
    assert report.exit_code == 0, report.failures
    cols = read_results_csv(tmp_path / "out" / "results.csv")
    t = cols["time"]
    x = t / 0.5
    y = 1 - np.exp(-x) * (1 + x + x**2 / 2 + x**3 / 6) + x**3 * np.exp(-x) / 24
    window = t < 5.0
    for j, q0 in ((1, 0.0), (2, math.pi / 4), (3, 0.0)):
        err = cols[f"plant.q[{j}]"][window] - (q0 + (1.0 - q0) * y[window])
        assert np.max(np.abs(err)) < 1e-2 * (1.0 - q0) + 2e-3, (j, np.max(np.abs(err)))
    assert "| nominal | q1 |" in report.summary_md.read_text()


def test_docs_describe_every_key():
    """docs/scenario-format.md has a section per table and a row per key and stimulus field."""
    from robopid.scenario import KEYS, STIMULUS_FIELDS

    doc = (ROOT / "docs" / "scenario-format.md").read_text()
    for section, keys in KEYS.items():
        head = "[[" + section + "]]" if section in ("connections", "stimuli", "variants") else "[" + section + "]"
        assert f"## `{head}`" in doc or f"### `{head}`" in doc, head
        for key in keys:
            assert f"| `{key}` |" in doc, f"{section}.{key} undocumented"
    for kind, (required, optional) in STIMULUS_FIELDS.items():
        row = next((line for line in doc.splitlines() if line.startswith(f"| `{kind}` |")), None)
        assert row is not None, kind
        for f in (*required, *optional):
            assert f"`{f}`" in row, f"stimulus field {kind}.{f} undocumented"



def test_scenario_stimulus_fields_are_the_master_signals_fields():
    """A [[stimuli]] table is a cosim signal's plain form: same kinds, same field names."""
    from robopid.scenario import STIMULUS_FIELDS

    assert set(STIMULUS_FIELDS) == set(KINDS)
    for kind, (required, optional) in STIMULUS_FIELDS.items():
        assert {*required, *optional} == set(KINDS[kind].plain_fields), kind

def test_missing_fmu_hint_gives_the_command_that_builds_it(tmp_path):
    """Issue #12: the hint names the build command of that FMU: the built-ins' plain command, a
    robot FMU's --robot/--name (and --engines for an engine plant), with its --out folder."""
    from robopid.fmus.build.builder import build_command

    assert build_command("fmus/NeuroArm3Plant.fmu") == "python build_fmus.py"
    assert build_command("fmus/NeuroArm3PinocchioPlant.fmu") == "python build_fmus.py"
    assert build_command(tmp_path / "NeuroArm6Controller.fmu") == f"python build_fmus.py --out {tmp_path}"
    assert build_command("fmus/ScaraPlant.fmu") == "python build_fmus.py --robot YOUR_ROBOT.urdf --name Scara"
    assert build_command("out/Ur5MujocoPlant.fmu") == (
        "python build_fmus.py --robot YOUR_ROBOT.urdf --name Ur5 --engines mujoco --out out")
    text = BASE.format(plant_extra="", extra="").replace("NeuroArm3Plant.fmu", "ScaraPlant.fmu")
    s = parse_scenario(text, tmp_path / "x.toml")
    with pytest.raises(ScenarioError, match=r"ScaraPlant\.fmu \(build it with `python build_fmus.py --robot "
                                            r"YOUR_ROBOT\.urdf --name Scara --out "):
        resolve_scenario(s)


def test_a_missing_stop_is_one_problem_not_a_made_up_one(fmus):
    """Issue #13: a missing ``stop`` used to bring a second, made-up problem about a placeholder
    stop of 1.0 s (the disturbance time checked against it); typos in FMU variable names come in
    the same pass as the file's own problems."""
    text = BASE.format(plant_extra="", extra="")
    text = re.sub(r"(?m)^stop = .*$", "", text, count=1)
    text = text.replace('"plant.mass_factor"', '"plant.mass_factr"') if '"plant.mass_factor"' in text else text
    text += '\n[metrics]\ndisturbance_time = 2.0\n[[variants]]\nlabel = "typo"\n"plant.mass_factr" = 1.1\n'
    with pytest.raises(ScenarioError) as exc:
        load_scenario(write(fmus, text))
    probs = problems_of(exc)
    assert probs["experiment.stop"].startswith("missing required")
    assert "metrics.disturbance_time" not in probs  # not checked against a placeholder
    assert any(key.startswith("variants[") and "mass_factr" in key + message and "mass_factor" in message
               for key, message in probs.items()), probs


def test_sweep_labels_are_short(fmus):
    """Issue #13: a sweep's default labels drop the component and print values plainly."""
    extra = '[sweep]\nparameter = "controller.lambda"\nvalues = [0.5, 0.1, 2]\n'
    s = load_scenario(write(fmus, BASE.format(plant_extra="", extra=extra)))
    assert [v.label for v in s.variants] == ["lambda = 0.5", "lambda = 0.1", "lambda = 2"]
    extra = '[sweep]\nparameter = "plant.mass_factor"\nvalues = [1.0, [1.1, 1.2, 1.3]]\n'
    s = load_scenario(write(fmus, BASE.format(plant_extra="", extra=extra)))
    assert [v.label for v in s.variants] == ["mass_factor = 1", "mass_factor = [1.1, 1.2, 1.3]"]


def test_the_shipped_list_is_complete():
    """Every shipped scenario exists and is in git (a file only on this machine is a user's)."""
    import subprocess

    tracked = subprocess.run(["git", "ls-files", "scenarios/*.toml"], capture_output=True, text=True, cwd=ROOT)
    assert all(path.is_file() for path in SHIPPED)
    if tracked.returncode == 0 and tracked.stdout.strip():
        assert sorted(Path(line).stem for line in tracked.stdout.split()) == sorted(SHIPPED_NAMES)


# --- one validator: the scenario resolver and the master decide alike what may be set ---------------

_SETTABLE_CASES = [  # (variable XML attributes, value, settable before initialization by FMI 2.0 section 4.2.4)
    ('name="x" valueReference="1" causality="local" variability="continuous" initial="exact"', 0.5, True),
    ('name="y" valueReference="2" causality="output" variability="continuous" initial="exact"', 0.5, True),
    ('name="g" valueReference="3" causality="calculatedParameter" variability="fixed" initial="approx"', 2.0, True),
    ('name="kp" valueReference="4" causality="calculatedParameter" variability="fixed" initial="calculated"', 1.0,
     False),
    ('name="z" valueReference="5" causality="output" variability="continuous"', 1.0, False),  # initial calculated
    ('name="c" valueReference="6" causality="local" variability="constant"', 1.0, False),
]


def _initial_fmu(path: Path) -> Path:
    """A modelDescription whose variables exercise ``initial``, ``max`` and a constant (no binary)."""
    xml_vars = ""
    for attrs, _, _ in _SETTABLE_CASES:  # FMI 2.0: a start value with initial exact/approx and on constants only
        start = ' start="0.0"' if any(w in attrs for w in ('"exact"', '"approx"', '"constant"')) else ""
        xml_vars += f'    <ScalarVariable {attrs}><Real{start}/></ScalarVariable>\n'
    xml_vars += ('    <ScalarVariable name="p" valueReference="7" causality="parameter" variability="fixed" '
                 'initial="exact"><Real start="0.5" min="0" max="1"/></ScalarVariable>\n')
    xml = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Init" guid="{{00000000-0000-0000-0000-000000000002}}"
    variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Init" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
{xml_vars}  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2"/>
      <Unknown index="5"/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", xml)
    return path


def _master_problems(fmu: Path, parameters: dict, start_values: dict) -> list[str]:
    """The master's own check of one component (its FmuDescription from the same modelDescription)."""
    from fmpy import read_model_description

    from robopid.cosim import Component, System
    from robopid.cosim.fmu import FmuDescription, variables_of
    from robopid.cosim.master import _check_system

    desc = FmuDescription(fmu, "Init", "guid", "Init", None, variables_of(read_model_description(str(fmu))), {},
                          fmu.parent)
    return _check_system(System([Component("m", fmu, parameters, start_values)]), {"m": desc}, [])


@pytest.mark.parametrize("attrs, value, settable", _SETTABLE_CASES, ids=[c[0].split('"')[1] for c in _SETTABLE_CASES])
def test_scenario_and_master_agree_on_start_values(tmp_path, attrs, value, settable):
    """FMI 2.0 lets a variable with initial exact/approx (any causality but independent) take a
    start value before initialization; the scenario used to refuse what the master accepted
    (a local or output with initial exact)."""
    fmu = _initial_fmu(tmp_path / "fmus" / "Init.fmu")
    name = attrs.split('"')[1]
    path = tmp_path / "s.toml"
    path.write_text(f'[components.m]\nfmu = "fmus/Init.fmu"\n[components.m.start]\n{name} = {value}\n'
                    '[experiment]\nstop = 1.0\nstep = 0.1\n')
    master = _master_problems(fmu, {}, {name: value})
    if settable:
        resolved = resolve_scenario(load_scenario(path))
        assert resolved.parameters["nominal"]["m"][name] == value
        assert master == []
    else:
        with pytest.raises(ScenarioError) as info:
            load_scenario(path)
        assert f"{name} cannot be set" in problems_of(info)[f"components.m.start.{name}"]
        assert len(master) == 1 and f"start value '{name}': cannot be set" in master[0]


@pytest.mark.parametrize("value, expected", [
    (1.5, "1.5 is above the declared max = 1"), (-0.1, "-0.1 is below the declared min = 0"),
    ("fast", "is Real, got string 'fast'"), (True, "is Real, got boolean True"),
])
def test_scenario_and_master_refuse_the_same_parameter_values(tmp_path, value, expected):
    """Type and declared range [min, max] of a parameter, checked by the one validator for both."""
    fmu = _initial_fmu(tmp_path / "fmus" / "Init.fmu")
    toml_value = {True: "true"}.get(value, f'"{value}"' if isinstance(value, str) else value)
    path = tmp_path / "s.toml"
    path.write_text(f'[components.m]\nfmu = "fmus/Init.fmu"\n[components.m.parameters]\np = {toml_value}\n'
                    '[experiment]\nstop = 1.0\nstep = 0.1\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert problems_of(info) == {"components.m.parameters.p": f"p {expected}"}
    master = _master_problems(fmu, {"p": value}, {})
    assert master == [f"component 'm' parameter 'p': {expected}"]
    assert _master_problems(fmu, {"p": 1.0}, {}) == [] and _master_problems(fmu, {"p": 0}, {}) == []
