"""Benchmark: our master vs fmpy's SSP loop on the same SSP system, plant macro-step costs, issue 4's ratios.

Run ``python benchmarks/bench_master.py [--repeats 3]`` (about 2-3 min on a shared 2-core
machine).  Every measurement runs in a subprocess of its own (pythonfmu 0.7: one instantiation
of a given FMU per process is safe) and times the stepping loop only, from step ``WARM`` = 200
(the robot FMUs load their compiled kernels during the first steps, ~0.3 s) to the end of the
loop: our master through an observer's ``step_complete`` / ``simulation_complete``, fmpy's
``simulate_ssp`` by wrapping its ``do_step`` / ``free_fmu`` (each adds one Python call per step
or per component step, < 1 % here).  Each number is the median over ``--repeats`` subprocesses; compared cases run alternately and
the ratio is the median of the per-pair ratios.

Systems
-------
* paper: ``scenarios/paper_fig6.toml`` variant ``nominal`` (NeuroArm3 plant + controller,
  lambda = 0.1 s), exported with ``robopid export-ssp`` (plus the generated stimulus FMU for the
  disturbance step), 2 500 steps of 1 ms.
* do-nothing: two pythonfmu FMUs built here with the NeuroArm3 plant/controller variable names,
  causalities and feedthrough structure whose ``do_step`` does nothing, same scenario, 10 000 steps.

Both loops record every connector (fmpy records all of them; ours records the same names).
Our master runs the Jacobi scheme there (fmpy's loop is Jacobi).  Issue 4's ratios use the
scenario's own Gauss-Seidel scheme.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIG6 = ROOT / "scenarios" / "paper_fig6.toml"
PLANTS = {
    "ours (Rodrigues/RK4)": ROOT / "fmus" / "NeuroArm3Plant.fmu",
    "Pinocchio": ROOT / "fmus" / "NeuroArm3PinocchioPlant.fmu",
    "MuJoCo": ROOT / "fmus" / "NeuroArm3MujocoPlant.fmu",
}
N_PAPER = 2500
N_DUMMY = 10000
H = 1e-3

_DUMMY_BASE = '''
from xml.etree.ElementTree import Element, SubElement
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class _Dummy(Fmi2Slave):
    INPUTS = ()
    OUTPUTS = ()
    PARAMETERS = ()
    FEEDTHROUGH = {}   # output -> inputs it depends on

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for group, causality in ((self.INPUTS, Fmi2Causality.input), (self.OUTPUTS, Fmi2Causality.output),
                                 (self.PARAMETERS, Fmi2Causality.parameter)):
            for base, n in group:
                for i in range(1, n + 1 if n else 2):
                    name = f"{base}[{i}]" if n else base
                    attr = name.replace("[", "_").replace("]", "")
                    setattr(self, attr, 0.0)
                    var = Real(name, causality=causality,
                               variability=Fmi2Variability.fixed if causality == Fmi2Causality.parameter
                               else Fmi2Variability.continuous,
                               getter=lambda a=attr: getattr(self, a), setter=lambda v, a=attr: setattr(self, a, v))
                    self.register_variable(var)

    def do_step(self, current_time, step_size):
        return True

    def to_xml(self, model_options=None):
        root = super().to_xml(model_options or {})
        index_of = {sv.get("name"): i for i, sv in enumerate(root.find("ModelVariables"), start=1)}
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        initial = Element("InitialUnknowns")
        for unknown in outputs:
            name = root.find("ModelVariables")[int(unknown.get("index")) - 1].get("name")
            bases = self.FEEDTHROUGH.get(name.split("[")[0], ())
            deps = [i for k, i in index_of.items() if k.split("[")[0] in bases]
            unknown.set("dependencies", " ".join(map(str, deps)))
            SubElement(initial, "Unknown", index=unknown.get("index"), dependencies=" ".join(map(str, deps)))
        structure.insert(list(structure).index(outputs) + 1, initial)
        return root
'''

_DUMMY_PLANT = '''from dummy_base import _Dummy


class DummyNeuroArm3Plant(_Dummy):
    description = "do-nothing FMU with the NeuroArm3 plant interface"
    INPUTS = (("tau", 3), ("tau_dist", 3))
    OUTPUTS = (("q", 3), ("qd", 3), ("qdd", 3), ("ee", 3))
    PARAMETERS = (("q0", 3), ("qd0", 3), ("mass_factor", 3))
    FEEDTHROUGH = {"qdd": ("tau", "tau_dist")}
'''

_DUMMY_CONTROLLER = '''from dummy_base import _Dummy


class DummyNeuroArm3Controller(_Dummy):
    description = "do-nothing FMU with the NeuroArm3 controller interface"
    INPUTS = (("q", 3), ("qd", 3), ("q_ref", 3))
    OUTPUTS = (("tau", 3), ("u", 3))
    PARAMETERS = (("lambda", 0),)
    FEEDTHROUGH = {"tau": ("q", "qd", "q_ref"), "u": ("q", "qd", "q_ref")}
'''


def build_dummies(out: Path) -> tuple[Path, Path]:
    """Build the two do-nothing FMUs into ``out`` (pythonfmu build in a subprocess)."""
    src = out / "src"
    src.mkdir(parents=True, exist_ok=True)
    (src / "dummy_base.py").write_text(_DUMMY_BASE)
    paths = []
    for name, text in (("DummyNeuroArm3Plant", _DUMMY_PLANT), ("DummyNeuroArm3Controller", _DUMMY_CONTROLLER)):
        script = src / f"{name}.py"
        script.write_text(text)
        proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(out),
                               str(src / "dummy_base.py")], capture_output=True, text=True)
        if proc.returncode != 0 or not (out / f"{name}.fmu").is_file():
            raise SystemExit(f"pythonfmu build of {name} failed:\n{proc.stdout}\n{proc.stderr}")
        paths.append(out / f"{name}.fmu")
    return paths[0], paths[1]


def scenario_copy(out: Path, name: str, plant: Path, controller: Path, stop: float) -> Path:
    """paper_fig6.toml with other FMU files and stop time (variants and all else unchanged)."""
    text = FIG6.read_text()
    text = text.replace('"../fmus/NeuroArm3Plant.fmu"', json.dumps(str(plant)))
    text = text.replace('"../fmus/NeuroArm3Controller.fmu"', json.dumps(str(controller)))
    text = text.replace("stop = 5.0", f"stop = {stop!r}")
    assert json.dumps(str(plant)) in text and f"stop = {stop!r}" in text, "paper_fig6.toml changed layout"
    path = out / f"{name}.toml"
    path.write_text(text)
    return path


# ----------------------------------------------------------------------------- child cases


WARM = 200  # steps not timed: the robot FMUs load their compiled kernels in the first steps


class _Window:
    """Times our master's loop from step WARM to the end (one Python call per step: < 1 %)."""

    def step_complete(self, step_index, time_s):
        if step_index == WARM:
            self.t0 = time.perf_counter()

    def simulation_complete(self, results):
        self.t1 = time.perf_counter()

    def per_step(self, n_steps):
        return (self.t1 - self.t0) / (n_steps - WARM)


