"""Tasks for the pool tests (tests/test_pool.py), imported by the pools' worker processes."""

from __future__ import annotations

import os
import signal
import tempfile
import time
from pathlib import Path

import numpy as np


def echo(job, cache):
    """``{"x": x, "pid": worker pid, "tmp": its temp folder}`` and ``{"y": x * [0, 1, 2]}``;
    raises ValueError for a job with ``"raise"``."""
    if job.get("raise"):
        raise ValueError(f"bad job x = {job['x']}")
    if job.get("objects"):
        return {"x": job["x"]}, {"y": np.array([object()])}
    return {"x": job["x"], "pid": os.getpid(), "tmp": tempfile.gettempdir()}, {"y": job["x"] * np.arange(3.0)}


def die(job, cache):
    """SIGKILL this worker when the job's marker file is absent (``"always"``: every time),
    writing the worker's pid to the marker first; else like `echo`."""
    marker = Path(job["marker"])
    if job.get("always") or not marker.exists():
        with open(marker, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        os.kill(os.getpid(), signal.SIGKILL)
    return echo(job, cache)


def sleep(job, cache):
    """Touch ``job["started"]``, sleep ``job["s"]`` seconds."""
    Path(job["started"]).touch()
    time.sleep(job["s"])
    return {"slept": job["s"]}, None
