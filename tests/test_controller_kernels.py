"""Fused compiled controller path (robopid.control.kernels) against a reference Python law.

The reference (``ReferenceLaw``) is written here from the documented semantics (docs/controller.md:
exact ZOH step of filter and integral, bumpless reset, conditional integration, sample-and-hold
with a compensated clock, both inner-loop modes) and evaluates A, C qd and Q^g with the robot's
own methods. Both implementations of ComputedTorqueController — the fused kernels (nominal model a
``Robot``) and the Python path (a duck-typed robot) — must follow it to 1e-12 over randomized
call sequences. The FMU slave, driven in-process, must give bit-identical outputs to the class.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import robopid
from robopid.control import kernels
from robopid.control.computed_torque import ComputedTorqueController
from robopid.control.pid import ControllerError
from robopid.control.tuning import lambda_tuning
from robopid.errors import DimensionError

RTOL_CLOCK = 1e-6  # documented SAMPLE_TIME_RTOL


@pytest.fixture(scope="module")
def robot():
    return robopid.load_robot("neuroarm3")


class HiddenModel:
    """The same robot behind a duck-typed wrapper (no packed model): the Python path runs."""

    def __init__(self, robot):
        self._r = robot
        self.n = robot.n

    def inertia(self, q):
        return self._r.inertia(q)

    def coriolis_force(self, q, qd):
        return self._r.coriolis_force(q, qd)

    def gravity(self, q):
        return self._r.gravity(q)

    def with_mass_factors(self, f):
        return HiddenModel(self._r.with_mass_factors(f))


class ReferenceLaw:
    """Straightforward per-step implementation of the documented controller (independent code)."""

    def __init__(self, robot, gains, tau_max, mode, ts, anti_windup):
        self.r, self.g = robot, gains
        self.tau_max, self.mode, self.ts, self.aw = np.asarray(tau_max, float), mode, ts, anti_windup

    def reset(self, q, qd, q_ref):
        g = self.g
        self.q_f = np.array(q, float)
        self.z = g.kp * self.q_f / g.ki
        self.diag = np.diag(self.r.inertia(q)).copy()
        self.t = self.c = 0.0
        self.m = 0
        tau, u, free = self.law(q, qd)
        self.tau_held, self.u_held = tau, u
        self.sat = np.abs(free) > self.tau_max
        self.held = np.zeros(len(q), bool)

    def law(self, q, qd):
        g = self.g
        u = np.array([-g.kp * self.q_f[i] - g.kd * ((q[i] - self.q_f[i]) / g.Tf) + g.ki * self.z[i]
                      for i in range(len(q))])
        if self.mode == "pid_gravity":
            free = self.diag * u - self.r.gravity(q)
        else:
            free = self.r.inertia(q) @ u + self.r.coriolis_force(q, qd) - self.r.gravity(q)
        return np.minimum(np.maximum(free, -self.tau_max), self.tau_max), u, free

    def now(self):
        return self.t + self.c

    def output(self, q, qd, q_ref):
        if self.ts == 0.0 or self.m * self.ts <= self.now() + RTOL_CLOCK * self.ts:
            return self.law(q, qd)[:2]
        return self.tau_held.copy(), self.u_held.copy()

    def sample(self, q, qd, q_ref, h):
        Tf = self.g.Tf
        tau, u, free = self.law(q, qd)
        a = math.exp(-h / Tf)
        dev = self.q_f - q
        dz = h * (q_ref - q) - Tf * (-math.expm1(-h / Tf)) * dev  # ∫ (q_ref − q_f(t)) dt, exact
        up, lo = free > self.tau_max, free < -self.tau_max
        held = self.aw & ((up & (dz > 0)) | (lo & (dz < 0)))
        self.q_f = q + a * dev
        self.z = self.z + np.where(held, 0.0, dz)
        self.tau_held, self.u_held, self.sat, self.held = tau, u, up | lo, held

    def tick(self, h):
        t = self.t + h  # Neumaier summation
        self.c += (self.t - t) + h if abs(self.t) >= abs(h) else (h - t) + self.t
        self.t = t

    def advance(self, q, qd, q_ref, h):
        if self.ts == 0.0:
            if h > 0.0:
                self.sample(q, qd, q_ref, h)
                self.tick(h)
            return
        t_end = self.now() + h
        while self.m * self.ts < t_end - RTOL_CLOCK * self.ts:
            self.sample(q, qd, q_ref, self.ts)
            self.m += 1
        self.tick(h)


# mode, sample time (s), anti-windup, torque limits (N·m; near the gravity torques (0, 1.27, 0.77) at
# the start, so that the joints go in and out of saturation), nominal mass factor
CASES = [
    ("computed_torque", 0.0, True, [0.05, 1.4, 0.9], None),
    ("computed_torque", 0.0, False, [0.05, 1.4, 0.9], [1.2, 0.9, 1.1]),
    ("computed_torque", 0.007, True, [0.05, 1.4, 0.9], None),
    ("pid_gravity", 0.0, True, [0.05, 1.4, 0.9], [0.8, 1.0, 1.3]),
    ("pid_gravity", 0.004, True, [np.inf, 1.4, 0.9], None),
    ("pid_gravity", 0.004, False, [np.inf, np.inf, np.inf], None),
]


def _assert_same_state(ctrl, ref, label):
    st = ctrl.get_state()
    for key, value in (("q_f", ref.q_f), ("z", ref.z), ("tau_held", ref.tau_held), ("u_held", ref.u_held)):
        np.testing.assert_allclose(st[key], value, rtol=1e-12, atol=1e-12, err_msg=f"{label}: {key}")
    assert st["saturated"] == ref.sat.tolist(), label
    assert st["integral_held"] == ref.held.tolist(), label
    assert st["next_sample"] == ref.m and st["time_s"] == ref.t and st["time_compensation_s"] == ref.c, label


@pytest.mark.parametrize("case", range(len(CASES)))
def test_both_paths_follow_the_reference_law_on_random_sequences(robot, case):
    mode, ts, aw, tau_max, factor = CASES[case]
    gains = lambda_tuning(0.3)
    rng = np.random.default_rng(100 + case)
    nominal = robot if factor is None else robot.with_mass_factors(factor)
    ref = ReferenceLaw(nominal, gains, tau_max, mode, ts, aw)
    fused = ComputedTorqueController(robot, gains, tau_max=tau_max, mode=mode, sample_time_s=ts,
                                     anti_windup=aw, nominal_mass_factor=factor)
    python = ComputedTorqueController(HiddenModel(robot), gains, tau_max=tau_max, mode=mode,
                                      sample_time_s=ts, anti_windup=aw, nominal_mass_factor=factor)
    assert fused.fused and not python.fused
    q, qd, r = np.array([0.0, math.pi / 4, 0.0]), np.zeros(3), np.array([0.8, 0.3, -0.6])
    for c in (ref, fused, python):
        c.reset(q, qd, r)
    seen_toggles = seen_held = 0
    last_sat = ref.sat.copy()
    for k in range(300):
        h = float(rng.choice([1e-3, 2.5e-3, 0.01, 0.0], p=[0.5, 0.25, 0.2, 0.05]))
        pattern = rng.integers(4)  # 0: output, advance; 1: output twice; 2: advance only; 3: inputs change in between
        if pattern != 2:
            expected = ref.output(q, qd, r)
            for c in (fused, python):
                tau, u = c.output(q, qd, r)
                np.testing.assert_allclose(tau, expected[0], rtol=1e-12, atol=1e-12, err_msg=f"step {k}")
                np.testing.assert_allclose(u, expected[1], rtol=1e-12, atol=1e-12, err_msg=f"step {k}")
                if pattern == 1:
                    tau2, u2 = c.output(q, qd, r)
                    assert tau2.tobytes() == tau.tobytes() and u2.tobytes() == u.tobytes()
        if pattern == 3:
            q = q + rng.normal(scale=1e-3, size=3)
        for c in (ref, fused, python):
            c.advance(q, qd, r, h)
        _assert_same_state(fused, ref, f"fused, step {k}")
        _assert_same_state(python, ref, f"python, step {k}")
        seen_toggles += int(np.sum(ref.sat != last_sat))
        last_sat = ref.sat.copy()
        seen_held += int(ref.held.any())
        # the measured state wanders (a crude plant: enough to move through saturation and back)
        qd = qd + rng.normal(scale=0.05, size=3)
        q = q + 1e-3 * qd + rng.normal(scale=2e-3, size=3)
        if k == 150:
            r = -r
    if np.isfinite(tau_max).any():
        assert seen_toggles > (10 if aw else 1), "the sequence did not move in and out of saturation"
        if aw:
            assert seen_held > 0, "anti-windup never held an integral"


def test_fused_path_is_chosen_only_for_a_plain_robot(robot):
    gains = lambda_tuning(0.5)
    assert ComputedTorqueController(robot, gains).fused
    assert ComputedTorqueController(robot, gains, nominal_mass_factor=[1.1, 1.0, 0.9]).fused
    assert not ComputedTorqueController(HiddenModel(robot), gains).fused

    class Heavier(type(robot)):
        __slots__ = ()

        def gravity(self, q):
            return 2.0 * super().gravity(q)

    heavier = Heavier(robot.model)
    ctrl = ComputedTorqueController(heavier, gains)
    assert not ctrl.fused  # an overridden model method is honoured
    q0 = np.array([0.0, 0.5, 0.0])
    ctrl.reset(q0, np.zeros(3), q0)
    np.testing.assert_allclose(ctrl.output(q0, np.zeros(3), q0)[0], -2.0 * robot.gravity(q0), rtol=1e-12)
    with pytest.raises(ControllerError, match="no fused kernel path"):
        ctrl.kernel_arrays()


# -- the memo: law evaluated once per state and input bit pattern ------------------------------
X0 = np.array([0.01, 0.7, -0.02, 0.1, -0.2, 0.05, 1.0, 1.0, 1.0])


def _kernel_setup(robot, x=X0):
    ctrl = ComputedTorqueController(robot, lambda_tuning(0.5))
    x = np.array(x, dtype=float)
    ctrl.reset(x[:3], x[3:6], x[6:])
    P, C, S, out = ctrl.kernel_arrays()
    return ctrl, P, C, S, out, x


def test_advance_reuses_the_output_of_the_same_instant_and_inputs(robot):
    ctrl, P, C, S, out, x = _kernel_setup(robot)
    n = 3
    S[n:2 * n] += 0.3  # move the integral by hand (then the memo must be dropped)
    kernels.invalidate(out)
    assert kernels.output(P, C, S, x, out) == 0
    out[:n] = 123.0  # poison the memoised torque: a reuse is visible in tau_held
    assert kernels.output(P, C, S, x, out) == 0 and np.all(out[:n] == 123.0)  # memo hit
    assert kernels.advance(P, C, S, x.copy(), 1e-3, out) == 0
    assert np.all(S[2 * n:3 * n] == 123.0), "advance did not reuse the output of this instant"


@pytest.mark.parametrize("change", ["one ulp", "sign of zero"])
def test_inputs_differing_in_any_bit_are_new_inputs(robot, change):
    x = X0.copy()
    if change == "sign of zero":
        x[4] = 0.0
    ctrl, P, C, S, out, x = _kernel_setup(robot, x)
    n = 3
    assert kernels.output(P, C, S, x, out) == 0
    out[:n] = 123.0
    y = x.copy()
    y[4] = np.nextafter(x[4], 1.0) if change == "one ulp" else -0.0
    ref = ComputedTorqueController(HiddenModel(robot), lambda_tuning(0.5))
    ref.set_state(ctrl.get_state())
    assert kernels.advance(P, C, S, y, 1e-3, out) == 0
    ref.advance(y[:3], y[3:6], y[6:], 1e-3)
    assert not np.any(S[2 * n:3 * n] == 123.0), "a memo was reused for different inputs"
    np.testing.assert_allclose(ctrl.get_state()["tau_held"], ref.get_state()["tau_held"], rtol=1e-12)


def test_set_state_drops_the_memo(robot):
    ctrl, P, C, S, out, x = _kernel_setup(robot)
    st = ctrl.get_state()
    st["z"] = [v + 0.5 for v in st["z"]]
    ctrl.output(x[:3], x[3:6], x[6:])
    ctrl.set_state(st)
    tau, u = ctrl.output(x[:3], x[3:6], x[6:])
    ref = ComputedTorqueController(HiddenModel(robot), lambda_tuning(0.5))
    ref.reset(x[:3], x[3:6], x[6:])
    ref.set_state(st)
    np.testing.assert_allclose(u, ref.output(x[:3], x[3:6], x[6:])[1], rtol=1e-13)
    assert abs(u[0]) > 0.1  # the changed integral shows


# -- errors --------------------------------------------------------------------------------------
@pytest.mark.parametrize("make", [lambda r: r, HiddenModel], ids=["fused", "python"])
def test_errors_name_variable_joint_and_value(robot, make):
    ctrl = ComputedTorqueController(make(robot), lambda_tuning(0.5))
    z3 = np.zeros(3)
    with pytest.raises(ControllerError, match="before reset"):
        ctrl.advance(z3, z3, z3, 1e-3)
    ctrl.reset(z3, z3, z3)
    with pytest.raises(ControllerError, match=r"q_ref\[2\] \(joint 2\) is nan; expected a finite value"):
        ctrl.output(z3, z3, [0.0, math.nan, 0.0])
    with pytest.raises(ControllerError, match=r"qd\[3\] \(joint 3\) is -inf"):
        ctrl.advance(z3, [0.0, 0.0, -math.inf], z3, 1e-3)
    with pytest.raises(ControllerError, match=r"step size h must be a finite number of seconds ≥ 0, got nan"):
        ctrl.advance(z3, z3, z3, math.nan)
    with pytest.raises(ControllerError, match=r"step size h .* got 'x'"):
        ctrl.advance(z3, z3, z3, "x")
    # a non-finite input is reported before a wrong size of a later argument, as before
    with pytest.raises(ControllerError, match=r"q\[1\]"):
        ctrl.output([math.nan, 0, 0], [0, 0], z3)
    with pytest.raises(DimensionError, match=r"qd: expected \(3,\), got \(2,\)"):
        ctrl.output(z3, [0, 0], z3)
    assert ctrl.get_state()["time_s"] == 0.0  # nothing advanced by the failed calls


def test_a_singular_nominal_inertia_is_reported_at_reset(robot):
    class Massless(HiddenModel):
        def inertia(self, q):
            return 0.0 * self._r.inertia(q)

    with pytest.raises(ControllerError, match=r"nominal inertia diagonal at q = .* must be positive and finite, got \[0.0"):
        ComputedTorqueController(Massless(robot), lambda_tuning(0.5)).reset(np.zeros(3), np.zeros(3), np.zeros(3))
    ctrl = ComputedTorqueController(robot, lambda_tuning(0.5))
    P, C, S, out = ctrl.kernel_arrays()
    P = P.copy()
    P[:-1, 10:20] = 0.0  # no mass, no inertia
    x = np.zeros(9)
    status = kernels.reset(P, C, S, x, out)
    assert status % 8 == kernels.ERR_INERTIA and status // 8 == 0
    msg = str(kernels.status_error(status, x, out))
    assert "nominal inertia diagonal at q = [0.0, 0.0, 0.0] must be positive and finite, got [0.0, 0.0, 0.0]" in msg


def test_status_codes_decode():
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    out = np.zeros(kernels.out_size(2))
    out[4 + 1] = math.inf
    assert "tau[2] is inf" in str(kernels.status_error(kernels.ERR_TORQUE + 8 * 1, x, out))
    assert "q_ref[1] (joint 1)" in str(kernels.status_error(kernels.ERR_INPUT + 8 * 4, x, out))
    msg = str(kernels.status_error(kernels.ERR_INPUT + 8 * 3, x, out, names=("a", "b", "c")))
    assert msg.startswith("b[2] (joint 2) is 3.0")


# -- state -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode,ts", [("computed_torque", 0.0), ("pid_gravity", 0.007)])
def test_fused_state_round_trip_is_bitwise(robot, mode, ts):
    make = lambda: ComputedTorqueController(robot, lambda_tuning(0.3), tau_max=[0.5, 3.0, 0.3], mode=mode,
                                            sample_time_s=ts)
    a = make()
    rng = np.random.default_rng(9)
    a.reset([0.1, 0.6, 0.0], np.zeros(3), [1.0, -1.0, 0.5])
    for _ in range(41):
        x = rng.normal(size=9)
        a.output(x[:3], x[3:6], x[6:])
        a.advance(x[:3], x[3:6], x[6:], 0.003)
    text = json.dumps(a.get_state(), allow_nan=False)
    b = make()
    b.set_state(json.loads(text))
    assert json.dumps(b.get_state(), allow_nan=False) == text
    for _ in range(30):
        x = rng.normal(size=9)
        ta, ua = a.output(x[:3], x[3:6], x[6:])
        tb, ub = b.output(x[:3], x[3:6], x[6:])
        assert ta.tobytes() == tb.tobytes() and ua.tobytes() == ub.tobytes()
        a.advance(x[:3], x[3:6], x[6:], 0.003)
        b.advance(x[:3], x[3:6], x[6:], 0.003)
    assert a.get_state() == b.get_state()
    assert a.pid.q_f.tolist() == a.get_state()["q_f"]  # the LambdaPID view is the current state


# -- the FMU slave in-process ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def resources(tmp_path_factory, robot):
    from robopid.fmus.runtime.robot_json import chain_to_json
    from robopid.fmus.runtime.slave_base import ROBOT_FILE

    folder = tmp_path_factory.mktemp("resources")
    (folder / ROBOT_FILE).write_text(chain_to_json(robot.model), encoding="utf-8")
    return str(folder)


def _vrs(slave, names):
    by_name = {v.name: v.value_reference for v in slave.vars.values()}
    return [by_name[name] for name in names]


def test_slave_equals_the_controller_bitwise_and_names_bad_inputs(resources, robot):
    from robopid.fmus.runtime.controller import ControllerSlave

    names = [f"{g}[{j}]" for g in ("q", "qd", "q_ref") for j in (1, 2, 3)]
    outs = [f"{g}[{j}]" for g in ("tau", "u") for j in (1, 2, 3)]
    slave = ControllerSlave(instance_name="ctrl", resources=resources)
    vin, vout = _vrs(slave, names), _vrs(slave, outs)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    tau_max = [0.5, 3.0, 0.3]
    slave.set_real(_vrs(slave, ["tau_max[1]", "tau_max[2]", "tau_max[3]", "sample_time", "lambda"]),
                   tau_max + [0.004, 0.3])
    x = np.array([0.0, math.pi / 4, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5])
    slave.set_real(vin, x.tolist())
    slave.exit_initialization_mode()
    ctrl = ComputedTorqueController(robot, lambda_tuning(0.3), tau_max=tau_max, sample_time_s=0.004)
    ctrl.reset(x[:3], x[3:6], x[6:])
    rng = np.random.default_rng(11)
    t = 0.0
    for k in range(200):
        h = float(rng.choice([1e-3, 3e-3]))
        x[:6] += rng.normal(scale=0.01, size=6)
        slave.set_real(vin, x.tolist())
        if k % 2:  # masters read before or after the step
            got = slave.get_real(vout)
            tau, u = ctrl.output(x[:3], x[3:6], x[6:])
            assert got == tau.tolist() + u.tolist()
        assert slave.do_step(t, h)
        ctrl.advance(x[:3], x[3:6], x[6:], h)
        t += h
        got = slave.get_real(vout)
        tau, u = ctrl.output(x[:3], x[3:6], x[6:])
        assert got == tau.tolist() + u.tolist(), f"step {k}"
    assert slave._law.get_state() == ctrl.get_state()
    # FMU state through bytes: bitwise
    blob = slave._fmu_state_to_bytes(slave._get_fmu_state())
    before = slave.get_real(vout)
    assert slave.do_step(t, 1e-3)
    slave._set_fmu_state(slave._fmu_state_from_bytes(blob))
    assert slave.get_real(vout) == before
    assert slave.get_real(vin) == x.tolist()
    # a bad input is refused at fmi2SetReal and named (docs/reliability.md): the outputs stay those
    # of the last accepted inputs, and doStep fails (fmi2Discard) without advancing until it is fixed
    logged = []
    slave.log = lambda message, *args, **kwargs: logged.append(message)
    good = slave.get_real(vout)
    slave.set_real(_vrs(slave, ["qd[2]"]), [math.nan])
    assert any("qd[2]" in m and "nan" in m for m in logged)
    assert slave.get_real(vout) == good
    state = slave._law.get_state()
    assert not slave.do_step(t, 1e-3)
    assert "qd[2]" in logged[-1] and slave._law.get_state() == state
    slave.set_real(_vrs(slave, ["qd[2]"]), [0.0])
    assert not slave.do_step(t, -1e-3)
    assert "step size h" in logged[-1]
    assert slave.do_step(t, 1e-3)
    # one fmi2SetReal/GetReal call mixing inputs with parameters/calculated parameters
    # (lambda is a fixed parameter: after initialization it is read, not set)
    with pytest.raises(Exception, match="lambda is a fixed parameter"):
        slave.set_real(_vrs(slave, ["q[1]", "lambda", "q[3]"]), [0.25, 0.3, -0.25])
    slave.set_real(_vrs(slave, ["q[1]", "q[3]"]), [0.25, -0.25])
    lam = slave.get_real(_vrs(slave, ["lambda"]))[0]
    assert slave.get_real(_vrs(slave, ["q[1]", "kp", "q[3]", "tau[1]"]))[:3] == [0.25, 1 / lam**2, -0.25]
    x = np.array(slave.get_real(vin))
    assert x[0] == 0.25 and x[2] == -0.25
    ctrl.set_state(slave._law.get_state())
    tau, u = ctrl.output(x[:3], x[3:6], x[6:])
    assert slave.get_real(vout) == tau.tolist() + u.tolist()
    with pytest.raises(Exception, match="is a Integer variable, not Real"):
        slave.get_real(_vrs(slave, ["tau[1]", "mode"]))


# -- numba cache guard -------------------------------------------------------------------------------
def test_cache_is_dropped_when_the_dynamics_kernels_change(tmp_path):
    """The kernels compile robopid.dynamics.kernels into themselves; numba alone would keep a stale
    cache after an edit of that file. The guard stores its source hash and flushes on a mismatch."""
    import hashlib
    from pathlib import Path

    from child import clean_env, run_python

    pytest.importorskip("numba")
    src = Path(kernels.__file__).resolve().parents[2]
    code = ("import robopid.control.kernels as k, sys; "
            "print('PATH=' + k.output._cache.cache_path)")
    env = clean_env({"NUMBA_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(src)})

    def run():
        proc = run_python(code, env=env, timeout=300)
        assert proc.returncode == 0, proc.stderr
        return Path(proc.stdout.split("PATH=")[1].strip())

    cache = run()
    marker = cache / "robopid.control.kernels.dependencies"
    stamp = hashlib.sha256(Path(kernels._dyn.__file__).read_bytes()).hexdigest()
    assert marker.read_text() == stamp
    index = sorted(cache.glob("kernels.output-*.nbi"))
    assert index, "flush wrote no index for output"
    index[0].write_bytes(b"stale")  # a corrupt/stale index: would be kept if the stamp matched
    run()
    assert index[0].read_bytes() == b"stale"  # same dynamics source: nothing flushed
    marker.write_text("an older dynamics source")
    run()
    assert marker.read_text() == stamp and index[0].read_bytes() != b"stale"
