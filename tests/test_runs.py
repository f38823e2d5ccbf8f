"""The run machinery (issue #13): variants on a pool of processes, byte-identical to one worker;
each variant's rows written once, when it completes; output folders owned by one scenario file;
an unstable sampled loop warned about, flagged and given its own exit status."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_reliability_scenario import _children_of_run, _fmus_loaded, robopid_run, variants_in, write

from robopid.runs import EXIT_UNSTABLE, run_scenario
from robopid.scenario import ScenarioError

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parents[1]


def test_two_workers_give_the_bytes_of_one(toy, tmp_path):
    specs = [(f"m{k}", {"plant.mass_factor": [1.0 + 0.25 * k]}) for k in range(3)]
    path = write(tmp_path, toy, specs, stop=1.0, noise=3)
    one = run_scenario(path, tmp_path / "one", progress=False, workers=1)
    two = run_scenario(path, tmp_path / "two", progress=False, workers=2)
    assert one.exit_code == two.exit_code == 0 and one.completed == two.completed
    files = ["results.csv"] + [f"variants/{k + 1:03d}-m{k}.csv" for k in range(3)]
    for name in files:
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name
    assert variants_in(tmp_path / "two" / "results.csv") == [f"m{k}" for k in range(3)]  # the scenario's order
    # results.csv is the variants' files one after the other (one header)
    blocks = [(tmp_path / "two" / name).read_text().split("\n", 1) for name in files[1:]]
    assert (tmp_path / "two" / "results.csv").read_text() == blocks[0][0] + "\n" + "".join(b for _, b in blocks)


def test_parallel_interrupt_stops_every_running_variant_and_resume_completes(toy, tmp_path):
    specs = [("a", {"plant.mass_factor": [1.0]}), ("slow1", {"plant.slow": 1.0}), ("slow2", {"plant.slow": 1.0}),
             ("d", {"plant.mass_factor": [3.0]})]
    path = write(tmp_path, toy, specs)
    out = tmp_path / "out"
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = dict(os.environ, ROBOPID_TOY_DELAY_S="0.05", TMPDIR=str(scratch))
    proc = subprocess.Popen([sys.executable, "-m", "robopid.cli", "run", str(path), "--out", str(out), "--no-progress",
                             "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 60
        # a done, slow1 and slow2 both stepping (two workers): each variant process has extracted
        # its FMUs into its own folder (on a loaded machine its imports alone can take seconds)
        while time.monotonic() < deadline and not (len(_children_of_run(scratch)) >= 2 and (out / "variants").is_dir()
                                                   and _fmus_loaded(scratch, 4)):
            time.sleep(0.05)
        time.sleep(0.5)
        assert len(_children_of_run(scratch)) == 2, "two variant processes should be running"
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "interrupted (SIGINT) during variants 'slow1', 'slow2'" in stderr and "Traceback" not in stderr
    assert variants_in(out / "results.csv") == ["a"]
    assert variants_in(out / "partial.csv") == ["slow1", "slow2"]
    assert list(scratch.iterdir()) == [] and _children_of_run(scratch) == []
    summary = (out / "summary.md").read_text()
    assert "**INTERRUPTED** (SIGINT) during variants `slow1`, `slow2`" in summary
    again = robopid_run(path, "--out", out, "--resume", "--workers", "2", env=dict(os.environ, ROBOPID_TOY_DELAY_S="0"))
    assert again.returncode == 0, again.stderr
    assert "variant 'a' already completed" in again.stderr
    assert variants_in(out / "results.csv") == ["a", "slow1", "slow2", "d"] and not (out / "partial.csv").exists()
    fresh = robopid_run(path, "--out", tmp_path / "fresh", "--workers", "1", env=dict(os.environ, ROBOPID_TOY_DELAY_S="0"))
    assert fresh.returncode == 0
    assert (out / "results.csv").read_bytes() == (tmp_path / "fresh" / "results.csv").read_bytes()


def test_a_folder_holding_another_scenario_files_results_is_refused(toy, tmp_path):
    """Two scenario files with the same [scenario] name: never the same folder silently."""
    first = write(tmp_path, toy, [("a", {})], stop=0.1, name="first.toml")
    second = write(tmp_path, toy, [("a", {})], stop=0.1, name="second.toml")
    assert run_scenario(first, tmp_path / "out", progress=False).exit_code == 0
    assert run_scenario(first, tmp_path / "out", progress=False).exit_code == 0  # its own folder: rerun is fine
    with pytest.raises(ScenarioError, match=r"holds the results of another scenario file \(.*first\.toml\).*--force"):
        run_scenario(second, tmp_path / "out", progress=False)
    assert run_scenario(second, tmp_path / "out", progress=False, force=True).exit_code == 0
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "results.csv").write_text("variant,time\n")
    with pytest.raises(ScenarioError, match="already has a results.csv that no robopid run of this scenario wrote"):
        run_scenario(first, foreign, progress=False)
    # the command line's default folder is named after the file, not after [scenario] name
    for toml in (first, second):
        proc = robopid_run(toml, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "results" / "first" / "results.csv").is_file()
    assert (tmp_path / "results" / "second" / "results.csv").is_file()
    refused = robopid_run(second, "--out", tmp_path / "results" / "first", cwd=tmp_path)
    assert refused.returncode == 2 and "--force" in refused.stderr


def _neuroarm_scenario(tmp_path, fmus, step_s, lambdas, stop_s=2.0):
    text = (ROOT / "scenarios" / "paper_fig6.toml").read_text()
    text = text.replace('"../fmus/NeuroArm3Plant.fmu"', f'"{fmus["plant"].as_posix()}"')
    text = text.replace('"../fmus/NeuroArm3Controller.fmu"', f'"{fmus["controller"].as_posix()}"')
    text = text.replace("stop = 5.0", f"stop = {stop_s}").replace("step = 0.001", f"step = {step_s}")
    text = text.replace("time = 2.0", "time = 1.0").replace("disturbance_time = 2.0", "disturbance_time = 1.0")
    head = text[: text.index("[[variants]]")]
    tail = text[text.index("[metrics]"):] if text.index("[metrics]") > text.index("[[variants]]") else ""
    variants = "".join(f'[[variants]]\nlabel = "lambda {lam:g}"\n"controller.lambda" = {lam!r}\n\n' for lam in lambdas)
    path = tmp_path / "sampled.toml"
    path.write_text(head + variants + tail)
    return path


def test_an_unstable_sampled_loop_is_warned_flagged_and_exits_3(tmp_path, neuroarm3_fmus):
    """λ = 0.02 s at h = 0.05 s: the analysis says Ms = ∞ (checked here independently), so the run
    warns before it starts, the summary flags the variant, and the exit status is 3."""
    from robopid import lambda_tuning, max_sensitivity

    assert math.isinf(max_sensitivity(lambda_tuning(0.02), 0.05))
    assert math.isfinite(max_sensitivity(lambda_tuning(0.5), 0.05))
    path = _neuroarm_scenario(tmp_path, neuroarm3_fmus, 0.05, (0.5, 0.02))
    out = tmp_path / "out"
    proc = robopid_run(path, "--out", out)
    assert proc.returncode == EXIT_UNSTABLE == 3, proc.stderr
    warning = "warning: variant 'lambda 0.02': λ = 0.02 s sampled at h = 0.05 s: the sampled loop is unstable"
    assert warning in proc.stderr and "variant 'lambda 0.02' is UNSTABLE" in proc.stderr
    assert proc.stderr.index(warning) < proc.stderr.index("is UNSTABLE")
    assert "lambda 0.5'" not in proc.stderr.replace("lambda 0.5' already", "")
    summary = (out / "summary.md").read_text()
    assert "## Stability" in summary and "`lambda 0.02`: λ = 0.02 s sampled at h = 0.05 s" in summary
    assert "`lambda 0.5`" not in summary.split("## Stability")[1].split("##")[0]
    # and the flag is not only the analysis's opinion: the loop runs into the torque limits
    # (NeuroArm-3's efforts, 20 N.m at joint 1) and keeps oscillating instead of settling
    from robopid.results import read_results_csv

    results = read_results_csv(out / "results.csv")
    fast, slow = results["lambda 0.02"], results["lambda 0.5"]
    assert np.max(np.abs(fast["controller.tau[1]"])) == pytest.approx(20.0, rel=1e-12)
    assert np.max(np.abs(slow["controller.tau[1]"])) < 5.0
    assert np.max(np.abs(fast["plant.q[1]"][-10:] - 1.0)) > 0.05


def test_a_prismatic_robot_gets_its_units_and_settling_counts_from_the_step(tmp_path):
    """An arm with a prismatic joint, built into FMUs (which declare m and N for it), with a
    set-point step at 0.5 s: the summary's table shows m / N for that joint, and the settling time
    counts from the step (checked against the recorded response by hand)."""
    from test_robot_summary import PRISMATIC_ARM

    from robopid.fmus.build.builder import build_robot_fmus
    from robopid.results import read_results_csv

    urdf = tmp_path / "lift_arm.urdf"
    urdf.write_text(PRISMATIC_ARM)
    plant, controller = build_robot_fmus(urdf, "Lift", dest_dir=tmp_path / "fmus", status_shim="off")
    scenario = tmp_path / "lift.toml"
    scenario.write_text(f"""
