"""KneeFES-v0's recorded task, the real setup's wrappers (sensor, delay) and our controllers on a twin within 420 us."""

import warnings
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

from agents.base import rollout
from agents.models import model_files
from agents.mpc import synthesis_mpc
from fes_gym import ENV_ID
from fes_gym.cli.common import run
from fes_gym.envs.knee_fes import ANGLE_SCALE_DEG, ERROR_SCALE_DEG, OBS_ERROR, OBS_REFERENCE, OBS_THETA, KneeFESEnv
from fes_gym.envs.real_setup import DelayedCommand, SensorReading
from fes_gym.errors import InputError
from fes_gym.realdata import twin, twin_control
from fes_gym.subjects import load_subject

DT_S = 0.05


def _reference(n: int = 41) -> np.ndarray:
    """A reference on the control grid: from rest up to 40 deg and back, n samples."""
    return 65.0 + 25.0 * np.cos(np.linspace(0.0, 2.0 * np.pi, n))


def test_recorded_task_tracks_the_given_reference_for_its_length():
    from gymnasium.utils.env_checker import check_env

    ref = _reference()
    env = gym.make(ENV_ID, task="recorded", reference_deg=ref, muscles="quadriceps")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    obs, info = env.reset(seed=0)
    assert info["ref_deg"] == ref[0] and obs[OBS_REFERENCE] == pytest.approx(ref[0] / ANGLE_SCALE_DEG)
    steps, truncated = 0, False
    while not truncated:
        obs, _, terminated, truncated, info = env.step(np.zeros(1))
        steps += 1
        assert not terminated
    assert steps == ref.size - 1 and info["metrics"]["duration_s"] == pytest.approx((ref.size - 1) * DT_S)
    np.testing.assert_array_equal(env.unwrapped.trajectory()["ref_deg"], ref)
    assert env.unwrapped.reference_deg(100.0) == ref[-1]  # the preview holds the last value
    assert KneeFESEnv(task="track").n_steps == 100  # the generated tasks keep their own length


@pytest.mark.parametrize("reference, named", [
    (None, "needs reference_deg.*got none"), ([], r"got shape \(0,\)"), ([90.0], r"shape \(1,\)"),
    (np.full((3, 3), 60.0), r"shape \(3, 3\)"), ([90.0, np.nan, 80.0], r"reference_deg\[1\] = nan"),
    ([90.0, 130.0], r"reference_deg\[1\] = 130: must be in \[0, 120\] deg"), ("abc", "no array of numbers"),
])
def test_a_bad_recorded_reference_is_one_line_exit_2(reference, named, capsys):
    with pytest.raises(InputError, match=named):
        KneeFESEnv(task="recorded", reference_deg=reference)

    def make(argv):
        KneeFESEnv(task="recorded", reference_deg=reference)

    assert run(make, [], prog="env") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "reference_deg" in err


def test_only_the_recorded_task_takes_a_reference_and_no_leg_above_420_us():
    with pytest.raises(InputError, match="reference_deg is the 'recorded' task's"):
        KneeFESEnv(task="track", reference_deg=_reference())
    with pytest.raises(InputError, match="pw_max_us = 500: must be in"):
        KneeFESEnv(subject=replace(load_subject("S6L"), pw_max_us=500.0))


