"""Viscous joint friction of our Rodrigues plant FMU (issue #14: robustness over plant friction).

The plant's equations of motion are ``A(q) qdd + C(q, qd) qd + g(q) = tau + tau_dist - b∘qd``
with ``b = viscous_friction`` (docs/fmus.md). Checked through built FMUs run by our master:

* one revolute joint with gravity along its axis (no gravity torque), inertia I about the axis,
  initial velocity ω0, no torque: ``ω(t) = ω0 exp(-b t / I)`` and
  ``q(t) = ω0 (I / b) (1 - exp(-b t / I))`` (closed form);
* NeuroArm3 with b ≠ 0 on every joint and sinusoidal torques: the recorded ``qdd`` equals
  ``A(q)⁻¹ (tau - b∘qd - C(q, qd) qd - g(q))`` from Pinocchio (CRBA and nonLinearEffects) on the
  same URDF, at every recorded state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robopid.cosim import Component, Constant, Experiment, Sine, System

pytestmark = pytest.mark.fmu

MASS_KG = 2.0
COM_M = 0.3            # distance of the link's centre of mass from the joint axis, m
IZZ_COM = 0.05         # link inertia about its centre of mass, axis parallel to the joint, kg·m²
INERTIA = IZZ_COM + MASS_KG * COM_M ** 2   # about the joint axis (parallel axes), kg·m²
B_SPIN = 0.46          # N·m·s/rad: time constant I / b = 0.5 s
OMEGA0 = 2.0           # rad/s

SPINNER_URDF = f"""<?xml version="1.0"?>
<robot name="spinner">
  <link name="base"/>
  <link name="arm">
    <inertial>
      <origin xyz="{COM_M} 0 0" rpy="0 0 0"/>
      <mass value="{MASS_KG}"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="{IZZ_COM}"/>
    </inertial>
  </link>
  <joint name="spin" type="continuous">
    <parent link="base"/>
    <child link="arm"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="module")
def spinner_plant(tmp_path_factory):
    from robopid.fmus.build.builder import build_fmu
    from robopid.robots import load_chain_model

    folder = tmp_path_factory.mktemp("spinner")
    urdf = folder / "spinner.urdf"
    urdf.write_text(SPINNER_URDF, encoding="utf-8")
    return build_fmu("plant", load_chain_model(urdf), "SpinnerPlant", folder / "fmus")


def test_a_spinning_joint_decays_as_exp_minus_b_t_over_inertia(spinner_plant, simulate_isolated):
    """ω(t) = ω0 exp(-b t / I), q(t) = ω0 (I / b)(1 - exp(-b t / I)); gravity along the axis."""
    plant = Component("plant", str(spinner_plant),
                      parameters={"qd0[1]": OMEGA0, "viscous_friction[1]": B_SPIN})
    stimuli = {"plant.tau[1]": Constant(0.0), "plant.tau_dist[1]": Constant(0.0)}
    results = simulate_isolated(System([plant], [], stimuli), Experiment(0.0, 2.0, 1e-3),
                                record=["plant.q[1]", "plant.qd[1]", "plant.qdd[1]"])
    t = np.asarray(results.time)
    decay = np.exp(-B_SPIN * t / INERTIA)
    assert t[-1] == pytest.approx(2.0) and len(t) == 2001
    np.testing.assert_allclose(results["plant.qd[1]"], OMEGA0 * decay, rtol=1e-10, atol=0.0)
    np.testing.assert_allclose(results["plant.q[1]"], OMEGA0 * INERTIA / B_SPIN * (1.0 - decay),
                               rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(results["plant.qdd[1]"], -B_SPIN / INERTIA * OMEGA0 * decay, rtol=1e-10, atol=0.0)
    assert results["plant.qd[1]"][-1] < 0.05 * OMEGA0  # four time constants: friction did act


def test_without_friction_the_spinning_joint_keeps_its_speed(spinner_plant, simulate_isolated):
    """The same run with b = 0 (the default): ω stays ω0 exactly, q = ω0 t."""
    plant = Component("plant", str(spinner_plant), parameters={"qd0[1]": OMEGA0})
    stimuli = {"plant.tau[1]": Constant(0.0), "plant.tau_dist[1]": Constant(0.0)}
    results = simulate_isolated(System([plant], [], stimuli), Experiment(0.0, 0.5, 1e-3),
                                record=["plant.q[1]", "plant.qd[1]"])
    assert np.all(np.asarray(results["plant.qd[1]"]) == OMEGA0)
    np.testing.assert_allclose(results["plant.q[1]"], OMEGA0 * np.asarray(results.time), rtol=1e-12, atol=1e-15)


VISCOUS = (0.8, 0.5, 0.3)   # N·m·s/rad per NeuroArm3 joint


def test_neuroarm3_qdd_is_the_pinocchio_forward_dynamics_with_viscous_friction(neuroarm3_fmus, simulate_isolated):
    """qdd = A(q)⁻¹ (tau - b∘qd - C(q, qd) qd - g(q)) with A, C qd + g from Pinocchio, at every
    recorded (q, qd, tau) of a run with sinusoidal torques and non-zero initial velocities."""
    pin = pytest.importorskip("pinocchio")
    from robopid.robots import builtin_urdf_path

    n = 3
    parameters = {"q0[2]": math.pi / 4, "qd0[1]": 1.5, "qd0[2]": -1.0, "qd0[3]": 2.0}
    parameters.update({f"viscous_friction[{i + 1}]": b for i, b in enumerate(VISCOUS)})
    stimuli = {f"plant.tau[{i}]": Sine(amplitude=2.0, frequency_hz=0.7 * i, offset=0.5 * i) for i in range(1, n + 1)}
    stimuli.update({f"plant.tau_dist[{i}]": Constant(0.0) for i in range(1, n + 1)})
    record = [f"plant.{group}[{i}]" for group in ("q", "qd", "qdd", "tau") for i in range(1, n + 1)]
    results = simulate_isolated(System([Component("plant", str(neuroarm3_fmus["plant"]), parameters=parameters)],
                                       [], stimuli), Experiment(0.0, 1.0, 1e-2), record=record)

    def columns(group):
        return np.column_stack([np.asarray(results[f"plant.{group}[{i}]"]) for i in range(1, n + 1)])

    q, qd, qdd, tau = (columns(g) for g in ("q", "qd", "qdd", "tau"))
    model = pin.buildModelFromUrdf(str(builtin_urdf_path("neuroarm3")))
    assert model.nq == n and tuple(model.gravity.linear) == (0.0, 0.0, -9.81)
    data = model.createData()
    b = np.array(VISCOUS)
    moved = 0.0
    for k in range(len(q)):
        inertia = pin.crba(model, data, q[k]).copy()
        inertia = np.triu(inertia) + np.triu(inertia, 1).T  # crba fills the upper triangle
        coriolis_and_gravity = pin.nonLinearEffects(model, data, q[k], qd[k])
        expected = np.linalg.solve(inertia, tau[k] - b * qd[k] - coriolis_and_gravity)
        np.testing.assert_allclose(qdd[k], expected, rtol=1e-9, atol=1e-9, err_msg=f"row {k}, t = {results.time[k]}")
        frictionless = np.linalg.solve(inertia, tau[k] - coriolis_and_gravity)
        moved = max(moved, float(np.max(np.abs(expected - frictionless))))
    assert len(q) == 101 and np.ptp(tau[:, 1]) > 1.0
    assert moved > 0.5  # rad/s²: the friction term is far above the tolerance
