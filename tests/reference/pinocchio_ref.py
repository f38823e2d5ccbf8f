"""Independent reference dynamics: Pinocchio built from the same URDF file.

Pinocchio parses the URDF with its own parser (urdfdom), merges fixed links itself and
computes the dynamics with its own algorithms (CRBA, RNEA, ABA), so agreement with robopid is
a real cross-check of both the loader and the Rodrigues dynamics.

Conventions bridged here:

* joint order: robopid orders the chain from the base; Pinocchio orders its joints by its own
  tree traversal. Every quantity is mapped **by joint name**.
* ``continuous`` joints have nq = 2 in Pinocchio (cos θ, sin θ), nv = 1.
* gravity sign: Pinocchio's generalized gravity g solves M q̈ + C q̇ + g = τ, robopid's
  Q^g solves A q̈ + C q̇ − Q^g = τ, hence Q^g = −g.
* locked joints (off the chosen chain) are removed with ``pin.buildReducedModel`` at their
  lock position (0, or a mimic joint's offset).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


class PinocchioReference:
    """Pinocchio model of a URDF, indexed like a robopid chain.

    Parameters
    ----------
    path : str or Path
        URDF file.
    joint_names : sequence of str
        The robopid chain's joint names, base first (``ChainModel.joint_names``).
    locked : dict or sequence of str
        Joints to lock (names); a dict maps name → lock position (rad or m), default 0.
    gravity : array_like, shape (3,)
        Gravity in the base frame, m/s².
    """

    def __init__(self, path, joint_names, locked=(), gravity=(0.0, 0.0, -9.81)):
        full = pin.buildModelFromUrdf(str(path))
        if not isinstance(locked, dict):
            locked = {name: 0.0 for name in locked}
        if locked:
            q_lock = pin.neutral(full)
            ids = []
            for name, value in locked.items():
                jid = full.getJointId(name)
                if jid >= full.njoints:
                    raise KeyError(f"Pinocchio model has no joint {name!r}")
                ids.append(jid)
                _set_joint(full, q_lock, jid, value)
            model = pin.buildReducedModel(full, ids, q_lock)
        else:
            model = full
        model.gravity.linear = np.asarray(gravity, dtype=float)
        self.model = model
        self.data = model.createData()
        self.joint_names = tuple(joint_names)
        ids = []
        for name in self.joint_names:
            jid = model.getJointId(name)
            if jid >= model.njoints:
                raise KeyError(f"Pinocchio model has no joint {name!r}")
            ids.append(jid)
        if model.nv != len(ids):
            raise ValueError(
                f"Pinocchio model has nv = {model.nv}, robopid chain has {len(ids)} joints"
            )
        self._ids = ids
        self._v_index = np.array([model.joints[j].idx_v for j in ids])

    # -- coordinates -----------------------------------------------------------------------
    def configuration(self, q) -> np.ndarray:
        """Pinocchio configuration vector for robopid joint positions ``q`` (n,)."""
        config = pin.neutral(self.model)
        for jid, value in zip(self._ids, np.asarray(q, dtype=float)):
            _set_joint(self.model, config, jid, float(value))
        return config

    def velocity(self, qd) -> np.ndarray:
        """Pinocchio velocity (nv,) for robopid joint rates ``qd`` (n,)."""
        v = np.zeros(self.model.nv)
        v[self._v_index] = np.asarray(qd, dtype=float)
        return v

    def _ours(self, vector) -> np.ndarray:
        return np.asarray(vector)[self._v_index].copy()

    # -- dynamics --------------------------------------------------------------------------
    def inertia(self, q) -> np.ndarray:
        """Joint-space inertia matrix M(q) in robopid joint order, (n, n)."""
        mass = pin.crba(self.model, self.data, self.configuration(q))
        mass = np.triu(mass) + np.triu(mass, 1).T
        return mass[np.ix_(self._v_index, self._v_index)].copy()

    def coriolis_force(self, q, qd) -> np.ndarray:
        """C(q, q̇) q̇ = rnea(q, q̇, 0) − rnea(q, 0, 0), (n,)."""
        config, v = self.configuration(q), self.velocity(qd)
        zero = np.zeros(self.model.nv)
        nle = pin.rnea(self.model, self.data, config, v, zero).copy()
        grav = pin.rnea(self.model, self.data, config, zero, zero).copy()
        return self._ours(nle - grav)

    def gravity(self, q) -> np.ndarray:
        """robopid's Q^g(q) = −(Pinocchio generalized gravity), (n,)."""
        grav = pin.computeGeneralizedGravity(self.model, self.data, self.configuration(q))
        return -self._ours(grav)

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """q̈ from Pinocchio's ABA, (n,)."""
        tau_pin = np.zeros(self.model.nv)
        tau_pin[self._v_index] = np.asarray(tau, dtype=float)
        qdd = pin.aba(self.model, self.data, self.configuration(q), self.velocity(qd), tau_pin)
        return self._ours(qdd)

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """τ from Pinocchio's RNEA, (n,)."""
        tau = pin.rnea(
            self.model, self.data, self.configuration(q), self.velocity(qd), self.velocity(qdd)
        )
        return self._ours(tau)

    def frame_position(self, q, link_name: str) -> np.ndarray:
        """Origin of link ``link_name`` in the base frame, (3,), m."""
        fid = self.model.getFrameId(link_name, pin.FrameType.BODY)
        if fid >= len(self.model.frames):
            raise KeyError(f"Pinocchio model has no body frame {link_name!r}")
        pin.framesForwardKinematics(self.model, self.data, self.configuration(q))
        return self.data.oMf[fid].translation.copy()


def _set_joint(model, config, jid: int, value: float) -> None:
    """Write a 1-DOF joint position (rad or m) into a Pinocchio configuration vector."""
    joint = model.joints[jid]
    if joint.nv != 1:
        raise ValueError(f"joint {model.names[jid]!r} has nv = {joint.nv}, expected 1")
    if joint.nq == 2:  # unbounded revolute (URDF continuous): (cos θ, sin θ)
        config[joint.idx_q : joint.idx_q + 2] = (np.cos(value), np.sin(value))
    else:
        config[joint.idx_q] = value
