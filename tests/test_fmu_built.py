"""Built FMUs, loaded through their binaries by fmpy (slow: marked ``fmu``).

Every case runs in a subprocess of its own (``_run``), so that no case sees another's modules
or state. (Earlier pythonfmu-based FMUs crashed on re-instantiation after a second pythonfmu
library was loaded; ours do not: tests/test_foreign_hosts.py runs 50 such cycles.)
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from child import run_case

pytestmark = pytest.mark.fmu

Q0 = [0.0, math.pi / 4, 0.0]


@pytest.fixture(scope="session")
def fmus(neuroarm3_fmus):
    """The session's NeuroArm3 FMUs (tests/conftest.py) as strings: {"plant", "controller", "dir"}."""
    return {key: str(value) for key, value in neuroarm3_fmus.items()}


def _run(case: str, *args, timeout=600):
    """``_case_<case>(*args)`` of this module in a fresh Python; its JSON result (tests/child.py)."""
    return run_case("test_fmu_built", case, *args, timeout=timeout, tail=3000)


# -- helpers used inside the subprocesses ----------------------------------------------------
def _open(path, name):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return fmu, vr


def _start(fmu, vr, reals=None, integers=None):
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    for name, value in (reals or {}).items():
        fmu.setReal([vr[name]], [value])
    for name, value in (integers or {}).items():
        fmu.setInteger([vr[name]], [value])


def _names(prefix, n=3):
    return [f"{prefix}[{i + 1}]" for i in range(n)]


def _loop(plant_path, ctrl_path, h, stop, lam=0.5, q_ref=1.0):
    """Closed loop written here: at t_k plant outputs -> controller inputs -> tau -> plant,
    then both doStep(t_k, h). Returns (times, q rows)."""
    plant, pvr = _open(plant_path, "plant")
    ctrl, cvr = _open(ctrl_path, "controller")
    n = 3
    _start(plant, pvr, {f"q0[{i + 1}]": Q0[i] for i in range(n)})
    plant.exitInitializationMode()
    q_vr = [pvr[x] for x in _names("q")]
    qd_vr = [pvr[x] for x in _names("qd")]
    q, qd = plant.getReal(q_vr), plant.getReal(qd_vr)
    reals = {"lambda": lam, **{f"q_ref[{i + 1}]": q_ref for i in range(n)},
             **{f"q[{i + 1}]": q[i] for i in range(n)}, **{f"qd[{i + 1}]": qd[i] for i in range(n)},
             **{f"tau_max[{i + 1}]": 0.0 for i in range(n)}}
    _start(ctrl, cvr, reals)
    ctrl.exitInitializationMode()
    c_in = [cvr[x] for x in _names("q") + _names("qd")]
    tau_vr = [cvr[x] for x in _names("tau")]
    p_tau = [pvr[x] for x in _names("tau")]
    steps = int(round(stop / h))
    times, rows = [0.0], [q]
    for k in range(steps):
        t = k * h
        ctrl.setReal(c_in, q + qd)
        plant.setReal(p_tau, ctrl.getReal(tau_vr))
        plant.doStep(t, h)
        ctrl.doStep(t, h)
        q, qd = plant.getReal(q_vr), plant.getReal(qd_vr)
        times.append((k + 1) * h)
        rows.append(q)
    for fmu in (plant, ctrl):
        fmu.terminate()
        fmu.freeInstance()
    return times, rows


def _case_validate(path):
    from fmpy.validation import validate_fmu

    return validate_fmu(path)


def _case_standalone(path, outputs):
    from fmpy import simulate_fmu

    result = simulate_fmu(path, stop_time=0.5, step_size=1e-3, output_interval=0.1, output=outputs)
    return {name: result[name].tolist() for name in result.dtype.names}


