"""Property-based tests of the built FMUs (hypothesis): random parameters, inputs and call sequences.

Property: no call crashes the process or returns fmi2Fatal for valid parameters; fmi2Error comes
exactly from refused calls (an input set to a non-finite or out-of-bound value, a doStep before
initialization or with a bad h, and any call out of the FMI 2.0 state machine's order -- a small
reference model of it in this file says which; the FMUs carry the status shim); no call returns a non-finite
output with fmi2OK; a discarded doStep leaves the outputs as they were. Inputs are random floats over the whole double range, 10 % of them non-finite; steps
include 0, tiny, huge and non-finite sizes; sequences mix calls before and after initialization
and FMU-state snapshots/restores.

Each FMU runs in its own subprocess (pythonfmu 0.7: one instance per process is safe) with ONE
instance, reset by fmi2Reset between examples; the plant with the host's logging on, the
controller with it off (the statuses must be the same either way). The example count is printed (``-s``) and checked.
"""

from __future__ import annotations

import math

import pytest

from child import run_case

pytestmark = pytest.mark.fmu

#: Examples per FMU (keeps the file well under 60 s on the shared machine).
MAX_EXAMPLES = 300
OK, DISCARD, ERROR = 0, 2, 3
#: Largest accepted |input| (docs/reliability.md): torques of the plant, q/qd/q_ref of the controller.
INPUT_BOUND = {"plant": 1e9, "controller": 1e6}


