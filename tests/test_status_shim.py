"""The status shim (``src/robopid/fmus/build/status_shim.c``): fmi2Error with the instance alive.

The shim sits in front of pythonfmu 0.7's binary and returns, per call, the worse of that
binary's status and the most severe status the slave logged during the call. These tests drive
real FMUs through raw FMI calls (fmpy) in a subprocess per FMU (see tests/test_fmu_reliability.py
for why) and check what the FMI 2.0 standard allows after fmi2Error: fmi2Reset, fmi2SetFMUstate
and fmi2FreeInstance, then a normal run. The reference for "a normal run" is a fresh instance
of the same FMU driven the same way.
"""

from __future__ import annotations

import os
import sys
import zipfile
from pathlib import Path

import pytest

from child import run_case

from robopid.fmus.build import status_shim
from robopid.fmus.build.builder import FmuBuildError, build_fmu, load_model

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the shim is built for Linux")


# -- inside the subprocess -----------------------------------------------------------------------
def _free_run(host, steps=20, h=1e-3, tau=0.5):
    """setup/enter/exit, ``steps`` doSteps with tau[1] = tau: (statuses, q after the run)."""
    statuses = [host.call("SetupExperiment", 0, 0.0, 0.0, 0, 0.0), host.call("EnterInitializationMode"),
                host.call("ExitInitializationMode"), host.set("tau[1]", tau)]
    for k in range(steps):
        statuses.append(host.call("DoStep", k * h, h, 1))
    status, q = host.get_many(["q[1]", "q[2]", "q[3]"])
    return statuses + [status], q


