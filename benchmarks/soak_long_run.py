"""Soak test (not a speed benchmark): a long run of the paper's Fig. 6 loop, memory sampled during it.

1,000 simulated seconds (default) of ``scenarios/paper_fig6.toml`` (NeuroArm-3 plant and
controller FMUs, λ = 0.1 s, nominal variant, h = 1 ms: 10^6 master steps) in this process.
The resident set size (psutil) is sampled at every progress callback (about every 1 % of the
run); the script prints start/end/peak RSS, the RSS slope over the second half of the run and
the wall time, and writes them as JSON next to the results (docs/reliability.md quotes them):

    python benchmarks/soak_long_run.py [STOP_S] [OUT.json]

Needs the built FMUs (``python build_fmus.py``).
"""
from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import psutil

from robopid.cosim.master import simulate
from robopid.scenario import parse_scenario, resolve_scenario
from robopid.runs import build_system

ROOT = Path(__file__).resolve().parents[1]


def main(stop_s: float = 1000.0, out: Path | None = None) -> dict:
    """Run the soak and return its figures (RSS in MiB, wall time in s)."""
    path = ROOT / "scenarios" / "paper_fig6.toml"
    text = path.read_text().replace("stop = 5.0", f"stop = {stop_s!r}")
    # record every 100 steps (0.1 s): the recording buffer is preallocated at the start, so its
    # size does not bias the growth figure; 10^4 rows x all outputs
    text = re.sub(r"(?m)^every = \d+", "every = 100", text)
    resolved = resolve_scenario(parse_scenario(text, path))
    system, experiment = build_system(resolved, "nominal")
    proc = psutil.Process()
    samples: list[tuple[int, float, float]] = []  # (steps done, wall s, RSS MiB)
    t0 = time.perf_counter()

    def progress(k, n):
        samples.append((k, time.perf_counter() - t0, proc.memory_info().rss / 2**20))

    rss_start = proc.memory_info().rss / 2**20
    results = simulate(system, experiment, record=list(resolved.record), record_every=100, progress=progress)
    wall = time.perf_counter() - t0
    rss_end = proc.memory_info().rss / 2**20
    half = [s for s in samples if s[0] >= samples[-1][0] / 2]
    slope = (half[-1][2] - half[0][2]) / max(half[-1][0] - half[0][0], 1) * 1e5  # MiB per 10^5 steps
    q1 = results["plant.q[1]"]
    figures = {
        "simulated_s": stop_s,
        "steps": samples[-1][0],
        "wall_s": round(wall, 1),
        "us_per_step": round(wall / samples[-1][0] * 1e6, 1),
        "rss_before_run_mib": round(rss_start, 1),
        "rss_first_sample_mib": round(samples[0][2], 1),
        "rss_at_half_mib": round(half[0][2], 1),
        "rss_end_mib": round(rss_end, 1),
        "rss_peak_mib": round(max(s[2] for s in samples), 1),
        "rss_slope_second_half_mib_per_1e5_steps": round(slope, 3),
        "rss_samples": len(samples),
        "final_q1_rad": float(q1[-1]),
        "all_finite": bool(all(abs(float(x)) < 1e300 for x in q1)),
    }
    print(json.dumps(figures, indent=2))
    if out is not None:
        out.write_text(json.dumps({"figures": figures, "samples": samples}, indent=1))
    return figures


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 1000.0, Path(sys.argv[2]) if len(sys.argv) > 2 else None)
