"""Reliability of the scenario layer and ``robopid run``: bad scenarios, failing variants, SIGINT,
``--resume``, atomic results and determinism.

Two tiny pythonfmu FMUs, built once per session (the ``toy`` fixture, tests/conftest.py; sources in
tests/toy_fmus.py): a double-integrator plant whose ``do_step`` can fail at a chosen time
(``fail_at_s``), crash its process (``mass_factor < 0``) or run slowly (``slow`` times the
``ROBOPID_TOY_DELAY_S`` environment variable, per step), and a PD controller.
``robopid run`` is called in a subprocess where the exit code matters.
"""

from __future__ import annotations

import json
import re
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from child import clean_env, run_process

from robopid.scenario import ScenarioError, parse_scenario
from robopid.runs import EXIT_INTERRUPTED, run_scenario

pytestmark = pytest.mark.fmu

BASE = """
[scenario]
name = "rel"
[components.plant]
fmu = "{fmus}/RelPlant.fmu"
[components.plant.parameters]
q0 = [0.25]
[components.controller]
fmu = "{fmus}/RelController.fmu"
[components.controller.parameters]
lambda = 0.5
[[stimuli]]
target = "controller.q_ref"
kind = "constant"
value = [1.0]
{noise}
[experiment]
stop = {stop}
step = 0.01
[metrics]
reference = 1.0
[figures]
responses = false
torques = false
{variants}
"""

NOISE = """
[[stimuli]]
target = "controller.q"
kind = "noise"
std = [1.0e-3]
cutoff_hz = 10.0
seed = [{seed}]
"""


def variants(*specs):
    """specs: (label, {"plant.mass_factor": 1.0, ...})."""
    out = ""
    for label, values in specs:
        out += f'[[variants]]\nlabel = "{label}"\n' + "".join(f'"{k}" = {v!r}\n' for k, v in values.items())
    return out


def write(tmp_path, toy, specs, stop=2.0, noise=None, name="s.toml"):
    path = tmp_path / name
    path.write_text(BASE.format(fmus=toy.as_posix(), stop=stop, variants=variants(*specs),
                                noise=NOISE.format(seed=noise) if noise is not None else ""))
    return path


def robopid_run(*args, env=None, timeout=300, **kwargs):
    """``robopid run ARGS --no-progress`` in a child (tests/child.py); of ``env``, what differs from
    this process's environment is added to the child's clean one."""
    extra = {k: v for k, v in (env or {}).items() if os.environ.get(k) != v}
    return run_process([sys.executable, "-m", "robopid.cli", "run", *args, "--no-progress"], timeout=timeout,
                       env=clean_env(extra), **kwargs)


def variants_in(csv: Path) -> list[str]:
    return list(dict.fromkeys(line.split(",", 1)[0] for line in csv.read_text().splitlines()[1:]))


def rows_of(csv: Path, label: str) -> list[str]:
    return [line for line in csv.read_text().splitlines()[1:] if line.split(",", 1)[0] == label]


# --- bad scenarios: every problem listed with its location, nothing runs --------------------------

STRUCTURAL = """
[scenario]
name = 1
colour = "red"
[components.plant]
fmu = "{fmus}/RelPlant.fmu"
step_multiple = "2"
[components.controller]
fmu = "{fmus}/RelController.fmu"
[[stimuli]]
target = "controller.q_ref"
kind = "constant"
[[stimuli]]
target = "controller.q_ref"
kind = "sinus"
amplitude = 1.0
[experimnt]
stop = 1.0
[experiment]
step = "fast"
[record]
every = 0
[[variants]]
"plant.mass_factor" = [1.0]
[[variants]]
label = "g"
"gripper.mass" = 1.0
[metrics]
tolerance = 2.0
"""

STRUCTURAL_PROBLEMS = [
    ("scenario.name", "expected a string, got integer 1"),
    ("scenario.colour", "unknown key"),
    ("experimnt", "unknown section; did you mean 'experiment'?"),
    ("components.plant.step_multiple", "expected a integer, got string '2'"),
    ("stimuli[1].value", "missing required field of a constant stimulus"),
    ("stimuli[2].kind", "unknown stimulus kind 'sinus'"),
    ("experiment.stop", "missing required number value"),
    ("experiment.step", "expected a number, got string 'fast'"),
    ("record.every", "must be >= 1, got 0"),
    ("variants[1].label", "missing required string value"),
    ("variants[2].gripper.mass", "unknown component 'gripper'"),
    ("metrics.tolerance", "must be in (0, 1), got 2.0"),
]

