"""Macro-step cost of the robopid FMUs versus do-nothing pythonfmu FMUs with the same variables.

    PYTHONPATH=src python benchmarks/bench_fmu.py [--steps 3000] [--robot neuroarm3]

One macro step at h = 1 ms = set the FMU's inputs, fmi2DoStep, get its outputs, through fmpy.
Prints the median cost per step of each FMU, of its do-nothing twin, their ratio (targets:
plant <= 2x, controller <= 1.5x), and instantiate + initialize time per instance after the first.
Then the cost of the status shim (the FMUs' Linux binary in front of pythonfmu's): the same FMUs
built with and without it, measured alternately, three times each (median ratio).
Then the paper loop (the exported paper_fig6 archive: plant, controller, stimuli) per macro step
in libcosim (the Open Simulation Platform's C++ engine, through libcosimpy), in our master and in
fmpy's ``simulate_ssp``, measured in the same run: each engine's stepping loop alone (5,000 steps
after initialization) in a fresh process; median of 5 alternating rounds, and the median of the
per-round ratios.
Last, the one-time cost of instantiation in a plain C host with an empty environment
(tests/c_host/fmi2_host.c): the first fmi2Instantiate in a process (it starts Python) and later
ones (free, then instantiate again), median of 3 processes.
Each measurement runs in a process of its own, so that one cannot warm another.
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
_REFS = [globals() for _ in range(16)]  # see robopid.fmus.build.builder: pythonfmu 0.7 refcount bug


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

    from robopid.fmus.build.builder import load_model, variable_table
    from robopid.fmus.runtime.robot_json import chain_to_dict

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


ENGINE_RUN = r"""
import json, sys, time
archive, engine, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
h = 1e-3
if engine == "libcosim":
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(archive)
    assert execution.step(1)                      # initialization and the first step, not timed
    t0 = time.perf_counter()
    assert execution.step(steps)
    elapsed = time.perf_counter() - t0
elif engine == "robopid":
    from robopid.cosim import simulate
    from robopid.cosim.algorithm import CouplingScheme
    from robopid.cosim.master import Experiment
    from robopid.interop.ssp import read_ssp
    ssp = read_ssp(archive, scheme=CouplingScheme.JACOBI)
    e = ssp.experiment
    marks = {}
    class Clock:
        def simulation_initialized(self, start_s, n):
            marks["t0"] = time.perf_counter()
        def simulation_complete(self, results):
            marks["t1"] = time.perf_counter()
    simulate(ssp.system, Experiment(e.start_s, e.start_s + steps * h, h, e.scheme), record=ssp.record,
             observers=[Clock()])
    elapsed = marks["t1"] - marks["t0"]
else:
    import fmpy.ssp.simulation as fs
    from fmpy.ssp.ssd import read_ssv
    from robopid.interop.ssp import PARAMETER_SET_FILE
    marks, step, free = {}, fs.do_step, fs.free_fmu
    def timed_step(*args):
        marks.setdefault("t0", time.perf_counter())
        return step(*args)
    def timed_free(*args):
        marks.setdefault("t1", time.perf_counter())
        return free(*args)
    fs.do_step, fs.free_fmu = timed_step, timed_free
    fs.simulate_ssp(archive, stop_time=steps * h, step_size=h,
                    parameter_set=read_ssv(archive, resource=PARAMETER_SET_FILE))
    elapsed = marks["t1"] - marks["t0"]
