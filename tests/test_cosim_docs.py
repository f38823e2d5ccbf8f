"""Meta-tests: every argument of the master's public functions is documented (python-control style)."""

from __future__ import annotations

import inspect

import pytest

import robopid.cosim as cosim
import robopid.results as results

PUBLIC = [
    cosim.simulate,
    cosim.load_fmu,
    cosim.check_connections,
    cosim.feedthrough_order,
    results.write_results_csv,
    results.read_results_csv,
    cosim.Component,
    cosim.Connection,
    cosim.System,
    cosim.Results,
    cosim.Recorder,
    cosim.FixedStepAlgorithm,
]


@pytest.mark.parametrize("obj", PUBLIC, ids=lambda o: o.__name__)
def test_every_argument_is_documented(obj):
    doc = inspect.getdoc(obj) or ""
    target = obj.__init__ if inspect.isclass(obj) and "Parameters" not in doc else obj
    params = [p for p in inspect.signature(target).parameters if p not in ("self", "cls")]
    missing = [p for p in params if p not in doc]
    assert not missing, f"{obj.__name__}: undocumented arguments {missing}"


def test_dataclasses_reject_unknown_keywords():
    with pytest.raises(TypeError):
        cosim.Component("a", "a.fmu", step_multiplier=2)
    with pytest.raises(TypeError):
        cosim.Experiment(stop=1.0)
