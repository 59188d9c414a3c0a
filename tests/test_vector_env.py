"""The native vector KneeFES-v0: the single env's trajectories row by row, next-step autoreset, safety, errors."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

import fes_gym  # noqa: F401  (registers the env)
from fes_gym import ENV_ID
from fes_gym.envs.knee_fes import TRAJECTORY_KEYS
from fes_gym.envs.layout import N_HIDDEN_DING, OBS_PREVIOUS_ACTION
from fes_gym.model.muscles.ding import DingModel
from fes_gym.subjects import load_subject

MODULE_ID = f"fes_gym:{ENV_ID}"


def make_both(n: int, **kwargs):
    native = gym.make_vec(MODULE_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec(MODULE_ID, num_envs=n, vectorization_mode="sync", **kwargs)
    return native, sync


def run_both(native, sync, actions: np.ndarray, seed: int) -> list:
    """Step both with the same actions; returns the (step, row, native metrics, sync metrics) of every episode end."""
    obs_n, _ = native.reset(seed=seed)
    obs_s, _ = sync.reset(seed=seed)
    np.testing.assert_array_equal(obs_n, obs_s)
    ends = []
    for k, a in enumerate(actions):
        obs_n, r_n, term_n, trunc_n, info_n = native.step(a)
        obs_s, r_s, term_s, trunc_s, info_s = sync.step(a)
        np.testing.assert_allclose(obs_n, obs_s, rtol=0, atol=1e-6, err_msg=f"step {k}")
        np.testing.assert_allclose(r_n, r_s, rtol=1e-12, atol=1e-12, err_msg=f"step {k}")
        np.testing.assert_array_equal(term_n, term_s)
        np.testing.assert_array_equal(trunc_n, trunc_s)
        for b in np.flatnonzero(info_s.get("_metrics", np.zeros(len(a), bool))):
            ends.append((k, b, {m: v[b] for m, v in info_n["metrics"].items() if not m.startswith("_")},
                         {m: v[b] for m, v in info_s["metrics"].items() if not m.startswith("_")}))
    return ends


def assert_episodes_agree(ends) -> None:
    """At least two episodes per row (3 rows), each with the same episode metrics natively and in sync."""
    assert len(ends) >= 3 * 2
    for _, _, m_native, m_sync in ends:
        assert m_native.keys() == m_sync.keys()
        for key, value in m_sync.items():
            assert m_native[key] == pytest.approx(value, rel=1e-9, abs=1e-9, nan_ok=True), key


@pytest.mark.parametrize("kwargs", [
    {"task": "track", "control_dt": 0.25, "randomize": True, "fatigue": True, "obs_noise_deg": 0.5},
    {"task": "random", "control_dt": 0.5, "observe": "full", "randomize": True, "muscles": "quadriceps"},
    {"task": "reach", "control_dt": 0.25, "subject": replace(load_subject("S6L"), frequency_hz=33.3)},
])
def test_each_row_follows_the_single_env_with_seed_plus_row(kwargs):
    """Over several episodes (next-step autoresets included) every row is gym.make's env reset with seed + row:
    same observations, rewards, ends and episode metrics."""
    native, sync = make_both(3, **kwargs)
    assert isinstance(native.unwrapped, VectorEnv) and native.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    actions = np.random.default_rng(1).uniform(-1.3, 1.3, (55, *native.action_space.shape)).astype(np.float32)
    assert_episodes_agree(run_both(native, sync, actions, seed=11))


@pytest.mark.parametrize("muscle_model", ["huxley", "ding"])
def test_next_step_autoreset_ignores_the_action_and_pays_nothing(tmp_path, muscle_model):
    leg = tmp_path / "strong_hamstrings.toml"  # as in test_envs: hamstrings that flex past 120 deg (either model)
    leg.write_text('name = "H"\nmass_kg = 50.0\nheight_m = 1.69\n[quadriceps]\nfcm_first_n = 270.0\n'
                   'fcm_updated_n = 270.0\n[hamstrings]\nfcm_n = 600.0\n', encoding="utf-8")
    native, sync = make_both(2, subject=str(leg), muscle_model=muscle_model)
    actions = np.tile(np.array([[-1.0, 1.0], [-1.0, -1.0]], np.float32), (40, 1, 1))
    ends = run_both(native, sync, actions, seed=0)
    k, row, metrics, _ = ends[0]
    assert row == 0 and metrics["terminated"]
    native.reset(seed=0)
    for _ in range(k + 1):
        _, r, term, _, info = native.step(actions[0])
    assert term[0] and not term[1] and info["penalty"][0] > 100.0
    obs, r, term, trunc, info = native.step(actions[0])
    assert r[0] == 0.0 and not term[0] and not trunc[0] and obs[0, -1] == 0.0  # reset: progress 0
    assert info["_t_s"].tolist() == [False, True] and info["subject"][0] == "H"


@pytest.mark.parametrize("muscle_model", ["huxley", "ding"])
def test_noise_and_draws_after_early_ends_follow_the_single_env(tmp_path, muscle_model):
    """Noisy observations with legs drawn at each reset: after episodes that end early (termination, a reset_mask
    reset) each row's generator stands where the single env's does, so the next draws and noise agree."""
    leg = tmp_path / "strong_hamstrings.toml"  # flexes past 120 deg: early terminations
    leg.write_text('name = "H"\nmass_kg = 50.0\nheight_m = 1.69\n[quadriceps]\nfcm_first_n = 270.0\n'
                   'fcm_updated_n = 270.0\n[hamstrings]\nfcm_n = 600.0\n', encoding="utf-8")
    kwargs = {"subject": str(leg), "randomize": True, "obs_noise_deg": 1.0, "control_dt": 0.25,
              "muscle_model": muscle_model}
    native, sync = make_both(3, **kwargs)
    actions = np.random.default_rng(3).uniform(-1.0, 1.0, (70, 3, 2)).astype(np.float32)
    actions[..., 1] = np.where(actions[..., 1] > 0.0, 1.0, actions[..., 1])  # hamstrings often at PW_max
    ends = run_both(native, sync, actions, seed=4)
    assert any(m["terminated"] for _, _, m, _ in ends) and len(ends) >= 6
    single = gym.make(MODULE_ID, **kwargs)
    single.reset(seed=7)
    native.reset(seed=[7, 8, 9])
    for _ in range(3):
        native.step(actions[0])
        single.step(actions[0][0])
    obs, _ = native.reset(options={"reset_mask": np.array([True, False, False])})  # mid-episode
    np.testing.assert_allclose(obs[0], single.reset()[0], atol=1e-6)
    for a in actions[:25]:
        obs, *_ = native.step(a)
        o, _, term, trunc, _ = single.step(a[0])
        np.testing.assert_allclose(obs[0], o, atol=1e-6)
        if term or trunc:
            break


@pytest.mark.parametrize("kwargs", [
    {"task": "track", "control_dt": 0.25, "fatigue": True, "observe": "full", "obs_noise_deg": 0.5},
    {"task": "random", "control_dt": 0.5, "randomize": True, "muscles": "quadriceps"},
])
def test_ding_rows_follow_the_single_ding_env(kwargs):
    """muscle_model="ding" (its own fatigue on, then off with legs drawn at each reset): every row is the single
    Ding env reset with seed + row over several episodes (next-step autoresets included), its observations in
    Ding's layout, rewards, ends, metrics and trajectory."""
    native, sync = make_both(3, muscle_model="ding", **kwargs)
    n_act = native.single_action_space.shape[0]
    hidden = N_HIDDEN_DING if kwargs.get("observe") == "full" else 0
    assert native.single_observation_space.shape == (OBS_PREVIOUS_ACTION + n_act + 1 + hidden,)
    actions = np.random.default_rng(1).uniform(-1.3, 1.3, (55, 3, n_act)).astype(np.float32)
    assert_episodes_agree(run_both(native, sync, actions, seed=11))
    for b in range(3):
        tr_native, tr_single = native.unwrapped.trajectory(b), sync.unwrapped.envs[b].unwrapped.trajectory()
        for key in TRAJECTORY_KEYS:
            np.testing.assert_allclose(tr_native[key], tr_single[key], rtol=1e-12, atol=1e-12, err_msg=key)
        assert (tr_single["mu_q"].min() < 1.0) == bool(kwargs.get("fatigue"))  # A / A_rest: Ding's fatigue acts


