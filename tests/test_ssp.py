"""SSP export/import (robopid.interop.ssp): schema validity, fmpy's own SSP loop, round trip, errors.

Every run that instantiates FMUs happens in a subprocess of its own (pythonfmu 0.7: one
instantiation of a given FMU per process is safe), see ``_child``.  The references are
independent of the code under test: fmpy's ``simulate_ssp`` (its own loop over the archive) and
our master run on the *scenario file* (not the archive).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from child import clean_env, run_process, run_python

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_FIG6 = ROOT / "scenarios" / "paper_fig6.toml"
#: paper_fig6 pointing at the session's NeuroArm-3 FMUs (set by the fixture below; the shipped
#: file points at ../fmus/, the repository's build output, which the tests never write)
FIG6: Path = SHIPPED_FIG6
FMU_DIR: Path = ROOT / "fmus"

pytestmark = pytest.mark.fmu


@pytest.fixture(scope="module", autouse=True)
def _session_fmus(neuroarm3_fmus, tmp_path_factory):
    global FIG6, FMU_DIR
    FMU_DIR = neuroarm3_fmus["dir"]
    FIG6 = tmp_path_factory.mktemp("fig6") / "paper_fig6.toml"
    FIG6.write_text(SHIPPED_FIG6.read_text().replace('"../fmus/', f'"{FMU_DIR.as_posix()}/'))
    yield
    FIG6, FMU_DIR = SHIPPED_FIG6, ROOT / "fmus"

_CHILD = textwrap.dedent(
    """
    import os, sys
    import numpy as np
    case, src, out = sys.argv[1], sys.argv[2], sys.argv[3]
    if case == "fmpy":                      # fmpy's own SSP loop, given the archive's parameter set
        from fmpy.ssp.ssd import read_ssv
        from fmpy.ssp.simulation import simulate_ssp
        from robopid.interop.ssp import PARAMETER_SET_FILE, read_ssp
        pset = read_ssv(src, resource=PARAMETER_SET_FILE)
        exp = read_ssp(src).experiment
        r = simulate_ssp(src, start_time=exp.start_s, stop_time=exp.stop_s, step_size=exp.step_size_s,
                         parameter_set=pset)
        np.save(out, r)
    elif case in ("fmpy_semantics", "ssp_master"):   # our master on the archive
        from robopid.cosim import simulate
        from robopid.interop.ssp import read_ssp, simulate_fmpy_semantics
        s = read_ssp(src)
        if case == "fmpy_semantics":
            inputs = [c.destination for c in s.system.connections]
            r = simulate_fmpy_semantics(s.system, s.experiment, record=list(s.record) + inputs)
        else:
            r = simulate(s.system, s.experiment, record=s.record)
        np.save(out, r.to_structured())
    elif case == "container":                # fmpy's FMU container, simulated by fmpy
        from fmpy import read_model_description, simulate_fmu
        md = read_model_description(src)
        outs = [v.name for v in md.modelVariables if v.causality == "output"]
        r = simulate_fmu(src, start_time=0.0, stop_time=float(sys.argv[4]), step_size=1e-3,
                         output_interval=1e-3, output=outs)
        np.save(out, r)
    elif case == "scenario_master":          # our master on the scenario file (variant argv[4])
        from robopid.cosim import simulate
        from robopid.scenario import load_scenario, resolve_scenario
        from robopid.runs import build_system
        resolved = resolve_scenario(load_scenario(src))
        system, experiment = build_system(resolved, sys.argv[4])
        r = simulate(system, experiment, record=list(resolved.record))
        np.save(out, r.to_structured())
    sys.stdout.flush()   # and a normal exit: the status shim leaves nothing for exit time
    """
)


def _child(case: str, src, out: Path, *extra: str) -> np.ndarray:
    proc = run_python(_CHILD, case, src, out, *extra, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, f"{case} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return np.load(out)


def _cli(*args: str, env=None) -> subprocess.CompletedProcess:
    return run_process([sys.executable, "-m", "robopid.cli", *args], env=env, timeout=300, cwd=ROOT)


@pytest.fixture(scope="module")
def fig6_ssp(tmp_path_factory) -> Path:
    """paper_fig6 (lambda = 0.1 s, disturbance at 2 s), variant +10 %, exported by the CLI."""
    out = tmp_path_factory.mktemp("ssp") / "fig6.ssp"
    proc = _cli("export-ssp", str(FIG6), str(out), "--variant", "+10%")
    assert proc.returncode == 0, proc.stderr
    assert out.is_file()
    return out


def _jacobi_scenario(tmp_path: Path) -> Path:
    """paper_fig6 with algorithm = "jacobi" (what fmpy's loop does from step 1 on)."""
    text = FIG6.read_text().replace('algorithm = "gauss-seidel"', 'algorithm = "jacobi"')
    text = text.replace('"../fmus/', f'"{FMU_DIR.as_posix()}/')
    assert 'algorithm = "jacobi"' in text
    path = tmp_path / "fig6_jacobi.toml"
    path.write_text(text)
    return path


# ----------------------------------------------------------------------------- structure


def test_archive_passes_fmpy_ssd_schema_validation_and_holds_the_fmus(fig6_ssp):
    from fmpy.ssp.ssd import read_ssd, validate_tree
    from lxml import etree

    with zipfile.ZipFile(fig6_ssp) as z:
        names = set(z.namelist())
        root = etree.fromstring(z.read("SystemStructure.ssd"))
    assert {"SystemStructure.ssd", "resources/plant.fmu", "resources/controller.fmu",
            "resources/RobopidStimuli.fmu"} <= names
    validate_tree(root, "SystemStructureDescription.xsd")  # raises on any schema error
    ssd = read_ssd(str(fig6_ssp), validate=True)
    comps = {c.name: c for c in ssd.system.elements}
    assert set(comps) == {"plant", "controller", "stimuli"}
    plant = {c.name: c.kind for c in comps["plant"].connectors}
    assert plant["tau[1]"] == "input" and plant["q[2]"] == "output" and plant["mass_factor[1]"] == "parameter"
    # component-level bindings, names without the prefix (libcosim applies these), one named set each
    assert not ssd.system.parameterBindings
    own = {name: {p.name: float(p.value) for p in comps[name].parameterBindings[0].parameterValues[0].parameters}
           for name in ("plant", "controller")}
    assert {comps[n].parameterBindings[0].parameterValues[0].name for n in own} == {"+10%"}
    assert own["plant"]["mass_factor[2]"] == 1.1 and own["controller"]["lambda"] == 0.1
    assert own["controller"]["q_ref[3]"] == 1.0  # constant stimulus -> start-value binding
    # the same values for the whole system, names component.variable, in the archive's .ssv (for fmpy)
    from fmpy.ssp.ssd import read_ssv

    from robopid.interop.ssp import PARAMETER_SET_FILE

    whole = read_ssv(str(fig6_ssp), resource=PARAMETER_SET_FILE, validate=True)
    assert whole.name == "+10%"
    assert {p.name: float(p.value) for p in whole.parameters} == {
        f"{comp}.{name}": value for comp, values in own.items() for name, value in values.items()}
    assert "q_ref[3]" not in {c.name for c in comps["controller"].connectors}  # fmpy would overwrite it
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}
    units = {u.get("name"): dict(u.find("ssc:BaseUnit", ns).attrib) for u in root.findall("ssd:Units/ssc:Unit", ns)}
    assert units["N.m"] == {"kg": "1", "m": "2", "s": "-2"} and units["rad/s"] == {"rad": "1", "s": "-1"}
    exp = root.find("ssd:DefaultExperiment", ns)
    assert float(exp.get("startTime")) == 0.0 and float(exp.get("stopTime")) == 5.0

    # the schema check is live: a connector without its required kind is rejected
    bad = etree.fromstring(etree.tostring(root))
    bad.find(".//ssd:Connector", ns).attrib.pop("kind")
    with pytest.raises(Exception, match="kind"):
        validate_tree(bad, "SystemStructureDescription.xsd")


