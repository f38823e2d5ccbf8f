"""Recording into preallocated arrays, the :class:`Results` table, and the results CSV writer.

The master fills one preallocated ``(n_rows, n_columns)`` float64 array; nothing is appended per
step.  The CSV follows the contract of ARCHITECTURE.md: columns ``variant``, ``time``, then
``<component>.<variable>``; the rows of a variant are contiguous and in time order.
"""

from __future__ import annotations

import csv
import io
import os
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from robopid.errors import DimensionError
from robopid.files import publish


class Results:
    """A time-series table: ``time`` (s, shape (n,)) and one float64 column per recorded name.

    Parameters
    ----------
    time : array_like, shape (n,)
        Communication points t_k (s) of the recorded rows.
    names : sequence of str
        Column names ``<component>.<variable>``.
    values : array_like, shape (n, len(names))
        Recorded values (Integer and Boolean variables as float64).
    """

    def __init__(self, time, names: Sequence[str], values):
        self.time = np.asarray(time, dtype=np.float64)
        self.names = tuple(names)
        self.values = np.asarray(values, dtype=np.float64)
        if self.values.shape != (len(self.time), len(self.names)):
            raise DimensionError(
                f"wrong argument size for values: expected ({len(self.time)}, {len(self.names)}), "
                f"got {self.values.shape}"
            )
        self._index = {name: i for i, name in enumerate(self.names)}

    def __len__(self) -> int:
        return len(self.time)

    def __contains__(self, name: str) -> bool:
        return name == "time" or name in self._index

    def __getitem__(self, name: str) -> np.ndarray:
        """Column ``name`` (or ``"time"``), shape (n,)."""
        if name == "time":
            return self.time
        try:
            return self.values[:, self._index[name]]
        except KeyError:
            raise KeyError(f"no recorded variable {name!r} (recorded: {', '.join(self.names)})") from None

    def to_structured(self) -> np.ndarray:
        """The table as a numpy structured array with fields ``time`` and every name."""
        dtype = np.dtype([("time", np.float64)] + [(n, np.float64) for n in self.names])
        table = np.empty(len(self.time), dtype=dtype)
        table["time"] = self.time
        for i, name in enumerate(self.names):
            table[name] = self.values[:, i]
        return table

    def head(self, n_rows: int) -> "Results":
        """The first ``n_rows`` rows (a view)."""
        return Results(self.time[:n_rows], self.names, self.values[:n_rows])

    def __repr__(self) -> str:
        span = f"{self.time[0]:g}..{self.time[-1]:g} s" if len(self.time) else "empty"
        return f"Results({len(self.time)} rows, {span}, {len(self.names)} columns)"


class Recorder:
    """Preallocated storage for rows at chosen step indices.

    Parameters
    ----------
    names : sequence of str
        Column names.
    step_indices : array_like of int
        The step counters k at which a row is taken (increasing).
    start_s, step_size_s : float
        Time grid t_k = start_s + k * step_size_s.
    """

    def __init__(self, names: Sequence[str], step_indices, start_s: float, step_size_s: float):
        self.names = tuple(names)
        self.step_indices = np.asarray(step_indices, dtype=np.int64)
        self.time = start_s + self.step_indices * step_size_s
        self.values = np.full((len(self.step_indices), len(self.names)), np.nan)
        self.n_rows = 0

    def results(self) -> Results:
        """Everything recorded so far."""
        return Results(self.time[: self.n_rows], self.names, self.values[: self.n_rows])


def _format_block(label: str, results: Results) -> str:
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
                handle.write(_format_block(str(label), results))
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
    """Read a file written by :func:`write_results_csv` back into ``{variant: Results}``."""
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


__all__ = ["Results", "Recorder", "write_results_csv", "read_results_csv"]
