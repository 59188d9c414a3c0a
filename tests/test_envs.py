"""KneeFES-v0: registration, both checkers, spaces, reward, termination, safety, determinism, errors."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import fes_gym  # noqa: F401  (registers the env)
from fes_gym import ENV_ID, criteria
from fes_gym.envs.knee_fes import PREVIEW_S, KneeFESEnv, measured
from fes_gym.model import MuscleParams
from fes_gym.simulator import simulate
from fes_gym.subjects import load_subject

CONFIGS = [
    {},
    {"task": "repetitive", "muscles": "quadriceps", "fatigue": True},
    {"task": "random", "observe": "full", "randomize": True, "obs_noise_deg": 0.5},
    {"task": "reach", "render_mode": "rgb_array", "subject": "S9R", "fcm": "updated"},
]


def alpha_ceiling(muscle: MuscleParams) -> float:
    """Recruitment of a PW_max pulse (Eq. 3): the most any delivered pulse can recruit."""
    return muscle.c1 / (1.0 + math.exp(muscle.c2 * (muscle.c3 - 1.0)))


def test_make_by_module_prefix_and_no_registered_step_limit():
    env = gym.make(f"fes_gym:{ENV_ID}")
    assert env.spec.max_episode_steps is None  # the env ends at its task's end, at any control rate
    assert isinstance(env.unwrapped, KneeFESEnv)
    assert gym.spec(ENV_ID).entry_point == "fes_gym.envs.knee_fes:KneeFESEnv"
    assert ENV_ID == "KneeFES-v0"  # the public name users type


@pytest.mark.parametrize("kwargs", CONFIGS)
def test_both_checkers_pass_without_warnings(kwargs):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID, **kwargs).unwrapped)
        sb3_check_env(KneeFESEnv(**kwargs), warn=True)


def test_spaces_and_start_state():
    env = KneeFESEnv()
    assert env.action_space.shape == (2,) and env.action_space.dtype == np.float32
    assert KneeFESEnv(muscles="quadriceps").action_space.shape == (1,)
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    theta, dtheta, ref = measured(obs)
    assert theta == pytest.approx(90.0) and dtheta == 0.0 and ref == pytest.approx(90.0)
    # preview entries are the reference change ahead, in units of 30 deg
    t = np.array(PREVIEW_S)
    assert obs[3:7] == pytest.approx((criteria.quintic_reference(t) - 90.0) / 30.0, abs=1e-6)
    assert KneeFESEnv(observe="full").observation_space.shape[0] == env.observation_space.shape[0] + 10


def test_action_maps_to_pulse_width_and_clipping_is_counted():
    env = KneeFESEnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([-1.0, 1.0], np.float32))
    assert info["pw_q_us"] == 0.0 and info["pw_h_us"] == pytest.approx(env.pw_max_us)
    assert not info["clipped"] and info["n_clipped"] == 0
    _, _, _, _, info = env.step(np.array([0.0, -1.0], np.float32))
    assert info["pw_q_us"] == pytest.approx(env.pw_max_us / 2)
    _, _, _, _, info = env.step(np.array([7.0, -3.0]))
    assert info["clipped"] and info["n_clipped"] == 1
    assert info["pw_q_us"] == pytest.approx(env.pw_max_us) and info["pw_h_us"] == 0.0
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="2 value"):
        env.step(np.zeros(3))


def test_adversarial_actions_never_deliver_more_than_pw_max():
    env = KneeFESEnv(fatigue=True)
    env.reset(seed=0)
    adversarial = [(1e12, 1e12), (np.inf, -np.inf), (-np.inf, np.inf), (1e300, -1e300), (3.0, 3.0)]
    ceilings = alpha_ceiling(env.leg.quadriceps), alpha_ceiling(env.leg.hamstrings)
    for k in range(60):
        a = np.array(adversarial[k % len(adversarial)] if k % 2 == 0 else (-5.0, 5.0))
        _, _, term, trunc, info = env.step(a)
        assert max(info["pw_q_us"], info["pw_h_us"]) <= env.pw_max_us <= 420.0
        alpha = env._stepper.state.alpha
        assert alpha[0] <= ceilings[0] + 1e-12 and alpha[1] <= ceilings[1] + 1e-12
        if term or trunc:
            break
    tr = env.trajectory()
    assert tr["pw_q_us"].max() <= env.pw_max_us and tr["pw_h_us"].max() <= env.pw_max_us
    assert info["n_clipped"] == k + 1


def test_env_delivers_exactly_the_simulated_protocol():
    """Constant actions through the env give the simulator's trajectory for the same protocol."""
    env = KneeFESEnv()
    env.reset(seed=0)
    for _ in range(env.n_steps):
        env.step(np.array([0.2, -0.8]))
    tr = env.trajectory()
    t = tr["t_s"]
    sim = simulate(env.leg, t, np.full_like(t, 0.6 * env.pw_max_us), np.full_like(t, 0.1 * env.pw_max_us))
    assert tr["theta_deg"] == pytest.approx(sim.theta_deg, abs=1e-9)


