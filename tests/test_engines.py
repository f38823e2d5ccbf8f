"""Third-party plant engines (Pinocchio ABA, MuJoCo) against our Rodrigues plant on the same URDF.

References are independent of the engine under test: our Rodrigues dynamics integrated by our
RK4 (``integrate_fixed_step``, the plant FMU's integrator) and a tight DOP853 reference of
our Robot (``integrate_adaptive``, rtol = atol = 1e-12), analytic SCARA quantities, and
Richardson estimates of MuJoCo's own integration error.

Two kinds of runs, 2 s in 1 ms communication steps from q0 = (0, π/4, 0, …):

* open loop: one seeded piecewise-constant torque sequence (gravity balance at q0 plus random
  levels changing every 0.1 s, held over the 1 ms steps) applied unchanged to every engine;
* closed loop: each engine under the same sampled PD law + gravity compensation computed from
  its own measured state (what the co-simulation does). NeuroArm-6 runs closed loop for 2 s:
  open loop its light wrist tumbles chaotically, so differences of 1e-16 grow to order 1 within
  1.5 s; only its first 0.5 s are compared open loop.

Measured figures and the reasons for each tolerance: docs/engines.md.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import robopid
from robopid.dynamics.integrators import integrate_adaptive, integrate_fixed_step
from robopid.engines import (EngineError, EngineStateError, MujocoEngine, PinocchioEngine, PlantEngine,
                             RodriguesEngine, create_engine)
from robopid.errors import DimensionError

pin = pytest.importorskip("pinocchio")
mujoco = pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial"
TEST_URDF = Path(__file__).resolve().parent / "urdf"

ROBOTS = {
    "neuroarm3": (robopid.builtin_urdf_path("neuroarm3"), None),
    "neuroarm6": (robopid.builtin_urdf_path("neuroarm6"), None),
    "scara": (TUTORIAL / "scara.urdf", None),
    "planar2": (TUTORIAL / "planar2.urdf", None),
    # meshes, a transmission, a locked gripper branch:
    "gripper_arm": (TEST_URDF / "gripper_arm.urdf", "ee_link"),
    # meshes, rotated inertial frames, a continuous joint:
    "vendor_arm": (TEST_URDF / "vendor_arm.urdf", None),
    # wrist joints locked off the chain (as neuroarm3, but by tip=):
    "neuroarm6_forearm": (robopid.builtin_urdf_path("neuroarm6"), "forearm"),
}
OPEN_LOOP = ["neuroarm3", "scara", "planar2", "gripper_arm"]
CLOSED_LOOP = ["neuroarm3", "neuroarm6", "scara", "planar2"]

H = 1e-3  # communication step, s
T = 2.0  # horizon, s
STEPS = int(round(T / H))
SEGMENT = 100  # open loop: torque level held for 100 communication steps (0.1 s)
MAX_SUBSTEP = 1e-3  # our plant's RK4 substep
REF_TOL = 1e-12  # DOP853 rtol = atol of the reference


def robot_of(name):
    path, tip = ROBOTS[name]
    return robopid.load_robot(path, tip=tip)


def initial_state(n):
    q0 = np.zeros(n)
    q0[1] = math.pi / 4
    return q0, np.zeros(n)


# --------------------------------------------------------------------------- torque sources


def open_loop_levels(robot, seed=7):
    """Gravity balance at q0 plus random levels ≈ ±2 rad/s² per joint, one per 0.1 s."""
    rng = np.random.default_rng(seed)
    q0, _ = initial_state(robot.n)
    scale = np.diag(robot.inertia(q0))
    return [-robot.gravity(q0) + 2.0 * scale * rng.uniform(-1, 1, robot.n) for _ in range(STEPS // SEGMENT)]


def open_loop(levels):
    return lambda k, q, qd: levels[k // SEGMENT]


def closed_loop(robot):
    """Sampled PD (ω = 20 rad/s, ζ = 1, scaled by diag A(q0)) + gravity compensation, sine set points."""
    q0, _ = initial_state(robot.n)
    d = np.diag(robot.inertia(q0))
    omega = 20.0
    kp, kd = omega**2 * d, 2.0 * omega * d
    amplitude = 0.5 * np.cos(np.arange(robot.n))
    frequency = 0.5 + 0.25 * np.arange(robot.n)

    def law(k, q, qd):
        q_ref = q0 + amplitude * np.sin(2.0 * np.pi * frequency * k * H)
        return kp * (q_ref - q) - kd * qd - robot.gravity(q)

    return law


def run_engine(engine, law, durations=None):
    """q after every communication step, shape (STEPS, n)."""
    q0, qd0 = initial_state(engine.n)
    engine.reset(q0, qd0)
    out = np.empty((STEPS, engine.n))
    for k in range(STEPS):
        engine.step(law(k, engine.q, engine.qd), H)
        out[k] = engine.q
    return out


def run_ours(robot, law, adaptive):
    q, qd = initial_state(robot.n)
    out = np.empty((STEPS, robot.n))
    for k in range(STEPS):
        tau = law(k, q, qd)
        if adaptive:
            q, qd, _ = integrate_adaptive(robot, q, qd, tau, H, rtol=REF_TOL, atol=REF_TOL)
        else:
            q, qd, _ = integrate_fixed_step(robot, q, qd, tau, H, MAX_SUBSTEP)
        out[k] = q
    return out


_CACHE: dict = {}


def trajectories(name, kind):
    """(law, our RK4 trajectory, DOP853 reference trajectory), cached per robot and kind."""
    key = (name, kind)
    if key not in _CACHE:
        robot = robot_of(name)
        law = open_loop(open_loop_levels(robot)) if kind == "open" else closed_loop(robot)
        _CACHE[key] = (law, run_ours(robot, law, adaptive=False), run_ours(robot, law, adaptive=True))
    return _CACHE[key]


def max_error(a, b):
    return float(np.max(np.abs(a - b)))


# --------------------------------------------------------------------------- contract


ENGINES = [RodriguesEngine, PinocchioEngine, MujocoEngine]


@pytest.mark.parametrize("cls", ENGINES)
def test_engines_satisfy_the_protocol_and_joint_order(cls):
    path, tip = ROBOTS["scara"]
    engine = cls(path, tip=tip)
    assert isinstance(engine, PlantEngine)
    assert engine.n == 4
    assert engine.joint_names == ("shoulder", "elbow", "quill", "wrist_roll")
    q0 = np.array([0.1, -0.2, 0.05, 3.0])
    engine.reset(q0, np.zeros(4))
    np.testing.assert_array_equal(engine.q, q0)
    # q, qd are copies: writing into them does not change the engine
    engine.q[0] = 99.0
    assert engine.q[0] == 0.1


def test_mujoco_joint_order_and_model_cleanup():
    """MuJoCo's joints map to ours by name; no limits, losses or armature remain."""
    path, tip = ROBOTS["gripper_arm"]
    engine = MujocoEngine(path, tip=tip)
    model = engine.model
    names = [model.joint(int(model.dof_jntid[d])).name for d in engine._dadr]
    assert tuple(names) == engine.joint_names == robot_of("gripper_arm").joint_names
    assert model.nq == model.nv == 3  # fingers locked (fixed)
    assert not model.jnt_limited.any()
    for array in (model.dof_damping, model.dof_armature, model.dof_frictionloss, model.jnt_stiffness):
        assert not np.any(array)
    assert model.ngeom == 0  # meshes stripped, never needed
    assert model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)


