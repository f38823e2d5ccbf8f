"""Rodrigues dynamics against Pinocchio (built from the same numbers) and physical identities."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from reference.pin_from_chain import PinocchioReference
from robopid.dynamics.model import ChainModel
from robopid.dynamics.rodrigues import Robot
from robopid.errors import DimensionError, RobotDescriptionError


def random_inertia(rng, mass):
    """A physical inertia tensor: a box's principal moments, randomly rotated."""
    dims = rng.uniform(0.03, 0.4, 3)
    moments = mass / 12.0 * np.array(
        [dims[1] ** 2 + dims[2] ** 2, dims[0] ** 2 + dims[2] ** 2, dims[0] ** 2 + dims[1] ** 2]
    )
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return rot @ np.diag(moments) @ rot.T


def random_chain(rng, n, gravity=(0.0, 0.0, -9.81)) -> ChainModel:
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    types = tuple("prismatic" if rng.random() < 0.3 else "revolute" for _ in range(n))
    masses = rng.uniform(0.3, 3.0, n)
    return ChainModel(
        name=f"random{n}",
        joint_names=tuple(f"joint{i + 1}" for i in range(n)),
        link_names=tuple(f"link{i + 1}" for i in range(n)),
        joint_types=types,
        axis=axes,
        first_joint_origin=rng.normal(size=3) * 0.1,
        joint_to_next=rng.normal(size=(n, 3)) * 0.3,
        joint_to_com=rng.normal(size=(n, 3)) * 0.15,
        mass=masses,
        inertia_com=np.array([random_inertia(rng, m) for m in masses]),
        gravity=gravity,
    )


def rel_err(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(1.0, float(np.max(np.abs(b)))))


CASES = [(n, seed) for n in range(1, 8) for seed in range(4)]


@pytest.mark.parametrize("n,seed", CASES)
def test_matches_pinocchio_on_random_chains(n, seed):
    rng = np.random.default_rng(1000 * n + seed)
    chain = random_chain(rng, n)
    robot, ref = Robot(chain), PinocchioReference(chain)
    for _ in range(3):
        q, qd, tau = rng.normal(size=n) * 1.5, rng.normal(size=n) * 2.0, rng.normal(size=n) * 5.0
        assert rel_err(robot.inertia(q), ref.inertia(q)) < 1e-9
        assert rel_err(robot.gravity(q), ref.gravity(q)) < 1e-9
        assert rel_err(robot.coriolis_force(q, qd), ref.coriolis_force(q, qd)) < 1e-9
        assert rel_err(robot.coriolis(q, qd) @ qd, ref.coriolis_force(q, qd)) < 1e-9
        assert rel_err(robot.forward_dynamics(q, qd, tau), ref.forward_dynamics(q, qd, tau)) < 1e-9
        assert rel_err(robot.end_effector(q), ref.tool_position(q)) < 1e-12


@pytest.mark.parametrize("n", [2, 4, 7])
def test_christoffel_structure_and_metric_derivative(n):
    rng = np.random.default_rng(n)
    robot = Robot(random_chain(rng, n))
    q, qd = rng.normal(size=n), rng.normal(size=n)
    A = robot.inertia(q)
    assert np.allclose(A, A.T, atol=0)
    assert np.all(np.linalg.eigvalsh(A) > 0)
    # analytic ∂A/∂q^γ against central finite differences (test-only)
    dA = robot.inertia_derivative(q)
    eps = 1e-6
    for g in range(n):
        e = np.zeros(n)
        e[g] = eps
        fd = (robot.inertia(q + e) - robot.inertia(q - e)) / (2 * eps)
        assert np.max(np.abs(fd - dA[g])) < 1e-7 * max(1.0, np.max(np.abs(dA)))
    # Γ_αβ,γ symmetric in α, β; C q̇ = Σ Γ q̇ q̇; Ȧ − 2C skew; Ȧ = C + Cᵀ
    G = robot.christoffel(q)
    assert np.allclose(G, G.transpose(1, 0, 2), atol=1e-13)
    assert np.allclose(np.einsum("abc,a,b->c", G, qd, qd), robot.coriolis_force(q, qd), atol=1e-10)
    Adot, C = robot.inertia_rate(q, qd), robot.coriolis(q, qd)
    N = Adot - 2 * C
    assert np.max(np.abs(N + N.T)) < 1e-10
    e = 1e-6
    Adot_fd = (robot.inertia(q + e * qd) - robot.inertia(q - e * qd)) / (2 * e)
    assert np.max(np.abs(Adot_fd - Adot)) < 1e-7