print("RESULT=" + json.dumps(elapsed / steps))
"""


def _engine_step_s(archive, engine, steps):
    proc = subprocess.run([sys.executable, "-c", ENGINE_RUN, str(archive), engine, str(steps)],
                          capture_output=True, text=True, timeout=1800, cwd=ROOT)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT=")]
    if not line:
        raise RuntimeError(f"{engine} on {archive} failed:\n{proc.stdout[-1500:]}\n{proc.stderr[-1500:]}")
    return json.loads(line[-1][len("RESULT="):])


def engine_table(fmu_dir, tmp, steps=5000, rounds=5):
    """Per-step cost of the paper loop in libcosim, our master and fmpy: {engine: [s per step]}.

    Each engine's stepping loop alone is timed (initialization excluded), in a fresh process.
    """
    from robopid.interop.ssp import export_ssp

    text = (ROOT / "scenarios" / "paper_fig6.toml").read_text()
    text = text.replace('"../fmus/NeuroArm3Plant.fmu"', f'"{fmu_dir}/BenchPlant.fmu"')
    text = text.replace('"../fmus/NeuroArm3Controller.fmu"', f'"{fmu_dir}/BenchController.fmu"')
    scenario = Path(tmp) / "paper_fig6.toml"
    scenario.write_text(text)
    archive = export_ssp(scenario, Path(tmp) / "paper_fig6.ssp", variant="nominal")
    engines = ["robopid", "fmpy"]
    try:
        import libcosimpy  # noqa: F401
        engines.insert(0, "libcosim")
    except ImportError:
        print("(libcosimpy not installed: no libcosim column; pip install libcosimpy)")
    per_step = {e: [] for e in engines}
    for _ in range(rounds):
        for engine in engines:
            per_step[engine].append(_engine_step_s(archive, engine, steps))
    return per_step


def c_host_instantiation(fmu_dir, tmp, processes=3, again=10):
    """(first, later) fmi2Instantiate seconds in a plain C host with an empty environment."""
    import os
    import shutil
    import statistics
    import zipfile

    from fmpy import read_model_description

    compiler = shutil.which(os.environ.get("CC") or "cc") or shutil.which("gcc")
    if compiler is None:
        return None
    host = Path(tmp) / "fmi2_host"
    subprocess.run([compiler, "-O2", "-o", str(host), str(ROOT / "tests" / "c_host" / "fmi2_host.c"), "-ldl"],
                   check=True)
    loads = []
    for kind in ("Plant", "Controller"):
        fmu = Path(fmu_dir) / f"Bench{kind}.fmu"
        where = Path(tmp) / f"x{kind}"
        with zipfile.ZipFile(fmu) as archive:
            archive.extractall(where)
        md = read_model_description(str(fmu))
        loads.append((kind.lower(), f"load {kind.lower()} {where} {md.coSimulation.modelIdentifier} {md.guid}"))
    plan = [line for _, line in loads] + ["instantiate plant", "instantiate controller", "free plant", "free controller"]
    plan += ["instantiate plant", "free plant"] * again
    (Path(tmp) / "plan.txt").write_text("\n".join(plan) + "\n")
    first, first_controller, later = [], [], []
    for _ in range(processes):
        proc = subprocess.run([str(host), str(Path(tmp) / "plan.txt")], capture_output=True, text=True,
                              env={"PATH": "/usr/bin:/bin", "HOME": str(Path.home())}, timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f"C host failed ({proc.returncode}): {proc.stderr[-1500:]}")
        seconds = [(ln.split()[1], float(ln.split()[2])) for ln in proc.stdout.splitlines()
                   if ln.startswith("instantiated ")]
        first.append(seconds[0][1])
        first_controller.append(seconds[1][1])
        later += [s for _, s in seconds[2:]]
    return statistics.median(first), statistics.median(first_controller), statistics.median(later)


def main(argv=None):
    from robopid.fmus.build.builder import build_robot_fmus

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
        engines = engine_table(tmp, tmp)
        instantiation = c_host_instantiation(tmp, tmp)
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
    print()
    import statistics

    print("paper loop (paper_fig6 archive: plant + controller + stimuli, Jacobi, h = 1 ms), cost per macro "
          "step: 5000 steps after initialization, median of 5 alternating rounds")
    print(f"{'engine':<28} {'µs/step':>8} {'/ robopid':>10} {'per-round ratios':>32} {'rounds µs':>36}")
    names = {"libcosim": "libcosim (libcosimpy)", "robopid": "robopid master (fmpy calls)",
             "fmpy": "fmpy simulate_ssp"}
    for engine, values in engines.items():
        ratios = sorted(v / r for v, r in zip(values, engines["robopid"]))  # same round: same load
        print(f"{names[engine]:<28} {statistics.median(values) * 1e6:8.1f} {statistics.median(ratios):10.2f} "
              f"{', '.join(f'{r:.2f}' for r in ratios):>32} {', '.join(f'{v * 1e6:.1f}' for v in values):>36}")
    print("  ('/ robopid' is the median of the per-round ratios; each round runs the engines one after another)")
    print()
    if instantiation is None:
        print("plain C host instantiation: no C compiler, skipped")
    else:
        first, first_controller, later = instantiation
        print("fmi2Instantiate in a plain C host, empty environment (median of 3 processes)")
        print(f"  first in the process (starts Python, imports, loads the cached kernels): plant {first:.3f} s")
        print(f"  first controller (Python running): {first_controller * 1e3:.1f} ms;"
              f" plant again after free: {later * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
