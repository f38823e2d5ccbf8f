"""Pinocchio plant engine: the articulated-body algorithm (``pin.aba``) on the same URDF.

Pinocchio parses the URDF itself (urdfdom), merges fixed links itself and computes q̈ with
ABA, so nothing of robopid's dynamics is used; only the chain's *choice* (joint names, the
off-chain joints to lock, the tool link) comes from :func:`robopid.robots.urdf.load_chain_model`.

* Locked joints are removed with ``pin.buildReducedModel`` at the loader's lock position.
* Joint order is robopid's (by name). A URDF ``continuous`` joint is (cos θ, sin θ) in
  Pinocchio's configuration (nq = 2, nv = 1); the engine's state keeps the angle θ, so the
  integrated coordinates are exactly those of our plant.
* Integration: the same options as our plant — ``"rk4"``: classical RK4 with
  :func:`~robopid.engines.base.substep_count` equal substeps ≤ ``max_substep_s``;
  ``"adaptive"``: scipy's DOP853 with rtol = atol = ``tolerance``.
* Mass factors scale each joint's body inertia in the reduced model (mass and rotational
  inertia about the COM, COM unchanged); that body is the merge of the moving link and
  everything rigidly attached to it, as in our loader.
"""

from __future__ import annotations

import numpy as np

from .base import (
    EngineBase,
    EngineError,
    check_gravity,
    check_positive,
    locked_positions,
    substep_count,
)

__all__ = ["PinocchioEngine"]

INTEGRATORS = ("rk4", "adaptive")


