"""Output files: written to a temporary file beside the target, then renamed over it, with
the mode any other file of the user gets (0666 less the umask; ``mkstemp`` makes them 0600)."""

from __future__ import annotations

import os

__all__ = ["default_file_mode", "publish"]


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


def publish(tmp_path, path) -> None:
    """Give the finished temporary file ``tmp_path`` the default mode, then rename it to ``path``."""
    os.chmod(tmp_path, default_file_mode())
    os.replace(tmp_path, path)
