"""Robot: the Rodrigues-approach equations of motion of a ChainModel (paper eqs 3–8).

    A(q) q̈ + C(q, q̇) q̇ − Q^g(q) = Q^m

``Robot`` is immutable; it holds the description (``model``) and its packed parameter array
for the compiled kernels in :mod:`robopid.dynamics.kernels`. Arrays are float64; q in rad
(m for prismatic joints), torques in N·m (N for prismatic joints).
"""

from __future__ import annotations

import numpy as np

from ..errors import DimensionError
from . import kernels
from .model import ChainModel


class Robot:
    """Equations of motion of an open chain.

    Parameters:
        model: the chain's description (see :class:`ChainModel`).

    Examples:
        >>> import robopid
        >>> robot = robopid.load_robot("neuroarm3")
        >>> robot.inertia([0.0, 0.785, 0.0]).shape
        (3, 3)
    """

    __slots__ = ("model", "n", "_packed")

    def __init__(self, model: ChainModel):
        if not isinstance(model, ChainModel):
            raise TypeError(f"Robot expects a ChainModel, got {type(model).__name__}")
        self.model = model
        self.n = model.n
        self._packed = kernels.pack_model(model)
        self._packed.setflags(write=False)

    # -- description -------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.model.name

    @property
    def joint_names(self) -> tuple:
        return self.model.joint_names

    @property
    def packed(self) -> np.ndarray:
        """Packed parameter array (n + 1, 20) for the kernels (read-only)."""
        return self._packed

    def __repr__(self) -> str:
        kinds = "".join("P" if t == "prismatic" else "R" for t in self.model.joint_types)
        return f"Robot({self.name!r}, n={self.n}, joints={kinds})"

    def with_mass_factors(self, factors) -> "Robot":
        """A new Robot whose link masses and inertias are scaled per link, factors shape (n,)."""
        return Robot(self.model.with_mass_factors(factors))

    def with_gravity(self, gravity) -> "Robot":
        """A new Robot with another gravity vector, shape (3,), m/s²."""
        from dataclasses import replace

        return Robot(replace(self.model, gravity=np.asarray(gravity, dtype=float)))

    # -- argument checks -------------------------------------------------------------------------
    def _vec(self, name: str, value) -> np.ndarray:
        if (
            type(value) is np.ndarray
            and value.dtype == np.float64
            and value.shape == (self.n,)
            and value.flags.c_contiguous
        ):
            return value
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != (self.n,):
            raise DimensionError(
                f"wrong argument size for {name}: expected ({self.n},), got {arr.shape}"
            )
        if not arr.flags.c_contiguous:
            arr = np.ascontiguousarray(arr)
        return arr

    # -- equations of motion ---------------------------------------------------------------------
    def inertia(self, q) -> np.ndarray:
        """Metric tensor / inertia matrix A(q) = [a_αβ] (eq 4), shape (n, n)."""
        return kernels.inertia(self._packed, self._vec("q", q))

    def inertia_derivative(self, q) -> np.ndarray:
        """Analytic ∂A/∂q: ``dA[γ] = ∂A/∂q^γ``, shape (n, n, n)."""
        return kernels.metric_derivative(self._packed, self._vec("q", q))

    def inertia_rate(self, q, qd) -> np.ndarray:
        """Ȧ = Σ_γ ∂A/∂q^γ q̇^γ, shape (n, n)."""
        qd = self._vec("qd", qd)
        return np.tensordot(qd, self.inertia_derivative(q), axes=1)

    def christoffel(self, q) -> np.ndarray:
        """Christoffel symbols of the first kind (eq 7): ``G[α, β, γ] = Γ_αβ,γ``, shape (n, n, n)."""
        return kernels.christoffel(self._packed, self._vec("q", q))

    def coriolis(self, q, qd) -> np.ndarray:
        """C(q, q̇) with C[γ, β] = Σ_α Γ_αβ,γ q̇^α, shape (n, n); Ȧ − 2C is skew-symmetric."""
        return kernels.coriolis_matrix(self._packed, self._vec("q", q), self._vec("qd", qd))

    def coriolis_force(self, q, qd) -> np.ndarray:
        """C(q, q̇) q̇ = Σ_αβ Γ_αβ,γ q̇^α q̇^β, shape (n,) (fast path, no n³ tensor)."""
        return kernels.coriolis_force(self._packed, self._vec("q", q), self._vec("qd", qd))

    def gravity(self, q) -> np.ndarray:
        """Generalized gravity forces Q^g(q), shape (n,) (sign of eq 8)."""
        return kernels.gravity(self._packed, self._vec("q", q))

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """q̈ = A⁻¹(Q^m + Q^g − C q̇), shape (n,)."""
        return kernels.forward_dynamics(
            self._packed, self._vec("q", q), self._vec("qd", qd), self._vec("tau", tau)
        )

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """Q^m = A q̈ + C q̇ − Q^g, shape (n,)."""
        return kernels.inverse_dynamics(
            self._packed, self._vec("q", q), self._vec("qd", qd), self._vec("qdd", qdd)
        )

    def computed_torque(self, q, qd, u) -> np.ndarray:
        """Eq 10: Q^m = A(q) u + C(q, q̇) q̇ − Q^g(q), shape (n,)."""
        return self.inverse_dynamics(q, qd, u)

    def end_effector(self, q) -> np.ndarray:
        """Position of the tool point (origin of the tip link) in the base frame, shape (3,), m."""
        return kernels.tool_point(self._packed, self._vec("q", q))

    def kinetic_energy(self, q, qd) -> float:
        """½ q̇ᵀ A(q) q̇, J."""
        return float(kernels.energies(self._packed, self._vec("q", q), self._vec("qd", qd))[0])

    def potential_energy(self, q) -> float:
        """−Σ m_i g·C_i(q), J (zero when every centre of mass is at the base origin)."""
        q = self._vec("q", q)
        return float(kernels.energies(self._packed, q, np.zeros(self.n))[1])

    def centres_of_mass(self, q) -> np.ndarray:
        """Centres of mass C_i(q) in the base frame, shape (n, 3), m."""
        return kernels.kinematics(self._packed, self._vec("q", q))[3]

    def joint_points(self, q) -> np.ndarray:
        """Joint points O_1..O_n and the tool point O_{n+1} in the base frame, shape (n + 1, 3), m."""
        return kernels.kinematics(self._packed, self._vec("q", q))[2]
