"""Loop functions, Ms/Mn and closed-form responses against python-control, scipy.signal and
exact algebra built independently here."""

from __future__ import annotations

import math
from fractions import Fraction

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

import robopid
from robopid.control.analysis import (
    SpecificationError,
    choose_lambda,
    closed_loop_poles,
    is_closed_loop_stable,
    load_disturbance_step_response,
    load_disturbance_transfer_function,
    loop_functions,
    max_sensitivity,
    noise_sensitivity,
    reference_step_response,
    reference_transfer_function,
    sensitivity_peak,
)
from robopid.control.tuning import PIDGains, discrete_controller_ss, lambda_tuning
from robopid.errors import TuningError

RNG = np.random.default_rng(7)


# ----------------------------------------------------------------------------- references


def pc_continuous(g):
    """Plant, controller and loop functions built with python-control (eq 14-16, 26)."""
    G = control.tf([1.0], [1.0, 0.0, 0.0])
    C = control.tf([g.kd, g.kp, g.ki], [g.Tf, 1.0, 0.0])
    L = C * G
    return {
        "plant": G,
        "controller": C,
        "loop": L,
        "sensitivity": control.feedback(control.tf([1.0], [1.0]), L),
        "complementary_sensitivity": control.feedback(L, 1),
        "load_disturbance": control.feedback(G, C),
        "noise": -control.feedback(C, G),
    }


def independent_discrete_controller(g, h):
    """ZOH discretisation of the eq 13 law via the matrix exponential, as a python-control tf.

    States [q_f, z], input q (set point 0), output u; returns C_d with u = -C_d q.
    """
    A = np.array([[-1.0 / g.Tf, 0.0], [-1.0, 0.0]])
    B = np.array([[1.0 / g.Tf], [0.0]])
    Cm = np.array([[-g.kp + g.kd / g.Tf, g.ki]])
    D = np.array([[-g.kd / g.Tf]])
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2:] = A, B
    E = scipy.linalg.expm(M * h)
    return -control.ss2tf(control.ss(E[:2, :2], E[:2, 2:], Cm, D, h))


def pc_sampled_sensitivity(g, h, delay_steps=0):
    Gz = control.c2d(control.tf([1.0], [1.0, 0.0, 0.0]), h, method="zoh")
    Cz = independent_discrete_controller(g, h)
    L = Cz * Gz
    for _ in range(delay_steps):
        L = L * control.tf([1.0], [1.0, 0.0], h)
    return control.feedback(control.tf([1.0], [1.0], h), L), Cz, Gz, L


def dense_max(sys, omega):
    return float(np.max(control.frequency_response(sys, omega).magnitude))


def sampled_reference(name, g, h, delay_steps, omega):
    """Sampled-loop function at exp(iωh) from python-control's c2d pieces, combined here.

    python-control's ``feedback`` expands the closed loop into one polynomial ratio, which
    loses ~1e-9 relative accuracy near z = 1 (fourfold pole cluster when h ≪ λ); evaluating
    the low-order pieces C_d(z), G(z) separately and combining them avoids that.
    """
    _, Cz, Gz, _ = pc_sampled_sensitivity(g, h, delay_steps)
    z = np.exp(1j * np.asarray(omega, dtype=float) * h)
    C, G = np.asarray(Cz(z)), np.asarray(Gz(z))
    L = C * G * z ** (-delay_steps)
    return {
        "plant": G,
        "controller": C,
        "loop": L,
        "sensitivity": 1.0 / (1.0 + L),
        "load_disturbance": G / (1.0 + L),
        "noise": -C / (1.0 + L),
    }[name]


IDEAL_MS_GRID = None


def ideal_ms_reference():
    """Ms of the λ = 1 loop from python-control on a dense log grid (peak near ω = 2)."""
    global IDEAL_MS_GRID
    if IDEAL_MS_GRID is None:
        S = pc_continuous(lambda_tuning(1.0))["sensitivity"]
        IDEAL_MS_GRID = dense_max(S, np.logspace(-2, 2, 400001))
    return IDEAL_MS_GRID


# ----------------------------------------------------------------------------- loop functions


