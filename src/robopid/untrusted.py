"""Input from files robopid did not write: ZIP archives (FMUs, SSP) and names that become paths.

An FMU or SSP archive may come from anyone. Before anything is extracted,
:func:`check_archive` refuses

* member names that would land outside the extraction folder (absolute, drive letter,
  backslash, ``..``, NUL);
* symbolic-link members;
* more members than :attr:`ExtractLimits.max_members`;
* a total uncompressed size above :attr:`ExtractLimits.max_total_bytes`;
* a member larger than 1 MiB whose compression ratio is above :attr:`ExtractLimits.max_ratio`
  (a "zip bomb": 1.5 GiB from 1.9 MB).

Python's ``zipfile`` stops a member at its declared size and checks its CRC, so the declared
sizes bound what extraction writes. The limits are overridable: per call, process-wide with
:func:`set_extract_limits` (the CLI's ``--max-extract-mb``, ``--max-compression-ratio``,
``--max-archive-members``), or with the environment variables ``ROBOPID_MAX_EXTRACT_MB``,
``ROBOPID_MAX_COMPRESSION_RATIO`` and ``ROBOPID_MAX_ARCHIVE_MEMBERS``.

:func:`safe_path_component` turns a scenario's or an archive's name into one folder name.
"""

from __future__ import annotations

import os
import re
import stat
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath

__all__ = ["ExtractLimits", "check_archive", "extract_limits", "set_extract_limits", "safe_path_component"]

_MIB = 1024 * 1024


@dataclass(frozen=True)
class ExtractLimits:
    """Limits on one archive's extraction."""

    max_total_bytes: int = 2048 * _MIB  #: total uncompressed size, bytes
    max_ratio: float = 200.0  #: uncompressed / compressed size of a member larger than 1 MiB
    max_members: int = 20000  #: number of members

    def describe(self) -> str:
        return (f"at most {self.max_total_bytes / _MIB:g} MiB uncompressed, a compression ratio of "
                f"{self.max_ratio:g} per member above 1 MiB and {self.max_members} members")


def _from_environment() -> ExtractLimits:
    limits = ExtractLimits()
    for variable, field, convert in (("ROBOPID_MAX_EXTRACT_MB", "max_total_bytes", lambda v: int(float(v) * _MIB)),
                                     ("ROBOPID_MAX_COMPRESSION_RATIO", "max_ratio", float),
                                     ("ROBOPID_MAX_ARCHIVE_MEMBERS", "max_members", int)):
        text = os.environ.get(variable)
        if text:
            try:
                value = convert(text)
            except ValueError:
                raise ValueError(f"environment variable {variable} = {text!r}; expected a number") from None
            if not value > 0:
                raise ValueError(f"environment variable {variable} = {text!r}; expected a number > 0")
            limits = replace(limits, **{field: value})
    return limits


_process_limits: list = []


def extract_limits() -> ExtractLimits:
    """The limits in force: :func:`set_extract_limits`, else the environment, else the defaults."""
    return _process_limits[-1] if _process_limits else _from_environment()


def set_extract_limits(max_extract_mb=None, max_ratio=None, max_members=None) -> ExtractLimits:
    """Override the limits for this process (None keeps a limit); returns the limits in force."""
    limits = extract_limits()
    for name, value, field, convert in (("max_extract_mb", max_extract_mb, "max_total_bytes", lambda v: int(v * _MIB)),
                                        ("max_ratio", max_ratio, "max_ratio", float),
                                        ("max_members", max_members, "max_members", int)):
        if value is None:
            continue
        if not (isinstance(value, (int, float)) and value > 0):
            raise ValueError(f"{name} = {value!r}; expected a number > 0")
        limits = replace(limits, **{field: convert(value)})
    _process_limits[:] = [limits]
    return limits


def _is_symlink(info: zipfile.ZipInfo) -> bool:
    return stat.S_ISLNK(info.external_attr >> 16)


def check_archive(path, archive: zipfile.ZipFile, error, what: str = "archive", limits=None) -> None:
    """Raise ``error(message)`` if ``archive`` (opened from ``path``) breaks a rule above.

    The message names the file, the member and the limit, and says how to raise it.
    """
    limits = limits or extract_limits()
    how = ("raise it with --max-extract-mb / --max-compression-ratio / --max-archive-members or the "
           "ROBOPID_MAX_* environment variables if you trust this file")
    infos = archive.infolist()
    if len(infos) > limits.max_members:
        raise error(f"{path}: the {what} has {len(infos)} members, more than {limits.max_members}; {how}")
    total = 0
    for info in infos:
        name = info.filename
        pure = PurePosixPath(name)
        if "\\" in name or name.startswith("/") or ":" in name or ".." in pure.parts or "\x00" in name:
            raise error(f"{path}: unsafe member name {name!r} in the {what} "
                        "(absolute, drive letter, backslash or '..'); refusing to extract")
        if _is_symlink(info):
            raise error(f"{path}: member {name!r} of the {what} is a symbolic link; refusing to extract")
        total += info.file_size
        if total > limits.max_total_bytes:
            raise error(f"{path}: the {what} unpacks to more than {limits.max_total_bytes / _MIB:g} MiB "
                        f"(member {name!r} brings it to {total / _MIB:.1f} MiB); {how}")
        if info.file_size > _MIB and info.file_size > limits.max_ratio * max(info.compress_size, 1):
            raise error(f"{path}: member {name!r} of the {what} unpacks from {info.compress_size} bytes to "
                        f"{info.file_size} (ratio {info.file_size / max(info.compress_size, 1):.0f}, limit "
                        f"{limits.max_ratio:g}): refusing a possible zip bomb; {how}")


_UNSAFE = re.compile(r"[^A-Za-z0-9._+=@%-]+")


def safe_path_component(name, fallback: str = "run") -> str:
    """``name`` as one safe folder name: no separators, no ``..``, no leading dot, at most 100
    characters; characters other than letters, digits and ``._+=@%-`` become ``_``.

    >>> safe_path_component("../../x")
    'x'
    >>> safe_path_component("/etc/passwd")
    'etc_passwd'
    """
    text = _UNSAFE.sub("_", str(name)).strip("._-")[:100].strip("._-")
    text = re.sub(r"\.{2,}", ".", text)
    return text or fallback


def is_inside(folder, candidate) -> bool:
    """True if ``candidate`` (resolved, symlinks followed) lies inside ``folder``."""
    try:
        Path(candidate).resolve().relative_to(Path(folder).resolve())
    except ValueError:
        return False
    return True