def test_linear_transformation_round_trip(tmp_path):
    from robopid.interop.ssp import export_ssp, read_ssp

    text = FIG6.read_text().replace('"../fmus/', f'"{FMU_DIR.as_posix()}/')
    text = text.replace("[scenario]\n", "[scenario]\nconnect_by_name = false\n", 1)
    conns = "".join(
        f'[[connections]]\nfrom = "plant.{v}[{i}]"\nto = "controller.{v}[{i}]"\n' + (
            'gain = 2.0\noffset = -0.25\n' if (v, i) == ("q", 1) else "")
        for v in ("q", "qd") for i in (1, 2, 3))
    conns += '[[connections]]\nfrom = "controller.tau"\nto = "plant.tau"\n'
    path = tmp_path / "gain.toml"
    path.write_text(text.replace("[[stimuli]]", conns + "\n[[stimuli]]", 1))
    out = export_ssp(path, tmp_path / "gain.ssp", variant="nominal")
    ssp = read_ssp(out)
    by_dest = {c.destination: c for c in ssp.system.connections}
    assert by_dest["controller.q[1]"].gain == 2.0 and by_dest["controller.q[1]"].offset == -0.25
    assert by_dest["controller.q[2]"].gain is None and by_dest["controller.q[2]"].offset == 0.0
    assert by_dest["plant.tau_dist[1]"].source == "stimuli.plant_tau_dist_1"
    assert ssp.experiment.step_size_s == 1e-3 and ssp.experiment.stop_s == 5.0
    plant = next(c for c in ssp.system.components if c.name == "plant")
    assert plant.parameters["mass_factor[1]"] == 1.0
    with zipfile.ZipFile(out) as z:
        ssd = z.read("SystemStructure.ssd").decode()
    assert '<ssc:LinearTransformation factor="2.0" offset="-0.25"/>' in ssd


