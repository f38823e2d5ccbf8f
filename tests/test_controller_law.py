"""Runtime controller law: λ-PID outer loop (eq 13) and computed-torque inner loop (eq 10).

References are independent of the code under test: the analytic closed loop
(λs/4 + 1)/(λs + 1)^4, scipy.signal, solve_ivp / fine Euler integration of the continuous law,
and eq 10 evaluated with textbook closed-form dynamics of a planar arm written in this file.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from robopid.control.computed_torque import MODES, ComputedTorqueController
from robopid.control.pid import ControllerError, LambdaPID
from robopid.errors import DimensionError, RobopidError

try:  # the gains of eq 25 (another engineer's module); formulas as fallback
    from robopid.control.tuning import lambda_tuning
except ImportError:  # pragma: no cover - only before tuning.py existed
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class _Gains:
        kp: float
        ki: float
        kd: float
        Tf: float
        lam: float

    def lambda_tuning(lam):
        return _Gains(kp=1 / lam**2, ki=1 / (4 * lam**3), kd=3 / (2 * lam), Tf=lam / 4, lam=lam)


GRAVITY = 9.81


# ----------------------------------------------------------------------------------------------
# Stand-in robots (duck-typed like robopid.dynamics.rodrigues.Robot)
# ----------------------------------------------------------------------------------------------
class PlanarArm:
    """n-link planar arm in the vertical (x, y) plane, point mass m_k at the end of link k.

    theta_k = q_1 + ... + q_k; point k at (Σ_{i≤k} l_i cos θ_i, Σ_{i≤k} l_i sin θ_i); gravity −y.
    A = Σ m_k J_kᵀ J_k, C from the Christoffel symbols of the analytic ∂A/∂q, Q^g = −∂V/∂q.
    """

    def __init__(self, lengths, masses, g=GRAVITY):
        self.lengths = np.asarray(lengths, dtype=float)
        self.masses = np.asarray(masses, dtype=float)
        self.g = g
        self.n = len(self.lengths)

    def with_mass_factors(self, f):
        return PlanarArm(self.lengths, self.masses * np.asarray(f, dtype=float), self.g)

    def _trig(self, q):
        theta = np.cumsum(q)
        return self.lengths * np.cos(theta), self.lengths * np.sin(theta)

    def _jacobians(self, q):
        lc, ls = self._trig(q)
        n = self.n
        J = np.zeros((n, 2, n))  # J[k] = ∂(x_k, y_k)/∂q
        for k in range(n):
            for j in range(k + 1):
                J[k, 0, j] = -ls[j : k + 1].sum()
                J[k, 1, j] = lc[j : k + 1].sum()
        return J

    def _hessians(self, q):
        lc, ls = self._trig(q)
        n = self.n
        H = np.zeros((n, 2, n, n))  # H[k, :, j, l] = ∂²(x_k, y_k)/∂q_j∂q_l
        for k in range(n):
            for j in range(k + 1):
                for l in range(k + 1):
                    m = max(j, l)
                    H[k, 0, j, l] = -lc[m : k + 1].sum()
                    H[k, 1, j, l] = -ls[m : k + 1].sum()
        return H

    def inertia(self, q):
        J = self._jacobians(q)
        return np.einsum("k,kai,kaj->ij", self.masses, J, J)

    def _dA(self, q):
        J, H = self._jacobians(q), self._hessians(q)
        # dA[i, j, l] = ∂A_ij/∂q_l
        t = np.einsum("k,kail,kaj->ijl", self.masses, H, J)
        return t + t.transpose(1, 0, 2)

    def coriolis(self, q, qd):
        dA = self._dA(q)
        # c[i, j, l] = ½ (∂A_ij/∂q_l + ∂A_il/∂q_j − ∂A_jl/∂q_i)
        c = 0.5 * (dA + np.transpose(dA, (0, 2, 1)) - np.transpose(dA, (2, 0, 1)))
        return np.einsum("ijl,l->ij", c, qd)

    def coriolis_force(self, q, qd):
        return self.coriolis(q, qd) @ qd

    def gravity(self, q):
        J = self._jacobians(q)
        return -self.g * np.einsum("k,kj->j", self.masses, J[:, 1, :])

    def forward_dynamics(self, q, qd, tau):
        return np.linalg.solve(self.inertia(q), tau - self.coriolis_force(q, qd) + self.gravity(q))


class CoriolisOnly:
    """Wrapper exposing ``coriolis`` but not ``coriolis_force`` (the controller must use C @ qd)."""

    def __init__(self, robot):
        self._r = robot
        self.n = robot.n

    def inertia(self, q):
        return self._r.inertia(q)

    def coriolis(self, q, qd):
        return self._r.coriolis(q, qd)

    def gravity(self, q):
        return self._r.gravity(q)


class UnitJoint:
    """One joint with constant inertia J and no gravity: J q'' = tau."""

    n = 1

    def __init__(self, J=1.0):
        self.J = J

    def inertia(self, q):
        return np.array([[self.J]])

    def coriolis_force(self, q, qd):
        return np.zeros(1)

    def gravity(self, q):
        return np.zeros(1)


def spong_two_link(m1, m2, l1, l2, q, qd, g=GRAVITY):
    """Textbook closed-form A, C, Q^g of the 2-link planar arm with point masses at the link ends."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    A = np.array(
        [
            [m1 * l1**2 + m2 * (l1**2 + l2**2 + 2 * l1 * l2 * c2), m2 * (l2**2 + l1 * l2 * c2)],
            [m2 * (l2**2 + l1 * l2 * c2), m2 * l2**2],
        ]
    )
    hh = -m2 * l1 * l2 * s2
    C = np.array([[hh * qd[1], hh * (qd[0] + qd[1])], [-hh * qd[0], 0.0]])
    Qg = -np.array([(m1 + m2) * g * l1 * c1 + m2 * g * l2 * c12, m2 * g * l2 * c12])
    return A, C, Qg


