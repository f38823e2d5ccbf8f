"""FMU states are handles the FMU owns (the status shim, docs/reliability.md "FMU states").

The host's state pointers are only compared with the instance's own list: a state freed twice,
set after it was freed, set into another instance, or a pointer that is no state at all, is
refused with fmi2Error and a message, never dereferenced. Serialized states carry a header
(tag, payload length, FNV-1a checksum): a buffer too small for fmi2SerializeFMUstate, and a
NULL, empty, short, long or corrupted buffer for fmi2DeSerializeFMUstate are refused.

Each case runs real FMUs through raw FMI calls (fmpy's ctypes binding) in a subprocess with
``MALLOC_CHECK_=3`` and ``MALLOC_PERTURB_`` set, so that glibc aborts on a double free or heap
corruption and freed memory is overwritten (a use-after-free then misbehaves instead of
happening to work). A random sequence of state operations mixed with steps is checked against a
reference model of which handles are live, and every restore against the trajectory recorded
when the state was taken.
"""

from __future__ import annotations

import sys

import pytest

from child import run_case

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4

pytestmark = [pytest.mark.fmu,
              pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the shim is built for Linux")]


# -- inside the subprocess -----------------------------------------------------------------------
def _start(host, name):
    host.instantiate(name)
    for call in (("SetupExperiment", 0, 0.0, 0.0, 0, 0.0), ("EnterInitializationMode",),
                 ("ExitInitializationMode",)):
        assert host.call(*call) == OK
    if "tau[1]" in host.type and "q_ref[1]" not in host.type:
        host.set("tau[1]", 0.5)  # the plant: a torque, so that steps move it
    else:
        host.set("q_ref[1]", 1.0)  # the controller: a set point


def _serialize(host, state):
    import ctypes

    size = ctypes.c_size_t()
    assert host.call("SerializedFMUstateSize", state, ctypes.byref(size)) == OK
    buffer = ctypes.create_string_buffer(size.value)
    status = host.call("SerializeFMUstate", state, buffer, size.value)
    return status, buffer.raw


def _deserialize(host, data, size=None, null=False):
    import ctypes

    state = ctypes.c_void_p()
    buffer = None if null else ctypes.create_string_buffer(data, len(data) or 1)
    status = host.call("DeSerializeFMUstate", buffer, len(data) if size is None else size, ctypes.byref(state))
    return status, state


def _case_misuse(path):
    import ctypes

    from test_fmu_reliability import Host

    host, out = Host(path), {}
    _start(host, "a")
    saved = ctypes.c_void_p()
    out["get"] = host.call("GetFMUstate", ctypes.byref(saved))
    kept = saved.value
    out["free"] = host.call("FreeFMUstate", ctypes.byref(saved))
    out["free_nulls_the_pointer"] = saved.value is None
    stale = ctypes.c_void_p(kept)
    out["free_again"] = host.call("FreeFMUstate", ctypes.byref(stale))
    out["set_freed"] = host.call("SetFMUstate", stale)
    out["size_of_freed"] = host.call("SerializedFMUstateSize", stale, ctypes.byref(ctypes.c_size_t()))
    junk = ctypes.create_string_buffer(b"\x01" * 256)
    out["set_not_a_state"] = host.call("SetFMUstate", ctypes.cast(junk, ctypes.c_void_p))
    out["set_wild_pointer"] = host.call("SetFMUstate", ctypes.c_void_p(0x10))
    out["free_null_state"] = host.call("FreeFMUstate", ctypes.byref(ctypes.c_void_p()))
    # a state of another instance of the same FMU
    other = Host(path)
    _start(other, "b")
    theirs = ctypes.c_void_p()
    assert other.call("GetFMUstate", ctypes.byref(theirs)) == OK
    out["set_other_instances_state"] = host.call("SetFMUstate", theirs)
    out["free_other_instances_state"] = host.call("FreeFMUstate", ctypes.byref(ctypes.c_void_p(theirs.value)))
    out["theirs_still_works"] = other.call("SetFMUstate", theirs)
    # serialization: the buffer is checked, and what comes back is checked
    mine = ctypes.c_void_p()
    host.call("GetFMUstate", ctypes.byref(mine))
    size = ctypes.c_size_t()
    host.call("SerializedFMUstateSize", mine, ctypes.byref(size))
    small = ctypes.create_string_buffer(size.value)
    out["serialize_too_small"] = host.call("SerializeFMUstate", mine, small, size.value - 1)
    out["serialize_null"] = host.call("SerializeFMUstate", mine, None, size.value)
    status, data = _serialize(host, mine)
    out["serialize"] = status
    out["header"] = data[:8].decode("ascii", "replace")
    out["deserialize"] = _deserialize(host, data)[0]
    out["deserialize_size_0"] = _deserialize(host, data, size=0)[0]
    out["deserialize_null"] = _deserialize(host, data, null=True)[0]
    out["deserialize_short"] = _deserialize(host, data[:-1])[0]
    out["deserialize_long"] = _deserialize(host, data + b"\0" * 64)[0]
    out["deserialize_huge_size"] = _deserialize(host, data, size=len(data) * 1000)[0]
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0x20
    out["deserialize_corrupted"] = _deserialize(host, bytes(flipped))[0]
    out["deserialize_headerless"] = _deserialize(host, data[24:])[0]
    out["deserialize_in_other_instance"] = _deserialize(other, data)[0]  # same FMU: allowed
    out["log"] = [(s, m) for s, m, _ in host.log if s >= ERROR]
    out["messages"] = [m for s, m, _ in host.log if s == ERROR]
    # freeing the instances with states left: the shim frees them
    host.free()
    other.free()
    return out


def _case_sequence(path, seed, length):
    """A random mix of get/set/free/serialize/deserialize of states and steps, checked against
    a model: every handle the model says is live restores the time and q it was taken at, every
    dead one is refused."""
    import ctypes
    import random

    from test_fmu_reliability import Host

    rng = random.Random(seed)
    host = Host(path)
    _start(host, "seq")
    live, dead = {}, []  # handle value -> (time, q) when taken
    t, h, k = 0.0, 1e-3, 0
    counts = {"step": 0, "get": 0, "set": 0, "free": 0, "serial": 0, "dead": 0}
    problems = []

    watched = ["q[1]", "q[2]", "q[3]"] if "q_ref[1]" not in host.type else ["tau[1]", "tau[2]", "u[1]"]

    def now():
        return host.get_many(watched)[1]

    for _ in range(length):
        action = rng.choice(["step"] * 3 + ["get", "set", "free", "serial", "dead"])
        if action == "step" or (action in ("set", "free", "serial") and not live) or (action == "dead" and not dead):
            status = host.call("DoStep", t, h, 1)
            if status != OK:
                problems.append(("step", status))
            t, k = t + h, k + 1
            counts["step"] += 1
            continue
        counts[action] += 1
        if action == "get":
            state = ctypes.c_void_p()
            if host.call("GetFMUstate", ctypes.byref(state)) != OK:
                problems.append(("get", None))
            live[state.value] = (t, now())
        elif action == "set":
            value = rng.choice(list(live))
            if host.call("SetFMUstate", ctypes.c_void_p(value)) != OK:
                problems.append(("set", value))
            t, q = live[value]
            if now() != q:
                problems.append(("restored q", now(), q))
        elif action == "free":
            value = rng.choice(list(live))
            if host.call("FreeFMUstate", ctypes.byref(ctypes.c_void_p(value))) != OK:
                problems.append(("free", value))
            del live[value]
            dead.append(value)
        elif action == "serial":
            value = rng.choice(list(live))
            status, data = _serialize(host, ctypes.c_void_p(value))
            status2, copy = _deserialize(host, data)
            if (status, status2) != (OK, OK):
                problems.append(("serial", status, status2))
            else:
                live[copy.value] = live[value]
        else:  # a freed handle: every use refused
            value = rng.choice(dead)
            if value in live:  # the allocator gave the address to a new handle: fine, it is live
                continue
            for call in (("SetFMUstate", ctypes.c_void_p(value)),
                         ("FreeFMUstate", ctypes.byref(ctypes.c_void_p(value)))):
                if host.call(*call) != ERROR:
                    problems.append(("dead handle accepted", call[0]))
    host.free()
    return {"counts": counts, "problems": problems}


# -- test side ----------------------------------------------------------------------------------
def _run(case, *args):
    """``_case_<case>(*args)`` in a fresh Python with glibc's heap checks on (tests/child.py)."""
    return run_case("test_fmu_states", case, *args, env={"MALLOC_CHECK_": "3", "MALLOC_PERTURB_": "165"})


@pytest.fixture(scope="module", params=["plant", "controller"])
def misuse(request, neuroarm3_fmus):
    return request.param, _run("misuse", str(neuroarm3_fmus[request.param]))


def test_state_misuse_is_refused_with_fmi2error_and_never_crashes(misuse):
    _, out = misuse
    assert out["get"] == OK and out["free"] == OK and out["free_nulls_the_pointer"]
    for case in ("free_again", "set_freed", "size_of_freed", "set_not_a_state", "set_wild_pointer",
                 "set_other_instances_state", "free_other_instances_state"):
        assert out[case] == ERROR, case
    assert out["free_null_state"] == OK  # FMI 2.0: a NULL state is ignored
    assert out["theirs_still_works"] == OK  # the refused free did not touch the other instance's state
    assert any("already freed, of another instance or FMU, or not a state" in m for m in out["messages"])


def test_serialization_checks_buffers_sizes_and_checksums(misuse):
    _, out = misuse
    assert out["serialize"] == OK and out["header"] == "RPIDSTA1"
    assert out["deserialize"] == OK and out["deserialize_in_other_instance"] == OK
    for case in ("serialize_too_small", "serialize_null", "deserialize_size_0", "deserialize_null",
                 "deserialize_short", "deserialize_long", "deserialize_huge_size", "deserialize_corrupted",
                 "deserialize_headerless"):
        assert out[case] == ERROR, case
    text = " ".join(out["messages"])
    assert "too small" in text and "checksum mismatch" in text and "header says" in text


@pytest.mark.parametrize("kind", ["plant", "controller"])
def test_random_state_sequences_keep_live_handles_exact_and_refuse_dead_ones(neuroarm3_fmus, kind):
    result = _run("sequence", str(neuroarm3_fmus[kind]), 20261217, 400)
    assert result["problems"] == []
    counts = result["counts"]
    assert counts["set"] > 20 and counts["free"] > 20 and counts["serial"] > 20 and counts["dead"] > 10, counts
