"""Exception hierarchy of robopid: every error names the thing at fault."""

from __future__ import annotations


class RobopidError(Exception):
    """Base class of all robopid errors."""


class RobotDescriptionError(RobopidError, ValueError):
    """A robot description (URDF file or ChainModel) that the model cannot represent."""


class DimensionError(RobopidError, ValueError):
    """An array argument of the wrong shape: ``expected (n,), got (m,)``."""


class TuningError(RobopidError, ValueError):
    """Invalid tuning input (λ ≤ 0, infeasible specification, ...)."""


def check_vector(name: str, value, n: int):
    """Return ``value`` as a float64 array of shape (n,) or raise DimensionError naming ``name``."""
    import numpy as np

    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n,):
        raise DimensionError(f"wrong argument size for {name}: expected ({n},), got {arr.shape}")
    return arr