def _case_plant_open_loop(path, schedule):
    """Drive the plant with tau(t) through simulate_fmu inputs; ``schedule`` = list of step sizes."""
    from fmpy import simulate_fmu

    if schedule is None:
        t = np.linspace(0.0, 1.0, 1001)
        signal = np.zeros(t.size, dtype=[("time", "f8")] + [(f"tau[{i + 1}]", "f8") for i in range(3)])
        signal["time"] = t
        signal["tau[1]"] = 0.5
        signal["tau[2]"] = 2.0 * np.sin(3.0 * t)
        signal["tau[3]"] = -0.3
        result = simulate_fmu(path, stop_time=1.0, step_size=1e-3, output_interval=1e-3,
                              # a tumbling open-loop arm: finer substeps than the default (which is
                              # sized for the paper's closed loops, docs/fmus.md)
                              start_values={"q0[2]": Q0[1], "max_substep": 2.5e-4}, input=signal,
                              output=_names("q") + _names("qd"))
        return {"time": result["time"].tolist(), "q": [result[x].tolist() for x in _names("q")]}
    plant, vr = _open(path, "plant")
    _start(plant, vr, {"q0[2]": Q0[1], "tau[1]": 0.5, "tau[3]": -0.3, "max_substep": 2.5e-4})
    plant.exitInitializationMode()
    t, out = 0.0, []
    for k, h in enumerate(schedule):
        plant.doStep(t, h)
        t = sum(schedule[: k + 1])
        out.append([t] + plant.getReal([vr[x] for x in _names("q")]))
    return out


def _case_controller_scripted(path, lam, steps, h):
    """Controller driven by a scripted plant signal: returns rows (t, q, qd, q_ref, tau, u)."""
    ctrl, vr = _open(path, "controller")
    q_of = lambda t: [Q0[0] + 0.2 * math.sin(2 * t), Q0[1] + 0.1 * t, Q0[2] - 0.3 * math.sin(t)]
    qd_of = lambda t: [0.4 * math.cos(2 * t), 0.1, -0.3 * math.cos(t)]
    q_ref = [1.0, 1.0, 1.0]
    reals = {"lambda": lam, **{f"q[{i + 1}]": q_of(0)[i] for i in range(3)},
             **{f"qd[{i + 1}]": qd_of(0)[i] for i in range(3)},
             **{f"q_ref[{i + 1}]": q_ref[i] for i in range(3)},
             **{f"tau_max[{i + 1}]": 0.0 for i in range(3)}}
    _start(ctrl, vr, reals)
    ctrl.exitInitializationMode()
    rows = []
    ins = [vr[x] for x in _names("q") + _names("qd") + _names("q_ref")]
    outs = [vr[x] for x in _names("tau") + _names("u")]
    for k in range(steps):
        t = k * h
        inputs = q_of(t) + qd_of(t) + q_ref
        ctrl.setReal(ins, inputs)
        values = ctrl.getReal(outs)
        rows.append([t] + inputs + values)
        ctrl.doStep(t, h)
    return rows


def _case_loop(plant_path, ctrl_path, h, stop, lam):
    return _loop(plant_path, ctrl_path, h, stop, lam)


def _case_state(path, kind):
    """get state -> run -> set state -> rerun; and serialize -> fresh instance -> rerun."""
    fmu, vr = _open(path, "a")
    n = 3
    if kind == "plant":
        _start(fmu, vr, {"q0[2]": Q0[1], "tau[1]": 0.4, "tau[2]": 1.0})
        ins = [vr[x] for x in _names("tau")]
        outs = [vr[x] for x in _names("q") + _names("qd") + _names("qdd") + _names("ee")]
    else:
        _start(fmu, vr, {"q[2]": Q0[1], "q_ref[1]": 1.0, "q_ref[2]": 1.0, "q_ref[3]": 1.0,
                         "sample_time": 0.003})
        ins = [vr[x] for x in _names("q") + _names("qd")]
        outs = [vr[x] for x in _names("tau") + _names("u")]
    fmu.exitInitializationMode()

    def run(f, k0, count):
        rows = []
        for k in range(k0, k0 + count):
            t = k * 1e-3
            f.setReal(ins, [0.1 * math.sin(t * (j + 1)) + (Q0[j % n] if kind != "plant" and j < n else 0.0)
                            for j in range(len(ins))])
            rows.append(f.getReal(outs))
            f.doStep(t, 1e-3)
        rows.append(f.getReal(outs))
        return rows

    run(fmu, 0, 7)
    state = fmu.getFMUstate()
    first = run(fmu, 7, 20)
    fmu.setFMUstate(state)
    again = run(fmu, 7, 20)
    blob = bytes(fmu.serializeFMUstate(state))
    fmu.freeFMUstate(state)
    other, _ = _open(path, "b")
    other.instantiate()
    other.setupExperiment(startTime=0.0)
    other.enterInitializationMode()
    other.exitInitializationMode()
    restored = other.deSerializeFMUstate(blob)
    other.setFMUstate(restored)
    fresh = run(other, 7, 20)
    # two live instances do not share state: stepping one leaves the other unchanged
    before = other.getReal(outs)
    run(fmu, 27, 5)  # fmu continues from its own time (27 ms)
    after = other.getReal(outs)
    return {"first": first, "again": again, "fresh": fresh, "isolated": before == after,
            "blob_header": blob[:8].decode("ascii"),  # the shim's header, then the slave's JSON
            "blob_is_json": json.loads(blob[24:].decode("utf-8"))["format"]}


