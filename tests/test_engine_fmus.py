"""Plant FMUs on Pinocchio and MuJoCo against our plant FMU, in the paper's closed loop (marked ``fmu``).

Same URDF, same controller FMU, the paper's Fig. 6 settings (λ = 0.1 s, q0 = (0, π/4, 0),
q_ref = 1 rad, unit load disturbance on joint 1 from t = 2 s, h = 1 ms, Gauss–Seidel,
5 s). Every closed loop runs in a subprocess of its own (a clean process per engine: its
Python modules and compiled code do not meet another engine's).

References, all independent of the engine under test:

* our plant FMU (Rodrigues dynamics, RK4 with 1 ms substeps) for the Pinocchio plant, which
  integrates with the same RK4 rule, so only the dynamics differ (ABA vs Rodrigues): 1e-8 rad;
* our plant FMU with the adaptive DOP853 at 1e-12 for the MuJoCo plant, whose RK4 runs at
  its own ``timestep``: its error is RK4's global error, O(timestep⁴);
* the analytic nominal response (λs/4 + 1)/(λs + 1)⁴ (scipy.signal) for every plant.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from child import run_case

pytestmark = pytest.mark.fmu

HERE = Path(__file__).resolve().parent
Q0 = [0.0, math.pi / 4, 0.0]
LAMBDA = 0.1
STOP, STEP, T_DIST = 5.0, 1e-3, 2.0


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """NeuroArm-3 plant, controller and engine plants built once: {"plant", "controller", "pinocchio", "mujoco"}."""
    from fmpy.validation import validate_fmu

    from robopid.fmus.build.builder import build_robot_fmus

    out = tmp_path_factory.mktemp("engine_fmus")
    paths = build_robot_fmus("neuroarm3", "NeuroArm3", dest_dir=out, engines=("pinocchio", "mujoco"))
    for path in paths:
        assert validate_fmu(str(path)) == [], path
    return dict(zip(("plant", "controller", "pinocchio", "mujoco"), map(str, paths)))


def closed_loop(plant, controller, mass_factor=1.0, plant_parameters=None, stop=STOP):
    """Simulate the paper's loop in this process; {"time": [...], "q": [[...] per joint]}."""
    from robopid.cosim import Component, Constant, CouplingScheme, Experiment, Step, System, simulate

    params = {f"q0[{i + 1}]": v for i, v in enumerate(Q0)}
    params.update({f"mass_factor[{i + 1}]": mass_factor for i in range(3)})
    params.update(plant_parameters or {})
    names = [f"q[{i + 1}]" for i in range(3)] + [f"qd[{i + 1}]" for i in range(3)]
    connections = [(f"plant.{n}", f"controller.{n}") for n in names]
    connections += [(f"controller.tau[{i + 1}]", f"plant.tau[{i + 1}]") for i in range(3)]
    from robopid.cosim import Connection

    system = System(
        components=[Component("plant", plant, parameters=params),
                    Component("controller", controller, parameters={"lambda": LAMBDA})],
        connections=[Connection.between(a, b) for a, b in connections],
        stimuli={**{f"controller.q_ref[{i + 1}]": Constant(1.0) for i in range(3)},
                 "plant.tau_dist[1]": Step(time_s=T_DIST, before=0.0, after=1.0)})
    results = simulate(system, Experiment(0.0, stop, STEP, CouplingScheme.GAUSS_SEIDEL),
                       record=[f"plant.q[{i + 1}]" for i in range(3)])
    return {"time": results.time.tolist(), "q": [results[f"plant.q[{i + 1}]"].tolist() for i in range(3)]}


def run_loop(*args, **kwargs):
    """:func:`closed_loop` in a fresh Python; arrays back: (time (N,), q (3, N))."""
    out = run_case("test_engine_fmus", "closed_loop", args, kwargs)
    return np.array(out["time"]), np.array(out["q"])


def _case_closed_loop(args, kwargs):
    """The child's side of :func:`run_loop` (tests/child.py runs ``_case_<name>``)."""
    return closed_loop(*args, **kwargs)


def analytic_response(time):
    """Unit step response of (λs/4 + 1)/(λs + 1)⁴ at ``time`` (s), shape (N,)."""
    from scipy import signal

    num = [LAMBDA / 4, 1.0]
    den = np.polynomial.polynomial.polypow([1.0, LAMBDA], 4)[::-1]
    _, y = signal.step(signal.lti(num, den), T=time)
    return y