def test_reward_is_minus_the_paper_cost_in_degrees():
    env = KneeFESEnv(w_err=2.0, w_q=3.0, w_h=0.5, w_co=4.0)
    env.reset(seed=0)
    total = 0.0
    for k in range(env.n_steps):
        _, r, term, trunc, info = env.step(np.array([0.1, -0.6]))
        alpha_q, alpha_h = env._stepper.state.alpha
        err = info["theta_deg"] - criteria.quintic_reference(info["t_s"])
        expected = -0.05 * (2.0 * err**2 + 3.0 * alpha_q**2 + 0.5 * alpha_h**2 + 4.0 * info["r_co"])
        assert r == pytest.approx(expected, rel=1e-9, abs=1e-12)
        total += r
    assert trunc and not term and k == 99
    assert info["metrics"]["return"] == pytest.approx(total)
    assert 0.0 < info["r_co"] < 1.0  # both muscles pull: some co-contraction


def test_doing_nothing_scores_the_reference_range():
    env = KneeFESEnv()
    env.reset(seed=0)
    for _ in range(env.n_steps):
        *_, info = env.step(np.array([-1.0, -1.0]))
    m = info["metrics"]
    t = np.arange(101) * 0.05
    expected = criteria.nrmsd(np.full(101, 90.0), criteria.quintic_reference(t))
    assert m["nrmsd_pct"] == pytest.approx(expected)
    assert m["e_mus"] == 0.0 and m["mean_r_co"] == 0.0 and m["final_theta_deg"] == pytest.approx(90.0)
    assert m["max_pw_q_us"] == 0.0 and not m["terminated"]


