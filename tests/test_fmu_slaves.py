"""FMU layer without a built FMU: variable tables, modelDescription completion, the slave
classes driven in-process (as pythonfmu's own test_fmi2slave.py does)."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import robopid
from robopid.fmus.build.model_description import ModelDescriptionMismatch, complete_model_description
from robopid.fmus.runtime import slave_base
from robopid.fmus.runtime.controller import ControllerSlave
from robopid.fmus.runtime.plant import PlantSlave
from robopid.fmus.runtime.robot_json import chain_from_dict, chain_to_dict, chain_to_json
from robopid.fmus.runtime.slave_base import ROBOT_FILE, escape_log, requirement_message
from robopid.fmus.runtime.variables import controller_variables, markdown_table, plant_variables

Q0 = np.array([0.0, math.pi / 4, 0.0])


@pytest.fixture(scope="module")
def robot():
    return robopid.load_robot("neuroarm3")


@pytest.fixture(scope="module")
def resources(tmp_path_factory, robot):
    folder = tmp_path_factory.mktemp("resources")
    (folder / ROBOT_FILE).write_text(chain_to_json(robot.model), encoding="utf-8")
    return str(folder)


def _vr(slave, name):
    return next(v.value_reference for v in slave.vars.values() if v.name == name)


def _set(slave, values: dict):
    for name, value in values.items():
        var = next(v for v in slave.vars.values() if v.name == name)
        if type(var).__name__ == "Integer":
            slave.set_integer([var.value_reference], [int(value)])
        else:
            slave.set_real([var.value_reference], [float(value)])


def _get(slave, names):
    return np.array(slave.get_real([_vr(slave, n) for n in names]))


def _names(prefix, n):
    return [f"{prefix}[{i + 1}]" for i in range(n)]


# -- tables ---------------------------------------------------------------------------------
def test_tables_follow_the_architecture_contract():
    names, types = ["a", "b", "c"], ["revolute", "prismatic", "revolute"]
    plant = {v.name: v for v in plant_variables(names, types)}
    for base, causality in (("tau", "input"), ("tau_dist", "input"), ("q", "output"), ("qd", "output"),
                            ("qdd", "output"), ("mass_factor", "parameter"), ("q0", "parameter"),
                            ("qd0", "parameter")):
        for i in range(3):
            assert plant[f"{base}[{i + 1}]"].causality == causality
    assert [plant[f"ee[{k}]"].unit for k in (1, 2, 3)] == ["m", "m", "m"]
    assert plant["q[1]"].unit == "rad" and plant["q[2]"].unit == "m"
    assert plant["tau[1]"].unit == "N.m" and plant["tau[2]"].unit == "N"
    assert plant["q[1]"].depends_on == () and "tau_dist[3]" in plant["qdd[1]"].depends_on
    ctrl = {v.name: v for v in controller_variables(names, types)}
    for name in ("kp", "ki", "kd", "Tf"):
        assert ctrl[name].causality == "calculatedParameter"
    assert ctrl["lambda"].unit == "s"
    assert set(ctrl["tau[1]"].depends_on) == set(_names("q", 3) + _names("qd", 3) + _names("q_ref", 3))
    assert all(v.description for v in list(plant.values()) + list(ctrl.values()))


def test_bad_joint_type_is_named():
    with pytest.raises(ValueError, match="'screw'"):
        plant_variables(["j"], ["screw"])


def test_markdown_table_lists_every_group():
    text = markdown_table(plant_variables(["a", "b"], ["revolute", "revolute"]))
    for group in ("tau[i]", "q0[i]", "ee[1..3]", "integrator", "max_substep"):
        assert f"`{group}`" in text


def test_docs_tables_are_generated_from_the_variable_tables():
    from pathlib import Path

    from robopid.fmus.runtime.variables import update_docs_tables

    doc = (Path(__file__).resolve().parent.parent / "docs" / "fmus.md").read_text(encoding="utf-8")
    assert update_docs_tables(doc) == doc, "run: python build_fmus.py --docs"


def test_model_description_completion_rejects_a_foreign_variable_list():
    root = ET.fromstring('<fmiModelDescription><CoSimulation/><ModelVariables>'
                         '<ScalarVariable name="x" valueReference="0"><Real/></ScalarVariable>'
                         '</ModelVariables><ModelStructure/></fmiModelDescription>')
    with pytest.raises(ModelDescriptionMismatch):
        complete_model_description(root, plant_variables(["a"], ["revolute"]), description="d",
                                   author="a", version="1", license="MIT", generation_tool="t")


# -- small helpers ---------------------------------------------------------------------------
def test_escape_log_doubles_percent():
    assert escape_log("mass +10% and 5%s") == "mass +10%% and 5%%s"


def test_requirement_message_names_package_and_fix(monkeypatch):
    monkeypatch.setattr(slave_base, "REQUIREMENTS", (("numpy", "1.0"), ("surely_not_installed_pkg", "1.0")))
    problems = slave_base.missing_requirements(slave_base.REQUIREMENTS)
    assert len(problems) == 1 and "surely_not_installed_pkg" in problems[0]
    message = requirement_message("NeuroArm3Plant", problems)
    assert "surely_not_installed_pkg" in message and "pythonfmu deploy -f NeuroArm3Plant.fmu" in message


def test_slave_with_missing_requirement_fails_at_instantiation(monkeypatch, resources):
    monkeypatch.setattr(slave_base, "REQUIREMENTS", (("surely_not_installed_pkg", "1.0"),))
    with pytest.raises(slave_base.FmuRequirementError, match="surely_not_installed_pkg"):
        PlantSlave(instance_name="p", resources=resources)


def test_robot_json_round_trip_is_exact(robot):
    model = robot.model
    back = chain_from_dict(json.loads(chain_to_json(model)))
    for key, value in chain_to_dict(model).items():
        if key in ("format", "n"):
            continue
        original = getattr(model, key)
        restored = getattr(back, key)
        if isinstance(original, np.ndarray):
            assert np.array_equal(original, restored) and original.dtype == restored.dtype
        else:
            assert tuple(original) == tuple(restored) if isinstance(original, tuple) else original == restored


# -- plant slave in-process ------------------------------------------------------------------
def _plant(resources, **values):
    slave = PlantSlave(instance_name="plant", resources=resources)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    _set(slave, values)
    slave.exit_initialization_mode()
    return slave


def test_plant_outputs_follow_q0_before_init_and_qdd_feeds_through(resources, robot):
    slave = PlantSlave(instance_name="plant", resources=resources)
    _set(slave, {"q0[2]": Q0[1]})
    assert _get(slave, _names("q", 3)).tolist() == Q0.tolist()
    tau = np.array([0.5, -1.0, 0.25])
    _set(slave, {f"tau[{i + 1}]": t for i, t in enumerate(tau)})
    expected = robot.forward_dynamics(Q0, np.zeros(3), tau)
    assert np.allclose(_get(slave, _names("qdd", 3)), expected, rtol=1e-12, atol=1e-12)
    assert np.allclose(_get(slave, _names("ee", 3)), robot.end_effector(Q0), atol=1e-15)


def test_plant_bad_parameter_is_named(resources):
    slave = PlantSlave(instance_name="plant", resources=resources)
    _set(slave, {"integrator": 7})
    slave.enter_initialization_mode()
    with pytest.raises(ValueError, match="integrator = 7"):
        slave.exit_initialization_mode()
    slave = PlantSlave(instance_name="plant", resources=resources)
    _set(slave, {"mass_factor[2]": -1.0})
    slave.enter_initialization_mode()
    with pytest.raises(robopid.RobotDescriptionError, match=r"mass_factor\[2\]"):
        slave.exit_initialization_mode()


def test_plant_state_round_trip_in_process(resources):
    slave = _plant(resources, **{"q0[2]": Q0[1], "tau[1]": 0.3})
    for k in range(5):
        slave.do_step(k * 1e-3, 1e-3)
    state = slave._fmu_state_from_bytes(slave._fmu_state_to_bytes(slave._get_fmu_state()))
    first = [(_get(slave, _names("q", 3)), slave.do_step((5 + k) * 1e-3, 1e-3)) for k in range(5)]
    fresh = PlantSlave(instance_name="other", resources=resources)
    fresh._set_fmu_state(state)
    second = [(_get(fresh, _names("q", 3)), fresh.do_step((5 + k) * 1e-3, 1e-3)) for k in range(5)]
    for (a, _), (b, _) in zip(first, second):
        assert a.tobytes() == b.tobytes()


def test_two_plant_instances_do_not_share_state(resources):
    a = _plant(resources, **{"tau[1]": 1.0})
    b = _plant(resources)
    a.do_step(0.0, 0.01)
    b.do_step(0.0, 0.01)
    assert _get(a, ["q[1]"])[0] > 0.0
    assert _get(b, ["q[1]"])[0] != _get(a, ["q[1]"])[0]


# -- controller slave in-process -------------------------------------------------------------
def test_controller_output_reacts_to_inputs_without_a_step(resources, robot):
    slave = ControllerSlave(instance_name="ctrl", resources=resources)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    _set(slave, {"q[2]": Q0[1], "q_ref[1]": 1.0, "q_ref[2]": 1.0, "q_ref[3]": 1.0,
                 "tau_max[1]": 0.0, "tau_max[2]": 0.0, "tau_max[3]": 0.0})
    slave.exit_initialization_mode()
    # at rest on q0: u = 0, tau = -Q^g(q0) (eq 10 with u = 0, qd = 0)
    assert np.allclose(_get(slave, _names("u", 3)), 0.0, atol=1e-12)
    assert np.allclose(_get(slave, _names("tau", 3)), -robot.gravity(Q0), atol=1e-12)
    # a new measurement at the same instant changes the output at once (feedthrough)
    _set(slave, {"q[1]": 0.01})
    lam = 0.5
    kp, kd, tf = 1 / lam**2, 3 / (2 * lam), lam / 4
    u1 = -kp * 0.0 - kd * (0.01 - 0.0) / tf + 0.0  # q_f = 0, z = 0 for joint 1
    assert _get(slave, ["u[1]"])[0] == pytest.approx(u1, rel=1e-12)
    assert _get(slave, ["kp", "ki", "kd", "Tf"]).tolist() == pytest.approx([4.0, 2.0, 3.0, 0.125])


def test_controller_bad_mode_is_named(resources):
    slave = ControllerSlave(instance_name="ctrl", resources=resources)
    _set(slave, {"mode": 5})
    slave.enter_initialization_mode()
    with pytest.raises(ValueError, match="mode = 5"):
        slave.exit_initialization_mode()


# -- build_fmus.py errors (no FMU is built) ---------------------------------------------------
def _build_cli(*args):
    import sys
    from pathlib import Path

    from child import run_process

    root = Path(__file__).resolve().parent.parent
    return run_process([sys.executable, root / "build_fmus.py", *args], timeout=120, cwd=str(root))


def test_build_cli_names_a_missing_or_bad_urdf(tmp_path):
    missing = tmp_path / "nowhere.urdf"
    proc = _build_cli("--robot", str(missing), "--name", "X", "--out", str(tmp_path))
    assert proc.returncode == 1 and str(missing) in proc.stderr
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="bad"><link name="a"/></robot>')
    proc = _build_cli("--robot", str(bad), "--name", "X", "--out", str(tmp_path))
    assert proc.returncode == 1 and str(bad) in proc.stderr and "no moving joint" in proc.stderr
    proc = _build_cli("--robot", str(bad), "--name", "9x", "--out", str(tmp_path))
    assert proc.returncode == 1 and "'9x'" in proc.stderr
    assert not list(tmp_path.glob("*.fmu"))


def test_plant_adaptive_and_rk4_integrators_agree(resources):
    values = {"q0[2]": Q0[1], "tau[1]": 0.5, "tau[3]": -0.2}
    rk4 = _plant(resources, **values)
    adaptive = _plant(resources, integrator=2, tolerance=1e-11, **values)
    for k in range(50):
        rk4.do_step(k * 2e-3, 2e-3)
        adaptive.do_step(k * 2e-3, 2e-3)
    assert np.max(np.abs(_get(rk4, _names("q", 3)) - _get(adaptive, _names("q", 3)))) < 1e-9


def test_plant_friction_enters_the_acceleration(resources, robot):
    slave = _plant(resources, **{"qd0[1]": 0.7, "viscous_friction[1]": 0.3, "coulomb_friction[2]": 0.2,
                                 "qd0[2]": -0.05})
    qd = np.array([0.7, -0.05, 0.0])
    friction = np.array([-0.3 * 0.7, -0.2 * math.tanh(-0.05 / 1e-3), 0.0])
    expected = robot.forward_dynamics(np.zeros(3), qd, friction)
    assert np.allclose(_get(slave, _names("qdd", 3)), expected, rtol=1e-12, atol=1e-12)


def test_build_cli_speaks_in_options(tmp_path):
    """Issue #12: build_fmus.py messages name its options (--tip), --name is optional."""
    here = Path(__file__).resolve().parent
    proc = _build_cli("--robot", str(here / "urdf" / "gripper_arm.urdf"), "--out", str(tmp_path))
    assert proc.returncode == 1 and "choose the chain with --tip LINK" in proc.stderr
    assert "'left_finger', 'right_finger'" in proc.stderr
    proc = _build_cli("--tip", "tool0")
    assert proc.returncode == 2 and "--tip needs --robot" in proc.stderr
    proc = _build_cli("--xacro-arg", "a:=b")
    assert proc.returncode == 2 and "--xacro-arg needs --robot" in proc.stderr
    assert not list(tmp_path.glob("*.fmu"))


