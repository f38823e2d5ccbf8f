"""Our own plant behind the engine contract: Rodrigues dynamics and :mod:`robopid.dynamics.integrators`.

The same computation as the plant FMU (``integrate_fixed_step`` / ``integrate_adaptive``), so
scripts and tests can drive all three engines through one interface.
"""

from __future__ import annotations

import numpy as np

from .base import EngineBase, EngineError, check_gravity, check_positive

__all__ = ["RodriguesEngine"]

INTEGRATORS = ("rk4", "adaptive")


class RodriguesEngine(EngineBase):
    """Plant engine on robopid's Rodrigues dynamics (the reference the other engines match).

    Parameters
    ----------
    urdf_path : str or os.PathLike
        URDF file.
    tip : str, optional
        Tip link of the chain; off-chain joints are locked.
    gravity : array_like, shape (3,)
        Gravitational acceleration in the base frame, m/s².
    integrator : {"rk4", "adaptive"}
        ``integrate_fixed_step`` (RK4, substeps ≤ ``max_substep_s``) or ``integrate_adaptive``
        (DOP853, rtol = atol = ``tolerance``), as the plant FMU's ``integrator`` = 1 or 2.
    max_substep_s, tolerance : float
        As for the plant FMU.
    chain : ChainModel, optional
        The chain as our loader built it (e.g. from a plant FMU's ``robot.json``); given, the
        URDF is not parsed by yourdfpy and ``tip`` is ignored (joint names, locked joints and
        the tool link are taken from it).
    """

    engine_name = "rodrigues"

    def __init__(self, urdf_path, tip=None, gravity=(0.0, 0.0, -9.81), integrator="rk4",
                 max_substep_s=1e-3, tolerance=1e-10, chain=None):
        from ..dynamics.rodrigues import Robot

        super().__init__(urdf_path, tip, chain)
        if integrator not in INTEGRATORS:
            raise EngineError(f"integrator = {integrator!r}; expected one of {', '.join(INTEGRATORS)}")
        self.integrator = integrator
        self.max_substep_s = check_positive("max_substep_s", max_substep_s)
        self.tolerance = check_positive("tolerance", tolerance)
        self.gravity = check_gravity(gravity)
        self._nominal = Robot(self.chain)
        self.robot = self._nominal.with_gravity(self.gravity)

    def _rebuild(self):
        self.robot = self._nominal.with_mass_factors(self._mass_factors).with_gravity(self.gravity)

    def _apply_mass_factors(self, factors):
        self._rebuild()

    def _apply_gravity(self, gravity):
        self._rebuild()

    def _advance(self, tau, duration):
        from ..dynamics import integrators

        if self.integrator == "rk4":
            q, qd, _ = integrators.integrate_fixed_step(self.robot, self._q, self._qd, tau, duration,
                                                        self.max_substep_s, viscous=self._viscous,
                                                        coulomb=self._coulomb)
        else:
            q, qd, _ = integrators.integrate_adaptive(self.robot, self._q, self._qd, tau, duration,
                                                      rtol=self.tolerance, atol=self.tolerance,
                                                      viscous=self._viscous, coulomb=self._coulomb)
        return np.array(q), np.array(qd)

    def _acceleration(self, q, qd, tau):
        return self.robot.forward_dynamics(q, qd, tau + self.friction_torque(qd))

    def _tool_point(self, q):
        return self.robot.end_effector(q)

    def inertia(self, q) -> np.ndarray:
        """A(q), our joint order, shape (n, n)."""
        return self.robot.inertia(self._vector("q", q))
