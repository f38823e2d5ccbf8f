"""Campaign executors (issue #14) on a 64-run grid of paper_fig6-length runs.

    python benchmarks/bench_campaign.py [--repeats 3]

The grid is λ (8 values, 0.08-0.5 s) × a common plant mass factor (8 values, 0.8-1.5) over the
paper's Fig. 6 scenario (NeuroArm-3, 5,000 macro steps of 1 ms). It is run side by side, in one
process, with the local executor on 1 and on 2 workers and with Dask (a LocalCluster of 2 worker
processes), ``--repeats`` times each, in a rotating order. Ratios are taken within a repeat (its
cases run back to back) and their median printed: the shared machine's speed drifts between
repeats much more than within one. Printed:

(a) the per-run efficiency: stepping time ÷ wall time per run on one worker (target ≥ 0.8). The
    stepping time of a run is the master's step loop alone (from the end of initialization to
    the last step), measured in the worker; the wall time per run is the campaign's wall time
    (pool start, the runs, the table; no figures) divided by the number of runs;
(b) the speed-up from 1 to 2 local workers (target ≥ 1.8× on this 2-core machine), beside its
    ceiling: the same runs in two bare processes (no pool) at once against one, which is below
    2 when the two cores slow each other down;
(c) Dask with 2 workers against the local executor with 2 (target ≤ 1.15× its wall time);
(d) what these say about a cluster: the wall time's model T(N) = T_start + R·(t_run + t_over)/N
    + R·t_sched, with the per-run overhead t_over and the scheduler cost per task t_sched
    measured here.
The tables of all executors are checked byte-identical.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

CAMPAIGN = """
[campaign]
name = "bench_grid"
scenario = "{scenario}"
[[axes]]
parameter = "controller.lambda"
linspace = [0.08, 0.5, 8]
[[axes]]
parameter = "plant.mass_factor"
linspace = [0.8, 1.5, 8]
[traces]
keep_worst = 0
"""


def run_once(path: Path, out: Path, executor: str, workers: int) -> dict:
    """One campaign run: wall time (s), the summed stepping time of its runs (s), the table bytes."""
    from robopid.campaign.runner import run_campaign

    t0 = time.perf_counter()
    report = run_campaign(path, out, workers=workers, executor=executor, progress=False, figures=False, force=True)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "stepping_s": report.stepping_time_s, "runs": len(report.rows),
            "table": report.table.read_bytes()}


_BUSY = "import time; t = time.perf_counter(); x = 0\nfor i in range(12_000_000): x += i * i\nprint(time.perf_counter() - t)"


def machine_speedup() -> float:
    """How much faster 2 processes of pure CPU work finish than one after the other, on this
    machine now (2.0 on two free cores): the ceiling of (b)."""
    import subprocess

    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", _BUSY], check=True, capture_output=True)
    one = time.perf_counter() - t0
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", _BUSY], stdout=subprocess.DEVNULL) for _ in range(2)]
    for proc in procs:
        proc.wait()
    two = time.perf_counter() - t0
    return 2 * one / two


_BARE_WORKER = """
import json, sys, time
from robopid.campaign.measure import simulate_and_measure
from robopid.cosim.fmu import InstanceCache
jobs = json.load(open(sys.argv[1]))
with InstanceCache() as cache:
    simulate_and_measure(jobs[0], cache)  # warm: imports, FMU loading and instantiation
    print("ready", flush=True)
    sys.stdin.readline()
    t = time.perf_counter()
    for job in jobs:
        simulate_and_measure(job, cache)
    print(time.perf_counter() - t, flush=True)