def test_reset_mask_resets_only_those_rows():
    native = gym.make_vec(MODULE_ID, num_envs=3, vectorization_mode="vector_entry_point")
    native.reset(seed=0)
    for _ in range(5):
        obs, *_ = native.step(np.zeros((3, 2), np.float32))
    obs2, info = native.reset(options={"reset_mask": np.array([False, True, False])})
    assert obs2[1, -1] == 0.0 and obs2[0, -1] == obs[0, -1] > 0.0 and info["_subject"].tolist() == [False, True, False]
    with pytest.raises(ValueError, match="reset_mask"):
        native.reset(options={"reset_mask": np.zeros(3, bool)})


def test_adversarial_actions_never_deliver_more_than_pw_max():
    native = gym.make_vec(MODULE_ID, num_envs=4, vectorization_mode="vector_entry_point", fatigue=True,
                          randomize=True)
    native.reset(seed=0)
    adversarial = np.array([(1e12, 1e12), (np.inf, -np.inf), (-np.inf, np.inf), (1e300, -1e300)])
    env = native.unwrapped
    for k in range(60):
        a = np.roll(adversarial, k, axis=0) if k % 2 == 0 else np.full((4, 2), 5.0)
        _, _, _, _, info = native.step(a)
        assert info["pw_q_us"].max() <= 420.0 and info["pw_h_us"].max() <= 420.0
        assert np.all(info["pw_q_us"] <= env._pw_max + 1e-12) and info["clipped"].all()
    for key in ("pw_q_us", "pw_h_us"):
        assert max(env.trajectory(b)[key].max() for b in range(4)) <= 420.0
    assert env._n_clipped.tolist() == [60] * 4
    with pytest.raises(ValueError, match="NaN"):
        native.step(np.full((4, 2), np.nan))


