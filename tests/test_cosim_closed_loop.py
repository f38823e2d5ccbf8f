"""Closed loops through the co-simulation master (`robopid.cosim.simulate`) against closed forms.

What these tests show (issue 4, "What the tests must show"):

* the NeuroArm3 plant + controller FMUs (nominal masses) follow the analytic λ-loop step
  ``(λs/4 + 1)/(λs + 1)⁴`` per joint within 1 % of the step at h = 1 ms, the error halving with h
  (Gauss–Seidel: no hidden delay); Jacobi, which delays the feedthrough ``tau`` by one step,
  is measurably worse;
* a unit-inertia double integrator and the λ-PID law (two small test FMUs) give the
  load-disturbance response of eq 23 within 1 % of its peak, again O(h);
* Gauss–Seidel and Jacobi converge to the same trajectory as h → 0; a multi-rate run (controller
  every 2 base steps) is the single-rate run at the controller's rate;
* connection errors with the real FMUs name the entry; an FMU failing mid-run leaves the rows up
  to the failure in a results file;
* a third-party first-order-lag actuator FMU wired between ``controller.tau`` and ``plant.tau``.

Every simulation with the pythonfmu FMUs runs in its own Python process (fixture
``simulate_isolated``): pythonfmu 0.7 cannot safely instantiate an FMU again in one process.
Runs are cached per module, so each (λ, h, scheme) combination is simulated once.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from robopid.control.analysis import load_disturbance_step_response, reference_step_response
from robopid.cosim import Component, Connection, Constant, CouplingScheme, Experiment, Step, System, simulate
from robopid.cosim.errors import SystemCheckError
from robopid.results import read_results_csv, write_results_csv

pytestmark = pytest.mark.fmu

N = 3
Q0 = (0.0, math.pi / 4, 0.0)   # rad, the paper's start (q0[2] = π/4 avoids the singular position)
Q_REF = 1.0                    # rad, every joint
STEPS_H = (2e-3, 1e-3, 5e-4)   # s, communication steps, each half the previous one
HORIZON = {0.5: 6.0, 0.1: 1.5}  # s: 12 λ and 15 λ (the step response is within 1.8e-3, 2.1e-4 of its end)
Q_NAMES = [f"plant.q[{i}]" for i in range(1, N + 1)]


def _robot_system(fmus, lam, step_multiple=1):
    """Plant (nominal masses, q0 = Q0) + controller (λ), q, qd -> controller, tau -> plant."""
    components = [
        Component("plant", str(fmus["plant"]), parameters={f"q0[{i + 1}]": Q0[i] for i in range(N)}),
        Component("controller", str(fmus["controller"]), parameters={"lambda": lam}, step_multiple=step_multiple),
    ]
    connections = []
    for i in range(1, N + 1):
        connections += [Connection.between(f"plant.q[{i}]", f"controller.q[{i}]"),
                        Connection.between(f"plant.qd[{i}]", f"controller.qd[{i}]"),
                        Connection.between(f"controller.tau[{i}]", f"plant.tau[{i}]")]
    stimuli = {f"controller.q_ref[{i}]": Constant(Q_REF) for i in range(1, N + 1)}
    return System(components, connections, stimuli)


@pytest.fixture(scope="module")
def robot_run(neuroarm3_fmus, simulate_isolated):
    """``run(lam, h, scheme="gauss-seidel", multiple=1) -> Results`` (plant.q[i]), cached."""
    cache = {}

    def run(lam, h, scheme="gauss-seidel", multiple=1):
        key = (lam, h, scheme, multiple)
        if key not in cache:
            experiment = Experiment(0.0, HORIZON[lam], h, scheme=CouplingScheme(scheme))
            cache[key] = simulate_isolated(_robot_system(neuroarm3_fmus, lam, multiple), experiment, record=Q_NAMES)
        return cache[key]

    return run


def _analytic(lam, t, i):
    """Joint i (0-based) from rest at Q0[i] to Q_REF: q0 + A (λs/4 + 1)/(λs + 1)⁴ step."""
    return Q0[i] + reference_step_response(lam, t, amplitude=Q_REF - Q0[i])


def _relative_errors(results, lam):
    """max_t |q_i - analytic_i| / |step_i| per joint, shape (3,)."""
    return np.array([np.max(np.abs(results[Q_NAMES[i]] - _analytic(lam, results.time, i))) / abs(Q_REF - Q0[i])
                     for i in range(N)])


# --- 1. the robot loop is the analytic λ-loop: no hidden delay ---------------------------------

@pytest.mark.parametrize("lam", [0.5, 0.1])
def test_nominal_robot_loop_is_the_analytic_step_response_and_converges_linearly(robot_run, lam):
    """Computed torque with the exact nominal model turns the robot into q'' = u per joint, so
    each joint must follow (λs/4 + 1)/(λs + 1)⁴. Sampling with a zero-order hold costs O(h)
    (measured: λ = 0.5: 1.7e-3, 8.5e-4, 4.3e-4 of the step; λ = 0.1: 7.8e-3, 3.9e-3, 1.95e-3,
    ≈ 0.39 h/λ, as on the ideal double integrator). A hidden step of delay would also be O(h)
    but larger (next test); the exact no-delay proof is
    `test_double_integrator_loop_is_the_exact_sampled_loop_no_delay`."""
    errors = np.array([_relative_errors(robot_run(lam, h), lam) for h in STEPS_H])   # (h, joint)
    assert np.all(errors[1] < 0.01), f"λ = {lam}: error at h = 1 ms {errors[1]} of the step, expected < 1 %"
    ratios = errors[:-1] / errors[1:]
    assert np.all(ratios >= 1.8), f"λ = {lam}: error ratios per halving of h {ratios}, expected ≥ 1.8 (O(h))"


@pytest.mark.parametrize("lam", [0.5, 0.1])
def test_jacobi_one_step_delay_makes_the_error_larger(robot_run, lam):
    """Under Jacobi the controller's feedthrough ``tau`` is read before its inputs change, i.e.
    it acts one step late. That extra delay is what Gauss–Seidel avoids: the error against the
    analytic response is larger (measured at h = 1 ms, worst joint: λ = 0.5: 2.9e-3 vs 8.5e-4
    of the step, λ = 0.1: 8.1e-3 vs 3.9e-3)."""
    gs = _relative_errors(robot_run(lam, 1e-3), lam)
    jacobi = _relative_errors(robot_run(lam, 1e-3, "jacobi"), lam)
    assert np.all(jacobi > 1.2 * gs), f"λ = {lam}: Jacobi errors {jacobi} vs Gauss–Seidel {gs}"
    assert jacobi.max() > 1.8 * gs.max()


# --- 2. unit-inertia double integrator: the load-disturbance response of eq 23 -----------------

DI_LAM, DI_TD, DI_STOP = 0.5, 1.0, 6.0   # s: λ, disturbance time, horizon of the double-integrator loop
DI_Q_REF = (0.0, 1.0, 0.5)              # rad, set points per joint
DI_DIST = (1.0, 0.0, -2.0)              # rad/s² (= N.m on unit inertia), disturbance steps from DI_TD


@pytest.fixture(scope="module")
def dint_run(test_fmu_dir, simulate_isolated):
    """``run(h, scheme="gauss-seidel") -> Results``: UnitDoubleIntegrator + LambdaPidAccel, cached."""
    components = [Component("plant", str(test_fmu_dir / "UnitDoubleIntegrator.fmu")),
                  Component("controller", str(test_fmu_dir / "LambdaPidAccel.fmu"), parameters={"lambda": DI_LAM})]
    connections = []
    for i in range(1, N + 1):
        connections += [Connection.between(f"plant.q[{i}]", f"controller.q[{i}]"),
                        Connection.between(f"controller.tau[{i}]", f"plant.tau[{i}]")]
    stimuli = {f"controller.q_ref[{i}]": Constant(DI_Q_REF[i - 1]) for i in range(1, N + 1)}
    stimuli.update({f"plant.tau_dist[{i}]": Step(time_s=DI_TD, before=0.0, after=DI_DIST[i - 1])
                    for i in range(1, N + 1) if DI_DIST[i - 1]})
    system = System(components, connections, stimuli)
    cache = {}

    def run(h, scheme="gauss-seidel"):
        if (h, scheme) not in cache:
            cache[(h, scheme)] = simulate_isolated(system, Experiment(0.0, DI_STOP, h, scheme=CouplingScheme(scheme)),
                                                   record=Q_NAMES)
        return cache[(h, scheme)]

    return run


def test_double_integrator_gives_the_load_disturbance_response_of_eq_23(dint_run):
    """Design: the robot FMUs cannot give eq 23 exactly (the torque disturbance is divided by a
    configuration-dependent inertia), so two test FMUs make the paper's ideal loop of eqs 14-16:
    ``UnitDoubleIntegrator`` (q'' = tau + tau_dist, exact per step: a torque *is* an acceleration)
    and ``LambdaPidAccel`` (robopid's discrete λ-PID law alone, ``tau = u``). Both use the robot
    FMUs' variable names, so the wiring is the paper scenario's. The loop is linear, so three
    joints check three things at once, each against a closed form of `robopid.control.analysis`:

    * joint 1: q_ref = 0, unit disturbance from t_d: q = load_disturbance_step_response (eq 23);
    * joint 2: set-point step to 1 rad at t = 0: the reference response;
    * joint 3: set point 0.5 rad and a disturbance of −2 from t_d: their superposition.

    Measured max error at h = 2, 1, 0.5 ms, joint 1: 8.3e-4, 4.1e-4, 2.1e-4 rad, i.e. 0.18 % of
    the peak 0.9065 λ² = 0.2266 rad at h = 1 ms.
    """
    lam, td = DI_LAM, DI_TD

    def references(t):
        return [load_disturbance_step_response(lam, t, amplitude=DI_DIST[0], t_step=td),
                reference_step_response(lam, t, amplitude=DI_Q_REF[1]),
                reference_step_response(lam, t, amplitude=DI_Q_REF[2])
                + load_disturbance_step_response(lam, t, amplitude=DI_DIST[2], t_step=td)]

    peak = 0.906527 * lam**2   # of eq 23 per unit disturbance
    scales = [peak, 1.0, 0.5 + 2 * peak]  # peak of each closed form (bound)
    errors = []
    for h in STEPS_H:
        res = dint_run(h)
        refs = references(res.time)
        assert abs(np.max(np.abs(refs[0])) - peak) < 1e-3 * lam**2   # the grid sees the peak
        errors.append([np.max(np.abs(res[Q_NAMES[i]] - refs[i])) / scales[i] for i in range(N)])
    errors = np.array(errors)
    assert np.all(errors[1] < 0.01), f"errors at h = 1 ms {errors[1]} (relative to the peak), expected < 1 %"
    ratios = errors[:-1] / errors[1:]
    assert np.all(ratios >= 1.8), f"error ratios per halving of h {ratios}, expected ≥ 1.8"


def _sampled_loop(h, n_steps, q_ref, dist):
    """The exact sampled-data loop, built here independently: the double integrator and the
    continuous λ-PID of eq 13 (gains of eq 25) each discretised with a zero-order hold by
    `scipy.signal.cont2discrete`; at t_k the plant's q_k gives u_k (direct feedthrough), both
    advance with u_k + d_k held. Returns q_k, shape (n_steps + 1,)."""
    from scipy.signal import cont2discrete

    lam = DI_LAM
    kp, ki, kd, tf = 1 / lam**2, 1 / (4 * lam**3), 1.5 / lam, lam / 4
    # controller state (q_f, z), inputs (q, q_ref): Tf q_f' = q - q_f, z' = q_ref - q_f,
    # u = -kp q_f - kd (q - q_f)/Tf + ki z
    ac = np.array([[-1 / tf, 0.0], [-1.0, 0.0]])
    bc = np.array([[1 / tf, 0.0], [0.0, 1.0]])
    cc = np.array([[-kp + kd / tf, ki]])
    dc = np.array([[-kd / tf, 0.0]])
    adc, bdc, _, _, _ = cont2discrete((ac, bc, cc, dc), h, method="zoh")
    ap, bp, _, _, _ = cont2discrete((np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]),
                                     np.eye(2), np.zeros((2, 1))), h, method="zoh")
    x, xc = np.zeros(2), np.zeros(2)          # at rest at 0, controller bumpless (q_f = 0, z = 0)
    out = np.empty(n_steps + 1)
    for k in range(n_steps + 1):
        out[k] = x[0]
        w = np.array([x[0], q_ref])
        u = (cc @ xc + dc @ w)[0]
        d = dist if k * h >= DI_TD else 0.0
        x = ap @ x + bp[:, 0] * (u + d)
        xc = adc @ xc + bdc @ w
    return out


def test_double_integrator_loop_is_the_exact_sampled_loop_no_delay(dint_run):
    """The sharpest no-delay check: through the master (Gauss–Seidel) the loop is the sampled
    loop with *no* step of delay anywhere, to rounding (measured ≤ 1.2e-14 rad over 6000 steps);
    under Jacobi (one step of delay on the controller's feedthrough) it is not (≈ 1e-3 rad)."""
    h = 1e-3
    gs, jacobi = dint_run(h), dint_run(h, "jacobi")
    n_steps = len(gs.time) - 1
    for i in range(N):
        expected = _sampled_loop(h, n_steps, DI_Q_REF[i], DI_DIST[i])
        gs_error = np.max(np.abs(gs[Q_NAMES[i]] - expected))
        jacobi_error = np.max(np.abs(jacobi[Q_NAMES[i]] - expected))
        assert gs_error < 1e-10, (Q_NAMES[i], gs_error)
        assert jacobi_error > 1e-4, (Q_NAMES[i], jacobi_error)


# --- 4. schemes, multi-rate, checks, failures ----------------------------------------------------

def test_gauss_seidel_and_jacobi_converge_to_the_same_trajectory(robot_run):
    """Both schemes approximate the same continuous loop: their difference is O(h)
    (measured max |q_GS − q_J| over the joints: 6.3e-3, 3.1e-3, 1.6e-3 rad at h = 2, 1, 0.5 ms)."""
    lam = 0.5
    diffs = []
    for h in STEPS_H:
        gs, jacobi = robot_run(lam, h), robot_run(lam, h, "jacobi")
        np.testing.assert_array_equal(gs.time, jacobi.time)
        diffs.append(max(np.max(np.abs(gs[n] - jacobi[n])) for n in Q_NAMES))
    diffs = np.array(diffs)
    assert diffs[-1] < 2.5e-3, f"max |q_GS - q_J| at h = 0.5 ms: {diffs[-1]} rad"
    ratios = diffs[:-1] / diffs[1:]
    assert np.all(ratios >= 1.8), f"GS-Jacobi differences {diffs} rad, ratios {ratios}, expected ≥ 1.8"


def test_multi_rate_controller_every_two_steps_is_the_single_rate_loop_at_its_rate(robot_run):
    """Controller with ``step_multiple = 2`` at h = 1 ms: its tau is held over 2 ms, so at the
    controller's points (every 2 ms) the plant must be where the single-rate loop at h = 2 ms
    puts it (the plant's RK4 substeps are 1 ms in both cases; measured: bitwise equal),
    and close to the 1 ms single-rate loop (both are O(h) from the analytic response)."""
    lam = 0.5
    multi = robot_run(lam, 1e-3, multiple=2)
    single_2ms = robot_run(lam, 2e-3)
    single_1ms = robot_run(lam, 1e-3)
    assert len(multi.time) == len(single_1ms.time) == 2 * len(single_2ms.time) - 1
    np.testing.assert_allclose(multi.time[::2], single_2ms.time, rtol=0, atol=1e-12)
    for name in Q_NAMES:
        np.testing.assert_allclose(multi[name][::2], single_2ms[name], rtol=0, atol=1e-9, err_msg=name)
        assert np.max(np.abs(multi[name] - single_1ms[name])) < 2e-3, name
    # and it is still the analytic loop within 1 % (the 2 ms sampling error)
    assert np.all(_relative_errors(multi, lam) < 0.01)


@pytest.mark.parametrize("connection, expected", [
    (("plant.qq[1]", "controller.q[1]"), ["connection 0 (plant.qq[1] -> controller.q[1])", "no variable 'qq[1]'",
                                          "did you mean 'q[1]'"]),
    (("controller.q_ref[2]", "plant.tau[2]"), ["connection 0 (controller.q_ref[2] -> plant.tau[2])",
                                               "causality 'input', expected 'output'"]),
    (("controller.tau[1]", "plant.q[1]"), ["connection 0 (controller.tau[1] -> plant.q[1])",
                                           "destination plant.q[1] has causality 'output', expected 'input'"]),
    (("gain.count_out", "plant.tau_dist[1]"), ["connection 0 (gain.count_out -> plant.tau_dist[1])",
                                               "type mismatch", "Integer", "Real"]),
    (("plant.qd[3]", "controller.q[3]"), ["connection 0 (plant.qd[3] -> controller.q[3])", "unit mismatch",
                                          "'rad/s'", "'rad'"]),
], ids=["unknown-variable", "source-not-output", "destination-not-input", "type-mismatch", "unit-mismatch"])
def test_connection_errors_with_the_real_fmus_name_the_entry(neuroarm3_fmus, test_fmu_dir, connection, expected):
    """Checked before anything is instantiated (so this runs in-process). The Integer output
    comes from the master's test FMU ``CosimGain`` (the robot FMUs have Real inputs/outputs only)."""
    components = [Component("plant", str(neuroarm3_fmus["plant"])),
                  Component("controller", str(neuroarm3_fmus["controller"])),
                  Component("gain", str(test_fmu_dir / "CosimGain.fmu"))]
    system = System(components, [Connection.between(*connection)], {})
    with pytest.raises(SystemCheckError) as info:
        simulate(system, Experiment(0.0, 0.01, 1e-3))
    for text in expected:
        assert text in str(info.value)


BAD_CONNECTION_SCENARIO = """
[scenario]
name = "bad_connection"
connect_by_name = false
[components.plant]
fmu = "{plant}"
[components.controller]
fmu = "{controller}"
[components.gain]
fmu = "{gain}"
[[connections]]
from = "{source}"
to = "{target}"
[experiment]
stop = 0.01
step = 0.001
"""


def _bad_scenario(tmp_path, neuroarm3_fmus, test_fmu_dir, source, target):
    from robopid.scenario import load_scenario, resolve_scenario

    path = tmp_path / "bad_connection.toml"
    path.write_text(BAD_CONNECTION_SCENARIO.format(plant=neuroarm3_fmus["plant"],
                                                   controller=neuroarm3_fmus["controller"],
                                                   gain=test_fmu_dir / "CosimGain.fmu", source=source, target=target))
    return path, lambda: resolve_scenario(load_scenario(path))


@pytest.mark.parametrize("source, target, expected", [
    ("plant.qq", "controller.q", ["connections[1].from", "no variable 'qq'", "did you mean 'q'"]),
    ("controller.tau", "plant.q", ["connections[1].to", "plant.q[1] has causality output; expected input"]),
], ids=["unknown-variable", "wrong-causality"])
def test_scenario_connection_errors_name_the_file_entry(neuroarm3_fmus, test_fmu_dir, tmp_path, source, target,
                                                        expected):
    """In a scenario file the same errors are found at validation and name the file's entry."""
    from robopid.scenario import ScenarioError

    path, resolve = _bad_scenario(tmp_path, neuroarm3_fmus, test_fmu_dir, source, target)
    with pytest.raises(ScenarioError) as info:
        resolve()
    assert str(path) in str(info.value)
    for text in expected:
        assert text in str(info.value)


@pytest.mark.parametrize("source, target, expected", [
    ("gain.count_out", "plant.tau_dist[1]", "type mismatch"),
    ("plant.qd", "controller.q", "unit mismatch"),
], ids=["type-mismatch", "unit-mismatch"])
def test_scenario_validation_reports_type_and_unit_mismatches(neuroarm3_fmus, test_fmu_dir, tmp_path, source,
                                                              target, expected):
    from robopid.scenario import ScenarioError

    _, resolve = _bad_scenario(tmp_path, neuroarm3_fmus, test_fmu_dir, source, target)
    with pytest.raises(ScenarioError) as info:
        resolve()
    assert "connections[1]" in str(info.value) and expected in str(info.value)


def test_unit_mismatch_is_accepted_with_an_explicit_gain(neuroarm3_fmus):
    """The unit check is about *declared* units: a given gain states the conversion."""
    components = [Component("plant", str(neuroarm3_fmus["plant"])),
                  Component("controller", str(neuroarm3_fmus["controller"]))]
    bad = System(components, [Connection.between("plant.qd[3]", "controller.q[3]"),
                              Connection.between("plant.q[1]", "controller.qd[1]", gain=1.0)], {})
    with pytest.raises(SystemCheckError) as info:
        simulate(bad, Experiment(0.0, 0.01, 1e-3))
    assert "connection 0 (plant.qd[3] -> controller.q[3])" in str(info.value)
    assert "connection 1" not in str(info.value)


def test_plant_failing_mid_run_leaves_the_rows_up_to_the_failure(neuroarm3_fmus, simulate_isolated, tmp_path):
    """A 1e308 N.m disturbance from t = 50 ms: the plant refuses it at ``fmi2SetReal`` with
    ``fmi2Error`` (status shim; the value is not stored). The error names the FMU, the call, the time and carries
    the FMU's own log message; its partial results, written with `write_results_csv`, hold the
    complete rows t = 0 … 0.049 s (a row is recorded once all inputs at its time are set)."""
    system = _robot_system(neuroarm3_fmus, 0.5)
    stimuli = dict(system.stimulus_list())
    stimuli["plant.tau_dist[1]"] = Step(time_s=0.05, before=0.0, after=1e308)
    system = System(system.components, system.connections, stimuli)
    names = Q_NAMES + ["plant.tau_dist[1]", "controller.tau[1]"]
    with pytest.raises(Exception) as info:
        simulate_isolated(system, Experiment(0.0, 0.2, 1e-3), record=names)
    err = info.value
    assert type(err).__name__ == "IsolatedRunError", err
    assert err.kind == "CosimError"
    assert (err.component, err.function) == ("plant", "fmi2SetReal")
    assert err.time_s == pytest.approx(0.05, abs=1e-12)
    assert "plant" in err.message and "1e+308" in err.message   # the FMU's own log names the value
    path = tmp_path / "results.csv"
    write_results_csv(path, {"failed": err.partial_results})
    rows = read_results_csv(path)["failed"]
    np.testing.assert_allclose(rows.time, np.arange(50) * 1e-3, rtol=0, atol=1e-12)
    assert np.all(rows["plant.tau_dist[1]"] == 0.0)
    for name in Q_NAMES:   # rows before the failure are the normal loop, finite and near q0
        assert np.all(np.isfinite(rows[name]))
        np.testing.assert_allclose(rows[name], rows[name][0], atol=1e-3)


FAILING_SCENARIO = """
[scenario]
name = "blowup"
[components.plant]
fmu = "{plant}"
[components.controller]
fmu = "{controller}"
[[stimuli]]
target = "plant.tau_dist[1]"
kind = "step"
time = 0.05
after = 1.0e308
[experiment]
stop = 0.2
step = 0.001
[record]
variables = ["plant.q", "plant.tau_dist"]
"""


def test_scenario_run_with_a_failing_fmu_reports_it_and_keeps_the_rows(neuroarm3_fmus, tmp_path):
    """The same failure through `robopid.runs.run_scenario` (what ``robopid run`` does): the
    variant's failure names the FMU, the call and the time, and the rows recorded up to the
    failure are in the report's ``partial_csv``."""
    from robopid.runs import run_scenario

    path = tmp_path / "blowup.toml"
    path.write_text(FAILING_SCENARIO.format(**neuroarm3_fmus))
    report = run_scenario(path, tmp_path / "out", progress=False)
    assert report.exit_code == 1 and list(report.failures) == ["nominal"]
    message = report.failures["nominal"]
    for text in ("CosimError", "t = 0.05 s", "'plant'", "fmi2SetReal", "1e+308"):
        assert text in message, text
    assert "FAILED" in report.summary_md.read_text()
    partial = getattr(report, "partial_csv", None)
    assert partial is not None and Path(partial).is_file(), "no file with the rows up to the failure"
    rows = read_results_csv(partial)["nominal"]
    np.testing.assert_allclose(rows.time, np.arange(50) * 1e-3, rtol=0, atol=1e-12)  # the complete rows
    assert np.all(rows["plant.tau_dist[1]"] == 0.0)


# --- 5. a third-party FMU in the loop: first-order-lag actuator ----------------------------------

LAG_SCENARIO = """
[scenario]
name = "actuator_lag"
description = "controller.tau -> first-order lag -> plant.tau"

[components.plant]
fmu = "{plant}"
[components.plant.parameters]
q0 = [0.0, 0.7853981633974483, 0.0]

[components.controller]
fmu = "{controller}"
[components.controller.parameters]
lambda = 0.5

[components.actuator]
fmu = "{lag}"
[components.actuator.parameters]
time_constant = 0.02

# q, qd: plant -> controller by name; tau goes through the actuator
[[connections]]
from = "controller.tau"
to = "actuator.tau_in"

[[connections]]
from = "actuator.tau_out"
to = "plant.tau"

[[stimuli]]
target = "controller.q_ref"
kind = "constant"
value = [1.0, 1.0, 1.0]

[experiment]
stop = 6.0
step = 0.001

[record]
variables = ["plant.q", "plant.tau", "actuator.tau_out", "controller.tau"]

[sweep]
parameter = "actuator.time_constant"
values = [1.0e-4, 0.02]
labels = ["T=0.1ms", "T=20ms"]
"""


def test_third_party_lag_actuator_between_controller_and_plant(neuroarm3_fmus, test_fmu_dir, robot_run,
                                                               simulate_isolated, tmp_path):
    """``ActuatorLag`` (a pythonfmu FMU written for this test, exact discretisation of
    T tau_out' = tau_in − tau_out) wired through the scenario's connection list. Its output is
    a state (no feedthrough), so even a tiny T adds one step of delay on the torque path: with
    T = 0.1 ms (e^(−h/T) = 4.5e-5) the loop is the direct loop with tau one step late (measured:
    max 2.1e-3 rad from the direct connection at h = 1 ms). With T = 20 ms the loop deviates more
    (up to 2.4e-2 rad on joint 3) but still converges to q_ref."""
    from robopid.scenario import load_scenario, resolve_scenario
    from robopid.runs import build_system

    path = tmp_path / "actuator_lag.toml"
    path.write_text(LAG_SCENARIO.format(plant=neuroarm3_fmus["plant"], controller=neuroarm3_fmus["controller"],
                                        lag=test_fmu_dir / "ActuatorLag.fmu"))
    resolved = resolve_scenario(load_scenario(path))
    wired = {(c.source, c.destination) for c in resolved.connections}
    for i in range(1, N + 1):
        assert (f"controller.tau[{i}]", f"actuator.tau_in[{i}]") in wired
        assert (f"actuator.tau_out[{i}]", f"plant.tau[{i}]") in wired
        assert (f"plant.q[{i}]", f"controller.q[{i}]") in wired          # by name
        assert not any(t == f"plant.tau[{i}]" and s.startswith("controller.") for s, t in wired)
    runs = {}
    for label in ("T=0.1ms", "T=20ms"):
        system, experiment = build_system(resolved, label)
        runs[label] = simulate_isolated(system, experiment, record=list(resolved.record))
    direct = robot_run(0.5, 1e-3)
    fast, slow = runs["T=0.1ms"], runs["T=20ms"]
    np.testing.assert_allclose(fast.time, direct.time, rtol=0, atol=1e-12)
    k4 = np.searchsorted(fast.time, 4.0)
    for i, name in enumerate(Q_NAMES):
        step = Q_REF - Q0[i]
        for res in (fast, slow):   # converges to the set point (the analytic loop is 1.8e-3 of the step
            end_error = abs(res[name][-1] - Q_REF) / step          # short at 12 λ, 3.5e-2 at 8 λ)
            assert end_error < 5e-3, (name, end_error)
            assert end_error < 0.2 * abs(res[name][k4] - Q_REF) / step, name
            assert np.max(res[name]) < Q_REF + 0.05 * step        # bounded, no large overshoot
        fast_dev = np.max(np.abs(fast[name] - direct[name]))
        assert fast_dev < 5e-3, (name, fast_dev)
        assert np.max(np.abs(slow[name] - direct[name])) > fast_dev, name
    # the actuator really is in the path: plant.tau = tau_out, the exact lag of controller.tau
    # (a row at t_k holds the outputs at t_k and the inputs applied over [t_k, t_k+1))
    a = math.exp(-1e-3 / 0.02)
    for i in range(1, N + 1):
        tau_in, tau_out = slow[f"controller.tau[{i}]"], slow[f"actuator.tau_out[{i}]"]
        np.testing.assert_array_equal(slow[f"plant.tau[{i}]"], tau_out)
        expected = tau_in[:-1] + (tau_out[:-1] - tau_in[:-1]) * a
        np.testing.assert_allclose(tau_out[1:], expected, rtol=0, atol=1e-12 * np.max(np.abs(tau_in)))
        assert np.max(np.abs(tau_out - tau_in)) > 1e-3     # and the lag is visible
