"""The co-simulation master against small pythonfmu test FMUs (tests/fmus_src).

CosimIntegrator: x_{k+1} = x_k + h*u_k (no feedthrough; fails when a step starts after fail_time).
CosimGain: y = k*u (direct feedthrough, evaluated whenever y is read).
Every expected sequence below is computed here by hand from those two definitions.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from robopid.cosim import (
    AlgebraicLoopError,
    Component,
    Connection,
    Constant,
    CosimError,
    CouplingScheme,
    Experiment,
    GaussianNoise,
    Ramp,
    Step,
    System,
    SystemCheckError,
    simulate,
)
from robopid.cosim.fmu import FmiCallFailed, FmuInstance, load_fmu

pytestmark = pytest.mark.fmu

GS, JACOBI = CouplingScheme.GAUSS_SEIDEL, CouplingScheme.JACOBI


@pytest.fixture(scope="module")
def integrator(test_fmu_dir):
    return test_fmu_dir / "CosimIntegrator.fmu"


@pytest.fixture(scope="module")
def gain(test_fmu_dir):
    return test_fmu_dir / "CosimGain.fmu"


def closed_loop(integrator, gain, a, x0=1.0, **integrator_kw):
    """x' = -a x with the feedback through the feedthrough gain: integ.x -> gain.u, gain.y -> integ.u."""
    return System(
        [
            Component("integ", integrator, parameters={"x0": x0}, **integrator_kw),
            Component("gain", gain, parameters={"k": -a}),
        ],
        [Connection.between("integ.x", "gain.u"), Connection.between("gain.y", "integ.u")],
    )


def test_test_fmus_pass_fmpy_validation(integrator, gain):
    assert validate_fmu(str(integrator)) == []
    assert validate_fmu(str(gain)) == []


def test_model_description_mapping(integrator, gain):
    d = load_fmu(integrator)
    assert d.variables["x"].unit == "m"
    assert d.variables["u"].unit == "m/s"  # from declaredType="Velocity"
    assert d.variables["u"].causality == "input" and d.variables["steps"].type == "Integer"
    assert d.feedthrough_inputs("x") == ()
    assert load_fmu(gain).feedthrough_inputs("y") == ("u", "enable")
    assert load_fmu(gain).feedthrough_inputs("count_out") == ("count_in",)
    assert load_fmu(integrator) is d  # extracted once per file


def test_gauss_seidel_closed_loop_has_no_delay(integrator, gain):
    a, h, n = 2.0, 0.01, 100
    r = simulate(closed_loop(integrator, gain, a), Experiment(0.0, n * h, h, GS))
    k = np.arange(n + 1)
    np.testing.assert_allclose(r.time, k * h, rtol=0, atol=1e-15)
    np.testing.assert_allclose(r["integ.x"], (1.0 - a * h) ** k, rtol=1e-13)
    np.testing.assert_allclose(r["gain.y"], -a * (1.0 - a * h) ** k, rtol=1e-13)  # y(t_k) = -a x(t_k)
    np.testing.assert_array_equal(r["integ.steps"], k)


def test_jacobi_closed_loop_has_one_step_delay(integrator, gain):
    a, h, n = 2.0, 0.01, 50
    r = simulate(closed_loop(integrator, gain, a), Experiment(0.0, n * h, h, JACOBI))
    # Jacobi: integ steps over [t_k, t_k+1) with y read after the gain's previous step, i.e.
    # y_k = -a x_{k-1} (x_{-1} = x_0, the initialization propagates x0 to the gain).
    x = [1.0, 1.0]  # x_{-1}, x_0
    for _ in range(n):
        x.append(x[-1] - a * h * x[-2])
    np.testing.assert_allclose(r["integ.x"], x[1:], rtol=1e-13)
    np.testing.assert_allclose(r["gain.y"], -a * np.array(x[:-1]), rtol=1e-13)
    assert abs(r["integ.x"][-1] - (1 - a * h) ** n) > 1e-4  # and it really differs from GS


