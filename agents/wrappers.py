"""Action wrappers the SB3 baselines train with (rl-zoo3's ``env_wrapper`` key of agents/hyperparams.yaml).

``SB3Policy`` applies the same map to a trained model's actions, so the model runs on the plain env.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


def rectified(action) -> np.ndarray:
    """Agent action b in [-1, 1] -> env action a with PW = max(b, 0) * PW_max (a = 2 max(b, 0) - 1)."""
    b = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
    return (2.0 * np.maximum(b, 0.0) - 1.0).astype(np.float32)


class RectifiedPW(gym.ActionWrapper):
    """The lower half of each action is "muscle off" (PW = max(b, 0) * PW_max).

    SAC's tanh-squashed Gaussian can only sit at the edge b = -1 (PW 0) by giving up most of its
    entropy, so with the plain map its entropy target kept the hamstrings half on: co-contraction,
    mean R_co 0.5 and E_mus 2.1 x the oracle's on the nominal track. With this map "off" is a wide
    region it can occupy at full entropy. Same action space; the env's PW_max bound is untouched.
    """

    def action(self, action):
        return rectified(action)


# env_wrapper names of agents/hyperparams.yaml -> the map SB3Policy applies to a model's actions
ACTION_MAPS = {"agents.wrappers.RectifiedPW": rectified}