def case_ssp_ours(ssp: str) -> float:
    from robopid.cosim import CouplingScheme, simulate
    from robopid.interop.ssp import read_ssp

    s = read_ssp(ssp)
    import dataclasses

    exp = dataclasses.replace(s.experiment, scheme=CouplingScheme.JACOBI)
    record = list(s.record) + [c.destination for c in s.system.connections]
    w = _Window()
    simulate(s.system, exp, record=record, observers=[w])
    return w.per_step(exp.n_steps)


def case_ssp_fmpy(ssp: str) -> float:
    import fmpy.ssp.simulation as sim
    from fmpy.ssp.ssd import read_ssd

    from robopid.interop.ssp import read_ssp

    exp = read_ssp(ssp).experiment
    pset = read_ssd(ssp).system.parameterBindings[0].parameterValues[0]
    n_components = len(read_ssd(ssp).system.elements)
    marks = {"calls": 0}
    step, free = sim.do_step, sim.free_fmu

    def do_step(*a, **k):  # one extra Python call per component and step (< 1 %)
        marks["calls"] += 1
        if marks["calls"] == WARM * n_components + 1:
            marks["t0"] = time.perf_counter()
        step(*a, **k)

    def free_fmu(*a, **k):
        marks.setdefault("t1", time.perf_counter())
        free(*a, **k)

    sim.do_step, sim.free_fmu = do_step, free_fmu
    rows = sim.simulate_ssp(ssp, start_time=exp.start_s, stop_time=exp.stop_s, step_size=exp.step_size_s,
                            parameter_set=pset)
    return (marks["t1"] - marks["t0"]) / (len(rows) - WARM)


