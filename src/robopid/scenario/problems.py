"""Problems of a scenario file: :class:`Problem`, :class:`ScenarioError` (all problems at once)
and the checker that collects them while a file is parsed and resolved."""

from __future__ import annotations

import difflib
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from robopid.errors import RobopidError

from .model import Value


@dataclass(frozen=True)
class Problem:
    """One problem of a scenario file: ``file``, dotted ``key`` path and a message."""

    file: str
    key: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.key}: {self.message}" if self.key else f"{self.file}: {self.message}"


class ScenarioError(RobopidError, ValueError):
    """A scenario file with one or more problems; ``problems`` lists them all (`Problem`)."""

    def __init__(self, problems: Sequence[Problem]):
        self.problems = list(problems)
        body = "\n  ".join(str(p) for p in self.problems)
        super().__init__(f"{len(self.problems)} problem(s) in scenario:\n  {body}")



_VARNAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*(\[[1-9][0-9]*\])?$")
_INDEXED = re.compile(r"^(?P<base>.+)\[(?P<index>[1-9][0-9]*)\]$")


def _type_name(v) -> str:
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, int):
        return "integer"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        return "array"
    if isinstance(v, dict):
        return "table"
    return type(v).__name__


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _suggest(word: str, candidates) -> str:
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""


class _Checker:
    """Collects problems of one file."""

    def __init__(self, file: str):
        self.file = file
        self.problems: list[Problem] = []

    def add(self, key: str, message: str) -> None:
        p = Problem(self.file, key, message)
        if p not in self.problems:  # an array value expands to several names with the same problem
            self.problems.append(p)

    def unknown_keys(self, table: Mapping, allowed, path: str, what: str = "key") -> None:
        for k in table:
            if k not in allowed:
                self.add(f"{path}.{k}" if path else k, f"unknown {what}{_suggest(k, allowed)}")

    def get(self, table: Mapping, key: str, path: str, kind: str, required: bool = False, default=None):
        """Value of ``table[key]`` checked against ``kind``; default (or None after a problem)."""
        full = f"{path}.{key}" if path else key
        if key not in table:
            if required:
                self.add(full, f"missing required {kind} value")
            return default
        v = table[key]
        ok = {
            "string": isinstance(v, str),
            "boolean": isinstance(v, bool),
            "integer": _is_int(v),
            "number": _is_number(v),
            "table": isinstance(v, dict),
            "array": isinstance(v, list),
        }[kind]
        if not ok:
            self.add(full, f"expected a {kind}, got {_type_name(v)} {v!r}")
            return default
        return float(v) if kind == "number" else v

    def name_ref(self, value: str, path: str, components: Mapping | None) -> tuple[str, str] | None:
        """Split ``component.variable`` and check the component exists."""
        if "." not in value:
            self.add(path, f"expected 'component.variable', got {value!r}")
            return None
        comp, var = value.split(".", 1)
        if not _VARNAME.match(var):
            self.add(path, f"invalid variable name {var!r} in {value!r}")
            return None
        if components is not None and comp not in components:
            self.add(path, f"unknown component {comp!r} in {value!r}{_suggest(comp, components)}")
            return None
        return comp, var


def _expand_value(name: str, value, path: str, ck: _Checker) -> dict[str, Value] | None:
    """``name = [a, b]`` -> ``{name[1]: a, name[2]: b}``; scalars unchanged; checks element types."""
    if isinstance(value, list):
        if _INDEXED.match(name):
            ck.add(path, f"array value for the indexed name {name!r}")
            return None
        if not value:
            ck.add(path, "empty array")
            return None
        out = {}
        for k, v in enumerate(value, start=1):
            if not (_is_number(v) or isinstance(v, bool)):
                ck.add(f"{path}[{k}]", f"expected a number or boolean, got {_type_name(v)} {v!r}")
                return None
            out[f"{name}[{k}]"] = v
        return out
    if isinstance(value, (bool, int, float, str)):
        return {name: value}
    ck.add(path, f"expected a number, boolean, string or array, got {_type_name(value)}")
    return None