def overshoot(time, q, start):
    """Overshoot of each joint's step to 1 rad before the disturbance, fraction of the step."""
    before = time < T_DIST
    return np.array([(q[i, before].max() - 1.0) / (1.0 - start[i]) for i in range(3)])


# -- the engine plant slaves in-process (no FMU built) --------------------------------------------
@pytest.fixture(scope="module")
def resources(tmp_path_factory):
    """A resources folder as an engine plant FMU carries it: robot.json + robot.urdf (NeuroArm-3)."""
    import shutil

    import robopid
    from robopid.fmus.runtime.engine_plant import URDF_FILE
    from robopid.fmus.runtime.robot_json import chain_to_json
    from robopid.fmus.runtime.slave_base import ROBOT_FILE

    folder = tmp_path_factory.mktemp("engine_resources")
    path = robopid.builtin_urdf_path("neuroarm3")
    (folder / ROBOT_FILE).write_text(chain_to_json(robopid.load_robot(path).model), encoding="utf-8")
    shutil.copyfile(path, folder / URDF_FILE)
    return str(folder)


def _slave(kind, resources, **values):
    from robopid.fmus.runtime.engine_plant import ENGINE_SLAVES

    slave = ENGINE_SLAVES[kind](instance_name=kind, resources=resources)
    for name, value in values.items():
        var = next(v for v in slave.vars.values() if v.name == name)
        if type(var).__name__ == "Integer":
            slave.set_integer([var.value_reference], [int(value)])
        else:
            slave.set_real([var.value_reference], [float(value)])
    return slave


def _get(slave, names):
    vrs = [next(v.value_reference for v in slave.vars.values() if v.name == n) for n in names]
    return np.array(slave.get_real(vrs))


def _names(prefix, n=3):
    return [f"{prefix}[{i + 1}]" for i in range(n)]