def test_rodrigues_engine_is_our_plant_integrator():
    """RodriguesEngine.step is integrate_fixed_step on the scaled robot, bit for bit."""
    path, _ = ROBOTS["neuroarm3"]
    factors = np.array([1.2, 0.8, 1.3])
    robot = robopid.load_robot(path).with_mass_factors(factors)
    engine = RodriguesEngine(path)
    engine.set_mass_factors(factors)
    q, qd = initial_state(3)
    engine.reset(q, qd)
    for k in range(20):
        tau = np.array([0.5, -1.0, 0.2]) * math.cos(k)
        q, qd, qdd = integrate_fixed_step(robot, q, qd, tau, 1.5e-3, MAX_SUBSTEP)
        engine.step(tau, 1.5e-3)
    np.testing.assert_array_equal(engine.q, q)
    np.testing.assert_array_equal(engine.qd, qd)
    np.testing.assert_array_equal(engine.qdd, qdd)


@pytest.mark.parametrize("cls", ENGINES)
def test_gravity_can_be_changed(cls):
    """Gravity along +x instead of -z: every engine's q̈ equals ours with that gravity."""
    path, _ = ROBOTS["planar2"]
    gravity = np.array([3.0, 0.0, -1.62])
    robot = robopid.load_robot(path).with_gravity(gravity)
    engine = cls(path)
    engine.set_gravity(gravity)
    q, qd, tau = np.array([0.3, -0.4]), np.array([0.1, 0.2]), np.array([0.5, -0.3])
    np.testing.assert_allclose(engine.forward_dynamics(q, qd, tau), robot.forward_dynamics(q, qd, tau),
                               rtol=1e-9, atol=1e-12)
    engine.reset(q, qd)
    engine.step(tau, 1e-3)
    expected = integrate_fixed_step(robot, q, qd, tau, 1e-3, MAX_SUBSTEP)[0]
    assert max_error(engine.q, expected) <= 1e-12  # MuJoCo: default timestep 1e-4 s, RK4