@pytest.mark.parametrize("lam", [0.5, 0.1, 0.013])
@pytest.mark.parametrize(
    "name", ["plant", "controller", "loop", "sensitivity", "complementary_sensitivity", "load_disturbance", "noise"]
)
def test_continuous_loop_functions_match_python_control(lam, name):
    g = lambda_tuning(lam)
    lf = loop_functions(g)
    s = (RNG.normal(size=8) + 1j * RNG.normal(size=8)) * 3.0 / lam
    reference = np.array([complex(np.squeeze(pc_continuous(g)[name](si))) for si in s])
    np.testing.assert_allclose(lf.__getattribute__(name)(s), reference, rtol=1e-9)
    omega = np.logspace(-2, 2, 7) / lam
    np.testing.assert_allclose(lf.frequency_response(name, omega), lf.__getattribute__(name)(1j * omega), rtol=1e-12)


@pytest.mark.parametrize("lam, h, d", [(0.1, 1e-3, 0), (0.02, 1e-3, 1), (0.05, 4e-3, 2)])
@pytest.mark.parametrize("name", ["plant", "controller", "loop", "sensitivity", "load_disturbance", "noise"])
def test_sampled_loop_functions_match_python_control(lam, h, d, name):
    g = lambda_tuning(lam)
    lf = loop_functions(g, h, d)
    S, Cz, Gz, L = pc_sampled_sensitivity(g, h, d)
    delay = control.tf([1.0], [1.0] + [0.0] * d, h) if d else control.tf([1.0], [1.0], h)
    refs = {  # python-control's own closed-loop algebra (accurate to ~1e-6 near z = 1)
        "plant": Gz,
        "controller": Cz,
        "loop": L,
        "sensitivity": S,
        "load_disturbance": control.feedback(Gz, Cz * delay),
        "noise": -control.feedback(Cz, Gz * delay),
    }
    omega = np.geomspace(0.3 / lam, 0.9 * math.pi / h, 9)  # c2d places the ZOH zero at -1 only to ~1e-10
    z = np.exp(1j * omega * h)
    reference = np.array([complex(np.squeeze(refs[name](zi))) for zi in z])
    np.testing.assert_allclose(lf.frequency_response(name, omega), reference, rtol=1e-5)
    composed = sampled_reference(name, g, h, d, omega)
    # c2d's plant coefficients carry ~3e-10 relative error (h²/2 from expm): compare to 1e-8
    np.testing.assert_allclose(lf.frequency_response(name, omega), composed, rtol=1e-8)
    np.testing.assert_allclose(lf.__getattribute__(name)(z), composed, rtol=1e-8)
    # at Nyquist the ZOH plant has its zero: S = 1, G_d = 0, noise = -C_d(-1)
    nyquist = lf.frequency_response(name, math.pi / h)
    expected = {"plant": 0.0, "loop": 0.0, "sensitivity": 1.0, "load_disturbance": 0.0}
    if name in expected:
        assert abs(nyquist - expected[name]) < 1e-12
    elif name == "noise":
        assert nyquist == pytest.approx(-lf.controller(-1.0), rel=1e-12)


def test_load_disturbance_closed_form_eq23():
    """G/(1+CG) == λ³ s (λs + 4)/(λs + 1)⁴: eq 23 with k_u = 1 for G = 1/s²."""
    for lam in [0.5, 0.1, 0.037]:
        lf = loop_functions(lambda_tuning(lam))
        s = (RNG.normal(size=10) + 1j * RNG.normal(size=10)) / lam
        np.testing.assert_allclose(lf.load_disturbance(s), lam**3 * s * (lam * s + 4) / (lam * s + 1) ** 4, rtol=1e-11)


def _pmul(a, b):
    out = [Fraction(0)] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            out[i + j] += x * y
    return out


@pytest.mark.parametrize("lam", [Fraction(1, 2), Fraction(1, 10), Fraction(7, 3), Fraction(2, 1000), Fraction(5)])
def test_reference_transfer_function_exact(lam):
    """q/q_ref with the set point only in the integral (eq 13) == (λs/4 + 1)/(λs + 1)⁴, exactly.

    Block diagram: q = G (ki/s · q_ref - C q)  ⇒  q/q_ref = ki (Tf s + 1) / (Tf s⁴ + s³ + kd s² + kp s + ki).
    The cross-multiplied identity is checked in rational arithmetic; both sides are polynomials
    in λ of bounded degree, so five distinct λ values prove it for all λ.
    """
    kd, kp, ki, Tf = Fraction(3, 2) / lam, 1 / lam**2, 1 / (4 * lam**3), lam / 4
    lhs_num, lhs_den = [ki * Tf, ki], [Tf, Fraction(1), kd, kp, ki]
    rhs_num = [lam / 4, Fraction(1)]
    rhs_den = [Fraction(1)]
    for _ in range(4):
        rhs_den = _pmul(rhs_den, [lam, Fraction(1)])
    assert _pmul(lhs_num, rhs_den) == _pmul(rhs_num, lhs_den)