[scenario]
name = "lift"
[components.plant]
fmu = "{plant.as_posix()}"
[components.plant.parameters]
q0 = [0.0, 0.1]
[components.controller]
fmu = "{controller.as_posix()}"
[components.controller.parameters]
lambda = 0.1
[[stimuli]]
target = "controller.q_ref"
kind = "step"
time = 0.5
before = [0.0, 0.1]
after = [0.5, 0.3]
[experiment]
stop = 3.0
step = 0.001
[record]
every = 1
[figures]
responses = true
torques = true
""")
    report = run_scenario(scenario, tmp_path / "out", progress=False, workers=1)
    assert report.exit_code == 0, report.failures
    assert report.units == {1: "rad", 2: "m"} and report.torque_units == {1: "N.m", 2: "N"}
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "set-point step at t = 0.5 s" in summary
    row2 = next(line for line in summary.splitlines() if line.startswith("| nominal | q2 |"))
    assert " m |" in row2 and " N |" in row2 and "rad" not in row2
    # settling of joint 2 by hand: the last time |0.3 - q| is outside 2 % of the 0.2 m step, from 0.5 s
    results = read_results_csv(tmp_path / "out" / "results.csv")["nominal"]
    t, q = results.time, results["plant.q[2]"]
    outside = np.nonzero((np.abs(0.3 - q) > 0.02 * 0.2) & (t >= 0.5))[0]
    by_hand = t[outside[-1] + 1] - 0.5
    metric = next(r for r in report.metrics if r.joint == 2).metrics.settling_time_s
    assert metric == pytest.approx(by_hand, abs=1.5e-3)  # within one sample (the metric interpolates)
    assert 0.5 < metric < 1.5  # ≈ 8.8 λ minus nothing: counted from the step, not from t = 0


def test_initial_positions_outside_the_joint_limits_are_refused(tmp_path, neuroarm3_fmus):
    """q0 = 45 (degrees typed as radians) against NeuroArm-3's shoulder limit ±1.745 rad (the URDF's,
    carried by the plant FMU): refused before anything runs, naming the variant, joint and limits."""
    from robopid.robots import load_robot

    upper = load_robot("neuroarm3").model.upper[1]
    path = _neuroarm_scenario(tmp_path, neuroarm3_fmus, 0.001, (0.5,), stop_s=1.5)
    path.write_text(path.read_text().replace("q0 = [0.0, 0.7853981633974483, 0.0]", "q0 = [0.0, 45.0, 0.0]"))
    out = tmp_path / "out"
    with pytest.raises(ScenarioError) as info:
        run_scenario(path, out, progress=False)
    message = str(info.value)
    assert "plant.q0[2]: variant 'lambda 0.5': q0[2] = 45.0 rad is outside the limits" in message
    assert f"[{-upper:g}, {upper:g}] rad of joint 'shoulder_pitch'" in message and "degrees typed as radians" in message
    assert not out.exists()  # nothing created
    proc = robopid_run(path, "--out", out)
    assert proc.returncode == 2 and "outside the limits" in proc.stderr


def test_a_lambda_longer_than_the_experiment_is_warned(tmp_path, neuroarm3_fmus):
    path = _neuroarm_scenario(tmp_path, neuroarm3_fmus, 0.01, (5.0,), stop_s=2.0)
    out = tmp_path / "out"
    proc = robopid_run(path, "--out", out)
    assert proc.returncode == 0, proc.stderr  # a warning, not a refusal: it could be deliberate
    warning = "variant 'lambda 5': λ = 5 s is longer than the whole experiment (2 s)"
    assert f"warning: {warning}" in proc.stderr
    summary = (out / "summary.md").read_text()
    assert "**Warnings** (checks before the run):" in summary and warning in summary
