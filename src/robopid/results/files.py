"""The results file (docs/architecture.md): columns ``variant``, ``time`` (s), then
``<component>.<variable>``; the rows of a variant contiguous and in time order; floats with 17
significant digits, so they read back bit for bit. One writer, one reader."""

from __future__ import annotations

import csv
import io
import os
import tempfile
from pathlib import Path
from typing import Mapping

import numpy as np

from robopid.cosim.recorders import Results
from robopid.files import publish

__all__ = ["Results", "format_block", "write_results_csv", "read_results_csv", "columns_of"]


def format_block(label: str, results: Results) -> str:
    data = np.column_stack([results.time, results.values]) if len(results.names) else results.time[:, None]
    buffer = io.StringIO()
    quoted = io.StringIO()
    csv.writer(quoted, lineterminator="").writerow([label])
    prefix = quoted.getvalue() + ","
    np.savetxt(buffer, data, delimiter=",", fmt="%.17g", newline="\n")
    return "".join(prefix + line + "\n" for line in buffer.getvalue().splitlines())


def write_results_csv(path: str | os.PathLike, runs) -> Path:
    """Write the runs of one scenario to ``path`` (atomically: temp file + ``os.replace``).

    Parameters
    ----------
    path : str or os.PathLike
        Destination CSV file; its directory must exist.
    runs : mapping of str to Results, or iterable of (label, Results)
        The variants in file order; all must have the same column names.

    Returns
    -------
    Path
        ``path``.  Columns: ``variant``, ``time`` (s), then the recorded names; floats with 17
        significant digits so they read back exactly.
    """
    path = Path(path)
    items = list(runs.items()) if isinstance(runs, Mapping) else list(runs)
    if not items:
        raise ValueError(f"{path}: no runs to write")
    names = items[0][1].names
    for label, results in items:
        if not isinstance(results, Results):
            raise TypeError(f"variant {label!r}: expected Results, got {type(results).__name__}")
        if results.names != names:
            raise ValueError(
                f"variant {label!r} records {list(results.names)}, but variant {items[0][0]!r} records "
                f"{list(names)}: all variants of one file need the same columns"
            )
    labels = [label for label, _ in items]
    if len(set(labels)) != len(labels):
        raise ValueError(f"{path}: duplicate variant labels in {labels}")
    directory = path.parent if str(path.parent) else Path(".")
    handle = tempfile.NamedTemporaryFile(
        "w", dir=directory, prefix=f".{path.name}.", suffix=".tmp", delete=False, newline=""
    )
    try:
        with handle:
            csv.writer(handle, lineterminator="\n").writerow(["variant", "time", *names])
            for label, results in items:
                handle.write(format_block(str(label), results))
            handle.flush()
            os.fsync(handle.fileno())
        publish(handle.name, path)
    except BaseException:
        try:
            os.unlink(handle.name)
        except OSError:
            pass
        raise
    return path


def read_results_csv(path: str | os.PathLike) -> dict[str, Results]:
    """Read a results file back into ``{variant: Results}``, in file order.

    Parameters
    ----------
    path : str or os.PathLike
        A file written by :func:`write_results_csv` (results.csv, partial.csv, variants/*.csv).
    """
    path = Path(path)
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader)
        if header[:2] != ["variant", "time"]:
            raise ValueError(f"{path}: expected columns 'variant,time,...', got {header[:2]}")
        blocks: dict[str, list[list[float]]] = {}
        for row in reader:
            blocks.setdefault(row[0], []).append([float(x) for x in row[1:]])
    out = {}
    for label, rows in blocks.items():
        data = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(header) - 1)
        out[label] = Results(data[:, 0], header[2:], data[:, 1:])
    return out


def columns_of(runs) -> dict:
    """``[(label, Results)]`` → results.csv-like columns: ``variant`` (str array), ``time``, the names."""
    items = list(runs.items()) if isinstance(runs, Mapping) else list(runs)
    names = items[0][1].names
    columns: dict = {"variant": np.concatenate([np.full(len(r.time), label, dtype=object)
                                                for label, r in items]).astype(str),
                     "time": np.concatenate([r.time for _, r in items])}
    for name in names:
        columns[name] = np.concatenate([r[name] for _, r in items])
    return columns
