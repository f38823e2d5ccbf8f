"""Gauss-Seidel ordering from connections and declared feedthrough (no FMUs needed)."""

from __future__ import annotations

import pytest

from robopid.cosim import AlgebraicLoopError, Connection, CouplingScheme, feedthrough_order
from robopid.cosim.errors import CosimConfigError


def c(src, dst):
    return Connection.between(src, dst)


def test_plant_controller_filter_chain():
    # plant (no feedthrough) -> filter (ft) -> controller (ft) -> plant
    names = ["controller", "filter", "plant"]
    read = {"plant": ["q"], "filter": ["qf"], "controller": ["tau"]}
    deps = {"plant": {"q": ()}, "filter": {"qf": ("q",)}, "controller": {"tau": ("q",)}}
    conns = [c("plant.q", "filter.q"), c("filter.qf", "controller.q"), c("controller.tau", "plant.tau")]
    assert feedthrough_order(names, read, deps, conns) == ["filter", "controller"]


def test_feedthrough_into_an_input_without_feedthrough_does_not_order():
    names = ["a", "b"]
    read = {"a": ["y"], "b": ["z"]}
    deps = {"a": {"y": ("u",)}, "b": {"z": ("w",)}}  # b.z does not depend on b.v
    conns = [c("b.z", "a.u"), c("a.y", "b.v")]
    assert feedthrough_order(names, read, deps, conns) == ["b", "a"]


def test_algebraic_loop_names_the_cycle():
    names = ["p", "g1", "g2", "g3"]
    read = {"p": ["x"], "g1": ["y"], "g2": ["y"], "g3": ["y"]}
    deps = {"p": {"x": ()}, "g1": {"y": ("u",)}, "g2": {"y": ("u",)}, "g3": {"y": ("u",)}}
    conns = [c("p.x", "g1.u"), c("g1.y", "g2.u"), c("g2.y", "g3.u"), c("g3.y", "g2.u2")]
    assert feedthrough_order(names, read, deps, conns) == ["g1", "g2", "g3"]  # g2.u2 does not feed through
    deps["g2"] = {"y": ("u", "u2")}
    with pytest.raises(AlgebraicLoopError) as info:
        feedthrough_order(names, read, deps, conns)
    assert info.value.cycle == ["g2.y", "g3.u", "g3.y", "g2.u2"]
    assert "g2.y -> g3.u -> g3.y -> g2.u2 -> g2.y" in str(info.value)


def test_component_level_cycle_without_variable_loop_is_refused_clearly():
    names = ["a", "b"]
    read = {"a": ["y1", "y2"], "b": ["z"]}
    deps = {"a": {"y1": ("u1",), "y2": ("u2",)}, "b": {"z": ("w",)}}
    conns = [c("a.y1", "b.w"), c("b.z", "a.u2")]  # a.y1 -> b.w -> b.z -> a.u2 -> a.y2: no loop
    with pytest.raises(CosimConfigError, match="not an algebraic loop at the variable level"):
        feedthrough_order(names, read, deps, conns)


def test_scheme_spelling_is_the_scenario_spelling():
    assert CouplingScheme("gauss-seidel") is CouplingScheme.GAUSS_SEIDEL
    assert CouplingScheme("jacobi") is CouplingScheme.JACOBI


def test_connection_names_split_at_the_first_dot():
    conn = Connection.between("plant.body.q[1]", "ctrl.q[1]", gain=2.0, offset=0.1)
    assert (conn.from_component, conn.from_variable) == ("plant", "body.q[1]")
    assert conn.label(3) == "connection 3 (plant.body.q[1] -> ctrl.q[1])"
    assert conn.factor == 2.0 and Connection.between("a.y", "b.u").factor == 1.0
    with pytest.raises(ValueError, match="expected 'component.variable', got 'nodot'"):
        Connection.between("nodot", "b.u")