NAMES = """
[components.plant]
fmu = "{fmus}/RelPlant.fmu"
[components.plant.parameters]
mass_factr = [1.0]
[components.controller]
fmu = "{fmus}/RelController.fmu"
[components.controller.parameters]
lambda = "fast"
[[stimuli]]
target = "controller.q_reff"
kind = "constant"
value = [1.0]
[experiment]
stop = 1.0
step = 0.1
[record]
variables = ["plant.q", "plant.qdd"]
[[variants]]
label = "ok"
"plant.mass_factor" = [1.0]
[[variants]]
label = "typo"
"plant.masss" = 2.0
[[variants]]
label = "output"
"plant.q[1]" = 1.0
[[variants]]
label = "index"
"plant.mass_factor[3]" = 1.0
[[variants]]
label = "type"
"controller.lambda" = true
"""

NAME_PROBLEMS = [
    ("components.plant.parameters.mass_factr", "RelPlant.fmu has no variable 'mass_factr'; did you mean 'mass_factor'?"),
    ("components.controller.parameters.lambda", "lambda is Real, got string 'fast'"),
    ("stimuli[1].target", "RelController.fmu has no variable 'q_reff'; did you mean 'q_ref'?"),
    ("record.variables[2]", "RelPlant.fmu has no variable 'qdd'"),
    ("variants[2].plant.masss", "RelPlant.fmu has no variable 'masss'"),
    ("variants[3].plant.q", "q[1] cannot be set: causality output"),
    ("variants[4].plant.mass_factor", "mass_factor[3]: index out of range, RelPlant.fmu has mass_factor[1..1]"),
    ("variants[5].controller.lambda", "lambda is Real, got boolean True"),
]


@pytest.mark.parametrize("text, expected", [(STRUCTURAL, STRUCTURAL_PROBLEMS), (NAMES, NAME_PROBLEMS)],
                         ids=["structure", "names"])
def test_bad_scenario_lists_every_problem_with_its_location_and_runs_nothing(toy, tmp_path, text, expected):
    path = tmp_path / "bad.toml"
    path.write_text(text.format(fmus=toy.as_posix()))
    with pytest.raises(ScenarioError) as info:
        parse_scenario(path.read_text(), path)
    got = [(p.key, p.message) for p in info.value.problems]
    for key, message in expected:
        assert any(k == key and message in m for k, m in got), (key, message, got)
    assert len(got) == len(expected), got
    out = tmp_path / "out"
    proc = robopid_run(path, "--out", out)
    assert proc.returncode == 2
    assert f"{len(expected)} problem(s) in scenario" in proc.stderr
    for key, message in expected:
        assert f"{path}: {key}: " in proc.stderr and message in proc.stderr
    assert not out.exists()  # rejected before anything ran


@pytest.mark.parametrize("text, where", [
    ("[experiment\nstop = 1", "invalid TOML"),
    ("import os\nos.system('touch PWNED')", "invalid TOML"),
    ('[experiment]\nstop = 1.0\nstep = 0.1\n[components.p]\nfmu = "x.fmu"\n[components.p.parameters]\n'
     'k = {a = 1}', "components.p.parameters.k: expected a number, boolean, string or array, got table"),
])
def test_scenario_files_are_toml_data_never_code(tmp_path, text, where):
    path = tmp_path / "code.toml"
    path.write_text(text)
    proc = robopid_run(path, "--out", tmp_path / "out", cwd=tmp_path)
    assert proc.returncode == 2 and where in proc.stderr, proc.stderr
    assert not (tmp_path / "PWNED").exists()


# --- fault injection: a failing variant, an FMU error mid-run, a crash -----------------------------