def _case_cycles(path, count):
    import psutil

    fmu, vr = _open(path, "cycles")
    rss = []
    for k in range(count + 20):
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1e-3)
        fmu.terminate()
        fmu.freeInstance()
        if k == 19:  # after warm-up (imports, JIT, allocator pools)
            rss.append(psutil.Process().memory_info().rss)
    rss.append(psutil.Process().memory_info().rss)
    return rss


def _case_container(plant_path, ctrl_path, h, stop, lam, workdir):
    """fmpy's container FMU (fmpy.container_fmu) combining plant and controller, run by simulate_fmu."""
    from fmpy import read_model_description, simulate_fmu
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component, Configuration, Connection
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, ModelVariable

    pmd, cmd = read_model_description(plant_path), read_model_description(ctrl_path)
    pv = {v.name: v for v in pmd.modelVariables}
    cv = {v.name: v for v in cmd.modelVariables}
    plant = Component(name="plant", filename=Path(plant_path), modelDescription=pmd)
    ctrl = Component(name="controller", filename=Path(ctrl_path), modelDescription=cmd)
    # the container binary expects the independent variable first
    variables = [ModelVariable(type="Real", variability="continuous", causality="independent", name="time")]
    mappings = {}
    for i in range(3):
        out = ModelVariable(type="Real", variability="continuous", causality="output",
                            initial="calculated", name=f"q[{i + 1}]")
        variables.append(out)
        mappings[out] = [(plant, pv[f"q[{i + 1}]"])]
    for i in range(3):
        par = ModelVariable(type="Real", variability="fixed", causality="parameter",
                            name=f"q0[{i + 1}]", start=repr(Q0[i]))
        variables.append(par)
        mappings[par] = [(plant, pv[f"q0[{i + 1}]"]), (ctrl, cv[f"q[{i + 1}]"])]
        ref = ModelVariable(type="Real", variability="fixed", causality="parameter",
                            name=f"q_ref[{i + 1}]", start="1.0")
        variables.append(ref)
        mappings[ref] = [(ctrl, cv[f"q_ref[{i + 1}]"])]
        lim = ModelVariable(type="Real", variability="fixed", causality="parameter",
                            name=f"tau_max[{i + 1}]", start="0.0")
        variables.append(lim)
        mappings[lim] = [(ctrl, cv[f"tau_max[{i + 1}]"])]
    lam_var = ModelVariable(type="Real", variability="fixed", causality="parameter", name="lambda",
                            start=repr(lam))
    variables.append(lam_var)
    mappings[lam_var] = [(ctrl, cv["lambda"])]
    md = ModelDescription(fmiVersion="2.0", modelName="ClosedLoop", instantiationToken="",
                          defaultExperiment=DefaultExperiment(stopTime=str(stop), stepSize=str(h)),
                          coSimulation=CoSimulation(fixedInternalStepSize=h),
                          modelVariables=variables)
    import copy

    def f64(variable):
        # fmpy 0.3.32 writes the connection's type as "Real", which its own container binary
        # rejects ("expected Float64"); the mappings are converted, the connections are not
        variable = copy.copy(variable)
        variable.type = "Float64"
        return variable

    connections = []
    for i in range(3):
        connections.append(Connection(plant, [f64(pv[f"q[{i + 1}]"])], ctrl, [f64(cv[f"q[{i + 1}]"])]))
        connections.append(Connection(plant, [f64(pv[f"qd[{i + 1}]"])], ctrl, [f64(cv[f"qd[{i + 1}]"])]))
        connections.append(Connection(ctrl, [f64(cv[f"tau[{i + 1}]"])], plant, [f64(pv[f"tau[{i + 1}]"])]))
    config = Configuration(parallelDoStep=False, modelDescription=md, components=[plant, ctrl],
                           connections=connections, variableMappings=mappings)
    unzipdir = Path(workdir) / "container"
    unzipdir.mkdir(parents=True, exist_ok=True)
    filename = Path(workdir) / "ClosedLoop.fmu"
    create_container_fmu(config, unzipdir, filename)
    result = simulate_fmu(filename, stop_time=stop, step_size=h, output_interval=h,
                          output=_names("q"))
    return {"time": result["time"].tolist(), "q": [result[x].tolist() for x in _names("q")]}


