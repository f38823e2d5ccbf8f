"""Figures: files exist, look sane, and carry the expected lines and labels."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib import image as mpimg

from robopid.metrics import MetricsError
from robopid.plots import plot_joint_responses, plot_torques

LABELS = ["nominal", "+10%", "+20%", "+30%"]


def _results(n=3, samples=401):
    t = np.linspace(0.0, 20.0, samples)
    cols: dict[str, list] = {"variant": [], "time": []}
    for k, label in enumerate(LABELS):
        cols["variant"] += [label] * samples
        cols["time"] += list(t)
        for j in range(1, n + 1):
            lam = 0.5 * (1 + 0.1 * k)
            cols.setdefault(f"plant.q[{j}]", []).extend(1.0 - np.exp(-t / lam))
            cols.setdefault(f"controller.tau[{j}]", []).extend(np.exp(-t / lam) * j)
    return {k: np.asarray(v) for k, v in cols.items()}


def test_joint_responses_layout(tmp_path):
    out = tmp_path / "fig" / "responses.png"
    fig = plot_joint_responses(_results(), out, reference=[1.0, 1.0, 1.0], disturbance_time=10.0, title="λ = 0.5")
    assert out.is_file() and out.stat().st_size > 10_000
    img = mpimg.imread(out)
    assert img.shape[0] > 400 and img.shape[1] > 400
    assert len(fig.axes) == 3
    for j, ax in enumerate(fig.axes, start=1):
        labels = [line.get_label() for line in ax.get_lines()]
        assert labels == LABELS + ["reference", "disturbance"]
        assert ax.get_ylabel() == f"$q_{{{j}}}$ (rad)"
        ref = ax.get_lines()[len(LABELS)]
        assert ref.get_linestyle() == "--" and list(ref.get_ydata()) == [1.0, 1.0]
        dist = ax.get_lines()[-1]
        assert list(dist.get_xdata()) == [10.0, 10.0]
        legend = ax.get_legend()
        assert [tx.get_text() for tx in legend.get_texts()] == LABELS + ["reference", "disturbance"]
    assert fig.axes[-1].get_xlabel() == "time (s)"
    assert fig._suptitle.get_text() == "λ = 0.5"


def test_torques_layout_and_subset(tmp_path):
    out = tmp_path / "torques.png"
    fig = plot_torques(_results(), out, joints=[1, 3], disturbance_time=2.0)
    assert out.is_file() and out.stat().st_size > 5_000
    assert len(fig.axes) == 2
    assert fig.axes[1].get_ylabel() == r"$\tau_{3}$ (N·m)"
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert labels == LABELS + ["disturbance"]
    # the drawn data is the table's data
    np.testing.assert_allclose(fig.axes[1].get_lines()[0].get_ydata(), _results()["controller.tau[3]"][:401])


def test_six_joints_without_reference(tmp_path):
    fig = plot_joint_responses(_results(n=6, samples=51), tmp_path / "r6.png")
    assert len(fig.axes) == 6
    assert all(len(ax.get_lines()) == len(LABELS) for ax in fig.axes)


def test_missing_column_is_named(tmp_path):
    with pytest.raises(MetricsError, match=r"plant\.q\[5\]"):
        plot_joint_responses(_results(), tmp_path / "x.png", joints=[5])
    with pytest.raises(MetricsError, match="one per joint"):
        plot_joint_responses(_results(), tmp_path / "x.png", reference=[1.0, 1.0])
