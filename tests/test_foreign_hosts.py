"""The FMUs in hosts that are not Python (docs/tool-import.md, "Hosts without Python").

* A small C host of our own (``tests/c_host/fmi2_host.c``, compiled here with the machine's C
  compiler) started with an empty environment (only PATH and HOME): the status shim starts
  Python itself from the FMU's record, the closed loop follows the analytic response and equals
  our master's run bit for bit.
* Exit: 40 runs (``$ROBOPID_TEST_EXIT_RUNS``, 100 for the documented figure) of plant,
  controller and the SSP's stimuli FMU, half of them exiting without freeing anything: every one
  exits with status 0.
* Re-instantiation: 50 instantiate-run-free cycles of plant and controller in one C process and
  in one fmpy process equal a fresh process's run; two live instances stay independent.
* Another Python: ``robopid fmu-env`` points a copy of the FMU at a second installation (a venv
  of another interpreter where there is one); the C host then runs in that Python.
* libcosim, the Open Simulation Platform's C++ engine: the exported paper_fig6 archive runs in
  it with its parameters, through libcosimpy and from plain C with an empty environment.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from child import run_process, run_python

pytestmark = pytest.mark.fmu

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
FIG6 = ROOT / "scenarios" / "paper_fig6.toml"
#: The environment of a host started from a desktop or a service: nothing Python-related.
EMPTY_ENV = {"PATH": "/usr/bin:/bin", "HOME": str(Path.home())}
Q0 = (0.0, math.pi / 4, 0.0)
Q_REF = 1.0
STEP_S = 1e-3


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


@pytest.fixture(scope="session")
def hosts(tmp_path_factory) -> dict:
    """{"fmi2": path, "cosim": path}: the two C hosts, compiled once per session."""
    compiler = _compiler()
    if compiler is None:
        pytest.skip("no C compiler (cc, gcc or clang) to build the plain C test hosts")
    out = tmp_path_factory.mktemp("c_hosts")
    built = {}
    for key, source in (("fmi2", "fmi2_host.c"), ("cosim", "cosim_ssp_host.c")):
        exe = out / key
        proc = subprocess.run([compiler, "-O2", "-Wall", "-o", str(exe), str(HERE / "c_host" / source), "-ldl"],
                              capture_output=True, text=True)
        assert proc.returncode == 0, f"compiling {source} failed:\n{proc.stderr}"
        built[key] = exe
    return built


@dataclass(frozen=True)
class Extracted:
    dir: Path
    identifier: str
    guid: str
    vr: dict

    def load(self, label: str) -> str:
        return f"load {label} {self.dir} {self.identifier} {self.guid}"


def _extract(fmu: Path, dest: Path) -> Extracted:
    from fmpy import read_model_description

    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(dest)
    md = read_model_description(str(fmu))
    return Extracted(dest, md.coSimulation.modelIdentifier, md.guid,
                     {v.name: v.valueReference for v in md.modelVariables})


@pytest.fixture(scope="session")
def arm(neuroarm3_fmus, tmp_path_factory) -> dict:
    """The NeuroArm3 plant and controller FMUs of this session, extracted: {"plant", "controller"}."""
    out = tmp_path_factory.mktemp("arm_extracted")
    return {kind: _extract(neuroarm3_fmus[kind], out / kind) for kind in ("plant", "controller")}


@pytest.fixture(scope="session")
def fig6_ssp(neuroarm3_fmus, tmp_path_factory) -> Path:
    """paper_fig6 (λ = 0.1 s, 1 N.m on joint 1 at 2 s), nominal variant, exported with this session's FMUs."""
    from robopid.interop.ssp import export_ssp

    work = tmp_path_factory.mktemp("fig6")
    text = FIG6.read_text()
    for kind in ("plant", "controller"):
        text = text.replace(f'"../fmus/NeuroArm3{kind.title()}.fmu"', f'"{neuroarm3_fmus[kind]}"')
    assert str(neuroarm3_fmus["plant"]) in text, "paper_fig6.toml no longer names ../fmus/NeuroArm3Plant.fmu"
    scenario = work / "paper_fig6.toml"
    scenario.write_text(text)
    return export_ssp(scenario, work / "paper_fig6.ssp", variant="nominal")


