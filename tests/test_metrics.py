"""Metrics against analytic signals (no FMI)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize, signal

from robopid.errors import RobopidError
from robopid.metrics import (
    MetricsError,
    format_metrics_markdown,
    metrics_table,
    read_results_csv,
    step_metrics,
)


def test_first_order_step():
    tau = 0.7
    t = np.linspace(0.0, 30 * tau, 200_001)
    y = 1.0 - np.exp(-t / tau)
    m = step_metrics(t, y, y0=0.0, reference=1.0)
    assert m.overshoot_pct == 0.0
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), rel=1e-6)
    assert m.settling_time_s == pytest.approx(tau * math.log(50.0), rel=1e-6)
    assert m.iae == pytest.approx(tau * (1.0 - math.exp(-30.0)), rel=1e-6)
    assert m.steady_state_error == pytest.approx(0.0, abs=1e-6)
    assert math.isnan(m.disturbance_peak) and math.isnan(m.recovery_time_s)
    assert math.isnan(m.peak_torque)


def test_first_order_step_scaled_and_negative():
    # a step from y0 = 2 down to r = -1: same normalised metrics
    tau = 0.3
    t = np.linspace(0.0, 20 * tau, 100_001)
    y = 2.0 - 3.0 * (1.0 - np.exp(-t / tau))
    m = step_metrics(t, y, reference=-1.0)
    assert m.overshoot_pct == 0.0
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), rel=1e-5)
    assert m.settling_time_s == pytest.approx(tau * math.log(50.0), rel=1e-5)
    assert m.iae == pytest.approx(3.0 * tau, rel=1e-5)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_underdamped_second_order_overshoot(zeta):
    wn = 3.0
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    t = np.linspace(0.0, 40.0 / (zeta * wn), 400_001)
    y = 1.0 - np.exp(-zeta * wn * t) / math.sqrt(1 - zeta**2) * np.sin(wd * t + phi)
    m = step_metrics(t, y, y0=0.0, reference=1.0)
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert m.overshoot_pct == pytest.approx(expected, abs=1e-3)
    # settling: the last instant the envelope-modulated error equals 2 %, found by brute force
    err = lambda s: np.exp(-zeta * wn * s) / math.sqrt(1 - zeta**2) * np.sin(wd * s + phi)  # noqa: E731
    fine = np.linspace(0.0, 40.0 / (zeta * wn), 4_000_001)
    k = np.nonzero(np.abs(err(fine)) > 0.02)[0][-1]
    ts = optimize.brentq(lambda s: abs(err(s)) - 0.02, fine[k], fine[k + 1])
    assert m.settling_time_s == pytest.approx(ts, abs=1e-4)


@pytest.mark.parametrize("lam", [0.5, 0.1])
def test_closed_loop_lambda_response(lam):
    """(λs/4 + 1)/(λs + 1)^4: the paper's nominal reference response, simulated by scipy."""
    sys = signal.lti([lam / 4.0, 1.0], np.poly1d([lam, 1.0]) ** 4)
    t = np.linspace(0.0, 40.0 * lam, 40_001)
    t, y = signal.step(sys, T=t)

    # analytic step response, x = t/λ (partial fractions by hand, independent of scipy)
    def yan(tt):
        x = tt / lam
        return 1.0 - np.exp(-x) * (1 + x + x**2 / 2 + x**3 / 6) + x**3 * np.exp(-x) / 24.0

    np.testing.assert_allclose(y, yan(t), atol=1e-9)
    m = step_metrics(t, y, y0=0.0, reference=1.0)
    t10 = optimize.brentq(lambda s: yan(s) - 0.1, 1e-9, 40 * lam)
    t90 = optimize.brentq(lambda s: yan(s) - 0.9, 1e-9, 40 * lam)
    t98 = optimize.brentq(lambda s: yan(s) - 0.98, 1e-9, 40 * lam)
    assert m.overshoot_pct < 1e-9  # monotone: dy/dt = e^{-x}(3x³+3x²)/(24λ) > 0
    assert m.rise_time_s == pytest.approx(t90 - t10, rel=1e-4)
    assert m.settling_time_s == pytest.approx(t98, rel=1e-4)
    # IAE = -T'(0) = 4λ - λ/4 for a monotone response
    assert m.iae == pytest.approx(3.75 * lam, rel=1e-4)