# ----------------------------------------------------------------------------- against fmpy


def test_fmpy_simulate_ssp_reproduces_our_master_with_its_loop_semantics(fig6_ssp, tmp_path):
    """fmpy's loop (zero connectors at step 0, no init propagation, Jacobi after) == ours to 1e-9.

    fmpy's row labelled t_k holds the values after step k, i.e. our row k + 1.
    """
    ref = _child("fmpy", fig6_ssp, tmp_path / "fmpy.npy")
    ours = _child("fmpy_semantics", fig6_ssp, tmp_path / "ours.npy")
    n = len(ours) - 1                      # our rows k = 0..N
    assert len(ref) >= n                   # fmpy accumulates time: N or N + 1 rows
    ref = ref[:n]
    np.testing.assert_allclose(ref["time"], ours["time"][:n], rtol=0, atol=1e-9)
    cols = [c for c in ref.dtype.names if c != "time" and c in ours.dtype.names and "." in c]
    assert {"plant.q[1]", "plant.qd[3]", "controller.tau[2]", "plant.tau[1]"} <= set(cols)
    worst = max(float(np.max(np.abs(ref[c] - ours[c][1:n + 1]))) for c in cols)
    assert worst <= 1e-9
    # the disturbance reached the plant through the stimulus FMU, at 2 s on the grid
    dist = ref["plant.tau_dist[1]"]
    k2 = int(round(2.0 / 1e-3))
    assert dist[k2 - 2] == 0.0 and dist[k2 - 1] == 1.0 and np.all(dist[k2 - 1:] == 1.0)
    # and the run is the closed loop, not a trivial one: joint 1 moved towards its set point
    assert 0.5 < ours["plant.q[1]"][1900] < 1.2


def test_ssp_reimport_matches_the_scenario_run(fig6_ssp, tmp_path):
    """The archive run by our master (Gauss-Seidel, from its annotation) == the TOML scenario run."""
    ref = _child("scenario_master", FIG6, tmp_path / "toml.npy", "+10%")
    ours = _child("ssp_master", fig6_ssp, tmp_path / "ssp.npy")
    assert len(ref) == len(ours)
    cols = [c for c in ref.dtype.names if c != "time"]
    assert cols == [c for c in ours.dtype.names if c != "time"]
    for c in cols:
        np.testing.assert_allclose(ours[c], ref[c], rtol=0, atol=1e-12, err_msg=c)


def test_jacobi_scenario_differs_from_fmpy_only_by_the_start(tmp_path):
    """Our plain Jacobi (outputs after initialization at step 0) vs fmpy: not equal at the start.

    Documents why the comparison above needs simulate_fmpy_semantics: the controller's first
    torque sees q(0) = q0 with our master and q = 0.0 with fmpy.
    """
    from robopid.interop.ssp import export_ssp

    out = export_ssp(_jacobi_scenario(tmp_path), tmp_path / "j.ssp", variant="nominal")
    ours = _child("ssp_master", out, tmp_path / "ours.npy")
    ref = _child("fmpy", out, tmp_path / "fmpy.npy")
    n = len(ours) - 1
    diff = np.abs(ref["controller.tau[2]"][:n] - ours["controller.tau[2]"][1:n + 1])
    assert diff.max() > 1e-6