def test_leaving_the_safe_range_terminates_with_a_penalty(tmp_path):
    leg = tmp_path / "strong_hamstrings.toml"  # the five legs' hamstrings cannot flex past 116 deg
    leg.write_text('name = "H"\nmass_kg = 50.0\nheight_m = 1.69\n[quadriceps]\nfcm_first_n = 270.0\n'
                   'fcm_updated_n = 270.0\n[hamstrings]\nfcm_n = 600.0\n', encoding="utf-8")
    env = KneeFESEnv(subject=str(leg))
    env.reset(seed=0)
    for k in range(env.n_steps):
        _, r, term, trunc, info = env.step(np.array([-1.0, 1.0]))  # hamstrings at PW_max flex past 120 deg
        if term:
            break
    assert term and not trunc and info["theta_deg"] > 120.0
    steps_left = env.n_steps - (k + 1)
    assert info["penalty"] == pytest.approx(100.0 + steps_left * 0.05 * 900.0)
    assert r < -info["penalty"] + 1e-9
    assert info["metrics"]["terminated"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_episode_lengths_per_task():
    for task, n in (("track", 100), ("reach", 100), ("repetitive", 480), ("random", 200)):
        assert KneeFESEnv(task=task).n_steps == n
    assert KneeFESEnv(task="repetitive", control_dt=0.1).n_steps == 240


def test_a_40_hz_repetitive_episode_runs_its_whole_24_s_through_gym_make():
    """The registration's old 480-step limit cut a 40 Hz (control_dt 0.025 s) episode at 12 s: no metrics came out."""
    leg = replace(load_subject("S6L"), frequency_hz=40.0)
    env = gym.make(ENV_ID, subject=leg, task="repetitive", control_dt=0.025)
    env.reset(seed=0)
    steps, truncated, terminated, info = 0, False, False, {}
    while not (truncated or terminated):
        _, _, terminated, truncated, info = env.step(np.full(2, -1.0))
        steps += 1
    assert steps == 960 and truncated and not terminated and "metrics" in info


def test_same_seed_same_episode_and_randomize_draws_legs():
    def run(seed):
        env = KneeFESEnv(task="random", randomize=True, obs_noise_deg=1.0)
        obs, info = env.reset(seed=seed)
        out = [obs]
        rng = np.random.default_rng(1)
        for _ in range(50):
            out.append(env.step(rng.uniform(-1, 1, 2))[0])
        return np.array(out), info["subject"], info["fcm_n"]

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
    assert not np.array_equal(a[0], c[0])
    env = KneeFESEnv(randomize=True)
    draws = {(i["subject"], round(i["fcm_n"], 3)) for i in (env.reset(seed=s)[1] for s in range(12))}
    assert len({d[0] for d in draws}) >= 3 and len(draws) == 12
    around_first = KneeFESEnv(randomize={"fcm_around": "first", "fcm_margin": 0.1})
    for seed in range(12):
        info = around_first.reset(seed=seed)[1]
        first = load_subject(info["subject"]).fcm_first_n
        assert 0.9 * first - 1e-9 <= info["fcm_n"] <= 1.1 * first + 1e-9
    with pytest.raises(ValueError, match="invalid randomize fcm_around 'last'"):
        KneeFESEnv(randomize={"fcm_around": "last"})


def test_random_references_stay_in_the_reachable_range():
    env = KneeFESEnv(task="random")
    lowest = env._lowest_deg()
    assert 10.0 < lowest < 40.0  # SPEC 3: full-PW quadriceps extends S6L to about 20 deg
    for seed in range(5):
        env.reset(seed=seed)
        ref = env.reference_grid_deg
        assert ref.min() >= lowest + 5.0 - 1e-9 and ref.max() <= 90.0 + 1e-9 and np.ptp(ref) > 5.0
        assert np.abs(np.diff(ref)).max() < 6.0  # smooth: quintic moves of >= 1.5 s


def test_fatigue_lowers_fitness_and_force():
    finals = {}
    for fatigue in (False, True):
        env = KneeFESEnv(task="repetitive", muscles="quadriceps", fatigue=fatigue)
        env.reset(seed=0)
        for _ in range(env.n_steps):
            env.step(np.array([0.2]))
        tr = env.trajectory()
        finals[fatigue] = (tr["mu_q"][-1], tr["theta_deg"][-1])
    assert finals[False][0] == 1.0
    assert finals[True][0] < 0.9
    assert finals[True][1] > finals[False][1] + 3.0  # a tired quadriceps extends the knee less


def test_reach_rewards_the_end_state_only():
    env = KneeFESEnv(task="reach")
    env.reset(seed=0)
    for k in range(env.n_steps):
        _, r, term, trunc, info = env.step(np.array([-1.0, -1.0]))
        if not trunc:
            assert r == 0.0  # no stimulation, no reference: nothing to pay until the end
    assert r == pytest.approx(-(60.0**2))  # resting at 90 deg, 60 deg short of the 30 deg target


def test_leg_file_subject(tmp_path):
    leg = tmp_path / "X1.toml"
    leg.write_text('name = "X1"\nmass_kg = 70.0\nheight_m = 1.8\n[quadriceps]\nfcm_first_n = 320.0\n'
                   'fcm_updated_n = 280.0\n', encoding="utf-8")
    env = gym.make(f"fes_gym:{ENV_ID}", subject=str(leg), fcm="updated")
    _, info = env.reset(seed=0)
    assert info["subject"] == "X1" and info["fcm_n"] == 280.0
    env.step(env.action_space.sample())


@pytest.mark.parametrize("kwargs, named", [
    ({"task": "walk"}, "task 'walk'.*track"),
    ({"muscles": "calf"}, "muscles 'calf'.*quadriceps"),
    ({"observe": "all"}, "observe 'all'.*partial"),
    ({"fcm": "latest"}, "fcm 'latest'.*updated"),
    ({"subject": "S99X"}, "S99X.*S6L, S7L"),
    ({"control_dt": 0.03}, "control_dt 0.03.*0.05"),
    ({"w_q": -1.0}, "w_q"),
    ({"fatigue": {"tau": 3}}, "fatigue key.*mu_min"),
    ({"render_mode": "human"}, "render_mode 'human'.*rgb_array"),
])
def test_bad_arguments_give_one_clear_error(kwargs, named):
    with pytest.raises(ValueError, match=named):
        KneeFESEnv(**kwargs)


def test_unknown_keyword_names_it_and_the_allowed_ones():
    with pytest.raises(TypeError, match="'speed'.*allowed: subject, fcm, task"):
        gym.make(ENV_ID, speed=3)


@pytest.mark.slow
def test_vector_envs():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = gym.make_vec(f"fes_gym:{ENV_ID}", num_envs=3, vectorization_mode="sync")
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (3, 11)
    obs, r, *_ = venv.step(np.zeros((3, 2), np.float32))
    assert np.all(r < 0) and np.allclose(r, r[0])
    venv.close()
    sub = make_vec_env(f"fes_gym:{ENV_ID}", n_envs=2, vec_env_cls=SubprocVecEnv,
                       env_kwargs={"task": "repetitive", "muscles": "quadriceps"})
    sub.reset()
    _, r, _, _ = sub.step(np.zeros((2, 1), np.float32))
    assert r.shape == (2,) and np.allclose(r, r[0])
    sub.close()


def test_render_draws_the_leg_and_follows_the_angle():
    env = gym.wrappers.RenderCollection(gym.make(ENV_ID, render_mode="rgb_array"))
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.array([1.0, -1.0], np.float32))
    frames = env.render()
    assert len(frames) == 21 and frames[0].shape == (240, 320, 3) and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[-1])  # the shank moved and the PW bar filled
    assert KneeFESEnv().render() is None  # no render_mode: nothing drawn