def _disturbed_signal():
    """First-order step (τ = 0.1 s) then y_pre + a·s·e^{-s/τd} after t_d; torque = sine."""
    tau, t_d, a, tau_d = 0.1, 5.0, 0.4, 0.5
    t = np.linspace(0.0, 12.0, 120_001)
    y = 1.0 - np.exp(-t / tau)
    s = np.clip(t - t_d, 0.0, None)
    y = y + a * s * np.exp(-s / tau_d)
    return t, y, t_d, a, tau_d


def test_disturbance_metrics():
    t, y, t_d, a, tau_d = _disturbed_signal()
    tq = 3.0 * np.sin(2 * np.pi * t) - 0.5
    m = step_metrics(t, y, y0=0.0, reference=1.0, disturbance_time=t_d, tau=tq)
    # peak of a·s·e^{-s/τ} at s = τ: a·τ/e
    assert m.disturbance_peak == pytest.approx(a * tau_d / math.e, rel=1e-6)
    # recovery: last s with a·s·e^{-s/τ} = 0.02 (band of the unit step), s > τ
    s_rec = optimize.brentq(lambda s: a * s * np.exp(-s / tau_d) - 0.02, tau_d, 20.0)
    assert m.recovery_time_s == pytest.approx(s_rec, abs=1e-4)
    # step metrics use only the pre-disturbance window
    assert m.settling_time_s == pytest.approx(0.1 * math.log(50.0), rel=1e-5)
    assert m.steady_state_error == pytest.approx(0.0, abs=1e-9)
    assert m.peak_torque == pytest.approx(3.5, rel=1e-6)
    # IAE over the whole signal: τ + ∫ a s e^{-s/τd} ds over [0, 7] = τ + a τd² (1 - e^{-x}(1 + x)), x = 7/τd
    x = 7.0 / tau_d
    assert m.iae == pytest.approx(0.1 + a * tau_d**2 * (1 - math.exp(-x) * (1 + x)), rel=1e-5)


def test_not_settled_and_not_recovered():
    t = np.linspace(0.0, 1.0, 1001)
    y = 1.0 - np.exp(-t / 1.0)  # still 37 % away at t = 1
    m = step_metrics(t, y, y0=0.0, reference=1.0)
    assert m.settling_time_s == math.inf
    assert m.rise_time_s == math.inf
    y2 = np.where(t < 0.5, 1.0, 1.0 + (t - 0.5))  # ramps away after the disturbance
    m2 = step_metrics(t, y2, y0=0.0, reference=1.0, disturbance_time=0.5)
    assert m2.recovery_time_s == math.inf
    assert m2.disturbance_peak == pytest.approx(0.5)


def test_zero_step_gives_nan_step_metrics():
    t = np.linspace(0.0, 1.0, 11)
    y = np.zeros_like(t)
    m = step_metrics(t, y, y0=0.0, reference=0.0)
    assert math.isnan(m.overshoot_pct) and math.isnan(m.settling_time_s)
    assert m.iae == 0.0


def test_bad_input_is_named():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(MetricsError, match="wrong size of y"):
        step_metrics(t, np.zeros(10))
    with pytest.raises(MetricsError, match="strictly increasing"):
        step_metrics(t[::-1], np.zeros(11))
    with pytest.raises(MetricsError, match="disturbance_time"):
        step_metrics(t, np.zeros(11), disturbance_time=5.0)
    with pytest.raises(RobopidError, match="non-finite"):
        step_metrics(t, np.full(11, np.nan))