def test_default_fmu_names_derive_from_the_file():
    from robopid.robots import default_fmu_name

    assert default_fmu_name("ur5.urdf") == "Ur5"
    assert default_fmu_name("/x/my-arm_v2.urdf.xacro") == "MyArmV2"
    assert default_fmu_name("neuroarm3") == "NeuroArm3"
    assert default_fmu_name("/x/neuroarm6.urdf") == "NeuroArm6"
    assert default_fmu_name("3dof.urdf") == "Robot3dof"


def _import_closure(roots) -> set:
    """Package files (relative to src/robopid) the modules ``roots`` import, transitively: every
    ``import robopid...`` / ``from .x import y`` in the file, at module level or in a function,
    the packages' ``__init__`` files, and robopid module names given as string constants (the
    slaves' preload lists)."""
    import ast

    src = Path(__file__).resolve().parents[1] / "src" / "robopid"

    def file_of(module):
        path = src.joinpath(*module.split(".")[1:])
        for candidate in (path / "__init__.py", path.with_suffix(".py")):
            if candidate.is_file():
                return candidate
        return None

    seen, todo = set(), list(roots) + ["robopid"]
    while todo:
        module = todo.pop()
        path = file_of(module)
        if path is None or path in seen:
            continue
        seen.add(path)
        parts = module.split(".")
        todo += [".".join(parts[:k]) for k in range(1, len(parts))]
        package = list(path.relative_to(src.parent).with_suffix("").parts[:-1])
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                todo += [a.name for a in node.names if a.name.startswith("robopid")]
            elif isinstance(node, ast.ImportFrom):
                base = package[: len(package) - node.level + 1] if node.level else []
                name = ".".join(base + ([node.module] if node.module else []))
                if name.startswith("robopid"):
                    todo += [name] + [f"{name}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.startswith("robopid."):
                todo.append(node.value)
    return {path.relative_to(src).as_posix() for path in seen}


def test_an_fmu_carries_exactly_the_slaves_import_closure(neuroarm3_fmus):
    """Issue #13: the explicit list of shipped files equals the import closure of the slaves, and
    a built FMU carries those files and no others (no builder, no analysis, no shim source)."""
    import zipfile

    from robopid.fmus.build.shipped import SHIPPED_FILES, SLAVE_MODULES

    closure = _import_closure(SLAVE_MODULES)
    listed = set(SHIPPED_FILES) - {"py.typed"}
    assert closure == listed, (f"import closure minus the list: {sorted(closure - listed)}; "
                               f"list minus the closure: {sorted(listed - closure)}")
    with zipfile.ZipFile(neuroarm3_fmus["plant"]) as archive:
        carried = {n[len("resources/robopid/"):] for n in archive.namelist()
                   if n.startswith("resources/robopid/") and not n.endswith("/")}
    assert carried == set(SHIPPED_FILES)
    runtime = Path(__file__).resolve().parents[1] / "src" / "robopid" / "fmus" / "runtime"
    assert {f"fmus/runtime/{path.name}" for path in runtime.glob("*.py")} <= carried
    assert not [name for name in carried if name.startswith("fmus/build/")] and "scenario/parse.py" not in carried
