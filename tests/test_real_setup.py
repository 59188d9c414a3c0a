"""fes_gym.envs.real_setup.RandomisedSetup (a new real setup each episode) and the PPO-int wrapper trained through
it, with its integral's anti-windup."""

import numpy as np
import pytest

from agents.wrappers import (
    ClampedErrorIntegral,
    ErrorIntegral,
    NoisyIntegralFeedbackPW,
    RandomisedIntegralFeedbackPW,
)
from fes_gym.envs.knee_fes import (
    ANGLE_SCALE_DEG,
    ERROR_SCALE_DEG,
    OBS_DTHETA,
    OBS_ERROR,
    OBS_REFERENCE,
    OBS_THETA,
    KneeFESEnv,
)
from fes_gym.envs.real_setup import SETUP_RANGES, RandomisedSetup
from fes_gym.errors import InputError


def _env(**kwargs) -> KneeFESEnv:
    return KneeFESEnv(task="repetitive", muscles="quadriceps", **kwargs)


def test_each_episode_draws_its_setup_within_the_ranges_and_repeats_with_its_seed():
    env = RandomisedSetup(_env())
    setups = [env.reset(seed=s)[1]["setup"] for s in range(40)]
    for name, (lo, hi) in SETUP_RANGES.items():
        values = [s[name] for s in setups]
        assert lo <= min(values) and max(values) <= hi and np.ptp(values) > 0.3 * (hi - lo), name
    assert env.reset(seed=7)[1]["setup"] == setups[7]  # the seed repeats the setup ...
    assert env.sensor.offset_deg == setups[7]["offset_deg"]
    assert env.delay.delay_steps == [round(setups[7]["quadriceps_delay_s"] / 0.05)]
    plain = _env()
    plain.reset(seed=7)
    assert env.unwrapped.leg == plain.leg  # ... and leaves the env's own draws as they were


def test_a_held_range_gives_that_setup_and_the_reading_carries_it():
    env = RandomisedSetup(_env(), {"offset_deg": (2.0, 2.0), "noise_rms_deg": (0.0, 0.0), "gaps_per_min": (0.0, 0.0),
                                   "quadriceps_delay_s": (0.0, 0.0)})
    obs, _ = env.reset(seed=1)
    obs, *_, info = env.step([0.0])
    assert obs[OBS_THETA] * ANGLE_SCALE_DEG == pytest.approx(info["theta_deg"] + 2.0, abs=1e-3)
    assert obs[OBS_REFERENCE] * ANGLE_SCALE_DEG == pytest.approx(info["ref_deg"] + 2.0, abs=1e-3)


def test_through_a_gap_the_reading_holds_and_the_error_follows_the_reference():
    env = RandomisedSetup(_env(), {"noise_rms_deg": (0.0, 0.0), "gaps_per_min": (600.0, 600.0),
                                   "gap_s": (0.2, 0.2), "quadriceps_delay_s": (0.0, 0.0)})
    obs, _ = env.reset(seed=2)
    held = 0
    for _ in range(200):
        before = obs
        obs, *_ = env.step([0.5])  # the leg moves every step: an unchanged reading is a gap
        held += int(obs[OBS_THETA] == before[OBS_THETA] and obs[OBS_DTHETA] == before[OBS_DTHETA])
        reading = obs[OBS_THETA] * ANGLE_SCALE_DEG
        assert obs[OBS_ERROR] * ERROR_SCALE_DEG == pytest.approx(obs[OBS_REFERENCE] * ANGLE_SCALE_DEG - reading,
                                                                 abs=1e-3)
    assert held > 50  # 600 gaps a minute of 4 steps each: most steps are in one


def test_a_bad_range_is_refused_naming_it():
    with pytest.raises(InputError, match="unknown range"):
        RandomisedSetup(_env(), {"offset": (0.0, 1.0)})
    with pytest.raises(InputError, match="low <= high"):
        RandomisedSetup(_env(), {"gap_s": (0.2, 0.1)})
    with pytest.raises(InputError, match="delays_s"):
        RandomisedSetup(_env(), {"quadriceps_delay_s": (0.0, 5.0)})


