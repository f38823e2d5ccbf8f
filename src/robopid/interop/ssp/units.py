"""Units as SSP writes them: base-unit exponents and factors of the unit names our FMUs use."""

from __future__ import annotations

import re

_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED = {"N": {"kg": 1, "m": 1, "s": -2}, "Hz": {"s": -1}, "J": {"kg": 1, "m": 2, "s": -2},
            "W": {"kg": 1, "m": 2, "s": -3}, "g": {"kg": 1}}
_FACTOR = {"g": 1e-3}


def _base_unit(unit: str) -> tuple[dict[str, int], float] | None:
    """SI base exponents and factor of a unit string like ``N.m``, ``rad/s2``, ``1/s`` (None: unknown)."""
    exps: dict[str, int] = {}
    factor = 1.0
    parts = unit.split("/")
    if len(parts) > 2:
        return None
    for sign, part in zip((1, -1), parts):
        for token in part.split("."):
            if token in ("1", ""):
                continue
            m = re.fullmatch(r"([A-Za-z]+)(-?\d+)?", token)
            if m is None:
                return None
            name, power = m.group(1), int(m.group(2) or 1)
            if name in _BASE:
                exps[name] = exps.get(name, 0) + sign * power
            elif name in _DERIVED:
                for b, e in _DERIVED[name].items():
                    exps[b] = exps.get(b, 0) + sign * power * e
                factor *= _FACTOR.get(name, 1.0) ** (sign * power)
            else:
                return None
    return {k: v for k, v in exps.items() if v}, factor