@pytest.mark.parametrize("kind", ["pinocchio", "mujoco"])
def test_engine_slave_outputs_before_init_and_qdd_feedthrough(kind, resources):
    """q = q0 before initialization; qdd = our Rodrigues forward dynamics at (q0, 0, tau) (independent)."""
    import robopid

    robot = robopid.load_robot("neuroarm3")
    tau = np.array([0.5, -1.0, 0.25])
    slave = _slave(kind, resources, **{"q0[2]": Q0[1], "mass_factor[3]": 1.3,
                                       **{f"tau[{i + 1}]": t for i, t in enumerate(tau)}})
    assert _get(slave, _names("q")).tolist() == Q0
    true = robot.with_mass_factors(np.array([1.0, 1.0, 1.3]))
    np.testing.assert_allclose(_get(slave, _names("qdd")), true.forward_dynamics(np.array(Q0), np.zeros(3), tau),
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(_get(slave, _names("ee")), robot.end_effector(np.array(Q0)), atol=1e-12)


@pytest.mark.parametrize("kind, name, value, message", [
    ("pinocchio", "integrator", 5, "integrator = 5"),
    ("pinocchio", "max_substep", 0.0, "max_substep = 0.0"),
    ("mujoco", "integrator", 9, "integrator = 9"),
    ("mujoco", "timestep", -1e-4, "timestep = -0.0001"),
    ("mujoco", "mass_factor[2]", 0.0, r"mass_factor\[2\] = 0.0"),
])
def test_engine_slave_bad_parameter_is_named(kind, name, value, message, resources):
    slave = _slave(kind, resources, **{name: value})
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    with pytest.raises(ValueError, match=message):
        slave.exit_initialization_mode()


@pytest.mark.parametrize("kind", ["pinocchio", "mujoco"])
def test_engine_slave_state_round_trip(kind, resources):
    slave = _slave(kind, resources, **{"q0[2]": Q0[1], "tau[1]": 0.3})
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    for k in range(5):
        assert slave.do_step(k * 1e-3, 1e-3)
    state = slave._fmu_state_from_bytes(slave._fmu_state_to_bytes(slave._get_fmu_state()))
    first = []
    for k in range(5):
        slave.do_step((5 + k) * 1e-3, 1e-3)
        first.append(_get(slave, _names("q") + _names("qd")))
    fresh = _slave(kind, resources)
    fresh._set_fmu_state(state)
    for k in range(5):
        fresh.do_step((5 + k) * 1e-3, 1e-3)
        assert _get(fresh, _names("q") + _names("qd")).tobytes() == first[k].tobytes()


# -- results shared by the tests (each loop simulated once) ---------------------------------------
@pytest.fixture(scope="module")
def loops(fmus):
    cache = {}

    def get(plant, mass_factor=1.0, **params):
        key = (plant, mass_factor, tuple(sorted(params.items())))
        if key not in cache:
            cache[key] = run_loop(fmus[plant], fmus["controller"], mass_factor, params)
        return cache[key]

    return get


@pytest.mark.parametrize("mass_factor", [1.0, 1.3])
def test_pinocchio_plant_matches_our_plant(loops, mass_factor):
    t, ours = loops("plant", mass_factor)
    t2, pin = loops("pinocchio", mass_factor)
    assert np.array_equal(t, t2)
    dq = np.abs(pin - ours).max()
    print(f"Pinocchio vs our plant, mass factor {mass_factor}: max |dq| = {dq:.3e} rad")
    assert dq < 1e-8


def test_mujoco_plant_converges_to_the_reference_with_its_timestep(loops):
    """MuJoCo RK4's global error is O(timestep⁴): each halving divides |Δq| by ~16 (≥ 8 asserted)."""
    _, reference = loops("plant", 1.0, integrator=2, tolerance=1e-12)
    errors = {}
    for timestep in (1e-3, 5e-4, 2.5e-4):
        _, q = loops("mujoco", 1.0, timestep=timestep)
        errors[timestep] = float(np.abs(q - reference).max())
    print("MuJoCo RK4 vs DOP853 reference, max |dq| by timestep:", errors)
    e = list(errors.values())
    assert e[0] < 1e-11  # one RK4 step per 1 ms communication step, as our plant's default
    assert e[1] < e[0] / 8  # 4th order: ~16 measured
    assert e[2] < e[1] / 4  # 2.5e-4 s reaches the rounding floor (~1e-15 rad)


def test_mujoco_default_timestep_agrees_with_our_plant(loops):
    """Default timestep 0.1 ms: MuJoCo's error ~1e-13; what is left is our plant's RK4 at 1 ms."""
    _, ours = loops("plant", 1.0)
    _, reference = loops("plant", 1.0, integrator=2, tolerance=1e-12)
    _, mj = loops("mujoco", 1.0)
    ours_error = np.abs(ours - reference).max()
    dq = np.abs(mj - ours).max()
    print(f"MuJoCo (0.1 ms) vs our plant: max |dq| = {dq:.3e} rad; our plant vs DOP853: {ours_error:.3e}")
    assert dq < 1e-8
    assert np.abs(mj - reference).max() < 1e-10


VISCOUS = {f"viscous_friction[{i + 1}]": b for i, b in enumerate((0.5, 0.3, 0.2))}
COULOMB = {f"coulomb_friction[{i + 1}]": fc for i, fc in enumerate((0.2, 0.1, 0.3))}


def test_pinocchio_plant_with_friction_matches_our_plant(loops):
    """Viscous and Coulomb friction (the same parameters on both plants) change the loop, alike."""
    _, ours = loops("plant", 1.0, **VISCOUS, **COULOMB)
    _, pin = loops("pinocchio", 1.0, **VISCOUS, **COULOMB)
    _, frictionless = loops("plant", 1.0)
    dq = np.abs(pin - ours).max()
    print(f"with friction: Pinocchio vs our plant max |dq| = {dq:.3e} rad; friction effect "
          f"{np.abs(ours - frictionless).max():.3e} rad")
    assert dq < 1e-8
    assert np.abs(ours - frictionless).max() > 1e-3


def test_mujoco_plant_with_viscous_friction_agrees_with_the_reference(loops):
    """MuJoCo's joint damping is the contract's viscous friction: against our plant's DOP853."""
    _, reference = loops("plant", 1.0, integrator=2, tolerance=1e-12, **VISCOUS)
    _, mj = loops("mujoco", 1.0, **VISCOUS)
    _, frictionless = loops("mujoco", 1.0)
    dq = np.abs(mj - reference).max()
    print(f"with viscous friction: MuJoCo (0.1 ms) vs DOP853 max |dq| = {dq:.3e} rad")
    assert dq < 1e-10
    assert np.abs(mj - frictionless).max() > 1e-3


@pytest.mark.parametrize("plant", ["plant", "pinocchio", "mujoco"])
def test_nominal_closed_loop_meets_the_analytic_response(loops, plant):
    t, q = loops(plant, 1.0)
    before = t < T_DIST
    y = analytic_response(t[before])
    for i in range(3):
        expected = Q0[i] + (1.0 - Q0[i]) * y
        err = np.abs(q[i, before] - expected).max() / abs(1.0 - Q0[i])
        assert err < 0.01, f"{plant} joint {i + 1}: max deviation {err:.3%} of the step"


def test_mass_variation_behaviour_agrees_across_plants(loops):
    """+30 % masses: overshoot per joint and the change of the response agree across plants."""
    plants = ("plant", "pinocchio", "mujoco")
    shoots = {p: overshoot(*loops(p, 1.3), Q0) for p in plants}
    effect = {p: loops(p, 1.3)[1] - loops(p, 1.0)[1] for p in plants}
    print("overshoot at +30 % per joint:", {p: v.tolist() for p, v in shoots.items()})
    print("max |q(+30 %) - q(nominal)| per joint:", {p: np.abs(v).max(axis=1).tolist() for p, v in effect.items()})
    for p in ("pinocchio", "mujoco"):
        np.testing.assert_allclose(shoots[p], shoots["plant"], atol=1e-6)
        np.testing.assert_allclose(effect[p], effect["plant"], atol=1e-9)
    # the mass variation changes the response at all (else the comparison says nothing)
    assert np.abs(effect["plant"]).max() > 1e-3


# -- the swap scenario: a variant replaces the plant FMU ------------------------------------------
def _scenario_copy(fmus, tmp_path, text=None):
    import shutil

    (tmp_path / "fmus").mkdir()
    (tmp_path / "scenarios").mkdir()
    names = {"plant": "NeuroArm3Plant", "controller": "NeuroArm3Controller",
             "pinocchio": "NeuroArm3PinocchioPlant", "mujoco": "NeuroArm3MujocoPlant"}
    for key, name in names.items():
        shutil.copy(fmus[key], tmp_path / "fmus" / f"{name}.fmu")
    source = (HERE.parent / "scenarios" / "swap_plants.toml").read_text(encoding="utf-8")
    path = tmp_path / "scenarios" / "swap_plants.toml"
    path.write_text(text(source) if text else source, encoding="utf-8")
    return path


def test_swap_scenario_selects_each_plant_fmu(fmus, tmp_path):
    from robopid.scenario import load_scenario, resolve_scenario
    from robopid.runs import variant_job

    resolved = resolve_scenario(load_scenario(_scenario_copy(fmus, tmp_path)), require_binaries=True)
    plants = {label: Path(c["fmu"]).name for label in resolved.parameters
              for c in variant_job(resolved, label)["components"] if c["name"] == "plant"}
    assert plants == {"rodrigues nominal": "NeuroArm3Plant.fmu", "pinocchio nominal": "NeuroArm3PinocchioPlant.fmu",
                      "mujoco nominal": "NeuroArm3MujocoPlant.fmu", "rodrigues +30%": "NeuroArm3Plant.fmu",
                      "pinocchio +30%": "NeuroArm3PinocchioPlant.fmu", "mujoco +30%": "NeuroArm3MujocoPlant.fmu"}
    controllers = {Path(c["fmu"]).name for label in resolved.parameters
                   for c in variant_job(resolved, label)["components"] if c["name"] == "controller"}
    assert controllers == {"NeuroArm3Controller.fmu"}
    assert resolved.parameters["pinocchio +30%"]["plant"]["mass_factor[2]"] == 1.3


def test_swap_scenario_rejects_a_replacement_without_the_plant_contract(fmus, tmp_path):
    from robopid.scenario import ScenarioError, load_scenario

    path = _scenario_copy(fmus, tmp_path, lambda s: s.replace(
        'fmu.plant = "../fmus/NeuroArm3MujocoPlant.fmu"\n"plant.mass_factor"',
        'fmu.plant = "../fmus/NeuroArm3Controller.fmu"\n"plant.mass_factor"'))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    text = str(info.value)
    assert "variants[6].fmu.plant: NeuroArm3Controller.fmu has no variable 'tau_dist[1]'" in text
    assert "variants[6].fmu.plant: NeuroArm3Controller.fmu: q[1] has causality input, NeuroArm3Plant.fmu has output" in text
    path.write_text(path.read_text(encoding="utf-8").replace("fmu.plant", "fmu.ctrl", 1), encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"variants\[1\]\.fmu\.ctrl: unknown component 'ctrl'"):
        load_scenario(path)


# --- bad input: the engine plants answer like our plant (tests/test_fmu_reliability.py harness) --

ENGINE_CASES = {
    "pinocchio": [
        ("mass factor negative", [("enter", {"mass_factor[2]": -1.0}), ("exit",)], 3, "mass_factor[2] = -1.0"),
        ("unknown integrator", [("enter", {"integrator": 9}), ("exit",)], 3, "integrator = 9"),
        ("max_substep zero", [("enter", {"max_substep": 0.0}), ("exit",)], 3, "max_substep = 0.0"),
        ("viscous friction negative", [("enter", {"viscous_friction[1]": -0.1}), ("exit",)], 3,
         "viscous_friction[1] = -0.1"),
    ],
    "mujoco": [
        ("mass factor nan", [("enter", {"mass_factor[1]": math.nan}), ("exit",)], 3, "mass_factor[1] = nan"),
        ("timestep zero", [("enter", {"timestep": 0.0}), ("exit",)], 3, "timestep = 0.0"),
        ("coulomb friction (not modelled by MuJoCo)", [("enter", {"coulomb_friction[2]": 0.3}), ("exit",)], 3,
         "coulomb_friction[2] = 0.3"),
    ],
}
COMMON_ENGINE_CASES = [
    ("doStep before initialization", [("step", 0.0, 1e-3)], 3, "before fmi2ExitInitializationMode"),
    ("doStep with h = nan", [("init", {}), ("step", 0.0, math.nan)], 3, "h = nan"),
    ("tau nan at setReal", [("init", {}), ("set", "tau[1]", math.nan)], 3, "input tau[1] = nan refused"),
    ("doStep after tau nan", [("init", {}), ("set", "tau[1]", math.nan), ("step", 0.0, 1e-3)], 2, "tau[1] = nan"),
    ("retry after tau nan replaced", [("init", {}), ("set", "tau[1]", math.nan), ("step", 0.0, 1e-3),
                                      ("set", "tau[1]", 0.1), ("step", 0.0, 1e-3)], 0, None),
    ("unknown value reference", [("init", {}), ("getvr", 100000)], 3, "unknown value reference 100000"),
    ("fixed parameter after initialization", [("init", {}), ("set", "mass_factor[1]", 2.0)], 3,
     "mass_factor[1] is a fixed parameter"),
    ("corrupt serialized FMU state", [("init", {}), ("garbage_state",)], 3,
     "not a serialized state of a robopid FMU"),  # the shim checks its header
    ("doStep that jumps forward", [("init", {}), ("step", 0.0, 1e-3), ("step", 0.5, 1e-3)], 3,
     "this FMU is at t = 0.001 s"),
    ("doStep with t = nan", [("init", {}), ("step", math.nan, 1e-3)], 3, "doStep from t = nan s"),
    ("doStep with h = 1e9 (more than 1e5 engine steps)", [("init", {}), ("step", 0.0, 1e9)], 2,
     "internal steps in one call"),
    ("exitInitializationMode without enterInitializationMode", [("setup",), ("exit",)], 3,
     "fmi2ExitInitializationMode in state instantiated"),
    ("doStep after terminate", [("init", {}), ("terminate",), ("step", 0.0, 1e-3)], 3, "after fmi2Terminate"),
]


@pytest.mark.parametrize("engine", ["pinocchio", "mujoco"])
def test_engine_plants_answer_bad_input_with_fmi2error_and_a_named_message(fmus, engine):
    import test_fmu_reliability as harness

    cases = ENGINE_CASES[engine] + COMMON_ENGINE_CASES
    results = {r["id"]: r for r in harness._run("cases", fmus[engine], harness._jsonable(cases))}
    for case_id, ops, expected, text in cases:
        result = results[case_id]
        assert result["statuses"][-1] == expected, result
        assert len(result["statuses"]) == len(ops), result
        if text is not None:
            assert any(text in formatted for _, _, formatted in result["log"]), (case_id, result["log"])