def test_schemes_coincide_without_feedthrough(integrator):
    # Two integrators in a loop, x1' = x2, x2' = -x1 (units m vs m/s adapted by an explicit gain).
    h, n = 0.05, 40
    system = System(
        [
            Component("i1", integrator, parameters={"x0": 1.0}),
            Component("i2", integrator, parameters={"x0": 0.0}),
        ],
        [Connection.between("i2.x", "i1.u", gain=1.0), Connection.between("i1.x", "i2.u", gain=-1.0)],
    )
    x1, x2 = [1.0], [0.0]
    for _ in range(n):  # both use the values at t_k
        x1_k, x2_k = x1[-1], x2[-1]
        x1.append(x1_k + h * x2_k)
        x2.append(x2_k - h * x1_k)
    for scheme in (GS, JACOBI):
        r = simulate(system, Experiment(0.0, n * h, h, scheme), record=["i1.x", "i2.x"])
        np.testing.assert_allclose(r["i1.x"], x1, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(r["i2.x"], x2, rtol=1e-13, atol=1e-15)


def test_connection_gain_and_offset(integrator, gain):
    # gain.u = 2 * integ.x + 0.5 with integ.x = x0 constant (u = 0, unconnected)
    system = System(
        [Component("integ", integrator, parameters={"x0": 3.0}), Component("gain", gain, parameters={"k": 10.0})],
        [Connection.between("integ.x", "gain.u", gain=2.0, offset=0.5)],
    )
    r = simulate(system, Experiment(0.0, 0.1, 0.01), record=["gain.u", "gain.y"])
    np.testing.assert_allclose(r["gain.u"], 6.5)
    np.testing.assert_allclose(r["gain.y"], 65.0)


def test_multi_rate_holds_inputs_and_outputs(integrator, gain):
    # slow integrator (every 3 base steps, u = ramp t) feeds a fast gain.
    h, n, m = 0.1, 10, 3
    system = System(
        [
            Component("slow", integrator, parameters={"x0": 0.0}, step_multiple=m),
            Component("fast", gain, parameters={"k": 2.0}),
        ],
        [Connection.between("slow.x", "fast.u")],
        stimuli={"slow.u": Ramp(slope=1.0)},
    )
    r = simulate(system, Experiment(0.0, n * h, h), record=["slow.x", "slow.u", "fast.y", "slow.steps"])
    # slow steps at k = 0, 3, 6, 9 with sizes 3h, 3h, 3h, 1h (the last one shortened to stop)
    # and input u = t_k sampled only there.
    x_at = {0: 0.0}
    for k, size in ((0, 3), (3, 3), (6, 3), (9, 1)):
        x_at[k + size] = x_at[k] + size * h * (k * h)
    expected_x = [x_at[max(j for j in x_at if j <= k and (j % m == 0 or j == n))] for k in range(n + 1)]
    expected_u = [h * (k - k % m) if k < n else h * n for k in range(n + 1)]
    np.testing.assert_allclose(r["slow.x"], expected_x, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(r["fast.y"], 2.0 * np.array(expected_x), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(r["slow.u"], expected_u, rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(r["slow.steps"], [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 4])


def test_multi_rate_component_holds_inputs_fed_by_a_fast_one(integrator, gain):
    # fast integrator x = t (u = 1) feeds a gain that communicates every 2 base steps.
    h, n = 0.1, 6
    system = System(
        [Component("clock", integrator), Component("slowgain", gain, parameters={"k": 3.0}, step_multiple=2)],
        [Connection.between("clock.x", "slowgain.u", gain=1.0)],
        stimuli={"clock.u": Constant(1.0)},
    )
    for scheme in (GS, JACOBI):
        r = simulate(system, Experiment(0.0, n * h, h, scheme), record=["clock.x", "slowgain.u", "slowgain.y"])
        held = h * np.array([0, 0, 2, 2, 4, 4, 6])  # the input is set at k = 0, 2, 4 and at the end
        np.testing.assert_allclose(r["clock.x"], h * np.arange(n + 1), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(r["slowgain.u"], held, rtol=1e-13, atol=1e-15)
        if scheme is GS:  # feedthrough output re-evaluated at its communication points
            np.testing.assert_allclose(r["slowgain.y"], 3.0 * held, rtol=1e-13, atol=1e-15)


def test_algebraic_loop_is_reported_with_both_gains(gain):
    system = System(
        [Component("ga", gain), Component("gb", gain)],
        [Connection.between("ga.y", "gb.u", gain=1.0), Connection.between("gb.y", "ga.u", gain=1.0)],
    )
    with pytest.raises(AlgebraicLoopError) as info:
        simulate(system, Experiment(0.0, 0.1, 0.01, GS))
    assert set(info.value.cycle) == {"ga.y", "gb.u", "gb.y", "ga.u"}
    assert "ga.y" in str(info.value) and "gb.y" in str(info.value)
    # Jacobi breaks the loop with its one-step delay: y_a(k) = k_a k_b y_a(k-2) ... just runs.
    r = simulate(system, Experiment(0.0, 0.1, 0.01, JACOBI), record=["ga.y"])
    assert len(r) == 11


def test_connection_checks_report_every_problem(integrator, gain):
    system = System(
        [Component("integ", integrator), Component("gain", gain), Component("i2", integrator)],
        [
            Connection.between("integ.nope", "gain.u"),  # 0 unknown variable
            Connection.between("gain.k", "integ.u", gain=1.0),  # 1 source is a parameter
            Connection.between("integ.x", "gain.y"),  # 2 destination is an output (+ unit m vs m/s)
            Connection.between("integ.steps", "gain.u"),  # 3 Integer -> Real
            Connection.between("integ.x", "i2.u"),  # 4 m -> m/s without gain
            Connection.between("ghost.x", "gain.u"),  # 5 unknown component
        ],
    )
    with pytest.raises(SystemCheckError) as info:
        simulate(system, Experiment(0.0, 0.1, 0.01))
    problems = info.value.problems
    text = "\n".join(problems)
    assert "connection 0 (integ.nope -> gain.u)" in text and "no variable 'nope'" in text
    assert any("connection 1" in p and "causality 'parameter'" in p for p in problems)
    assert any("connection 2" in p and "causality 'output', expected 'input'" in p for p in problems)
    assert any("connection 3" in p and "type mismatch" in p and "Integer" in p for p in problems)
    assert any("connection 4" in p and "unit mismatch" in p and "'m'" in p and "'m/s'" in p for p in problems)
    assert any("connection 5" in p and "unknown component 'ghost'" in p for p in problems)
    assert any("already driven" in p for p in problems)  # gain.u driven by 0, 3 and 5


def test_parameter_and_record_checks(integrator):
    system = System([Component("integ", integrator, parameters={"x1": 1.0, "x": 2.0}, start_values={"steps": 3})])
    with pytest.raises(SystemCheckError) as info:
        simulate(system, Experiment(0.0, 0.1, 0.01), record=["integ.y", "nodot"])
    text = "\n".join(info.value.problems)
    assert "parameter 'x1': no such variable" in text
    assert "parameter 'x': causality is output, expected parameter" in text
    assert "start value 'steps': cannot be set" in text and "initial calculated" in text
    assert "recorded 'integ.y'" in text and "'nodot'" in text


def test_stimuli_drive_unconnected_input(integrator):
    h, n = 0.01, 100
    system = System(
        [Component("integ", integrator)],
        stimuli={"integ.u": [Step(0.3, 0.0, 2.0), Constant(0.5)]},  # summed
    )
    r = simulate(system, Experiment(0.0, n * h, h), record=["integ.x", "integ.u"])
    t = np.arange(n + 1) * h
    u = np.where(t >= 0.3, 2.0, 0.0) + 0.5
    np.testing.assert_allclose(r["integ.u"], u)
    np.testing.assert_allclose(r["integ.x"], np.concatenate([[0.0], np.cumsum(h * u[:-1])]), rtol=1e-12)


def test_noise_is_added_to_the_connection_and_reproducible(integrator, gain):
    noise = GaussianNoise(std=0.1, cutoff_hz=5.0, seed=42)

    def run(seed):
        system = System(
            [Component("integ", integrator, parameters={"x0": 1.0}), Component("gain", gain, parameters={"k": 1.0})],
            [Connection.between("integ.x", "gain.u")],
            stimuli={"gain.u": GaussianNoise(std=0.1, cutoff_hz=5.0, seed=seed)},
        )
        return simulate(system, Experiment(0.0, 1.0, 0.01), record=["gain.u"])

    r1, r2, r3 = run(42), run(42), run(7)
    expected = 1.0 + noise.sample(np.arange(101) * 0.01, 0.01)
    np.testing.assert_array_equal(r1["gain.u"], r2["gain.u"])
    np.testing.assert_allclose(r1["gain.u"], expected, rtol=0, atol=1e-15)
    assert not np.allclose(r1["gain.u"], r3["gain.u"])


def test_mid_run_error_keeps_partial_results_and_names_everything(integrator, gain, monkeypatch):
    closed = []
    original_close = FmuInstance.close

    def close(self, abandon=False):
        closed.append(self.name)
        original_close(self, abandon)

    monkeypatch.setattr(FmuInstance, "close", close)
    h = 0.1
    system = closed_loop(integrator, gain, 1.0)
    system = System(
        [Component("integ", integrator, parameters={"x0": 1.0, "fail_time": 0.25}), system.components[1]],
        system.connections,
    )
    with pytest.raises(CosimError) as info:
        simulate(system, Experiment(0.0, 1.0, h, GS))
    err = info.value
    assert err.component == "integ" and err.function == "fmi2DoStep"
    assert err.time_s == pytest.approx(0.3, abs=1e-12)  # first step starting after 0.25 s
    assert any("integrator blew up at t=0.3" in m for m in err.log_messages)
    assert "integ" in str(err) and "fmi2DoStep" in str(err) and "t = 0.3" in str(err)
    partial = err.partial_results
    np.testing.assert_allclose(partial.time, [0.0, 0.1, 0.2, 0.3], atol=1e-15)
    np.testing.assert_allclose(partial["integ.x"], (1 - h) ** np.arange(4), rtol=1e-13)
    assert sorted(closed) == ["gain", "integ"]


def test_record_every_and_observers(integrator, gain):
    events = []

    class Log:
        def simulation_initialized(self, start_s, n_steps):
            events.append(("init", start_s, n_steps))

        def step_complete(self, step_index, time_s):
            events.append(("step", step_index, time_s))

        def simulation_complete(self, results):
            events.append(("done", len(results)))

    progress = []
    r = simulate(
        closed_loop(integrator, gain, 1.0),
        Experiment(0.0, 1.0, 0.1),
        record=["integ.x"],
        record_every=3,
        progress=lambda done, total: progress.append((done, total)),
        observers=[Log()],
    )
    np.testing.assert_allclose(r.time, [0.0, 0.3, 0.6, 0.9, 1.0], atol=1e-15)
    np.testing.assert_allclose(r["integ.x"], 0.9 ** np.array([0, 3, 6, 9, 10]), rtol=1e-13)
    steps = [e for e in events if e[0] == "step"]
    assert events[0] == ("init", 0.0, 10) and events[-1] == ("done", 5)
    assert [s[1] for s in steps] == list(range(1, 11))
    assert steps[-1][2] == pytest.approx(1.0)
    assert progress[-1] == (10, 10)


def test_time_comes_from_a_step_counter(integrator):
    h, n = 0.1, 1000
    r = simulate(System([Component("integ", integrator)]), Experiment(0.0, n * h, h), record=["integ.x"],
                 record_every=100)
    np.testing.assert_array_equal(r.time, np.arange(0, n + 1, 100) * h)  # t_k = t0 + k h exactly


def test_initialization_error_names_component_and_function(integrator, gain, monkeypatch):
    calls = []
    original_close = FmuInstance.close

    def close(self, abandon=False):
        calls.append((self.name, abandon or self.fatal))
        original_close(self, abandon)

    monkeypatch.setattr(FmuInstance, "close", close)
    system = System([Component("gain", gain), Component("integ", integrator, parameters={"x0": float("nan")})])
    with pytest.raises(CosimError) as info:
        simulate(system, Experiment(0.0, 1.0, 0.1))
    err = info.value
    assert err.component == "integ" and err.function == "fmi2ExitInitializationMode"
    assert err.time_s == 0.0 and err.status == 4  # pythonfmu reports the exception as fatal
    assert any("x0 is NaN" in m for m in err.log_messages)
    assert len(err.partial_results) == 0
    # after fmi2Fatal no FMI call may follow for that FMU: abandoned; the gain is freed normally
    assert sorted(calls) == [("gain", False), ("integ", True)]


def test_injected_error_in_set_values_is_reported(integrator, monkeypatch):
    original_call = FmuInstance.call

    def call(self, function, *args):
        if function == "setReal":
            self.log_messages.append("[ERROR] injected failure")
            self.note_failure(3)
            raise FmiCallFailed("fmi2SetReal", 3)
        return original_call(self, function, *args)

    monkeypatch.setattr(FmuInstance, "call", call)
    with pytest.raises(CosimError) as info:
        simulate(System([Component("integ", integrator, parameters={"x0": 1.0})]), Experiment(0.0, 1.0, 0.1))
    assert (info.value.component, info.value.function, info.value.status) == ("integ", "fmi2SetReal", 3)
    assert info.value.log_messages == ["[ERROR] injected failure"]


def test_errors_and_results_survive_pickling(integrator):
    import pickle

    system = System([Component("integ", integrator, parameters={"x0": 2.0, "fail_time": 0.15})])
    with pytest.raises(CosimError) as info:
        simulate(system, Experiment(0.0, 1.0, 0.1), record=["integ.x"])
    copy = pickle.loads(pickle.dumps(info.value))
    assert (copy.component, copy.function, copy.time_s, str(copy)) == (
        "integ", "fmi2DoStep", info.value.time_s, str(info.value))
    np.testing.assert_array_equal(copy.partial_results["integ.x"], [2.0, 2.0, 2.0])
    loop = AlgebraicLoopError(["a.y", "b.u"])
    assert pickle.loads(pickle.dumps(loop)).cycle == ["a.y", "b.u"]
    check = SystemCheckError(["p1", "p2"])
    assert pickle.loads(pickle.dumps(check)).problems == ["p1", "p2"]


def test_integer_and_boolean_connections(integrator, gain):
    # integ.x = -0.5 + k h (u = 1); g1.u = x; g1.positive -> g2.enable; integ.steps -> g1.count_in
    h, n = 0.1, 10
    system = System(
        [
            Component("integ", integrator, parameters={"x0": -0.5}),
            Component("g1", gain),
            Component("g2", gain, parameters={"k": 3.0}),
        ],
        [
            Connection.between("integ.x", "g1.u", gain=1.0),
            Connection.between("g1.positive", "g2.enable"),
            Connection.between("integ.steps", "g1.count_in"),
        ],
        stimuli={"integ.u": Constant(1.0), "g2.u": Constant(1.0)},
    )
    record = ["integ.x", "g1.count_out", "g1.positive", "g2.enable", "g2.y"]
    k = np.arange(n + 1)
    x = -0.5 + k * h
    r = simulate(system, Experiment(0.0, n * h, h, GS), record=record)
    np.testing.assert_allclose(r["integ.x"], x, atol=1e-12)
    np.testing.assert_array_equal(r["g1.count_out"], k + 1)  # steps_k + 1, same instant
    np.testing.assert_array_equal(r["g2.enable"], x > 1e-9)
    np.testing.assert_array_equal(r["g2.y"], np.where(x > 1e-9, 3.0, 0.0))
    r = simulate(system, Experiment(0.0, n * h, h, JACOBI), record=record)
    np.testing.assert_array_equal(r["g1.count_out"], np.maximum(k, 1))  # one step late
    np.testing.assert_array_equal(r["g2.enable"], np.concatenate([[False], x[:-1] > 1e-9]))


def test_boolean_stimulus_and_discrete_connection_checks(integrator, gain):
    system = System(
        [Component("g", gain, parameters={"k": 2.0})],
        stimuli={"g.u": Constant(1.5), "g.enable": Step(0.25, before=1.0, after=0.0)},
    )
    r = simulate(system, Experiment(0.0, 0.5, 0.05), record=["g.y", "g.enable"])
    t = np.arange(11) * 0.05
    np.testing.assert_array_equal(r["g.y"], np.where(t >= 0.25, 0.0, 3.0))
    bad = System(
        [Component("integ", integrator), Component("g", gain)],
        [Connection.between("integ.steps", "g.count_in", gain=2.0), Connection.between("integ.steps", "g.enable")],
    )
    with pytest.raises(SystemCheckError) as info:
        simulate(bad, Experiment(0.0, 0.1, 0.05))
    text = "\n".join(info.value.problems)
    assert "connection 0" in text and "gain/offset given on a Integer connection" in text
    assert "connection 1" in text and "type mismatch: integ.steps is Integer, g.enable is Boolean" in text