def _loop(arm: dict, plant: str = "plant", controller: str = "controller", steps: int = 200,
          mass_factor: float = 1.0, lam: float = 0.5, free: bool = True, log: bool = False) -> list:
    """Plan lines: instantiate, parameterize, initialize, connect, run and free one closed loop."""
    p, c = arm["plant"], arm["controller"]
    lines = [f"instantiate {plant}" + (" log" if log else ""), f"instantiate {controller}" + (" log" if log else "")]
    lines += [f"setreal {plant} {p.vr[f'q0[{i + 1}]']} {q!r}" for i, q in enumerate(Q0)]
    lines += [f"setreal {plant} {p.vr[f'mass_factor[{i}]']} {mass_factor!r}" for i in (1, 2, 3)]
    lines += [f"setreal {controller} {c.vr['lambda']} {lam!r}"]
    lines += [f"setreal {controller} {c.vr[f'q_ref[{i}]']} {Q_REF!r}" for i in (1, 2, 3)]
    lines += [f"setup {plant} 0 {steps * STEP_S!r}", f"setup {controller} 0 {steps * STEP_S!r}"]
    for name in ("q", "qd"):
        lines += [f"connect {plant} {p.vr[f'{name}[{i}]']} {controller} {c.vr[f'{name}[{i}]']}" for i in (1, 2, 3)]
    lines += [f"connect {controller} {c.vr[f'tau[{i}]']} {plant} {p.vr[f'tau[{i}]']}" for i in (1, 2, 3)]
    lines += ["propagate", f"start {plant}", f"start {controller}"]
    lines += [f"record {plant} {p.vr[f'q[{i}]']}" for i in (1, 2, 3)]
    lines += [f"run {STEP_S!r} {steps}"]
    if free:
        lines += [f"free {controller}", f"free {plant}"]
    return lines


@dataclass
class HostRun:
    returncode: int
    stdout: str
    stderr: str

    def rows(self) -> np.ndarray:
        return np.array([[float(x) for x in line.split()[1:]] for line in self.stdout.splitlines()
                         if line.startswith("row ")])

    def instantiation_s(self) -> list:
        return [float(line.split()[2]) for line in self.stdout.splitlines() if line.startswith("instantiated ")]


def _host(exe: Path, plan: list, work: Path, env: dict | None = None, timeout: float = 600) -> HostRun:
    work.mkdir(parents=True, exist_ok=True)
    plan_file = work / "plan.txt"
    plan_file.write_text("\n".join(plan) + "\n")
    proc = run_process([exe, plan_file], timeout=timeout, env=EMPTY_ENV if env is None else env)
    return HostRun(proc.returncode, proc.stdout, proc.stderr)


def _analytic_step(t: np.ndarray, lam: float) -> np.ndarray:
    """Unit-step response of (λs/4 + 1)/(λs + 1)⁴ (the ideal λ-tuned loop, eq 25)."""
    from scipy import signal

    system = signal.lti([lam / 4, 1.0], np.poly1d([lam, 1.0]) ** 4)
    if t[0] == 0.0:
        return signal.step(system, T=t)[1]
    grid = np.concatenate(([0.0], t))  # scipy puts the step at the grid's first point: t = 0
    return signal.step(system, T=grid)[1][1:]


def _loads(arm, *labels) -> list:
    return [arm[kind].load(label) for kind, label in labels]


# ----------------------------------------------------------------------------- 1. no set-up