def test_reference_transfer_function_block_diagram():
    """The same from python-control's block algebra, evaluated at random s."""
    lam = 0.3
    g = lambda_tuning(lam)
    G = control.tf([1.0], [1.0, 0.0, 0.0])
    F = control.tf([1.0], [g.Tf, 1.0])  # q_f = F q
    feedback_path = (control.tf([g.kd, g.kp], [1.0]) + control.tf([g.ki], [1.0, 0.0])) * F
    # q = G (ki/s · q_ref - feedback_path · q)
    T_ref = control.tf([g.ki], [1.0, 0.0]) * control.feedback(G, feedback_path)
    num, den = reference_transfer_function(lam)
    s = (RNG.normal(size=10) + 1j * RNG.normal(size=10)) / lam
    ours = np.polyval(num, s) / np.polyval(den, s)
    np.testing.assert_allclose(ours, [complex(np.squeeze(T_ref(si))) for si in s], rtol=1e-9)
    np.testing.assert_allclose(ours, (lam * s / 4 + 1) / (lam * s + 1) ** 4, rtol=1e-12)


# ----------------------------------------------------------------------------- time responses


@pytest.mark.parametrize("lam", [0.5, 0.1, 0.01])
def test_step_responses_match_scipy(lam):
    g = lambda_tuning(lam)
    t = np.linspace(0.0, 15.0 * lam, 1501)
    # references from python-control block algebra, simulated by scipy.signal
    G = control.tf([1.0], [1.0, 0.0, 0.0])
    C = control.tf([g.kd, g.kp, g.ki], [g.Tf, 1.0, 0.0])
    T_ref = control.minreal(control.tf([g.ki], [1.0, 0.0]) * control.feedback(G, C), verbose=False)
    G_d = control.minreal(control.feedback(G, C), verbose=False)
    for sys, ours, scale in (
        (T_ref, reference_step_response, 1.0),
        (G_d, load_disturbance_step_response, lam**2),
    ):
        num, den = np.squeeze(sys.num[0][0]), np.squeeze(sys.den[0][0])
        _, y = scipy.signal.step((num, den), T=t)
        np.testing.assert_allclose(ours(lam, t), y, atol=1e-8 * scale)
        _, yd = scipy.signal.impulse((num, den), T=t)
        np.testing.assert_allclose(ours(lam, t, derivative=True), yd, atol=1e-8 * scale / lam)


def test_step_response_shape_shift_and_amplitude():
    lam = 0.2
    t = np.linspace(-1.0, 4.0, 505).reshape(5, 101)
    y = reference_step_response(lam, t, amplitude=2.5, t_step=1.0)
    assert y.shape == t.shape
    assert np.all(y[t < 1.0] == 0.0)
    np.testing.assert_allclose(y, 2.5 * reference_step_response(lam, np.maximum(t - 1.0, 0.0)), rtol=1e-15)
    # monotone (no overshoot), starts as τ³/24, settles to the amplitude
    flat = reference_step_response(lam, np.linspace(0, 20 * lam, 4001))
    assert np.all(np.diff(flat) >= 0.0) and flat[-1] == pytest.approx(1.0, abs=1e-5)
    tau = 1e-3
    assert reference_step_response(lam, tau * lam) == pytest.approx(tau**3 / 24.0, rel=1e-3)
    # scalar in, 0-d out
    assert np.ndim(reference_step_response(lam, 0.3)) == 0


def test_load_disturbance_peak():
    lam = 0.1
    t = np.linspace(0.0, 10 * lam, 200001)
    y = load_disturbance_step_response(lam, t, amplitude=3.0)
    i = int(np.argmax(y))
    assert t[i] / lam == pytest.approx(1.0 + math.sqrt(3.0), abs=1e-4)
    r = 1.0 + math.sqrt(3.0)
    assert y[i] == pytest.approx(3.0 * lam**2 * math.exp(-r) * r**2 * (1 + r) / 2, rel=1e-9)
    assert y[i] == pytest.approx(3.0 * 0.906527 * lam**2, rel=1e-6)