def test_failing_variants_do_not_lose_the_others(toy, tmp_path):
    path = write(tmp_path, toy, [("a", {"plant.mass_factor": [1.0]}),
                                 ("midrun", {"plant.fail_at_s": 0.5}),
                                 ("crash", {"plant.mass_factor": [-1.0]}),
                                 ("c", {"plant.mass_factor": [2.0]})])
    out = tmp_path / "out"
    scratch = tmp_path / "tmp"  # every temporary folder of the run, also of the crashed child, goes here
    scratch.mkdir()
    proc = robopid_run(path, "--out", out, env=dict(os.environ, TMPDIR=str(scratch)))
    assert proc.returncode == 1, proc.stderr
    assert list(scratch.iterdir()) == []  # the crashed child's FMU extractions included
    assert "variant 'midrun' failed: CosimError at t = 0.5 s" in proc.stderr
    assert "injected fault at t = 0.5" in proc.stderr  # the FMU's own log message, passed on
    assert "variant 'crash' failed: ProcessDied" in proc.stderr and "exited with code 3" in proc.stderr
    assert variants_in(out / "results.csv") == ["a", "c"]
    assert len(rows_of(out / "results.csv", "a")) == len(rows_of(out / "results.csv", "c")) == 201
    summary = (out / "summary.md").read_text()
    assert summary.count("**FAILED**") == 2 and "## Failures" in summary
    assert "- `midrun`: CosimError at t = 0.5 s" in summary and "- `crash`: ProcessDied" in summary
    # one line per failure, the FMU's own message on it (pythonfmu's traceback text flattened)
    line = next(ln for ln in summary.splitlines() if ln.startswith("- `midrun`: CosimError"))
    assert "RuntimeError('injected fault at t = 0.5')" in line
    # what was kept of the FMU error mid-run: its rows before the failure, in partial.csv only
    assert variants_in(out / "partial.csv") == ["midrun"]
    times = [float(line.split(",")[1]) for line in rows_of(out / "partial.csv", "midrun")]
    np.testing.assert_allclose(times, 0.01 * np.arange(len(times)), atol=1e-12)
    assert times[-1] == 0.5 and len(times) == 51  # recorded up to the start of the failing step
    assert "partial.csv" in summary
    # the completed variants are exactly what a clean run of them alone gives
    clean = write(tmp_path, toy, [("a", {"plant.mass_factor": [1.0]}), ("c", {"plant.mass_factor": [2.0]})],
                  name="clean.toml")
    assert robopid_run(clean, "--out", tmp_path / "clean").returncode == 0
    assert (tmp_path / "clean" / "results.csv").read_bytes() == (out / "results.csv").read_bytes()
    assert not (tmp_path / "clean" / "partial.csv").exists()


# --- SIGINT and --resume -----------------------------------------------------------------------------

