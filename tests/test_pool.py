"""Pools of long-lived workers (`robopid.runs.pool.LocalPool`, `robopid.runs.dask_pool.DaskPool`).

The reference for simulated rows is `robopid.runs.executors.simulate_inline` (this process, new FMU
instances per run): every pool, whatever its number of workers and whatever ran before on a
worker (kept FMU instances), must give the same bytes. The test tasks are in tests/pool_tasks.py.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from robopid.cosim import CosimError
from robopid.runs.executors import simulate_inline
from robopid.runs.pool import LocalPool, PoolError, make_pool

pytestmark = pytest.mark.fmu

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"


@pytest.fixture(autouse=True)
def tasks_importable(monkeypatch):
    """Workers import the test tasks from tests/ (their PYTHONPATH comes from this process)."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.syspath_prepend(str(HERE))


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    """The temporary folder of this process and of the workers it starts, empty at the start."""
    import tempfile

    folder = tmp_path / "scratch"
    folder.mkdir()
    monkeypatch.setenv("TMPDIR", str(folder))
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def arm_job(fmus, label, mass_factor=1.0, lam=0.1, disturbance=1.0, stop=0.2):
    """A `robopid.runs.jobs.variant_job` dictionary for the NeuroArm3 loop, written out by hand."""
    comps = [{"name": "plant", "fmu": str(fmus["plant"]), "step_multiple": 1, "start": {},
              "parameters": {"q0[1]": 0.0, "q0[2]": math.pi / 4, "q0[3]": 0.0,
                             **{f"mass_factor[{i}]": mass_factor for i in (1, 2, 3)}}},
             {"name": "controller", "fmu": str(fmus["controller"]), "step_multiple": 1, "start": {},
              "parameters": {"lambda": lam}}]
    conns = [{"source": f"plant.{v}[{i}]", "target": f"controller.{v}[{i}]", "gain": 1.0, "offset": 0.0}
             for v in ("q", "qd") for i in (1, 2, 3)]
    conns += [{"source": f"controller.tau[{i}]", "target": f"plant.tau[{i}]", "gain": 1.0, "offset": 0.0}
              for i in (1, 2, 3)]
    stimuli = [{"target": f"controller.q_ref[{i}]", "kind": "constant", "key": "", "fields": {"value": 1.0}}
               for i in (1, 2, 3)]
    stimuli.append({"target": "plant.tau_dist[1]", "kind": "step", "key": "",
                    "fields": {"time": 0.1, "before": 0.0, "after": disturbance}})
    record = [f"plant.{v}[{i}]" for v in ("q", "qd") for i in (1, 2, 3)] + [f"controller.tau[{i}]" for i in (1, 2, 3)]
    return {"label": label, "components": comps, "connections": conns, "stimuli": stimuli,
            "experiment": {"start": 0.0, "stop": stop, "step": 1e-3, "algorithm": "gauss-seidel"},
            "record": record, "record_every": 1}


@pytest.fixture(scope="module")
def arm_jobs(neuroarm3_fmus):
    """Five jobs, the fourth failing at t = 0.1 s (the plant refuses tau_dist = 1e308), and the
    reference of each: simulate_inline's rows, or its CosimError's text."""
    jobs = [arm_job(neuroarm3_fmus, "nominal"), arm_job(neuroarm3_fmus, "+30%", 1.3),
            arm_job(neuroarm3_fmus, "lambda 0.2", 1.0, 0.2), arm_job(neuroarm3_fmus, "blowup", 1.1, 0.1, 1e308),
            arm_job(neuroarm3_fmus, "+10%", 1.1, 0.05, -1.0)]
    expected = []
    for job in jobs:
        try:
            expected.append(simulate_inline(job))
        except CosimError as exc:
            expected.append(f"CosimError: {' '.join(str(exc).split())}")
    assert isinstance(expected[3], str) and "fmi2SetReal" in expected[3]
    return jobs, expected


def run_all(pool, jobs):
    got = []
    pool.run(jobs, got.append)
    assert sorted(r.index for r in got) == list(range(len(jobs)))  # each job reported once
    return {r.index: r for r in got}


def assert_rows_equal(result, expected):
    if isinstance(expected, str):
        assert result.status == "failed" and result.message == expected and result.arrays is None
        return
    assert result.status == "done", result.message
    assert result.value == {"rows": len(expected)}
    assert [str(n) for n in result.arrays["names"]] == list(expected.names)
    assert result.arrays["time"].tobytes() == expected.time.tobytes()
    assert result.arrays["values"].tobytes() == expected.values.tobytes()


def descendants():
    return {p.pid: p for p in psutil.Process().children(recursive=True)}


