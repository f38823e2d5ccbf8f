"""Variants on one and on several workers (issue #13): wall time per variant against stepping time.

    python benchmarks/bench_runs.py [--repeats 3]

The paper's Fig. 6 scenario (NeuroArm-3, λ = 0.1 s, 4 variants of 5,000 macro steps) is run with
``run_scenario(workers=1)`` and ``workers=2`` side by side, alternating, ``--repeats`` times; each
run's wall time is divided by the number of variants. The *stepping time* of one variant is the
master's step loop alone (from the first to the last step, measured by an observer, in this
process), the part of a variant that is not process start, imports, FMU loading and
instantiation. Printed: medians, the efficiency (stepping ÷ wall per variant) and the speed-up
of 2 workers over 1. The results of the two are checked byte-identical.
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


class _StepClock:
    """Observer: the time from the first step to the end of the simulation."""

    t0 = None

    def step_complete(self, step_index, time_s):
        if self.t0 is None:  # the first step done: from here on, stepping only
            self.t0 = time.perf_counter()

    def simulation_complete(self, results):
        self.t1 = time.perf_counter()


def stepping_time_s(scenario_path: Path, label: str) -> float:
    """The master's step loop for variant ``label``, in this process, s."""
    from robopid.cosim import simulate
    from robopid.runs import build_system
    from robopid.scenario import load_scenario, resolve_scenario

    resolved = resolve_scenario(load_scenario(scenario_path))
    system, experiment = build_system(resolved, label)
    clock = _StepClock()
    simulate(system, experiment, record=list(resolved.record), observers=[clock])
    return clock.t1 - clock.t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from robopid.fmus.build.builder import build_robot_fmus
    from robopid.runs import default_workers, run_scenario

    with tempfile.TemporaryDirectory(prefix="robopid-bench-runs-") as tmp:
        tmp = Path(tmp)
        build_robot_fmus("neuroarm3", "NeuroArm3", dest_dir=tmp / "fmus")
        text = (ROOT / "scenarios" / "paper_fig6.toml").read_text()
        scenario = tmp / "paper_fig6.toml"
        scenario.write_text(text.replace('"../fmus/', f'"{(tmp / "fmus").as_posix()}/'))
        labels = ["nominal", "+10%", "+20%", "+30%"]
        stepping = [stepping_time_s(scenario, label) for label in labels]
        walls: dict[int, list[float]] = {1: [], 2: []}
        outputs = {}
        for k in range(args.repeats):
            for workers in (1, 2):
                out = tmp / f"out-{workers}-{k}"
                start = time.perf_counter()
                report = run_scenario(scenario, out, progress=False, workers=workers)
                walls[workers].append((time.perf_counter() - start) / len(labels))
                assert report.exit_code == 0, report.failures
                outputs[workers] = (out / "results.csv").read_bytes()
        identical = outputs[1] == outputs[2]
    step_s = statistics.median(stepping)
    print(f"paper_fig6: {len(labels)} variants x 5000 macro steps, {os.cpu_count()} cores "
          f"(default workers {default_workers()}), medians of {args.repeats} runs")
    print(f"  stepping time per variant (master's step loop, in-process): {step_s:.3f} s")
    for workers in (1, 2):
        wall = statistics.median(walls[workers])
        print(f"  workers = {workers}: wall time per variant {wall:.3f} s, efficiency stepping/wall "
              f"{step_s / wall:.2f}")
    speedup = statistics.median(walls[1]) / statistics.median(walls[2])
    print(f"  speed-up of 2 workers over 1: {speedup:.2f}x; results.csv byte-identical: {identical}")
    return 0 if identical else 1


if __name__ == "__main__":
    raise SystemExit(main())