# -- independent references --------------------------------------------------------------------
def _robot_of(fmu_path):
    """The Robot the FMU was built from (its resources/robot.json), for the references."""
    import zipfile

    from robopid.dynamics.rodrigues import Robot
    from robopid.fmus.runtime.robot_json import chain_from_dict

    with zipfile.ZipFile(fmu_path) as archive:
        return Robot(chain_from_dict(json.loads(archive.read("resources/robot.json"))))


def _analytic_step(lam, t):
    """Unit-step response of (λs/4 + 1)/(λs + 1)^4 (python-control-free: scipy.signal)."""
    from scipy import signal

    num = [lam / 4, 1.0]
    den = np.poly1d([lam, 1.0]) ** 4
    _, y = signal.step(signal.lti(num, den.coeffs), T=np.asarray(t))
    return y


# -- tests --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["plant", "controller"])
def test_validate_fmu_reports_no_problems(fmus, kind):
    assert _run("validate", fmus[kind]) == []


def test_model_description_has_units_structure_and_flags(fmus):
    from fmpy import read_model_description

    md = read_model_description(fmus["controller"])
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["q[1]"].unit == "rad" and by_name["q[1]"].displayUnit == "deg"
    assert by_name["kp"].causality == "calculatedParameter"
    assert all(v.description for v in md.modelVariables)
    assert md.variableNamingConvention == "structured"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.defaultExperiment.stopTime == "20.0" and md.defaultExperiment.stepSize == "0.001"
    tau_deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert set(tau_deps["tau[1]"]) == {f"{p}[{i}]" for p in ("q", "qd", "q_ref") for i in (1, 2, 3)}
    pmd = read_model_description(fmus["plant"])
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in pmd.outputs}
    assert deps["q[1]"] == [] and deps["ee[2]"] == []
    assert set(deps["qdd[1]"]) == {f"{p}[{i}]" for p in ("tau", "tau_dist") for i in (1, 2, 3)}
    units = {u.name: u for u in pmd.unitDefinitions}
    assert units["N.m"].baseUnit.kg == 1 and units["N.m"].baseUnit.m == 2 and units["N.m"].baseUnit.s == -2


@pytest.mark.parametrize("kind,outputs", [("plant", ["q[2]", "ee[3]"]), ("controller", ["tau[2]", "u[1]"])])
def test_simulate_fmu_runs_each_fmu_standalone(fmus, kind, outputs):
    result = _run("standalone", fmus[kind], outputs)
    assert len(result["time"]) == 6 and all(np.all(np.isfinite(result[o])) for o in outputs)


def _reference_open_loop(robot, t_grid, tau_of, rtol=1e-12):
    """robopid's forward dynamics integrated by scipy's DOP853 at tight tolerance, tau ZOH per step."""
    from scipy.integrate import solve_ivp

    x = np.concatenate([Q0, np.zeros(3)])
    out = [x[:3].copy()]
    for t0, t1 in zip(t_grid[:-1], t_grid[1:]):
        tau = tau_of(t0)
        sol = solve_ivp(lambda _t, s: np.concatenate([s[3:], robot.forward_dynamics(s[:3], s[3:], tau)]),
                        (t0, t1), x, method="DOP853", rtol=rtol, atol=1e-13)
        x = sol.y[:, -1]
        out.append(x[:3].copy())
    return np.array(out)


def test_plant_matches_scipy_reference_with_time_varying_torque(fmus):
    result = _run("plant_open_loop", fmus["plant"], None)
    t = np.array(result["time"])
    q = np.array(result["q"]).T
    # fmpy applies the input at each communication point and holds it over the step
    ref = _reference_open_loop(_robot_of(fmus["plant"]), t,
                               lambda s: np.array([0.5, 2.0 * np.sin(3.0 * s), -0.3]))
    assert q.shape == ref.shape
    assert np.max(np.abs(q - ref)) < 1e-8