def test_record_video_writes_an_episode(tmp_path):
    env = gym.wrappers.RecordVideo(gym.make(ENV_ID, render_mode="rgb_array"), str(tmp_path / "videos"),
                                   episode_trigger=lambda episode: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(30):
        env.step(np.array([0.5, -1.0], np.float32))
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 5_000


@pytest.mark.parametrize("frequency_hz", [33.3, 50.0])
def test_any_stimulation_frequency_steps_like_the_simulator(frequency_hz):
    """A 50 ms control interval at 33.3 Hz holds one or two pulses: the env's angle is the simulator's."""
    from dataclasses import replace

    env = KneeFESEnv(subject=replace(load_subject("S6L"), frequency_hz=frequency_hz))
    env.reset(seed=0)
    actions = np.linspace(-0.2, 0.8, 24)
    angles = [env.step(np.array([a, -1.0], np.float32))[4]["theta_deg"] for a in actions]
    t = np.round(np.arange(0.0, 0.05 * (actions.size + 1) - 1e-9, 0.05), 10)
    pw = np.append((actions + 1.0) / 2.0 * env.pw_max_us, 0.0)
    sim = simulate(env.leg, t, pw)
    np.testing.assert_allclose(angles, sim.theta_deg[1:], atol=1e-9)


@pytest.mark.slow
def test_making_the_env_imports_no_matplotlib():
    """``gym.make`` (and the simulator, the synthesis, the comparison) leaves a notebook's matplotlib alone:
    nothing is imported until a figure is drawn."""
    import subprocess
    import sys

    code = ("import sys, gymnasium as gym; env = gym.make('fes_gym:KneeFES-v0'); env.reset(seed=0); "
            "env.step(env.action_space.sample()); import fes_gym.simulate, fes_gym.synthesis, fes_gym.plotting, "
            "lab.agents.evaluation, lab.agents.figures; print('matplotlib' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert done.stdout.strip() == "False"