def _wait_for(predicate, proc, timeout_s=120.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def _fmus_loaded(scratch, count=2) -> bool:
    """True once the running variant processes (their folders under ``scratch``) have extracted
    ``count`` FMUs in all: they step next. On a loaded machine a variant process's imports alone
    can take seconds, so a child that exists may not have recorded anything yet."""
    return len(list(Path(scratch).glob("robopid-variant-*/robopid_*"))) >= count


def _interrupt(proc, signal_number, wait_s, ready=None, before=None):
    """Wait for ``ready()`` (if given) and ``wait_s`` s, call ``before()``, send ``signal_number``
    to ``proc``; returns (stdout, stderr). ``proc`` is never left running."""
    try:
        if ready is not None:
            assert _wait_for(ready, proc), proc.communicate()
        time.sleep(wait_s)
        if before is not None:
            before()
        proc.send_signal(signal_number)
        return proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()


def _children_of_run(tmp):
    """Processes still running a variant job of this test (their job file is under ``tmp``)."""
    import psutil

    found = []
    for process in psutil.process_iter(["cmdline"]):
        try:
            if any(str(tmp) in part for part in (process.info["cmdline"] or [])):
                found.append(process.pid)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return found


@pytest.mark.parametrize("signal_number, code, name", [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")])
def test_a_signal_keeps_completed_variants_the_partial_one_and_nothing_else_and_resume_skips_them(
        toy, tmp_path, signal_number, code, name):
    specs = [("a", {"plant.mass_factor": [1.0]}), ("b", {"plant.mass_factor": [2.0]}),
             ("slow", {"plant.slow": 1.0}), ("d", {"plant.mass_factor": [3.0]})]
    path = write(tmp_path, toy, specs)
    out = tmp_path / "out"
    scratch = tmp_path / "tmp"  # the run's temporary folders go here: checked empty afterwards
    scratch.mkdir()
    env = dict(os.environ, ROBOPID_TOY_DELAY_S="0.05", TMPDIR=str(scratch))  # the slow variant takes 10 s
    proc = subprocess.Popen([sys.executable, "-m", "robopid.cli", "run", str(path), "--out", str(out),
                             "--no-progress", "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    def child_running():
        assert _children_of_run(scratch), "the variant process should be running now"

    stdout, stderr = _interrupt(proc, signal_number, wait_s=1.0, before=child_running,  # inside the slow variant
                                ready=lambda: len(list((out / "variants").glob("*.csv"))) >= 2
                                and _fmus_loaded(scratch))
    assert proc.returncode == code, stderr
    assert f"interrupted ({name}) during variant 'slow'" in stderr and "Traceback" not in stderr
    assert variants_in(out / "results.csv") == ["a", "b"]  # the interrupted variant's rows are excluded
    assert variants_in(out / "partial.csv") == ["slow"]  # ... and kept apart
    assert 1 < len(rows_of(out / "partial.csv", "slow")) < 200  # some rows, not the whole variant (timing: a loaded machine records fewer)
    assert not list(out.glob(".*.tmp")) and not (out / ".robopid.lock").exists()
    assert list(scratch.iterdir()) == [] and _children_of_run(scratch) == []  # no folder, no process left
    summary = (out / "summary.md").read_text()
    assert f"**INTERRUPTED** ({name}) during variant `slow`" in summary
    assert "recorded before the signal are in `partial.csv`" in summary and "Missing: `slow`, `d`" in summary
    assert "- `d`: no overrides" not in summary and "`d`: plant.mass_factor[1] = 3.0 — not run (interrupted)" in summary
    kept = {lab: rows_of(out / "results.csv", lab) for lab in ("a", "b")}

    # --resume: a and b are kept (named on stderr and in the summary), slow and d are run
    again = robopid_run(path, "--out", out, "--resume", env=dict(os.environ, ROBOPID_TOY_DELAY_S="0"))
    assert again.returncode == 0, again.stderr
    for lab in ("a", "b"):
        assert f"variant '{lab}' already completed in {out} (--resume): skipped" in again.stderr
    assert "'slow' already" not in again.stderr and "'d' already" not in again.stderr
    assert variants_in(out / "results.csv") == ["a", "b", "slow", "d"]
    for lab in ("a", "b"):
        assert rows_of(out / "results.csv", lab) == kept[lab]
    summary = (out / "summary.md").read_text()
    assert "Resumed (`--resume`): 2 variant(s) kept from the previous run, not re-run: `a`, `b`" in summary
    assert "completed (previous run, resumed)" in summary and "INTERRUPTED" not in summary


def test_keyboard_interrupt_in_process_keeps_completed(toy, tmp_path, monkeypatch):
    """The same contract without subprocesses: run_scenario returns a report with exit code 130."""
    import robopid.runs.executors as executors
    from robopid.cosim.recorders import Results

    calls = []

    def fake(job, progress):
        calls.append(job["label"])
        if job["label"] == "b":
            raise KeyboardInterrupt
        names = job["record"]
        t = np.arange(3) * 0.01
        return Results(t, names, np.zeros((3, len(names))))

    monkeypatch.setattr(executors, "simulate_isolated", fake)
    path = write(tmp_path, toy, [("a", {}), ("b", {}), ("c", {})])
    report = run_scenario(path, tmp_path / "out", progress=False, workers=1)
    assert calls == ["a", "b"] and report.interrupted == "b" and report.exit_code == 130
    assert report.completed == ("a",) and variants_in(tmp_path / "out" / "results.csv") == ["a"]


# --- atomic writes -------------------------------------------------------------------------------------

def test_interrupted_results_write_leaves_the_old_file_intact(toy, tmp_path, monkeypatch):
    import robopid.results.files as recorders
    import robopid.runs.store as store
    from robopid.results import Results, write_results_csv

    target = tmp_path / "results.csv"
    runs = [(lab, Results(np.arange(1000) * 0.01, ["p.q[1]"], np.full((1000, 1), k))) for k, lab in
            enumerate(("a", "b", "c"))]
    write_results_csv(target, runs[:1])
    before = target.read_bytes()
    real = recorders.format_block
    written = []

    def failing(label, results):
        if written:
            raise OSError(28, "No space left on device (injected)")
        written.append(label)
        return real(label, results)

    monkeypatch.setattr(recorders, "format_block", failing)
    with pytest.raises(OSError, match="injected"):
        write_results_csv(target, runs)
    assert target.read_bytes() == before  # the old complete file, not a truncated new one
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]  # no temp file left
    monkeypatch.setattr(recorders, "format_block", lambda label, r: (_ for _ in ()).throw(KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        write_results_csv(tmp_path / "fresh.csv", runs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]  # no file with the final name

    # and in a run: a writer failing on the second variant keeps the first variant's file
    path = write(tmp_path, toy, [("a", {}), ("b", {})], stop=0.1)
    calls = []
    real_write = store.write_results_csv

    def write_once(p, items):
        calls.append(len(items))
        if len(calls) == 2:
            raise OSError(28, "No space left on device (injected)")
        return real_write(p, items)

    monkeypatch.setattr(recorders, "format_block", real)
    monkeypatch.setattr(store, "write_results_csv", write_once)
    with pytest.raises(OSError, match="injected"):
        run_scenario(path, tmp_path / "out", progress=False, workers=1)
    assert variants_in(tmp_path / "out" / "variants" / "001-a.csv") == ["a"]
    assert not list((tmp_path / "out").rglob(".*.tmp"))


# --- determinism -----------------------------------------------------------------------------------------

def test_seeded_noise_run_twice_is_byte_identical(toy, tmp_path):
    specs = [("lambda=0.5", {"controller.lambda": 0.5}), ("lambda=0.1", {"controller.lambda": 0.1})]
    path = write(tmp_path, toy, specs, noise=11)
    first = run_scenario(path, tmp_path / "one", progress=False)
    second = run_scenario(path, tmp_path / "two", progress=False)
    assert first.exit_code == second.exit_code == 0
    one, two = (tmp_path / "one" / "results.csv").read_bytes(), (tmp_path / "two" / "results.csv").read_bytes()
    assert one == two
    # the noise is really in it: another seed changes the torques, no noise is different again
    other = write(tmp_path, toy, specs, noise=12, name="other.toml")
    run_scenario(other, tmp_path / "other", progress=False)
    quiet = write(tmp_path, toy, specs, name="quiet.toml")
    run_scenario(quiet, tmp_path / "quiet", progress=False)
    assert len({one, (tmp_path / "other" / "results.csv").read_bytes(),
                (tmp_path / "quiet" / "results.csv").read_bytes()}) == 3


def test_resume_never_takes_results_of_another_scenario_version(toy, tmp_path):
    """A run whose variants all fail leaves the older results.csv *and its stamp*: --resume then refuses."""
    first = write(tmp_path, toy, [("a", {})], stop=0.1)
    assert run_scenario(first, tmp_path / "out", progress=False).exit_code == 0
    before = (tmp_path / "out" / "results.csv").read_bytes()
    first.write_text(first.read_text() + '"plant.fail_at_s" = 0.0\n')  # same file, new content: a fails now
    failed = run_scenario(first, tmp_path / "out", progress=False)
    assert failed.exit_code == 1 and failed.completed == ()
    assert (tmp_path / "out" / "results.csv").read_bytes() == before  # untouched, still the old version's
    with pytest.raises(ScenarioError, match="cannot resume"):
        run_scenario(first, tmp_path / "out", progress=False, resume=True)


def test_ctrl_c_in_a_terminal_signals_the_whole_process_group(toy, tmp_path):
    """Ctrl-C reaches robopid run *and* its variant process: same outcome (130, completed variants kept)."""
    path = write(tmp_path, toy, [("a", {}), ("slow", {"plant.slow": 1.0})])
    out = tmp_path / "out"
    env = dict(os.environ, ROBOPID_TOY_DELAY_S="0.05")
    proc = subprocess.Popen([sys.executable, "-m", "robopid.cli", "run", str(path), "--out", str(out),
                             "--no-progress", "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    try:
        assert _wait_for(lambda: (out / "variants").is_dir() and any((out / "variants").glob("*.csv")), proc), \
            proc.communicate()
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)  # what the terminal does: the whole foreground group
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr
    assert "interrupted (SIGINT) during variant 'slow'" in stderr and "Traceback" not in stderr
    assert variants_in(out / "results.csv") == ["a"]
    assert "**INTERRUPTED**" in (out / "summary.md").read_text()


def test_unwritable_output_is_one_line_and_exit_1(toy, tmp_path):
    path = write(tmp_path, toy, [("a", {})], stop=0.1)
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("a file where the output directory should be")
    proc = robopid_run(path, "--out", blocker / "out")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert f"robopid run: cannot write the results: " in proc.stderr and "not_a_dir" in proc.stderr


# -- absurd experiment settings and memory (docs/reliability.md "Bounded work and memory") -------
EXPERIMENT = """
[components.plant]
fmu = "{fmus}/RelPlant.fmu"
[components.controller]
fmu = "{fmus}/RelController.fmu"
[experiment]
{experiment}
[record]
variables = ["plant.q"]
{record}
"""


@pytest.mark.parametrize("experiment, key, message", [
    ("stop = inf\nstep = 0.1", "experiment.stop", "must be a finite number of seconds, got inf"),
    ("stop = 1.0\nstep = nan", "experiment.step", "must be a finite number of seconds, got nan"),
    ("start = -inf\nstop = 1.0\nstep = 0.1", "experiment.start", "must be a finite number of seconds, got -inf"),
    ("stop = 1e6\nstep = 1e-9", "experiment.step", "would allocate about"),
])
def test_absurd_experiment_settings_are_refused_with_the_key_named(toy, tmp_path, experiment, key, message):
    path = tmp_path / "absurd.toml"
    path.write_text(EXPERIMENT.format(fmus=toy.as_posix(), experiment=experiment, record=""))
    with pytest.raises(ScenarioError) as info:
        parse_scenario(path.read_text(), path)
    got = [(p.key, p.message) for p in info.value.problems]
    assert any(k == key and message in m for k, m in got), got
    proc = robopid_run(path, "--out", tmp_path / "out")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and message in proc.stderr


def test_the_memory_limit_is_the_users_to_change(toy, tmp_path):
    """1e7 steps recorded every step: about 0.4 GB up front. Refused under a 100 MB limit, with
    what to change; recording every 1000th step fits."""
    path = tmp_path / "long.toml"
    path.write_text(EXPERIMENT.format(fmus=toy.as_posix(), experiment="stop = 1e4\nstep = 1e-3", record=""))
    proc = robopid_run(path, "--out", tmp_path / "out", "--max-memory-mb", "100")
    assert proc.returncode == 2, proc.stderr
    assert "would allocate about" in proc.stderr and "more than the limit of 0.0977 GiB" in proc.stderr
    assert "record every more steps" in proc.stderr and "--max-memory-mb" in proc.stderr
    assert not (tmp_path / "out").exists()
    from robopid.cosim.master import estimate_run_memory

    assert estimate_run_memory(10**7, 3, 1000) < 100 * 2**20 < estimate_run_memory(10**7, 3, 1)


def test_the_master_refuses_before_allocating_and_never_builds_per_step_lists(toy):
    import tracemalloc

    from robopid.cosim import simulate
    from robopid.cosim.errors import ExperimentError
    from robopid.cosim.master import Component, Experiment, System

    system = System([Component("plant", toy / "RelPlant.fmu")], [])
    tracemalloc.start()
    with pytest.raises(ExperimentError, match=r"1e\+09 steps|1000000000 steps"):
        simulate(system, Experiment(0.0, 1e6, 1e-3), record=["plant.q[1]"], max_memory_bytes=2**30)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50 * 2**20  # refused before the 8 GB of the time grid (and no list of 1e9 ints)


def test_labels_with_pipes_and_newlines_keep_summary_tables_whole_and_files_get_the_umask_mode(toy, tmp_path):
    from robopid.files import default_file_mode

    path = write(tmp_path, toy, [("a|b", {"plant.mass_factor": [1.0]}), ("two\\nlines", {"plant.mass_factor": [1.1]})],
                 stop=0.5)
    out = tmp_path / "out"
    proc = robopid_run(path, "--out", out)
    assert proc.returncode == 0, proc.stderr
    summary = (out / "summary.md").read_text()
    assert "two\nlines" not in summary and "two\\nlines" in summary
    lines = summary.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| variant | joint |"))
    table = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        table.append(line)
    assert len(table) == 2 + 2  # header, separator, one joint x two variants
    columns = {len(re.findall(r"(?<!\\)\|", line)) for line in table}
    assert len(columns) == 1, table  # every row of the metrics table has the header's cell count
    assert any(line.startswith("| a\\|b |") for line in table) and any("| two\\nlines |" in line for line in table)
    for name in ("summary.md", "results.csv"):
        assert (out / name).stat().st_mode & 0o777 == default_file_mode(), name


@pytest.mark.parametrize("signal_number, code, name", [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")])
def test_a_signal_during_an_ssp_run_keeps_the_rows_and_is_no_fmu_failure(toy, tmp_path, signal_number, code, name):
    path = write(tmp_path, toy, [("slow", {"plant.slow": 1.0})])
    archive = tmp_path / "slow.ssp"
    exported = run_process([sys.executable, "-m", "robopid.cli", "export-ssp", path, archive], timeout=300)
    assert exported.returncode == 0, exported.stderr
    out, scratch = tmp_path / "out", tmp_path / "tmp"
    scratch.mkdir()
    env = dict(os.environ, ROBOPID_TOY_DELAY_S="0.05", TMPDIR=str(scratch))
    proc = subprocess.Popen([sys.executable, "-m", "robopid.cli", "run", str(archive), "--out", str(out),
                             "--no-progress", "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    def child_running():  # the archive's variant runs in an isolated process, like a scenario's
        assert _children_of_run(scratch), "the variant process should be running now"

    stdout, stderr = _interrupt(proc, signal_number, wait_s=3.0, before=child_running,  # loading, then some of 200 slow steps
                                ready=lambda: bool(_children_of_run(scratch)) and _fmus_loaded(scratch))
    assert proc.returncode == code, stderr
    assert f"interrupted ({name}); the rows recorded so far are in {out / 'partial.csv'}" in stderr
    assert "Traceback" not in stderr and "fmi2" not in stderr and "Fatal" not in stderr
    assert variants_in(out / "partial.csv") == ["slow"] and not (out / "results.csv").exists()
    assert not list(out.glob(".*.tmp")) and not (out / ".robopid.lock").exists()
    assert list(scratch.iterdir()) == []  # the archive's and the FMUs' extraction folders are gone
    assert _children_of_run(scratch) == []  # and the variant process
    assert not (out / "variants").exists() or not list((out / "variants").iterdir())  # nothing completed
    summary = (out / "summary.md").read_text()
    assert f"`slow`: **INTERRUPTED** ({name})" in summary and "are in `partial.csv`" in summary
    assert "missing: t >" in summary


def test_an_ssp_run_failing_in_its_variant_process_keeps_the_rows_and_says_why(toy, tmp_path):
    """An FMU error in the archive's variant process: exit 1, the message, rows in partial.csv; the
    master refusing the run (memory limit) in that process: exit 2, bad input. No temp folder left."""
    path = write(tmp_path, toy, [("midrun", {"plant.fail_at_s": 0.5})])
    archive = tmp_path / "midrun.ssp"
    exported = run_process([sys.executable, "-m", "robopid.cli", "export-ssp", path, archive], timeout=300)
    assert exported.returncode == 0, exported.stderr
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = dict(os.environ, TMPDIR=str(scratch))
    out = tmp_path / "out"
    proc = robopid_run(archive, "--out", out, env=env)
    assert proc.returncode == 1, proc.stderr
    assert "injected fault at t = 0.5" in proc.stderr and "Traceback" not in proc.stderr
    assert variants_in(out / "partial.csv") == ["midrun"] and not (out / "results.csv").exists()
    assert 40 <= len(rows_of(out / "partial.csv", "midrun")) <= 51  # t = 0 ... 0.5 s at h = 0.01 s
    assert "`midrun`: **FAILED**" in (out / "summary.md").read_text()
    assert list(scratch.iterdir()) == []
    proc = robopid_run(archive, "--out", tmp_path / "small", "--max-memory-mb", "0.001", env=env)
    assert proc.returncode == 2, proc.stderr
    assert "would allocate about" in proc.stderr and "--max-memory-mb" in proc.stderr
    assert list(scratch.iterdir()) == []


def test_a_real_sigint_in_an_in_process_run_is_an_interruption_not_an_fmu_failure(toy, tmp_path):
    specs = [("a", {"plant.mass_factor": [1.0]}), ("slow", {"plant.slow": 1.0}), ("d", {"plant.mass_factor": [3.0]})]
    path = write(tmp_path, toy, specs)
    out = tmp_path / "out"
    code = ("import json, sys; from robopid.runs import run_scenario; "
            "r = run_scenario(sys.argv[1], sys.argv[2], progress=False, isolate=False); "
            "print('REPORT=' + json.dumps({'interrupted': r.interrupted, 'by': r.interrupted_by, 'code': r.exit_code, "
            "'failures': dict(r.failures), 'completed': list(r.completed)}))")
    env = dict(os.environ, ROBOPID_TOY_DELAY_S="0.05")
    proc = subprocess.Popen([sys.executable, "-c", code, str(path), str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    stdout, stderr = _interrupt(proc, signal.SIGINT, wait_s=1.0,
                                ready=lambda: len(list((out / "variants").glob("*.csv"))) >= 1)
    report = json.loads(next(line for line in stdout.splitlines() if line.startswith("REPORT="))[len("REPORT="):])
    assert report == {"interrupted": "slow", "by": "SIGINT", "code": 130, "failures": {}, "completed": ["a"]}, stderr
    assert variants_in(out / "partial.csv") == ["slow"]


def test_resume_checks_each_variant_and_never_tracebacks_on_a_corrupted_file(toy, tmp_path):
    specs = [("a", {"plant.mass_factor": [1.0]}), ("b", {"plant.mass_factor": [2.0]})]
    path = write(tmp_path, toy, specs, stop=0.5)
    out = tmp_path / "out"
    assert robopid_run(path, "--out", out).returncode == 0
    results = out / "results.csv"
    good = results.read_text()
    variant_a = out / "variants" / "001-a.csv"  # what --resume reads: each variant's own file
    good_a = variant_a.read_text()
    # one value of 'a' changed: 'a' runs again, 'b' is kept
    lines = good_a.splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("a,") and i > 3)
    fields = lines[k].split(",")
    fields[-1] = repr(float(fields[-1]) + 1.0)
    lines[k] = ",".join(fields)
    variant_a.write_text("\n".join(lines) + "\n")
    again = robopid_run(path, "--out", out, "--resume")
    assert again.returncode == 0, again.stderr
    assert "variant 'a' in" in again.stderr and "does not match the rows and checksum" in again.stderr
    assert "variant 'b' already completed" in again.stderr
    assert results.read_text() == good and variant_a.read_text() == good_a  # 'a' recomputed exactly
    # a truncated, garbled file: that variant again, no traceback
    variant_a.write_text(good_a[: len(good_a) // 2] + "\n\x00garbage,not,numbers\n")
    again = robopid_run(path, "--out", out, "--resume")
    assert again.returncode == 0 and "Traceback" not in again.stderr, again.stderr
    assert "cannot be read" in again.stderr or "does not match" in again.stderr
    assert results.read_text() == good


def test_an_output_folder_in_use_is_refused_and_a_killed_run_leaves_no_stuck_lock(toy, tmp_path):
    path = write(tmp_path, toy, [("a", {"plant.mass_factor": [1.0]})], stop=0.2)
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from robopid.files import folder_lock; "
                               "lock = folder_lock(sys.argv[1]).__enter__(); print('locked', flush=True); time.sleep(60)",
                               str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        busy = robopid_run(path, "--out", out)
        assert busy.returncode == 2
        assert f"is in use by another robopid run (process {holder.pid})" in busy.stderr
        holder.kill()  # a crash: nothing releases the lock but the kernel
        holder.wait()
    finally:
        if holder.poll() is None:
            holder.kill()
    after = robopid_run(path, "--out", out)
    assert after.returncode == 0, after.stderr
    assert not (out / ".robopid.lock").exists()