def _table():
    t = np.linspace(0.0, 10.0, 10_001)
    cols = {"variant": [], "time": [], "plant.q[1]": [], "plant.q[2]": [], "controller.tau[1]": [],
            "controller.tau[2]": []}
    taus = {"nominal": 0.5, "+10%": 1.0}
    for label, tau in taus.items():
        cols["variant"] += [label] * t.size
        cols["time"] += list(t)
        cols["plant.q[1]"] += list(1.0 - np.exp(-t / tau))
        cols["plant.q[2]"] += list(0.5 + 1.5 * (1.0 - np.exp(-t / tau)))
        cols["controller.tau[1]"] += list(np.exp(-t) * 2.0)
        cols["controller.tau[2]"] += list(-np.exp(-t) * 4.0)
    return {k: np.asarray(v) for k, v in cols.items()}, taus


def test_metrics_table_rows_per_variant_and_joint(tmp_path):
    results, taus = _table()
    rows = metrics_table(results, reference=[1.0, 2.0])
    assert [(r.variant, r.joint) for r in rows] == [("nominal", 1), ("nominal", 2), ("+10%", 1), ("+10%", 2)]
    for r in rows:
        tau = taus[r.variant]
        assert r.metrics.settling_time_s == pytest.approx(tau * math.log(50.0), rel=1e-3)
        assert r.metrics.peak_torque == pytest.approx(2.0 if r.joint == 1 else 4.0)
    md = format_metrics_markdown(rows)
    assert md.count("\n") == 2 + len(rows)
    assert "| +10% | q2 |" in md
    # round trip through a CSV file as written by the master
    path = tmp_path / "results.csv"
    names = list(results)
    with path.open("w") as fh:
        fh.write(",".join(names) + "\n")
        for k in range(len(results["time"])):
            fh.write(",".join(str(results[n][k]) for n in names) + "\n")
    back = read_results_csv(path)
    rows2 = metrics_table(back, reference={1: 1.0, 2: 2.0}, joints=[2])
    assert [r.joint for r in rows2] == [2, 2]
    assert rows2[0].metrics == rows[1].metrics


def test_metrics_table_errors():
    results, _ = _table()
    with pytest.raises(MetricsError, match="one per joint"):
        metrics_table(results, reference=[1.0, 2.0, 3.0])
    with pytest.raises(MetricsError, match=r"plant\.q\[7\]"):
        metrics_table(results, reference=1.0, joints=[7])
    bad = dict(results)
    bad["variant"] = np.concatenate([results["variant"][:5], results["variant"][5:][::-1]])
    with pytest.raises(MetricsError, match="not contiguous"):
        metrics_table(bad, reference=1.0)


def test_metrics_table_accepts_master_results(tmp_path):
    from robopid.results import Results, read_results_csv as read_runs, write_results_csv

    results, taus = _table()
    runs = {}
    for label in taus:
        rows = results["variant"] == label
        names = [n for n in results if n not in ("variant", "time")]
        runs[label] = Results(results["time"][rows], names, np.column_stack([results[n][rows] for n in names]))
    direct = metrics_table(runs, reference=[1.0, 2.0])
    assert direct == metrics_table(results, reference=[1.0, 2.0])
    path = write_results_csv(tmp_path / "results.csv", runs)
    assert metrics_table(read_runs(path), reference=[1.0, 2.0]) == direct
    assert metrics_table(read_results_csv(path), reference=[1.0, 2.0]) == direct


# --- the step instant: every metric measured from the set-point step ---------------------------------------

def _delayed_first_order(t, t0, tau, pre_bump=0.0):
    """0 before t0 (with an optional sin² bump of height ``pre_bump`` on [0.1, 0.3] s), then
    1 - exp(-(t - t0)/tau): the analytic response to a unit step at t0."""
    y = np.where(t >= t0, 1.0 - np.exp(-np.clip(t - t0, 0.0, None) / tau), 0.0)
    bump = (t >= 0.1) & (t <= 0.3)
    return y + np.where(bump, pre_bump * np.sin(np.pi * (t - 0.1) / 0.2) ** 2, 0.0)