def test_fmpy_container_fmu_agrees_with_our_gauss_seidel(fig6_ssp, tmp_path):
    """fmpy's container of the archive == our master's Gauss-Seidel run of it, to 1e-9.

    The container copies connections once after each step in list order (non-feedthrough
    sources first, see robopid.interop.ssp.container_fmu): for plant -> feedthrough controller -> plant
    that is our Gauss-Seidel update, not fmpy's SSP loop.  fmpy's ``simulate_fmu`` records the
    outputs at t_k as row k (like ours), and the container's own time accumulates (the stimulus
    FMU snaps to the grid).
    """
    from robopid.interop.ssp import container_fmu

    fmu = container_fmu(fig6_ssp, tmp_path / "container.fmu")
    ref = _child("container", fmu, tmp_path / "container.npy", "5.0")
    ours = _child("ssp_master", fig6_ssp, tmp_path / "gs.npy")
    assert len(ref) == len(ours) == 5001
    np.testing.assert_allclose(ref["time"], ours["time"], rtol=0, atol=1e-9)
    cols = [c for c in ref.dtype.names if c != "time" and c in ours.dtype.names]  # not the stimulus FMU's
    assert {"plant.q[1]", "plant.qd[2]", "controller.tau[3]", "plant.qdd[1]"} <= set(cols)
    worst = max(float(np.max(np.abs(ref[c] - ours[c]))) for c in cols)
    assert worst <= 1e-9
    assert ours["plant.q[1]"][-1] == pytest.approx(1.0, abs=0.05)  # the loop did its job


# ----------------------------------------------------------------------------- CLI and errors


def _plus10_scenario(folder: Path) -> Path:
    """paper_fig6 with only its "+10%" variant: the scenario the archive ``fig6_ssp`` holds."""
    text = FIG6.read_text()
    head, variants = text.split("[[variants]]", 1)[0], "[[variants]]" + text.split("[[variants]]", 1)[1]
    plus10 = next(v for v in variants.split("[[variants]]") if 'label = "+10%"' in v)
    rest = variants[variants.index("[metrics]"):]
    toml = folder / "fig6_plus10.toml"
    toml.write_text(head + "[[variants]]" + plus10.split("[metrics]")[0] + rest)
    return toml