@pytest.mark.parametrize("kwargs, named", [({"num_envs": 0}, "num_envs"), ({"num_threads": 0}, "num_threads"),
                                           ({"render_mode": "rgb_array"}, "render"),
                                           ({"task": "jump"}, "task")])
def test_bad_arguments_give_one_clear_error(kwargs, named):
    kwargs = {"num_envs": 2, **kwargs}
    with pytest.raises(ValueError, match=named):
        gym.make_vec(MODULE_ID, vectorization_mode="vector_entry_point", **kwargs)


def test_a_muscle_model_without_a_batch_step_is_refused_in_one_line(monkeypatch):
    """The vector env steps what the model's ``hold_rows`` gives; a model without one is named, the sync env offered."""
    monkeypatch.setattr(DingModel, "hold_rows", None)
    with pytest.raises(ValueError, match=r"no compiled step for the ding muscle model.*vectorization_mode='sync'") as e:
        gym.make_vec(MODULE_ID, num_envs=2, vectorization_mode="vector_entry_point", muscle_model="ding")
    assert "\n" not in str(e.value)


def test_sb3_adapter_steps_like_make_vec_env_and_resets_at_once():
    """The SB3 adapter over the native env gives DummyVecEnv's observations, rewards, dones, terminal observations
    and TimeLimit flags for the same seed (the action map standing in for the action wrapper)."""
    from stable_baselines3.common.env_util import make_vec_env

    from agents.training import native_vec_env
    from agents.wrappers import RectifiedPW, rectified

    kwargs = {"task": "track", "control_dt": 0.25, "randomize": True, "fatigue": True}
    native = native_vec_env(kwargs, 3, seed=5, action_map=rectified)
    dummy = make_vec_env(MODULE_ID, n_envs=3, seed=5, env_kwargs=kwargs, wrapper_class=RectifiedPW)
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    actions = np.random.default_rng(2).uniform(-1, 1, (45, 3, 2)).astype(np.float32)
    n_done = 0
    for a in actions:
        obs_n, r_n, done_n, info_n = native.step(a)
        obs_d, r_d, done_d, info_d = dummy.step(a)
        np.testing.assert_allclose(obs_n, obs_d, atol=1e-6)
        np.testing.assert_allclose(r_n, r_d, rtol=1e-6)
        np.testing.assert_array_equal(done_n, done_d)
        for b in np.flatnonzero(done_d):
            n_done += 1
            np.testing.assert_allclose(info_n[b]["terminal_observation"], info_d[b]["terminal_observation"], atol=1e-6)
            assert info_n[b]["TimeLimit.truncated"] == info_d[b]["TimeLimit.truncated"]
            assert info_n[b]["episode"]["r"] == pytest.approx(info_d[b]["episode"]["r"], rel=1e-5)
            assert info_n[b]["metrics"]["nrmsd_pct"] == pytest.approx(info_d[b]["metrics"]["nrmsd_pct"], rel=1e-9)
    assert n_done == 6  # 20-step episodes: two per row
    native.close()


def test_train_with_n_envs_trains_on_the_native_vector_env(tmp_path):
    import json

    import train

    out = tmp_path / "models"
    train.main(["--algo", "ppo", "--n-envs", "8", "--timesteps", "256", "--eval-freq", "128", "--out-dir", str(out),
                "--tb-dir", str(tmp_path / "tb"), "--hyperparams", "n_steps:32", "batch_size:64", "n_epochs:1"])
    cfg = json.loads((out / "ppo_track_S6L.json").read_text(encoding="utf-8"))
    assert cfg["vec_env"] == "NativeVecEnv" and cfg["n_envs"] == 8 and cfg["timesteps_done"] >= 256
    assert (out / "ppo_track_S6L.zip").exists()


@pytest.mark.parametrize("muscle_model", ["huxley", "ding"])
def test_threads_change_nothing_but_speed(muscle_model):
    """The compiled step on all of numba's threads gives the one-thread trajectories."""
    obs = []
    for threads in (1, None):
        envs = gym.make_vec(MODULE_ID, num_envs=5, vectorization_mode="vector_entry_point", num_threads=threads,
                            randomize=True, fatigue=True, muscle_model=muscle_model)
        envs.reset(seed=2)
        for a in np.random.default_rng(0).uniform(-1, 1, (30, 5, 2)):
            o, *_ = envs.step(a)
        obs.append(o)
    np.testing.assert_array_equal(obs[0], obs[1])