@pytest.mark.parametrize("ranges, words", [
    ({"offset_deg": (1.0,)}, "offset_deg = \\(1.0,\\): must be a \\(low, high\\) pair"),
    ({"offset_deg": (1.0, 2.0, 3.0)}, "offset_deg = .*: must be a \\(low, high\\) pair"),
    ({"offset_deg": 1.0}, "offset_deg = 1.0: must be a \\(low, high\\) pair"),
    ({"offset_deg": "ab"}, "offset_deg = 'ab': must be a \\(low, high\\) pair"),
    ({"offset_deg": (float("nan"), 1.0)}, "offset_deg = nan: must be in \\[-90, 90\\]"),
    ({"offset_deg": (0.0, float("inf"))}, "offset_deg = inf: must be in \\[-90, 90\\]"),
    ({"gap_s": (-0.1, 0.1)}, "gap_s = -0.1"),
    ([("offset_deg", (0.0, 1.0))], "ranges = .*: must be a dict"),
])
def test_a_range_that_is_no_pair_or_no_number_is_refused_in_one_line_naming_it(ranges, words):
    with pytest.raises(InputError, match=words) as caught:
        RandomisedSetup(_env(), ranges)
    assert "\n" not in str(caught.value)


def test_a_negative_seed_is_refused_naming_it_and_seedless_resets_go_on():
    env = RandomisedSetup(_env())
    with pytest.raises(InputError, match="seed = -1: must be a non-negative integer"):
        env.reset(seed=-1)
    for _ in range(3):
        obs, _ = env.reset(seed=None)
        assert env.observation_space.contains(obs)


def test_unseeded_copies_draw_different_setups():
    """A vector env's copies reset with no seed each: one fixed stream would give them all the same setups."""
    first, second = (RandomisedSetup(_env()).reset(seed=None)[1]["setup"] for _ in range(2))
    assert first != second


def test_the_clamped_integral_unwinds_at_once_where_the_plain_one_winds_up():
    class Env:
        control_dt = 0.05

    obs = np.zeros(16, np.float32)
    plain, clamped = ErrorIntegral(), ClampedErrorIntegral()
    for f in (plain, clamped):
        f.reset(Env())
        obs[OBS_ERROR] = 30.0 / ERROR_SCALE_DEG  # a 30 deg error held for 60 s: the leg cannot reach it
        for _ in range(1200):
            f.extra(obs)
        obs[OBS_ERROR] = -30.0 / ERROR_SCALE_DEG
        f.extra(obs)
    assert plain.error_integral_deg_s == pytest.approx(1800.0 - 1.5, rel=1e-6)  # wound up far beyond its slot
    assert clamped.error_integral_deg_s == pytest.approx(20.0 - 1.5)  # within what its slot shows


def test_the_wrapper_trains_through_the_draws_and_is_evaluated_without_them():
    wrapped = RandomisedIntegralFeedbackPW(_env())
    assert isinstance(wrapped.env, RandomisedSetup)
    obs, info = wrapped.reset(seed=0)
    assert "setup" in info and obs.shape == (wrapped.observation_space.shape[0],)
    evaluated = RandomisedIntegralFeedbackPW(_env(), **RandomisedIntegralFeedbackPW.evaluation_kwargs)
    assert isinstance(evaluated.env, KneeFESEnv) and evaluated.observation_space == wrapped.observation_space


def test_the_noise_only_wrapper_draws_the_sensors_noise_and_nothing_else():
    wrapped = NoisyIntegralFeedbackPW(_env())
    setups = [wrapped.reset(seed=s)[1]["setup"] for s in range(20)]
    for name in ("offset_deg", "quadriceps_delay_s", "hamstrings_delay_s", "gaps_per_min"):
        assert all(s[name] == 0.0 for s in setups), name
    noise = [s["noise_rms_deg"] for s in setups]
    assert SETUP_RANGES["noise_rms_deg"][0] <= min(noise) and max(noise) <= SETUP_RANGES["noise_rms_deg"][1]
    assert np.ptp(noise) > 0.2 and np.ptp([s["noise_lag1_correlation"] for s in setups]) > 0.4
    evaluated = NoisyIntegralFeedbackPW(_env(), **NoisyIntegralFeedbackPW.evaluation_kwargs)
    assert isinstance(evaluated.env, KneeFESEnv)
