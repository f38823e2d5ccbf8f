"""Results table and the results CSV (contract of docs/architecture.md, atomic write)."""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest

from robopid.results import Results, read_results_csv, write_results_csv
from robopid.cosim.recorders import Recorder


def make(label_shift: float, n: int = 5) -> Results:
    t = np.arange(n) * 0.1
    return Results(t, ["plant.q[1]", "controller.tau[1]"], np.column_stack([t + label_shift, np.sin(t) / 3]))


def test_results_columns_and_structured_table():
    r = make(1.0)
    np.testing.assert_array_equal(r["plant.q[1]"], r.time + 1.0)
    table = r.to_structured()
    assert table.dtype.names == ("time", "plant.q[1]", "controller.tau[1]")
    np.testing.assert_array_equal(table["controller.tau[1]"], r["controller.tau[1]"])
    with pytest.raises(KeyError, match=r"no recorded variable 'plant.q\[9\]'"):
        r["plant.q[9]"]


def test_recorder_is_preallocated():
    rec = Recorder(["a.x"], [0, 2, 4], start_s=1.0, step_size_s=0.5)
    np.testing.assert_array_equal(rec.time, [1.0, 2.0, 3.0])
    assert rec.values.shape == (3, 1)
    rec.values[0, 0] = 7.0
    rec.n_rows = 1
    assert len(rec.results()) == 1 and rec.results()["a.x"][0] == 7.0


def test_csv_follows_the_contract_and_reads_back_exactly(tmp_path):
    runs = {"nominal": make(0.0), "+10%": make(1.0, 3), "a,b": make(2.0, 2)}
    path = write_results_csv(tmp_path / "results.csv", runs)
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["variant", "time", "plant.q[1]", "controller.tau[1]"]
    labels = [r[0] for r in rows[1:]]
    assert labels == ["nominal"] * 5 + ["+10%"] * 3 + ["a,b"] * 2  # contiguous, in order
    for label, results in runs.items():
        block = [r for r in rows[1:] if r[0] == label]
        data = np.array([[float(x) for x in r[1:]] for r in block])
        np.testing.assert_array_equal(data[:, 0], results.time)  # 17 digits: exact
        np.testing.assert_array_equal(data[:, 1:], results.values)
    back = read_results_csv(path)
    np.testing.assert_array_equal(back["+10%"].values, runs["+10%"].values)
    # numpy reads it directly too
    table = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding=None, max_rows=5)
    np.testing.assert_array_equal(table["time"], runs["nominal"].time)


def test_csv_write_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "results.csv"
    write_results_csv(path, {"old": make(0.0)})
    before = path.read_text()

    def failing_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        write_results_csv(path, {"new": make(5.0)})
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]  # no temp file left


def test_csv_rejects_variants_with_different_columns(tmp_path):
    other = Results([0.0], ["plant.q[2]"], [[1.0]])
    with pytest.raises(ValueError, match=r"variant 'b' records \['plant.q\[2\]'\]"):
        write_results_csv(tmp_path / "r.csv", [("a", make(0.0)), ("b", other)])
    assert not (tmp_path / "r.csv").exists()