@pytest.mark.parametrize("cls", ENGINES)
def test_engine_from_a_given_chain_needs_no_urdf_parser(cls, monkeypatch):
    """With ``chain=`` (what a plant FMU has in robot.json) yourdfpy is never imported."""
    path, tip = ROBOTS["gripper_arm"]
    chain = robopid.load_chain_model(path, tip=tip)
    monkeypatch.setitem(__import__("sys").modules, "yourdfpy", None)  # import would fail
    engine = cls(path, chain=chain)
    assert engine.joint_names == chain.joint_names and engine.tool_name == "ee_link"
    robot = robopid.Robot(chain)
    q, qd, tau = next(random_states(3, 1, seed=41))
    np.testing.assert_allclose(engine.forward_dynamics(q, qd, tau), robot.forward_dynamics(q, qd, tau),
                               rtol=1e-9, atol=1e-12)
    with pytest.raises(EngineError, match="nope.urdf: URDF file not found"):
        cls(path.parent / "nope.urdf", chain=chain)


def test_pinocchio_continuous_joint_is_cos_sin():
    engine = PinocchioEngine(*ROBOTS["scara"])
    assert engine.model.nq == 5 and engine.model.nv == 4
    config = engine.configuration(np.array([0.0, 0.0, 0.0, 0.7]))
    wrist = engine.model.joints[engine.model.getJointId("wrist_roll")]
    np.testing.assert_allclose(config[wrist.idx_q:wrist.idx_q + 2], [math.cos(0.7), math.sin(0.7)])


# --------------------------------------------------------------------------- instantaneous dynamics


