"""Macro-step cost of the robopid FMUs versus do-nothing pythonfmu FMUs with the same variables.

    PYTHONPATH=src python benchmarks/bench_fmu.py [--steps 3000] [--robot neuroarm3]

One macro step at h = 1 ms = set the FMU's inputs, fmi2DoStep, get its outputs, through fmpy.
Prints the median cost per step of each FMU, of its do-nothing twin, their ratio (targets:
plant <= 2x, controller <= 1.5x), and instantiate + initialize time per instance after the first.
Then the cost of the status shim (the FMUs' Linux binary in front of pythonfmu's): the same FMUs
built with and without it, measured alternately, three times each (median ratio).
Each FMU runs in its own process (pythonfmu cannot re-instantiate a second binary in a process).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "src"))

NULL_SCRIPT = '''"""Do-nothing twin of a robopid FMU: same variables, no computation."""
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Variability
from pythonfmu.variables import Integer, Real

TABLE = {table!r}
_REFS = [globals() for _ in range(16)]  # see robopid.fmu.builder: pythonfmu 0.7 refcount bug


class {name}(Fmi2Slave):
    def __init__(self, **kwargs):
        _REFS.append(globals())
        super().__init__(**kwargs)
        self.store = [start if start is not None else 0 for (_, _, _, _, start) in TABLE]
        for k, (var_name, kind, causality, variability, start) in enumerate(TABLE):
            cls = Real if kind == "Real" else Integer
            settable = causality in ("input", "parameter")
            self.register_variable(cls(
                var_name, causality=Fmi2Causality[causality], variability=Fmi2Variability[variability],
                getter=(lambda k=k: self.store[k]),
                setter=(lambda v, k=k: self.store.__setitem__(k, v)) if settable else None))

    def do_step(self, current_time, step_size):
        return True
'''


def build_null_fmu(kind, robot, dest):
    """Build the do-nothing twin of the ``kind`` FMU of ``robot`` into ``dest``."""
    from pythonfmu.builder import FmuBuilder

    from robopid.fmu.builder import load_model, variable_table
    from robopid.fmu.robot_json import chain_to_dict

    table = variable_table(kind, chain_to_dict(load_model(robot)))
    rows = [(v.name, v.type, v.causality, v.variability,
             v.start if v.causality in ("input", "parameter") else None) for v in table]
    name = f"Null{kind.title()}"
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / f"{name.lower()}_bench.py"
        script.write_text(NULL_SCRIPT.format(table=rows, name=name))
        return FmuBuilder.build_FMU(script, dest=Path(dest) / f"{name}.fmu")


MEASURE = r'''
import json, sys, time
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, steps, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
md = read_model_description(path)
ins = [v.valueReference for v in md.modelVariables if v.causality == "input"]
outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="bench")
def start():
    fmu.instantiate(); fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode(); fmu.exitInitializationMode()
t0 = time.perf_counter(); start(); first = time.perf_counter() - t0
h = 1e-3
values = [0.01] * len(ins)
block, per_step = 100, []
for b in range(steps // block):
    t0 = time.perf_counter()
    for k in range(b * block, (b + 1) * block):
        fmu.setReal(ins, values)
        fmu.doStep(k * h, h)
        fmu.getReal(outs)
    per_step.append((time.perf_counter() - t0) / block)
fmu.terminate(); fmu.freeInstance()
again = []
for _ in range(repeats):
    t0 = time.perf_counter(); start(); again.append(time.perf_counter() - t0)
    fmu.terminate(); fmu.freeInstance()
print("RESULT=" + json.dumps({"step": float(np.median(per_step[2:])), "first": first,
                              "again": float(np.median(again))}))
'''


def measure(path, steps, repeats=5):
    proc = subprocess.run([sys.executable, "-c", MEASURE, str(path), str(steps), str(repeats)],
                          capture_output=True, text=True, timeout=1200)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT=")]
    if not line:
        raise RuntimeError(f"measuring {path} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return json.loads(line[-1][len("RESULT="):])


def main(argv=None):
    from robopid.fmu.builder import build_robot_fmus

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--robot", default="neuroarm3")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        plant, controller = build_robot_fmus(args.robot, "Bench", dest_dir=tmp)
        rows = []
        for kind, fmu, target in (("plant", plant, 2.0), ("controller", controller, 1.5)):
            null = build_null_fmu(kind, args.robot, tmp)
            real, base = measure(fmu, args.steps), measure(null, args.steps)
            rows.append((kind, real, base, target))
        plain_plant, plain_controller = build_robot_fmus(args.robot, "Plain", dest_dir=Path(tmp) / "plain",
                                                         status_shim="off")
        shim_rows = []
        for kind, shim, plain in (("plant", plant, plain_plant), ("controller", controller, plain_controller)):
            with_shim, without = [], []
            for _ in range(3):  # alternate, so that machine noise hits both alike
                with_shim.append(measure(shim, args.steps, repeats=1)["step"])
                without.append(measure(plain, args.steps, repeats=1)["step"])
            ratios = sorted(a / b for a, b in zip(with_shim, without))
            shim_rows.append((kind, sorted(with_shim)[1], sorted(without)[1], ratios))
    print(f"macro step at h = 1 ms (set inputs, doStep, get outputs via fmpy), {args.robot}, "
          f"median of {args.steps // 100} blocks of 100 steps")
    print(f"{'FMU':<11} {'robopid µs':>11} {'do-nothing µs':>14} {'ratio':>6} {'target':>7}"
          f" {'inst+init first s':>18} {'after first s':>14}")
    for kind, real, base, target in rows:
        ratio = real["step"] / base["step"]
        print(f"{kind:<11} {real['step'] * 1e6:11.1f} {base['step'] * 1e6:14.1f} {ratio:6.2f} "
              f"{'<= ' + str(target):>7} {real['first']:18.3f} {real['again']:14.4f}")
    print()
    print("status shim: the same FMU with and without it (median of 3 alternating runs)")
    print(f"{'FMU':<11} {'with µs':>8} {'without µs':>11} {'ratio':>6} {'ratios':>20}")
    for kind, with_shim, without, ratios in shim_rows:
        print(f"{kind:<11} {with_shim * 1e6:8.1f} {without * 1e6:11.1f} {ratios[1]:6.3f} "
              f"{', '.join(f'{r:.3f}' for r in ratios):>20}")


if __name__ == "__main__":
    main()
