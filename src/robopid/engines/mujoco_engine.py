"""MuJoCo plant engine: MuJoCo's own model, forward dynamics and integrators from the same URDF.

The URDF is rewritten once, in memory, into the rigid-body model our plant has, then compiled
by MuJoCo's URDF importer:

* off-chain joints (``ChainModel.locked_joints``) become ``fixed`` at the loader's lock
  position (0, or a mimic joint's offset folded into the joint origin);
* ``<visual>``/``<collision>`` geometry (and so any mesh file), ``<mimic>``, ``<dynamics>``,
  ``<transmission>``, ``<gazebo>`` … are dropped: a contact-free, loss-free joint model;
* a ``<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="false"/>``
  block keeps every link a body with exactly the URDF's inertial (MuJoCo stores it in
  principal axes: ``body_inertia`` + ``body_iquat``).

After compiling, constraints (contacts, joint limits, equality) and passive forces are
disabled (springs and dampers too) and damping, armature, friction loss and stiffness set to zero, gravity set.
Viscous friction (:meth:`set_friction`) becomes MuJoCo's joint damping (``dof_damping``, the
damper flag enabled): the passive torque −b q̇, evaluated by MuJoCo's integrator at every
stage. Coulomb friction is refused: MuJoCo's ``frictionloss`` is a constraint, not the plant
contract's −F_c tanh(q̇ / v_c).
``step(tau, h)`` runs ``ceil(h / timestep_s - 1e-9)`` MuJoCo steps of equal length h/steps
with ``qfrc_applied = tau`` (no actuators). Mass factors scale ``body_mass`` and
``body_inertia`` of every body of chain body i's rigid group (``body_ipos`` unchanged), which is
the loader's merged body i scaled.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree

import numpy as np

from .base import (
    EngineBase,
    EngineError,
    check_gravity,
    check_positive,
    locked_positions,
    rigid_groups,
    substep_count,
)

__all__ = ["MujocoEngine", "reduced_urdf"]

INTEGRATORS = {"RK4": "mjINT_RK4", "implicitfast": "mjINT_IMPLICITFAST", "implicit": "mjINT_IMPLICIT",
               "Euler": "mjINT_EULER"}
_KEEP_LINK = ("inertial",)
_KEEP_JOINT = ("parent", "child", "origin", "axis", "limit")
_COMPILER = {"discardvisual": "true", "fusestatic": "false", "balanceinertia": "false",
             "inertiafromgeom": "false"}


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _matrix_rpy(rot: np.ndarray) -> tuple:
    """URDF rpy (R = Rz(y) Ry(p) Rx(r)) of a rotation matrix."""
    pitch = math.atan2(-rot[2, 0], math.hypot(rot[0, 0], rot[1, 0]))
    if abs(math.cos(pitch)) > 1e-12:
        roll = math.atan2(rot[2, 1], rot[2, 2])
        yaw = math.atan2(rot[1, 0], rot[0, 0])
    else:  # gimbal lock: put everything into yaw
        roll = 0.0
        yaw = math.atan2(-rot[0, 1], rot[1, 1])
    return roll, pitch, yaw


def _floats(text, default) -> list:
    return [float(v) for v in text.split()] if text else list(default)


def _fold_lock_into_origin(joint: ElementTree.Element, value: float) -> None:
    """Make ``joint`` fixed at position ``value`` (rad or m) by moving its origin."""
    kind = joint.get("type")
    joint.set("type", "fixed")
    if value == 0.0 or kind not in ("revolute", "continuous", "prismatic"):
        return
    origin = joint.find("origin")
    if origin is None:
        origin = ElementTree.SubElement(joint, "origin")
    xyz = np.array(_floats(origin.get("xyz"), (0, 0, 0)))
    rot = _rpy_matrix(_floats(origin.get("rpy"), (0, 0, 0)))
    axis_el = joint.find("axis")
    axis = np.array(_floats(axis_el.get("xyz") if axis_el is not None else None, (1, 0, 0)))
    axis = axis / np.linalg.norm(axis)
    if kind == "prismatic":
        xyz = xyz + rot @ (value * axis)
    else:
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        rot = rot @ (np.eye(3) + math.sin(value) * k + (1 - math.cos(value)) * (k @ k))
    origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
    origin.set("rpy", " ".join(repr(float(v)) for v in _matrix_rpy(rot)))


def reduced_urdf(urdf_path, locked: dict) -> str:
    """The URDF text MuJoCo compiles: locked joints fixed, geometry and extras stripped.

    Parameters
    ----------
    urdf_path : str or os.PathLike
        Source URDF.
    locked : dict
        Joint name → lock position (rad or m), e.g. from
        :func:`~robopid.engines.base.locked_positions`.
    """
    try:
        root = ElementTree.parse(str(urdf_path)).getroot()
    except (OSError, ElementTree.ParseError) as exc:
        raise EngineError(f"{urdf_path}: cannot read URDF ({exc})") from exc
    for child in list(root):
        if child.tag == "link":
            for part in list(child):
                if part.tag not in _KEEP_LINK:
                    child.remove(part)
        elif child.tag == "joint":
            for part in list(child):
                if part.tag not in _KEEP_JOINT:
                    child.remove(part)
            if child.get("name") in locked:
                _fold_lock_into_origin(child, locked[child.get("name")])
        else:
            root.remove(child)
    block = ElementTree.Element("mujoco")
    ElementTree.SubElement(block, "compiler", _COMPILER)
    root.insert(0, block)
    return ElementTree.tostring(root, encoding="unicode")


class MujocoEngine(EngineBase):
    """Plant engine on MuJoCo (contact-free, no limits, no joint losses).

    Parameters
    ----------
    urdf_path : str or os.PathLike
        URDF file (meshes are never read).
    tip : str, optional
        Tip link of the chain, as for :func:`robopid.load_robot`; off-chain joints are locked.
    timestep_s : float
        Largest MuJoCo step, s; each ``step`` uses equal steps ≤ this.
    integrator : {"RK4", "implicitfast", "implicit", "Euler"}
        MuJoCo's integrator (``opt.integrator``). ``"Euler"`` is MuJoCo's semi-implicit Euler.
    gravity : array_like, shape (3,)
        Gravitational acceleration in the base frame, m/s².
    chain : ChainModel, optional
        The chain as our loader built it (e.g. from a plant FMU's ``robot.json``); given, the
        URDF is not parsed by yourdfpy and ``tip`` is ignored (joint names, locked joints and
        the tool link are taken from it).

    Examples
    --------
    >>> import robopid
    >>> from robopid.engines import MujocoEngine
    >>> engine = MujocoEngine(robopid.builtin_urdf_path("neuroarm3"), timestep_s=1e-4)
    >>> engine.reset([0.0, 0.785, 0.0], [0.0, 0.0, 0.0])
    >>> engine.step([0.0, 0.0, 0.0], 1e-3)
    >>> engine.q.shape
    (3,)
    """

    engine_name = "mujoco"

    def __init__(self, urdf_path, tip=None, timestep_s=1e-4, integrator="RK4", gravity=(0.0, 0.0, -9.81),
                 chain=None):
        import mujoco

        super().__init__(urdf_path, tip, chain)
        self._mj = mujoco
        if integrator not in INTEGRATORS:
            raise EngineError(f"integrator = {integrator!r}; expected one of {', '.join(INTEGRATORS)}")
        self.integrator = integrator
        self.timestep_s = check_positive("timestep_s", timestep_s)
        self.gravity = check_gravity(gravity)

        locks = locked_positions(self.urdf_path, self.chain.locked_joints)
        self.urdf_text = reduced_urdf(self.urdf_path, locks)
        try:
            model = mujoco.MjModel.from_xml_string(self.urdf_text)
        except ValueError as exc:
            raise EngineError(f"{self.urdf_path}: MuJoCo cannot compile the URDF: {exc}") from exc
        opt = model.opt
        opt.integrator = getattr(mujoco.mjtIntegrator, INTEGRATORS[integrator])
        opt.timestep = self.timestep_s
        opt.gravity[:] = self.gravity
        bits = mujoco.mjtDisableBit
        for flag in ("mjDSBL_CONSTRAINT", "mjDSBL_CONTACT", "mjDSBL_LIMIT", "mjDSBL_EQUALITY",
                     "mjDSBL_FRICTIONLOSS", "mjDSBL_SPRING", "mjDSBL_DAMPER"):
            opt.disableflags |= int(getattr(bits, flag))
        model.jnt_limited[:] = 0
        model.jnt_stiffness[:] = 0.0
        model.dof_damping[:] = 0.0
        model.dof_armature[:] = 0.0
        model.dof_frictionloss[:] = 0.0
        if model.nv != self.n or model.nq != self.n:
            raise EngineError(f"{self.urdf_path}: MuJoCo's model has nq = {model.nq}, nv = {model.nv}; "
                              f"the chain has n = {self.n} joints {self.joint_names}")
        qadr, dadr = [], []
        for name in self.joint_names:
            try:
                joint = model.joint(name)
            except KeyError as exc:
                raise EngineError(f"MuJoCo's model has no joint {name!r}") from exc
            if int(model.jnt_type[joint.id]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise EngineError(f"joint {name!r}: MuJoCo joint type {model.jnt_type[joint.id]}, "
                                  "expected a hinge or slide")
            qadr.append(int(model.jnt_qposadr[joint.id]))
            dadr.append(int(model.jnt_dofadr[joint.id]))
        self._qadr = np.array(qadr)
        self._dadr = np.array(dadr)
        self.model = model
        self.data = mujoco.MjData(model)
        self._scratch = mujoco.MjData(model)
        try:
            self._tool_body = model.body(self.tool_name).id
        except KeyError as exc:
            raise EngineError(f"MuJoCo's model has no body {self.tool_name!r} (tool link)") from exc
        groups = rigid_groups(self.urdf_path, self.joint_names)
        self._body_group = np.zeros(model.nbody, dtype=int)
        for b in range(1, model.nbody):
            name = model.body(b).name
            if name not in groups:
                raise EngineError(f"MuJoCo body {name!r} is not a link of {self.urdf_path}")
            self._body_group[b] = groups[name]
        self._nominal_mass = model.body_mass.copy()
        self._nominal_inertia = model.body_inertia.copy()

    # -- physics hooks ---------------------------------------------------------------------
    def _apply_mass_factors(self, factors):
        scale = np.concatenate(([1.0], factors))[self._body_group]
        self.model.body_mass[:] = self._nominal_mass * scale
        self.model.body_inertia[:] = self._nominal_inertia * scale[:, None]
        self._mj.mj_setConst(self.model, self._scratch)

    def _apply_gravity(self, gravity):
        self.model.opt.gravity[:] = gravity

    def _apply_friction(self, viscous, coulomb):
        bad = [f"coulomb_friction[{i + 1}] = {float(v)!r}" for i, v in enumerate(coulomb) if v != 0.0]
        if bad:
            raise EngineError("the MuJoCo plant models no Coulomb friction (MuJoCo's frictionloss is a "
                              "constraint, not the contract's -Fc tanh(qd/vc)): " + ", ".join(bad)
                              + "; use 0 here, or the Pinocchio or robopid plant")
        self.model.dof_damping[self._dadr] = viscous
        damper = int(self._mj.mjtDisableBit.mjDSBL_DAMPER)
        if viscous.any():
            self.model.opt.disableflags &= ~damper
        else:
            self.model.opt.disableflags |= damper

    def _load(self, data, q, qd, tau):
        data.qpos[self._qadr] = q
        data.qvel[self._dadr] = qd
        data.qfrc_applied[:] = 0.0
        data.qfrc_applied[self._dadr] = tau

    def _set_physical_state(self):
        self._load(self.data, self._q, self._qd, self._tau)
        self.data.time = self._time

    def _advance(self, tau, duration):
        steps = substep_count(duration, self.timestep_s)
        self.model.opt.timestep = duration / steps
        data = self.data
        data.qfrc_applied[self._dadr] = tau
        self._mj.mj_step(self.model, data, steps)
        return data.qpos[self._qadr].copy(), data.qvel[self._dadr].copy()

    def _acceleration(self, q, qd, tau):
        data = self._scratch
        self._load(data, q, qd, tau)
        self._mj.mj_forward(self.model, data)
        return data.qacc[self._dadr].copy()

    def _tool_point(self, q):
        data = self._scratch
        data.qpos[self._qadr] = q
        self._mj.mj_kinematics(self.model, data)
        return data.xpos[self._tool_body].copy()

    # -- extras for tests ------------------------------------------------------------------
    def inertia(self, q) -> np.ndarray:
        """MuJoCo's joint-space inertia matrix at ``q``, our joint order, shape (n, n)."""
        data = self._scratch
        self._load(data, self._vector("q", q), np.zeros(self.n), np.zeros(self.n))
        self._mj.mj_forward(self.model, data)
        full = np.zeros((self.model.nv, self.model.nv))
        try:  # mujoco >= 3.3: mj_fullM(m, d, dst); before: mj_fullM(m, dst, qM)
            self._mj.mj_fullM(self.model, data, full)
        except TypeError:
            self._mj.mj_fullM(self.model, full, data.qM)
        return full[np.ix_(self._dadr, self._dadr)].copy()
