"""The Python record of an FMU: which interpreter the status shim starts in a host without Python.

pythonfmu's binary runs inside a Python interpreter that must already be in the host process.
A C/C++ host (a co-simulation engine, Simulink, a small C program) has none, so the status
shim (``status_shim.c``) starts one, from a *record*: a small text file of ``key = value``
lines that says where that interpreter lives::

    version = 3.11
    executable = /home/me/venv/bin/python      # sys.executable (a virtualenv's is fine)
    home = /usr                                # sys.base_prefix: the standard library's prefix
    library = /usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0
    path = /usr/lib/python311.zip              # one line per sys.path entry, in order
    path = /usr/lib/python3.11
    ...

Every FMU built here carries the record of the building interpreter as
``resources/robopid_python.cfg`` (:data:`RECORD_NAME`); ``robopid fmu-env`` rewrites it for
another Python, or writes a per-user record or a file for ``$ROBOPID_FMU_PYTHON``. The order
in which the shim looks is in docs/tool-import.md.

This module runs at build time and in ``robopid fmu-env``, never inside an FMU.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import RobopidError

#: The record's file name inside an FMU's ``resources/`` (the shim's PYTHON_RECORD).
RECORD_NAME = "robopid_python.cfg"
#: Environment variable naming a record file that overrides every other (read by the shim).
RECORD_ENV = "ROBOPID_FMU_PYTHON"
#: Oldest and newest Python whose embedding functions the shim uses (3.16 removes them).
PYTHON_RANGE = ((3, 10), (3, 15))

# Run with -I in the interpreter described: its own sys.path, without the caller's PYTHONPATH,
# the user site folder or the current folder, which a host process would not have either.
_PROBE = r"""
import json, os, struct, sys, sysconfig
v = sysconfig.get_config_vars()
names = [n for n in (v.get("INSTSONAME"), v.get("LDLIBRARY")) if n and not n.endswith(".a")]
folders = [v.get("LIBDIR"), os.path.join(sys.base_prefix, "lib"), v.get("LIBPL")]
if v.get("LIBDIR") and v.get("MULTIARCH"):
    folders.append(os.path.join(v["LIBDIR"], v["MULTIARCH"]))
library = None
for folder in folders:
    for name in names:
        if folder and os.path.isfile(os.path.join(folder, name)):
            library = os.path.realpath(os.path.join(folder, name))
            break
    if library:
        break
print(json.dumps({
    "version": "%d.%d" % sys.version_info[:2],
    "full_version": sys.version.split()[0],
    "executable": sys.executable,
    "home": sys.base_prefix,
    "library": library,
    "path": [p for p in sys.path if p],
    "pointer_bits": 8 * struct.calcsize("P"),
    "platform": sys.platform,
    "implementation": sys.implementation.name,
}))
"""


class PythonRecordError(RobopidError, RuntimeError):
    """An interpreter cannot serve the FMUs in hosts without Python (the message says why)."""


@dataclass(frozen=True)
class PythonRecord:
    """Where an interpreter lives: what the status shim needs to start it in a host."""

    version: str  #: "3.11"
    executable: str  #: sys.executable
    home: str  #: sys.base_prefix
    library: str | None  #: the shared libpython, None when the interpreter has none
    path: tuple = field(default_factory=tuple)  #: sys.path entries, in order
    full_version: str = ""

    def text(self, note: str = "") -> str:
        """The record file's content (``note``: an extra comment line)."""
        lines = ["# Python for this FMU in hosts without Python (robopid status shim, docs/tool-import.md)"]
        if note:
            lines.append(f"# {note}")
        lines.append(f"version = {self.version}")
        lines.append(f"executable = {self.executable}")
        lines.append(f"home = {self.home}")
        if self.library:
            lines.append(f"library = {self.library}")
        else:
            lines.append("# no 'library' line: this interpreter has no shared libpython")
        lines += [f"path = {entry}" for entry in self.path]
        return "\n".join(lines) + "\n"


def describe_python(executable: str | os.PathLike | None = None) -> PythonRecord:
    """The record of the interpreter ``executable`` (default: the running one's).

    Runs it once (``-I``). Raises :class:`PythonRecordError` naming the executable when it
    cannot run, is not CPython 3.10-3.15 on 64-bit Linux, or its paths cannot be written in a
    record.
    """
    executable = str(executable or sys.executable)
    try:
        proc = subprocess.run([executable, "-I", "-c", _PROBE], capture_output=True, text=True, timeout=120,
                              stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError) as exc:
        raise PythonRecordError(f"cannot run the Python {executable}: {exc}") from exc
    if proc.returncode != 0:
        raise PythonRecordError(f"{executable} is not a usable Python (exit {proc.returncode}): "
                                f"{(proc.stderr or proc.stdout).strip()[-800:]}")
    try:
        info = json.loads(proc.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError) as exc:
        raise PythonRecordError(f"{executable} did not describe itself: {proc.stdout[-400:]!r}") from exc
    version = tuple(int(x) for x in info["version"].split("."))
    if info["implementation"] != "cpython":
        raise PythonRecordError(f"{executable} is {info['implementation']}, the FMUs need CPython")
    if not PYTHON_RANGE[0] <= version <= PYTHON_RANGE[1]:
        raise PythonRecordError(
            f"{executable} is Python {info['full_version']}; the FMUs run in Python "
            f"{PYTHON_RANGE[0][0]}.{PYTHON_RANGE[0][1]} to {PYTHON_RANGE[1][0]}.{PYTHON_RANGE[1][1]}")
    if info["pointer_bits"] != 64 or not info["platform"].startswith("linux"):
        raise PythonRecordError(f"{executable} is a {info['pointer_bits']}-bit {info['platform']} Python; the "
                                f"status shim serves 64-bit Linux")
    for entry in [info["executable"], info["home"], info["library"] or ""] + info["path"]:
        if "\n" in entry or "\r" in entry or entry != entry.strip():
            raise PythonRecordError(f"{executable}: the path {entry!r} cannot be written in a record "
                                    f"(line break or surrounding blanks)")
    return PythonRecord(version=info["version"], executable=info["executable"], home=info["home"],
                        library=info["library"], path=tuple(info["path"]), full_version=info["full_version"])


def read_record(text: str, source: str = "record") -> PythonRecord:
    """Parse a record's text (the shim's rules: ``key = value``, ``#`` comments, repeated ``path``)."""
    values: dict = {"path": []}
    for number, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        key, sep, value = line.partition("=")
        if not sep:
            raise PythonRecordError(f"{source} line {number}: expected 'key = value', got {line!r}")
        key, value = key.strip(), value.strip()
        if key == "path":
            values["path"].append(value)
        else:
            values[key] = value
    missing = [k for k in ("version", "executable", "home") if k not in values]
    if missing:
        raise PythonRecordError(f"{source}: no {', '.join(missing)} line")
    return PythonRecord(version=values["version"], executable=values["executable"], home=values["home"],
                        library=values.get("library"), path=tuple(values["path"]))


def user_record_path() -> Path:
    """The per-user record: ``$XDG_CONFIG_HOME/robopid/fmu-python.cfg`` (else ``~/.config/...``)."""
    base = os.environ.get("XDG_CONFIG_HOME")
    if not (base and os.path.isabs(base)):
        base = os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "robopid" / "fmu-python.cfg"


_RUNNING = []


def running_python_record() -> PythonRecord:
    """The record of the running interpreter (described once per process)."""
    if not _RUNNING:
        _RUNNING.append(describe_python(sys.executable))
    return _RUNNING[0]
