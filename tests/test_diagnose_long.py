"""Long recordings: the chunked runs equal one run over the whole grid, and a recording over the long-recording
threshold is chosen on its first part and judged over the whole (thresholds shrunk here so that it takes seconds)."""

from __future__ import annotations

import json
import tracemalloc

import numpy as np
import pytest
from scipy import signal

from fes_gym import load_subject
from fes_gym.diagnose import long
from fes_gym.diagnose.__main__ import main
from fes_gym.diagnose.core import diagnose
from fes_gym.diagnose.generator import draw_effect, make_case, random_protocol, write_case
from fes_gym.diagnose.models import SCORE_STEP_S, schedule, simulate_effects, simulate_effects_streamed
from fes_gym.diagnose.signals import WINDOW_LOWPASS_HZ, lowpass
from fes_gym.simulator import simulate

SETS = [{}, {"fatigue": {"loss_rate_per_s": 0.02, "curvature": 1.4, "recovery_per_s": 0.02}},
        {"electromechanical_delay": {"delay_ms": 40.0}},
        {"sensor_drift": {"zero_start_deg": 1.0, "drift_deg_per_min": 2.0, "bend_deg_per_min2": -0.5}}]


def _protocol(duration_s: float, seed: int = 0):
    pw = random_protocol(np.random.default_rng(seed), duration_s)
    return np.arange(pw.size) / 100.0, pw


@pytest.mark.parametrize("chunk", [700, 1001, 5])
def test_streamed_run_equals_one_run_over_the_whole_grid(chunk):
    leg = load_subject("S7L")
    t, pw = _protocol(40.0)
    pw_h = np.where(pw > 0, 0.0, 150.0)
    whole, mu_whole = simulate_effects(leg, schedule(leg, t, pw, pw_h, max_step_s=SCORE_STEP_S), SETS)
    streamed, mu_streamed = simulate_effects_streamed(leg, t, pw, pw_h, SETS, chunk)
    np.testing.assert_array_equal(streamed, whole)  # same pulses, same boundaries, the state carried exactly
    np.testing.assert_array_equal(mu_streamed, mu_whole)


def test_nominal_streamed_equals_the_simulator_in_one_go(monkeypatch):
    leg = load_subject("S9R")
    t, pw = _protocol(50.0, seed=1)
    monkeypatch.setattr(long, "CHUNK_S", 7.3)
    np.testing.assert_allclose(long.nominal_streamed(leg, t, pw, np.zeros_like(t), False),
                               simulate(leg, t, pw).theta_deg, atol=1e-9)


def test_analysed_part_is_all_of_a_short_recording_and_the_first_part_of_a_long_one():
    t = np.arange(60_001) / 100.0  # 600 s: still diagnosed whole
    assert long.analysed_samples(t) == t.size
    said = []
    t = np.arange(120_001) / 100.0
    assert long.analysed_samples(t, said.append) == 60_001 and "first 600 s" in said[0]


@pytest.fixture
def short_thresholds(monkeypatch):
    """A 'long' recording is any over 60 s, chosen on its first 40 s, run in 15 s chunks."""
    monkeypatch.setattr(long, "LONG_RECORDING_S", 60.0)
    monkeypatch.setattr(long, "ANALYSED_S", 40.0)
    monkeypatch.setattr(long, "CHUNK_S", 15.0)


@pytest.mark.slow
def test_a_long_recording_is_chosen_on_its_first_part_and_judged_over_the_whole(short_thresholds):
    leg = load_subject("S6L")
    rng = np.random.default_rng(4)
    case = make_case(rng, leg, [draw_effect(rng, "force_capacity_shift", "fcm_only")], 150.0, noise_deg=0.3)
    said = []
    d = diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg, progress=said.append)
    assert d.effect == "force_capacity_shift" and not d.unexplained
    fitted = d.effects[0].parameters["fcm_factor"]
    assert fitted == pytest.approx(case.truth["effects"][0]["fcm_factor"], rel=0.02)
    assert d.t_s.size == d.corrected_deg.size == d.nominal_deg.size == case.t_s.size  # the whole recording
    assert d.t_s[d.n_fit] == pytest.approx(28.0, abs=0.02)  # fitted on 70 % of the first 40 s
    f = d.fit
    assert f["heldout_corrected_nrmsd_pct"] <= 1.2 * f["heldout_noise_floor_nrmsd_pct"]  # 122 s predicted
    assert f["heldout_nominal_nrmsd_pct"] > 5 * f["heldout_corrected_nrmsd_pct"]
    assert np.abs(d.corrected_deg - case.clean_deg).max() < 0.5  # to the end, not only where it was fitted
    j = d.to_json()
    w = j["model"]["long_recording"]
    assert w["analysed_s"] == [0.0, 40.0] and w["fitted_s"] == [0.0, 28.0] and w["heldout_s"][1] == 150.0
    assert j["model"]["heldout_fraction"] == pytest.approx(1 - 28.01 / 150.0, abs=1e-3)
    assert "recording lasts 150 s" in d.explanation and len(said) == 3


@pytest.mark.slow
def test_the_command_on_a_long_recording_says_its_progress_and_writes_all(short_thresholds, tmp_path, capsys):
    leg = load_subject("S9L")
    rng = np.random.default_rng(8)
    case = make_case(rng, leg, [draw_effect(rng, "sensor_offset")], 80.0)
    write_case(case, tmp_path / "r.csv", tmp_path / "truth.json")
    assert main([str(tmp_path / "r.csv"), "--out", str(tmp_path / "d")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3 and all(line.startswith("diagnose: ") for line in err)
    j = json.loads((tmp_path / "d" / "diagnosis.json").read_text())
    assert j["effect"] == "none" and j["effects"][1]["effect"] == "sensor_offset"
    assert j["effects"][1]["parameters"]["offset_deg"] == pytest.approx(case.truth["effects"][0]["offset_deg"], abs=0.1)
    assert (tmp_path / "d" / "diagnosis.png").stat().st_size > 0


def test_smoothing_a_long_series_holds_a_few_copies_of_it_and_equals_the_whole_series_fit():
    """The whole recording's smoothing (``lowpass``) sets Gustafsson's edges up on the filter's response, not on
    the whole series: a few arrays of its length (19 before), the same values to rounding."""
    x = np.random.default_rng(0).normal(size=400_000).cumsum()  # 67 min at 100 Hz
    tracemalloc.start()
    try:
        y = lowpass(x, 100.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 8 * x.nbytes  # 5.5 x
    b, a = signal.butter(2, WINDOW_LOWPASS_HZ / 50.0)
    np.testing.assert_allclose(y, signal.filtfilt(b, a, x, method="gust"), rtol=0, atol=1e-12 * np.abs(x).max())


def test_a_long_series_is_drawn_as_its_envelope_and_a_short_one_whole():
    from fes_gym.diagnose.figures import ENVELOPE_BINS, MAX_DRAWN_SAMPLES, _drawn

    t = np.arange(MAX_DRAWN_SAMPLES) / 100.0
    assert _drawn(t, np.sin(t))[1].size == t.size  # the 90 s benchmark's figures are drawn as before
    t = np.arange(360_001) / 100.0
    y = np.sin(t) + np.where(np.arange(t.size) == 123_457, 5.0, 0.0)  # one spike: still drawn
    td, yd = _drawn(t, y)
    assert yd.size <= 2 * ENVELOPE_BINS + 200 and np.all(np.diff(td) >= 0)
    assert yd.max() == y.max() and yd.min() == y.min() and np.array_equal(np.interp(td, t, y), yd)
