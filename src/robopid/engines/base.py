"""The plant-engine contract: what a plant FMU slave needs from a rigid-body engine.

A *plant engine* integrates the joint-space dynamics of one robot (from a URDF file) with the
torque held constant over each interval, exactly what a plant FMU does in ``doStep``. Our own
Rodrigues plant (:class:`~robopid.engines.rodrigues_engine.RodriguesEngine`),
:class:`~robopid.engines.pinocchio_engine.PinocchioEngine` and
:class:`~robopid.engines.mujoco_engine.MujocoEngine` all offer it, so a plant slave can drive
any of them:

    engine.set_mass_factors(mass_factor)      # before reset (parameters)
    engine.set_gravity(gravity)
    engine.reset(q0, qd0)                     # exitInitializationMode
    engine.step(tau + tau_dist, h)            # doStep: torque held over h seconds
    engine.q, engine.qd, engine.qdd, engine.end_effector()   # outputs
    state = engine.get_state(); engine.set_state(state)      # fmi2Get/SetFMUstate

Conventions (those of :mod:`robopid.robots.urdf`): joints are the chain's moving joints in
order from the base, named as in the URDF; off-chain joints are locked at zero (or at a mimic
joint's offset); q in rad (m for prismatic joints); gravity along -z of the URDF base frame
unless given.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ElementTree
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import DimensionError, RobopidError

__all__ = [
    "EngineError",
    "EngineStateError",
    "PlantEngine",
    "EngineBase",
    "substep_count",
    "locked_positions",
    "rigid_groups",
]

#: Format tag of every engine state dict.
STATE_FORMAT = "robopid-engine-state/1"


class EngineError(RobopidError, ValueError):
    """A plant engine that cannot be built or driven as asked (bad option, unknown joint, ...)."""


class EngineStateError(EngineError):
    """A state dict that does not belong to this engine (format, engine, joints, sizes)."""


@runtime_checkable
class PlantEngine(Protocol):
    """What a plant FMU slave calls. Arrays are float64 of shape (n,) unless stated."""

    n: int
    joint_names: tuple

    def set_mass_factors(self, factors) -> None:
        """True mass of link i = factors[i] × its mass in the URDF (inertia scaled alike)."""

    def set_gravity(self, gravity) -> None:
        """Gravitational acceleration in the base frame, shape (3,), m/s²."""

    def set_friction(self, viscous, coulomb) -> None:
        """Joint friction of the plant contract: torque −b q̇ − F_c tanh(q̇ / v_c) at each joint,
        b = ``viscous`` (N·m·s/rad), F_c = ``coulomb`` (N·m), v_c = 1e-3 rad/s."""

    def reset(self, q0, qd0) -> None:
        """Start from q0 (rad or m), qd0 (rad/s or m/s); the held torque becomes zero."""

    def step(self, tau_total, duration_s: float) -> None:
        """Integrate over ``duration_s`` (> 0, may vary per call) with ``tau_total`` held."""

    @property
    def q(self) -> np.ndarray: ...

    @property
    def qd(self) -> np.ndarray: ...

    @property
    def qdd(self) -> np.ndarray:
        """Acceleration at the current state with the last torque, rad/s² (m/s²)."""

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """q̈ at any state with torque tau, without changing the state (for ``qdd`` with the
        current inputs: the plant's direct feedthrough from tau)."""

    def end_effector(self) -> np.ndarray:
        """Tool point (origin of the tip link) in the base frame, shape (3,), m."""

    def get_state(self) -> dict:
        """JSON-serialisable state (plain lists and floats); ``set_state`` restores it exactly."""

    def set_state(self, state: dict) -> None: ...


def substep_count(duration_s: float, max_substep_s: float) -> int:
    """Number of equal substeps ≤ ``max_substep_s`` covering ``duration_s``.

    ``max(1, ceil(duration_s / max_substep_s - 1e-9))``: the rule of our plant's RK4, so a
    duration that is an integer multiple of the substep up to round-off is not split once more.
    """
    return max(1, int(math.ceil(duration_s / max_substep_s - 1e-9)))


def check_duration(duration_s) -> float:
    """``duration_s`` as a float, or EngineError unless it is finite and > 0."""
    try:
        value = float(duration_s)
    except (TypeError, ValueError):
        value = math.nan
    if not (value > 0.0 and math.isfinite(value)):
        raise EngineError(f"duration_s = {duration_s!r}; expected a finite interval > 0 s")
    return value


def check_positive(name: str, value) -> float:
    """``value`` as a float, or EngineError naming ``name`` unless it is finite and > 0."""
    try:
        value_f = float(value)
    except (TypeError, ValueError):
        value_f = math.nan
    if not (value_f > 0.0 and math.isfinite(value_f)):
        raise EngineError(f"{name} = {value!r}; expected a finite value > 0")
    return value_f


def check_gravity(gravity) -> np.ndarray:
    """``gravity`` as a (3,) float array, or EngineError."""
    try:
        arr = np.asarray(gravity, dtype=float)
    except (TypeError, ValueError):
        raise EngineError(f"gravity = {gravity!r}; expected 3 finite values (m/s²)") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise EngineError(f"gravity = {np.asarray(gravity).tolist()!r}; expected 3 finite values (m/s²)")
    return arr


# --------------------------------------------------------------------------- URDF helpers


def _urdf_root(path) -> ElementTree.Element:
    where = os.fspath(path)
    try:
        return ElementTree.parse(where).getroot()
    except (OSError, ElementTree.ParseError) as exc:
        raise EngineError(f"{where}: cannot read URDF ({exc})") from exc


def locked_positions(path, locked_joints) -> dict:
    """Lock position of every joint in ``locked_joints``: 0, or a mimic joint's offset (rad or m).

    The same rule as the loader (:mod:`robopid.robots.urdf`).
    """
    root = _urdf_root(path)
    wanted = set(locked_joints)
    positions = {}
    for joint in root.findall("joint"):
        name = joint.get("name")
        if name in wanted:
            mimic = joint.find("mimic")
            offset = mimic.get("offset") if mimic is not None else None
            positions[name] = float(offset) if offset is not None else 0.0
    missing = wanted - set(positions)
    if missing:
        raise EngineError(f"{os.fspath(path)}: locked joint(s) {sorted(missing)} not in the file")
    return positions


def rigid_groups(path, chain_joints) -> dict:
    """Map every link of the URDF to the chain body it moves with.

    Body 0 is the fixed base group; body i ≥ 1 (1-based) is the child link of chain joint i
    and every link rigidly attached below it (fixed joints and locked off-chain joints). This
    is the loader's merging rule, so scaling every link of group i by ``mass_factor[i]`` is
    the same as scaling the merged body i.
    """
    root = _urdf_root(path)
    index = {name: i + 1 for i, name in enumerate(chain_joints)}
    children: dict = {}
    child_links = set()
    for joint in root.findall("joint"):
        parent = joint.find("parent").get("link")
        child = joint.find("child").get("link")
        children.setdefault(parent, []).append((joint.get("name"), child))
        child_links.add(child)
    links = [link.get("name") for link in root.findall("link")]
    roots = [name for name in links if name not in child_links]
    if len(roots) != 1:
        raise EngineError(f"{os.fspath(path)}: expected one root link, found {roots!r}")
    groups = {roots[0]: 0}
    stack = [roots[0]]
    while stack:
        link = stack.pop()
        for joint_name, child in children.get(link, []):
            groups[child] = index.get(joint_name, groups[link])
            stack.append(child)
    return groups


# --------------------------------------------------------------------------- shared behaviour


class EngineBase:
    """Shared bookkeeping of the engines: names, argument checks, mass factors, JSON state.

    Subclasses implement ``_apply_mass_factors``, ``_set_physical_state``, ``_advance``,
    ``_acceleration``, ``_tool_point`` and ``_extra_state`` / ``_restore_extra_state``.
    """

    engine_name = "engine"

    def __init__(self, urdf_path, tip=None, chain=None):
        self.urdf_path = os.fspath(urdf_path)
        if not os.path.isfile(self.urdf_path):
            raise EngineError(f"{self.urdf_path}: URDF file not found")
        if chain is None:
            from ..robots.urdf import load_chain_model

            chain = load_chain_model(self.urdf_path, tip)
        #: The loader's view of the chain (names, locked joints, tool link; not used for physics).
        self.chain = chain
        self.tip = tip
        self.n = self.chain.n
        self.joint_names = tuple(self.chain.joint_names)
        self.tool_name = self.chain.tool_name
        self._mass_factors = np.ones(self.n)
        self._viscous = np.zeros(self.n)
        self._coulomb = np.zeros(self.n)
        self._has_friction = False  # any coefficient non-zero (kept with them by set_friction)
        self._q = np.zeros(self.n)
        self._qd = np.zeros(self.n)
        self._tau = np.zeros(self.n)
        self._qdd = None
        self._time = 0.0

    # -- checks ----------------------------------------------------------------------------
    def _vector(self, name: str, value) -> np.ndarray:
        arr = np.array(value, dtype=float)
        if arr.shape != (self.n,):
            raise DimensionError(f"wrong argument size for {name}: expected ({self.n},), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise EngineError(f"{name} = {arr.tolist()!r}; expected finite values")
        return arr

    # -- contract --------------------------------------------------------------------------
    @property
    def mass_factors(self) -> np.ndarray:
        return self._mass_factors.copy()

    def set_mass_factors(self, factors) -> None:
        """Scale link i's mass and rotational inertia by ``factors[i]`` (COM unchanged), shape (n,).

        Factors apply to the links of the URDF (not cumulatively); call before :meth:`reset`
        as a plant FMU does with its ``mass_factor`` parameters.
        """
        arr = self._vector("mass factors", factors)
        bad = [(i + 1, float(f)) for i, f in enumerate(arr) if not f > 0.0]
        if bad:
            raise EngineError("mass factors must be > 0: "
                              + ", ".join(f"mass_factor[{i}] = {f!r}" for i, f in bad))
        self._mass_factors = arr
        self._apply_mass_factors(arr)
        self._qdd = None

    def set_gravity(self, gravity) -> None:
        """Gravitational acceleration in the base frame, shape (3,), m/s² (the plant's ``gravity``)."""
        self.gravity = check_gravity(gravity)
        self._apply_gravity(self.gravity)
        self._qdd = None

    def set_friction(self, viscous, coulomb) -> None:
        """Joint friction, shapes (n,): torque −b q̇ − F_c tanh(q̇ / v_c) added at each joint
        (b = ``viscous`` in N·m·s/rad, F_c = ``coulomb`` in N·m, both >= 0; v_c =
        :data:`robopid.dynamics.integrators.COULOMB_VELOCITY`) -- our plant's
        ``viscous_friction`` / ``coulomb_friction``. Default: none."""
        b = self._vector("viscous_friction", viscous)
        fc = self._vector("coulomb_friction", coulomb)
        bad = [f"{name}[{i + 1}] = {float(v)!r}" for name, arr in (("viscous_friction", b), ("coulomb_friction", fc))
               for i, v in enumerate(arr) if not v >= 0.0]
        if bad:
            raise EngineError("friction coefficients must be >= 0: " + ", ".join(bad))
        self._apply_friction(b, fc)
        self._viscous, self._coulomb = b, fc
        self._has_friction = bool(b.any() or fc.any())
        self._qdd = None

    @property
    def friction(self) -> tuple:
        """(viscous, coulomb) coefficients, shapes (n,)."""
        return self._viscous.copy(), self._coulomb.copy()

    def friction_torque(self, qd) -> np.ndarray:
        """−b q̇ − F_c tanh(q̇ / v_c) at ``qd`` (n,), N·m (N)."""
        from ..dynamics.integrators import COULOMB_VELOCITY

        return -self._viscous * qd - self._coulomb * np.tanh(qd / COULOMB_VELOCITY)

    def reset(self, q0, qd0) -> None:
        """Set the state to (q0, qd0), shapes (n,); the held torque becomes zero."""
        self._q = self._vector("q0", q0)
        self._qd = self._vector("qd0", qd0)
        self._tau = np.zeros(self.n)
        self._time = 0.0
        self._qdd = None
        self._set_physical_state()

    def step(self, tau_total, duration_s) -> None:
        """Advance by ``duration_s`` seconds with ``tau_total`` (n,) held (N·m, or N)."""
        tau = self._vector("tau_total", tau_total)
        duration = check_duration(duration_s)
        q, qd = self._advance(tau, duration)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise EngineError(f"{self.engine_name}: the state became non-finite at t = "
                              f"{self._time + duration:.16g} s (q = {q}, qd = {qd})")
        self._q, self._qd, self._tau = q, qd, tau
        self._time += duration
        self._qdd = None

    @property
    def q(self) -> np.ndarray:
        """Joint positions, rad (m), shape (n,)."""
        return self._q.copy()

    @property
    def qd(self) -> np.ndarray:
        """Joint velocities, rad/s (m/s), shape (n,)."""
        return self._qd.copy()

    @property
    def qdd(self) -> np.ndarray:
        """Joint accelerations at the current state with the last torque, shape (n,)."""
        if self._qdd is None:
            self._qdd = self._acceleration(self._q, self._qd, self._tau)
        return self._qdd.copy()

    @property
    def time(self) -> float:
        """Time integrated since :meth:`reset`, s."""
        return self._time

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """The engine's q̈ at any state (n,) with torque tau (n,) (no state change)."""
        return self._acceleration(self._vector("q", q), self._vector("qd", qd), self._vector("tau", tau))

    def end_effector(self) -> np.ndarray:
        """Tool point in the base frame at the current q, shape (3,), m."""
        return self._tool_point(self._q)

    def get_state(self) -> dict:
        """The state as plain lists/floats (JSON-serialisable); :meth:`set_state` restores it."""
        state = {
            "format": STATE_FORMAT,
            "engine": self.engine_name,
            "joint_names": list(self.joint_names),
            "q": self._q.tolist(),
            "qd": self._qd.tolist(),
            "tau": self._tau.tolist(),
            "mass_factors": self._mass_factors.tolist(),
            "time": float(self._time),
        }
        state.update(self._extra_state())
        return state

    def set_state(self, state: dict) -> None:
        """Restore a dict from :meth:`get_state` of an engine of the same kind and robot."""
        if not isinstance(state, dict):
            raise EngineStateError(f"state: expected a dict from get_state(), got {type(state).__name__}")
        for key, expected in (("format", STATE_FORMAT), ("engine", self.engine_name),
                              ("joint_names", list(self.joint_names))):
            if state.get(key) != expected:
                raise EngineStateError(f"state[{key!r}] = {state.get(key)!r}; expected {expected!r}")
        try:
            q, qd, tau = (self._vector(k, state[k]) for k in ("q", "qd", "tau"))
            factors = state["mass_factors"]
            time = float(state["time"])
        except KeyError as exc:
            raise EngineStateError(f"state lacks the entry {exc.args[0]!r}") from exc
        if not np.array_equal(np.asarray(factors, dtype=float), self._mass_factors):
            self.set_mass_factors(factors)
        self._q, self._qd, self._tau, self._time = q, qd, tau, time
        self._qdd = None
        self._restore_extra_state(state)
        self._set_physical_state()

    # -- hooks -----------------------------------------------------------------------------
    def _apply_mass_factors(self, factors: np.ndarray) -> None:
        raise NotImplementedError

    def _apply_gravity(self, gravity: np.ndarray) -> None:
        raise NotImplementedError

    def _apply_friction(self, viscous: np.ndarray, coulomb: np.ndarray) -> None:
        """Take new friction coefficients (raise EngineError if the engine cannot model them).
        Engines that add :meth:`friction_torque` in ``_acceleration`` need nothing here."""

    def _set_physical_state(self) -> None:
        """Push self._q, self._qd, self._tau into the engine's own data (if it keeps any)."""

    def _advance(self, tau: np.ndarray, duration: float):
        raise NotImplementedError

    def _acceleration(self, q, qd, tau) -> np.ndarray:
        raise NotImplementedError

    def _tool_point(self, q) -> np.ndarray:
        raise NotImplementedError

    def _extra_state(self) -> dict:
        return {}

    def _restore_extra_state(self, state: dict) -> None:
        pass