class PinocchioEngine(EngineBase):
    """Plant engine on Pinocchio's ABA.

    Parameters
    ----------
    urdf_path : str or os.PathLike
        URDF file (meshes are never read).
    tip : str, optional
        Tip link of the chain, as for :func:`robopid.load_robot`; off-chain joints are locked.
    gravity : array_like, shape (3,)
        Gravitational acceleration in the base frame, m/s².
    integrator : {"rk4", "adaptive"}
        Our plant's integrator options (``integrator`` parameter 1 and 2 of the plant FMU).
    max_substep_s : float
        Largest RK4 substep, s.
    tolerance : float
        rtol = atol of DOP853 (``"adaptive"``).
    chain : ChainModel, optional
        The chain as our loader built it (e.g. from a plant FMU's ``robot.json``); given, the
        URDF is not parsed by yourdfpy and ``tip`` is ignored (joint names, locked joints and
        the tool link are taken from it).

    Examples
    --------
    >>> import robopid
    >>> from robopid.engines import PinocchioEngine
    >>> engine = PinocchioEngine(robopid.builtin_urdf_path("neuroarm3"))
    >>> engine.reset([0.0, 0.785, 0.0], [0.0, 0.0, 0.0])
    >>> engine.step([0.0, 0.0, 0.0], 1e-3)
    >>> engine.q.shape
    (3,)
    """

    engine_name = "pinocchio"

    def __init__(self, urdf_path, tip=None, gravity=(0.0, 0.0, -9.81), integrator="rk4",
                 max_substep_s=1e-3, tolerance=1e-10, chain=None):
        import pinocchio as pin

        super().__init__(urdf_path, tip, chain)
        self._pin = pin
        if integrator not in INTEGRATORS:
            raise EngineError(f"integrator = {integrator!r}; expected one of {', '.join(INTEGRATORS)}")
        self.integrator = integrator
        self.max_substep_s = check_positive("max_substep_s", max_substep_s)
        self.tolerance = check_positive("tolerance", tolerance)
        self.gravity = check_gravity(gravity)

        full = pin.buildModelFromUrdf(self.urdf_path)
        locks = locked_positions(self.urdf_path, self.chain.locked_joints)
        if locks:
            q_lock = pin.neutral(full)
            ids = []
            for name, value in locks.items():
                jid = self._joint_id(full, name)
                ids.append(jid)
                _write_joint(full, q_lock, jid, value)
            model = pin.buildReducedModel(full, ids, q_lock)
        else:
            model = full
        model.gravity.linear = self.gravity
        if model.nv != self.n:
            raise EngineError(f"{self.urdf_path}: Pinocchio's model has nv = {model.nv} after locking "
                              f"{sorted(locks)}, the chain has n = {self.n} joints {self.joint_names}")
        self.model = model
        self.data = model.createData()
        self._ids = [self._joint_id(model, name) for name in self.joint_names]
        joints = [model.joints[j] for j in self._ids]
        for name, joint in zip(self.joint_names, joints):
            if joint.nv != 1 or joint.nq not in (1, 2):
                raise EngineError(f"joint {name!r}: Pinocchio joint {joint.shortname()} has nq = "
                                  f"{joint.nq}, nv = {joint.nv}; expected a 1-DOF joint")
        self._v_index = np.array([j.idx_v for j in joints])
        self._lin_ours = np.array([i for i, j in enumerate(joints) if j.nq == 1], dtype=int)
        self._lin_q = np.array([j.idx_q for j in joints if j.nq == 1], dtype=int)
        self._cir_ours = np.array([i for i, j in enumerate(joints) if j.nq == 2], dtype=int)
        self._cir_q = np.array([j.idx_q for j in joints if j.nq == 2], dtype=int)
        self._neutral = pin.neutral(model)
        # our coordinates are Pinocchio's own (1-DOF joints with nq = 1, in our order): no mapping
        identity = np.arange(self.n)
        self._identity = (model.nq == self.n and not self._cir_ours.size
                          and np.array_equal(self._lin_q, identity) and np.array_equal(self._v_index, identity))
        self._nominal_inertias = [pin.Inertia(model.inertias[j]) for j in self._ids]
        self._tool_frame = model.getFrameId(self.tool_name, pin.FrameType.BODY)
        if self._tool_frame >= len(model.frames):
            raise EngineError(f"{self.urdf_path}: Pinocchio's model has no body frame {self.tool_name!r}")

    @staticmethod
    def _joint_id(model, name: str) -> int:
        jid = model.getJointId(name)
        if jid >= model.njoints:
            raise EngineError(f"Pinocchio's model has no joint {name!r}")
        return jid

    # -- coordinates -----------------------------------------------------------------------
    def configuration(self, q) -> np.ndarray:
        """Pinocchio configuration (nq,) for our joint positions ``q`` (n,)."""
        config = self._neutral.copy()
        config[self._lin_q] = q[self._lin_ours]
        angles = q[self._cir_ours]
        config[self._cir_q] = np.cos(angles)
        config[self._cir_q + 1] = np.sin(angles)
        return config

    def _to_v(self, x) -> np.ndarray:
        v = np.zeros(self.model.nv)
        v[self._v_index] = x
        return v

    # -- physics hooks ---------------------------------------------------------------------
    def _apply_mass_factors(self, factors):
        pin = self._pin
        for jid, nominal, f in zip(self._ids, self._nominal_inertias, factors):
            self.model.inertias[jid] = pin.Inertia(f * nominal.mass, nominal.lever.copy(),
                                                   f * nominal.inertia)

    def _apply_gravity(self, gravity):
        self.model.gravity.linear = gravity

    def _acceleration(self, q, qd, tau):
        if self._has_friction:
            tau = tau + self.friction_torque(qd)
        if self._identity:
            return np.array(self._pin.aba(self.model, self.data, q, qd, tau))
        a = self._pin.aba(self.model, self.data, self.configuration(q), self._to_v(qd), self._to_v(tau))
        return np.asarray(a)[self._v_index].copy()

    def _advance(self, tau, duration):
        if self.integrator == "rk4":
            return self._rk4(tau, duration)
        return self._dop853(tau, duration)

    def _rk4(self, tau, duration):
        steps = substep_count(duration, self.max_substep_s)
        h = duration / steps
        acc = self._acceleration
        x, v = self._q.copy(), self._qd.copy()
        for _ in range(steps):
            a1 = acc(x, v, tau)
            k1x = v
            k2x = v + 0.5 * h * a1
            a2 = acc(x + 0.5 * h * k1x, k2x, tau)
            k3x = v + 0.5 * h * a2
            a3 = acc(x + 0.5 * h * k2x, k3x, tau)
            k4x = v + h * a3
            a4 = acc(x + h * k3x, k4x, tau)
            x = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        return x, v

    def _dop853(self, tau, duration):
        from scipy.integrate import solve_ivp

        n = self.n

        def rhs(_t, y):
            return np.concatenate((y[n:], self._acceleration(y[:n], y[n:], tau)))

        y0 = np.concatenate((self._q, self._qd))
        sol = solve_ivp(rhs, (0.0, duration), y0, method="DOP853", rtol=self.tolerance, atol=self.tolerance)
        if not sol.success:
            raise EngineError(f"pinocchio: DOP853 failed over {duration:.16g} s: {sol.message}")
        y = sol.y[:, -1]
        return y[:n].copy(), y[n:].copy()

    def _tool_point(self, q):
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, self.configuration(q))
        return np.array(self.data.oMf[self._tool_frame].translation, dtype=float)

    # -- extras for tests and benchmarks -----------------------------------------------------
    def inertia(self, q) -> np.ndarray:
        """Joint-space inertia matrix from CRBA at ``q``, our joint order, shape (n, n)."""
        mass = self._pin.crba(self.model, self.data, self.configuration(self._vector("q", q)))
        mass = np.triu(mass) + np.triu(mass, 1).T
        return mass[np.ix_(self._v_index, self._v_index)].copy()


def _write_joint(model, config, jid: int, value: float) -> None:
    """Write a 1-DOF joint position (rad or m) into a Pinocchio configuration."""
    joint = model.joints[jid]
    if joint.nv != 1:
        if value == 0.0:  # planar/floating joint locked at its neutral (identity) configuration
            return
        raise EngineError(f"joint {model.names[jid]!r} has nv = {joint.nv}; it can only be locked at "
                          f"its neutral configuration, not at {value!r}")
    if joint.nq == 2:
        config[joint.idx_q:joint.idx_q + 2] = (np.cos(value), np.sin(value))
    else:
        config[joint.idx_q] = value
