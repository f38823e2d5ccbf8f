"""Forward dynamics and A/C/g evaluation: robopid (Rodrigues, compiled) vs Pinocchio, same URDF.

Prints per-call medians (µs) over repeated batches and the ratio to Pinocchio, all measured in
this run, plus the one-time cost (import + compiled-kernel load from the warm cache) in a fresh
process. Targets: forward dynamics ≤ 3× Pinocchio at n = 3, ≤ 5× at n = 7.

    python benchmarks/bench_dynamics.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from chain_urdf import random_chain_urdf  # noqa: E402

TARGET = {3: 3.0, 7: 5.0}


def median_us(func, calls=3000, batches=9):
    func()
    times = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(calls):
            func()
        times.append((time.perf_counter() - t0) / calls * 1e6)
    return float(np.median(times))


def one_time_cost_s(urdf_path: str) -> tuple:
    """Fresh process: (URDF load incl. parser import, first calls = compiled-kernel load), s."""
    code = (
        "import time, numpy as np, robopid; t0 = time.perf_counter(); "
        f"r = robopid.load_robot({urdf_path!r}); t1 = time.perf_counter(); z = np.zeros(r.n); "
        "r.forward_dynamics(z, z, z); r.inertia(z); r.coriolis_force(z, z); r.gravity(z); "
        "t2 = time.perf_counter(); print(t1 - t0, t2 - t1)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    load, kernels = out.stdout.strip().splitlines()[-1].split()
    return float(load), float(kernels)


def main() -> int:
    import pinocchio as pin

    import robopid

    rows = []
    failed = False
    with tempfile.TemporaryDirectory() as tmp:
        for n in (3, 7, 12):
            path = os.path.join(tmp, f"chain{n}.urdf")
            Path(path).write_text(random_chain_urdf(n, seed=n))
            robot = robopid.load_robot(path)
            model = pin.buildModelFromUrdf(path)
            data = model.createData()
            rng = np.random.default_rng(n)
            q, qd, tau = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
            assert np.allclose(robot.forward_dynamics(q, qd, tau), pin.aba(model, data, q, qd, tau), rtol=1e-8, atol=1e-8)
            ours_fd = median_us(lambda: robot.forward_dynamics(q, qd, tau))
            pin_fd = median_us(lambda: pin.aba(model, data, q, qd, tau))
            ours_acg = median_us(lambda: (robot.inertia(q), robot.coriolis_force(q, qd), robot.gravity(q)))
            pin_acg = median_us(
                lambda: (pin.crba(model, data, q), pin.nonLinearEffects(model, data, q, qd), pin.computeGeneralizedGravity(model, data, q))
            )
            cold = one_time_cost_s(path)
            ratio = ours_fd / pin_fd
            target = TARGET.get(n)
            ok = "" if target is None else ("ok" if ratio <= target else "MISSED")
            failed |= ok == "MISSED"
            rows.append((n, ours_fd, pin_fd, ratio, target, ok, ours_acg, pin_acg, ours_acg / pin_acg, cold))
            failed |= cold[1] > 1.0
    print("\nForward dynamics and A/C/g, per-call medians (µs), robopid vs Pinocchio on the same URDF")
    print(f"{'n':>3} {'FD ours':>9} {'FD pin':>8} {'ratio':>6} {'target':>7} {'':>6} {'ACg ours':>9} {'ACg pin':>8} {'ratio':>6} {'URDF s':>7} {'kernels s':>9}")
    for n, of, pf, r, t, ok, oa, pa, ra, cold in rows:
        tt = f"≤{t:.0f}×" if t else "-"
        print(f"{n:>3} {of:9.2f} {pf:8.2f} {r:6.2f} {tt:>7} {ok:>6} {oa:9.2f} {pa:8.2f} {ra:6.2f} {cold[0]:7.2f} {cold[1]:9.2f}")
    print("fresh process: 'URDF s' = load_robot (parser import + parse), 'kernels s' = first calls "
          "(compiled kernels loaded from the warm numba cache; target < 1 s)")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
