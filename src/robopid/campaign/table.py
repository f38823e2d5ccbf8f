"""The campaign's run table ``runs.csv``: one row per run, written as each run ends.

While the campaign runs, every completed run is appended as one line (one ``write`` of a whole
line, flushed to disk), so a campaign killed at any instant keeps every run it finished; a line
cut short by a crash is dropped when the table is read back. When the campaign ends (normally or
after SIGINT/SIGTERM) the table is rewritten once, atomically, in the runs' order, so the
finished file does not depend on the executor or the number of workers.

Why CSV and not Parquet: a line is appended atomically (Parquet has no cheap append of one row),
the table of a campaign (hundreds to thousands of rows) is small, and numpy, pandas, spreadsheets
and any tool read it without a new dependency (pyarrow is about 100 MB).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from robopid.files import write_text_atomic

__all__ = ["RunTable", "format_cell", "parse_cell", "TABLE_NAME"]

TABLE_NAME = "runs.csv"


def format_cell(value) -> str:
    """A table cell: floats as the shortest text that reads back bit for bit (``repr``), booleans
    ``true``/``false``, None and NaN empty, infinities ``inf``/``-inf``."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        return repr(value)
    if isinstance(value, (list, tuple)):
        return " ".join(format_cell(v) for v in value)
    return " ".join(str(value).split())  # one line


def parse_cell(text: str):
    """The value of a cell written by :func:`format_cell` (numbers as float, booleans as bool,
    empty as None, anything else as str)."""
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    try:
        return float(text)
    except ValueError:
        return text


def _line(cells: Sequence[str]) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(cells)
    return buffer.getvalue()


class RunTable:
    """``runs.csv`` in ``out_dir`` with the columns ``columns`` (``index`` first)."""

    def __init__(self, out_dir, columns: Sequence[str], text_columns: Sequence[str] = ("label", "status", "message")):
        self.path = Path(out_dir) / TABLE_NAME
        self.columns = list(columns)
        self.text_columns = set(text_columns)
        if self.columns[0] != "index":
            raise ValueError("the first column of a run table is 'index'")
        self.rows: dict[int, dict] = {}
        self._cells: dict[int, list[str]] = {}  # what is written, so a kept row is rewritten unchanged
        self._fd: int | None = None

    def read_previous(self) -> dict[int, dict]:
        """The complete rows of an earlier run of the same campaign ({index: row}); rows with
        another header, a wrong number of cells or a bad index are dropped."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            return {}
        lines = text.splitlines(keepends=True)
        if not lines or next(csv.reader([lines[0]])) != self.columns:
            return {}
        rows = {}
        for line in lines[1:]:
            if not line.endswith("\n"):  # cut short by a crash
                continue
            try:
                cells = next(csv.reader([line]))
            except (csv.Error, StopIteration):
                continue
            if len(cells) != len(self.columns):
                continue
            row = {name: cell if name in self.text_columns else parse_cell(cell)
                   for name, cell in zip(self.columns, cells)}
            if not isinstance(row["index"], float) or not row["index"].is_integer():
                continue
            row["index"] = int(row["index"])
            row["_cells"] = cells
            rows[row["index"]] = row
        return rows

    def start(self, kept: Mapping[int, dict]) -> None:
        """Begin the table with the rows ``kept`` (from :meth:`read_previous`, or none)."""
        self.rows, self._cells = {}, {}
        for index, row in kept.items():
            row = dict(row)
            cells = row.pop("_cells", None)
            self.rows[int(index)] = row
            self._cells[int(index)] = cells or [format_cell(row.get(name)) for name in self.columns]
        self._rewrite()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)

    def append(self, row: Mapping) -> None:
        """Add one completed run: one line appended and flushed to disk."""
        unknown = set(row) - set(self.columns)
        if unknown:
            raise ValueError(f"run table: unknown column(s) {sorted(unknown)}")
        cells = [format_cell(row.get(name)) for name in self.columns]
        self.rows[int(row["index"])] = dict(row)
        self._cells[int(row["index"])] = cells
        os.write(self._fd, _line(cells).encode("utf-8"))
        os.fsync(self._fd)

    def finish(self) -> Path:
        """Close the journal and rewrite the table atomically in the runs' order."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        self._rewrite()
        return self.path

    def _rewrite(self) -> None:
        lines = [_line(self.columns)]
        lines += [_line(self._cells[index]) for index in sorted(self._cells)]
        write_text_atomic(self.path, "".join(lines))