def test_transfer_function_coefficients():
    num, den = load_disturbance_transfer_function(0.5)
    np.testing.assert_allclose(den, np.poly([-2.0] * 4) * 0.5**4, rtol=1e-14)
    np.testing.assert_allclose(num, [0.5**4, 4 * 0.5**3, 0.0], rtol=1e-14)
    with pytest.raises(TuningError, match="λ"):
        reference_step_response(-1.0, [0.0])
    with pytest.raises(TuningError, match="t_step"):
        reference_step_response(1.0, [0.0], t_step=float("nan"))


def _simulate_sampled_loop(lam, h, t_end, q0=0.2, q1=1.0):
    """The discrete PID law on the exactly-sampled double integrator (a co-simulation in miniature)."""
    dc = discrete_controller_ss(lambda_tuning(lam), h)
    x, q, v = dc.initial_state(q0), q0, 0.0
    n = int(round(t_end / h))
    out = np.empty(n + 1)
    for k in range(n + 1):
        out[k] = q
        u = dc.output(x, q1, q)
        x = dc.update(x, q1, q)
        q, v = q + h * v + 0.5 * h * h * u, v + h * u
    return np.arange(n + 1) * h, out


def test_sampled_loop_converges_to_analytic_response():
    lam = 0.1
    errors = []
    for h in (4e-3, 2e-3, 1e-3):
        t, q = _simulate_sampled_loop(lam, h, 1.5)
        errors.append(np.max(np.abs(q - (0.2 + 0.8 * reference_step_response(lam, t)))))
    assert errors[-1] < 0.01 * 0.8
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.1)  # first order in h
    assert errors[1] / errors[2] == pytest.approx(2.0, rel=0.1)


# ----------------------------------------------------------------------------- Ms


def test_ideal_ms_matches_python_control_and_is_lambda_invariant():
    reference = ideal_ms_reference()
    for lam in [1.0, 0.5, 0.1, 0.01, 3.7]:
        peak = sensitivity_peak(lambda_tuning(lam))
        assert peak.value == pytest.approx(reference, abs=1e-6)
        assert peak.value >= reference - 1e-12  # a grid can only under-estimate a maximum
        assert peak.value == pytest.approx(sensitivity_peak(lambda_tuning(1.0)).value, rel=1e-10)
        assert peak.omega * lam == pytest.approx(2.0, rel=1e-5)
    assert robopid.max_sensitivity(lambda_tuning(0.5)) == pytest.approx(1.4310835, abs=1e-6)


def test_ms_of_general_gains_matches_python_control():
    g = PIDGains(kp=2.0, ki=0.3, kd=2.5, Tf=0.05)
    S = pc_continuous(g)["sensitivity"]
    assert max_sensitivity(g) == pytest.approx(dense_max(S, np.logspace(-3, 3, 400001)), abs=1e-6)


@pytest.mark.parametrize("lam, h, d", [(0.1, 1e-3, 0), (0.02, 1e-3, 0), (0.01, 1e-3, 0), (0.05, 1e-3, 1), (0.5, 1e-2, 0), (0.2, 1e-2, 1)])
def test_sampled_ms_matches_python_control(lam, h, d):
    g = lambda_tuning(lam)
    S, *_ = pc_sampled_sensitivity(g, h, d)
    omega = np.geomspace(1e-2 / lam, math.pi / h, 400001)
    assert max_sensitivity(g, h, d) == pytest.approx(dense_max(S, omega), abs=1e-6)
    reference = float(np.max(np.abs(sampled_reference("sensitivity", g, h, d, omega))))
    ours = max_sensitivity(g, h, d)
    assert ours == pytest.approx(reference, abs=1e-6)
    assert ours >= reference - 1e-9