def assert_gone(processes, timeout_s=20.0):
    alive = [p for p in processes if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    _, alive = psutil.wait_procs(alive, timeout=timeout_s)
    assert not alive, [p.cmdline()[:4] for p in alive]


@pytest.mark.parametrize("workers", [1, 2])
def test_local_pool_gives_the_rows_of_simulate_inline(arm_jobs, workers, scratch):
    jobs, expected = arm_jobs
    before = set(descendants())
    with LocalPool(workers=workers) as pool:
        first = run_all(pool, jobs)
        second = run_all(pool, jobs[::-1])  # warm workers, kept instances, another order
        workers_seen = {r.worker for r in [*first.values(), *second.values()]}
    for index, result in first.items():
        assert_rows_equal(result, expected[index])
        assert result.attempts == 1
    for index, result in second.items():
        assert_rows_equal(result, expected[len(jobs) - 1 - index])
    assert workers_seen == set(range(workers))  # no worker died, even after the FMU failure
    assert set(descendants()) <= before and list(scratch.iterdir()) == []


def test_a_task_exception_is_a_failed_row_and_the_worker_lives_on(scratch):
    jobs = [{"x": 1.0}, {"x": 2.0, "raise": True}, {"x": 3.0}, {"x": 4.0}, {"x": 5.0, "objects": True}]
    with LocalPool(workers=1, task="pool_tasks:echo") as pool:
        got = run_all(pool, jobs)
        assert len(list(scratch.iterdir())) == 1  # the pool's one folder
    assert list(scratch.iterdir()) == []
    assert [got[i].status for i in range(5)] == ["done", "failed", "done", "done", "failed"]
    assert got[1].message == "ValueError: bad job x = 2.0" and got[1].value is None
    assert got[4].message == "TypeError: array 'y' has dtype object; expected numbers or strings"
    assert len({got[i].value["pid"] for i in (0, 2, 3)}) == 1  # one worker throughout
    for i in (0, 2, 3):
        np.testing.assert_array_equal(got[i].arrays["y"], jobs[i]["x"] * np.arange(3.0))
        assert Path(got[i].value["tmp"]).parent.parent == scratch  # its own folder in the pool's


def test_a_bad_task_is_refused_with_its_name():
    with pytest.raises(PoolError, match="expected 'module:function'"):
        LocalPool(workers=1, task="pool_tasks.echo")
    with LocalPool(workers=1, task="pool_tasks:no_such_task") as pool:
        with pytest.raises(PoolError, match="no function 'no_such_task'"):
            pool.run([{"x": 1}], lambda r: None)
    with pytest.raises(PoolError, match="executor = 'spark'"):
        make_pool("spark", 1, "pool_tasks:echo")


def check_worker_deaths(pool, tmp_path):
    """Jobs 0 and 2 kill their worker once (then succeed elsewhere), job 1 every time."""
    jobs = [{"x": 1.0, "marker": str(tmp_path / "m0")}, {"x": 2.0, "marker": str(tmp_path / "m1"), "always": True},
            {"x": 3.0, "marker": str(tmp_path / "m2")}, {"x": 4.0, "marker": str(tmp_path / "m3-unused")}]
    (tmp_path / "m3-unused").write_text("")  # exists: job 3 never dies
    got = run_all(pool, jobs)
    for i in (0, 2):
        assert got[i].status == "done" and got[i].attempts == 2, got[i]
        died = int((tmp_path / f"m{i}").read_text())
        assert got[i].value["pid"] != died  # retried on another worker process
    assert got[3].status == "done" and got[3].attempts == 1
    assert got[1].status == "failed" and got[1].attempts == 2 and got[1].message.startswith("WorkerDied: ")
    assert len(set((tmp_path / "m1").read_text().split())) == 2  # two worker processes, both killed
    return got


def test_local_pool_retries_a_job_whose_worker_died_once(tmp_path, scratch):
    with LocalPool(workers=2, task="pool_tasks:die") as pool:
        got = check_worker_deaths(pool, tmp_path)
    assert "killed by SIGKILL" in got[1].message and "on each of 2 attempts" in got[1].message
    assert list(scratch.iterdir()) == []


_INTERRUPTED_CHILD = """
import os, sys, time
sys.path.insert(0, sys.argv[1])
from robopid.runs.pool import make_pool
jobs = [{"s": 0.0, "started": os.path.join(sys.argv[3], "quick")}]
jobs += [{"s": 120.0, "started": os.path.join(sys.argv[3], f"long{i}")} for i in range(4)]
try:
    with make_pool(sys.argv[2], 2, "pool_tasks:sleep") as pool:
        pool.run(jobs, lambda r: print("RESULT", r.index, r.status, flush=True))
except KeyboardInterrupt as exc:
    print("INTERRUPTED", type(exc).__name__, flush=True)
    sys.exit(130)
"""


@pytest.mark.parametrize("executor, signal_number", [("local", signal.SIGINT), ("local", signal.SIGTERM),
                                                     ("dask", signal.SIGINT)])
def test_an_interrupted_pool_leaves_no_process_and_no_folder(tmp_path, executor, signal_number):
    scratch, marks = tmp_path / "scratch", tmp_path / "marks"
    scratch.mkdir()
    marks.mkdir()
    env = dict(os.environ, TMPDIR=str(scratch))
    child = subprocess.Popen([sys.executable, "-c", _INTERRUPTED_CHILD, str(SRC), executor, str(marks)],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "RESULT 0 done"  # delivered before the interruption
        deadline = time.monotonic() + 120
        while len([p for p in marks.iterdir() if p.name.startswith("long")]) < 2:  # both workers busy
            assert child.poll() is None and time.monotonic() < deadline, child.communicate()
            time.sleep(0.1)
        family = psutil.Process(child.pid).children(recursive=True)
        assert len(family) >= 2
        child.send_signal(signal_number)
        out, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 130, err[-3000:]
    assert out.splitlines() == ["INTERRUPTED RunInterrupted"]  # nothing reported after the signal
    assert_gone(family)
    assert list(scratch.iterdir()) == []


# ----------------------------------------------------------------------------- Dask


@pytest.fixture(scope="module")
def dask_pool(tmp_path_factory):
    """One DaskPool(2) on a local cluster for the module (its start takes seconds)."""
    pytest.importorskip("distributed")
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(HERE), saved or ""])  # for the spawned workers
    before = set(descendants())
    try:
        with make_pool("dask", 2, "robopid.runs.pool:simulate_job") as pool:
            yield pool
    finally:
        if saved is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = saved
    assert_gone([p for pid, p in descendants().items() if pid not in before])


