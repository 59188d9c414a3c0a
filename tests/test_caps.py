"""agents.caps: SAC with the CAPS action-smoothness terms."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th

from agents.caps import CapsSAC
from fes_gym.envs.knee_fes import KneeFESEnv


def caps_model(**kwargs) -> CapsSAC:
    return CapsSAC("MlpPolicy", KneeFESEnv(task="repetitive", muscles="quadriceps"), seed=0, device="cpu",
                   policy_kwargs={"net_arch": [16, 16]}, learning_starts=100, batch_size=64, **kwargs)


def test_smoothness_loss_is_the_weighted_mean_distance_of_the_deterministic_actions():
    model = caps_model(lambda_temporal=0.3, lambda_spatial=0.0)
    obs = th.rand(10, model.observation_space.shape[0])
    next_obs = th.rand(10, model.observation_space.shape[0])
    with th.no_grad():
        expected = 0.3 * np.linalg.norm((model.actor(obs, deterministic=True)
                                         - model.actor(next_obs, deterministic=True)).numpy(), axis=1).mean()
        assert float(model.smoothness_loss(obs, next_obs)) == pytest.approx(expected, rel=1e-6)
        assert float(model.smoothness_loss(obs, obs)) == 0.0  # same states, same actions
        spatial = caps_model(lambda_temporal=0.0, lambda_spatial=1.0, spatial_std=0.0)
        assert float(spatial.smoothness_loss(obs, next_obs)) == 0.0  # no perturbation: nothing to smooth
        spatial.spatial_std = 0.5
        assert float(spatial.smoothness_loss(obs, next_obs)) > 0.0


@pytest.mark.slow
def test_the_actor_step_adds_the_smoothness_gradient_on_a_replay_batch():
    """The hook on the actor's optimiser back-propagates the CAPS terms of the batch it draws, on top of the
    gradient already there (SAC's actor loss); without weights there is no hook."""
    model = caps_model(lambda_temporal=1.0)
    model.learn(200)  # fills the replay buffer (and trains a little)
    assert not caps_model().actor.optimizer._optimizer_step_pre_hooks
    batch = model.replay_buffer.sample(model.batch_size)
    model.replay_buffer.sample = lambda *args, **kwargs: batch  # the hook's draw, fixed
    params = [p for p in model.actor.parameters() if p.requires_grad]
    model.actor.optimizer.zero_grad()
    model.smoothness_loss(batch.observations, batch.next_observations).backward()
    expected = [p.grad.clone() if p.grad is not None else th.zeros_like(p) for p in params]
    base = [th.full_like(p, 0.01) for p in params]  # stands for the actor loss's gradient
    for p, g in zip(params, base):
        p.grad = g.clone()
    model._add_smoothness_gradient(model.actor.optimizer, (), {})
    for p, g, e in zip(params, base, expected):
        assert th.allclose(p.grad, g + e, atol=1e-7)
    assert any(e.abs().sum() > 0 for e in expected)


@pytest.mark.slow
def test_a_large_temporal_weight_makes_the_policy_change_its_action_less_from_step_to_step():
    """The same run with and without a (large) temporal term: the deterministic action's mean change along the
    stored transitions falls many-fold (the behaviour CAPS is for; 0.17 against 0.005 when written)."""
    changes = {}
    for weight in (0.0, 100.0):
        model = caps_model(lambda_temporal=weight, learning_rate=3e-3)
        model.learn(800)
        batch = model.replay_buffer.sample(700)
        with th.no_grad():
            step = model.actor(batch.next_observations, deterministic=True) - model.actor(batch.observations,
                                                                                            deterministic=True)
        changes[weight] = float(th.linalg.vector_norm(step, dim=1).mean())
    assert changes[100.0] < 0.2 * changes[0.0]


def test_saved_and_loaded_keeps_the_weights_and_the_hook(tmp_path):
    model = caps_model(lambda_temporal=0.2, lambda_spatial=0.1, spatial_std=0.02)
    model.save(tmp_path / "caps.zip")
    loaded = CapsSAC.load(tmp_path / "caps.zip", device="cpu")
    assert (loaded.lambda_temporal, loaded.lambda_spatial, loaded.spatial_std) == (0.2, 0.1, 0.02)
    assert len(loaded.actor.optimizer._optimizer_step_pre_hooks) == 1


@pytest.mark.parametrize(("key", "value"), [("lambda_temporal", -0.1), ("lambda_spatial", math.nan),
                                            ("spatial_std", math.inf)])
def test_a_negative_or_non_finite_weight_is_refused(key, value):
    with pytest.raises(ValueError, match=f"{key} must be a finite number >= 0"):
        caps_model(**{key: value})
