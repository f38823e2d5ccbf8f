"""Stimuli of robopid.cosim: sampled values against their formulas; noise reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robopid.cosim import Constant, GaussianNoise, Ramp, Sine, Step, StimulusError, Table

H = 0.01
T = np.arange(201) * H  # 0 .. 2 s


def test_constant_step_ramp_sine_follow_their_formulas():
    np.testing.assert_array_equal(Constant(2.5).sample(T, H), np.full(T.shape, 2.5))
    step = Step(0.5, before=-1.0, after=3.0).sample(T, H)
    for t, v in zip(T, step):
        assert v == (3.0 if t >= 0.5 else -1.0)
    ramp = Ramp(slope=2.0, start_s=0.5, offset=1.0, stop_s=1.5).sample(T, H)
    for t, v in zip(T, ramp):
        assert v == pytest.approx(1.0 + 2.0 * (min(max(t, 0.5), 1.5) - 0.5), abs=1e-14)
    sine = Sine(amplitude=0.3, frequency_hz=1.5, phase_rad=0.2, offset=0.1).sample(T, H)
    for t, v in zip(T, sine):
        assert v == pytest.approx(0.1 + 0.3 * math.sin(2 * math.pi * 1.5 * t + 0.2), abs=1e-14)


def test_table_linear_and_previous_from_csv(tmp_path):
    path = tmp_path / "ref.csv"
    path.write_text("time,q1,q2\n0.0,0.0,5\n1.0,2.0,6\n1.5,-1.0,7\n")
    linear = Table.from_csv(path, column="q1").sample(T, H)
    previous = Table.from_csv(path, column="q1", interpolation="previous").sample(T, H)
    for t, lin, prev in zip(T, linear, previous):
        if t <= 1.0:
            want = 2.0 * t
        elif t <= 1.5:
            want = 2.0 + (t - 1.0) / 0.5 * (-3.0)
        else:
            want = -1.0  # held after the last point
        assert lin == pytest.approx(want, abs=1e-12)
        assert prev == (0.0 if t < 1.0 else 2.0 if t < 1.5 else -1.0)
    second = Table.from_csv(path).sample(np.array([0.5]), H)  # default: first value column
    assert second[0] == pytest.approx(1.0)


def test_table_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,v\n0,1\n")
    with pytest.raises(StimulusError, match=r"bad\.csv: first column must be 'time'"):
        Table.from_csv(bad)
    bad.write_text("time,v\n0,1\n1,x\n")
    with pytest.raises(StimulusError, match=r"bad\.csv, line 3"):
        Table.from_csv(bad)
    bad.write_text("time,v\n1,1\n0,2\n")
    with pytest.raises(StimulusError, match=r"bad\.csv: time column must be finite and non-decreasing"):
        Table.from_csv(bad)
    ok = tmp_path / "ok.csv"
    ok.write_text("time,v\n0,1\n")
    with pytest.raises(StimulusError, match=r"ok\.csv: no column 'w'"):
        Table.from_csv(ok, column="w")
    with pytest.raises(StimulusError, match="interpolation 'cubic'"):
        Table((0.0, 1.0), (0.0, 1.0), "cubic")


def test_noise_is_deterministic_per_seed_and_white_statistics():
    t = np.arange(20001) * H
    a = GaussianNoise(std=0.2, cutoff_hz=None, seed=3).sample(t, H)
    b = GaussianNoise(std=0.2, cutoff_hz=None, seed=3).sample(t, H)
    c = GaussianNoise(std=0.2, cutoff_hz=None, seed=4).sample(t, H)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert abs(a.mean()) < 4 * 0.2 / math.sqrt(len(t))
    assert a.std() == pytest.approx(0.2, rel=0.03)
    np.testing.assert_array_equal(GaussianNoise(0.2, seed=3, filter="none", cutoff_hz=5.0).sample(t, H), a)


def test_first_order_noise_is_the_filtered_white_sequence():
    t = np.arange(5001) * H
    fc = 2.0
    white = 0.5 * np.random.default_rng(11).standard_normal(len(t))  # the documented draw
    a = math.exp(-2 * math.pi * fc * H)
    expected, previous = [], 0.0
    for w in white:  # n_k = a n_{k-1} + (1 - a) w_k, n_{-1} = 0
        previous = a * previous + (1 - a) * w
        expected.append(previous)
    got = GaussianNoise(std=0.5, cutoff_hz=fc, seed=11, filter="first_order").sample(t, H)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)
    # stationary std of that AR(1) process: 0.5 (1-a) / sqrt(1 - a^2)
    assert got[500:].std() == pytest.approx(0.5 * (1 - a) / math.sqrt(1 - a * a), rel=0.1)


def test_butterworth_noise_is_band_limited():
    t = np.arange(2**15) * H  # fs = 100 Hz
    fc = 5.0
    noise = GaussianNoise(std=1.0, cutoff_hz=fc, seed=1, filter="butterworth", order=4, mean=0.3).sample(t, H)
    spectrum = np.abs(np.fft.rfft(noise - noise.mean())) ** 2
    freqs = np.fft.rfftfreq(len(t), H)
    passband = spectrum[(freqs > 0.2) & (freqs < 0.5 * fc)].mean()
    stopband = spectrum[freqs > 4 * fc].mean()
    assert stopband < 1e-3 * passband  # 4th order: |H(4 fc)|^2 = 1/(1 + 4^8)
    assert noise.mean() == pytest.approx(0.3, abs=0.02)  # unit DC gain, started at steady state


def test_noise_rejects_bad_settings():
    with pytest.raises(StimulusError, match="Nyquist"):
        GaussianNoise(std=1.0, cutoff_hz=60.0).sample(T, H)
    with pytest.raises(StimulusError, match="std must be finite and >= 0"):
        GaussianNoise(std=-1.0)
    with pytest.raises(StimulusError, match="filter 'kalman'"):
        GaussianNoise(std=1.0, filter="kalman")


@pytest.mark.parametrize("signal", [
    Constant(2.5), Step(0.5, before=-1.0, after=3.0), Ramp(2.0, 0.5, 1.0, math.inf), Sine(0.3, 1.5, 0.2, 0.1),
    Table((0.0, 0.5, 1.0), (1.0, -1.0, 2.0), "previous"),
    GaussianNoise(0.2, cutoff_hz=5.0, seed=7, filter="butterworth", order=3, mean=0.1),
    GaussianNoise(0.2, filter=None),
], ids=lambda s: type(s).__name__)
def test_plain_data_round_trip_through_json(signal):
    """to_plain -> JSON text -> signal_from_plain gives an equal signal with the same samples."""
    import json

    from robopid.cosim.stimuli import signal_from_plain

    plain = json.loads(json.dumps(signal.to_plain()))
    back = signal_from_plain(plain["kind"], plain["fields"])
    assert back == signal and type(back) is type(signal)
    np.testing.assert_array_equal(back.sample(T, H), signal.sample(T, H))


def test_signal_from_plain_refuses_unknown_kinds_and_fields():
    from robopid.cosim.stimuli import signal_from_plain

    with pytest.raises(StimulusError, match="unknown stimulus kind 'sinus'"):
        signal_from_plain("sinus", {})
    with pytest.raises(StimulusError, match=r"unknown field\(s\) \['phase_rad'\]"):
        signal_from_plain("sine", {"amplitude": 1.0, "frequency_hz": 1.0, "phase_rad": 0.0})
    with pytest.raises(StimulusError, match="step stimulus: .*time_s"):
        signal_from_plain("step", {"after": 1.0})
