"""Campaign runs (issue #14): a campaign point is the plain scenario run, bit for bit; the same seed
gives the same table; local with 1 and 2 workers and Dask give identical tables; --resume after
SIGINT completes the table with no duplicates; a worker killed mid-run is survived; bad files are
one-line errors naming the key; nothing is left in the temp folder or the process table.

The references are independent of the campaign code: the scenario runner (`run_scenario`, one
variant per point, its own process per variant) and `robopid.metrics.metrics_table` applied to
its results.csv.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robopid.campaign import load_campaign, run_points
from robopid.campaign.runner import run_campaign
from robopid.campaign.table import RunTable
from robopid.metrics import metrics_table
from robopid.results import columns_of, read_results_csv
from robopid.runs import run_scenario

pytestmark = pytest.mark.fmu


def scenario_text(fmus, *, stop=0.6, step=0.005, disturbance=0.45, variants=()) -> str:
    text = f"""
[scenario]
name = "campaign_base"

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
value = [1.0, 1.0, 1.0]

[[stimuli]]
target = "plant.tau_dist[1]"
kind = "step"
time = {disturbance!r}
before = 0.0
after = 1.0

[experiment]
start = 0.0
stop = {stop!r}
step = {step!r}
algorithm = "gauss-seidel"

[record]
variables = ["plant.q", "controller.tau"]
every = 1