def _case_hypothesis(path, kind, max_examples):
    import ctypes

    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from test_fmu_reliability import Host

    host = Host(path)
    # the plant with the host's logging on, the controller with it off: statuses must not depend on it
    host.instantiate(f"hyp_{kind}", logging_on=kind == "plant")
    md_vars = host.md.modelVariables
    n = sum(1 for v in md_vars if v.name.startswith("q0[")) if kind == "plant" else \
        sum(1 for v in md_vars if v.name.startswith("q_ref["))
    inputs = [v.name for v in md_vars if v.causality == "input"]
    outputs = [v.name for v in md_vars if v.causality == "output"]
    stats = {"examples": 0, "calls": 0, "status": {}, "first": True}

    def idx(name):
        return [f"{name}[{i + 1}]" for i in range(n)]

    def fvec(lo, hi):
        return st.lists(st.floats(lo, hi), min_size=n, max_size=n)

    if kind == "plant":
        params = st.fixed_dictionaries({
            "mass_factor": fvec(0.05, 20.0), "q0": fvec(-math.pi, math.pi), "qd0": fvec(-5.0, 5.0),
            "viscous_friction": fvec(0.0, 5.0), "max_substep": st.sampled_from([1e-3, 5e-3, 0.05])})
    else:
        params = st.fixed_dictionaries({
            "lambda": st.floats(0.01, 5.0), "nominal_mass_factor": fvec(0.05, 20.0),
            "tau_max": st.lists(st.one_of(st.just(0.0), st.floats(0.0, 1e3)), min_size=n, max_size=n),
            "sample_time": st.sampled_from([0.0, 1e-3, 4e-3]), "mode": st.sampled_from([1, 2])})
    value = st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                      st.floats(-10.0, 10.0), st.floats(-10.0, 10.0),
                      st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e6, -1e9, 5e-324]))
    h = st.one_of(st.sampled_from([0.0, 1e-6, 1e-3, 1e-2, 0.1, 1.0, 10.0, -1e-3, math.nan, math.inf]),
                  st.floats(0.0, 2.0))
    op = st.one_of(
        st.tuples(st.just("set"), st.lists(st.tuples(st.sampled_from(inputs), value), min_size=1, max_size=6)),
        st.tuples(st.just("step"), h),
        st.tuples(st.just("get")),
        st.tuples(st.just("snapshot")),
        st.tuples(st.just("restore")),
    )
    # rarely, a call out of the normal order (the FMI 2.0 state machine is the reference model)
    order_op = st.tuples(st.sampled_from(["setup", "enter", "exit", "terminate"]))
    op = st.one_of(op, op, op, op, order_op)

    def check_get(where):
        status, values = host.get_many(outputs)
        stats["calls"] += 1
        stats["status"][status] = stats["status"].get(status, 0) + 1
        assert status == OK, (where, status, host.log[-3:])
        assert all(math.isfinite(v) for v in values), (where, values)
        return values

    def run(function, *args):
        status = host.call(function, *args)
        stats["calls"] += 1
        stats["status"][status] = stats["status"].get(status, 0) + 1
        return status

    @settings(max_examples=max_examples, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(params=params, before=st.lists(op, max_size=4), after=st.lists(op, min_size=1, max_size=20))
    def prop(params, before, after):
        stats["examples"] += 1
        if not stats["first"]:
            assert run("Reset") == OK, host.log[-3:]
        stats["first"] = False
        host.log.clear()
        assert run("SetupExperiment", 0, 0.0, 0.0, 0, 0.0) == OK
        snapshots = []
        t = 0.0

        # reference model of the FMI 2.0 Co-Simulation state machine: the expected phase
        phase = {"now": "initializationMode"}

        def play(ops):
            nonlocal t
            for o in ops:
                now = phase["now"]
                initialized = now in ("stepComplete", "terminated")
                if o[0] == "set":
                    names, values = zip(*o[1])
                    bound = INPUT_BOUND[kind]
                    refused = now == "terminated" or any(not (-bound <= v <= bound) for v in values)
                    status = host.set_many(list(names), list(values))
                    assert status == (ERROR if refused else OK), (status, now, values, host.log[-3:])
                    stats["calls"] += 1
                    stats["status"][status] = stats["status"].get(status, 0) + 1
                elif o[0] == "step":
                    before_step = check_get("before step")
                    status = run("DoStep", t, o[1], 1)
                    wrong_call = now != "stepComplete" or not (0.0 <= o[1] < math.inf)
                    assert status == ERROR if wrong_call else status in (OK, DISCARD), (status, now, host.log[-3:])
                    after_step = check_get("after step")
                    if status != OK and kind == "plant":  # state (q, qd, ee) unchanged
                        keep = [i for i, name in enumerate(outputs) if not name.startswith("qdd")]
                        assert [after_step[i] for i in keep] == [before_step[i] for i in keep]
                    if status == OK:
                        t += o[1]
                elif o[0] == "get":
                    check_get("get")
                elif o[0] == "snapshot" and initialized:
                    state = ctypes.c_void_p()
                    assert run("GetFMUstate", ctypes.byref(state)) == OK
                    snapshots.append((state, t, now))
                elif o[0] == "restore" and snapshots:
                    state, t, phase["now"] = snapshots[-1]
                    assert run("SetFMUstate", state) == OK, host.log[-3:]
                elif o[0] in ("setup", "enter", "exit", "terminate"):
                    function, allowed, after = {
                        "setup": ("SetupExperiment", "instantiated", None),
                        "enter": ("EnterInitializationMode", "instantiated", "initializationMode"),
                        "exit": ("ExitInitializationMode", "initializationMode", "stepComplete"),
                        "terminate": ("Terminate", "stepComplete", "terminated")}[o[0]]
                    args = (0, 0.0, t, 0, 0.0) if o[0] == "setup" else ()
                    status = run(function, *args)
                    assert status == (OK if now == allowed else ERROR), (o[0], now, status, host.log[-3:])
                    if status == OK and after is not None:
                        phase["now"] = after

        assert run("EnterInitializationMode") == OK
        names, values = [], []
        for group, val in params.items():
            if isinstance(val, list):
                names += idx(group)
                values += val
            elif group != "mode":
                names.append(group)
                values.append(val)
        assert host.set_many(names, values) == OK
        if "mode" in params:
            assert host.set("mode", params["mode"]) == OK
        play(before)
        if phase["now"] == "initializationMode":
            assert run("ExitInitializationMode") == OK, host.log[-3:]
            phase["now"] = "stepComplete"
        play(after)
        for state, _, _ in snapshots:
            host.call("FreeFMUstate", ctypes.byref(state))

    prop()
    host.free()
    del stats["first"]
    return stats


def _run(case: str, *args, timeout=600):
    """``_case_<case>(*args)`` of this module in a fresh Python; its JSON result (tests/child.py)."""
    return run_case("test_fmu_hypothesis", case, *args, timeout=timeout, tail=4000)


@pytest.fixture(scope="module")
def fmus(neuroarm3_fmus):
    """The session's NeuroArm3 FMUs (tests/conftest.py), as strings for the subprocess cases."""
    return {"plant": str(neuroarm3_fmus["plant"]), "controller": str(neuroarm3_fmus["controller"])}


@pytest.mark.parametrize("kind", ["plant", "controller"])
def test_random_parameters_inputs_and_sequences_never_crash_or_leak_nan(fmus, kind):
    stats = _run("hypothesis", fmus[kind], kind, MAX_EXAMPLES)
    print(f"\n{kind}: {stats['examples']} hypothesis examples, {stats['calls']} FMI calls, statuses {stats['status']}")
    assert stats["examples"] == MAX_EXAMPLES
    assert set(stats["status"]) <= {str(OK), str(DISCARD), str(ERROR)}
    assert int(stats["status"].get(str(DISCARD), 0)) > 0  # the bad inputs/steps were really exercised
    assert int(stats["status"].get(str(ERROR), 0)) > 0
