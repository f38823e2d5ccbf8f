"""Time integration of the equations of motion with the torque held over an interval.

Used by the plant FMU for one communication step. Two methods:

* :func:`integrate_fixed_step` – classical RK4 with equal substeps ≤ ``max_substep_s``
  (compiled: the whole interval is one kernel call);
* :func:`integrate_adaptive` – scipy's DOP853 with relative/absolute tolerances.

Friction (optional, unmodelled effects for robustness studies) adds
−b q̇ − F_c tanh(q̇ / v_c) to the joint torque, with ``COULOMB_VELOCITY`` = v_c the smoothing
velocity of the Coulomb term (rad/s).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import RobopidError
from . import kernels

#: Velocity scale of the smoothed Coulomb friction, rad/s (or m/s).
COULOMB_VELOCITY = 1e-3


class IntegrationError(RobopidError, ArithmeticError):
    """The integration produced non-finite values or did not converge."""


def _friction_arrays(n, viscous, coulomb):
    v = np.zeros(n) if viscous is None else np.ascontiguousarray(viscous, dtype=float)
    c = np.zeros(n) if coulomb is None else np.ascontiguousarray(coulomb, dtype=float)
    return v, c


def integrate_fixed_step(robot, q, qd, tau, duration_s, max_substep_s, viscous=None, coulomb=None):
    """RK4 over ``duration_s`` with ``ceil(duration_s / max_substep_s)`` equal substeps, tau held.

    Parameters:
        robot: :class:`~robopid.dynamics.rodrigues.Robot`.
        q, qd, tau: (n,) state and total joint torque (motor + disturbance), SI units.
        duration_s: interval length, s (> 0).
        max_substep_s: maximum substep, s (> 0).
        viscous, coulomb: optional (n,) friction coefficients (N·m·s/rad, N·m).

    Returns:
        (q, qd, qdd) at the end of the interval, each (n,).
    """
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise IntegrationError(f"duration_s must be finite and > 0, got {duration_s!r}")
    if not (max_substep_s > 0 and math.isfinite(max_substep_s)):
        raise IntegrationError(f"max_substep_s must be finite and > 0, got {max_substep_s!r}")
    steps = max(1, int(math.ceil(duration_s / max_substep_s - 1e-9)))
    v, c = _friction_arrays(robot.n, viscous, coulomb)
    return kernels.rk4_steps(
        robot.packed,
        np.ascontiguousarray(q, dtype=float),
        np.ascontiguousarray(qd, dtype=float),
        np.ascontiguousarray(tau, dtype=float),
        v,
        c,
        COULOMB_VELOCITY,
        duration_s / steps,
        steps,
    )


def integrate_adaptive(robot, q, qd, tau, duration_s, rtol=1e-10, atol=1e-12, viscous=None, coulomb=None,
                       budget_s=None):
    """DOP853 (scipy) over ``duration_s`` with tau held; returns (q, qd, qdd) at the end.

    ``budget_s``: wall-clock limit, s; past it :class:`IntegrationError` (None: no limit).
    """
    import time

    from scipy.integrate import solve_ivp

    n = robot.n
    P = robot.packed
    tau = np.ascontiguousarray(tau, dtype=float)
    v, c = _friction_arrays(n, viscous, coulomb)
    deadline = None if budget_s is None else time.monotonic() + budget_s

    def rhs(_t, x):
        if deadline is not None and time.monotonic() > deadline:
            raise IntegrationError(f"adaptive integration over {duration_s!r} s took more than {budget_s!r} s of "
                                   f"work (stopped at t = {_t!r} s); retry with a smaller step")
        pos = np.ascontiguousarray(x[:n])
        vel = np.ascontiguousarray(x[n:])
        acc = kernels.forward_dynamics(P, pos, vel, tau + kernels.friction_torque(vel, v, c, COULOMB_VELOCITY))
        return np.concatenate((vel, acc))

    x0 = np.concatenate((np.asarray(q, dtype=float), np.asarray(qd, dtype=float)))
    sol = solve_ivp(rhs, (0.0, duration_s), x0, method="DOP853", rtol=rtol, atol=atol)
    if not sol.success:
        raise IntegrationError(f"adaptive integration failed: {sol.message}")
    x = sol.y[:, -1]
    qn, vn = np.ascontiguousarray(x[:n]), np.ascontiguousarray(x[n:])
    acc = kernels.forward_dynamics(P, qn, vn, tau + kernels.friction_torque(vn, v, c, COULOMB_VELOCITY))
    return qn, vn, acc