@pytest.mark.parametrize("t0", [0.5, 0.500037])  # on a sample, and between two samples
def test_step_metrics_measured_from_the_step_instant(t0):
    # the trial: tau = 0.445 s, step at 0.5 s; the 2 % settling is tau·ln 50 = 1.74 s after the
    # step, not 2.24 s after t = 0; a 130 % bump before the step is no overshoot and no rise
    tau, stop = 0.445, 10.0
    t = np.linspace(0.0, stop, 200_001)
    y = _delayed_first_order(t, t0, tau, pre_bump=1.3)
    m = step_metrics(t, y, y0=0.0, reference=1.0, t_step=t0)
    assert m.settling_time_s == pytest.approx(tau * math.log(50.0), rel=1e-6)
    assert m.settling_time_s == pytest.approx(1.74, abs=0.005)
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), rel=1e-6)
    assert m.overshoot_pct == 0.0
    assert m.iae == pytest.approx(tau * (1.0 - math.exp(-(stop - t0) / tau)), rel=1e-6)
    assert m.settled and m.steady_state_error == pytest.approx(0.0, abs=1e-9)


def test_step_instant_default_is_the_first_sample():
    # without t_step the clock starts at t[0]: settling t0 + tau·ln 50 (the trial's 2.24 s)
    tau, t0 = 0.445, 0.5
    t = np.linspace(0.0, 10.0, 200_001)
    m = step_metrics(t, _delayed_first_order(t, t0, tau), y0=0.0, reference=1.0)
    assert m.settling_time_s == pytest.approx(t0 + tau * math.log(50.0), rel=1e-6)


def test_step_instant_never_outside_the_band_is_zero():
    # t_step between samples, signal inside the band all along: settling 0, not the gap to the next sample
    t = np.linspace(0.0, 1.0, 11)
    m = step_metrics(t, np.full(11, 1.0), y0=0.99, reference=1.0, t_step=0.55)
    assert m.settling_time_s == 0.0 and m.settled


def _delayed_table(t0s, taus, stop=10.0):
    """One variant, joints 1 and 2 stepping at t0s[j-1] with time constants taus[j-1]."""
    t = np.linspace(0.0, stop, 200_001)
    cols = {"variant": np.array(["a"] * t.size), "time": t}
    for j, (t0, tau) in enumerate(zip(t0s, taus), start=1):
        cols[f"plant.q[{j}]"] = _delayed_first_order(t, t0, tau, pre_bump=1.3)
    return cols


@pytest.mark.parametrize("step_time", ["mapping", "sequence"])
def test_metrics_table_step_time_per_joint(step_time):
    t0s, taus = (0.5, 1.25), (0.445, 0.2)
    results = _delayed_table(t0s, taus)
    given = {1: t0s[0], 2: t0s[1]} if step_time == "mapping" else list(t0s)
    rows = metrics_table(results, reference=1.0, y0=0.0, torque=None, step_time_s=given)
    assert [r.joint for r in rows] == [1, 2]
    for r, t0, tau in zip(rows, t0s, taus):
        assert r.metrics.settling_time_s == pytest.approx(tau * math.log(50.0), rel=1e-6)
        assert r.metrics.rise_time_s == pytest.approx(tau * math.log(9.0), rel=1e-6)
        assert r.metrics.overshoot_pct == 0.0
        assert r.metrics.iae == pytest.approx(tau * (1.0 - math.exp(-(10.0 - t0) / tau)), rel=1e-6)


def test_metrics_table_step_time_scalar_and_default():
    t0, tau = 0.5, 0.445
    results = _delayed_table((t0, t0), (tau, tau))
    (r1, _) = metrics_table(results, reference=1.0, y0=0.0, torque=None, step_time_s=t0)
    assert r1.metrics.settling_time_s == pytest.approx(tau * math.log(50.0), rel=1e-6)
    (d1, _) = metrics_table(results, reference=1.0, y0=0.0, torque=None)  # default: from t = 0
    assert d1.metrics.settling_time_s == pytest.approx(t0 + tau * math.log(50.0), rel=1e-6)
    # a joint the mapping leaves out keeps the default
    _, d2 = metrics_table(results, reference=1.0, y0=0.0, torque=None, step_time_s={1: t0})
    assert d2.metrics.settling_time_s == pytest.approx(t0 + tau * math.log(50.0), rel=1e-6)


