"""low_threshold_fatigue (issue 32): the units recruited at low PW lose force with the stimulation delivered while
those recruited only at high PW hold. Named on a low PW floor with high-PW bursts (the real session's protocol),
sized, and not named where it is absent or where the whole muscle fatigues."""

from __future__ import annotations

import numpy as np
import pytest

from fes_gym import load_subject
from fes_gym.diagnose import core
from fes_gym.diagnose.effects.low_threshold_fatigue import threshold_gains
from fes_gym.diagnose.generator import FS_HZ, draw_effect, make_case, random_protocol
from fes_gym.diagnose.models import SCORE_STEP_S, schedule, simulate_effects, simulate_effects_streamed
from fes_gym.model.equations import recruitment
from fes_gym.model.layout import C3, QUAD

DURATION_S = 40.0


def _floor_and_bursts(duration_s: float, floor_us: float = 200.0, burst_us: float = 400.0, period_s: float = 8.0,
                      burst_s: float = 2.0) -> np.ndarray:
    """A constant low PW floor from 1 s on, with a high-PW burst in the last ``burst_s`` of every ``period_s``."""
    t = np.arange(int(round(duration_s * FS_HZ)) + 1) / FS_HZ
    pw = np.where(t >= 1.0, floor_us, 0.0)
    pw[(t >= 1.0) & ((t - 1.0) % period_s >= period_s - burst_s)] = burst_us
    return pw


def _diagnose_floor(effect: str | None, form: str | None, seed: int):
    leg = load_subject("S6L")
    rng = np.random.default_rng(seed)
    effects = [draw_effect(rng, effect, form)] if effect else []
    case = make_case(rng, leg, effects, DURATION_S, noise_deg=0.3, pw_q_us=_floor_and_bursts(DURATION_S))
    return case, core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg).to_json()


def test_the_per_pulse_gain_is_the_moved_curve():
    """alpha(PW) x gain = alpha(PW at c3 + rise): the force of the moved curve, pulse by pulse (1 where no pulse)."""
    leg = load_subject("S6L")
    pw = np.array([0.0, 150.0, 200.0, 300.0, 420.0])
    rise_us = np.array([40.0, 40.0, 40.0, 60.0, 40.0])
    p = leg.to_array()
    moved = [p.copy() for _ in pw]
    for m, r in zip(moved, rise_us):
        m[QUAD + C3] += r / leg.pw_scale_us
    gains = threshold_gains(leg, pw, rise_us)
    assert gains[0] == 1.0
    np.testing.assert_allclose([recruitment(w, p, QUAD) * g for w, g in zip(pw[1:], gains[1:])],
                               [recruitment(w, m, QUAD) for w, m in zip(pw[1:], moved[1:])], rtol=1e-12)
    assert gains[2] < 0.7 and gains[4] > 0.97  # the low end loses, the top holds


def test_a_long_recording_carries_the_stimulation_delivered_across_its_chunks():
    leg = load_subject("S9R")
    pw = random_protocol(np.random.default_rng(2), 60.0)
    t = np.arange(pw.size) / FS_HZ
    sets = [{"low_threshold_fatigue": {"rise_rate_us_per_s": 6.0, "saturation_per_s": 0.1}}]
    whole, _ = simulate_effects(leg, schedule(leg, t, pw, 0 * pw, SCORE_STEP_S), sets)
    chunked, _ = simulate_effects_streamed(leg, t, pw, 0 * pw, sets, chunk_samples=1500)
    np.testing.assert_allclose(chunked, whole, atol=1e-9)


@pytest.mark.slow
def test_named_and_sized_on_a_low_floor_with_high_bursts():
    case, dj = _diagnose_floor("low_threshold_fatigue", "ceiling", 1)
    assert dj["effect"] == "low_threshold_fatigue" and dj["effects"][0]["muscle"] == "quadriceps"
    assert not dj["unexplained"] and not dj["ambiguous_with"]
    true_rise_us = case.truth["effects"][0]["size"]
    assert dj["effects"][0]["parameters"]["threshold_rise_end_us"] == pytest.approx(true_rise_us, rel=0.05)


@pytest.mark.slow
def test_no_false_alarm_on_the_same_protocol():
    _, dj = _diagnose_floor(None, None, 7)
    assert dj["effect"] == "none"
    assert "low_threshold_fatigue" not in {e["effect"] for e in dj["effects"]}


@pytest.mark.slow
def test_a_whole_muscle_fatigue_is_not_named_low_threshold():
    _, dj = _diagnose_floor("fatigue", "spec", 4)
    assert dj["effect"] == "fatigue"
    assert "low_threshold_fatigue" not in {e["effect"] for e in dj["effects"]}
