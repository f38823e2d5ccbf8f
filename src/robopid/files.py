"""Output files: written to a temporary file beside the target, then renamed over it, with
the mode any other file of the user gets (0666 less the umask; ``mkstemp`` makes them 0600).

The members of the ZIP archives we write (FMUs) get that mode too: ``ZipFile.writestr`` with
a bare name stores 0600, which ``unzip`` and other tools that extract an FMU apply to the
extracted files (:func:`zip_member`, :func:`publish_zip`).
"""

from __future__ import annotations

import os
import time
import zipfile
from collections.abc import Iterable, Mapping

__all__ = ["default_file_mode", "publish", "publish_zip", "zip_member", "write_text_atomic", "folder_lock", "FolderInUse",
           "foreign_folder", "read_manifest", "file_sha256"]


def _umask() -> int:
    try:  # Linux: read it without changing it (os.umask is process-wide and not thread-safe)
        with open("/proc/self/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def default_file_mode() -> int:
    """0666 less the process's umask (0644 for the usual umask 022)."""
    return 0o666 & ~_umask()


def publish(tmp_path, path, mode: int | None = None) -> None:
    """Give the finished temporary file ``tmp_path`` the default mode (or ``mode``, e.g. 0o644),
    then rename it to ``path``."""
    os.chmod(tmp_path, default_file_mode() if mode is None else mode)
    os.replace(tmp_path, path)


def zip_member(name: str, original: zipfile.ZipInfo | None = None, file_mode: int | None = None) -> zipfile.ZipInfo:
    """The header of archive member ``name``: deflated, Unix permissions ``file_mode``
    (default :func:`default_file_mode`, 0644 for umask 022), plus execute wherever read is
    allowed (0755) for a directory (name ending in ``/``) or when ``original`` had an execute
    bit; ``original``'s date (default now)."""
    file_mode = default_file_mode() if file_mode is None else file_mode
    exec_mode = file_mode | ((file_mode & 0o444) >> 2)
    date = original.date_time if original is not None else time.localtime()[:6]
    info = zipfile.ZipInfo(name, date_time=date)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.create_system = 3  # Unix: extractors apply the permission bits
    old = (original.external_attr >> 16) if original is not None else 0
    if name.endswith("/"):
        info.external_attr = ((0o040000 | exec_mode) << 16) | 0x10  # 0x10: the MS-DOS directory flag
    else:
        info.external_attr = (0o100000 | (exec_mode if old & 0o111 else file_mode)) << 16
    return info


def publish_zip(path, entries: Iterable[tuple[str, bytes]], originals: Mapping[str, zipfile.ZipInfo] | None = None,
                mode: int | None = None) -> None:
    """Write the ZIP archive ``path`` atomically (a temporary file beside it, then renamed).

    ``entries``: ``(member name, data)`` in archive order; each member gets
    :func:`zip_member`'s header (``originals[name]`` its date and execute bit). The archive file
    gets ``mode`` (default :func:`default_file_mode`).
    """
    import tempfile

    path = os.fspath(path)
    originals = originals or {}
    file_mode = default_file_mode()
    fd, tmp = tempfile.mkstemp(suffix=os.path.splitext(path)[1], dir=os.path.dirname(path) or ".")
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as out:
            for name, data in entries:
                out.writestr(zip_member(name, originals.get(name), file_mode), data)
        publish(tmp, path, file_mode if mode is None else mode)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class FolderInUse(RuntimeError):
    """Another run writes into the same output folder (the message names its process)."""


LOCK_NAME = ".robopid.lock"


class folder_lock:
    """``with folder_lock(out_dir):`` — this process is the only run writing into ``out_dir``.

    An advisory ``flock`` on ``out_dir/.robopid.lock``: the kernel releases it when the process
    ends, however it ends, so a crashed or killed run never leaves it stuck. The file holds the
    owner's PID (for the message) and is removed on release. Raises :class:`FolderInUse`.
    """

    def __init__(self, out_dir):
        self.path = os.path.join(os.fspath(out_dir), LOCK_NAME)
        self.fd = None

    def __enter__(self):
        import fcntl

        for _ in range(10):  # the owner may remove the file between our open and our lock
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = os.read(fd, 64).decode("ascii", "replace").strip() or "?"
                os.close(fd)
                raise FolderInUse(f"{os.path.dirname(self.path) or '.'} is in use by another robopid run (process "
                                  f"{owner}); wait for it, or choose another --out") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode("ascii"))
                self.fd = fd
                return self
            os.close(fd)  # we locked a file its owner had just removed: try the new one
        raise FolderInUse(f"{self.path}: cannot take the output folder's lock")

    def __exit__(self, *exc_info):
        if self.fd is not None:
            try:
                os.unlink(self.path)
            except OSError:
                pass
            os.close(self.fd)
            self.fd = None
        return False


def write_text_atomic(path, text: str) -> None:
    """Write ``text`` (UTF-8) to a temporary file beside ``path``, flush it to disk, then rename it
    over ``path``: a reader sees the old file or the new one, never half of it."""
    import tempfile
    from pathlib import Path

    path = Path(path)
    with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.", suffix=".tmp", delete=False,
                                     encoding="utf-8") as handle:
        tmp = handle.name
        try:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        except BaseException:
            handle.close()
            os.unlink(tmp)
            raise
    publish(tmp, path)


def foreign_folder(out_dir, manifest: Mapping, owner: str | None, mine: str, data_file, contents: str,
                   owner_kind: str, my_kind: str) -> str | None:
    """Why ``out_dir`` is not ``mine``'s to write into, or None (the rule of an output folder:
    it belongs to the file that first wrote it, docs/architecture.md).

    ``manifest``: the folder's manifest ({} when there is none); ``owner``: the file it names;
    ``data_file``: the folder's table (results.csv, runs.csv), refused when no manifest says who
    wrote it; ``contents`` ("results", "runs"), ``owner_kind`` ("scenario file") and ``my_kind``
    ("scenario") word the message.
    """
    if owner is not None and owner != mine:
        return (f"{out_dir} holds the {contents} of another {owner_kind} ({owner}); choose another folder with "
                "--out, or overwrite them with --force")
    if not manifest and os.path.exists(data_file):
        return (f"{out_dir} already has a {os.path.basename(data_file)} that no robopid run of this {my_kind} "
                "wrote; choose another folder with --out, or overwrite it with --force")
    return None


def read_manifest(path) -> dict:
    """The JSON object in ``path``; {} when the file is missing, unreadable or not a JSON object."""
    import json

    try:
        with open(path, encoding="utf-8") as handle:
            manifest = json.load(handle)
    except (OSError, ValueError):
        return {}
    return manifest if isinstance(manifest, dict) else {}


def file_sha256(path) -> str:
    """SHA-256 (hex) of the file's bytes; "" when it cannot be read (what a folder's manifest
    records of its owner file, and ``--resume`` compares)."""
    import hashlib

    try:
        with open(path, "rb") as handle:
            return hashlib.sha256(handle.read()).hexdigest()
    except OSError:
        return ""
