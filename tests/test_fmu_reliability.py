"""Reliability of the built plant and controller FMUs under bad input, wrong call order, blow-up.

Every case drives a real FMU binary through fmpy's low-level FMI 2.0 calls in a subprocess
(one process per FMU and build keeps the builds apart; within it every case uses a fresh
instance, freed afterwards -- also after fmi2Fatal, which checks that freeing stays safe). The host logger formats each message
like a C host: ``libc.snprintf(buf, size, message)`` with the message as the format and no
arguments, so an unescaped ``%s``/``%n`` would misformat or crash the process.

Each case has two expected statuses (docs/reliability.md):

* with the status shim (the FMUs ``build_fmus.py`` makes on Linux): a refused parameter, a call in
  the wrong state, an unknown value reference or a refused input -> fmi2Error (3), the instance
  alive; a step that can be retried -> fmi2Discard (2);
* with pythonfmu 0.7's binary alone (``--status-shim off``): the same refusals -> fmi2Fatal (4),
  except doStep in the wrong state / with a bad h -> fmi2Discard and a refused input at
  fmi2SetReal -> fmi2OK with an error logged, then fmi2Discard at the next doStep.

``python tests/test_fmu_reliability.py`` prints the markdown table of docs/reliability.md.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import pytest

from child import run_case

pytestmark = pytest.mark.fmu

NAN, INF = math.nan, math.inf
#: Instance name with C format directives: a host would crash on it unless every message is escaped.
HOSTILE_NAME = "arm %s %n %d 100% done"
OK, DISCARD, ERROR, FATAL = 0, 2, 3, 4

# -- cases: (id, ops, (status of the last op with the shim, without it), text the log must contain) --
# ops: ("init", {name: value}) = setup + enter + set + exit (the exit is one op);
#      ("enter", {name: value}) = setup + enter + set; ("exit",); ("step", t, h);
#      ("set", name, value) / ("seti", name, value); ("get", name); ("getvr", vr); ("setvr", vr, value);
#      ("geti", name); ("garbage_state",); ("setup",), ("enterim",), ("terminate",): that call alone.
def _order_cases(input_name):
    """Calls out of the FMI 2.0 state machine's order: setup -> enter -> exit -> doStep ... -> terminate."""
    return [
        ("enterInitializationMode twice", [("enter", {}), ("enterim",)], (ERROR, FATAL),
         "fmi2EnterInitializationMode in state initializationMode"),
        ("exitInitializationMode without enterInitializationMode", [("setup",), ("exit",)], (ERROR, FATAL),
         "fmi2ExitInitializationMode in state instantiated"),
        ("setupExperiment after initialization", [("init", {}), ("setup",)], (ERROR, FATAL),
         "fmi2SetupExperiment in state stepComplete"),
        ("terminate before initialization", [("setup",), ("terminate",)], (ERROR, FATAL),
         "fmi2Terminate in state instantiated"),
        ("doStep after terminate", [("init", {}), ("terminate",), ("step", 0.0, 1e-3)], (ERROR, DISCARD),
         "after fmi2Terminate"),
        ("setReal after terminate", [("init", {}), ("terminate",), ("set", input_name, 0.1)], (ERROR, FATAL),
         "fmi2SetReal in state terminated"),
        ("getReal after terminate (allowed)", [("init", {}), ("terminate",), ("get", "q[1]")], (OK, OK), None),
    ]


def _bounded_work_cases():
    """doStep's communication point must continue from the FMU's own time (FMI 2.0); a step of
    an absurd length is not run (PLANT_CASES, CONTROLLER_CASES: 1e5 substeps or samples at most)."""
    return [
        ("doStep with t = nan", [("init", {}), ("step", NAN, 1e-3)], (ERROR, DISCARD), "doStep from t = nan s"),
        ("doStep with t < start", [("init", {}), ("step", -5.0, 1e-3)], (ERROR, DISCARD), "this FMU is at t = 0.0 s"),
        ("doStep with t = 1e308", [("init", {}), ("step", 1e308, 1e-3)], (ERROR, DISCARD), "this FMU is at t = 0.0 s"),
        ("doStep that jumps forward", [("init", {}), ("step", 0.0, 1e-3), ("step", 0.5, 1e-3)], (ERROR, DISCARD),
         "this FMU is at t = 0.001 s"),
        ("doStep that goes back", [("init", {}), ("step", 0.0, 1e-3), ("step", 0.0, 1e-3)], (ERROR, DISCARD),
         "this FMU is at t = 0.001 s"),
        ("doStep continuing within rounding", [("init", {}), ("step", 0.0, 1e-3), ("step", 1e-3 * (1 + 1e-12), 1e-3)],
         (OK, OK), None),
    ]