def random_states(n, count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-1.5, 1.5, n), rng.uniform(-2, 2, n), rng.uniform(-3, 3, n)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_forward_dynamics_and_tool_point_agree(name):
    """Nominal q̈ and tool point of both engines vs ours at random states (1e-9 relative, 1e-12 m)."""
    path, tip = ROBOTS[name]
    robot = robot_of(name)
    engines = [PinocchioEngine(path, tip=tip), MujocoEngine(path, tip=tip)]
    for q, qd, tau in random_states(robot.n, 10, seed=11):
        ours = robot.forward_dynamics(q, qd, tau)
        for engine in engines:
            theirs = engine.forward_dynamics(q, qd, tau)
            assert max_error(theirs, ours) <= 1e-9 * max(1.0, np.max(np.abs(ours))), engine.engine_name
            engine.reset(q, qd)
            assert max_error(engine.end_effector(), robot.end_effector(q)) <= 1e-12
            np.testing.assert_allclose(engine.inertia(q), robot.inertia(q), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_mass_factors_agree_across_engines(name):
    """Scaled Pinocchio (merged bodies) and MuJoCo (every link of a group) vs Robot.with_mass_factors."""
    path, tip = ROBOTS[name]
    robot = robot_of(name)
    rng = np.random.default_rng(5)
    factors = rng.uniform(0.5, 1.6, robot.n)
    scaled = robot.with_mass_factors(factors)
    p_engine, m_engine = PinocchioEngine(path, tip=tip), MujocoEngine(path, tip=tip)
    ipos = m_engine.model.body_ipos.copy()
    for engine in (p_engine, m_engine):
        engine.set_mass_factors(2.0 * factors)
        engine.set_mass_factors(factors)  # factors apply to the URDF masses, not cumulatively
    np.testing.assert_array_equal(m_engine.model.body_ipos, ipos)  # COMs unchanged
    for q, qd, tau in random_states(robot.n, 10, seed=13):
        ours = scaled.forward_dynamics(q, qd, tau)
        scale = max(1.0, np.max(np.abs(ours)))
        assert max_error(p_engine.forward_dynamics(q, qd, tau), ours) <= 1e-9 * scale
        np.testing.assert_allclose(p_engine.inertia(q), scaled.inertia(q), rtol=1e-9, atol=1e-12)
        assert max_error(m_engine.forward_dynamics(q, qd, tau), ours) <= 1e-8 * scale  # mj_forward qacc
        # and the factors matter: the nominal robot differs
        assert max_error(robot.forward_dynamics(q, qd, tau), ours) > 1e-3 * scale
    # back to nominal
    m_engine.set_mass_factors(np.ones(robot.n))
    q, qd, tau = next(random_states(robot.n, 1, seed=17))
    ours = robot.forward_dynamics(q, qd, tau)
    assert max_error(m_engine.forward_dynamics(q, qd, tau), ours) <= 1e-8 * max(1.0, np.max(np.abs(ours)))


def test_locked_joints_at_mimic_offsets(tmp_path):
    """Off-chain joints locked at a mimic offset (revolute and prismatic) in both engines."""
    text = """<?xml version="1.0"?>
<robot name="mimic_lock">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="l1"><inertial><origin xyz="0.1 0 0"/><mass value="1.0"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/></inertial></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0" rpy="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="l2"><inertial><origin xyz="0.1 0 0"/><mass value="0.8"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.003"/></inertial></link>
  <joint name="tool_joint" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0.2 0 0"/></joint>
  <link name="tool"/>
  <joint name="hinge" type="revolute"><parent link="l2"/><child link="flap"/>
    <origin xyz="0.15 0 0" rpy="0 0.2 0"/><axis xyz="1 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="flap"><inertial><origin xyz="0 0.05 0.02"/><mass value="0.3"/>
    <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0004"/></inertial></link>
  <joint name="slider" type="prismatic"><parent link="flap"/><child link="slide"/>
    <origin xyz="0 0.05 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
    <mimic joint="hinge" multiplier="1" offset="0.07"/></joint>
  <link name="slide"><inertial><origin xyz="0.02 0 0"/><mass value="0.2"/>
    <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial></link>
  <joint name="twist" type="continuous"><parent link="slide"/><child link="nub"/>
    <origin xyz="0 0 0.03"/><axis xyz="0 1 0"/><mimic joint="hinge" offset="0.9"/></joint>
  <link name="nub"><inertial><origin xyz="0.03 0 0.01"/><mass value="0.25"/>
    <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial></link>
</robot>
"""
    path = tmp_path / "mimic_lock.urdf"
    path.write_text(text)
    robot = robopid.load_robot(path, tip="tool")
    assert set(robot.model.locked_joints) == {"hinge", "slider", "twist"}
    engines = [PinocchioEngine(path, tip="tool"), MujocoEngine(path, tip="tool")]
    for q, qd, tau in random_states(robot.n, 8, seed=19):
        ours = robot.forward_dynamics(q, qd, tau)
        for engine in engines:
            assert max_error(engine.forward_dynamics(q, qd, tau), ours) <= 1e-9 * max(1.0, np.max(np.abs(ours)))
    # the offsets matter: locking at zero instead gives other dynamics
    (tmp_path / "zero.urdf").write_text(text.replace('offset="0.9"', 'offset="0"'))
    zero = robopid.load_robot(tmp_path / "zero.urdf", tip="tool")
    q, qd, tau = next(random_states(robot.n, 1, seed=23))
    assert max_error(zero.forward_dynamics(q, qd, tau), robot.forward_dynamics(q, qd, tau)) > 1e-4


def test_off_chain_floating_joint_is_locked_at_identity(tmp_path):
    """A floating joint off the chain (an object carried by the arm) is rigid in every engine."""
    path = tmp_path / "carry.urdf"
    path.write_text("""<robot name="carry">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="l1"><inertial><origin xyz="0.2 0 0"/><mass value="1"/>
    <inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>
  <joint name="grasp" type="floating"><parent link="l1"/><child link="object"/><origin xyz="0.4 0 0.1"/></joint>
  <link name="object"><inertial><origin xyz="0.05 0 0"/><mass value="0.5"/>
    <inertia ixx="1e-3" ixy="0" ixz="0" iyy="2e-3" iyz="0" izz="1e-3"/></inertial></link>
</robot>
""")
    robot = robopid.load_robot(path, tip="l1")
    assert robot.model.locked_joints == ("grasp",)
    for cls in (PinocchioEngine, MujocoEngine):
        engine = cls(path, tip="l1")
        for q, qd, tau in random_states(1, 4, seed=43):
            np.testing.assert_allclose(engine.forward_dynamics(q, qd, tau), robot.forward_dynamics(q, qd, tau),
                                       rtol=1e-9, atol=1e-12)


def test_tutorial_scara_prismatic_joint_against_pinocchio_and_analytic():
    """The SCARA's quill: load_robot vs Pinocchio and vs hand-computed constants."""
    path = TUTORIAL / "scara.urdf"
    robot = robopid.load_robot(path)
    assert robot.model.joint_types == ("revolute", "revolute", "prismatic", "revolute")
    engine = PinocchioEngine(path)
    quill = engine.model.joints[engine.model.getJointId("quill")]
    assert quill.nq == 1 and "P" in quill.shortname()
    moved = 0.8 + 0.9 + 0.5  # quill shaft + wrist + tool (kg), from the file
    for q, qd, tau in random_states(4, 10, seed=29):
        q[2] = 0.1 * abs(q[2])  # within the stroke
        a = robot.inertia(q)
        np.testing.assert_allclose(a, engine.inertia(q), rtol=1e-10, atol=1e-14)
        assert a[2, 2] == pytest.approx(moved, rel=1e-12)  # pure translation of the moved mass
        assert a[2, 3] == pytest.approx(0.0, abs=1e-15)  # roll axis ∥ quill axis
        g = robot.gravity(q)
        assert g[2] == pytest.approx(moved * 9.81, rel=1e-12)  # axis 0 0 -1: weight pushes +q3
        np.testing.assert_allclose(g[[0, 1, 3]], 0.0, atol=1e-12)  # vertical revolute axes
        np.testing.assert_allclose(robot.forward_dynamics(q, qd, tau), engine.forward_dynamics(q, qd, tau),
                                   rtol=1e-9, atol=1e-12)
        dz = 0.05
        q2 = q.copy()
        q2[2] += dz
        shift = robot.end_effector(q2) - robot.end_effector(q)
        np.testing.assert_allclose(shift, [0.0, 0.0, -dz], atol=1e-14)
        engine.reset(q2, qd)
        np.testing.assert_allclose(engine.end_effector(), robot.end_effector(q2), atol=1e-14)


# --------------------------------------------------------------------------- trajectories


@pytest.mark.parametrize("name", OPEN_LOOP)
def test_open_loop_pinocchio_rk4_matches_our_rk4(name):
    """Same torque sequence: Pinocchio + the same RK4 vs our plant's RK4 (1e-8 rad), both vs DOP853."""
    law, ours, reference = trajectories(name, "open")
    path, tip = ROBOTS[name]
    pq = run_engine(PinocchioEngine(path, tip=tip, max_substep_s=MAX_SUBSTEP), law)
    assert max_error(pq, ours) <= 1e-8  # measured ≤ 1e-13: only round-off differs
    # RK4 with 1 ms substeps: measured ≤ 4e-10 rad over the 2 s against DOP853
    assert max_error(ours, reference) <= 1e-8
    assert max_error(pq, reference) <= 1e-8


def test_open_loop_neuroarm6_agrees_until_chaos_takes_over():
    """NeuroArm-6 open loop: the same agreement while the motion is still regular.

    Measured (max over the first 0.25 s / 0.5 s / 1 s / 2 s): Pinocchio − our RK4 1.3e-14 /
    1.8e-13 / 2.3e-9 / 37 rad; our RK4 − DOP853 1.0e-9 / 9.6e-6 / 0.68 / 57 rad: the wrist
    tumbles and any difference, even round-off, grows by ~1e5 per 0.25 s. Hence the closed-loop
    runs below for this robot.
    """
    law, ours, reference = trajectories("neuroarm6", "open")
    path, tip = ROBOTS["neuroarm6"]
    pq = run_engine(PinocchioEngine(path, tip=tip), law)
    quarter, half = int(0.25 / H), int(0.5 / H)
    assert max_error(pq[:half], ours[:half]) <= 1e-8
    assert max_error(ours[:quarter], reference[:quarter]) <= 1e-8


@pytest.mark.parametrize("name", CLOSED_LOOP)
def test_closed_loop_pinocchio_matches_ours_and_reference(name):
    law, ours, reference = trajectories(name, "closed")
    path, tip = ROBOTS[name]
    pq = run_engine(PinocchioEngine(path, tip=tip, max_substep_s=MAX_SUBSTEP), law)
    assert max_error(pq, ours) <= 1e-8
    assert max_error(ours, reference) <= 1e-8


def test_pinocchio_adaptive_matches_reference():
    law, _, reference = trajectories("neuroarm3", "closed")
    path, tip = ROBOTS["neuroarm3"]
    pq = run_engine(PinocchioEngine(path, tip=tip, integrator="adaptive", tolerance=REF_TOL), law)
    assert max_error(pq, reference) <= 1e-9


def test_variable_durations_same_substep_rule():
    """Durations that are not multiples of the substep: Pinocchio and MuJoCo RK4 vs ours."""
    robot = robot_of("planar2")
    path, _ = ROBOTS["planar2"]
    engines = [PinocchioEngine(path, max_substep_s=MAX_SUBSTEP),
               MujocoEngine(path, timestep_s=MAX_SUBSTEP, integrator="RK4")]
    q0, qd0 = initial_state(2)
    for engine in engines:
        engine.reset(q0, qd0)
    q, qd = q0, qd0
    rng = np.random.default_rng(31)
    for duration in (3e-3, 1e-3 * (1 + 1e-12), 2.5e-3, 0.37e-3, 7.3e-3, 1e-3):
        tau = rng.uniform(-5, 5, 2)
        q, qd, qdd = integrate_fixed_step(robot, q, qd, tau, duration, MAX_SUBSTEP)
        for engine in engines:
            engine.step(tau, duration)
            # MuJoCo's RK4 is the classical RK4, so with equal substeps it is ours up to round-off
            assert max_error(engine.q, q) <= 1e-12, engine.engine_name
            assert max_error(engine.qd, qd) <= 1e-11, engine.engine_name
            assert max_error(engine.qdd, qdd) <= 1e-9, engine.engine_name
    assert engines[0].time == pytest.approx(3e-3 + 1e-3 + 2.5e-3 + 0.37e-3 + 7.3e-3 + 1e-3, rel=1e-12)


# MuJoCo. Tolerances asserted:
# * RK4 (4th order): error vs DOP853 ≤ 1e-8 rad at timestep 1e-4 s (measured ≤ 1e-13), and
#   halving the timestep divides the error by ≥ 8 (measured 15.6–16.5) while it is above the
#   round-off floor of 1e-11.
# * Euler (semi-implicit) and implicit/implicitfast (1st order): error ∝ timestep. Halving the
#   timestep divides the error by ≥ 1.9: the first-order asymptotic ratio is exactly 2 and the
#   next term of the error expansion moves it by O(h) either way (measured 1.999–2.001 on
#   these runs, so a strict "≥ 2" would fail on a correct first-order method). The error
#   itself must be within MuJoCo's own error estimate: Richardson, err(h) ≈ |q_h − q_{h/2}| ·
#   2^p/(2^p − 1); we assert err(h) ≤ 1.25 · that estimate. Typical values: 4e-5 rad (NeuroArm-3),
#   2e-4 rad (NeuroArm-6) at 1e-4 s over the 2 s closed-loop run.
ORDER_CASES = [("RK4", 4, (1e-3, 5e-4, 2.5e-4)), ("Euler", 1, (1e-4, 5e-5)),
               ("implicitfast", 1, (1e-4, 5e-5)), ("implicit", 1, (1e-4, 5e-5))]


@pytest.mark.parametrize("name, kind", [(n, "closed") for n in CLOSED_LOOP] + [(n, "open") for n in OPEN_LOOP])
def test_mujoco_converges_to_the_reference_at_its_order(name, kind):
    law, _, reference = trajectories(name, kind)
    path, tip = ROBOTS[name]
    fine = run_engine(MujocoEngine(path, tip=tip, timestep_s=1e-4, integrator="RK4"), law)
    assert max_error(fine, reference) <= 1e-8
    for integrator, order, timesteps in ORDER_CASES:
        runs = [run_engine(MujocoEngine(path, tip=tip, timestep_s=dt, integrator=integrator), law)
                for dt in timesteps]
        errors = [max_error(run, reference) for run in runs]
        for coarse, finer in zip(errors, errors[1:]):
            if order == 4:
                assert finer <= max(coarse / 8.0, 1e-11), (integrator, errors)
            else:
                assert coarse / finer >= 1.9, (integrator, errors)
        estimate = max_error(runs[0], runs[1]) * 2**order / (2**order - 1)
        assert errors[0] <= 1.25 * estimate + 1e-11, (integrator, errors, estimate)


def test_mujoco_open_loop_rk4_equals_ours_at_the_same_substep():
    law, ours, _ = trajectories("neuroarm3", "open")
    path, tip = ROBOTS["neuroarm3"]
    mq = run_engine(MujocoEngine(path, tip=tip, timestep_s=MAX_SUBSTEP, integrator="RK4"), law)
    assert max_error(mq, ours) <= 1e-9


# --------------------------------------------------------------------------- state


@pytest.mark.parametrize("cls", ENGINES)
def test_state_round_trip_is_exact(cls):
    path, tip = ROBOTS["scara"]
    engine = cls(path, tip=tip)
    engine.set_mass_factors([1.1, 0.9, 1.2, 1.3])
    engine.reset([0.1, 0.5, 0.02, 1.0], [0.3, -0.2, 0.1, 2.0])
    rng = np.random.default_rng(37)
    for _ in range(5):
        engine.step(rng.uniform(-5, 5, 4), 1e-3)
    state = engine.get_state()
    text = json.dumps(state)
    copy = cls(path, tip=tip)
    copy.set_state(json.loads(text))
    assert copy.get_state() == state
    np.testing.assert_array_equal(copy.qdd, engine.qdd)
    np.testing.assert_array_equal(copy.end_effector(), engine.end_effector())
    for _ in range(5):
        tau = rng.uniform(-5, 5, 4)
        engine.step(tau, 7e-4)
        copy.step(tau, 7e-4)
    np.testing.assert_array_equal(copy.q, engine.q)
    np.testing.assert_array_equal(copy.qd, engine.qd)
    np.testing.assert_array_equal(copy.qdd, engine.qdd)
    # rewinding the same engine works too
    engine.set_state(json.loads(text))
    assert engine.get_state() == state


def test_state_of_another_engine_or_robot_is_rejected():
    path, _ = ROBOTS["scara"]
    state = PinocchioEngine(path).get_state()
    with pytest.raises(EngineStateError, match="engine"):
        MujocoEngine(path).set_state(state)
    with pytest.raises(EngineStateError, match="joint_names"):
        PinocchioEngine(ROBOTS["planar2"][0]).set_state(state)
    broken = dict(state)
    del broken["qd"]
    with pytest.raises(EngineStateError, match="'qd'"):
        PinocchioEngine(path).set_state(broken)


# --------------------------------------------------------------------------- errors


def test_bad_arguments_name_the_thing():
    path, _ = ROBOTS["planar2"]
    with pytest.raises(EngineError, match="integrator = 'euler'"):
        PinocchioEngine(path, integrator="euler")
    with pytest.raises(EngineError, match="integrator = 'rk4'"):
        MujocoEngine(path, integrator="rk4")
    with pytest.raises(EngineError, match="integrator = 'RK4'"):
        RodriguesEngine(path, integrator="RK4")
    with pytest.raises(EngineError, match="gravity"):
        MujocoEngine(path, gravity=(0, 0))
    with pytest.raises(EngineError, match="timestep_s = 0"):
        MujocoEngine(path, timestep_s=0)
    with pytest.raises(EngineError, match="max_substep_s"):
        PinocchioEngine(path, max_substep_s=-1e-3)
    engine = PinocchioEngine(path)
    engine.reset([0, 0], [0, 0])
    with pytest.raises(DimensionError, match=r"tau_total: expected \(2,\), got \(3,\)"):
        engine.step([0, 0, 0], 1e-3)
    with pytest.raises(EngineError, match="duration_s = 0"):
        engine.step([0, 0], 0.0)
    with pytest.raises(EngineError, match="duration_s = 'soon'"):
        engine.step([0, 0], "soon")
    with pytest.raises(EngineError, match=r"mass_factor\[2\] = -1.0"):
        engine.set_mass_factors([1.0, -1.0])
    with pytest.raises(EngineError, match="q0"):
        engine.reset([0, float("nan")], [0, 0])


def test_create_engine_by_name():
    path, _ = ROBOTS["planar2"]
    engine = create_engine("mujoco", path, timestep_s=5e-4, integrator="Euler")
    assert isinstance(engine, MujocoEngine) and engine.timestep_s == 5e-4
    with pytest.raises(EngineError, match="engine kind = 'bullet'; expected one of rodrigues, pinocchio, mujoco"):
        create_engine("bullet", path)
    with pytest.raises(EngineError, match="timestep_s"):
        create_engine("pinocchio", path, timestep_s=1e-4)


def test_paper_loop_with_mass_variation_agrees_across_engines():
    """λ = 0.1 s computed-torque loop (nominal model) against +30 % mass plants, 2 s at h = 1 ms.

    The controller is the project's ComputedTorqueController driven as the master drives the
    controller FMU (output at t_k from the measured state, then advance). Pinocchio and MuJoCo
    (RK4, 1e-4 s) must follow our plant to 1e-8 rad, and the +30 % masses must matter.
    """
    from robopid.control.computed_torque import ComputedTorqueController

    path, _ = ROBOTS["neuroarm3"]
    nominal = robopid.load_robot(path)
    gains = robopid.lambda_tuning(0.1)
    q0, qd0 = initial_state(3)
    q_ref = q0 + np.array([0.5, -0.3, 0.4])

    def run(engine, factor):
        engine.set_mass_factors(np.full(3, factor))
        engine.reset(q0, qd0)
        controller = ComputedTorqueController(nominal, gains)
        controller.reset(engine.q, engine.qd, q_ref)
        out = np.empty((STEPS, 3))
        for k in range(STEPS):
            q, qd = engine.q, engine.qd
            tau, _ = controller.output(q, qd, q_ref)
            controller.advance(q, qd, q_ref, H)
            engine.step(tau, H)
            out[k] = engine.q
        return out

    ours = run(RodriguesEngine(path), 1.3)
    assert max_error(run(PinocchioEngine(path), 1.3), ours) <= 1e-8
    assert max_error(run(MujocoEngine(path, timestep_s=1e-4, integrator="RK4"), 1.3), ours) <= 1e-8
    assert max_error(run(RodriguesEngine(path), 1.0), ours) > 1e-4
    assert max_error(ours[-1], q_ref) <= 1e-3  # settled (λ = 0.1 s, 2 s run)


# --------------------------------------------------------------------------- friction

FRICTION_B = np.array([0.3, 0.5, 0.1])  # N·m·s/rad
FRICTION_FC = np.array([0.2, 0.0, 0.4])  # N·m


def _contract_friction(qd, b, fc):
    """The plant contract's friction torque, written out here: −b q̇ − F_c tanh(q̇ / 1e-3)."""
    return -b * qd - fc * np.tanh(qd / 1e-3)


@pytest.mark.parametrize("name", ["pinocchio", "rodrigues"])
def test_friction_enters_the_dynamics_as_the_plant_contract_says(name):
    """Pinocchio with friction vs our Rodrigues dynamics at tau + the contract's friction torque."""
    path, tip = ROBOTS["neuroarm3"]
    robot = robot_of("neuroarm3")
    engine = create_engine(name, path, tip=tip)
    engine.set_friction(FRICTION_B, FRICTION_FC)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd, tau = rng.uniform(-1, 1, 3), rng.uniform(-0.01, 0.01, 3), rng.uniform(-2, 2, 3)
        expected = robot.forward_dynamics(q, qd, tau + _contract_friction(qd, FRICTION_B, FRICTION_FC))
        np.testing.assert_allclose(engine.forward_dynamics(q, qd, tau), expected, rtol=1e-10, atol=1e-12)


def test_mujoco_viscous_friction_is_its_joint_damping_and_coulomb_is_refused():
    path, tip = ROBOTS["neuroarm3"]
    robot = robot_of("neuroarm3")
    engine = MujocoEngine(path, tip=tip)
    engine.set_friction(FRICTION_B, np.zeros(3))
    q, qd, tau = np.array([0.1, 0.7, -0.3]), np.array([0.4, -0.2, 0.003]), np.array([0.5, -1.0, 0.2])
    np.testing.assert_allclose(engine.forward_dynamics(q, qd, tau),
                               robot.forward_dynamics(q, qd, tau - FRICTION_B * qd), rtol=1e-10, atol=1e-12)
    with pytest.raises(EngineError, match=r"no Coulomb friction.*coulomb_friction\[1\] = 0.2, coulomb_friction\[3\] = 0.4"):
        engine.set_friction(FRICTION_B, FRICTION_FC)
    np.testing.assert_array_equal(engine.friction[0], FRICTION_B)  # a refused call changes nothing
    engine.set_friction(np.zeros(3), np.zeros(3))  # friction off again: back to the loss-free model
    np.testing.assert_allclose(engine.forward_dynamics(q, qd, tau), robot.forward_dynamics(q, qd, tau),
                               rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("cls", ENGINES)
def test_negative_or_non_finite_friction_is_refused_by_name(cls):
    path, tip = ROBOTS["neuroarm3"]
    engine = cls(path, tip=tip)
    with pytest.raises(EngineError, match=r"viscous_friction\[2\] = -0.1"):
        engine.set_friction([0.0, -0.1, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(EngineError, match="coulomb_friction"):
        engine.set_friction([0.0, 0.0, 0.0], [0.0, math.nan, 0.0])


def test_open_loop_pinocchio_with_friction_matches_our_plant_integrator():
    """Same torque sequence with friction: Pinocchio + RK4 vs our plant's RK4 (both evaluate the
    friction at every RK4 stage)."""
    robot = robot_of("neuroarm3")
    law = open_loop(open_loop_levels(robot))
    path, tip = ROBOTS["neuroarm3"]
    engine = PinocchioEngine(path, tip=tip, max_substep_s=MAX_SUBSTEP)
    engine.set_friction(FRICTION_B, FRICTION_FC)
    pq = run_engine(engine, law)
    q, qd = initial_state(robot.n)
    ours = []
    for k in range(STEPS):
        q, qd, _ = integrate_fixed_step(robot, q, qd, law(k, q, qd), H, MAX_SUBSTEP,
                                        viscous=FRICTION_B, coulomb=FRICTION_FC)
        ours.append(np.array(q))
    ours = np.array(ours)
    assert max_error(pq, ours) <= 1e-8
    frictionless = trajectories("neuroarm3", "open")[1]
    assert max_error(ours, frictionless) > 1e-3  # the friction really changed the motion


def test_pinocchio_identity_fast_path_equals_the_mapped_path():
    """NeuroArm-3's coordinates are Pinocchio's own: ABA is called on them directly; the general
    mapping (configuration / velocity vectors) gives the same accelerations."""
    path, tip = ROBOTS["neuroarm3"]
    fast = PinocchioEngine(path, tip=tip)
    mapped = PinocchioEngine(path, tip=tip)
    assert fast._identity
    mapped._identity = False
    assert not PinocchioEngine(*ROBOTS["scara"])._identity  # a continuous joint: cos/sin coordinates
    for q, qd, tau in random_states(3, 5, seed=11):
        np.testing.assert_array_equal(fast.forward_dynamics(q, qd, tau), mapped.forward_dynamics(q, qd, tau))