def test_a_c_host_with_an_empty_environment_runs_the_closed_loop(hosts, arm, neuroarm3_fmus, simulate_isolated,
                                                                 tmp_path):
    steps = 3000
    plan = _loads(arm, ("plant", "plant"), ("controller", "controller")) + _loop(arm, steps=steps)
    run = _host(hosts["fmi2"], plan, tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.rstrip().endswith("done")
    rows = run.rows()
    assert rows.shape == (steps + 1, 4)
    t, q = rows[:, 0], rows[:, 1:]
    # the computed-torque loop with the exact model is the analytic λ-loop, up to the O(h) coupling delay
    y = _analytic_step(t, 0.5)
    for j in range(3):
        step = Q_REF - Q0[j]
        error = np.max(np.abs(q[:, j] - (Q0[j] + step * y))) / abs(step)
        assert error < 0.01, f"joint {j + 1}: {100 * error:.3f} % of the step off the analytic response"
    assert q[-1, 0] > 0.8  # it moved (0.87 rad at 3 s for λ = 0.5 s): not a loop at rest
    # and it is the run of our own master (fmpy, in Python) under the same Jacobi coupling, bit for bit
    from robopid.cosim import simulate  # noqa: F401  (the child imports it)
    from robopid.cosim.algorithm import CouplingScheme
    from robopid.cosim.connections import Connection
    from robopid.cosim.master import Component, Experiment, System

    plant = Component("plant", neuroarm3_fmus["plant"], {f"q0[{i + 1}]": q for i, q in enumerate(Q0)}, {})
    controller = Component("controller", neuroarm3_fmus["controller"], {"lambda": 0.5},
                           {f"q_ref[{i}]": Q_REF for i in (1, 2, 3)})
    connections = [Connection.between(f"plant.{n}[{i}]", f"controller.{n}[{i}]") for n in ("q", "qd") for i in (1, 2, 3)]
    connections += [Connection.between(f"controller.tau[{i}]", f"plant.tau[{i}]") for i in (1, 2, 3)]
    ours = simulate_isolated(System([plant, controller], connections),
                             Experiment(0.0, steps * STEP_S, STEP_S, CouplingScheme.JACOBI),
                             record=[f"plant.q[{i}]" for i in (1, 2, 3)])
    reference = np.column_stack([ours[f"plant.q[{i}]"] for i in (1, 2, 3)])
    assert np.max(np.abs(reference - q)) == 0.0


def _failed_instantiation(run: HostRun) -> str:
    assert run.returncode == 2, f"expected a refused fmi2Instantiate, got exit {run.returncode}:\n{run.stderr[-2000:]}"
    assert "fmi2Instantiate of plant returned NULL" in run.stderr
    logs = [line for line in run.stderr.splitlines() if line.startswith("log ")]
    assert len(logs) == 1, logs
    return logs[0]


def test_without_a_usable_python_instantiation_fails_with_one_message(hosts, arm, tmp_path):
    plan = [arm["plant"].load("plant"), "instantiate plant"]
    # an explicit record that does not exist: named, with the fix
    env = {**EMPTY_ENV, "ROBOPID_FMU_PYTHON": str(tmp_path / "missing.cfg")}
    message = _failed_instantiation(_host(hosts["fmi2"], plan, tmp_path / "a", env))
    assert "no Python" in message and "$ROBOPID_FMU_PYTHON" in message and "missing.cfg (no such file)" in message
    assert "robopid fmu-env" in message
    # a per-user record that points at a library that is not there: that record and library named
    config = tmp_path / "config"
    (config / "robopid").mkdir(parents=True)
    record = (arm["plant"].dir / "resources" / "robopid_python.cfg").read_text()
    library = next(line.split("=", 1)[1].strip() for line in record.splitlines() if line.startswith("library"))
    (config / "robopid" / "fmu-python.cfg").write_text(record.replace(library, "/nonexistent/libpython3.so.1.0"))
    env = {**EMPTY_ENV, "XDG_CONFIG_HOME": str(config)}
    message = _failed_instantiation(_host(hosts["fmi2"], plan, tmp_path / "b", env))
    assert "the per-user record" in message and str(config / "robopid" / "fmu-python.cfg") in message
    assert "/nonexistent/libpython3.so.1.0" in message
    # a record whose home has no standard library: refused before Python could abort the host
    home = next(line.split("=", 1)[1].strip() for line in record.splitlines() if line.startswith("home"))
    (config / "robopid" / "fmu-python.cfg").write_text(record.replace(f"home = {home}", f"home = {tmp_path}"))
    message = _failed_instantiation(_host(hosts["fmi2"], plan, tmp_path / "c", env))
    assert "no standard library under its home" in message and "encodings" in message


# ----------------------------------------------------------------------------- 2. clean exit


#: Runs of the exit test. Measured with this C host and the shim compiled without its exit handler
#: (the atexit call removed): 40 of 40 runs aborted (SIGABRT), freeing or not; with plain fmpy about
#: one process in four did (docs/master.md). Even at that lower rate a regression passes N runs
#: unnoticed with probability 0.75^N: 1e-5 for 40 (0.3 % for each half alone, 20 freeing and 20
#: exiting without freeing). The 100 runs docs/tool-import.md quotes (2.5 times as long):
#: ROBOPID_TEST_EXIT_RUNS=100.
EXIT_RUNS = int(os.environ.get("ROBOPID_TEST_EXIT_RUNS", "40"))


def test_one_hundred_runs_exit_with_status_zero_also_without_freeing(hosts, arm, fig6_ssp, tmp_path):
    """EXIT_RUNS runs (default 40; the name keeps the documented 100-run check's), half freeing."""
    with zipfile.ZipFile(fig6_ssp) as archive:
        archive.extract("resources/RobopidStimuli.fmu", tmp_path)
    stimuli = _extract(tmp_path / "resources" / "RobopidStimuli.fmu", tmp_path / "stimuli")
    output = next(name for name in stimuli.vr if name.startswith("plant_tau_dist"))

    def plan(free: bool) -> list:
        lines = _loads(arm, ("plant", "plant"), ("controller", "controller")) + [stimuli.load("stimuli"),
                                                                                "instantiate stimuli",
                                                                                "setup stimuli 0 0.05"]
        loop = _loop(arm, steps=50, free=free)
        at = loop.index("propagate")
        loop[at:at] = [f"connect stimuli {stimuli.vr[output]} plant {arm['plant'].vr['tau_dist[1]']}", "start stimuli"]
        lines += loop
        return lines + (["free stimuli"] if free else ["exit 0"])

    runs = [(k, plan(free=k % 2 == 0)) for k in range(EXIT_RUNS)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda job: _host(hosts["fmi2"], job[1], tmp_path / f"run{job[0]}"), runs))
    aborts = [(k, r.returncode, r.stderr[-300:]) for (k, _), r in zip(runs, results) if r.returncode != 0]
    assert aborts == [], f"{len(aborts)} of {EXIT_RUNS} runs did not exit with 0: {aborts[:3]}"
    assert all(len(r.rows()) == 51 for r in results)
    assert all("done" in r.stdout for (k, _), r in zip(runs, results) if k % 2 == 0)


