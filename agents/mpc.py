"""MPC behind the policy interface: wraps a receding-horizon controller with ``reset()`` and
``act(t_s, theta_deg, dtheta_deg_s) -> (pw_q_us, pw_h_us)`` (``fes_gym.synthesis``'s MPC)."""

from __future__ import annotations

from typing import Callable

import numpy as np

from agents.base import Policy, pw_to_action
from fes_gym.envs.knee_fes import measured


class MPCPolicy(Policy):
    """``make_controller(env)`` builds the controller for the leg and task of the env it is reset on
    (it plans with that nominal leg: fatigue, if on, is a model error the feedback has to absorb)."""

    name = "MPC"

    def __init__(self, make_controller: Callable):
        self.make_controller = make_controller
        self.controller = None

    def reset(self, env) -> None:
        self.pw_max_us = env.pw_max_us
        self.n_act = env.action_space.shape[0]
        self.controller = self.make_controller(env)
        self.controller.reset()

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        theta, dtheta, _ = measured(obs)
        pw = np.asarray(self.controller.act(info["t_s"], theta, dtheta), dtype=np.float64)
        return pw_to_action(pw[: self.n_act], self.pw_max_us)
