"""λ-tuning (eq 25) and the sampled PID law, against the paper's numbers, exact algebra,
python-control's ZOH discretisation and a direct ODE integration."""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import robopid
from robopid.control.tuning import (
    PIDGains,
    discrete_controller_ss,
    discrete_controller_tf,
    lambda_tuning,
)
from robopid.errors import TuningError

RNG = np.random.default_rng(20260314)


@pytest.mark.parametrize(
    "lam, expected",
    [(0.5, (3.0, 4.0, 2.0, 0.125)), (0.1, (15.0, 100.0, 250.0, 0.025))],
)
def test_paper_gains(lam, expected):
    """Section IV: λ = 0.5 → kd 3, kp 4, ki 2, Tf 0.125; λ = 0.1 → 15, 100, 250, 0.025."""
    g = lambda_tuning(lam)
    assert (g.kd, g.kp, g.ki, g.Tf) == pytest.approx(expected, rel=1e-14)
    assert g.lam == lam


def test_public_api_names():
    assert robopid.lambda_tuning is lambda_tuning
    assert robopid.PIDGains is PIDGains
    g = robopid.lambda_tuning(0.5)
    assert g.as_dict() == {"kp": 4.0, "ki": 2.0, "kd": 3.0, "Tf": 0.125, "lambda": 0.5}


@pytest.mark.parametrize("lam", np.exp(RNG.uniform(np.log(1e-3), np.log(1e2), 25)))
def test_characteristic_polynomial_has_fourfold_pole(lam):
    """Tf s⁴ + s³ + kd s² + kp s + ki == Tf (s + 1/λ)⁴."""
    g = lambda_tuning(lam)
    ours = np.array([g.Tf, 1.0, g.kd, g.kp, g.ki])
    reference = g.Tf * np.poly([-1.0 / lam] * 4)
    np.testing.assert_allclose(ours, reference, rtol=1e-13)


@pytest.mark.parametrize("lam", [Fraction(1, 2), Fraction(1, 10), Fraction(3, 7), Fraction(17, 5), Fraction(1, 1000)])
def test_characteristic_polynomial_exact(lam):
    """Exact rational arithmetic: the eq 25 gains give Tf (s + 1/λ)⁴ coefficient by coefficient."""
    kd, kp, ki, Tf = Fraction(3, 2) / lam, 1 / lam**2, 1 / (4 * lam**3), lam / 4
    # Tf (s + 1/λ)^4 = Tf Σ C(4,k) s^(4-k) λ^-k
    expected = [Tf * math.comb(4, k) / lam**k for k in range(5)]
    assert [Tf, Fraction(1), kd, kp, ki] == expected


@pytest.mark.parametrize("bad", [0.0, -0.5, float("nan"), float("inf"), -float("inf"), "abc", None])
def test_bad_lambda_is_named(bad):
    with pytest.raises(TuningError) as err:
        lambda_tuning(bad)
    assert "λ" in str(err.value) and repr(bad) in str(err.value)


def test_gains_are_frozen_and_validated():
    g = lambda_tuning(0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.kp = 1.0  # type: ignore[misc]
    with pytest.raises(TuningError, match="Tf"):
        PIDGains(kp=1.0, ki=1.0, kd=1.0, Tf=0.0)
    with pytest.raises(TuningError, match="kd"):
        PIDGains(kp=1.0, ki=1.0, kd=float("nan"), Tf=0.1)
    assert g.noise_gain == pytest.approx(6.0 / 0.5**2, rel=1e-15)


@pytest.mark.parametrize("lam, h", [(0.5, 1e-3), (0.1, 1e-3), (0.02, 1e-3), (0.01, 1e-3), (0.05, 1e-2), (1.0, 1e-5)])
def test_discrete_controller_is_zoh_equivalent(lam, h):
    """discrete_controller_tf == python-control's c2d(C, h, 'zoh') of eq 15."""
    g = lambda_tuning(lam)
    num, den = discrete_controller_tf(g, h)
    reference = control.c2d(control.tf([g.kd, g.kp, g.ki], [g.Tf, 1.0, 0.0]), h, method="zoh")
    rnum = np.asarray(reference.num[0][0], dtype=float)
    rden = np.asarray(reference.den[0][0], dtype=float)
    rnum, rden = rnum / rden[0], rden / rden[0]
    np.testing.assert_allclose(den, rden, rtol=1e-12, atol=1e-14)
    # compare values on the unit circle (coefficients cancel strongly for h ≪ Tf)
    z = np.exp(1j * np.linspace(0.01, np.pi, 50))
    np.testing.assert_allclose(np.polyval(num, z) / np.polyval(den, z), np.polyval(rnum, z) / np.polyval(rden, z), rtol=1e-7)
    # exact DC relation: N(1) = ki h (1 - a)
    a = math.exp(-h / g.Tf)
    assert num.sum() == pytest.approx(g.ki * h * (1.0 - a), rel=1e-6)


def test_discrete_state_space_matches_transfer_function():
    g, h = lambda_tuning(0.05), 2e-3
    dc = discrete_controller_ss(g, h)
    ss = control.ss(dc.A, dc.B[:, [1]], dc.Cu[None, :], dc.Du[None, [1]], h)
    num, den = discrete_controller_tf(g, h)
    z = np.exp(1j * np.linspace(0.05, np.pi, 20))
    ours = np.polyval(num, z) / np.polyval(den, z)
    np.testing.assert_allclose(-np.array([complex(np.squeeze(ss(zi))) for zi in z]), ours, rtol=1e-10)


def _continuous_controller_rhs(g, q_ref, q):
    def rhs(_t, x):
        qf, _z = x
        return [(q - qf) / g.Tf, q_ref - qf]

    return rhs


def test_discrete_law_is_exact_for_held_inputs():
    """Stepping the discrete law == integrating the continuous law of eq 13 with held inputs."""
    g, h = lambda_tuning(0.1), 5e-3
    dc = discrete_controller_ss(g, h)
    x = np.array([0.3, -0.2])
    xc = x.copy()
    for k in range(40):
        q_ref, q = 1.0, 0.3 + 0.5 * math.sin(0.7 * k)
        # continuous law at t_k: u = -kp qf - kd (q - qf)/Tf + ki z
        u_cont = -g.kp * xc[0] - g.kd * (q - xc[0]) / g.Tf + g.ki * xc[1]
        assert dc.output(x, q_ref, q) == pytest.approx(u_cont, rel=1e-9, abs=1e-9)
        sol = solve_ivp(_continuous_controller_rhs(g, q_ref, q), (0.0, h), xc, rtol=1e-12, atol=1e-14)
        xc = sol.y[:, -1]
        x = dc.update(x, q_ref, q)
        np.testing.assert_allclose(x, xc, rtol=1e-9, atol=1e-12)


def test_initial_state_is_equilibrium():
    g, h = lambda_tuning(0.5), 1e-3
    dc = discrete_controller_ss(g, h)
    x0 = dc.initial_state(0.7)
    assert x0[1] == pytest.approx(g.kp * 0.7 / g.ki, rel=1e-14)
    assert dc.output(x0, 0.7, 0.7) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(dc.update(x0, 0.7, 0.7), x0, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("bad", [0.0, -1e-3, float("nan"), "x"])
def test_bad_step_size_is_named(bad):
    with pytest.raises(TuningError, match="step_size_s"):
        discrete_controller_tf(lambda_tuning(0.5), bad)
    with pytest.raises(TuningError, match="step_size_s"):
        discrete_controller_ss(lambda_tuning(0.5), bad)