def _case_lifecycle(path):
    """What follows an fmi2Error, on the NeuroArm3 plant."""
    import ctypes

    from test_fmu_reliability import Host

    host = Host(path)
    out = {}

    host.instantiate("reference")
    out["reference"] = _free_run(host)
    host.free()

    # a refused parameter: fmi2Error, then fmi2Reset and a normal run
    host.instantiate("reset")
    host.call("SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
    host.call("EnterInitializationMode")
    host.set("mass_factor[2]", -1.0)
    out["exit_refused"] = host.call("ExitInitializationMode")
    out["step_after_refused_exit"] = host.call("DoStep", 0.0, 1e-3, 1)
    out["reset"] = host.call("Reset")
    out["after_reset"] = _free_run(host)
    host.free()

    # a refused fmi2SetReal of a fixed parameter: fmi2Error, value not stored, the run goes on
    host.instantiate("fixed")
    statuses, _ = _free_run(host, steps=10)
    out["set_fixed"] = host.set("mass_factor[1]", 2.0)
    out["mass_factor_after"] = host.get("mass_factor[1]")
    for k in range(10, 20):
        statuses.append(host.call("DoStep", k * 1e-3, 1e-3, 1))
    status, q = host.get_many(["q[1]", "q[2]", "q[3]"])
    out["fixed_run"] = (statuses + [status], q)
    host.free()

    # a refused FMU state: fmi2Error, then the saved state restores and the run matches
    host.instantiate("state")
    statuses, _ = _free_run(host, steps=10)
    saved = ctypes.c_void_p()
    out["get_state"] = host.call("GetFMUstate", ctypes.byref(saved))
    junk = b"{not json"
    bad = ctypes.c_void_p()
    host.call("DeSerializeFMUstate", ctypes.create_string_buffer(junk, len(junk)), len(junk), ctypes.byref(bad))
    for k in range(10, 15):  # wander off, then go back
        host.call("DoStep", k * 1e-3, 1e-3, 1)
    out["set_bad_state"] = host.call("SetFMUstate", bad)
    out["set_saved_state"] = host.call("SetFMUstate", saved)
    for k in range(10, 20):
        statuses.append(host.call("DoStep", k * 1e-3, 1e-3, 1))
    status, q = host.get_many(["q[1]", "q[2]", "q[3]"])
    out["state_run"] = (statuses + [status], q)
    host.call("FreeFMUstate", ctypes.byref(saved))
    host.call("FreeFMUstate", ctypes.byref(bad))
    host.free()

    # the host turned logging off: the status and the reason of a refusal still arrive
    first = len(host.log)
    host.instantiate("quiet", logging_on=False)
    host.call("SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
    host.call("EnterInitializationMode")
    host.set("mass_factor[2]", -1.0)
    out["quiet_exit"] = host.call("ExitInitializationMode")
    no_categories = (ctypes.c_char_p * 1)()
    out["quiet_debug_logging"] = host.call("SetDebugLogging", 0, 0, no_categories)
    out["quiet_step"] = host.call("DoStep", 0.0, 1e-3, 1)
    out["quiet_log"] = [(s, f) for s, _, f in host.log[first:]]
    host.free()

    # a NULL or foreign component: fmi2Error, no crash
    lib = host.fmu.dll
    lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    lib.fmi2DoStep.restype = ctypes.c_int
    out["null_component"] = lib.fmi2DoStep(None, 0.0, 1e-3, 1)
    foreign = ctypes.create_string_buffer(64)
    out["foreign_component"] = lib.fmi2DoStep(ctypes.cast(foreign, ctypes.c_void_p), 0.0, 1e-3, 1)
    lib.robopid_status_shim_abi.restype = ctypes.c_int
    out["abi"] = lib.robopid_status_shim_abi()
    out["log"] = [(s, f) for s, _, f in host.log]
    return out


def _case_foreign(path):
    """The shim in front of a foreign pythonfmu FMU (CosimIntegrator, tests/fmus_src)."""
    from test_fmu_reliability import Host

    host = Host(path)
    out = {}
    host.instantiate("late_failure")
    host.call("SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
    host.call("EnterInitializationMode")
    host.set("fail_time", 0.05)
    host.call("ExitInitializationMode")
    out["steps"] = [host.call("DoStep", k * 0.1, 0.1, 1) for k in range(3)]
    host.free()

    host.instantiate("fatal")
    host.call("SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
    host.call("EnterInitializationMode")
    host.set("x0", float("nan"))
    out["exit_fatal"] = host.call("ExitInitializationMode")
    host.log.clear()
    out["step_after_fatal"] = host.call("DoStep", 0.0, 0.1, 1)
    out["log_after_fatal"] = [f for _, _, f in host.log]
    host.free()
    return out


def _case_foreign_logging(path):
    """ActuatorLag (tests/fmus_src) logs an info line, then raises, for time_constant <= 0."""
    import ctypes

    from test_fmu_reliability import Host

    host = Host(path)
    out = {}
    for label, logging_on, categories in (("off", False, None), ("on", True, None),
                                          ("errors only", True, [b"logStatusError", b"logStatusFatal"])):
        host.log.clear()
        host.instantiate(f"lag_{label.replace(' ', '_')}", logging_on=logging_on)
        if categories is not None:
            array = (ctypes.c_char_p * len(categories))(*categories)
            host.call("SetDebugLogging", 1, len(categories), array)
        host.call("SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
        host.call("EnterInitializationMode")
        host.set("time_constant", -1.0)
        status = host.call("ExitInitializationMode")
        out[label] = {"status": status, "log": [(s, f) for s, _, f in host.log]}
        host.free()
    return out


def _case_error_cycles(path, count):
    """RSS before/after ``count`` cycles of instantiate -> refused parameter (fmi2Error) -> free."""
    import psutil

    from test_fmu_reliability import Host

    host = Host(path)
    rss, statuses = [], set()
    for k in range(count + 20):
        host.instantiate(f"cycle{k}")
        host.call("SetupExperiment", 0, 0.0, 0.0, 0, 0.0)
        host.call("EnterInitializationMode")
        host.set("mass_factor[2]", -1.0)
        statuses.add(host.call("ExitInitializationMode"))
        host.free()
        host.log.clear()
        if k == 19:  # after warm-up (imports, JIT, allocator pools)
            rss.append(psutil.Process().memory_info().rss)
    rss.append(psutil.Process().memory_info().rss)
    return {"rss": rss, "statuses": sorted(statuses)}


# -- test side ----------------------------------------------------------------------------------
def _run(case, *args):
    """``_case_<case>(*args)`` of this module in a fresh Python; its JSON result (tests/child.py)."""
    return run_case("test_status_shim", case, *args)


def _wrapped(fmu_dir, tmp_path, name):
    """A copy of the test FMU ``name`` (tests/fmus_src) with the status shim in front."""
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as zin:
        entries = {i.filename: zin.read(i.filename) for i in zin.infolist()}
    entries = status_shim.shim_entries(entries, name, status_shim.compile_shim())
    wrapped = tmp_path / f"{name}.fmu"
    with zipfile.ZipFile(wrapped, "w") as zout:
        for entry, data in entries.items():
            zout.writestr(entry, data)
    return wrapped


@pytest.fixture(scope="module")
def lifecycle(neuroarm3_fmus):
    return _run("lifecycle", str(neuroarm3_fmus["plant"]))


@pytest.mark.fmu
def test_the_built_fmu_carries_the_shim_in_front_of_pythonfmus_binary(neuroarm3_fmus, lifecycle):
    with zipfile.ZipFile(neuroarm3_fmus["plant"]) as fmu:
        names = set(fmu.namelist())
        shim = fmu.read("binaries/linux64/NeuroArm3Plant.so")
        wrapped = fmu.read("binaries/linux64/pythonfmu-export.so")
    import pythonfmu

    original = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    assert wrapped == original.read_bytes()  # pythonfmu's binary, unchanged
    assert shim != wrapped and "binaries/win64/NeuroArm3Plant.dll" in names  # Windows: pythonfmu's own
    assert lifecycle["abi"] == status_shim.ABI


@pytest.mark.fmu
def test_after_a_refused_parameter_reset_gives_a_normal_run(lifecycle):
    assert lifecycle["exit_refused"] == ERROR
    assert lifecycle["step_after_refused_exit"] == ERROR  # still not initialized: wrong state
    assert lifecycle["reset"] == OK
    statuses, q = lifecycle["after_reset"]
    assert set(statuses) == {OK}
    assert q == lifecycle["reference"][1]  # bit for bit the fresh instance's run
    assert abs(q[0]) > 1e-3  # and the run moved joint 1 (tau[1] = 0.5 N.m for 20 ms)
    assert any(s == ERROR and "mass_factor[2] = -1.0" in f for s, f in lifecycle["log"])


@pytest.mark.fmu
def test_a_refused_set_keeps_the_old_value_and_the_run_goes_on(lifecycle):
    assert lifecycle["set_fixed"] == ERROR
    assert lifecycle["mass_factor_after"] == [OK, 1.0]
    statuses, q = lifecycle["fixed_run"]
    assert set(statuses) == {OK}
    assert q == lifecycle["reference"][1]


@pytest.mark.fmu
def test_a_refused_state_leaves_the_saved_state_usable(lifecycle):
    assert lifecycle["get_state"] == OK
    assert lifecycle["set_bad_state"] == ERROR
    assert lifecycle["set_saved_state"] == OK
    statuses, q = lifecycle["state_run"]
    assert set(statuses) == {OK}
    assert q == lifecycle["reference"][1]


@pytest.mark.fmu
def test_with_logging_off_a_refusal_still_returns_fmi2error_and_its_reason(lifecycle):
    """The shim runs pythonfmu's binary with logging on and filters for the host itself:
    the status must not depend on the host's logging settings, and the reason of a non-OK
    status is always delivered."""
    assert lifecycle["quiet_exit"] == ERROR
    assert lifecycle["quiet_debug_logging"] == OK
    assert lifecycle["quiet_step"] == ERROR  # still not initialized
    messages = [f for s, f in lifecycle["quiet_log"] if s == ERROR]
    assert any("mass_factor[2] = -1.0" in f for f in messages)
    assert any("before fmi2ExitInitializationMode" in f for f in messages)


@pytest.mark.fmu
def test_informational_messages_follow_the_hosts_logging_settings(test_fmu_dir, tmp_path):
    """ActuatorLag logs 'time_constant = -1.0 s; expected > 0' with status OK, then raises
    (fmi2Fatal): the info line reaches the host only with logging on and its category enabled,
    the fatal line always."""
    out = _run("foreign_logging", str(_wrapped(test_fmu_dir, tmp_path, "ActuatorLag")))
    info = "time_constant = -1.0 s; expected > 0"
    for label in ("off", "on", "errors only"):
        assert out[label]["status"] == FATAL
        assert any(s == FATAL for s, _ in out[label]["log"]), (label, out[label])
    assert not any(info in f for _, f in out["off"]["log"])
    assert any(s == OK and info in f for s, f in out["on"]["log"])
    assert not any(info in f for _, f in out["errors only"]["log"])


@pytest.mark.fmu
def test_a_null_or_foreign_component_is_an_error_not_a_crash(lifecycle):
    assert lifecycle["null_component"] == ERROR
    assert lifecycle["foreign_component"] == ERROR


@pytest.mark.fmu
def test_the_shim_works_in_front_of_a_foreign_pythonfmu_fmu(test_fmu_dir, tmp_path):
    """CosimIntegrator logs an error and returns False (pythonfmu: fmi2Discard) -> fmi2Error with
    the shim; its exception (fmi2Fatal) passes through, and the shim refuses every later call."""
    out = _run("foreign", str(_wrapped(test_fmu_dir, tmp_path, "CosimIntegrator")))
    assert out["steps"] == [OK, ERROR, ERROR]  # the first step starts at t = 0 <= fail_time
    assert out["exit_fatal"] == FATAL
    assert out["step_after_fatal"] == FATAL
    assert any("only fmi2FreeInstance is allowed" in line for line in out["log_after_fatal"])


@pytest.mark.fmu
def test_instances_ending_in_fmi2error_are_freed_without_growth(neuroarm3_fmus):
    """Without the shim each refusal was fmi2Fatal and its instance had to be kept alive
    (about 90 KiB each, docs/reliability.md); with it the instance is freed normally."""
    out = _run("error_cycles", str(neuroarm3_fmus["plant"]), 200)
    before, after = out["rss"]
    assert out["statuses"] == [ERROR]
    assert after - before < 4 * 2**20, f"RSS grew by {(after - before) / 2**20:.2f} MiB over 200 cycles"


# -- building ----------------------------------------------------------------------------------
def test_shim_entries_moves_pythonfmus_binary_aside():
    entries = {"binaries/linux64/Arm.so": b"pythonfmu", "modelDescription.xml": b"<x/>"}
    out = status_shim.shim_entries(entries, "Arm", b"shim")
    assert out["binaries/linux64/Arm.so"] == b"shim"
    assert out["binaries/linux64/pythonfmu-export.so"] == b"pythonfmu"
    assert out["modelDescription.xml"] == b"<x/>"
    with pytest.raises(status_shim.StatusShimError, match="binaries/linux64/Other.so"):
        status_shim.shim_entries(entries, "Other", b"shim")


def test_the_compiled_shim_exports_every_fmi2_function(tmp_path, monkeypatch):
    """Compiled afresh (no cache), the library exports the 34 fmi2 functions of the standard."""
    import ctypes

    monkeypatch.setenv("ROBOPID_FMU_CACHE", "off")
    path = tmp_path / "shim.so"
    path.write_bytes(status_shim.compile_shim())
    library = ctypes.CDLL(str(path))
    functions = [
        "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
        "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
        "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
        "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
        "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
        "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
        "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
        "fmi2GetBooleanStatus", "fmi2GetStringStatus"]
    assert len(functions) == 34
    for name in functions:
        assert getattr(library, name) is not None
    library.fmi2GetVersion.restype = ctypes.c_char_p
    assert library.fmi2GetVersion() == b"2.0"


def test_a_missing_wrapped_binary_fails_instantiation_with_a_message(tmp_path):
    """The shim alone (no pythonfmu-export.so beside it): fmi2Instantiate returns NULL and says why."""
    import ctypes

    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    folder = tmp_path / "100%s dir"  # a '%' in the path: escaped in the message
    folder.mkdir()
    path = folder / "Arm.so"
    path.write_bytes(status_shim.compile_shim())
    library = ctypes.CDLL(str(path))
    seen = []
    logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message: seen.append((status, message)))
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = logger
    library.fmi2Instantiate.restype = ctypes.c_void_p
    component = library.fmi2Instantiate(b"arm", 1, b"{guid}", b"file:///nowhere", ctypes.byref(callbacks), 0, 0)
    assert component is None
    assert len(seen) == 1 and seen[0][0] == FATAL
    text = seen[0][1].decode()
    assert "cannot load" in text and "pythonfmu-export.so" in text and "100%%s dir" in text


def test_no_compiler_auto_warns_and_on_fails(monkeypatch, tmp_path):
    model = load_model("neuroarm3")
    monkeypatch.setattr(status_shim, "find_compiler", lambda: None)
    with pytest.raises(FmuBuildError, match="no C compiler found"):
        build_fmu("controller", model, "ShimOn", tmp_path, status_shim="on")
    with pytest.warns(RuntimeWarning, match="status shim not built .*fmi2Fatal"):
        path = build_fmu("controller", model, "ShimAuto", tmp_path, status_shim="auto")
    with zipfile.ZipFile(path) as fmu:
        assert "binaries/linux64/pythonfmu-export.so" not in fmu.namelist()


def test_a_failing_compiler_is_named_with_its_message(monkeypatch, tmp_path):
    script = tmp_path / "badcc"
    script.write_text("#!/bin/sh\necho 'badcc: no such luck' >&2\nexit 3\n")
    script.chmod(0o755)
    monkeypatch.setenv("CC", str(script))
    monkeypatch.setenv("ROBOPID_FMU_CACHE", "off")
    with pytest.raises(status_shim.StatusShimError, match=r"(?s)badcc.*exit 3.*no such luck"):
        status_shim.compile_shim()
    with pytest.raises(status_shim.StatusShimError, match="mode 'maybe'"):
        status_shim.shim_for_build("maybe")
    assert status_shim.shim_for_build("off") == (None, "status shim off")


def test_the_compiled_shim_is_cached_by_source_and_compiler(monkeypatch, tmp_path):
    monkeypatch.setenv("ROBOPID_FMU_CACHE", str(tmp_path))
    first = status_shim.compile_shim()
    cached = list((tmp_path / "status-shim").glob("*/status_shim.so"))
    assert len(cached) == 1 and cached[0].read_bytes() == first
    os.utime(cached[0], (1, 1))
    assert status_shim.compile_shim() == first
    assert cached[0].stat().st_mtime == 1  # read from the cache, not rebuilt