PLANT_CASES = [
    ("mass factor negative", [("enter", {"mass_factor[2]": -1.0}), ("exit",)], (ERROR, FATAL), "mass_factor[2] = -1.0"),
    ("mass factor zero", [("enter", {"mass_factor[1]": 0.0}), ("exit",)], (ERROR, FATAL), "mass_factor[1] = 0.0"),
    # a master reads the outputs in initialization mode (to propagate them): a refusal, not a crash
    ("mass factor negative, outputs read in initialization mode", [("enter", {"mass_factor[2]": -0.1}),
                                                                   ("get", "q[1]")], (ERROR, FATAL),
     "mass_factor[2] = -0.1; expected finite and > 0"),
    ("gravity nan, outputs read in initialization mode", [("enter", {"gravity[1]": NAN}), ("get", "qdd[1]")],
     (ERROR, FATAL), "gravity[1] = nan; expected finite"),
    ("mass factor nan", [("enter", {"mass_factor[3]": NAN}), ("exit",)], (ERROR, FATAL), "mass_factor[3] = nan"),
    ("mass factor inf", [("enter", {"mass_factor[1]": INF}), ("exit",)], (ERROR, FATAL), "mass_factor[1] = inf"),
    ("unknown integrator", [("enter", {"integrator": 7}), ("exit",)], (ERROR, FATAL), "integrator = 7"),
    ("max_substep zero", [("enter", {"max_substep": 0.0}), ("exit",)], (ERROR, FATAL), "max_substep = 0.0"),
    ("tolerance nan", [("enter", {"tolerance": NAN}), ("exit",)], (ERROR, FATAL), "tolerance = nan"),
    ("viscous friction negative", [("enter", {"viscous_friction[1]": -0.1}), ("exit",)], (ERROR, FATAL),
     "viscous_friction[1] = -0.1"),
    ("coulomb friction nan", [("enter", {"coulomb_friction[2]": NAN}), ("exit",)], (ERROR, FATAL),
     "coulomb_friction[2] = nan"),
    ("q0 nan", [("enter", {"q0[2]": NAN}), ("exit",)], (ERROR, FATAL), "q0[2] = nan"),
    ("qd0 inf", [("enter", {"qd0[1]": INF}), ("exit",)], (ERROR, FATAL), "qd0[1] = inf"),
    ("gravity nan", [("enter", {"gravity[3]": NAN}), ("exit",)], (ERROR, FATAL), "gravity[3] = nan"),
    ("two bad parameters, both named", [("enter", {"mass_factor[1]": -2.0, "integrator": 9}), ("exit",)],
     (ERROR, FATAL), "2 invalid parameter value(s)"),
    ("q0[4] on a 3-joint FMU (unknown value reference)", [("enter", {}), ("setvr", "next", 0.1)], (ERROR, FATAL),
     "unknown value reference"),
    ("doStep before initialization", [("step", 0.0, 1e-3)], (ERROR, DISCARD), "before fmi2ExitInitializationMode"),
    ("setReal of a fixed parameter after initialization", [("init", {}), ("set", "mass_factor[1]", 2.0)],
     (ERROR, FATAL), "mass_factor[1] is a fixed parameter"),
    ("getReal of an unknown value reference", [("init", {}), ("getvr", 100000)], (ERROR, FATAL),
     "unknown value reference 100000"),
    ("setReal of an output", [("init", {}), ("set", "q[1]", 1.0)], (ERROR, FATAL), "q[1] is an output"),
    ("getInteger of a Real", [("init", {}), ("geti", "q[1]")], (ERROR, FATAL), "q[1] (value reference"),
    ("doStep with h = nan", [("init", {}), ("step", 0.0, NAN)], (ERROR, DISCARD), "h = nan"),
    ("doStep with h < 0", [("init", {}), ("step", 0.0, -1e-3)], (ERROR, DISCARD), "h = -0.001"),
    ("tau nan at setReal", [("init", {}), ("set", "tau[1]", NAN)], (ERROR, OK), "input tau[1] = nan refused"),
    ("doStep after tau nan", [("init", {}), ("set", "tau[1]", NAN), ("step", 0.0, 1e-3)], (DISCARD, DISCARD),
     "tau[1] = nan"),
    ("retry after tau nan replaced", [("init", {}), ("set", "tau[1]", NAN), ("step", 0.0, 1e-3),
                                      ("set", "tau[1]", 0.1), ("step", 0.0, 1e-3)], (OK, OK), None),
    ("tau_dist inf at doStep", [("init", {}), ("set", "tau_dist[2]", INF), ("step", 0.0, 1e-3)], (DISCARD, DISCARD),
     "tau_dist[2] = inf"),
    ("tau beyond the torque bound", [("init", {}), ("set", "tau[3]", 1e12), ("step", 0.0, 1e-3)], (DISCARD, DISCARD),
     "tau[3] = 1000000000000.0"),
    ("absurd torque: blow-up in one step", [("init", {"max_substep": 1.0}), ("set", "tau[1]", 1e9),
                                            ("set", "tau[2]", -1e9), ("step", 0.0, 1.0)], (DISCARD, DISCARD),
     "beyond the sane bound"),
    ("too-large RK4 step: blow-up", [("init", {"max_substep": 100.0, "qd0[1]": 50.0, "qd0[2]": 50.0}),
                                     ("step", 0.0, 100.0)], (DISCARD, DISCARD), "state unchanged"),
    ("retry with a small step after blow-up", [("init", {"max_substep": 1.0}), ("set", "tau[1]", 1e9),
                                               ("step", 0.0, 1.0), ("step", 0.0, 1e-6)], (OK, OK), None),
    ("corrupt serialized FMU state", [("init", {}), ("garbage_state",)], (ERROR, FATAL),
     ("not a serialized state of a robopid FMU", "not readable")),  # the shim checks the header first
    *_bounded_work_cases(),
    ("doStep with h = 1e9", [("init", {}), ("step", 0.0, 1e9)], (DISCARD, DISCARD), "internal steps in one call"),
    ("doStep longer than 1e5 substeps of max_substep", [("init", {"max_substep": 1e-4}), ("step", 0.0, 10.5)],
     (DISCARD, DISCARD), "retry with h <= 10 s"),
    ("adaptive integrator past its work budget", [("init", {"integrator": 2, "tolerance": 1e-13, "qd0[1]": 30.0,
                                                            "qd0[2]": 30.0, "qd0[3]": 30.0}),
                                                  ("step", 0.0, 99.0)], (DISCARD, DISCARD), "of work"),
    *_order_cases("tau[1]"),
]

