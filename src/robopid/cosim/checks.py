"""What may be set on an FMU variable before initialization: the one check that the master
(:func:`robopid.cosim.master.simulate`) and the scenario resolver (`robopid.scenario.resolve`,
which names the TOML key) both use (docs/architecture.md, "How a run goes").

Each function returns a problem as a message without a subject (the caller says which
component, variable or key), or None when all is well.
"""

from __future__ import annotations

import math
import numbers

from robopid.cosim.fmu import Variable

#: what FMI 2.0 lets one set between fmi2Instantiate and fmi2ExitInitializationMode (section 4.2.4):
#: inputs, parameters, and variables with initial exact or approx; never a constant
_SETTABLE_CAUSALITIES = ("input", "parameter")
_SETTABLE_INITIAL = ("exact", "approx")


def _type_name(value) -> str:
    if isinstance(value, (bool,)) or type(value).__name__ == "bool_":
        return "boolean"
    if isinstance(value, numbers.Integral):
        return "integer"
    if isinstance(value, numbers.Real):
        return "float"
    if isinstance(value, str):
        return "string"
    return type(value).__name__


def _is_bool(value) -> bool:
    return isinstance(value, bool) or type(value).__name__ == "bool_"


def settable_problem(var: Variable) -> str | None:
    """Why no value may be set on ``var`` before initialization, or None when one may."""
    if var.variability != "constant" and (var.causality in _SETTABLE_CAUSALITIES or var.initial in _SETTABLE_INITIAL):
        return None
    return (f"cannot be set: causality {var.causality}, variability {var.variability}, initial {var.initial}; "
            "expected an input, a parameter or initial exact/approx, not a constant")


def type_problem(var: Variable, value) -> str | None:
    """Why ``value`` is not a value of ``var``'s type or declared range, or None.

    Real: a number (not a boolean), finite or not, within [min, max] when declared; Integer and
    Enumeration: an integer (not a boolean), Integer within [min, max]; Boolean: a boolean;
    String: a string.
    """
    if var.type == "Real":
        ok = isinstance(value, numbers.Real) and not _is_bool(value)
    elif var.type in ("Integer", "Enumeration"):
        ok = isinstance(value, numbers.Integral) and not _is_bool(value)
    elif var.type == "Boolean":
        ok = _is_bool(value)
    elif var.type == "String":
        ok = isinstance(value, str)
    else:
        ok = True
    if not ok:
        return f"is {var.type}, got {_type_name(value)} {value!r}"
    if var.type in ("Real", "Integer") and not (isinstance(value, float) and math.isnan(value)):
        if var.min is not None and value < var.min:
            return f"{value!r} is below the declared min = {var.min:g}"
        if var.max is not None and value > var.max:
            return f"{value!r} is above the declared max = {var.max:g}"
    return None


def value_problems(var: Variable, value, parameter_only: bool = False) -> list[str]:
    """Every problem of setting ``value`` on ``var`` before initialization (``parameter_only``:
    ``var`` must also have causality parameter); empty when it may be set."""
    if parameter_only and var.causality != "parameter":
        return [f"causality is {var.causality}, expected parameter"]
    return [p for p in (type_problem(var, value), settable_problem(var)) if p is not None]


#: Variable types the master transfers over connections and stimuli (gain/offset: Real only).
SUPPORTED_TYPES = ("Real", "Integer", "Enumeration", "Boolean")


def connection_problems(source_name: str, source: Variable, destination_name: str, destination: Variable,
                        gain: float | None = None, offset: float = 0.0) -> list[str]:
    """Every problem of ``destination = gain * source + offset`` between two variables whose
    causalities were checked (output, input): type mismatch, unsupported type (String),
    gain/offset on a non-Real connection, declared units that differ without a gain."""
    problems = []
    if source.type != destination.type:
        problems.append(f"type mismatch: {source_name} is {source.type}, {destination_name} is {destination.type}")
    elif source.type not in SUPPORTED_TYPES:
        problems.append(f"type {source.type} is not supported on connections (only {', '.join(SUPPORTED_TYPES)})")
    elif source.type != "Real" and (gain is not None or offset != 0):
        problems.append(f"gain/offset given on a {source.type} connection (linear transformations are for Real only)")
    if gain is None and source.unit and destination.unit and source.unit != destination.unit:
        problems.append(f"unit mismatch: {source_name} is in '{source.unit}', {destination_name} in "
                        f"'{destination.unit}' (give a gain that converts, e.g. gain = 1.0 if the units are "
                        "really the same)")
    return problems


__all__ = ["settable_problem", "type_problem", "value_problems", "connection_problems", "SUPPORTED_TYPES"]
