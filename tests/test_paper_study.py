"""The paper's NeuroArm-3 study (Figs 5 and 6) from the shipped scenario files, asserted per variant.

Each shipped scenario (``paper_fig5.toml``: λ = 0.5 s, ``paper_fig6.toml``: λ = 0.1 s,
``mass_decrease.toml``) is copied into a temporary directory with its FMU paths pointed at the
FMUs built for this session, and run with `robopid.runs.run_scenario` (each variant in its
own process), i.e. exactly what ``robopid run`` does. The assertions use the metrics of
`robopid.metrics` (cross-checked here against a brute-force overshoot) and the recorded
trajectories in ``results.csv``. The measured tables are in ``docs/results.md``.

Independent references: the qualitative claims of the paper (Sec. 5), Pinocchio's joint-space
inertia for the load-disturbance response of eq 23 on the nominal robot, and, as a loose
cross-check, the overshoots of a Python loop (not the FMUs or the master) quoted in issue 4.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from robopid.control.analysis import load_disturbance_step_response
from robopid.results import read_results_csv

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parents[1]
Q0 = (0.0, math.pi / 4, 0.0)      # rad, the scenarios' start
Q_REF = (1.0, 1.0, 1.0)           # rad
JOINTS = (1, 2, 3)
INCREASE = ("nominal", "+10%", "+20%", "+30%")
DECREASE = ("nominal", "-10%", "-20%", "-30%")
SCENARIOS = {"paper_fig5": (0.5, 10.0, INCREASE), "paper_fig6": (0.1, 2.0, INCREASE),
             "mass_decrease": (0.5, 10.0, DECREASE)}   # λ (s), disturbance time (s), variants

# Overshoot % of joints 2 and 3 at λ = 0.5 from a plain Python loop (issue 4); ours must be close.
PYTHON_LOOP_OVERSHOOT = {"+10%": (3.0, 1.0), "+20%": (15.7, 23.5), "+30%": (40.0, 47.8)}


class Study:
    """One scenario run: ``metrics[(variant, joint)]`` (StepMetrics), ``runs[variant]`` (Results)."""

    def __init__(self, name, report, runs):
        self.name = name
        self.lam, self.t_d, self.variants = SCENARIOS[name]
        self.report = report
        self.runs = runs
        self.metrics = {(row.variant, row.joint): row.metrics for row in report.metrics}

    def q(self, variant, joint):
        run = self.runs[variant]
        return run.time, run[f"plant.q[{joint}]"]


@pytest.fixture(scope="module")
def study(neuroarm3_fmus, tmp_path_factory):
    """``study(name) -> Study``: the shipped scenario run once per module on the test-built FMUs."""
    cache = {}

    def get(name):
        if name not in cache:
            from robopid.runs import run_scenario

            work = tmp_path_factory.mktemp(name)
            text = (ROOT / "scenarios" / f"{name}.toml").read_text()
            text, count = re.subn(r'fmu = "\.\./fmus/(NeuroArm3(?:Plant|Controller)\.fmu)"',
                                  lambda m: f'fmu = "{neuroarm3_fmus["dir"] / m.group(1)}"', text)
            assert count == 2, f"{name}.toml: expected 2 FMU paths ../fmus/NeuroArm3*.fmu, replaced {count}"
            path = work / f"{name}.toml"
            path.write_text(text)
            report = run_scenario(path, work / "out", progress=False)
            assert report.failures == {}, f"{name}: failed variants {report.failures}"
            cache[name] = Study(name, report, read_results_csv(report.results_csv))
        return cache[name]

    return get


def _overshoot_pct(t, y, y0, r, t_d):
    """Brute force: 100 max(0, max over t < t_d of (y - y0)/(r - y0) - 1)."""
    w = t < t_d
    return 100.0 * max(0.0, float(np.max((y[w] - y0) / (r - y0))) - 1.0)


# --- outputs ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(SCENARIOS))
def test_run_writes_results_summary_figures_and_every_variant(study, name):
    s = study(name)
    assert s.report.exit_code == 0
    assert list(s.runs) == list(s.variants)
    summary = s.report.summary_md.read_text()
    assert "| variant | joint |" in summary
    # the tuning section: eq 25's gains for the scenario's λ, worked out here
    lam = s.lam
    gains = f"| {lam:g} | {1 / lam**2:.6g} | {1 / (4 * lam**3):.6g} | {3 / (2 * lam):.6g} | {lam / 4:.6g} |"
    assert "## Controller tuning (eq 25), Ms (eq 27), Mn (eq 26)" in summary and gains in summary
    assert {p.name for p in s.report.figures} == {"responses.png", "torques.png"}
    assert all(p.stat().st_size > 10_000 for p in s.report.figures)
    assert set(s.metrics) == {(v, j) for v in s.variants for j in JOINTS}
    for v in s.variants:   # the metrics' overshoot is the brute-force one on the recorded samples
        for j in JOINTS:
            t, y = s.q(v, j)
            assert y[0] == pytest.approx(Q0[j - 1], abs=1e-12)
            assert s.metrics[(v, j)].overshoot_pct == pytest.approx(
                _overshoot_pct(t, y, Q0[j - 1], Q_REF[j - 1], s.t_d), abs=1e-9), (v, j)


# --- paper, Sec. 5: nominal, λ = 0.5 mass increase, λ = 0.1 -------------------------------------

@pytest.mark.parametrize("name", list(SCENARIOS))
def test_nominal_case_has_no_overshoot(study, name):
    """Measured: < 0.002 % at λ = 0.5, < 0.06 % at λ = 0.1 (the 1 ms sampling)."""
    s = study(name)
    for j in JOINTS:
        assert s.metrics[("nominal", j)].overshoot_pct < 0.1, j


def test_lambda_05_overshoot_of_joints_2_and_3_grows_with_the_mass_while_joint_1_stays(study):
    """Fig. 5: the controller's model is nominal, the plant's link masses +10/+20/+30 %.
    Joints 2 and 3 (gravity-loaded pitch joints) overshoot more with every increase; joint 1
    (yaw) does not overshoot and its trajectory stays close to the nominal one (measured max
    |q1 − q1_nominal| before the disturbance: 0.011, 0.021, 0.029 rad, vs 0.36, 0.73, 1.05 rad
    on joint 3)."""
    s = study("paper_fig5")
    for j in (2, 3):
        overshoots = [s.metrics[(v, j)].overshoot_pct for v in INCREASE]
        assert all(a < b for a, b in zip(overshoots, overshoots[1:])), f"joint {j}: {overshoots}"
    for v, expected in PYTHON_LOOP_OVERSHOOT.items():
        for j, value in zip((2, 3), expected):
            assert s.metrics[(v, j)].overshoot_pct == pytest.approx(value, abs=0.5), (v, j)
    t_nom, q1_nom = s.q("nominal", 1)
    _, q3_nom = s.q("nominal", 3)
    window = t_nom < s.t_d
    for v in INCREASE[1:]:
        assert s.metrics[(v, 1)].overshoot_pct < 0.1, v
        t, q1 = s.q(v, 1)
        np.testing.assert_array_equal(t, t_nom)
        dev1 = np.max(np.abs(q1 - q1_nom)[window])
        dev3 = np.max(np.abs(s.q(v, 3)[1] - q3_nom)[window])
        assert dev1 < 0.05, f"{v}: max |q1 - q1_nominal| = {dev1} rad"
        assert dev3 > 10 * dev1, f"{v}: joint 3 deviates {dev3} rad, joint 1 {dev1} rad"


def test_lambda_01_overshoot_stays_negligible_for_every_mass(study):
    """Fig. 6: with λ = 0.1 s the same mass errors leave no visible overshoot (measured ≤ 0.06 %)."""
    s = study("paper_fig6")
    for v in INCREASE:
        for j in JOINTS:
            assert s.metrics[(v, j)].overshoot_pct < 1.0, (v, j)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_variant_is_stable_and_rejects_the_load_disturbance(study, name):
    """Bounded, settled (inside the 2 % band) before the disturbance, back inside the band
    after it, and at the end of the run."""
    s = study(name)
    stop = s.runs[s.variants[0]].time[-1]
    for v in s.variants:
        for j in JOINTS:
            t, y = s.q(v, j)
            m = s.metrics[(v, j)]
            step = Q_REF[j - 1] - Q0[j - 1]
            band = 0.02 * abs(step)
            assert np.all(np.isfinite(y)) and np.max(np.abs(y - Q_REF[j - 1])) < 2.0, (v, j)   # rad
            assert m.settling_time_s < s.t_d, (v, j, m.settling_time_s)
            assert abs(m.steady_state_error) < band, (v, j, m.steady_state_error)
            assert math.isfinite(m.recovery_time_s) and s.t_d + m.recovery_time_s < stop, (v, j, m.recovery_time_s)
            assert abs(y[-1] - Q_REF[j - 1]) < band, (v, j, y[-1])
        assert s.metrics[(v, 1)].disturbance_peak > 0.02 * s.lam**2   # the disturbance did act on joint 1


@pytest.mark.parametrize("name", ["paper_fig5", "paper_fig6"])
def test_nominal_joint_1_disturbance_response_is_eq_23_with_pinocchios_inertia(study, name):
    """Computed torque with the exact model makes the loop q'' = u + A(q)⁻¹ e₁ d: the unit torque
    step on joint 1 is an acceleration step (A⁻¹)₁₁ on joint 1 (the yaw joint does not change
    A, and (A⁻¹)₂₁ = (A⁻¹)₃₁ = 0 for this arm), so q1 after t_d must be eq 23 with that amplitude,
    A from Pinocchio at q = q_ref. Measured: within 0.2 % (λ = 0.5) and 0.9 % (λ = 0.1, O(h/λ))
    of the peak."""
    pytest.importorskip("pinocchio")
    from reference.pinocchio_ref import PinocchioReference
    from robopid.robots import builtin_urdf_path, load_robot

    robot = load_robot("neuroarm3")
    ref = PinocchioReference(builtin_urdf_path("neuroarm3"), robot.joint_names, locked=robot.model.locked_joints)
    a_inv = np.linalg.inv(ref.inertia(np.array(Q_REF)))
    s = study(name)
    t, q1 = s.q("nominal", 1)
    y_pre = Q_REF[0] - s.metrics[("nominal", 1)].steady_state_error
    expected = y_pre + load_disturbance_step_response(s.lam, t, amplitude=a_inv[0, 0], t_step=s.t_d)
    peak = 0.906527 * s.lam**2 * a_inv[0, 0]
    after = t >= s.t_d
    error = np.max(np.abs(q1 - expected)[after]) / peak
    assert error < (0.01 if s.lam >= 0.5 else 0.015), f"{name}: max error {error:.3%} of the peak {peak:.4g} rad"
    for j in (2, 3):   # decoupled: joints 2 and 3 barely move
        assert abs(a_inv[j - 1, 0]) < 1e-9
        assert abs(s.metrics[("nominal", j)].disturbance_peak) < 1e-2 * peak


def test_settling_is_faster_at_lambda_01_for_every_joint_and_variant(study):
    """Measured 2 % settling: λ = 0.5: 3.9 … 9.2 s; λ = 0.1: 0.75 … 1.13 s."""
    slow, fast = study("paper_fig5"), study("paper_fig6")
    for v in INCREASE:
        for j in JOINTS:
            ts, tf = slow.metrics[(v, j)].settling_time_s, fast.metrics[(v, j)].settling_time_s
            assert tf < ts, (v, j, tf, ts)
            assert ts <= 9.5 and tf <= 1.5, (v, j, ts, tf)