def test_sampled_ms_depends_on_h_over_lambda_grows_and_tends_to_ideal():
    ideal = max_sensitivity(lambda_tuning(1.0))
    ratios = np.geomspace(1e-5, 0.3, 25)  # h / λ
    ms = np.array([max_sensitivity(lambda_tuning(1.0), x) for x in ratios])
    assert np.all(np.diff(ms) > 0.0)
    assert ms[0] - ideal < 2e-5 and ms[0] > ideal
    # close to linear in h/λ for small h/λ (half-step hold delay)
    assert (ms[1] - ideal) / (ms[0] - ideal) == pytest.approx(ratios[1] / ratios[0], rel=0.05)
    for x in (1e-3, 0.05):
        assert max_sensitivity(lambda_tuning(0.1), 0.1 * x) == pytest.approx(max_sensitivity(lambda_tuning(2.0), 2.0 * x), rel=1e-9)
    # an extra step of delay always costs robustness
    for x in (1e-3, 0.05):
        assert max_sensitivity(lambda_tuning(1.0), x, 1) > max_sensitivity(lambda_tuning(1.0), x)


def test_unstable_sampled_loop_has_infinite_ms():
    g = lambda_tuning(0.002)
    h = 1e-3
    _, Cz, Gz, _ = pc_sampled_sensitivity(g, h, 1)
    poles = control.feedback(Cz * Gz * control.tf([1.0], [1.0, 0.0], h), 1).poles()
    assert np.max(np.abs(poles)) > 1.0
    assert not is_closed_loop_stable(g, h, 1)
    assert max_sensitivity(g, h, 1) == math.inf
    assert noise_sensitivity(g, h, evaluated=True, delay_steps=1) == math.inf
    np.testing.assert_allclose(np.sort(np.abs(closed_loop_poles(g, h, 1))), np.sort(np.abs(poles)), rtol=1e-8)


def test_closed_loop_poles_ideal_and_sampled():
    lam = 0.5
    np.testing.assert_allclose(closed_loop_poles(lambda_tuning(lam)), -1 / lam, rtol=1e-3)  # fourfold: ~eps^(1/4)
    _, Cz, Gz, _ = pc_sampled_sensitivity(lambda_tuning(lam), 1e-2)
    ref = control.feedback(Cz * Gz, 1).poles()
    np.testing.assert_allclose(np.sort_complex(closed_loop_poles(lambda_tuning(lam), 1e-2)), np.sort_complex(ref), atol=1e-6)
    # h ≪ λ: four poles clustered near z = 1, still resolved inside the unit circle
    assert is_closed_loop_stable(lambda_tuning(1.0), 1e-6)


# ----------------------------------------------------------------------------- Mn


def test_noise_sensitivity_limit_and_monotone():
    lams = np.geomspace(1e-3, 10, 30)
    mn = np.array([noise_sensitivity(lambda_tuning(lam)) for lam in lams])
    np.testing.assert_allclose(mn, 6.0 / lams**2, rtol=1e-14)
    assert np.all(np.diff(mn) < 0)
    assert robopid.noise_sensitivity(lambda_tuning(0.5)) == 24.0


def test_ideal_evaluated_mn_is_the_limit():
    g = lambda_tuning(0.1)
    noise = pc_continuous(g)["noise"]
    mag = control.frequency_response(noise, np.logspace(-2, 6, 20001) / 0.1).magnitude
    assert np.all(np.diff(mag) > -1e-9 * mag[1:])  # grows towards the limit
    assert mag.max() < g.kd / g.Tf and mag.max() == pytest.approx(g.kd / g.Tf, rel=1e-5)
    assert noise_sensitivity(g, evaluated=True) == pytest.approx(g.kd / g.Tf, rel=1e-14)


@pytest.mark.parametrize("lam, h", [(0.1, 1e-3), (0.01, 1e-3), (0.5, 1e-2)])
def test_sampled_evaluated_mn_matches_python_control(lam, h):
    g = lambda_tuning(lam)
    omega = np.geomspace(1e-2 / lam, math.pi / h, 200001)
    reference = float(np.max(np.abs(sampled_reference("noise", g, h, 0, omega))))
    ours = noise_sensitivity(g, h, evaluated=True)
    assert ours == pytest.approx(reference, rel=1e-6) and ours >= reference * (1 - 1e-12)
    assert ours > g.kd / g.Tf  # the sampled controller's gain near Nyquist exceeds the ideal limit