[metrics]
joints = [1, 2, 3]
reference = [1.0, 1.0, 1.0]
disturbance_time = {disturbance!r}
"""
    for label, values in variants:
        text += f'\n[[variants]]\nlabel = "{label}"\n' + "".join(f'"{k}" = {v!r}\n' for k, v in values.items())
    return text


def write_campaign(tmp_path: Path, fmus, body: str, name="c", **scenario) -> Path:
    (tmp_path / "base.toml").write_text(scenario_text(fmus, **scenario))
    path = tmp_path / f"{name}.toml"
    path.write_text(f'[campaign]\nname = "{name}"\nscenario = "base.toml"\n' + body)
    return path


GRID = """
[[axes]]
parameter = "controller.lambda"
values = [0.05, 0.1]
[[axes]]
parameter = "plant.mass_factor"
values = [1.0, 1.25]
"""

MONTE_CARLO = """
[[axes]]
parameter = "controller.lambda"
values = [0.1]
[monte_carlo]
samples = 5
seed = {seed}
method = "{method}"
[monte_carlo.parameters]
"plant.mass_factor[1]" = {{ distribution = "uniform", low = 0.7, high = 1.3 }}
"plant.mass_factor[3]" = {{ distribution = "truncated_normal", mean = 1.0, std = 0.2, low = 0.7, high = 1.3 }}
"""


def table_rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_campaign_point_is_the_plain_scenario_run_bitwise(neuroarm3_fmus, tmp_path):
    campaign_path = write_campaign(tmp_path, neuroarm3_fmus, GRID + "[traces]\nkeep_worst = 4\n")
    report = run_campaign(campaign_path, tmp_path / "out", workers=2, progress=False)
    assert report.exit_code == 0 and report.counts == {"done": 4, "diverged": 0, "failed": 0}
    # the reference: the same points as variants of a plain scenario, run by the scenario runner
    points = run_points(load_campaign(campaign_path))
    variants = [(f"p{p.index}", {"controller.lambda": p.values["controller.lambda"],
                                 "plant.mass_factor": [p.values["plant.mass_factor"]] * 3}) for p in points]
    (tmp_path / "ref").mkdir()
    ref_path = tmp_path / "ref" / "ref.toml"
    ref_path.write_text(scenario_text(neuroarm3_fmus, variants=variants))
    ref = run_scenario(ref_path, tmp_path / "ref" / "out", progress=False, workers=1)
    assert ref.exit_code == 0
    reference = read_results_csv(tmp_path / "ref" / "out" / "results.csv")
    traces = sorted((tmp_path / "out" / "traces").glob("*.csv"))
    assert len(traces) == 4
    rows = {int(r["index"]): r for r in table_rows(report.table)}
    for trace in traces:
        index = int(trace.name[:4])
        (label, results), = read_results_csv(trace).items()
        expected = reference[f"p{index}"]
        assert results.names == expected.names
        assert np.array_equal(results.time, expected.time) and np.array_equal(results.values, expected.values)
    # the table's metrics against metrics_table of the scenario's results (worst joint)
    for index, row in rows.items():
        table = metrics_table(columns_of([(f"p{index}", reference[f"p{index}"])]), [1.0, 1.0, 1.0],
                              disturbance_time=0.45)
        assert float(row["overshoot_pct"]) == max(m.metrics.overshoot_pct for m in table)
        assert float(row["iae"]) == sum(m.metrics.iae for m in table)
        tau = reference[f"p{index}"].values[:, [k for k, n in enumerate(reference[f"p{index}"].names) if "tau" in n]]
        assert float(row["peak_torque"]) == np.max(np.abs(tau))
        assert row["status"] == "done" and row["attempts"] == "1"
        assert math.isfinite(float(row["ms_sampled"])) and float(row["mn"]) > 0


def test_the_same_seed_gives_the_same_table_and_another_seed_another(neuroarm3_fmus, tmp_path):
    a = write_campaign(tmp_path, neuroarm3_fmus, MONTE_CARLO.format(seed=7, method="latin_hypercube"), name="a")
    b = write_campaign(tmp_path, neuroarm3_fmus, MONTE_CARLO.format(seed=7, method="latin_hypercube"), name="b")
    c = write_campaign(tmp_path, neuroarm3_fmus, MONTE_CARLO.format(seed=8, method="latin_hypercube"), name="c")
    tables = [run_campaign(p, tmp_path / p.stem, workers=2, progress=False, figures=p is a).table for p in (a, b, c)]
    assert tables[0].read_bytes() == tables[1].read_bytes()
    first, third = table_rows(tables[0]), table_rows(tables[2])
    assert len(first) == len(third) == 5 and [r["seed"] for r in first] == ["7"] * 5
    assert all(x["plant.mass_factor[1]"] != y["plant.mass_factor[1]"] for x, y in zip(first, third))
    assert all(x["iae"] != y["iae"] for x, y in zip(first, third))
    assert (tmp_path / "a" / "histograms.png").is_file() and (tmp_path / "a" / "summary.md").is_file()


ONE_RUN = """
[[axes]]
parameter = "controller.lambda"
values = [0.1]
"""


def test_a_campaign_folder_belongs_to_the_campaign_file_that_wrote_it(neuroarm3_fmus, tmp_path):
    import json
    import re

    from robopid.campaign import CampaignError

    a = write_campaign(tmp_path, neuroarm3_fmus, ONE_RUN, name="a")
    b = write_campaign(tmp_path, neuroarm3_fmus, ONE_RUN, name="b")
    out = tmp_path / "out"
    first = run_campaign(a, out, workers=1, progress=False, figures=False)
    table = first.table.read_bytes()
    with pytest.raises(CampaignError, match=rf"{re.escape(str(b))}: {re.escape(str(out))} holds the runs of another "
                                            rf"campaign file \({re.escape(str(a.resolve()))}\).*--force"):
        run_campaign(b, out, workers=1, progress=False, figures=False)
    assert first.table.read_bytes() == table  # nothing lost
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "runs.csv").write_text("index\n0\n")
    with pytest.raises(CampaignError, match="already has a runs.csv that no robopid run of this campaign wrote"):
        run_campaign(a, stray, workers=1, progress=False, figures=False)
    assert (stray / "runs.csv").read_text() == "index\n0\n" and sorted(p.name for p in stray.iterdir()) == ["runs.csv"]
    forced = run_campaign(b, out, workers=1, progress=False, figures=False, force=True)
    assert forced.exit_code == 0 and forced.table.read_bytes() == table
    assert json.loads((out / ".robopid-campaign.json").read_text())["campaign_file"] == str(b.resolve())


def test_one_and_two_local_workers_and_dask_give_identical_tables(neuroarm3_fmus, tmp_path):
    path = write_campaign(tmp_path, neuroarm3_fmus, GRID)
    one = run_campaign(path, tmp_path / "one", workers=1, progress=False)
    two = run_campaign(path, tmp_path / "two", workers=2, progress=False, figures=False)
    dask = run_campaign(path, tmp_path / "dask", workers=2, executor="dask", progress=False, figures=False)
    assert one.exit_code == two.exit_code == dask.exit_code == 0
    assert one.table.read_bytes() == two.table.read_bytes() == dask.table.read_bytes()
    assert (tmp_path / "one" / "maps.png").is_file()


def _campaign_processes(marker: str) -> list:
    """Processes whose command line or environment mention ``marker`` (this test's temp folder)."""
    import psutil

    found = []
    for process in psutil.process_iter(["cmdline", "environ"]):
        try:
            info = process.info
            text = " ".join(info["cmdline"] or []) + " " + " ".join(f"{k}={v}" for k, v in (info["environ"] or {}).items())
            if marker in text and process.pid != os.getpid():
                found.append(process)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return found


def _start(path: Path, out: Path, scratch: Path, *args) -> subprocess.Popen:
    env = dict(os.environ, TMPDIR=str(scratch))
    return subprocess.Popen([sys.executable, "-m", "robopid.cli", "campaign", str(path), "--out", str(out),
                             "--no-progress", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True)


def _data_rows(table: Path) -> int:
    try:
        return max(0, len(table.read_text().splitlines()) - 1)
    except OSError:
        return 0


def _wait(predicate, timeout_s=90.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


SLOW_GRID = """
[[axes]]
parameter = "controller.lambda"
linspace = [0.1, 0.3, 4]
[[axes]]
parameter = "plant.mass_factor"
linspace = [0.9, 1.2, 3]
[traces]
keep_worst = 1
"""


@pytest.fixture(scope="module")
def slow_campaign(neuroarm3_fmus, tmp_path_factory):
    """A campaign of 12 runs of 1,500 steps, and the bytes of its table run without interruption
    (the reference of the interrupted and the killed campaigns)."""
    folder = tmp_path_factory.mktemp("slow_campaign")
    path = write_campaign(folder, neuroarm3_fmus, SLOW_GRID, stop=1.5, step=0.001, disturbance=1.2)
    fresh = run_campaign(path, folder / "fresh", workers=2, progress=False, figures=False)
    assert fresh.exit_code == 0
    return path, fresh.table.read_bytes()


@pytest.mark.parametrize("signal_number, code, name", [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")])
def test_resume_after_a_signal_completes_the_table_with_no_duplicates(slow_campaign, tmp_path, signal_number, code,
                                                                      name):
    path, reference = slow_campaign
    out, scratch = tmp_path / "out", tmp_path / "scratch"
    scratch.mkdir()
    proc = _start(path, out, scratch, "--workers", "2")
    try:
        assert _wait(lambda: _data_rows(out / "runs.csv") >= 2), "no run finished"
        proc.send_signal(signal_number)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == code, stderr
    assert f"interrupted ({name})" in stderr and "Traceback" not in stderr
    assert f"**Interrupted ({name})**" in (out / "summary.md").read_text()
    kept = table_rows(out / "runs.csv")
    assert 2 <= len(kept) < 12 and [int(r["index"]) for r in kept] == sorted({int(r["index"]) for r in kept})
    assert list(scratch.iterdir()) == [] and _campaign_processes(str(scratch)) == []
    again = subprocess.run([sys.executable, "-m", "robopid.cli", "campaign", str(path), "--out", str(out),
                            "--no-progress", "--resume"], capture_output=True, text=True, timeout=300,
                           env=dict(os.environ, TMPDIR=str(scratch)))
    assert again.returncode == 0, again.stderr
    assert f"{len(kept)} of 12 runs already in" in again.stderr
    done = table_rows(out / "runs.csv")
    assert [int(r["index"]) for r in done] == list(range(12))
    assert (out / "runs.csv").read_bytes() == reference
    assert list(scratch.iterdir()) == [] and _campaign_processes(str(scratch)) == []


def test_a_worker_killed_mid_run_is_survived(slow_campaign, tmp_path):
    import psutil

    path, reference = slow_campaign
    out, scratch = tmp_path / "out", tmp_path / "scratch"
    scratch.mkdir()
    proc = _start(path, out, scratch, "--workers", "2")
    try:
        assert _wait(lambda: _data_rows(out / "runs.csv") >= 1), "no run finished"
        workers = [p for p in psutil.Process(proc.pid).children(recursive=True) if p.is_running()]
        assert workers, "the campaign should have worker processes"
        workers[0].kill()  # SIGKILL in the middle of a run
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, stderr
    rows = table_rows(out / "runs.csv")
    assert [int(r["index"]) for r in rows] == list(range(12)) and {r["status"] for r in rows} == {"done"}
    assert any(r["attempts"] == "2" for r in rows), "the killed worker's run was retried"
    strip = lambda rs: [{k: v for k, v in r.items() if k != "attempts"} for r in rs]  # noqa: E731
    expected = list(csv.DictReader(reference.decode().splitlines()))
    assert strip(rows) == strip(expected)
    assert list(scratch.iterdir()) == [] and _campaign_processes(str(scratch)) == []


@pytest.mark.parametrize("body, key", [
    ('[[axes]]\nparameter = "controller.lambdaa"\nvalues = [0.1]\n', "axes[1].parameter"),
    ('[[axes]]\nparameter = "controller.lambda"\nlinspace = [0.1, 0.2, 0]\n', "axes[1].linspace"),
    ('[monte_carlo]\nsamples = 3\nseed = 1\n[monte_carlo.parameters]\n'
     '"plant.mass_factor[1]" = { distribution = "uniform", low = 2.0, high = 1.0 }\n', "monte_carlo.parameters"),
])
def test_a_bad_campaign_file_is_a_one_line_error_naming_the_key(neuroarm3_fmus, tmp_path, body, key):
    path = write_campaign(tmp_path, neuroarm3_fmus, body)
    result = subprocess.run([sys.executable, "-m", "robopid.cli", "campaign", str(path), "--out",
                             str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    problems = [line for line in result.stderr.splitlines() if line.startswith("  ")]
    assert len(problems) == 1 and key in problems[0] and str(path) in problems[0], result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "out" / "runs.csv").exists()


def test_a_table_cut_short_by_a_crash_keeps_its_complete_rows(tmp_path):
    table = RunTable(tmp_path, ["index", "label", "x", "status", "message"])
    table.start({})
    for k in range(3):
        table.append({"index": k, "label": f"run {k}", "x": 0.1 * k, "status": "done", "message": ""})
    table._fd, fd = None, table._fd
    os.close(fd)
    with (tmp_path / "runs.csv").open("a") as fh:
        fh.write("3,run 3,0.3")  # a crash in the middle of a line
    rows = RunTable(tmp_path, ["index", "label", "x", "status", "message"]).read_previous()
    assert sorted(rows) == [0, 1, 2] and rows[2]["x"] == 0.1 * 2 and rows[1]["label"] == "run 1"


def test_a_lambda_by_step_map_flags_the_runs_the_analysis_says_are_unstable(neuroarm3_fmus, tmp_path):
    from robopid.control.analysis import max_sensitivity
    from robopid.control.tuning import lambda_tuning

    body = ('[[axes]]\nparameter = "controller.lambda"\nvalues = [0.02, 0.1]\n'
            '[[axes]]\nparameter = "experiment.step"\nvalues = [0.001, 0.005, 0.02]\n[traces]\nkeep_worst = 0\n')
    path = write_campaign(tmp_path, neuroarm3_fmus, body, stop=0.4, step=0.005, disturbance=0.3)
    report = run_campaign(path, tmp_path / "out", workers=2, progress=False)
    rows = table_rows(report.table)
    assert len(rows) == 6
    for row in rows:
        lam, h = float(row["controller.lambda"]), float(row["experiment.step"])
        ms = max_sensitivity(lambda_tuning(lam), h)
        assert (row["unstable"] == "true") == (not math.isfinite(ms)) and float(row["ms_sampled"]) == ms
        assert float(row["step_s"]) == h and float(row["lambda_s"]) == lam
    assert any(r["unstable"] == "true" for r in rows)  # λ = 0.02 s at h = 0.02 s: Ms = ∞
    assert report.exit_code == 3 and (tmp_path / "out" / "maps.png").is_file()
    assert "unstable by the sampled-loop analysis: **" in report.summary_md.read_text()


def test_a_map_cell_holds_the_worst_of_its_runs():
    from robopid.reports.campaign_stats import cell_grid, percentiles, unstable_fraction

    rows = [{"x": 1.0, "y": 2.0, "v": 3.0, "status": "done"}, {"x": 1.0, "y": 2.0, "v": 5.0, "status": "done"},
            {"x": 2.0, "y": 2.0, "v": None, "status": "done"},  # no value (not settled): worst of all
            {"x": 2.0, "y": 3.0, "v": 1.0, "status": "diverged", "unstable": True}]
    grid = cell_grid(rows, "x", [1.0, 2.0], "y", [2.0, 3.0], "v")
    assert grid["worst"][0, 0] == 5.0 and math.isinf(grid["worst"][0, 1]) and math.isnan(grid["worst"][1, 1])
    assert grid["unstable"].tolist() == [[False, False], [False, True]] and grid["count"].tolist() == [[2, 1], [0, 1]]
    assert percentiles([1.0, 2.0, 3.0, None], (50, 99)) == {50: 2.0, 99: math.inf}
    k, n, fraction, (low, high) = unstable_fraction(rows)
    assert (k, n) == (1, 4) and fraction == 0.25 and low < 0.25 < high
    from scipy.stats import binomtest

    ci = binomtest(1, 4).proportion_ci(method="wilson")
    assert (low, high) == (ci.low, ci.high)


SHIPPED_CAMPAIGNS = {"lambda_mass_map.toml": 90, "mass_monte_carlo.toml": 300}


@pytest.mark.parametrize("name, runs", SHIPPED_CAMPAIGNS.items())
def test_the_shipped_campaigns_load_and_run_their_first_point(neuroarm3_fmus, tmp_path, name, runs):
    from robopid.campaign.measure import measure_spec, simulate_and_measure

    root = Path(__file__).resolve().parents[1] / "campaigns"
    scenario = (root / "neuroarm3_step.toml").read_text()
    for kind in ("plant", "controller"):
        scenario = scenario.replace(f"../fmus/NeuroArm3{kind.capitalize()}.fmu", str(neuroarm3_fmus[kind]))
    (tmp_path / "neuroarm3_step.toml").write_text(scenario)
    (tmp_path / name).write_text((root / name).read_text())
    campaign = load_campaign(tmp_path / name)
    points = run_points(campaign)
    assert len(points) == runs
    from robopid.campaign import campaign_job

    job = campaign_job(campaign, points[0])
    job["measure"] = measure_spec(campaign.resolved.scenario.metrics, campaign.metrics.divergence_bound)
    row, arrays = simulate_and_measure(job)
    assert row["status"] == "done" and arrays is None and 0 <= row["overshoot_pct"] < 5


def test_a_vector_axis_is_labelled_and_sorted_in_the_summary():
    """An axis with one value per element (docs/campaigns.md): a tuple in a run's row, the table's
    space-separated text after --resume; the summary sorts and labels both (it used to raise)."""
    from robopid.reports.campaign_stats import axis_value_key, axis_value_text, grid_point_label
    from robopid.reports.campaign_summary import _grid_table

    name = "plant.mass_factor"
    assert axis_value_key((1.0, 1.25, 1.0)) == axis_value_key("1.0 1.25 1.0") == (1.0, 1.25, 1.0)
    assert axis_value_text((1.0, 1.25, 1.0)) == axis_value_text("1.0 1.25 1.0") == "[1, 1.25, 1]"
    assert axis_value_text(0.5) == "0.5" and grid_point_label({name: (2.0, 1.0)}, [name]) == "mass_factor = [2, 1]"
    rows = [{name: "1.5 1.0", "status": "done"}, {name: (1.0, 1.0), "status": "done"}]
    lines = _grid_table(rows, [name])
    assert len(lines) == 4 and "1.0, 1.0" in lines[2] and "1.5 1.0" in lines[3]


def test_a_joint_without_a_step_does_not_blank_the_runs_worst_metrics():
    """Joint 1 holds still (its step is 0: no overshoot defined); the run's overshoot is still the
    worst of the others, brute force on the signal (max() with a NaN first used to give none)."""
    from robopid.campaign.measure import measure
    from robopid.cosim.recorders import Results

    t = np.linspace(0.0, 5.0, 501)
    q2 = 1 - np.exp(-3 * t) * (1 + 3 * t)       # 0 -> 1, no overshoot
    q3 = 1 - np.exp(-2 * t) * np.cos(4 * t)     # 0 -> 1, overshoots
    values = np.column_stack([np.zeros_like(t), q2, q3])
    spec = {"signal": "plant.q", "torque": "controller.tau", "reference": [0.0, 1.0, 1.0], "joints": None,
            "disturbance_time": None, "step_time": None, "tolerance": 0.02, "divergence_bound": 1e3}
    row = measure(Results(t, ["plant.q[1]", "plant.q[2]", "plant.q[3]"], values), spec)
    assert row["overshoot_pct[1]"] is None
    assert row["overshoot_pct"] == pytest.approx(100 * (q3.max() - 1), rel=1e-12)
    assert row["settling_time_s"] == max(row["settling_time_s[2]"], row["settling_time_s[3]"])