@pytest.fixture(scope="module")
def ssp_and_toml_runs(fig6_ssp, tmp_path_factory) -> dict:
    """``robopid run fig6.ssp`` and ``robopid run`` of the same scenario (variant +10 % only),
    each into a folder of its own: ``{"ssp": folder, "toml": folder, "scenario": toml file}``.
    Tests that change a folder work on a copy."""

    root = tmp_path_factory.mktemp("ssp_vs_toml")
    toml = _plus10_scenario(root)
    scratch = root / "tmp"  # the run's temporary folders (the extracted archive, the variant's): none left
    scratch.mkdir()
    proc = _cli("run", str(fig6_ssp), "--out", str(root / "ssp"), "--no-progress", env=clean_env({"TMPDIR": str(scratch)}))
    assert proc.returncode == 0, proc.stderr
    assert list(scratch.iterdir()) == []
    proc = _cli("run", str(toml), "--out", str(root / "toml"), "--no-progress", "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    return {"ssp": root / "ssp", "toml": root / "toml", "scenario": toml}


def test_cli_run_ssp_writes_results(ssp_and_toml_runs):
    """``robopid run X.ssp`` writes what the TOML run of the same scenario writes (issue #13):
    results.csv and variants/001-+10%.csv byte for byte, the metrics rows, the figures."""
    from robopid.results import read_results_csv

    out, toml = ssp_and_toml_runs["ssp"], ssp_and_toml_runs["toml"]
    csv = out / "results.csv"
    runs = read_results_csv(csv)
    assert list(runs) == ["+10%"]
    res = runs["+10%"]
    assert abs(res.time[-1] - 5.0) < 1e-12 and "plant.q[1]" in res.names
    # the same bytes as the scenario run: the archive's stimulus FMU gives exactly the master's stimuli
    assert csv.read_bytes() == (toml / "results.csv").read_bytes()
    assert sorted(p.name for p in (out / "variants").iterdir()) == ["001-+10%.csv"]
    assert (out / "variants" / "001-+10%.csv").read_bytes() == (toml / "variants" / "001-+10%.csv").read_bytes()
    assert not (out / "partial.csv").exists()
    manifest = json.loads((out / ".robopid-run.json").read_text())
    toml_manifest = json.loads((toml / ".robopid-run.json").read_text())
    assert set(manifest) == set(toml_manifest)  # one manifest format for both
    assert Path(manifest["scenario_file"]).name == "fig6.ssp"
    assert manifest["variants"] == toml_manifest["variants"]  # same file, rows and checksum

    def table(folder):
        return [line for line in (folder / "summary.md").read_text().splitlines() if line.startswith("| +10% |")]

    assert len(table(toml)) == 3 and table(out) == table(toml)
    summary = (out / "summary.md").read_text()
    assert "## Controller tuning" in summary and "| 0.1 | 100 | 250 | 15 | 0.025 |" in summary
    for png in ("responses.png", "torques.png"):
        assert (out / png).stat().st_size > 10_000 and f"![{png[:-4]}]({png})" in summary


def test_an_ssp_run_owns_its_folder_like_a_scenario_file(fig6_ssp, ssp_and_toml_runs, tmp_path):
    """Another file's folder is refused without --force (exit 2, nothing changed), in both directions;
    with --force the archive's run replaces the results and owns the folder."""
    import shutil

    toml_out, ssp_out = tmp_path / "toml", tmp_path / "ssp"
    shutil.copytree(ssp_and_toml_runs["toml"], toml_out)
    shutil.copytree(ssp_and_toml_runs["ssp"], ssp_out)
    before = {p.name: p.read_bytes() for p in toml_out.iterdir() if p.is_file()}
    proc = _cli("run", str(fig6_ssp), "--out", str(toml_out), "--no-progress")
    assert proc.returncode == 2, proc.stderr
    assert (f"{toml_out} holds the results of another scenario file "
            f"({ssp_and_toml_runs['scenario'].resolve()})") in proc.stderr and "--force" in proc.stderr
    assert {p.name: p.read_bytes() for p in toml_out.iterdir() if p.is_file()} == before
    proc = _cli("run", str(ssp_and_toml_runs["scenario"]), "--out", str(ssp_out), "--no-progress")
    assert proc.returncode == 2 and f"holds the results of another SSP archive ({fig6_ssp.resolve()})" in proc.stderr

    proc = _cli("run", str(fig6_ssp), "--out", str(toml_out), "--no-progress", "--force")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((toml_out / ".robopid-run.json").read_text())["scenario_file"] == str(fig6_ssp.resolve())
    assert (toml_out / "results.csv").read_bytes() == before["results.csv"]  # the same rows, rewritten
    assert "SSP archive:" in (toml_out / "summary.md").read_text()
    proc = _cli("run", str(ssp_and_toml_runs["scenario"]), "--out", str(toml_out), "--no-progress")
    assert proc.returncode == 2 and "another SSP archive" in proc.stderr  # it is the archive's folder now


def test_resume_keeps_a_completed_ssp_run_and_refuses_another_archive_version(fig6_ssp, ssp_and_toml_runs, tmp_path):
    import shutil

    out = tmp_path / "ssp"
    shutil.copytree(ssp_and_toml_runs["ssp"], out)
    variant = out / "variants" / "001-+10%.csv"
    stamp = variant.stat().st_mtime_ns
    results = (out / "results.csv").read_bytes()
    proc = _cli("run", str(fig6_ssp), "--out", str(out), "--no-progress", "--resume", "--workers", "3")
    assert proc.returncode == 0, proc.stderr
    assert f"variant '+10%' already completed in {out} (--resume): skipped" in proc.stderr
    assert variant.stat().st_mtime_ns == stamp  # not simulated again: its file is never rewritten
    assert (out / "results.csv").read_bytes() == results
    summary = (out / "summary.md").read_text()
    assert "`+10%`: completed (previous run, resumed)" in summary and "Resumed (`--resume`)" in summary
    assert [line for line in summary.splitlines() if line.startswith("| +10% |")] == [
        line for line in (ssp_and_toml_runs["ssp"] / "summary.md").read_text().splitlines()
        if line.startswith("| +10% |")]
    # another version of the archive at the same path: --resume refuses, naming the folder
    changed = tmp_path / "fig6.ssp"
    shutil.copy(fig6_ssp, changed)
    with zipfile.ZipFile(changed, "a") as z:
        z.writestr("documentation/note.txt", "changed")
    manifest = json.loads((out / ".robopid-run.json").read_text())
    manifest["scenario_file"] = str(changed.resolve())
    (out / ".robopid-run.json").write_text(json.dumps(manifest))
    proc = _cli("run", str(changed), "--out", str(out), "--no-progress", "--resume")
    assert proc.returncode == 2, proc.stderr
    assert f"cannot resume in {out}: its results come from another version of this SSP archive" in proc.stderr
    assert variant.stat().st_mtime_ns == stamp


def test_job_from_system_rebuilds_an_equal_system(fig6_ssp, tmp_path):
    """system_from_job(job_from_system(...)) == the System and Experiment given, through JSON: an
    archive's System (connections with and without a linear transformation), with stimuli of
    every plain kind, a step multiple, logging off and fmpy's zero start; and on a scenario's
    System the job equals variant_job's (a second code path), but for the stimuli's TOML keys."""
    import dataclasses

    from robopid.cosim.algorithm import CouplingScheme
    from robopid.cosim.master import System
    from robopid.cosim.stimuli import Constant, GaussianNoise, Ramp, Sine, Step, Table
    from robopid.interop.ssp import read_ssp
    from robopid.runs import build_system, job_from_system, system_from_job, variant_job
    from robopid.scenario import load_scenario, resolve_scenario

    ssp = read_ssp(fig6_ssp)
    assert ssp.experiment.start_inputs == "propagated"  # the reader's default (fmpy's "zero" is opt-in)
    by_dest = {c.destination: c for c in ssp.system.connections}
    gain = dataclasses.replace(by_dest["controller.q[1]"], gain=2.0, offset=-0.25)
    connections = [gain if c.destination == "controller.q[1]" else c for c in ssp.system.connections]
    components = [dataclasses.replace(c, step_multiple=2, logging_on=False) if c.name == "controller" else c
                  for c in ssp.system.components]
    stimuli = [("plant.tau_dist[2]", Step(2.0, 0.0, 1.5)), ("plant.tau_dist[2]", Sine(0.1, 3.0, 0.5, 0.01)),
               ("plant.tau_dist[3]", Ramp(slope=0.5, start_s=1.0, offset=0.1, stop_s=2.0)),
               ("plant.tau_dist[3]", Table((0.0, 1.0, 2.0), (0.0, 0.5, -0.5), "previous")),
               ("plant.tau_dist[3]", Constant(0.25)),
               ("plant.tau_dist[3]", GaussianNoise(1e-3, cutoff_hz=10.0, seed=7, filter="butterworth", order=3))]
    system = System(components, connections, stimuli)
    experiment = dataclasses.replace(ssp.experiment, scheme=CouplingScheme.JACOBI, start_inputs="zero")
    job = job_from_system(system, experiment, ssp.variant, ssp.record, ssp.record_every)
    assert json.loads(json.dumps(job)) == job  # plain JSON data
    rebuilt, rebuilt_experiment = system_from_job(json.loads(json.dumps(job)))
    assert rebuilt_experiment == experiment
    assert list(rebuilt.components) == list(system.components)
    assert [c.step_multiple for c in rebuilt.components] == [c.step_multiple for c in system.components]
    assert list(rebuilt.connections) == connections
    assert {(c.gain, c.offset) for c in rebuilt.connections if c.destination == "controller.q[1]"} == {(2.0, -0.25)}
    assert rebuilt.stimulus_list() == system.stimulus_list()
    assert job["record"] == list(ssp.record) and job["record_every"] == ssp.record_every == 2
    # the defaults leave no trace: the job of a default experiment has variant_job's keys only
    plain = job_from_system(ssp.system, ssp.experiment, ssp.variant, None)
    assert "start_inputs" not in plain["experiment"] and all("logging_on" not in c for c in plain["components"])
    assert plain["record"] is None and system_from_job(plain)[1] == ssp.experiment

    resolved = resolve_scenario(load_scenario(FIG6))
    for label in ("nominal", "+10%"):
        expected = variant_job(resolved, label)
        built = job_from_system(*build_system(resolved, label), label, resolved.record,
                                resolved.scenario.record.every)
        for stimulus in expected["stimuli"]:
            stimulus["key"] = None
        assert built == expected, label

def test_noise_stimulus_and_unknown_variant_are_refused(tmp_path):
    from robopid.interop.ssp import SspError, export_ssp

    with pytest.raises(SspError, match=r"no variant 'nope'.*'nominal'"):
        export_ssp(FIG6, tmp_path / "x.ssp", variant="nope")
    text = FIG6.read_text().replace('"../fmus/', f'"{FMU_DIR.as_posix()}/') + textwrap.dedent(
        """
        [[stimuli]]
        target = "controller.q[1]"
        kind = "noise"
        std = 1e-3
        """)
    path = tmp_path / "noise.toml"
    path.write_text(text)
    with pytest.raises(SspError, match=r"noise stimulus on 'controller.q\[1\]'"):
        export_ssp(path, tmp_path / "x.ssp")
    with pytest.raises(SspError, match="must end in '.ssp'"):
        export_ssp(FIG6, tmp_path / "x.zip")
    proc = _cli("export-ssp", str(FIG6), str(tmp_path / "y.ssp"), "--variant", "nope")
    assert proc.returncode == 2 and "no variant 'nope'" in proc.stderr


def test_read_ssp_errors_name_the_file(tmp_path):
    from robopid.interop.ssp import SspError, read_ssp

    with pytest.raises(SspError, match="does not exist"):
        read_ssp(tmp_path / "missing.ssp")
    bad = tmp_path / "bad.ssp"
    bad.write_text("not a zip")
    with pytest.raises(SspError, match=r"bad\.ssp: not an SSP archive"):
        read_ssp(bad)


def test_read_ssp_takes_ssv_files_and_component_bindings(fig6_ssp, tmp_path):
    """An archive of the older layout: the values bound at system level from a .ssv file (names
    component.variable), plus one component-level binding, which wins where both bind."""
    import re

    from robopid.interop.ssp import PARAMETER_SET_FILE, read_ssp

    with zipfile.ZipFile(fig6_ssp) as z:
        members = {n: z.read(n) for n in z.namelist()}
    ssd = members["SystemStructure.ssd"].decode()
    ssd, removed = re.subn(r"\s*<ssd:ParameterBindings>.*?</ssd:ParameterBindings>", "", ssd, flags=re.S)
    assert removed == 2  # plant and controller
    ssv = members.pop(PARAMETER_SET_FILE).decode()
    ssv_no_lambda = ssv.replace('<ssv:Parameter name="controller.lambda"><ssv:Real value="0.1"/></ssv:Parameter>', "")
    assert ssv_no_lambda != ssv
    system_binding = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/variant.ssv"/>'
                      '</ssd:ParameterBindings>')
    ssd = ssd.replace('<ssd:System name="root">', '<ssd:System name="root">' + system_binding, 1)
    comp_binding = ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
                    '<ssv:ParameterSet version="1.0" name="c"><ssv:Parameters>'
                    '<ssv:Parameter name="lambda"><ssv:Real value="0.25"/></ssv:Parameter>'
                    '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>'
                    '</ssd:ParameterBindings>')
    ssd = re.sub(r'(<ssd:Component name="controller"[^>]*>\s*<ssd:Connectors>.*?</ssd:Connectors>)',
                 lambda m: m.group(1) + comp_binding, ssd, count=1, flags=re.S)
    members["SystemStructure.ssd"] = ssd.encode()
    members["resources/variant.ssv"] = ssv_no_lambda.encode()
    out = tmp_path / "ssv.ssp"
    with zipfile.ZipFile(out, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    ssp = read_ssp(out)
    comps = {c.name: c for c in ssp.system.components}
    assert comps["plant"].parameters["mass_factor[3]"] == 1.1
    assert comps["controller"].start_values["q_ref[2]"] == 1.0
    assert comps["controller"].parameters["lambda"] == 0.25