def test_plant_variable_communication_steps_give_the_same_result(fmus):
    rng = np.random.default_rng(1)
    schedule = list(rng.uniform(0.2e-3, 3e-3, size=300))
    rows = np.array(_run("plant_open_loop", fmus["plant"], schedule))
    t = np.concatenate([[0.0], rows[:, 0]])
    ref = _reference_open_loop(_robot_of(fmus["plant"]), t, lambda s: np.array([0.5, 0.0, -0.3]))
    assert np.max(np.abs(rows[:, 1:] - ref[1:])) < 1e-8


def test_controller_gives_the_torques_of_eqs_10_and_13(fmus):
    lam, h, steps = 0.5, 1e-3, 400
    rows = np.array(_run("controller_scripted", fmus["controller"], lam, steps, h))
    robot = _robot_of(fmus["controller"])
    kp, ki, kd, tf = 1 / lam**2, 1 / (4 * lam**3), 3 / (2 * lam), lam / 4
    q_f = rows[0, 1:4].copy()          # bumpless: filter starts at the measurement
    z = kp * q_f / ki                  # and the integral so that u = 0 at rest
    worst = 0.0
    for row in rows:
        q, qd, q_ref = row[1:4], row[4:7], row[7:10]
        u = -kp * q_f - kd * (q - q_f) / tf + ki * z                                  # eq 13
        tau = robot.inertia(q) @ u + robot.coriolis(q, qd) @ qd - robot.gravity(q)    # eq 10
        worst = max(worst, np.max(np.abs(row[13:16] - u)) / (1 + np.max(np.abs(u))),
                    np.max(np.abs(row[10:13] - tau)) / (1 + np.max(np.abs(tau))))
        a = math.exp(-h / tf)           # exact step of the filter and the integral, q held
        z = z + h * (q_ref - q) - tf * (1 - a) * (q_f - q)
        q_f = q + a * (q_f - q)
    assert worst < 1e-10


def test_closed_loop_response_is_the_analytic_one_and_converges_linearly(fmus):
    lam, stop = 0.5, 3.0
    errors = []
    for h in (2e-3, 1e-3, 5e-4):
        times, rows = _run("loop", fmus["plant"], fmus["controller"], h, stop, lam)
        q = np.array(rows)
        y = _analytic_step(lam, times)
        worst = 0.0
        for j in range(3):
            step = 1.0 - Q0[j]
            worst = max(worst, np.max(np.abs((q[:, j] - Q0[j]) / step - y)))
        errors.append(worst)
    assert errors[1] <= 0.01, errors          # ≤ 1 % of the step at h = 1 ms
    assert errors[1] <= 0.55 * errors[0] and errors[2] <= 0.55 * errors[1], errors


@pytest.mark.parametrize("kind", ["plant", "controller"])
def test_state_get_set_and_serialization_are_bitwise(fmus, kind):
    result = _run("state", fmus[kind], kind)
    assert result["first"] == result["again"]
    assert result["first"] == result["fresh"]
    assert result["isolated"] and result["blob_is_json"] == "robopid-fmu-state/1"
    assert result["blob_header"] == "RPIDSTA1"  # length and checksum follow (tests/test_fmu_states.py)


@pytest.mark.parametrize("kind", ["plant", "controller"])
def test_instantiate_free_cycles_do_not_grow_memory(fmus, kind):
    before, after = _run("cycles", fmus[kind], 200)
    assert after - before < 8 * 2**20, f"RSS grew by {(after - before) / 2**20:.1f} MiB"


def test_fmpy_container_gives_the_closed_loop_result(fmus, tmp_path):
    lam, h, stop = 0.5, 1e-3, 2.0
    container = _run("container", fmus["plant"], fmus["controller"], h, stop, lam, str(tmp_path))
    times, rows = _run("loop", fmus["plant"], fmus["controller"], h, stop, lam)
    q_loop = np.array(rows)
    q_cont = np.array(container["q"]).T
    t = np.array(container["time"])
    y = _analytic_step(lam, t)
    for j in range(3):
        step = 1.0 - Q0[j]
        # the container exchanges values once per step: same response within the sampling error
        assert np.max(np.abs((q_cont[:, j] - Q0[j]) / step - y)) < 0.01
    n = min(len(q_loop), len(q_cont))
    assert np.max(np.abs(q_cont[:n] - q_loop[:n])) < 0.01 * (1 - Q0[1])
