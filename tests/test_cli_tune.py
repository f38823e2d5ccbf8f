"""``robopid tune``: via main(argv) in-process and via a subprocess, values checked against
the eq 25 formulas and a python-control dense-grid Ms computed here."""

from __future__ import annotations

import json
import math
from fractions import Fraction
import sys
from pathlib import Path

import control
import numpy as np
import pytest

from child import clean_env, run_process

from robopid.cli import COMMANDS, main

SRC = Path(__file__).resolve().parents[1] / "src"


def run_main(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def reference_ms(lam, h=0.0):
    """Ms on a dense grid with python-control (ZOH-sampled plant and controller for h > 0)."""
    kd, kp, ki, Tf = 1.5 / lam, 1 / lam**2, 0.25 / lam**3, lam / 4
    G = control.tf([1.0], [1.0, 0.0, 0.0])
    C = control.tf([kd, kp, ki], [Tf, 1.0, 0.0])
    if h == 0.0:
        omega = np.logspace(-2, 2, 200001) / lam
        L = control.frequency_response(C * G, omega)
    else:
        omega = np.geomspace(1e-2 / lam, math.pi / h, 200001)
        z = np.exp(1j * omega * h)
        Cz, Gz = control.c2d(C, h, method="zoh"), control.c2d(G, h, method="zoh")
        return float(np.max(np.abs(1.0 / (1.0 + np.asarray(Cz(z)) * np.asarray(Gz(z))))))
    return float(np.max(np.abs(1.0 / (1.0 + L.complex))))


def test_tune_is_registered():
    assert "tune" in COMMANDS


@pytest.mark.parametrize("lam", [0.5, 0.1])
def test_tune_lambda_json(capsys, lam):
    code, out, err = run_main(capsys, "tune", "--lambda", str(lam), "--json")
    assert code == 0 and err == ""
    data = json.loads(out)
    assert {"kp", "ki", "kd", "Tf", "Ms", "Mn", "lambda"} <= set(data)
    assert data["lambda"] == lam
    assert data["kp"] == pytest.approx(1 / lam**2, rel=1e-14)
    assert data["ki"] == pytest.approx(1 / (4 * lam**3), rel=1e-14)
    assert data["kd"] == pytest.approx(3 / (2 * lam), rel=1e-14)
    assert data["Tf"] == pytest.approx(lam / 4, rel=1e-14)
    assert data["Mn"] == pytest.approx(6 / lam**2, rel=1e-14)
    assert data["Ms"] == pytest.approx(reference_ms(lam), abs=1e-6)
    assert "active_constraint" not in data


@pytest.mark.parametrize("lam_text", ["0.2", "0.3", "0.15", "0.7", "0.02"])
def test_tune_json_numbers_have_12_significant_digits(capsys, lam_text):
    """The gains of eq 25 as exact fractions of the decimal λ, rounded to 12 significant digits:
    no floating-point noise such as kp = 24.999999999999996 for λ = 0.2."""
    code, out, err = run_main(capsys, "tune", "--lambda", lam_text, "--json")
    assert code == 0 and err == ""
    lam = Fraction(lam_text)
    exact = {"lambda": lam, "kd": 3 / (2 * lam), "kp": 1 / lam**2, "ki": 1 / (4 * lam**3), "Tf": lam / 4,
             "Mn": 6 / lam**2}
    data = json.loads(out)
    for key, value in exact.items():
        assert data[key] == float(f"{float(value):.12g}"), (key, data[key], value)
    raw = json.loads(out, parse_float=str)  # the digits as printed
    for key in (*exact, "Ms"):
        mantissa = raw[key].lower().split("e")[0].replace(".", "").replace("-", "").strip("0")
        assert 1 <= len(mantissa) <= 12, (key, raw[key])


def test_tune_json_lambda_02_prints_25(capsys):
    code, out, _ = run_main(capsys, "tune", "--lambda", "0.2", "--json")
    assert code == 0
    assert '"kp": 25.0' in out and "24.99999" not in out
    data = json.loads(out)
    assert (data["kp"], data["ki"], data["kd"], data["Tf"], data["Mn"]) == (25.0, 31.25, 7.5, 0.05, 150.0)


def test_tune_lambda_with_step(capsys):
    code, out, _ = run_main(capsys, "tune", "--lambda", "0.02", "--step", "0.001", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["step_size_s"] == 0.001
    assert data["Ms"] == pytest.approx(reference_ms(0.02, 1e-3), abs=1e-6)
    assert data["Ms"] > reference_ms(0.02)


def test_tune_lambda_text(capsys):
    code, out, _ = run_main(capsys, "tune", "--lambda", "0.5")
    assert code == 0
    rows = {line.split()[0]: line.split()[1] for line in out.splitlines()}
    assert [float(rows[k]) for k in ("kp", "ki", "kd", "Tf", "lambda")] == [4.0, 2.0, 3.0, 0.125, 0.5]
    assert float(rows["Mn"]) == 24.0
    assert float(rows["Ms"]) == pytest.approx(reference_ms(0.5), abs=1e-6)
    assert "closed-loop time constant" in out


def test_tune_from_spec_noise_active(capsys):
    code, out, _ = run_main(capsys, "tune", "--max-mn", "100", "--max-ms", "1.6", "--step", "0.001", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["active_constraint"] == "max_mn"
    assert data["lambda"] == float(f"{math.sqrt(6 / 100):.12g}")  # printed to 12 significant digits
    assert data["Mn"] == pytest.approx(100.0, rel=1e-12)
    assert data["Ms"] < 1.6 and data["Ms"] == pytest.approx(reference_ms(data["lambda"], 1e-3), abs=1e-6)


def test_tune_from_spec_robustness_active(capsys):
    code, out, _ = run_main(capsys, "tune", "--max-mn", "1e6", "--max-ms", "1.5", "--step", "0.001")
    assert code == 0
    assert "active constraint: max-ms 1.5" in out
    lam = float(next(line.split()[1] for line in out.splitlines() if line.startswith("lambda")))
    assert reference_ms(lam, 1e-3) == pytest.approx(1.5, abs=1e-5)
    assert reference_ms(lam * 0.99, 1e-3) > 1.5


@pytest.mark.parametrize(
    "argv, option",
    [
        (["--lambda", "-1"], "--lambda"),
        (["--lambda", "abc"], "--lambda"),
        (["--lambda", "nan"], "--lambda"),
        ([], "--lambda"),
        (["--lambda", "0.5", "--max-mn", "10"], "--lambda"),
        (["--max-ms", "1.2", "--max-mn", "10"], "--max-ms"),
        (["--max-ms", "1.6"], "--max-ms"),
        (["--max-mn", "0"], "--max-mn"),
        (["--lambda", "0.5", "--step", "-1"], "--step"),
        (["--lambda", "0.5", "--delay-steps", "1"], "--delay-steps"),
        (["--lambda", "0.5", "--bogus"], "--bogus"),
    ],
)
def test_tune_errors_are_one_line_naming_the_option(capsys, argv, option):
    code, out, err = run_main(capsys, "tune", *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert option in err


def test_no_command(capsys):
    code, _, err = run_main(capsys)
    assert code == 2 and "tune" in err and len(err.strip().splitlines()) == 1


def test_subprocess(tmp_path):
    env = clean_env({"PYTHONPATH": str(SRC)})
    ok = run_process([sys.executable, "-m", "robopid.cli", "tune", "--lambda", "0.1", "--json"], env=env, cwd=tmp_path,
                     timeout=120)
    assert ok.returncode == 0, ok.stderr
    data = json.loads(ok.stdout)
    assert (data["kd"], data["kp"], data["ki"], data["Tf"]) == pytest.approx((15.0, 100.0, 250.0, 0.025), rel=1e-13)
    bad = run_process([sys.executable, "-m", "robopid.cli", "tune", "--lambda", "0"], env=env, cwd=tmp_path,
                      timeout=120)
    assert bad.returncode == 2 and bad.stdout == ""
    assert len(bad.stderr.strip().splitlines()) == 1 and "--lambda" in bad.stderr


def test_unstable_sampled_loop_reports_null_ms(capsys):
    """h/λ = 1 is beyond the sampled loop's stability limit (h/λ ≈ 0.536): Ms is null in JSON."""
    lam, h = 1e-3, 1e-3
    kd, kp, ki, Tf = 1.5 / lam, 1 / lam**2, 0.25 / lam**3, lam / 4
    Cz = control.c2d(control.tf([kd, kp, ki], [Tf, 1.0, 0.0]), h, method="zoh")
    Gz = control.c2d(control.tf([1.0], [1.0, 0.0, 0.0]), h, method="zoh")
    assert np.max(np.abs(control.feedback(Cz * Gz, 1).poles())) > 1.0
    code, out, _ = run_main(capsys, "tune", "--lambda", str(lam), "--step", str(h), "--json")
    assert code == 0 and json.loads(out)["Ms"] is None
    code, out, _ = run_main(capsys, "tune", "--lambda", str(lam), "--step", str(h))
    assert code == 0 and "unstable" in out