@pytest.mark.parametrize("n", [3, 6])
def test_inverse_dynamics_inverts_forward_dynamics(n):
    rng = np.random.default_rng(7 + n)
    robot = Robot(random_chain(rng, n))
    q, qd, tau = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    qdd = robot.forward_dynamics(q, qd, tau)
    assert np.allclose(robot.inverse_dynamics(q, qd, qdd), tau, rtol=0, atol=1e-10)
    assert np.allclose(robot.computed_torque(q, qd, qdd), tau, rtol=0, atol=1e-10)


@pytest.mark.parametrize("with_gravity", [False, True])
def test_energy_is_conserved_without_torque(with_gravity):
    rng = np.random.default_rng(42)
    n = 4
    chain = random_chain(rng, n, gravity=(0.0, 0.0, -9.81) if with_gravity else (0.0, 0.0, 0.0))
    robot = Robot(chain)
    zero = np.zeros(n)

    def rhs(_t, x):
        return np.concatenate((x[n:], robot.forward_dynamics(x[:n], x[n:], zero)))

    x0 = np.concatenate((rng.normal(size=n), rng.normal(size=n)))
    sol = solve_ivp(rhs, (0, 10), x0, method="DOP853", rtol=1e-13, atol=1e-13)
    assert sol.success

    def energy(x):
        return robot.kinetic_energy(x[:n], x[n:]) + robot.potential_energy(x[:n])

    e0 = energy(x0)
    drift = max(abs(energy(sol.y[:, k]) - e0) for k in range(sol.y.shape[1]))
    # relative to the energy scale of the motion: kinetic plus |potential| at the start
    scale = robot.kinetic_energy(x0[:n], x0[n:]) + abs(robot.potential_energy(x0[:n]))
    assert drift / scale < 1e-8, (drift, scale)


def test_potential_energy_gradient_is_minus_gravity_force():
    rng = np.random.default_rng(3)
    robot = Robot(random_chain(rng, 5))
    q = rng.normal(size=5)
    eps = 1e-6
    grad = np.array([(robot.potential_energy(q + eps * e) - robot.potential_energy(q - eps * e)) / (2 * eps) for e in np.eye(5)])
    assert np.allclose(-grad, robot.gravity(q), atol=1e-7)


def test_mass_factors_scale_each_link_like_pinocchio():
    rng = np.random.default_rng(11)
    chain = random_chain(rng, 5)
    factors = np.array([1.3, 0.7, 1.0, 1.2, 0.9])
    scaled = Robot(chain).with_mass_factors(factors)
    # reference: a Pinocchio model built from independently scaled numbers
    from dataclasses import replace

    ref = PinocchioReference(
        replace(chain, mass=chain.mass * factors, inertia_com=chain.inertia_com * factors[:, None, None])
    )
    q, qd, tau = rng.normal(size=5), rng.normal(size=5), rng.normal(size=5)
    assert rel_err(scaled.forward_dynamics(q, qd, tau), ref.forward_dynamics(q, qd, tau)) < 1e-9
    # uniform factor: A, C q̇ and Q^g scale exactly by it
    base = Robot(chain)
    uniform = base.with_mass_factors(np.full(5, 1.2))
    assert np.allclose(uniform.inertia(q), 1.2 * base.inertia(q), rtol=1e-13, atol=0)
    assert np.allclose(uniform.gravity(q), 1.2 * base.gravity(q), rtol=1e-13, atol=1e-15)


def test_bad_arguments_name_the_variable():
    robot = Robot(random_chain(np.random.default_rng(0), 3))
    with pytest.raises(DimensionError, match=r"qd: expected \(3,\), got \(2,\)"):
        robot.coriolis_force(np.zeros(3), np.zeros(2))
    with pytest.raises(RobotDescriptionError, match=r"mass_factor\[2\] = -1"):
        robot.with_mass_factors([1.0, -1.0, 1.0])
    with pytest.raises(RobotDescriptionError, match="3 values"):
        robot.with_mass_factors([1.0, 1.0])