def case_scenario_master(toml: str, record: str) -> float:
    """Our master on the scenario (its Gauss-Seidel scheme), variant nominal."""
    from robopid.cosim import simulate
    from robopid.scenario import load_scenario, resolve_scenario
    from robopid.runs import build_system

    resolved = resolve_scenario(load_scenario(toml))
    system, exp = build_system(resolved, "nominal")
    names = json.loads(record)
    w = _Window()
    simulate(system, exp, record=names if names else list(resolved.record), observers=[w])
    return w.per_step(exp.n_steps)


def case_hand_loop(plant_fmu: str, controller_fmu: str, n_steps: str) -> float:
    """A minimal hand-written fmpy loop, Gauss-Seidel like the master, recording q, qd, tau."""
    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    n = int(n_steps)
    slaves, vrs = [], []
    for name, path in (("plant", plant_fmu), ("controller", controller_fmu)):
        md = read_model_description(path)
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        vrs.append({v.name: v.valueReference for v in md.modelVariables})
        slaves.append(s)
    plant, ctrl = slaves
    pv, cv = vrs
    idx = (1, 2, 3)
    p_out = [pv[f"{b}[{i}]"] for b in ("q", "qd") for i in idx]
    c_in = [cv[f"{b}[{i}]"] for b in ("q", "qd") for i in idx]
    c_tau = [cv[f"tau[{i}]"] for i in idx]
    p_in = [pv[f"tau[{i}]"] for i in idx] + [pv["tau_dist[1]"]]
    plant.setReal([pv[f"q0[{i}]"] for i in idx], [0.0, 0.7853981633974483, 0.0])
    ctrl.setReal([cv[f"q_ref[{i}]"] for i in idx], [1.0, 1.0, 1.0])
    ctrl.setReal([cv["lambda"]], [0.1])
    for s in slaves:
        s.enterInitializationMode()
    for s in slaves:
        s.exitInitializationMode()
    dist = np.where(np.arange(n + 1) * H >= 2.0, 1.0, 0.0)
    out = np.empty((n + 1, 9))
    t0 = 0.0
    for k in range(n):
        if k == WARM:
            t0 = time.perf_counter()
        t = k * H
        y = plant.getReal(p_out)
        ctrl.setReal(c_in, y)
        tau = ctrl.getReal(c_tau)
        plant.setReal(p_in, tau + [dist[k]])
        out[k, :6] = y
        out[k, 6:] = tau
        plant.doStep(t, H)
        ctrl.doStep(t, H)
    t1 = time.perf_counter()
    return (t1 - t0) / (n - WARM)