def closed_loop_step(t, lam):
    """Step response of (λs/4 + 1)/(λs + 1)^4, derived by hand (partial fractions)."""
    s = np.asarray(t) / lam
    e = np.exp(-s)
    return 1.0 - e * (1.0 + s + s**2 / 2.0 + s**3 / 6.0) + s**3 * e / 24.0


def continuous_pid_rhs(gains, q, q_f, z, q_ref):
    """The continuous law written out here: returns (u, q_f', z')."""
    qd_f = (q - q_f) / gains.Tf
    u = -gains.kp * q_f - gains.kd * qd_f + gains.ki * z
    return u, qd_f, q_ref - q_f


# ----------------------------------------------------------------------------------------------
# Stand-in robot sanity (the reference must itself be right)
# ----------------------------------------------------------------------------------------------
def test_stand_in_arm_matches_textbook_two_link():
    arm = PlanarArm([0.7, 0.5], [1.3, 0.8])
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, qd = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2)
        A, C, Qg = spong_two_link(1.3, 0.8, 0.7, 0.5, q, qd)
        np.testing.assert_allclose(arm.inertia(q), A, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(arm.coriolis(q, qd), C, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(arm.gravity(q), Qg, rtol=1e-13, atol=1e-13)


def test_stand_in_three_link_identities():
    """A symmetric positive definite, Ȧ − 2C skew (so the Christoffel form is right), Q^g = −∂V/∂q."""
    arm = PlanarArm([0.4, 0.35, 0.2], [2.0, 1.5, 0.6])
    rng = np.random.default_rng(2)
    q, qd = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)
    A = arm.inertia(q)
    np.testing.assert_allclose(A, A.T, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(A) > 0)
    eps = 1e-6
    Adot = (arm.inertia(q + eps * qd) - arm.inertia(q - eps * qd)) / (2 * eps)
    N = Adot - 2 * arm.coriolis(q, qd)
    np.testing.assert_allclose(N, -N.T, atol=1e-8)

    def potential(qq):
        th = np.cumsum(qq)
        y = np.cumsum(arm.lengths * np.sin(th))
        return GRAVITY * float(arm.masses @ y)

    grad = np.array([(potential(q + eps * e) - potential(q - eps * e)) / (2 * eps) for e in np.eye(3)])
    np.testing.assert_allclose(arm.gravity(q), -grad, atol=1e-7)


# ----------------------------------------------------------------------------------------------
# Outer loop: continuous law, discretisation
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("lam", [0.5, 0.1])
def test_continuous_law_gives_analytic_closed_loop(lam):
    """solve_ivp of LambdaPID.output (the law at an instant) + filter/integral ODEs on q'' = u."""
    gains = lambda_tuning(lam)
    pid = LambdaPID(gains, 1)
    pid.reset([0.0], [1.0])
    q_ref = 1.0

    def rhs(t, x):
        q, qd, q_f, z = x
        pid.set_state({"q_f": [q_f], "z": [z]})
        u = pid.output([q])[0]
        return [qd, u, (q - q_f) / gains.Tf, q_ref - q_f]

    t = np.linspace(0.0, 10.0 * lam, 401)
    x0 = [0.0, 0.0, 0.0, gains.kp * 0.0 / gains.ki]
    sol = solve_ivp(rhs, (t[0], t[-1]), x0, t_eval=t, rtol=1e-10, atol=1e-12, method="DOP853")
    tf = signal.lti([lam / 4.0, 1.0], np.poly([-1.0 / lam] * 4) * lam**4)
    _, y_ref = signal.step(tf, T=t)
    np.testing.assert_allclose(sol.y[0], y_ref, atol=1e-7)
    np.testing.assert_allclose(closed_loop_step(t, lam), y_ref, atol=1e-9)  # hand derivation agrees


def _discrete_double_integrator_error(lam, h, n_tau=10.0):
    """Max |q(t_k) − analytic| for the discrete law on q'' = u integrated exactly (u held)."""
    gains = lambda_tuning(lam)
    pid = LambdaPID(gains, 3)
    q0 = np.array([0.0, math.pi / 4, -0.3])
    r = np.array([1.0, 1.0, 0.7])
    q, qd = q0.copy(), np.zeros(3)
    pid.reset(q, r)
    steps = int(round(n_tau * lam / h))
    err = 0.0
    for k in range(steps):
        u = pid.output(q, r)
        pid.advance(q, r, h)
        q, qd = q + h * qd + 0.5 * h * h * u, qd + h * u
        expected = q0 + (r - q0) * closed_loop_step((k + 1) * h, lam)
        err = max(err, float(np.max(np.abs(q - expected) / np.abs(r - q0))))
    return err


@pytest.mark.parametrize("lam", [0.5, 0.1])
def test_discrete_loop_matches_analytic_and_converges_linearly(lam):
    errs = [_discrete_double_integrator_error(lam, h) for h in (2e-3, 1e-3, 5e-4)]
    assert errs[1] < 0.01, f"error at h = 1 ms is {errs[1]:.3%} of the step"
    for coarse, fine in zip(errs, errs[1:]):
        assert fine <= 0.55 * coarse, f"error did not halve with h: {errs}"


def test_one_step_equals_fine_euler_of_continuous_law():
    gains = lambda_tuning(0.3)
    rng = np.random.default_rng(3)
    n = 6
    for h in (1e-3, 0.0173, 0.2):  # variable h, up to h > Tf
        q_f0, z0 = rng.normal(size=n), rng.normal(size=n)
        q, r = rng.normal(size=n), rng.normal(size=n)
        pid = LambdaPID(gains, n)
        pid.set_state({"q_f": q_f0.tolist(), "z": z0.tolist()})
        pid.advance(q, r, h)
        steps = 20000
        dt = h / steps
        qf, z = q_f0.copy(), z0.copy()
        for _ in range(steps):
            _, dqf, dz = continuous_pid_rhs(gains, q, qf, z, r)
            qf, z = qf + dt * dqf, z + dt * dz
        # Euler's global error on q_f ≤ (dt / 2Tf) max|q_f0 − q| · max(x e^-x) < (dt / Tf) max|dev|
        bound = dt / gains.Tf * np.max(np.abs(q_f0 - q))
        np.testing.assert_allclose(pid.q_f, qf, rtol=0, atol=bound)
        np.testing.assert_allclose(pid.z, z, rtol=0, atol=h * bound)
        # and tight against solve_ivp
        sol = solve_ivp(
            lambda t, x: np.concatenate(continuous_pid_rhs(gains, q, x[:n], x[n:], r)[1:]),
            (0, h), np.concatenate([q_f0, z0]), rtol=1e-12, atol=1e-14, method="DOP853",
        )
        np.testing.assert_allclose(pid.q_f, sol.y[:n, -1], atol=1e-11)
        np.testing.assert_allclose(pid.z, sol.y[n:, -1], atol=1e-11)


def test_one_step_equals_matrix_exponential():
    """x = [q_f, z, q, q_ref] with held inputs is x' = M x: the step is expm(M h) x, for h from
    1e-9 s (no cancellation in 1 − a) to 100 Tf."""
    from scipy.linalg import expm

    gains = lambda_tuning(0.2)
    Tf = gains.Tf
    M = np.array([[-1 / Tf, 0, 1 / Tf, 0], [-1, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]], dtype=float)
    rng = np.random.default_rng(8)
    for h in (1e-9, 1e-6, 1e-3, 0.05, 5.0):
        x0 = rng.normal(size=(4, 5))
        pid = LambdaPID(gains, 5)
        pid.set_state({"q_f": x0[0].tolist(), "z": x0[1].tolist()})
        pid.advance(x0[2], x0[3], h)
        x1 = expm(M * h) @ x0
        np.testing.assert_allclose(pid.q_f, x1[0], rtol=1e-12, atol=1e-14, err_msg=f"h = {h}")
        # the increment of z is what matters (z itself is O(1)): compare increments relatively
        dz_ref = x1[1] - x0[1]
        np.testing.assert_allclose(pid.z - x0[1], dz_ref, rtol=1e-6, atol=1e-13 * max(h, 1e-3), err_msg=f"h = {h}")


def test_variable_steps_match_piecewise_integration_and_compose():
    gains = lambda_tuning(0.2)
    rng = np.random.default_rng(4)
    n = 2
    pid = LambdaPID(gains, n)
    pid.reset([0.1, -0.2], [0.0, 0.0])
    x = np.concatenate([pid.q_f, pid.z])
    for h in rng.uniform(1e-4, 0.08, 12):
        q, r = rng.normal(size=n), rng.normal(size=n)
        pid.advance(q, r, h)
        sol = solve_ivp(
            lambda t, y: np.concatenate(continuous_pid_rhs(gains, q, y[:n], y[n:], r)[1:]),
            (0, h), x, rtol=1e-12, atol=1e-14, method="DOP853",
        )
        x = sol.y[:, -1]
        np.testing.assert_allclose(np.concatenate([pid.q_f, pid.z]), x, atol=1e-10)
    # semigroup: with inputs held, h1 then h2 equals h1 + h2
    a, b = LambdaPID(gains, n), LambdaPID(gains, n)
    st = {"q_f": [0.3, -1.0], "z": [2.0, 0.5]}
    a.set_state(st)
    b.set_state(st)
    q, r = np.array([1.0, 0.2]), np.array([-0.4, 0.9])
    a.advance(q, r, 0.013)
    a.advance(q, r, 0.029)
    b.advance(q, r, 0.042)
    np.testing.assert_allclose(a.q_f, b.q_f, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(a.z, b.z, rtol=1e-14, atol=1e-15)


def test_matches_discrete_controller_tf_impulse_and_step():
    """The stateful law's feedback path equals tuning.discrete_controller_tf (ZOH-equivalent of C(s))."""
    tuning = pytest.importorskip("robopid.control.tuning")
    if not hasattr(tuning, "discrete_controller_tf"):
        pytest.skip("discrete_controller_tf not available")
    gains = lambda_tuning(0.5)
    for h in (1e-3, 0.05):
        num, den = tuning.discrete_controller_tf(gains, h)
        k = 200
        for name, q_seq in (("impulse", np.r_[1.0, np.zeros(k - 1)]), ("step", np.ones(k))):
            pid = LambdaPID(gains, 1)
            pid.reset([0.0], [0.0])
            u = []
            for qk in q_seq:
                u.append(pid.output([qk])[0])
                pid.advance([qk], [0.0], h)
            expected = -signal.lfilter(num, den, q_seq)  # U(z) = −C_d(z) Q(z)
            scale = np.max(np.abs(expected))
            np.testing.assert_allclose(u, expected, atol=1e-9 * scale, err_msg=f"{name}, h = {h}")


def test_set_point_path_is_integral_only():
    """U = (ki/s) Q_ref − C(s) Q: with q = 0 held, u(t) = ki ∫ q_ref dt exactly (q_f stays 0)."""
    gains = lambda_tuning(0.4)
    pid = LambdaPID(gains, 1)
    pid.reset([0.0], [1.0])
    h = 0.01
    for k in range(50):
        u = pid.output([0.0])[0]
        assert u == pytest.approx(gains.ki * k * h, rel=1e-12, abs=1e-15)
        pid.advance([0.0], [1.0], h)


# ----------------------------------------------------------------------------------------------
# Bumpless start
# ----------------------------------------------------------------------------------------------
def test_bumpless_start_at_paper_initial_position():
    q0 = np.array([0.0, math.pi / 4, 0.0])
    arm = PlanarArm([0.4, 0.35, 0.2], [2.0, 1.5, 0.6])
    gains = lambda_tuning(0.5)
    naive_u = -gains.kp * q0  # eq 13 with q_f = q0, z = 0: the kick that reset() avoids
    assert abs(naive_u[1]) > 1.0
    ctrl = ComputedTorqueController(arm, gains)
    ctrl.reset(q0, np.zeros(3), q0)
    tau, u = ctrl.output(q0, np.zeros(3), q0)
    assert np.all(u == 0.0)
    np.testing.assert_allclose(tau, -arm.gravity(q0), rtol=1e-13)  # holds the arm against gravity
    # closed loop with the exact model: nothing moves, u stays 0
    q, qd, h = q0.copy(), np.zeros(3), 1e-3
    for _ in range(500):
        tau, u = ctrl.output(q, qd, q0)
        assert np.max(np.abs(u)) < 1e-10
        ctrl.advance(q, qd, q0, h)
        qd = qd + h * arm.forward_dynamics(q, qd, tau)
        q = q + h * qd
    np.testing.assert_allclose(q, q0, atol=1e-10)


# ----------------------------------------------------------------------------------------------
# Inner loop: eq 10 and the pid_gravity mode
# ----------------------------------------------------------------------------------------------
def test_torque_equals_eq10_with_textbook_two_link():
    m, l = (1.3, 0.8), (0.7, 0.5)
    arm = PlanarArm(l, m)
    gains = lambda_tuning(0.25)
    rng = np.random.default_rng(5)
    for robot in (arm, CoriolisOnly(arm)):
        ctrl = ComputedTorqueController(robot, gains)
        ctrl.reset([0.2, -0.4], [0.0, 0.0], [1.0, 1.0])
        for _ in range(5):
            q, qd, r = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2)
            ctrl.advance(q, qd, r, 0.01)
            st = ctrl.get_state()
            q_f, z = np.array(st["q_f"]), np.array(st["z"])
            tau, u = ctrl.output(q, qd, r)
            u_ref = -gains.kp * q_f - gains.kd * (q - q_f) / gains.Tf + gains.ki * z
            A, C, Qg = spong_two_link(m[0], m[1], l[0], l[1], q, qd)
            np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(tau, A @ u_ref + C @ qd - Qg, rtol=1e-12, atol=1e-10)


def test_nominal_mass_factor_scales_the_model():
    m, l = (1.3, 0.8), (0.7, 0.5)
    ctrl = ComputedTorqueController(PlanarArm(l, m), lambda_tuning(0.5), nominal_mass_factor=[1.2, 0.9])
    q, qd = np.array([0.3, 0.5]), np.array([0.2, -0.1])
    ctrl.reset(q, qd, [1.0, 1.0])
    ctrl.advance(q, qd, [1.0, 1.0], 0.1)
    tau, u = ctrl.output(q, qd, [1.0, 1.0])
    A, C, Qg = spong_two_link(1.2 * m[0], 0.9 * m[1], l[0], l[1], q, qd)
    np.testing.assert_allclose(tau, A @ u + C @ qd - Qg, rtol=1e-12)


def test_pid_gravity_mode_torque():
    m, l = (1.3, 0.8), (0.7, 0.5)
    arm = PlanarArm(l, m)
    ctrl = ComputedTorqueController(arm, lambda_tuning(0.5), mode="pid_gravity")
    q0 = np.array([0.1, 0.9])
    ctrl.reset(q0, [0.0, 0.0], [1.0, 1.0])
    A0, _, _ = spong_two_link(*m, *l, q0, [0.0, 0.0])
    q, qd, r = np.array([0.5, -0.7]), np.array([1.0, 2.0]), np.array([1.0, 1.0])
    ctrl.advance(q, qd, r, 0.05)
    tau, u = ctrl.output(q, qd, r)
    _, _, Qg = spong_two_link(*m, *l, q, qd)
    np.testing.assert_allclose(tau, np.diag(A0) * u - Qg, rtol=1e-12)
    assert ctrl.get_state()["inertia_diag"] == np.diag(A0).tolist()


def _run_arm(ctrl, plant, q0, r, t_end, h):
    q, qd = np.array(q0, float), np.zeros(plant.n)
    ctrl.reset(q, qd, r)
    out = []
    for k in range(int(round(t_end / h))):
        tau, _ = ctrl.output(q, qd, r)
        ctrl.advance(q, qd, r, h)

        def f(x):
            return np.concatenate([x[plant.n :], plant.forward_dynamics(x[: plant.n], x[plant.n :], tau)])

        x = np.concatenate([q, qd])
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        q, qd = x[: plant.n], x[plant.n :]
        out.append(((k + 1) * h, q.copy()))
    return out


def test_computed_torque_linearises_nonlinear_arm():
    """Exact nominal model: every joint of the 3-link arm follows (λs/4+1)/(λs+1)^4 (paper scenario)."""
    arm = PlanarArm([0.4, 0.35, 0.2], [2.0, 1.5, 0.6])
    lam, q0, r = 0.5, np.array([0.0, math.pi / 4, 0.0]), np.ones(3)
    out = _run_arm(ComputedTorqueController(arm, lambda_tuning(lam)), arm, q0, r, 2.5, 2e-3)
    err = max(np.max(np.abs(q - (q0 + (r - q0) * closed_loop_step(t, lam))) / np.abs(r - q0)) for t, q in out)
    assert err < 0.01, f"max deviation {err:.3%} of the step"


@pytest.mark.parametrize("mode", MODES)
def test_integral_action_removes_model_error(mode):
    """True masses 10 % above the nominal ones: the set point is still reached (integral action)."""
    arm = PlanarArm([0.4, 0.35, 0.2], [2.0, 1.5, 0.6])
    nominal = arm.with_mass_factors([1 / 1.1] * 3)
    r = np.array([1.0, 1.0, 1.0])
    ctrl = ComputedTorqueController(nominal, lambda_tuning(0.2), mode=mode)
    out = _run_arm(ctrl, arm, [0.0, math.pi / 4, 0.0], r, 6.0, 5e-3)
    # pid_gravity ignores coupling and Coriolis terms: slower convergence
    np.testing.assert_allclose(out[-1][1], r, atol=1e-4 if mode == "computed_torque" else 1e-2)


# ----------------------------------------------------------------------------------------------
# Torque limits and anti-windup
# ----------------------------------------------------------------------------------------------
def _saturated_step(anti_windup, tau_max=0.2, blocked_until=0.0, t_end=40.0, h=1e-2):
    """Unit step on J q'' = tau (J = 1) with |tau| ≤ tau_max; the joint is blocked (q = qd = 0)
    by an obstacle until ``blocked_until`` (s), so the controller stays saturated that long."""
    ctrl = ComputedTorqueController(UnitJoint(), lambda_tuning(0.5), tau_max=[tau_max], anti_windup=anti_windup)
    q, qd, r = np.zeros(1), np.zeros(1), np.ones(1)
    ctrl.reset(q, qd, r)
    qs, taus, sat = [], [], []
    for k in range(int(round(t_end / h))):
        tau, _ = ctrl.output(q, qd, r)
        ctrl.advance(q, qd, r, h)
        if (k + 1) * h > blocked_until:
            q, qd = q + h * qd + 0.5 * h * h * tau, qd + h * tau  # exact for held tau
        qs.append(q[0])
        taus.append(tau[0])
        sat.append(ctrl.saturated[0])
    return np.array(qs), np.array(taus), np.array(sat)


def test_anti_windup_recovers_after_long_saturation():
    """Joint blocked for 5 s with the torque saturated, then released."""
    h = 1e-2
    q_aw, tau_aw, sat_aw = _saturated_step(True, tau_max=1.0, blocked_until=5.0)
    q_raw, tau_raw, sat_raw = _saturated_step(False, tau_max=1.0, blocked_until=5.0)
    assert np.all(np.abs(tau_aw) <= 1.0) and np.all(np.abs(tau_raw) <= 1.0)
    assert sat_aw[:500].sum() * h > 4.0 and sat_raw[:500].sum() * h > 4.0  # saturated for > 4 s
    over_aw, over_raw = q_aw.max() - 1.0, q_raw.max() - 1.0
    assert over_raw > 1.0, f"unprotected integrator overshoot {over_raw:.3f} rad"
    assert over_aw < 0.15, f"anti-windup overshoot {over_aw:.3f} rad"
    assert abs(q_aw[-1] - 1.0) < 1e-3  # back on the set point


def test_anti_windup_with_tight_torque_limit():
    """Step with a limit far below what the linear loop asks for: no windup oscillation."""
    q_aw, tau_aw, _ = _saturated_step(True, tau_max=0.2)
    q_raw, _, _ = _saturated_step(False, tau_max=0.2)
    assert np.all(np.abs(tau_aw) <= 0.2)
    assert q_aw.max() - 1.0 < 0.01
    assert abs(q_aw[-1] - 1.0) < 1e-3
    assert q_raw.max() - 1.0 > 0.3  # the unprotected loop overshoots (and keeps oscillating)


def test_conditional_integration_rule():
    ctrl = ComputedTorqueController(UnitJoint(), lambda_tuning(0.5), tau_max=[0.1])
    ctrl.reset([0.0], [0.0], [0.0])
    st = ctrl.get_state()
    # saturated high (z large) and error positive: integral must not move
    st["z"] = [5.0]
    ctrl.set_state(st)
    ctrl.advance([0.0], [0.0], [1.0], 0.01)
    assert ctrl.saturated[0] and ctrl.integral_held[0]
    assert ctrl.get_state()["z"] == [5.0]
    # saturated high but error negative (integral pulls out of saturation): integral advances
    ctrl.set_state(st)
    ctrl.advance([0.0], [0.0], [-1.0], 0.01)
    assert ctrl.saturated[0] and not ctrl.integral_held[0]
    assert ctrl.get_state()["z"][0] == pytest.approx(5.0 - 0.01, rel=1e-12)
    # saturated low and error negative: held
    st["z"] = [-5.0]
    ctrl.set_state(st)
    ctrl.advance([0.0], [0.0], [-1.0], 0.01)
    assert ctrl.integral_held[0] and ctrl.get_state()["z"] == [-5.0]
    # limit inf: never held
    free = ComputedTorqueController(UnitJoint(), lambda_tuning(0.5))
    free.reset([0.0], [0.0], [0.0])
    st["z"] = [5.0]
    free.set_state(st)
    free.advance([0.0], [0.0], [1.0], 0.01)
    assert not free.saturated[0] and not free.integral_held[0]


# ----------------------------------------------------------------------------------------------
# Sample and hold
# ----------------------------------------------------------------------------------------------
def _signal(t):
    return np.array([0.3 * math.sin(2.0 * t) + 0.1 * t, 0.5 * math.cos(3.0 * t)])


def _reference_sampled(arm, gains, sample_times, inputs_at):
    """Brute force: a sample_time_s = 0 controller stepped with h = Ts at the sample instants."""
    ref = ComputedTorqueController(arm, gains)
    q_init = inputs_at(0.0)
    ref.reset(q_init, np.zeros(2), [1.0, 1.0])
    taus = []
    for i, ts in enumerate(sample_times):
        q = inputs_at(ts)
        taus.append(ref.output(q, np.zeros(2), [1.0, 1.0])[0])
        ref.advance(q, np.zeros(2), [1.0, 1.0], sample_times[1] - sample_times[0])
    return np.array(taus)


@pytest.mark.parametrize("h", [1e-3, 3e-3, 0.025])
def test_sample_and_hold(h):
    """Ts = 10 ms; communication step a divisor (1 ms), not a divisor (3 ms), larger (25 ms)."""
    arm = PlanarArm([0.7, 0.5], [1.3, 0.8])
    gains, Ts = lambda_tuning(0.2), 0.01
    ctrl = ComputedTorqueController(arm, gains, sample_time_s=Ts)
    steps = int(round(0.3 / h))
    comm = np.arange(steps + 1) * h
    ctrl.reset(_signal(0.0), np.zeros(2), [1.0, 1.0])
    out = []
    for k in range(steps + 1):
        q = _signal(comm[k])
        tau, _ = ctrl.output(q, np.zeros(2), [1.0, 1.0])
        tau2, _ = ctrl.output(q, np.zeros(2), [1.0, 1.0])
        assert np.array_equal(tau, tau2)  # output is pure
        out.append(tau)
        ctrl.advance(q, np.zeros(2), [1.0, 1.0], h)
    out = np.array(out)
    m_max = int(np.floor(comm[-1] / Ts + 1e-9))
    samples = np.arange(m_max + 1) * Ts

    # documented rule: a sample instant in [t_k, t_k + h) uses the inputs at t_k
    def inputs_at(ts):
        return _signal(comm[int(np.floor(ts / h + 1e-9))])

    ref = _reference_sampled(arm, gains, samples, inputs_at)
    for k, t in enumerate(comm):
        m = int(np.floor(t / Ts + 1e-9))  # last sample at or before t
        np.testing.assert_allclose(out[k], ref[m], rtol=1e-13, atol=1e-13, err_msg=f"t = {t}")
    if h < Ts:  # held between samples
        assert np.array_equal(out[1], out[0])


# ----------------------------------------------------------------------------------------------
# State round trip
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode,ts", [("computed_torque", 0.0), ("pid_gravity", 0.007)])
def test_state_round_trip_bitwise(mode, ts):
    arm = PlanarArm([0.7, 0.5], [1.3, 0.8])
    make = lambda: ComputedTorqueController(arm, lambda_tuning(0.3), tau_max=[3.0, 1.0], mode=mode, sample_time_s=ts)
    a = make()
    rng = np.random.default_rng(6)
    a.reset([0.1, 0.2], [0.0, 0.0], [1.0, -1.0])
    for _ in range(37):
        a.advance(rng.normal(size=2), rng.normal(size=2), [1.0, -1.0], 0.003)
    st = a.get_state()
    text = json.dumps(st, allow_nan=False)
    b = make()
    b.set_state(json.loads(text))
    assert b.get_state() == st
    assert json.dumps(b.get_state(), allow_nan=False) == text
    for _ in range(50):
        q, qd = rng.normal(size=2), rng.normal(size=2)
        before = a.get_state()
        ta, ua = a.output(q, qd, [1.0, -1.0])
        assert a.get_state() == before  # output() is pure
        tb, ub = b.output(q, qd, [1.0, -1.0])
        assert ta.tobytes() == tb.tobytes() and ua.tobytes() == ub.tobytes()
        a.advance(q, qd, [1.0, -1.0], 0.003)
        b.advance(q, qd, [1.0, -1.0], 0.003)
    assert a.get_state() == b.get_state()


def test_set_state_rejects_bad_states():
    arm = PlanarArm([0.7, 0.5], [1.3, 0.8])
    ctrl = ComputedTorqueController(arm, lambda_tuning(0.3))
    ctrl.reset([0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    good = ctrl.get_state()
    with pytest.raises(ControllerError, match="lacks"):
        ctrl.set_state({k: v for k, v in good.items() if k != "z"})
    with pytest.raises(ControllerError, match=r"z\[2\]"):
        ctrl.set_state({**good, "z": [0.0, float("nan")]})
    with pytest.raises(ControllerError, match="mode"):
        ctrl.set_state({**good, "mode": "pid_gravity"})
    with pytest.raises(ControllerError, match="n = 3"):
        ctrl.set_state({**good, "n": 3})


# ----------------------------------------------------------------------------------------------
# Errors
# ----------------------------------------------------------------------------------------------
def test_errors():
    arm = PlanarArm([0.7, 0.5], [1.3, 0.8])
    gains = lambda_tuning(0.5)

    class BadLam:
        kp, ki, kd, Tf, lam = 1.0, 1.0, 1.0, 0.1, -0.5

    with pytest.raises(ControllerError, match="λ"):
        LambdaPID(BadLam(), 2)

    class NoIntegral:
        kp, ki, kd, Tf = 1.0, 0.0, 1.0, 0.1

    with pytest.raises(ControllerError, match=r"gains.ki must be a finite number > 0, got 0.0"):
        LambdaPID(NoIntegral(), 2)
    with pytest.raises(ControllerError, match="number of joints"):
        LambdaPID(lambda_tuning(0.5), 0)
    with pytest.raises(RobopidError, match="λ"):  # tuning's own error
        lambda_tuning(0.0)
    with pytest.raises(ControllerError, match="tau_max\\[2\\]"):
        ComputedTorqueController(arm, gains, tau_max=[1.0, -1.0])
    with pytest.raises(ControllerError, match="'computed_torque', 'pid_gravity'"):
        ComputedTorqueController(arm, gains, mode="computed-torque")
    with pytest.raises(ControllerError, match="sample_time_s"):
        ComputedTorqueController(arm, gains, sample_time_s=-0.01)
    with pytest.raises(DimensionError, match=r"expected \(2,\), got \(3,\)"):
        ComputedTorqueController(arm, gains, tau_max=[1.0, 1.0, 1.0])
    ctrl = ComputedTorqueController(arm, gains)
    with pytest.raises(ControllerError, match="before reset"):
        ctrl.output([0, 0], [0, 0], [0, 0])
    ctrl.reset([0, 0], [0, 0], [0, 0])
    with pytest.raises(ControllerError, match=r"q\[2\] \(joint 2\) is nan"):
        ctrl.output([0.0, float("nan")], [0, 0], [0, 0])
    with pytest.raises(ControllerError, match=r"qd\[1\] \(joint 1\) is inf"):
        ctrl.advance([0, 0], [float("inf"), 0], [0, 0], 0.01)
    with pytest.raises(ControllerError, match=r"q_ref\[1\]"):
        ctrl.advance([0, 0], [0, 0], [float("-inf"), 0], 0.01)
    with pytest.raises(DimensionError, match="qd"):
        ctrl.output([0, 0], [0, 0, 0], [0, 0])
    with pytest.raises(ControllerError, match="step size h"):
        ctrl.advance([0, 0], [0, 0], [0, 0], -1e-3)
    assert issubclass(ControllerError, RobopidError)


def test_sample_clock_does_not_drift():
    """10⁵ communication steps of 1 ms (not exact in binary) with Ts = 10 ms: exactly one sample per
    10 steps, each at the communication point (plain t += h drifts by ~1e-10 s here)."""
    ctrl = ComputedTorqueController(UnitJoint(), lambda_tuning(0.5), sample_time_s=0.01)
    ctrl.reset([0.0], [0.0], [0.0])
    x = [0.0]
    for k in range(100_000):
        ctrl.advance(x, x, x, 0.001)
        if k % 10 == 9:  # a sample instant is now due, the one after it is not
            assert ctrl.get_state()["next_sample"] == (k + 1) // 10
    assert abs(ctrl.time_s - 100.0) < 1e-12


# ----------------------------------------------------------------------------------------------
# With the project's robot model (skipped until robopid.dynamics / robopid.robots exist)
# ----------------------------------------------------------------------------------------------
def _neuroarm3():
    pytest.importorskip("robopid.dynamics.rodrigues")
    robots = pytest.importorskip("robopid.robots")
    return robots.load_robot("neuroarm3")


def test_with_project_robot_torque_and_bumpless_start():
    robot = _neuroarm3()
    q0 = np.array([0.0, math.pi / 4, 0.0])
    ctrl = ComputedTorqueController(robot, lambda_tuning(0.5))
    ctrl.reset(q0, np.zeros(3), q0)
    tau, u = ctrl.output(q0, np.zeros(3), q0)
    assert np.all(u == 0.0)
    np.testing.assert_allclose(tau, -robot.gravity(q0), rtol=1e-12)
    rng = np.random.default_rng(7)
    for _ in range(3):
        q, qd = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
        ctrl.advance(q, qd, np.ones(3), 0.01)
        tau, u = ctrl.output(q, qd, np.ones(3))
        np.testing.assert_allclose(tau, robot.inverse_dynamics(q, qd, u), rtol=1e-10, atol=1e-10)
    f = np.array([1.1, 0.8, 1.3])
    wrong = ComputedTorqueController(robot, lambda_tuning(0.5), nominal_mass_factor=f)
    wrong.reset(q0, np.zeros(3), q0)
    tau, u = wrong.output(q0, np.zeros(3), q0)
    np.testing.assert_allclose(tau, -robot.with_mass_factors(f).gravity(q0), rtol=1e-12)


def test_with_project_robot_exact_model_is_linear():
    robot = _neuroarm3()
    lam, q0, r = 0.1, np.array([0.0, math.pi / 4, 0.0]), np.ones(3)
    out = _run_arm(ComputedTorqueController(robot, lambda_tuning(lam)), robot, q0, r, 0.8, 1e-3)
    err = max(np.max(np.abs(q - (q0 + (r - q0) * closed_loop_step(t, lam))) / np.abs(r - q0)) for t, q in out)
    assert err < 0.01, f"max deviation {err:.3%} of the step"