def test_sensor_reading_adds_the_zero_and_an_ar1_noise_of_its_rms_and_colour():
    env = SensorReading(KneeFESEnv(task="recorded", reference_deg=np.full(4001, 90.0), muscles="quadriceps"),
                        offset_deg=2.0, noise_rms_deg=1.0, noise_lag1_correlation=0.9 ** 0.5, noise_dt_s=DT_S / 2)
    obs, _ = env.reset(seed=3)
    readings, noise = [obs], [env.noise_deg]
    for _ in range(4000):
        obs, *_ = env.step(np.full(1, -1.0))  # at rest: the reading is 90 deg + zero + noise
        readings.append(obs)
        noise.append(env.noise_deg)
    readings, noise = np.array(readings), np.array(noise)
    np.testing.assert_allclose(readings[:, OBS_THETA] * ANGLE_SCALE_DEG, 92.0 + noise, atol=1e-4)
    np.testing.assert_allclose(readings[:, OBS_REFERENCE] * ANGLE_SCALE_DEG, 92.0, atol=1e-4)
    np.testing.assert_allclose(readings[:, OBS_ERROR] * ERROR_SCALE_DEG, -noise, atol=1e-4)
    assert np.sqrt(np.mean(noise ** 2)) == pytest.approx(1.0, abs=0.15)
    assert np.corrcoef(noise[:-1], noise[1:])[0, 1] == pytest.approx(0.9, abs=0.03)  # at the control interval
    with pytest.raises(InputError, match="noise_lag1_correlation = 1.5"):
        SensorReading(KneeFESEnv(), noise_lag1_correlation=1.5)


def test_delayed_command_arrives_whole_intervals_later_and_the_controller_sees_its_own():
    env = DelayedCommand(KneeFESEnv(task="recorded", reference_deg=_reference(), muscles="quadriceps"), [0.11])
    assert env.delay_steps == [2]
    env.reset(seed=0)
    commands = np.linspace(-1.0, 1.0, 8)
    for k, a in enumerate(commands):
        obs, *_, info = env.step([a])
        assert obs[8] == pytest.approx(a)  # the previous-action slot: the command just sent
        arrived = commands[k - 2] if k >= 2 else -1.0
        assert info["pw_q_us"] == pytest.approx((arrived + 1.0) / 2.0 * 420.0)
    with pytest.raises(InputError, match="one delay per action entry"):
        DelayedCommand(KneeFESEnv(muscles="quadriceps"), [0.1, 0.1])


def _twin_leg():
    """A strong twin as twin.twin_leg gives it (50 Hz, the recording's 500 us, a delay): our 420 us still binds."""
    leg = replace(load_subject("S6L"), frequency_hz=50.0, pw_max_us=500.0, sensor_offset_deg=0.5)
    return replace(leg, quadriceps=replace(leg.quadriceps, delay_s=0.1))


def _trial(duration_s: float = 3.0) -> twin_control.RecordedTrial:
    """A recorded trial whose reference goes beyond any leg's reach (10 deg): the controllers saturate."""
    t = np.arange(0.0, duration_s, 0.005)
    ref = 90.0 - 80.0 * np.sin(np.pi * t / duration_s) ** 2
    return twin_control.RecordedTrial((0.0, float(t[-1])), t, ref, np.ones(t.size, bool))


def test_our_controllers_on_a_twin_never_exceed_420_us():
    """MPC and PPO-int (seed 0, where committed) on a twin of PW limit 500 us, asked for more than it can give."""
    sensor = twin_control.Sensor(0.5, 0.05, 0.95, 0.01)
    trial = _trial()
    found = {"MPC": [(None, synthesis_mpc(sensor.offset_deg))]}
    models = model_files(twin.MODELS_DIR, twin_control.LEARNED_MODELS["PPO-int"])
    if models:
        from agents.sb3 import SB3Policy

        found["PPO-int"] = [(0, SB3Policy(models[0][1]))]
    out, traces = twin_control.evaluate_trial(trial, _twin_leg(), sensor, found, {})
    assert set(out["learned_pw"]) == set(found) == set(traces)
    for name, pw in out["learned_pw"].items():
        assert pw["max_us"] <= 420.0 and pw["saturated_fraction"] > 0.0 and out["learned"][name] > 0.0
    assert not out["follows_within_420_us"] and out["reach_420_deg"] > out["reference_most_extended_deg"] + 1.0
    leg = twin_control.controller_leg(_twin_leg())
    env = twin_control.twin_env(leg, trial.control_grid(sensor.offset_deg)[1], sensor, 0.1)
    _, tr = rollout(env, found["MPC"][0][1], seed=0)
    assert leg.pw_max_us == 420.0 and tr["pw_q_us"].max() <= 420.0 and tr["pw_h_us"].max() == 0.0