def test_dask_pool_gives_the_rows_of_simulate_inline(dask_pool, arm_jobs):
    jobs, expected = arm_jobs
    for order in (jobs, jobs[::-1]):
        got = run_all(dask_pool, order)
        for index, result in got.items():
            assert_rows_equal(result, expected[jobs.index(order[index])])


def test_the_local_clusters_workers_run_without_the_profiler_and_slow_ticks(dask_pool):
    """The pool's own cluster gets QUIET_WORKER_CONFIG (the nannies hand it to the workers)."""
    from robopid.runs.dask_pool import QUIET_WORKER_CONFIG, worker_settings

    settings = dask_pool._client.run(worker_settings)
    assert len(settings) == 2
    for got in settings.values():
        assert got.pop("profiler running") is False
        assert got == QUIET_WORKER_CONFIG


def test_dask_pool_retries_a_job_whose_worker_died_once(dask_pool, tmp_path):
    dask_pool.task = "pool_tasks:die"
    try:
        check_worker_deaths(dask_pool, tmp_path)
    finally:
        dask_pool.task = "robopid.runs.pool:simulate_job"


_TWO_CLUSTERS = """
import psutil
from robopid.runs.pool import make_pool
a = make_pool("dask", 1, "robopid.runs.pool:echo_job")
b = make_pool("dask", 1, "robopid.runs.pool:echo_job")
a.start(); b.start()
got = []
for pool in (a, b):
    pool.run([{"i": 1}, {"i": 2}], lambda r: got.append((r.status, r.value)))
a.close()  # b's workers are alive still
b.run([{"i": 3}], lambda r: got.append((r.status, r.value)))
b.close()
print(sorted(v["i"] for s, v in got if s == "done"), len(psutil.Process().children(recursive=True)))
"""


def test_two_local_clusters_at_once_in_one_process(tmp_path):
    """Two Dask pools alive together (two campaigns from one script): each runs, the first
    closes while the second's workers live (it used to wait for them forever, stopping the
    resource tracker they share), no port warning, no child left."""
    pytest.importorskip("distributed")
    from child import clean_env, run_process

    proc = run_process([sys.executable, "-c", _TWO_CLUSTERS], env=clean_env({"TMPDIR": str(tmp_path)}), timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split("\n")[-2] == "[1, 1, 2, 2, 3] 0"
    assert "already in use" not in proc.stderr and "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_dask_pool_on_a_scheduler_and_workers_started_by_hand(arm_jobs, tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes on localhost, as on a cluster."""
    pytest.importorskip("distributed")
    jobs, expected = arm_jobs
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    from robopid.runs.dask_pool import QUIET_WORKER_CONFIG, quiet_worker_env, worker_settings

    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(SRC), str(HERE)]), TMPDIR=str(tmp_path))
    worker_env = {**env, **quiet_worker_env()}  # as docs/campaigns.md tells a cluster's workers
    started = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                 "--port", str(port), "--no-dashboard"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    family = []
    try:
        for i in range(2):
            folder = tmp_path / f"worker{i}"
            folder.mkdir()
            started.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--nworkers", "1",
                 "--no-dashboard", "--local-directory", str(folder)], env=worker_env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with make_pool("dask", 2, "robopid.runs.pool:simulate_job", scheduler_address=address) as pool:
            deadline = time.monotonic() + 120
            while len(pool._client.scheduler_info()["workers"]) < 2:
                assert time.monotonic() < deadline, "the two dask workers did not connect"
                time.sleep(0.2)
            family = [p for proc in started for p in psutil.Process(proc.pid).children(recursive=True)]
            got = run_all(pool, jobs)
            settings = pool._client.run(worker_settings)
        for index, result in got.items():
            assert_rows_equal(result, expected[index])
        assert [s.pop("profiler running") for s in settings.values()] == [False, False]
        assert list(settings.values()) == [QUIET_WORKER_CONFIG] * 2
    finally:
        for proc in started[::-1]:
            proc.terminate()
        for proc in started[::-1]:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    assert_gone([psutil.Process(p.pid) for p in started if p.poll() is None] + family)