def case_plant_step(plant_fmu: str, n_steps: str) -> float:
    """One plant FMU alone: fmi2DoStep(1 ms) with constant torque, q0 = (0, pi/4, 0)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    n = int(n_steps)
    md = read_model_description(plant_fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(plant_fmu), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="plant")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    if "q0[2]" in vr:
        s.setReal([vr["q0[2]"]], [0.7853981633974483])
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.setReal([vr[f"tau[{i}]"] for i in (1, 2, 3)], [0.0, 0.5, 0.1])
    for k in range(WARM):  # untimed: the first steps load compiled kernels
        s.doStep(k * H, H)
    t0 = time.perf_counter()
    for k in range(WARM, WARM + n):
        s.doStep(k * H, H)
    t1 = time.perf_counter()
    return (t1 - t0) / n


CASES = {"ssp_ours": case_ssp_ours, "ssp_fmpy": case_ssp_fmpy, "scenario_master": case_scenario_master,
         "hand_loop": case_hand_loop, "plant_step": case_plant_step}


def _child_main(argv) -> None:
    value = CASES[argv[0]](*argv[1:])
    print("RESULT " + json.dumps(value), flush=True)
    os._exit(0)  # fmpy's own loops do not release pythonfmu's static state; skip exit handlers


def _once(case: str, args) -> float:
    proc = subprocess.run([sys.executable, __file__, "--case", case, *map(str, args)], capture_output=True,
                          text=True, timeout=600, cwd=ROOT)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")), None)
    if proc.returncode != 0 or line is None:
        raise SystemExit(f"case {case} {args} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return json.loads(line[7:])


def measure(case: str, *args, repeats: int) -> float:
    """Median seconds per step over ``repeats`` subprocesses."""
    return statistics.median(_once(case, args) for _ in range(repeats))


def measure_pair(a: tuple, b: tuple, repeats: int) -> tuple[float, float, float]:
    """Medians of two cases run alternately (a, b, a, b, ...: the machine's load hits both alike)
    and the median of the per-pair ratios b/a."""
    va, vb = [], []
    for _ in range(repeats):
        va.append(_once(a[0], a[1:]))
        vb.append(_once(b[0], b[1:]))
    return statistics.median(va), statistics.median(vb), statistics.median(y / x for x, y in zip(va, vb))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="subprocesses per measurement (median)")
    args = parser.parse_args()
    from robopid.interop.ssp import export_ssp

    started = time.perf_counter()
    r = args.repeats
    us = 1e6
    with tempfile.TemporaryDirectory(prefix="robopid-bench-") as tmp:
        tmp = Path(tmp)
        dplant, dctrl = build_dummies(tmp)
        paper_toml = scenario_copy(tmp, "paper", ROOT / "fmus" / "NeuroArm3Plant.fmu",
                                   ROOT / "fmus" / "NeuroArm3Controller.fmu", N_PAPER * H)
        dummy_toml = scenario_copy(tmp, "dummy", dplant, dctrl, N_DUMMY * H)
        paper_ssp = export_ssp(paper_toml, tmp / "paper.ssp", variant="nominal")
        dummy_ssp = export_ssp(dummy_toml, tmp / "dummy.ssp", variant="nominal")

        rows = []
        print(f"# bench_master: medians of {r} subprocesses, loop only (from step {WARM}), h = 1 ms; µs per macro step\n")
        print("## Same SSP archive: our master (Jacobi) vs fmpy.ssp.simulation.simulate_ssp\n")
        print("| system | steps | ours | simulate_ssp | ratio | target |")
        print("|---|---|---|---|---|---|")
        for label, ssp, n, target in (("paper (NeuroArm3 plant + controller)", paper_ssp, N_PAPER, 2.0),
                                      ("two do-nothing FMUs", dummy_ssp, N_DUMMY, 3.0)):
            ours, theirs, ratio = measure_pair(("ssp_ours", ssp), ("ssp_fmpy", ssp), r)
            rows.append((label, ours, theirs))
            print(f"| {label} | {n} | {ours * us:.1f} | {theirs * us:.1f} | {ratio:.2f}× faster | "
                  f"≥ {target:g}× {'met' if ratio >= target else 'NOT met'} |", flush=True)

        print("\n## Plant FMU macro-step cost (fmi2DoStep of 1 ms alone, constant torque)\n")
        print("| plant FMU | µs per step |")
        print("|---|---|")
        for label, path in PLANTS.items():
            if path.is_file():
                print(f"| {label}: {path.name} | {measure('plant_step', path, 2000, repeats=r) * us:.1f} |", flush=True)
            else:
                print(f"| {label}: {path.name} | not built (skipped) |", flush=True)

        print("\n## Issue 4: the master's own overhead (scenario's Gauss-Seidel scheme)\n")
        rec = json.dumps([f"plant.{b}[{i}]" for b in ("q", "qd") for i in (1, 2, 3)]
                         + [f"controller.tau[{i}]" for i in (1, 2, 3)])
        dummy, paper, a = measure_pair(("scenario_master", dummy_toml, "[]"), ("scenario_master", paper_toml, "[]"), r)
        hand, dummy_rec, b = measure_pair(("hand_loop", dplant, dctrl, N_DUMMY),
                                          ("scenario_master", dummy_toml, rec), r)
        print("| measurement | µs per step |")
        print("|---|---|")
        print(f"| master, paper scenario (all outputs recorded) | {paper * us:.1f} |")
        print(f"| master, two do-nothing FMUs (all outputs recorded) | {dummy * us:.1f} |")
        print(f"| master, two do-nothing FMUs (recording q, qd, tau) | {dummy_rec * us:.1f} |")
        print(f"| hand-written fmpy loop, two do-nothing FMUs (recording q, qd, tau) | {hand * us:.1f} |")
        print(f"\n(a) paper / do-nothing = {a:.2f}×  (target ≤ 2×: {'met' if a <= 2 else 'NOT met'})")
        print(f"(b) master / hand-written loop = {b:.2f}×  (target ≤ 1.2×: {'met' if b <= 1.2 else 'NOT met'})")
    print(f"\ntotal benchmark wall time {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--case":
        _child_main(sys.argv[2:])
    sys.exit(main())
