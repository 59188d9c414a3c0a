"""MPC behind the policy interface: wraps a receding-horizon controller with ``reset()`` and
``act(t_s, theta_deg, dtheta_deg_s) -> (pw_q_us, pw_h_us)`` (``fes_gym.synthesis``'s MPC)."""

from __future__ import annotations

from typing import Callable

import numpy as np

from agents.base import Policy, pw_to_action
from fes_gym.envs.knee_fes import measured


class MPCPolicy(Policy):
    """``make_controller(env)`` builds the controller for the leg and task of the env it is reset on
    (it plans with that nominal leg: fatigue, if on, is a model error the feedback has to absorb).
    ``sensor_offset_deg``: the sensor's zero the observed angle carries (``fes_gym.envs.real_setup.SensorReading``),
    taken off before the controller sees it, as a model of the leg identified with its sensor knows it."""

    name = "MPC"

    def __init__(self, make_controller: Callable, sensor_offset_deg: float = 0.0):
        self.make_controller = make_controller
        self.sensor_offset_deg = float(sensor_offset_deg)
        self.controller = None

    def reset(self, env) -> None:
        self.pw_max_us = env.pw_max_us
        self.n_act = env.action_space.shape[0]
        self.controller = self.make_controller(env)
        self.controller.reset()

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        theta, dtheta, _ = measured(obs)
        pw = np.asarray(self.controller.act(info["t_s"], theta - self.sensor_offset_deg, dtheta), dtype=np.float64)
        return pw_to_action(pw[: self.n_act], self.pw_max_us)


def synthesis_mpc(sensor_offset_deg: float = 0.0) -> MPCPolicy:
    """The synthesis package's MPC (``fes_gym.synthesis.mpc.MPCController``) behind the policy interface: it plans
    with the env's leg (fatigue, when on, is a model error it has to absorb) against the env's reference, on the
    env's control interval, with the muscles the env stimulates. ImportError where the synthesis is not installed."""
    from fes_gym.synthesis import HAMSTRINGS, QUADRICEPS
    from fes_gym.synthesis.mpc import MPCController

    def build(env):
        muscles = (QUADRICEPS,) if env.muscles == "quadriceps" else (QUADRICEPS, HAMSTRINGS)
        return MPCController(env.leg, env.reference_deg, muscles=muscles, control_dt_s=env.control_dt)

    return MPCPolicy(build, sensor_offset_deg)