def test_metrics_table_bad_step_time_is_named():
    results = _delayed_table((0.5, 0.5), (0.445, 0.445))
    with pytest.raises(MetricsError, match=r"variant 'a', joint 2: t_step = 12 s outside"):
        metrics_table(results, reference=1.0, torque=None, step_time_s=[0.5, 12.0])
    with pytest.raises(MetricsError, match=r"step_time_s\[1\] = 'soon' is not a number"):
        metrics_table(results, reference=1.0, torque=None, step_time_s={1: "soon"})
    with pytest.raises(MetricsError, match="step_time_s has 3 values"):
        metrics_table(results, reference=1.0, torque=None, step_time_s=[0.5, 0.5, 0.5])


# --- not settled: no steady-state error ----------------------------------------------------------------------

def test_not_settled_has_no_steady_state_error():
    # y = 1 - e^{-t}, r = 1, on [0, 2] s: the error e^{-2} = 0.135 is still outside the 2 % band
    t = np.linspace(0.0, 2.0, 20_001)
    m = step_metrics(t, 1.0 - np.exp(-t), y0=0.0, reference=1.0)
    assert m.settling_time_s == math.inf
    assert m.settled is False
    assert math.isnan(m.steady_state_error)
    # the same response on [0, 10] s settles (at ln 50 s); its steady-state error is the mean of
    # e^{-t} over the last 5 % of the window: (e^{-9.5} - e^{-10}) / 0.5
    t = np.linspace(0.0, 10.0, 100_001)
    m = step_metrics(t, 1.0 - np.exp(-t), y0=0.0, reference=1.0)
    assert m.settled is True
    assert m.steady_state_error == pytest.approx((math.exp(-9.5) - math.exp(-10.0)) / 0.5, rel=1e-3)


def test_not_settled_before_a_disturbance_keeps_the_disturbance_metrics():
    # still 13.5 % away when the disturbance starts at t = 2 s; the disturbance peak stays measured
    t = np.linspace(0.0, 4.0, 40_001)
    y = 1.0 - np.exp(-t) + np.where(t >= 2.0, 0.5 * (t - 2.0), 0.0)
    m = step_metrics(t, y, y0=0.0, reference=1.0, disturbance_time=2.0)
    assert not m.settled and math.isnan(m.steady_state_error)
    assert math.isfinite(m.disturbance_peak)


def test_markdown_says_not_settled():
    # variant "slow": y = 1 - e^{-t}, 0..2 s (90 % at ln 10 = 2.3 s: rise not reached either);
    # variant "fast": y = 1 - e^{-t/0.1}: settled, settling 0.1·ln 50 = 0.3912 s
    t = np.linspace(0.0, 2.0, 20_001)
    results = {"variant": np.array(["slow"] * t.size + ["fast"] * t.size), "time": np.concatenate([t, t]),
               "plant.q[1]": np.concatenate([1.0 - np.exp(-t), 1.0 - np.exp(-t / 0.1)])}
    rows = metrics_table(results, reference=1.0, torque=None)
    md = format_metrics_markdown(rows).splitlines()
    iae_slow = 1.0 - math.exp(-2.0)  # ∫ e^{-t} dt over [0, 2]
    assert md[2] == f"| slow | q1 | 0 | not reached | not settled | not settled | {iae_slow:.4g} | – | – | – |"
    cells = [c.strip() for c in md[3].split("|")[1:-1]]
    assert cells[:3] == ["fast", "q1", "0"]
    assert cells[3] == f"{0.1 * math.log(9.0):.4g}" and cells[4] == f"{0.1 * math.log(50.0):.4g}"
    assert "not settled" not in md[3]
