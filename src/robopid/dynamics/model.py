"""Kinematic/inertial description of an open chain, in the paper's (Rodrigues) convention.

All vectors are expressed in the base (inertial) frame *at the reference configuration*
q = 0, where, as in the paper (Section II), every body frame is parallel to the inertial
frame. Units: SI (m, kg, kg·m²); q in rad for revolute and m for prismatic joints.

Points (paper's notation, Fig. 1):

* ``O_i``  – a point on the axis of joint i (the URDF joint origin);
* ``C_i``  – the centre of mass of body (V_i);
* ``O_{n+1}`` – the tool point (origin of the chain's tip link), used for the end effector.

Vectors stored per body i (rows of arrays of shape (n, 3)):

* ``axis[i]``             – unit vector e_i of joint i;
* ``joint_to_next[i]``    – ρ_ii = O_i O_{i+1} (joint to next joint, or to the tool point);
* ``joint_to_com[i]``     – O_i C_i (joint to the body's centre of mass).

The paper's ρ_i (eq 5) is the vector O_{i+1} C_i = joint_to_com − joint_to_next
(:attr:`ChainModel.next_joint_to_com`); the printed paper gives both ρ vectors one symbol.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import RobotDescriptionError

REVOLUTE = "revolute"
PRISMATIC = "prismatic"

#: Relative tolerance for the inertia checks (positive definiteness, triangle inequality).
INERTIA_RTOL = 1e-9


def check_inertia(where: str, mass: float, inertia: np.ndarray) -> None:
    """Raise RobotDescriptionError naming ``where`` unless (mass, inertia about COM) is physical.

    Physical consistency, not strict definiteness: a massless body must have a zero tensor; a
    body with mass needs a symmetric, positive *semi*-definite tensor whose principal moments
    satisfy the triangle inequality (I1 + I2 ≥ I3 for every permutation), both with the relative
    tolerance INERTIA_RTOL. That admits point masses (a zero tensor), thin rods (one zero moment)
    and flat plates (I1 + I2 = I3). Whether the *chain* has an invertible A(q) is checked
    separately (robopid.robots.load_robot).
    """
    inertia = np.asarray(inertia, dtype=float)
    if not np.isfinite(mass) or mass < 0:
        raise RobotDescriptionError(f"{where}: mass must be finite and ≥ 0, got {mass!r}")
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
        raise RobotDescriptionError(f"{where}: inertia tensor must be a finite 3×3 matrix")
    scale = max(float(np.max(np.abs(inertia))), 1e-300)
    if np.max(np.abs(inertia - inertia.T)) > INERTIA_RTOL * scale:
        raise RobotDescriptionError(f"{where}: inertia tensor is not symmetric")
    if mass == 0.0:
        if np.max(np.abs(inertia)) > 0.0:
            raise RobotDescriptionError(f"{where}: massless body has a non-zero inertia tensor")
        return
    moments = np.linalg.eigvalsh(inertia)
    if moments[0] < -INERTIA_RTOL * scale:
        raise RobotDescriptionError(
            f"{where}: inertia tensor has a negative principal moment "
            f"(principal moments {', '.join(f'{m:.6g}' for m in moments)} kg·m²; a physical body has "
            f"moments >= 0)"
        )
    i1, i2, i3 = np.maximum(moments, 0.0)
    if i1 + i2 < i3 * (1.0 - 1e-6) - INERTIA_RTOL * scale:
        raise RobotDescriptionError(
            f"{where}: inertia tensor violates the triangle inequality "
            f"(I1 + I2 = {i1 + i2:.6g} < I3 = {i3:.6g} kg·m²; every physical body has I1 + I2 >= I3)"
        )


@dataclass(frozen=True, eq=False)
class ChainModel:
    """Immutable description of an n-body open chain (see module docstring for conventions).

    Attributes (n = number of moving joints):
        name: robot name.
        joint_names, link_names: tuples of length n (link_names[i] is the body moved by joint i).
        joint_types: tuple of "revolute" / "prismatic" (the paper's ξ̄ = 1 / ξ = 1).
        axis: (n, 3) unit joint axes e_i.
        first_joint_origin: (3,) position of O_1 in the base frame, m.
        joint_to_next: (n, 3) ρ_ii = O_i O_{i+1}, m.
        joint_to_com: (n, 3) O_i C_i, m.
        mass: (n,) kg (fixed child links already merged).
        inertia_com: (n, 3, 3) inertia about C_i, base-frame axes at q = 0, kg·m².
        gravity: (3,) gravitational acceleration, m/s² (default 9.81 along −z).
        tool_name: name of the tip link whose origin is O_{n+1}.
        lower, upper: (n,) joint limits (−inf/inf when absent), rad or m.
        effort, velocity: (n,) effort (N·m or N) and velocity limits (inf when absent).
        locked_joints: names of joints off the chosen chain, locked at zero.
        base_name: the root link the chain starts from.
        tip_choice: how the loader chose ``tool_name`` (e.g. "given as the tip").
    """

    name: str
    joint_names: tuple
    link_names: tuple
    joint_types: tuple
    axis: np.ndarray
    first_joint_origin: np.ndarray
    joint_to_next: np.ndarray
    joint_to_com: np.ndarray
    mass: np.ndarray
    inertia_com: np.ndarray
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    tool_name: str = ""
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    effort: np.ndarray | None = None
    velocity: np.ndarray | None = None
    locked_joints: tuple = ()
    base_name: str = ""
    tip_choice: str = ""

    def __post_init__(self):
        n = len(self.joint_names)
        if n == 0:
            raise RobotDescriptionError(f"robot {self.name!r}: the chain has no moving joint")

        def arr(attr, shape, default=None):
            value = getattr(self, attr)
            if value is None:
                value = np.full(shape, default, dtype=float)
            value = np.array(value, dtype=np.float64)
            if value.shape != shape:
                raise RobotDescriptionError(
                    f"robot {self.name!r}: {attr} must have shape {shape}, got {value.shape}"
                )
            if default is None and not np.all(np.isfinite(value)):
                raise RobotDescriptionError(f"robot {self.name!r}: {attr} has non-finite entries")
            value.setflags(write=False)
            object.__setattr__(self, attr, value)

        for attr in ("joint_names", "link_names", "joint_types", "locked_joints"):
            object.__setattr__(self, attr, tuple(getattr(self, attr)))
        for attr in ("link_names", "joint_types"):
            if len(getattr(self, attr)) != n:
                raise RobotDescriptionError(
                    f"robot {self.name!r}: {attr} has {len(getattr(self, attr))} entries, expected {n}"
                )
        for j, kind in zip(self.joint_names, self.joint_types):
            if kind not in (REVOLUTE, PRISMATIC):
                raise RobotDescriptionError(
                    f"robot {self.name!r}: joint {j!r} has type {kind!r}; expected 'revolute' or 'prismatic'"
                )
        arr("axis", (n, 3))
        arr("first_joint_origin", (3,))
        arr("joint_to_next", (n, 3))
        arr("joint_to_com", (n, 3))
        arr("mass", (n,))
        arr("inertia_com", (n, 3, 3))
        arr("gravity", (3,))
        arr("lower", (n,), -np.inf)
        arr("upper", (n,), np.inf)
        arr("effort", (n,), np.inf)
        arr("velocity", (n,), np.inf)
        norms = np.linalg.norm(self.axis, axis=1)
        for j, norm in zip(self.joint_names, norms):
            if abs(norm - 1.0) > 1e-9:
                raise RobotDescriptionError(
                    f"robot {self.name!r}: axis of joint {j!r} is not a unit vector (norm {norm:.6g})"
                )
        for link, m, inertia in zip(self.link_names, self.mass, self.inertia_com):
            check_inertia(f"robot {self.name!r}, link {link!r}", float(m), inertia)

    @property
    def n(self) -> int:
        """Number of moving joints."""
        return len(self.joint_names)

    @property
    def prismatic(self) -> np.ndarray:
        """The paper's ξ_i: 1.0 for prismatic joints, 0.0 for revolute, shape (n,)."""
        return np.array([1.0 if t == PRISMATIC else 0.0 for t in self.joint_types])

    @property
    def next_joint_to_com(self) -> np.ndarray:
        """The paper's ρ_i = O_{i+1} C_i, shape (n, 3), m."""
        return self.joint_to_com - self.joint_to_next

    def with_mass_factors(self, factors) -> "ChainModel":
        """A copy whose link masses and inertias are scaled per link (uniform density change).

        Parameters:
            factors: (n,) positive finite factors; mass_i ← f_i·mass_i, J_Ci ← f_i·J_Ci
                (the centre of mass stays where it is).
        """
        factors = np.asarray(factors, dtype=float)
        if factors.shape != (self.n,):
            raise RobotDescriptionError(
                f"mass factors: expected {self.n} values (one per link), got shape {factors.shape}"
            )
        bad = [(i + 1, float(f)) for i, f in enumerate(factors) if not (np.isfinite(f) and f > 0)]
        if bad:
            raise RobotDescriptionError(
                "mass factors must be finite and > 0: "
                + ", ".join(f"mass_factor[{i}] = {f!r}" for i, f in bad)
            )
        return replace(
            self,
            mass=self.mass * factors,
            inertia_com=self.inertia_com * factors[:, None, None],
        )