def test_instantiate_then_free_at_once_is_clean(hosts, arm, tmp_path):
    """A tool that probes an FMU (instantiate, free, nothing else), with logging on and off."""
    plan = _loads(arm, ("plant", "plant"), ("controller", "controller"))
    plan += ["instantiate plant log", "instantiate controller", "free plant", "free controller"] * 3
    run = _host(hosts["fmi2"], plan, tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    assert len(run.instantiation_s()) == 6 and run.stdout.rstrip().endswith("done")


# ----------------------------------------------------------------------------- 3. free, instantiate again


def test_fifty_cycles_in_one_c_process_equal_a_fresh_process(hosts, arm, tmp_path):
    loads = _loads(arm, ("plant", "plant"), ("controller", "controller"))
    fresh = _host(hosts["fmi2"], loads + _loop(arm), tmp_path / "fresh")
    assert fresh.returncode == 0, fresh.stderr[-2000:]
    plan = list(loads)
    for cycle in range(50):
        plan += _loop(arm)
        if cycle % 2 == 1:  # every other cycle also unloads the libraries and loads them again
            plan += ["unload plant", "unload controller"] + loads
    cycles = _host(hosts["fmi2"], plan, tmp_path / "cycles")
    assert cycles.returncode == 0, cycles.stderr[-2000:]
    rows = cycles.rows().reshape(50, 201, 4)
    reference = fresh.rows()
    assert all(np.array_equal(rows[k], reference) for k in range(50))
    assert reference[-1, 2] != Q0[1]  # the loop moved


_FMPY_CYCLES = textwrap.dedent("""
    import json, shutil, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    plant_fmu, controller_fmu, q0, cycles, steps, h = json.loads(sys.argv[1])
    paths = {"plant": plant_fmu, "controller": controller_fmu}
    md = {k: read_model_description(v) for k, v in paths.items()}
    vr = {k: {v.name: v.valueReference for v in m.modelVariables} for k, m in md.items()}
    runs = []
    for cycle in range(cycles):
        dirs = {k: extract(v) for k, v in paths.items()}      # as fmpy's simulate_fmu does, every time
        fmu = {}
        for k in ("plant", "controller"):
            fmu[k] = FMU2Slave(guid=md[k].guid, unzipDirectory=dirs[k],
                               modelIdentifier=md[k].coSimulation.modelIdentifier, instanceName=k)
            fmu[k].instantiate()
        p, c = fmu["plant"], fmu["controller"]
        p.setReal([vr["plant"]["q0[%d]" % i] for i in (1, 2, 3)], q0)
        c.setReal([vr["controller"]["lambda"]], [0.5])
        c.setReal([vr["controller"]["q_ref[%d]" % i] for i in (1, 2, 3)], [1.0, 1.0, 1.0])
        for s in (p, c):
            s.setupExperiment(startTime=0.0, stopTime=steps * h)
            s.enterInitializationMode()
        out = [vr["plant"][n] for n in ("q[1]", "q[2]", "q[3]", "qd[1]", "qd[2]", "qd[3]")]
        inp = [vr["controller"][n] for n in ("q[1]", "q[2]", "q[3]", "qd[1]", "qd[2]", "qd[3]")]
        tau_c = [vr["controller"]["tau[%d]" % i] for i in (1, 2, 3)]
        tau_p = [vr["plant"]["tau[%d]" % i] for i in (1, 2, 3)]
        c.setReal(inp, p.getReal(out)); p.setReal(tau_p, c.getReal(tau_c))
        for s in (p, c):
            s.exitInitializationMode()
        rows = [p.getReal(out[:3])]
        for k in range(steps):
            p.doStep(k * h, h); c.doStep(k * h, h)
            y, u = p.getReal(out), c.getReal(tau_c)
            c.setReal(inp, y); p.setReal(tau_p, u)
            rows.append(y[:3])
        runs.append(rows)
        for s in (c, p) if cycle % 2 else (p, c):
            s.terminate(); s.freeInstance()
        for d in dirs.values():
            shutil.rmtree(d, ignore_errors=True)
    print(json.dumps(runs))
""")


def test_fifty_cycles_in_one_fmpy_process_equal_a_fresh_c_host_run(hosts, arm, neuroarm3_fmus, tmp_path):
    fresh = _host(hosts["fmi2"], _loads(arm, ("plant", "plant"), ("controller", "controller")) + _loop(arm),
                  tmp_path / "fresh")
    assert fresh.returncode == 0, fresh.stderr[-2000:]
    args = json.dumps([str(neuroarm3_fmus["plant"]), str(neuroarm3_fmus["controller"]), list(Q0), 50, 200, STEP_S])
    proc = run_python(_FMPY_CYCLES, args, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = np.array(json.loads(proc.stdout.strip().splitlines()[-1]))
    assert runs.shape == (50, 201, 3)
    reference = fresh.rows()[:, 1:]  # an independent host, in another process
    assert all(np.array_equal(runs[k], reference) for k in range(50))


def test_two_live_instances_of_the_same_fmus_stay_independent(hosts, arm, tmp_path):
    loads = _loads(arm, ("plant", "plant"), ("controller", "controller"))
    alone = {m: _host(hosts["fmi2"], loads + _loop(arm, mass_factor=m), tmp_path / f"alone{m}") for m in (1.0, 1.3)}
    assert all(r.returncode == 0 for r in alone.values())
    # both loops in one process, instantiated and stepped interleaved, from the same two libraries
    one = _loop(arm, "plantA", "controllerA", mass_factor=1.0)
    two = _loop(arm, "plantB", "controllerB", mass_factor=1.3)
    run_at = one.index(next(line for line in one if line.startswith("run ")))
    plan = _loads(arm, ("plant", "plantA"), ("controller", "controllerA"), ("plant", "plantB"),
                  ("controller", "controllerB"))
    plan += [line for pair in zip(one[:run_at], two[:run_at]) for line in pair] + one[run_at:run_at + 1]
    plan += ["free controllerA", "free plantA", "free controllerB", "free plantB"]
    both = _host(hosts["fmi2"], plan, tmp_path / "both")
    assert both.returncode == 0, both.stderr[-2000:]
    rows = both.rows()  # t, then A's q1..q3 and B's q1..q3 (records in plan order: interleaved)
    a_cols, b_cols = [1, 3, 5], [2, 4, 6]
    assert np.array_equal(rows[:, a_cols], alone[1.0].rows()[:, 1:])
    assert np.array_equal(rows[:, b_cols], alone[1.3].rows()[:, 1:])
    assert not np.array_equal(rows[:, a_cols], rows[:, b_cols])  # the masses made a difference


# ----------------------------------------------------------------------------- another Python


def _cli(*args, **kwargs) -> subprocess.CompletedProcess:
    return run_process([sys.executable, "-m", "robopid.cli", *args], cwd=ROOT, **kwargs)


def test_fmu_env_points_an_fmu_at_a_second_python(hosts, arm, neuroarm3_fmus, fresh_venv, tmp_path):
    python = fresh_venv()  # a second Python where there is one, without numba (tests/conftest.py)
    venv = python.parent.parent
    copy = tmp_path / "NeuroArm3Plant.fmu"
    shutil.copy2(neuroarm3_fmus["plant"], copy)
    # --check on the empty venv: refused, naming what is missing and the interpreter
    refused = _cli("fmu-env", str(copy), "--python", str(python), "--check", timeout=300)
    assert refused.returncode == 2
    assert "numba (>= 0.58) is not installed" in refused.stderr and str(python) in refused.stderr
    # the command installs the FMU's requirements into that Python and records it inside the FMU
    done = _cli("fmu-env", str(copy), "--python", str(python), timeout=1800)
    assert done.returncode == 0, done.stderr[-3000:]
    with zipfile.ZipFile(copy) as archive:
        record = archive.read("resources/robopid_python.cfg").decode()
    assert f"executable = {python}" in record and f"path = {venv}/lib/python" in record
    # and the C host, with an empty environment, now runs the plant in that Python
    plant = _extract(copy, tmp_path / "plant")
    moved = {"plant": plant, "controller": arm["controller"]}
    run = _host(hosts["fmi2"], _loads(moved, ("plant", "plant"), ("controller", "controller"))
                + _loop(moved, log=True), tmp_path / "host")
    assert run.returncode == 0, run.stderr[-3000:]
    said = [line for line in run.stderr.splitlines() if "runs in Python" in line and line.startswith("log plant")]
    assert said and f"({python})" in said[0] and str(venv) in said[0], run.stderr[-2000:]
    # the first FMU instantiated started the interpreter: the controller runs in that Python too
    assert any(f"({python})" in line for line in run.stderr.splitlines() if line.startswith("log controller"))
    fresh = _host(hosts["fmi2"], _loads(arm, ("plant", "plant"), ("controller", "controller")) + _loop(arm),
                  tmp_path / "fresh")
    np.testing.assert_allclose(run.rows(), fresh.rows(), rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- libcosim


_LIBCOSIM_RUN = textwrap.dedent("""
    import json, sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    archive, steps, vrs = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
    execution = CosimExecution.from_ssp_file(archive)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    plant = next(s.index for s in execution.slave_infos() if s.name.decode() == "plant")
    rows = []
    for k in range(steps):
        assert execution.step(), "libcosim step %d failed" % k
        rows.append(observer.last_real_values(plant, vrs))
    print(json.dumps(rows))
""")


def test_libcosim_runs_the_exported_archive_with_its_parameters(fig6_ssp, arm, simulate_isolated, tmp_path):
    pytest.importorskip("libcosimpy", reason="libcosim's Python package (pip install libcosimpy)")
    from robopid.cosim.algorithm import CouplingScheme
    from robopid.interop.ssp import read_ssp

    steps = 5000
    vrs = [arm["plant"].vr[f"q[{i}]"] for i in (1, 2, 3)]
    proc = run_python(_LIBCOSIM_RUN, fig6_ssp, steps, json.dumps(vrs), timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    q = np.array(json.loads(proc.stdout.strip().splitlines()[-1]))  # at t_k, k = 1..N
    t = STEP_S * np.arange(1, steps + 1)
    # the parameters arrived: q0 = (0, π/4, 0), λ = 0.1 s; before the 2 s disturbance the loop is analytic
    before = t < 2.0
    y = _analytic_step(t[before], 0.1)
    for j in range(3):
        step = Q_REF - Q0[j]
        error = np.max(np.abs(q[before, j] - (Q0[j] + step * y))) / abs(step)
        assert error < 0.01, f"libcosim joint {j + 1}: {100 * error:.3f} % of the step off the analytic response"
    # our master on the same archive, under libcosim's coupling (fixed-step Jacobi)
    ssp = read_ssp(fig6_ssp, scheme=CouplingScheme.JACOBI)
    ours = simulate_isolated(ssp.system, ssp.experiment, record=[f"plant.q[{i}]" for i in (1, 2, 3)])
    reference = np.column_stack([ours[f"plant.q[{i}]"] for i in (1, 2, 3)])[1:]
    delta = float(np.max(np.abs(reference - q)))
    print(f"libcosim vs robopid master (Jacobi), paper_fig6 nominal, 5 s: max |dq| = {delta:.3g} rad")
    assert delta <= 1e-9


def test_libcosim_from_plain_c_with_an_empty_environment_exits_cleanly(hosts, fig6_ssp, tmp_path):
    cosim = pytest.importorskip("libcosimpy", reason="libcosim's Python package (pip install libcosimpy)")
    library = Path(cosim.__file__).parent / "libcosimc" / "libcosimc.so"
    if not library.is_file():
        pytest.skip(f"libcosimpy without {library.name}")
    out = tmp_path / "observer"
    out.mkdir()
    proc = run_process([hosts["cosim"], library, fig6_ssp, out, "5"], timeout=900, env=EMPTY_ENV)
    assert proc.returncode == 0, f"exit {proc.returncode}:\n{proc.stderr[-3000:]}"
    plant_csv = next(out.glob("plant_*.csv"))
    data = np.genfromtxt(plant_csv, delimiter=",", names=True, deletechars="")
    assert data["Time"][-1] == pytest.approx(5.0)
    assert data["q0[2]"][0] == pytest.approx(math.pi / 4, abs=1e-5)  # the component-level binding was applied
    assert abs(data["q[1]"][1999] - Q_REF) < 0.01  # λ = 0.1 s: settled before the disturbance at 2 s
