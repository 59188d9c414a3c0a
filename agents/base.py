"""The policy interface every controller of KneeFES-v0 implements, and one rollout loop for all.

A policy maps what the environment returns (observation and info) to an action in [-1, 1]
(PW = (a + 1) / 2 * PW_max). ``wrap(env)`` gives the env it acts in (a trained model: the wrapper it was trained
in; the others: ``env`` itself); ``reset(env)`` is called after ``env.reset()`` with the unwrapped env, so
a policy can read the leg, the task and the control interval it is run on.
"""

from __future__ import annotations

import numpy as np


class Policy:
    """Base class: SB3 agents, the open-loop oracle, MPC and PID all share it."""

    name = "policy"

    def wrap(self, env):
        """The env this policy acts in, around ``env`` (made with gymnasium.make or the class)."""
        return env

    def reset(self, env) -> None:
        """Start of an episode on ``env`` (the unwrapped KneeFESEnv)."""

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        raise NotImplementedError


def pw_to_action(pw_us, pw_max_us: float) -> np.ndarray:
    """The action that commands ``pw_us`` (inverse of the env's map), clipped to [-1, 1]; a NaN PW
    (a controller gone wrong) becomes 0: nothing stimulated."""
    pw = np.clip(np.nan_to_num(np.asarray(pw_us, dtype=np.float64), nan=0.0), 0.0, pw_max_us)
    return 2.0 * pw / pw_max_us - 1.0


def rollout(env, policy: Policy, seed: int | None = 0) -> tuple[dict, dict]:
    """Run one episode of ``policy`` on ``env`` (made with gymnasium.make or the class);
    returns the episode metrics and the trajectory on the control grid."""
    env = policy.wrap(env)
    obs, info = env.reset(seed=seed)
    policy.reset(env.unwrapped)
    while True:
        obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
        if terminated or truncated:
            return info["metrics"], env.unwrapped.trajectory()
