"""Figures: files exist, look sane, and carry the expected lines and labels."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib import image as mpimg
from matplotlib.legend import Legend

from robopid.metrics import MetricsError, format_metrics_markdown, metrics_table
from robopid.reports.plots import plot_joint_responses, plot_signals, plot_torques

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
    assert fig.axes[-1].get_xlabel() == "time (s)"
    (legend,) = fig.legends
    assert [tx.get_text() for tx in legend.get_texts()] == LABELS + ["reference", "disturbance"]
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


# --- units per joint ---------------------------------------------------------------------------------------------

def _revolute_and_prismatic(samples=2001):
    """Joint 1 revolute (rad, N·m), joint 3 prismatic (m, N): first-order steps to 1 rad and
    0.2 m (τ = 0.5 s and 0.25 s) over 10 s, torques 2·e^{-t} N·m and 5·e^{-t} N."""
    t = np.linspace(0.0, 10.0, samples)
    return {"variant": np.array(["a"] * samples), "time": t,
            "plant.q[1]": 1.0 - np.exp(-t / 0.5), "plant.q[3]": 0.2 * (1.0 - np.exp(-t / 0.25)),
            "controller.tau[1]": 2.0 * np.exp(-t), "controller.tau[3]": 5.0 * np.exp(-t)}


def test_axis_labels_carry_the_units_of_each_joint():
    results = _revolute_and_prismatic()
    fig = plot_joint_responses(results, None, units={1: "rad", 3: "m"})
    assert [ax.yaxis.label.get_text() for ax in fig.axes] == ["$q_{1}$ (rad)", "$q_{3}$ (m)"]
    fig = plot_torques(results, None, torque_units={1: "N.m", 3: "N"})
    assert [ax.yaxis.label.get_text() for ax in fig.axes] == [r"$\tau_{1}$ (N.m)", r"$\tau_{3}$ (N)"]
    fig.canvas.draw()  # the mathtext labels render (q₃, τ₃)
    # a joint the mapping does not name keeps the default unit
    fig = plot_joint_responses(results, None, units={3: "m"})
    assert fig.axes[0].get_ylabel() == "$q_{1}$ (rad)"
    fig = plot_torques(results, None)
    assert [ax.get_ylabel() for ax in fig.axes] == [r"$\tau_{1}$ (N·m)", r"$\tau_{3}$ (N·m)"]


def test_out_png_none_builds_without_saving(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fig = plot_joint_responses(_revolute_and_prismatic(), None)
    assert len(fig.axes) == 2 and list(tmp_path.iterdir()) == []


def test_bad_units_are_named():
    results = _revolute_and_prismatic()
    with pytest.raises(MetricsError, match=r"units: key '3' is not a joint index"):
        plot_joint_responses(results, None, units={"3": "m"})
    with pytest.raises(MetricsError, match=r"units\[3\] = '': expected a unit string"):
        plot_joint_responses(results, None, units={3: ""})
    with pytest.raises(MetricsError, match="units must be a mapping"):
        plot_joint_responses(results, None, units=["rad", "m"])
    with pytest.raises(MetricsError, match=r"torque_units\[3\] = 5"):
        format_metrics_markdown(metrics_table(results, reference=[1.0, 0.2]), torque_units={3: 5})


def test_markdown_table_cells_carry_the_units():
    results = _revolute_and_prismatic(samples=200_001)
    rows = metrics_table(results, reference=[1.0, 0.2])
    md = format_metrics_markdown(rows, units={1: "rad", 3: "m"}, torque_units={1: "N.m", 3: "N"}).splitlines()
    cells = {row.split("|")[2].strip(): [c.strip() for c in row.split("|")[1:-1]] for row in md[2:]}
    # IAE of a·(1 - e^{-t/τ}) toward a over [0, 10] s: a·τ·(1 - e^{-10/τ}); peak torque at t = 0
    assert cells["q1"][6] == f"{0.5 * (1 - np.exp(-20.0)):.4g} rad·s"
    assert cells["q3"][6] == f"{0.2 * 0.25 * (1 - np.exp(-40.0)):.4g} m·s"
    assert cells["q1"][9] == "2 N.m" and cells["q3"][9] == "5 N"
    assert cells["q3"][5].endswith(" m") and cells["q1"][5].endswith(" rad")  # ss error
    assert cells["q3"][4] == f"{0.25 * np.log(50.0):.4g}"  # settling: a time, no unit
    # without units the table stays as before: bare numbers
    plain = format_metrics_markdown(rows).splitlines()
    assert plain[3].split("|")[7].strip() == f"{0.2 * 0.25 * (1 - np.exp(-40.0)):.4g}"


# --- one legend, outside the axes; identical curves named -----------------------------------------------------

def _legend_texts(fig):
    (legend,) = fig.legends
    return [tx.get_text() for tx in legend.get_texts()]


@pytest.mark.parametrize("kind", ["responses", "torques"])
def test_one_legend_per_figure_outside_the_axes(kind):
    results = _results()
    if kind == "responses":
        fig = plot_joint_responses(results, None, reference=[1.0, 1.0, 1.0], disturbance_time=10.0)
    else:
        fig = plot_torques(results, None, disturbance_time=10.0)
    legends_in_axes = [c for ax in fig.axes for c in ax.get_children() if isinstance(c, Legend)]
    assert legends_in_axes == [] and all(ax.get_legend() is None for ax in fig.axes)
    assert len(fig.legends) == 1
    fig.canvas.draw()
    box = fig.legends[0].get_window_extent()
    assert not any(box.overlaps(ax.get_window_extent()) for ax in fig.axes)
    assert box.y1 < min(ax.get_window_extent().y0 for ax in fig.axes)  # below the subplots


def _two_joint_variants(curves):
    """{label: (q1, q2)} sampled on t = 0..5 s -> a results table."""
    t = np.linspace(0.0, 5.0, 501)
    cols = {"variant": [], "time": [], "plant.q[1]": [], "plant.q[2]": []}
    for label, (q1, q2) in curves.items():
        cols["variant"] += [label] * t.size
        cols["time"] += list(t)
        cols["plant.q[1]"] += list(q1(t))
        cols["plant.q[2]"] += list(q2(t))
    return {k: np.asarray(v) for k, v in cols.items()}


def test_identical_curves_are_named_in_the_legend():
    def slow(t):
        return 1.0 - np.exp(-t / 0.5)

    def fast(t):
        return 1.0 - np.exp(-t / 0.1)

    def ramp(t):
        return 0.2 * t

    # b equals a everywhere (b's joint 2 within 1e-13 of the range 1: identical), c differs
    same = _two_joint_variants({"a": (slow, ramp), "b": (slow, lambda t: ramp(t) + 1e-13), "c": (fast, ramp)})
    fig = plot_joint_responses(same, None, reference=[1.0, 1.0])
    texts = _legend_texts(fig)
    assert texts[:2] == ["a", "b (identical to a)"]
    # c equals a (and b) in q2 only: named with the subplot
    assert texts[2] == "c (identical to a in $q_{2}$)"
    assert texts[3:] == ["reference"]
    # different curves: no note
    different = _two_joint_variants({"a": (slow, ramp), "b": (fast, lambda t: ramp(t) + 1e-9)})
    texts = _legend_texts(plot_joint_responses(different, None))
    assert texts == ["a", "b"]
    # the axes' own line labels stay the variant labels
    assert [ln.get_label() for ln in fig.axes[0].get_lines()] == ["a", "b", "c", "reference"]


def test_identical_curves_via_plot_signals():
    t = np.linspace(0.0, 1.0, 11)
    results = {"variant": np.array(["x"] * 11 + ["y"] * 11), "time": np.concatenate([t, t]),
               "s[1]": np.concatenate([np.sin(t), np.sin(t)])}
    fig = plot_signals(results, None, "s", "s", "1")
    assert _legend_texts(fig) == ["x", "y (identical to x)"]