CONTROLLER_CASES = [
    ("lambda zero", [("enter", {"lambda": 0.0}), ("exit",)], (ERROR, FATAL), "lambda = 0.0"),
    ("lambda negative", [("enter", {"lambda": -0.5}), ("exit",)], (ERROR, FATAL), "lambda = -0.5"),
    ("lambda nan", [("enter", {"lambda": NAN}), ("exit",)], (ERROR, FATAL), "lambda = nan"),
    ("nominal mass factor zero", [("enter", {"nominal_mass_factor[2]": 0.0}), ("exit",)], (ERROR, FATAL),
     "nominal_mass_factor[2] = 0.0"),
    ("nominal mass factor negative", [("enter", {"nominal_mass_factor[1]": -1.0}), ("exit",)], (ERROR, FATAL),
     "nominal_mass_factor[1] = -1.0"),
    ("nominal mass factor inf", [("enter", {"nominal_mass_factor[3]": INF}), ("exit",)], (ERROR, FATAL),
     "nominal_mass_factor[3] = inf"),
    ("torque limit negative", [("enter", {"tau_max[1]": -1.0}), ("exit",)], (ERROR, FATAL), "tau_max[1] = -1.0"),
    ("torque limit nan", [("enter", {"tau_max[2]": NAN}), ("exit",)], (ERROR, FATAL), "tau_max[2] = nan"),
    ("sample time negative", [("enter", {"sample_time": -1e-3}), ("exit",)], (ERROR, FATAL), "sample_time = -0.001"),
    ("unknown mode", [("enter", {"mode": 3}), ("exit",)], (ERROR, FATAL), "mode = 3"),
    ("q[4] on a 3-joint FMU (unknown value reference)", [("enter", {}), ("setvr", "next", 0.1)], (ERROR, FATAL),
     "unknown value reference"),
    ("doStep before initialization", [("step", 0.0, 1e-3)], (ERROR, DISCARD), "before fmi2ExitInitializationMode"),
    ("setReal of a fixed parameter after initialization", [("init", {}), ("set", "lambda", 0.2)], (ERROR, FATAL),
     "lambda is a fixed parameter"),
    ("getReal of an unknown value reference", [("init", {}), ("getvr", 100000)], (ERROR, FATAL),
     "unknown value reference 100000"),
    ("setReal of a calculated parameter", [("init", {}), ("set", "kp", 1.0)], (ERROR, FATAL),
     "kp is a calculatedParameter"),
    ("doStep with h = inf", [("init", {}), ("step", 0.0, INF)], (ERROR, DISCARD), "h = inf"),
    ("q nan at setReal", [("init", {}), ("set", "q[1]", NAN)], (ERROR, OK), "input q[1] = nan refused"),
    ("getReal tau after q nan: finite, previous input", [("init", {}), ("set", "q[1]", NAN), ("get", "tau[1]")],
     (OK, OK), None),
    ("doStep after qd inf", [("init", {}), ("set", "qd[2]", INF), ("step", 0.0, 1e-3)], (DISCARD, DISCARD), "qd[2] = inf"),
    ("q_ref beyond the bound", [("init", {}), ("set", "q_ref[3]", 1e300), ("step", 0.0, 1e-3)], (DISCARD, DISCARD),
     "q_ref[3] = 1e+300"),
    ("retry after q nan replaced", [("init", {}), ("set", "q[1]", NAN), ("step", 0.0, 1e-3),
                                    ("set", "q[1]", 0.2), ("step", 0.0, 1e-3)], (OK, OK), None),
    ("corrupt serialized FMU state", [("init", {}), ("garbage_state",)], (ERROR, FATAL),
     ("not a serialized state of a robopid FMU", "not readable")),  # the shim checks the header first
    *_bounded_work_cases(),
    ("doStep longer than 1e5 controller samples", [("init", {"sample_time": 1e-3}), ("step", 0.0, 1e9)],
     (DISCARD, DISCARD), "retry with h <= 100 s"),
    *_order_cases("q[1]"),
]


