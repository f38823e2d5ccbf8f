"""The status shim, runtime side: does this FMU run through the shim (Linux)?

The shim (``src/robopid/fmus/build/status_shim.c``, built by :mod:`robopid.fmus.build.status_shim`)
replaces the FMU's ``binaries/linux64/<modelIdentifier>.so`` and lets a call return the most
severe status the slave logged. The slaves use that channel only when :func:`shim_loaded` says
the shim is there (docs/reliability.md).
"""

from __future__ import annotations

import ctypes
import os
import sys

#: Platform folder the shim is built for (pythonfmu's naming).
PLATFORM = "linux64"
#: Value of the shim's ``robopid_status_shim_abi()``.
ABI = 1


def platform_ok() -> bool:
    """True on 64-bit Linux, the only platform the shim is built for."""
    return sys.platform.startswith("linux") and ctypes.sizeof(ctypes.c_void_p) == 8


def shim_loaded(resources: str, model_identifier: str) -> bool:
    """True if this process runs the FMU whose resources are ``resources`` through the shim.

    Looks for an already loaded ``binaries/*/<modelIdentifier>.so`` beside ``resources`` that
    exports ``robopid_status_shim_abi`` returning :data:`ABI` (never loads a library).
    """
    if not resources or not platform_ok():
        return False
    path = os.path.join(os.path.dirname(os.path.abspath(resources)), "binaries", PLATFORM,
                        model_identifier + ".so")
    if not os.path.isfile(path):
        return False
    try:
        library = ctypes.CDLL(path, mode=getattr(os, "RTLD_NOLOAD", 0) | ctypes.RTLD_LOCAL)
        function = library.robopid_status_shim_abi
    except (OSError, AttributeError):
        return False
    function.argtypes = []
    function.restype = ctypes.c_int
    return function() == ABI
