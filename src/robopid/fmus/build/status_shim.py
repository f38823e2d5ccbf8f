"""The status shim, build side: the FMI binary that lets a robopid FMU return ``fmi2Error`` (Linux).

pythonfmu 0.7's binary can return only fmi2OK, fmi2Discard or fmi2Fatal. ``status_shim.c``
(next to this file) wraps it: the FMU's ``binaries/linux64/<modelIdentifier>.so`` becomes the
shim, pythonfmu's binary moves to ``binaries/linux64/pythonfmu-export.so``, and each call
returns the worse of the wrapped binary's status and the most severe status the slave logged
during the call. The slaves use that channel only when the shim is loaded
(:func:`robopid.fmus.runtime.status_shim.shim_loaded`, the runtime side); otherwise they keep
pythonfmu's own statuses (docs/reliability.md).

The shim is compiled at FMU build time with the machine's C compiler (``$CC``, ``cc``,
``gcc`` or ``clang``; or ``python -m ziglang cc`` if the ``ziglang`` package is installed) and
cached per user, keyed by source and compiler.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ...errors import RobopidError
from ..runtime.status_shim import ABI, PLATFORM, platform_ok  # noqa: F401  (ABI: the shim's contract)

#: The C source of the shim.
SOURCE = Path(__file__).with_name("status_shim.c")
#: Name of pythonfmu's binary inside the FMU once the shim takes its place.
WRAPPED_BINARY = "pythonfmu-export.so"
#: Build modes of :func:`shim_for_build`.
MODES = ("auto", "on", "off")
#: Compiler flags (a plain C99 shared library, only the fmi2 functions exported).
CFLAGS = ("-shared", "-fPIC", "-O2", "-s", "-std=c11", "-Wall", "-Wextra", "-fvisibility=hidden")
LIBS = ("-ldl", "-pthread")


class StatusShimError(RobopidError, RuntimeError):
    """The status shim could not be built (no C compiler, or the compiler failed)."""


def find_compiler() -> list | None:
    """The C compiler command to use (a list), or None: ``$CC``, cc, gcc, clang, ziglang."""
    env = os.environ.get("CC")
    if env:
        return shlex.split(env)
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    try:
        import ziglang  # noqa: F401  (pip install ziglang: a C compiler from the package index)
    except ImportError:
        return None
    return [sys.executable, "-m", "ziglang", "cc"]


def _compiler_identity(compiler: list) -> str:
    try:
        out = subprocess.run(compiler + ["--version"], capture_output=True, text=True, timeout=60)
        return (out.stdout or out.stderr).strip().splitlines()[0] if (out.stdout or out.stderr) else "?"
    except (OSError, subprocess.SubprocessError) as exc:
        raise StatusShimError(f"C compiler {' '.join(compiler)!r} cannot run: {exc}") from exc


def _cache_root() -> Path | None:
    root = os.environ.get("ROBOPID_FMU_CACHE")
    if root == "off":
        return None
    if root:
        return Path(root) / "status-shim"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "robopid" / "status-shim"


def compile_shim(compiler: list | None = None) -> bytes:
    """The compiled shim (bytes of a Linux x86-64/arm64 shared library), cached per user.

    Raises :class:`StatusShimError` naming the compiler and its message if it cannot be built.
    """
    if not platform_ok():
        raise StatusShimError(f"the status shim is built for 64-bit Linux only, this is {sys.platform}")
    compiler = compiler or find_compiler()
    if compiler is None:
        raise StatusShimError("no C compiler found (set CC, install gcc/clang, or 'pip install ziglang')")
    source = SOURCE.read_bytes()
    key = hashlib.sha256(source + _compiler_identity(compiler).encode() + " ".join(CFLAGS).encode()).hexdigest()[:16]
    root = _cache_root()
    cached = root / key / "status_shim.so" if root else None
    if cached is not None and cached.is_file():
        return cached.read_bytes()
    with tempfile.TemporaryDirectory(prefix="robopid_shim_") as tmp:
        out = Path(tmp) / "status_shim.so"
        command = compiler + list(CFLAGS) + [str(SOURCE), "-o", str(out)] + list(LIBS)
        try:
            proc = subprocess.run(command, capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.SubprocessError) as exc:
            raise StatusShimError(f"compiling {SOURCE.name} failed: {exc}") from exc
        if proc.returncode != 0 or not out.is_file():
            raise StatusShimError(f"compiling {SOURCE.name} with {' '.join(compiler)} failed "
                                  f"(exit {proc.returncode}): {(proc.stderr or proc.stdout).strip()[-2000:]}")
        data = out.read_bytes()
    if cached is not None:
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp_path = tempfile.mkstemp(dir=cached.parent, prefix=".tmp-")
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
            os.replace(tmp_path, cached)
        except OSError:  # a read-only cache is no reason to fail the build
            pass
    return data


def shim_for_build(mode: str = "auto") -> tuple:
    """(shim bytes or None, note) for an FMU build in ``mode`` ("auto", "on", "off").

    "auto" builds the shim when a C compiler is there and otherwise returns (None, why);
    "on" raises :class:`StatusShimError` instead; "off" returns (None, "off").
    """
    if mode not in MODES:
        raise StatusShimError(f"status shim mode {mode!r}; expected one of {', '.join(MODES)}")
    if mode == "off":
        return None, "status shim off"
    try:
        return compile_shim(), "status shim built"
    except StatusShimError as exc:
        if mode == "on":
            raise
        return None, f"status shim not built ({exc}); these FMUs report refusals as fmi2Fatal"


def shim_entries(entries: dict, model_identifier: str, shim: bytes) -> dict:
    """FMU archive ``entries`` ({name: bytes}) with the shim in front of pythonfmu's binary."""
    name = f"binaries/{PLATFORM}/{model_identifier}.so"
    if name not in entries:
        raise StatusShimError(f"the FMU has no {name} to wrap")
    out = dict(entries)
    out[f"binaries/{PLATFORM}/{WRAPPED_BINARY}"] = entries[name]
    out[name] = shim
    return out
