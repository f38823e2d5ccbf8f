"""Experiment grid checks (no FMUs needed)."""

from __future__ import annotations

import numpy as np
import pytest

from robopid.cosim import Experiment, ExperimentError


def test_grid_is_t0_plus_k_h():
    e = Experiment(start_s=0.5, stop_s=2.5, step_size_s=1e-3)
    assert e.n_steps == 2000
    np.testing.assert_array_equal(e.times(), 0.5 + 1e-3 * np.arange(2001))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"stop_s": 1.0, "step_size_s": 0.3}, "not an integer multiple of step_size_s = 0.3"),
        ({"stop_s": 1.0, "step_size_s": 0.0}, "step_size_s must be > 0, got 0.0"),
        ({"start_s": 2.0, "stop_s": 1.0}, "stop_s = 1.0 must be greater than start_s = 2.0"),
        ({"stop_s": float("inf")}, "stop_s must be a finite number, got inf"),
    ],
)
def test_bad_experiments_are_named(kwargs, message):
    with pytest.raises(ExperimentError, match=message.replace(".", r"\.").replace("(", r"\(")):
        Experiment(**kwargs).n_steps


def test_start_inputs_is_checked_before_anything_runs():
    """Experiment.start_inputs: only "propagated" / "zero", and "zero" only with Jacobi."""
    from robopid.cosim import Experiment, System, simulate
    from robopid.cosim.algorithm import CouplingScheme
    from robopid.cosim.errors import ExperimentError

    system = System([], [], {})
    with pytest.raises(ExperimentError, match="start_inputs = 'zeros'; expected one of 'propagated', 'zero'"):
        simulate(system, Experiment(0.0, 1.0, 0.1, CouplingScheme.JACOBI, start_inputs="zeros"))
    with pytest.raises(ExperimentError, match="needs scheme = JACOBI, got GAUSS_SEIDEL"):
        simulate(system, Experiment(0.0, 1.0, 0.1, CouplingScheme.GAUSS_SEIDEL, start_inputs="zero"))
