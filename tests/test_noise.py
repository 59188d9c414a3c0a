"""The noise floor measured on a recording's rests (fes_gym.noise), on recordings simulated from a known leg
with coloured sensor noise of known RMS."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.signal import butter, lfilter

from fes_gym.criteria import nrmsd
from fes_gym.io import Protocol
from fes_gym.noise import measure_rest_noise, noise_floor_deg
from fes_gym.simulator import simulate
from fes_gym.subjects import load_subject

DT_S = 0.01
RMS_DEG = 0.1
BURSTS = ((12.0, 250.0), (26.0, 350.0), (40.0, 300.0))  # (start s, PW us): 0.5 s up, 1 s hold, 0.5 s down


def ar1_noise(rng, phi, n):
    """Stationary AR(1) noise of RMS RMS_DEG."""
    w = rng.normal(0.0, RMS_DEG * math.sqrt(1.0 - phi**2), n)
    return lfilter([1.0], [1.0, -phi], w, zi=[phi * rng.normal(0.0, RMS_DEG)])[0]


def lowpass_noise(rng, cutoff_hz, n):
    """White noise through a second-order Butterworth low-pass, scaled to RMS RMS_DEG (the process's, from
    its impulse response, not the sample's)."""
    b, a = butter(2, cutoff_hz, fs=1.0 / DT_S)
    gain = math.sqrt(float(np.sum(lfilter(b, a, np.r_[1.0, np.zeros(4000)]) ** 2)))
    return lfilter(b, a, rng.normal(0.0, 1.0, n + 1000))[1000:] * RMS_DEG / gain


@pytest.fixture(scope="module")
def session():
    """A 56 s recording: 12 s of rest, three quadriceps bursts each followed by 12 s of rest."""
    leg = replace(load_subject("S6L"), frequency_hz=50.0, static_torque_nm=6.0, viscosity_nms=0.3)
    t = np.round(np.arange(0.0, 56.0, DT_S), 6)
    pw = np.zeros_like(t)
    for start_s, level_us in BURSTS:
        u = t - start_s
        pw += level_us * np.clip(np.minimum(u / 0.5, (2.0 - u) / 0.5), 0.0, 1.0)
    pw = np.round(pw)
    theta = simulate(leg, t, pw, np.zeros_like(t), recorded_pw=True).theta_deg
    return t, pw, theta


def recording(session, noise):
    t, pw, theta = session
    return Protocol(t, pw, np.zeros_like(t), theta + noise, metadata={"frequency_hz": "50"}, path="rest.csv")


# correlation times 0.2 s (AR(1) 0.95 at 100 Hz), 0.05 and 0.1 s (low-pass): the real IMU's are 0.05-0.3 s
@pytest.mark.parametrize("seed, colour", [(0, "ar1 0.95"), (1, "lowpass 5 Hz"), (2, "lowpass 2 Hz")])
@pytest.mark.slow
def test_coloured_noise_measured_at_its_rms_where_second_differences_miss_it(session, seed, colour):
    rng = np.random.default_rng(seed)
    kind, value = colour.split()[:2]
    n = session[0].size
    noise = ar1_noise(rng, float(value), n) if kind == "ar1" else lowpass_noise(rng, float(value), n)
    rec = recording(session, noise)
    found = measure_rest_noise(rec)
    assert found.rms_deg == pytest.approx(RMS_DEG, rel=0.20)
    assert noise_floor_deg(rec.knee_angle_deg) < 0.3 * RMS_DEG  # the white-noise estimate is far below it
    assert found.white_deg < 0.3 * RMS_DEG
    assert found.lag1_correlation > 0.9 and found.correlation_time_s > 0.03
    assert found.low_share > 0.25  # coloured: far more of its power below 2 Hz than white noise's 4 %
    assert found.rest_s > 12.0
    for _, start, end in found.pieces:  # never inside a burst, nor in the swing after it
        for burst_s, _ in BURSTS:
            assert end <= burst_s or start > burst_s + 4.0


def test_white_noise_and_the_floor_a_perfect_model_shows(session):
    rng = np.random.default_rng(1)
    rec = recording(session, rng.normal(0.0, RMS_DEG, session[0].size))
    found = measure_rest_noise(rec)
    assert found.rms_deg == pytest.approx(RMS_DEG, rel=0.10)
    assert found.white_deg == pytest.approx(RMS_DEG, rel=0.15)
    assert found.low_share < 0.1 and found.correlation_time_s < 0.02
    window = slice(2500, 3300)  # a burst and its release
    perfect = nrmsd(session[2][window], rec.knee_angle_deg[window])
    assert found.floor_nrmsd_pct(rec.knee_angle_deg[window]) == pytest.approx(perfect, rel=0.15)


def test_no_rest_no_floor():
    t = np.round(np.arange(0.0, 5.0, DT_S), 6)
    pw = np.full_like(t, 200.0)
    assert measure_rest_noise(Protocol(t, pw, np.zeros_like(t), 90.0 + np.sin(t), path="busy.csv")) is None