def test_bad_arguments_are_named():
    g = lambda_tuning(0.5)
    with pytest.raises(TuningError, match="step_size_s"):
        max_sensitivity(g, -1e-3)
    with pytest.raises(TuningError, match="delay_steps"):
        max_sensitivity(g, 1e-3, -1)
    with pytest.raises(TuningError, match="delay_steps"):
        max_sensitivity(g, 0.0, 1)
    with pytest.raises(TuningError, match="gains"):
        max_sensitivity(0.5)  # type: ignore[arg-type]
    with pytest.raises(TuningError, match="unknown loop function"):
        loop_functions(g).frequency_response("bogus", [1.0])


# ----------------------------------------------------------------------------- choose_lambda


def test_choose_lambda_noise_only():
    for max_mn in (24.0, 100.0, 6e4):
        c = choose_lambda(max_mn=max_mn)
        assert c.lam == pytest.approx(math.sqrt(6.0 / max_mn), rel=1e-14)
        assert c.Mn == pytest.approx(max_mn, rel=1e-12)
        assert c.active_constraint == "max_mn"
        assert c.Ms == pytest.approx(ideal_ms_reference(), abs=1e-6)


def test_choose_lambda_ms_is_tight_on_the_sampled_loop():
    h = 1e-3
    for max_ms, d in ((1.5, 0), (1.6, 1), (2.0, 0)):
        c = choose_lambda(max_ms=max_ms, step_size_s=h, delay_steps=d)
        assert c.active_constraint == "max_ms"
        assert c.Ms <= max_ms and c.Ms == pytest.approx(max_ms, rel=1e-9)
        # slightly faster violates it (checked with the python-control reference)
        S, *_ = pc_sampled_sensitivity(lambda_tuning(c.lam * 0.999), h, d)
        assert dense_max(S, np.geomspace(1e-2 / c.lam, math.pi / h, 200001)) > max_ms
        assert c.gains == lambda_tuning(c.lam)


def test_choose_lambda_picks_the_active_constraint():
    h = 1e-3
    c = choose_lambda(max_mn=100.0, max_ms=1.6, step_size_s=h)
    assert c.active_constraint == "max_mn" and c.Ms < 1.6
    assert c.lam == pytest.approx(math.sqrt(0.06), rel=1e-14)
    c = choose_lambda(max_mn=1e6, max_ms=1.5, step_size_s=h)
    assert c.active_constraint == "max_ms" and c.Mn < 1e6
    assert c.Ms == pytest.approx(1.5, rel=1e-9)


def test_choose_lambda_infeasible_and_unbounded():
    with pytest.raises(SpecificationError, match="max_ms=1.4 is infeasible") as err:
        choose_lambda(max_ms=1.4, max_mn=100.0)
    assert err.value.parameter == "max_ms"
    with pytest.raises(SpecificationError, match="infeasible"):
        choose_lambda(max_ms=1.43, step_size_s=1e-3)
    with pytest.raises(SpecificationError, match="does not bound λ"):
        choose_lambda(max_ms=1.6)
    with pytest.raises(SpecificationError, match="neither"):
        choose_lambda()
    with pytest.raises(SpecificationError, match="max_mn") as err:
        choose_lambda(max_mn=-1.0)
    assert err.value.parameter == "max_mn"
    with pytest.raises(SpecificationError, match="max_ms"):
        choose_lambda(max_ms=1.0, step_size_s=1e-3)
    with pytest.raises(TuningError, match="delay_steps"):
        choose_lambda(max_mn=10.0, delay_steps=1)


# ----------------------------------------------------------------------------- API hygiene


def test_loop_functions_validate_on_construction():
    from robopid.control.analysis import LoopFunctions

    with pytest.raises(TuningError, match="step_size_s"):
        LoopFunctions(lambda_tuning(0.5), -1.0)
    with pytest.raises(TuningError, match="delay_steps"):
        LoopFunctions(lambda_tuning(0.5), 1e-3, 1.5)  # type: ignore[arg-type]


def test_docstring_examples_and_parameters():
    """Doctests run; every parameter of every public function is documented (python-control style)."""
    import doctest
    import inspect

    import robopid.control.analysis as analysis
    import robopid.control.tuning as tuning

    for module in (tuning, analysis):
        assert doctest.testmod(module, raise_on_error=False).failed == 0
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isfunction(obj):
                doc = inspect.getdoc(obj) or ""
                for param in inspect.signature(obj).parameters:
                    assert param in doc, f"{module.__name__}.{name}: parameter {param!r} undocumented"