# -- inside the subprocess -----------------------------------------------------------------------
def _c_host_logger(sink):
    """An fmpy logger callback that formats the message like a C host: snprintf(buf, n, message)."""
    import ctypes
    import ctypes.util

    from fmpy.fmi2 import fmi2CallbackLoggerTYPE

    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    libc.snprintf.restype = ctypes.c_int

    def logger(env, instance_name, status, category, message):
        buf = ctypes.create_string_buffer(8192)
        libc.snprintf(buf, ctypes.c_size_t(len(buf)), message)  # the message is the format
        sink.append((int(status), message.decode("utf-8", "replace"), buf.value.decode("utf-8", "replace")))

    return fmi2CallbackLoggerTYPE(logger)


class Host:
    """One FMU driven through raw FMI 2.0 calls (fmpy), with a C-formatting logger."""

    def __init__(self, path):
        import fmpy
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions)

        self.md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.type = {v.name: v.type for v in self.md.modelVariables}
        self.unzip = extract(path)
        self.log = []
        self._logger = _c_host_logger(self.log)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self.fmu = None
        self._FMU2Slave = FMU2Slave

    def instantiate(self, name, logging_on=True):
        if self.fmu is None:
            self.fmu = self._FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instanceName = name
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=logging_on)

    def free(self):
        self.fmu.fmi2FreeInstance(self.fmu.component)

    def call(self, function, *args):
        """Status of fmi2<function>(component, *args) (fmpy's exception turned back into the status)."""
        from fmpy.fmi1 import FMICallException

        try:
            return int(getattr(self.fmu, "fmi2" + function)(self.fmu.component, *args))
        except FMICallException as exc:
            return int(exc.status)

    def set(self, name_or_vr, value):
        import ctypes

        if isinstance(name_or_vr, str) and self.type[name_or_vr] == "Integer":
            return self.call("SetInteger", (ctypes.c_uint * 1)(self.vr[name_or_vr]), 1, (ctypes.c_int * 1)(int(value)))
        vr = self.vr[name_or_vr] if isinstance(name_or_vr, str) else name_or_vr
        return self.call("SetReal", (ctypes.c_uint * 1)(vr), 1, (ctypes.c_double * 1)(value))

    def get(self, name_or_vr, integer=False):
        import ctypes

        vr = self.vr[name_or_vr] if isinstance(name_or_vr, str) else name_or_vr
        if integer:
            out = (ctypes.c_int * 1)()
            return self.call("GetInteger", (ctypes.c_uint * 1)(vr), 1, out), out[0]
        out = (ctypes.c_double * 1)()
        return self.call("GetReal", (ctypes.c_uint * 1)(vr), 1, out), out[0]

    def get_many(self, names):
        import ctypes

        vrs = [self.vr[n] for n in names]
        out = (ctypes.c_double * len(vrs))()
        return self.call("GetReal", (ctypes.c_uint * len(vrs))(*vrs), len(vrs), out), list(out)

    def set_many(self, names, values):
        import ctypes

        vrs = [self.vr[n] for n in names]
        return self.call("SetReal", (ctypes.c_uint * len(vrs))(*vrs), len(vrs),
                         (ctypes.c_double * len(vrs))(*values))