"""


def workload_ceiling(jobs: list, folder: Path) -> float:
    """The speed-up of two workers with no pool at all: ``len(jobs)`` runs in one bare process
    (warm, timed from the first run to the last) against two such processes running them at
    the same moment (both warm first, then started together). On a machine whose two cores
    slow each other down (shared caches, hyperthreads of one physical core) this is below
    2 for the runs' own work, and it bounds (b) from above."""
    import json
    import subprocess

    from robopid.runs.executors import SINGLE_THREAD_ENV

    path = folder / "bare-jobs.json"
    path.write_text(json.dumps(jobs))
    env = {**os.environ, **SINGLE_THREAD_ENV, "PYTHONPATH": str(ROOT / "src")}

    def timed(n: int) -> float:
        procs = [subprocess.Popen([sys.executable, "-c", _BARE_WORKER, str(path)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True, env=env) for _ in range(n)]
        try:
            for proc in procs:
                assert proc.stdout.readline().strip() == "ready"
            for proc in procs:
                proc.stdin.write("go\n")
                proc.stdin.flush()
            return max(float(proc.stdout.readline()) for proc in procs)
        finally:
            for proc in procs:
                proc.stdin.close()
                proc.wait()

    return 2 * timed(1) / timed(2)


def start_cost_s(executor: str, workers: int, job: dict) -> float:
    """Wall time of starting a pool and running one 10-step job on each worker, then closing it:
    the fixed cost of an executor (processes, imports, FMU loading, cluster start)."""
    from robopid.campaign.runner import TASK
    from robopid.runs.pool import make_pool

    t0 = time.perf_counter()
    with make_pool(executor, workers, TASK) as pool:
        pool.run([job] * workers, lambda result: None)
    return time.perf_counter() - t0


def per_job_cost_s(executor: str, jobs: int = 200) -> float:
    """Wall time per job of a pool of one worker running jobs that do nothing
    (``robopid.runs.pool:echo_job``), warm: the executor's own cost per run (the job's transfer,
    the reply, for Dask the scheduler's round trips), without any FMU."""
    from robopid.runs.pool import make_pool

    with make_pool(executor, 1, "robopid.runs.pool:echo_job") as pool:
        pool.run([{"i": 0}], lambda result: None)
        t0 = time.perf_counter()
        pool.run([{"i": i} for i in range(jobs)], lambda result: None)
        return (time.perf_counter() - t0) / jobs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from robopid.fmus.build.builder import build_robot_fmus

    with tempfile.TemporaryDirectory(prefix="robopid-bench-campaign-") as tmp:
        tmp = Path(tmp)
        plant, controller = build_robot_fmus("neuroarm3", "NeuroArm3", dest_dir=tmp / "fmus")
        scenario = (ROOT / "scenarios" / "paper_fig6.toml").read_text()
        scenario = scenario.replace("../fmus/NeuroArm3Plant.fmu", str(plant)).replace(
            "../fmus/NeuroArm3Controller.fmu", str(controller))
        (tmp / "fig6.toml").write_text(scenario)
        path = tmp / "grid.toml"
        path.write_text(CAMPAIGN.format(scenario="fig6.toml"))
        from robopid.campaign import campaign_job, load_campaign, run_points
        from robopid.campaign.measure import measure_spec

        campaign = load_campaign(path)
        short = campaign_job(campaign, run_points(campaign)[0])
        short["experiment"]["stop"] = 10 * short["experiment"]["step"]
        short["measure"] = measure_spec(campaign.resolved.scenario.metrics, 1e3)
        short["measure"]["reference"] = None
        starts = {case: start_cost_s(*case, short) for case in [("local", 2), ("dask", 2)]}
        job_cost = {executor: per_job_cost_s(executor) for executor in ("local", "dask")}
        bare_jobs = []
        for point in run_points(campaign)[::8]:  # 8 runs across the grid
            job = campaign_job(campaign, point)
            job["measure"] = measure_spec(campaign.resolved.scenario.metrics, 1e3)
            bare_jobs.append(job)
        capacities, ceilings = [], []
        cases = [("local", 1), ("local", 2), ("dask", 2)]
        measured: dict = {case: [] for case in cases}
        tables = {}
        for repeat in range(args.repeats):
            capacities.append(machine_speedup())
            ceilings.append(workload_ceiling(bare_jobs, tmp))
            for executor, workers in cases[repeat % 3:] + cases[:repeat % 3]:  # rotate the order
                result = run_once(path, tmp / f"out-{executor}-{workers}", executor, workers)
                measured[(executor, workers)].append(result)
                tables[(executor, workers)] = result["table"]
                print(f"  repeat {repeat + 1}: {executor} × {workers}: {result['wall_s']:.2f} s for "
                      f"{result['runs']} runs (stepping {result['stepping_s']:.2f} s in all)", flush=True)
        capacity = statistics.median(capacities)
        ceiling = statistics.median(ceilings)
        identical = len(set(tables.values())) == 1
        med = {case: statistics.median(r["wall_s"] for r in rs) for case, rs in measured.items()}
        runs = measured[cases[0]][0]["runs"]
        stepping_per_run = statistics.median(r["stepping_s"] for r in measured[("local", 1)]) / runs
        wall_per_run_1 = med[("local", 1)] / runs
        efficiency = stepping_per_run / wall_per_run_1
        # ratios within each repeat (its cases ran back to back), then their median: the machine's
        # speed drifts between repeats (shared cores), much less within one
        speedup = statistics.median(a["wall_s"] / b["wall_s"] for a, b in zip(measured[("local", 1)],
                                                                              measured[("local", 2)]))
        dask_ratio = statistics.median(a["wall_s"] / b["wall_s"] for a, b in zip(measured[("dask", 2)],
                                                                                 measured[("local", 2)]))
        overhead_per_run = wall_per_run_1 - stepping_per_run
        # Dask's extra cost per run: the difference of the executors' cost per empty job
        sched_per_run = max(0.0, job_cost["dask"] - job_cost["local"])
        print(f"runs: {runs} of 5,000 macro steps; medians of {args.repeats} repeat(s); tables identical: {identical}")
        print(f"(a) per-run efficiency on 1 worker: stepping {stepping_per_run * 1e3:.0f} ms / wall "
              f"{wall_per_run_1 * 1e3:.0f} ms per run = {efficiency:.2f}  (target >= 0.8)")
        per_repeat_b = ", ".join(f"{a['wall_s'] / b['wall_s']:.2f}" for a, b in zip(measured[("local", 1)],
                                                                                   measured[("local", 2)]))
        print(f"(b) speed-up 1 -> 2 local workers (median of the repeats' ratios {per_repeat_b}; median walls "
              f"{med[('local', 1)]:.2f} s, {med[('local', 2)]:.2f} s): {speedup:.2f}x  (target >= 1.8x)")
        print(f"    ceilings on this machine now: these runs' own work in two bare processes at once (no pool, "
              f"warm, per repeat {', '.join(f'{c:.2f}' for c in ceilings)}): {ceiling:.2f}x, so the pool reaches "
              f"{speedup / ceiling:.0%} of it; two processes of pure-Python arithmetic: {capacity:.2f}x")
        steady = statistics.median((a["wall_s"] - starts[("dask", 2)]) / (b["wall_s"] - starts[("local", 2)])
                                   for a, b in zip(measured[("dask", 2)], measured[("local", 2)]))
        per_repeat = ", ".join(f"{a['wall_s'] / b['wall_s']:.2f}" for a, b in zip(measured[("dask", 2)],
                                                                                 measured[("local", 2)]))
        print(f"(c) Dask 2 workers / local 2 workers (median of the repeats' ratios {per_repeat}; median walls "
              f"{med[('dask', 2)]:.2f} s, {med[('local', 2)]:.2f} s): {dask_ratio:.2f}x  (target <= 1.15x); start-up "
              f"(pool + one short job per worker): Dask {starts[('dask', 2)]:.2f} s, local {starts[('local', 2)]:.2f} s; "
              f"without it {steady:.2f}x; cost per empty job on one worker: Dask {job_cost['dask'] * 1e3:.1f} ms, "
              f"local {job_cost['local'] * 1e3:.2f} ms")
        print(f"(d) model T(N) = T_start + R (t_run + t_over) / N + R t_sched: t_run = {stepping_per_run * 1e3:.0f} ms, "
              f"t_over = {overhead_per_run * 1e3:.0f} ms per run (pool start spread over {runs} runs, JSON, "
              f"reset, metrics, table), t_sched ~ {sched_per_run * 1e3:.1f} ms per run (Dask's extra cost per "
              "empty job, its round trips through the scheduler: an upper bound of the scheduler's share); for R runs on N cluster workers T(N) ~ R (t_run + t_over) / N until R t_sched "
              "(the scheduler is one process) dominates, i.e. up to N ~ (t_run + t_over) / t_sched workers = "
              f"{(stepping_per_run + overhead_per_run) / sched_per_run if sched_per_run > 0 else float('inf'):.0f}")
        return 0 if identical else 1


if __name__ == "__main__":
    raise SystemExit(main())
