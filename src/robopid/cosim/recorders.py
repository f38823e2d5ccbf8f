"""Recording into preallocated arrays and the :class:`Results` table.

The master fills one preallocated ``(n_rows, n_columns)`` float64 array; nothing is appended per
step. The results CSV file is :mod:`robopid.results`.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from robopid.errors import DimensionError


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


__all__ = ["Results", "Recorder"]