def _run_ops(host, ops):
    """Run ``ops``; returns (status of each op, values read). Stops after fmi2Fatal."""
    import ctypes

    statuses, values = [], []
    for op in ops:
        kind = op[0]
        if kind in ("init", "enter"):
            status = max(host.call("SetupExperiment", 0, 0.0, 0.0, 0, 0.0), host.call("EnterInitializationMode"))
            for name, value in op[1].items():
                status = max(status, host.set(name, value))
            if kind == "init":
                status = max(status, host.call("ExitInitializationMode"))
        elif kind == "exit":
            status = host.call("ExitInitializationMode")
        elif kind == "setup":
            status = host.call("SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
        elif kind == "enterim":
            status = host.call("EnterInitializationMode")
        elif kind == "terminate":
            status = host.call("Terminate")
        elif kind == "step":
            status = host.call("DoStep", op[1], op[2], 1)
        elif kind == "set":
            status = host.set(op[1], op[2])
        elif kind == "setvr":
            vr = max(host.vr.values()) + 1 if op[1] == "next" else op[1]
            status = host.set(vr, op[2])
        elif kind in ("get", "getvr"):
            status, value = host.get(op[1])
            values.append(value)
        elif kind == "geti":
            status, value = host.get(op[1], integer=True)
        elif kind == "garbage_state":
            junk = b"%s%n not json"
            state = ctypes.c_void_p()
            status = host.call("DeSerializeFMUstate", ctypes.create_string_buffer(junk, len(junk)), len(junk),
                               ctypes.byref(state))
            if status == OK:
                status = host.call("SetFMUstate", state)
        else:
            raise ValueError(f"unknown op {kind!r}")
        statuses.append(status)
        if status == FATAL:
            break
    return statuses, values


def _case_cases(path, cases):
    """All ``cases`` of one FMU in this process: a fresh instance each, freed afterwards."""
    host = Host(path)
    results = []
    for k, (case_id, ops, _, _) in enumerate(cases):
        host.log.clear()
        host.instantiate(HOSTILE_NAME if k % 2 else f"case{k}")
        statuses, values = _run_ops(host, ops)
        # also after fmi2Fatal: freeing must not crash (the process exit code checks that)
        host.free()
        results.append({"id": case_id, "statuses": statuses, "values": values,
                        "name": host.fmu.instanceName, "log": list(host.log)})
    return results


# -- test side ----------------------------------------------------------------------------------
def _run(case: str, *args, timeout=600):
    """``_case_<case>(*args)`` of this module in a fresh Python; its JSON result (tests/child.py)."""
    return run_case("test_fmu_reliability", case, *args, timeout=timeout, tail=3000)


@pytest.fixture(scope="module")
def fmus(neuroarm3_fmus):
    """The session's NeuroArm3 FMUs (tests/conftest.py), as strings for the subprocess cases."""
    return {"plant": str(neuroarm3_fmus["plant"]), "controller": str(neuroarm3_fmus["controller"])}


@pytest.fixture(scope="module")
def plain_fmus(tmp_path_factory):
    """NeuroArm3 FMUs with pythonfmu's binary alone (``status_shim="off"``)."""
    from robopid.fmus.build.builder import build_robot_fmus

    plant, controller = build_robot_fmus("neuroarm3", "NeuroArm3", dest_dir=tmp_path_factory.mktemp("plain"),
                                         status_shim="off")
    return {"plant": str(plant), "controller": str(controller)}


def _outcomes(fmus):
    out = {}
    for kind, cases in (("plant", PLANT_CASES), ("controller", CONTROLLER_CASES)):
        results = _run("cases", fmus[kind], _jsonable(cases))
        out[kind] = {r["id"]: r for r in results}
    return out


@pytest.fixture(scope="module")
def outcomes(fmus):
    """{kind: {case id: result}} from one subprocess per FMU (FMUs with the status shim)."""
    return _outcomes(fmus)


@pytest.fixture(scope="module")
def plain_outcomes(plain_fmus):
    """The same cases against the FMUs without the shim."""
    return _outcomes(plain_fmus)


def _jsonable(cases):
    return json.loads(json.dumps(cases))  # nan/inf survive (Python's json writes NaN/Infinity)


ALL_CASES = [("plant",) + c for c in PLANT_CASES] + [("controller",) + c for c in CONTROLLER_CASES]


def _check_case(result, ops, expected, text):
    """``text``: the message expected in both builds, or (with the shim, without it)."""
    assert result["statuses"][-1] == expected, result
    assert len(result["statuses"]) == len(ops)  # nothing stopped early (a fatal only at the end)
    if text is not None:
        assert any(text in formatted for _, _, formatted in result["log"]), result["log"]
    if expected == OK and text is not None:  # a refused input is logged as an error
        assert any(status == ERROR for status, _, _ in result["log"])


@pytest.mark.parametrize("kind, case_id, ops, expected, text", ALL_CASES,
                         ids=[f"{c[0]}: {c[1]}" for c in ALL_CASES])
def test_bad_input_is_answered_with_the_status_and_a_named_message(outcomes, kind, case_id, ops, expected, text):
    _check_case(outcomes[kind][case_id], ops, expected[0], text[0] if isinstance(text, tuple) else text)


@pytest.mark.parametrize("kind, case_id, ops, expected, text", ALL_CASES,
                         ids=[f"{c[0]}: {c[1]}" for c in ALL_CASES])
def test_without_the_shim_the_answers_are_pythonfmus_own(plain_outcomes, kind, case_id, ops, expected, text):
    _check_case(plain_outcomes[kind][case_id], ops, expected[1], text[1] if isinstance(text, tuple) else text)


def test_the_shim_is_what_changes_the_status(outcomes, plain_outcomes):
    """Same cases, same messages: only the status differs, and only where a refusal was logged."""
    changed = 0
    for kind in ("plant", "controller"):
        for case_id, with_shim in outcomes[kind].items():
            plain = plain_outcomes[kind][case_id]
            if with_shim["statuses"][-1] != plain["statuses"][-1]:
                changed += 1
                assert with_shim["statuses"][-1] == ERROR
                assert any(s == ERROR for s, _, _ in with_shim["log"])  # the error the status comes from
    assert changed == sum(1 for c in ALL_CASES if c[3][0] != c[3][1]) >= 30


@pytest.mark.parametrize("kind", ["plant", "controller"])
@pytest.mark.parametrize("which", ["shim", "plain"])
def test_every_message_survives_a_c_format_logger(outcomes, plain_outcomes, kind, which):
    """Each message, formatted by snprintf as the format string, reads as intended (one '%')."""
    seen_hostile = 0
    for result in (outcomes if which == "shim" else plain_outcomes)[kind].values():
        for _, raw, formatted in result["log"]:
            assert formatted == raw.replace("%%", "%"), (raw, formatted)
            if result["name"] == HOSTILE_NAME and formatted.startswith(HOSTILE_NAME + ":"):
                seen_hostile += 1
    assert seen_hostile >= 5  # the instance name with %s %n %d reached the host intact


def test_refused_input_keeps_the_outputs_finite_and_the_previous_value(outcomes, plain_outcomes):
    result = outcomes["controller"]["getReal tau after q nan: finite, previous input"]
    assert result["statuses"] == [OK, ERROR, OK]  # the refusal is the fmi2SetReal's fmi2Error
    assert math.isfinite(result["values"][0])
    result = plain_outcomes["controller"]["getReal tau after q nan: finite, previous input"]
    assert result["statuses"] == [OK, OK, OK]
    assert math.isfinite(result["values"][0])


def test_blow_up_leaves_the_state_unchanged_and_a_smaller_step_succeeds(outcomes):
    result = outcomes["plant"]["retry with a small step after blow-up"]
    assert result["statuses"][-2:] == [DISCARD, OK]
    assert any("beyond the sane bound" in f or "non-finite" in f for _, _, f in result["log"])


# -- in-process: requirement messages -----------------------------------------------------------
def test_missing_package_and_old_python_give_a_clear_message(monkeypatch):
    from robopid.fmus.runtime import slave_base

    problems = slave_base.missing_requirements((("surely_not_installed_pkg", "1.0"),))
    assert len(problems) == 1 and "surely_not_installed_pkg" in problems[0] and "cannot be imported" in problems[0]
    monkeypatch.setattr(slave_base, "PYTHON_MIN", (99, 0))
    problems = slave_base.missing_requirements(())
    assert problems and "Python 99.0 or newer is needed" in problems[0] and sys.executable in problems[0]
    message = slave_base.requirement_message("NeuroArm3Plant", problems)
    assert "pythonfmu deploy -f NeuroArm3Plant.fmu" in message and "pip install numpy>=" in message


def test_requirement_failure_escapes_percent_for_the_host(monkeypatch, tmp_path):
    from robopid.fmus.runtime import slave_base
    from robopid.fmus.runtime.plant import PlantSlave

    monkeypatch.setattr(slave_base, "missing_requirements", lambda requirements=None: ["100% missing"])
    with pytest.raises(slave_base.FmuRequirementError) as info:
        PlantSlave(instance_name="p", resources=str(tmp_path))
    assert "100%% missing" in str(info.value)  # the wrapper hands repr(exc) to the host as a format


def _markdown(outcomes, plain_outcomes):
    rows = ["| component | case | call | status (shim) | status (pythonfmu alone) | message excerpt |",
            "|---|---|---|---|---|---|"]
    labels = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal"}
    calls = {"init": "fmi2ExitInitializationMode", "enter": "fmi2SetReal", "exit": "fmi2ExitInitializationMode",
             "step": "fmi2DoStep", "set": "fmi2SetReal", "setvr": "fmi2SetReal", "get": "fmi2GetReal",
             "getvr": "fmi2GetReal", "geti": "fmi2GetInteger", "garbage_state": "fmi2SetFMUstate",
             "setup": "fmi2SetupExperiment", "enterim": "fmi2EnterInitializationMode", "terminate": "fmi2Terminate"}
    for kind, cases in (("plant", PLANT_CASES), ("controller", CONTROLLER_CASES)):
        for case_id, ops, _, text in cases:
            r = outcomes[kind][case_id]
            plain = plain_outcomes[kind][case_id]
            errors = [f for s, _, f in r["log"] if s >= DISCARD and not f.startswith("Fatal py")]
            msg = errors[-1] if errors else ""
            msg = msg.split(": ", 1)[1] if ": " in msg else msg
            if r["statuses"][-1] == OK and text is None:
                msg = "— (no error; the call ran normally)"
            if isinstance(text, tuple):  # any of several texts: the one in the message
                text = next((t for t in text if t in msg), text[0])
            if text and text in msg and len(msg) > 110:
                i = max(0, msg.index(text) - 30)
                msg = ("…" if i else "") + msg[i:i + 110] + "…"
            elif len(msg) > 110:
                msg = msg[:110] + "…"
            rows.append(f"| {kind} | {case_id} | {calls[ops[-1][0]]} | {labels[r['statuses'][-1]]} | "
                        f"{labels[plain['statuses'][-1]]} | {msg.replace('|', '/')} |")
    return "\n".join(rows)


if __name__ == "__main__":
    import tempfile

    from robopid.fmus.build.builder import build_robot_fmus

    results = []
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["TMPDIR"] = tmp  # the case runners' FMU extractions too go there (under pytest: conftest)
        for shim in ("on", "off"):
            plant, controller = build_robot_fmus("neuroarm3", "NeuroArm3", dest_dir=Path(tmp) / shim,
                                                 status_shim=shim)
            results.append(_outcomes({"plant": str(plant), "controller": str(controller)}))
    print(_markdown(*results))
