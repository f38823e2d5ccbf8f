"""Connections between FMU variables and the checks made before any run.

A :class:`Connection` copies an output of one component to an input of another at every
communication point, optionally through a linear transformation ``u = gain * y + offset``
(libcosim's ``linear_transformation``), e.g. to change units or sign conventions.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Iterable, Mapping

from robopid.cosim.checks import SUPPORTED_TYPES, connection_problems
from robopid.cosim.fmu import FmuDescription


def split_name(qualified: str) -> tuple[str, str]:
    """Split ``"component.variable"`` at the first dot; variable names may contain dots."""
    component, dot, variable = qualified.partition(".")
    if not dot or not component or not variable:
        raise ValueError(f"expected 'component.variable', got {qualified!r}")
    return component, variable


@dataclass(frozen=True)
class Connection:
    """``to_component.to_variable = gain * from_component.from_variable + offset``.

    Parameters
    ----------
    from_component, from_variable : str
        Source: an output of that component.
    to_component, to_variable : str
        Destination: an input of that component.
    gain : float or None
        Factor of the linear transformation; None means 1 and also asserts that the two
        declared units are equal (a given gain, even 1.0, accepts differing units).
    offset : float
        Offset of the linear transformation, in the destination's unit.
    """

    from_component: str
    from_variable: str
    to_component: str
    to_variable: str
    gain: float | None = None
    offset: float = 0.0

    @classmethod
    def between(cls, source: str, destination: str, gain: float | None = None, offset: float = 0.0):
        """``Connection.between("plant.q[1]", "controller.q[1]")``: names split at the first dot."""
        fc, fv = split_name(source)
        tc, tv = split_name(destination)
        return cls(fc, fv, tc, tv, gain, offset)

    @property
    def source(self) -> str:
        return f"{self.from_component}.{self.from_variable}"

    @property
    def destination(self) -> str:
        return f"{self.to_component}.{self.to_variable}"

    @property
    def factor(self) -> float:
        """The gain actually applied (1.0 when none was given)."""
        return 1.0 if self.gain is None else float(self.gain)

    def label(self, index: int) -> str:
        """How problems name this entry: ``connection 2 (plant.q[1] -> controller.q[1])``."""
        return f"connection {index} ({self.source} -> {self.destination})"


def _unknown_variable(description: FmuDescription, component: str, variable: str) -> str:
    close = difflib.get_close_matches(variable, list(description.variables), n=3)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    return f"component '{component}' ({description.path.name}) has no variable '{variable}'{hint}"


def check_connections(
    connections: Iterable[Connection],
    components: Mapping[str, FmuDescription],
) -> list[str]:
    """All problems of ``connections`` against the components' model descriptions.

    Checks: unknown component or variable, source not an output, destination not an input,
    type mismatch, unsupported type (String), gain/offset on a non-Real connection, declared
    units that differ without a gain, an input driven by two connections.

    Returns
    -------
    list of str
        One line per problem, each naming the connection entry; empty when all is well.
    """
    problems: list[str] = []
    driven: dict[str, int] = {}
    for index, conn in enumerate(connections):
        label = conn.label(index)
        ends = []
        for role, comp, var, wanted in (
            ("source", conn.from_component, conn.from_variable, "output"),
            ("destination", conn.to_component, conn.to_variable, "input"),
        ):
            description = components.get(comp)
            if description is None:
                known = ", ".join(sorted(components)) or "none"
                problems.append(f"{label}: unknown component '{comp}' (components: {known})")
                ends.append(None)
                continue
            variable = description.variables.get(var)
            if variable is None:
                problems.append(f"{label}: {_unknown_variable(description, comp, var)}")
                ends.append(None)
                continue
            if variable.causality != wanted:
                problems.append(
                    f"{label}: {role} {comp}.{var} has causality '{variable.causality}', expected '{wanted}'"
                )
            ends.append(variable)
        source, destination = ends
        if conn.gain is not None and not isinstance(conn.gain, (int, float)):
            problems.append(f"{label}: gain must be a number, got {conn.gain!r}")
        if not isinstance(conn.offset, (int, float)):
            problems.append(f"{label}: offset must be a number, got {conn.offset!r}")
        if source is not None and destination is not None:
            problems += [f"{label}: {p}" for p in connection_problems(conn.source, source, conn.destination,
                                                                       destination, conn.gain, conn.offset)]
        previous = driven.get(conn.destination)
        if previous is not None:
            problems.append(f"{label}: input {conn.destination} is already driven by connection {previous}")
        else:
            driven[conn.destination] = index
    return problems


__all__ = ["Connection", "check_connections", "split_name", "SUPPORTED_TYPES"]
