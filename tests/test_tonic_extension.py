"""tonic_extension (issue 32 item 4): an extensor tone that the quadriceps' stimulation builds and that persists
between bursts. The tone's course, the kernel's per-pulse torque, and the effect named and sized on generated
recordings where it is concealed, not named where it is absent or where the muscle only lost capacity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fes_gym import load_subject
from fes_gym.diagnose import core
from fes_gym.diagnose.effects.tonic import RELAXED_S, after_stimulation, tone
from fes_gym.diagnose.generator import FS_HZ, draw_effect, make_case, random_protocol
from fes_gym.diagnose.models import SCORE_STEP_S, schedule, simulate_effects, simulate_effects_streamed

TONIC = {"tonic_extension": {"tone_nm": 3.0, "time_constant_s": 20.0}}


def test_the_tone_follows_the_recruitment_and_outlasts_the_stimulation():
    leg = load_subject("S6L")
    n_on = int(40 * leg.frequency_hz)  # 40 s at full PW, then 20 s without a pulse
    pw = np.r_[np.full(n_on, leg.pw_max_us), np.zeros(int(20 * leg.frequency_hz))]
    z = tone(leg, pw, 20.0)
    full = tone(leg, np.full(1, leg.pw_max_us), 1e-9)[0]  # a time constant far below the period: z = a
    assert z[n_on - 1] == pytest.approx(full * (1.0 - math.exp(-2.0)), rel=1e-3)
    assert z[-1] == pytest.approx(z[n_on - 1] * math.exp(-1.0), rel=1e-3)  # 20 s later: one time constant
    assert tone(leg, pw[n_on:], 20.0, before=0.5)[0] == pytest.approx(0.5 * math.exp(-1 / (20 * leg.frequency_hz)))


def test_the_tone_extends_the_knee_between_bursts_and_a_long_recording_carries_it_across_chunks():
    leg = load_subject("S9R")
    pw = random_protocol(np.random.default_rng(2), 60.0)
    pw[int(50 * FS_HZ):] = 0.0  # a closing rest of 10 s
    t = np.arange(pw.size) / FS_HZ
    sched = schedule(leg, t, pw, 0 * pw, SCORE_STEP_S)
    (nominal, tonic), _ = simulate_effects(leg, sched, [{}, TONIC])
    zero_tone, _ = simulate_effects(leg, sched, [{"tonic_extension": {"tone_nm": 0.0, "time_constant_s": 20.0}}])
    np.testing.assert_array_equal(zero_tone[0], nominal)
    rest = t > 55.0
    assert np.all(tonic[rest] < nominal[rest] - 0.5)  # held extended (a smaller knee angle) with no pulse
    chunked, _ = simulate_effects_streamed(leg, t, pw, 0 * pw, [TONIC], chunk_samples=1500)
    np.testing.assert_allclose(chunked[0], tonic, atol=0.05)  # a chunk's first pulse arrives one step late


def _diagnose(effect: str | None, form: str | None, seed: int, leg_name: str = "S6L"):
    leg = load_subject(leg_name)
    rng = np.random.default_rng(seed)
    effects = [draw_effect(rng, effect, form)] if effect else []
    case = make_case(rng, leg, effects, 90.0, noise_deg=0.3)
    return case, core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg).to_json()


@pytest.mark.slow
@pytest.mark.parametrize("seed, leg_name", [(1, "S6L"), (3, "S10R")])
def test_named_and_sized_where_it_is_concealed(seed, leg_name):
    case, dj = _diagnose("tonic_extension", "lowpass", seed, leg_name)
    assert dj["effect"] == "tonic_extension" and dj["effects"][0]["muscle"] == "quadriceps"
    assert not dj["unexplained"]
    found = dj["effects"][0]["parameters"]
    assert found["tone_nm"] == pytest.approx(case.truth["effects"][0]["size"], rel=0.2)
    lo, hi = dj["effects"][0]["intervals"]["tone_nm"]
    assert lo <= case.truth["effects"][0]["size"] <= hi


@pytest.mark.slow
def test_not_named_where_absent_or_where_the_muscle_only_lost_capacity():
    for effect, form, seed in ((None, None, 7), ("force_capacity_shift", "fcm_and_kcm", 4)):
        _, dj = _diagnose(effect, form, seed)
        assert dj["effect"] == (effect or "none")
        assert "tonic_extension" not in {e["effect"] for e in dj["effects"]}


def test_rests_after_stimulation_start_once_the_force_has_relaxed():
    t = np.arange(0, 4.0, 0.01)
    pw_q = np.where((t >= 1.0) & (t < 2.0), 300.0, 0.0)
    rests = after_stimulation(t, pw_q, 0 * pw_q)
    assert not rests[t < 2.0 + RELAXED_S - 0.02].any() and rests[t >= 2.0 + RELAXED_S].all()


@pytest.mark.slow
def test_not_named_where_the_stimulation_never_stops():
    """With no rest after stimulation, a slow extension while pulses arrive is not shown to be a tone."""
    leg = load_subject("S6L")
    rng = np.random.default_rng(5)
    pw = np.maximum(random_protocol(rng, 60.0), 150.0)  # a PW floor to the end: no rest
    pw[:100] = 0.0
    case = make_case(rng, leg, [draw_effect(rng, "tonic_extension", "lowpass")], 60.0, noise_deg=0.3, pw_q_us=pw)
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    assert "tonic_extension" not in {e.effect for e in d.effects}
    assert "rest after stimulation" in d.selection.not_credible["tonic_extension"]["tone_nm"]
