"""What a real setup adds to KneeFES-v0 between a controller and the leg: the angle sensor's zero and coloured
noise (``SensorReading``) and the muscles' electromechanical delay (``DelayedCommand``).

Both are Gymnasium wrappers of the env (``fes_gym.realdata.twin`` runs our controllers on a session's twin through
them); a trained model's own wrapper goes around them (``agents.sb3.SB3Policy.wrap``). The env's reward, trajectory
and metrics stay those of the knee itself: the wrappers change only what the controller observes and when its
command arrives.
"""

from __future__ import annotations

import math
from collections import deque

import gymnasium as gym
import numpy as np

from fes_gym import ENV_ID
from fes_gym.envs.layout import (
    ANGLE_SCALE_DEG,
    ERROR_SCALE_DEG,
    OBS_BOUND,
    OBS_ERROR,
    OBS_PREVIOUS_ACTION,
    OBS_REFERENCE,
    OBS_THETA,
)
from fes_gym.errors import InputError
from fes_gym.model.limits import OBS_NOISE_RANGE_DEG, check_range

SENSOR_OFFSET_RANGE_DEG = (-90.0, 90.0)  # a sensor zero beyond a quarter turn measures another joint
NOISE_DT_RANGE_S = (1e-4, 10.0)
DELAY_RANGE_S = (0.0, 1.0)  # electromechanical delays are tens to a few hundred ms


class SensorReading(gym.ObservationWrapper):
    """
    The knee angle of the observation as a real angle sensor reads it.

    The measured angle (slot ``OBS_THETA``) is the knee angle plus the sensor's zero ``offset_deg`` plus a
    coloured noise: a stationary AR(1) noise of RMS ``noise_rms_deg`` whose correlation between samples
    ``noise_dt_s`` apart is ``noise_lag1_correlation`` (``fes_gym.noise.RestNoise``'s rms_deg, lag1_correlation
    and dt_s), so between two observations one control interval apart it is that correlation to the power
    control_dt / noise_dt_s. The reference (``OBS_REFERENCE``) is shown in the sensor's frame too, reference +
    offset_deg, as a controller that compares the reading with it has it; the tracking error (``OBS_ERROR``)
    therefore carries only the noise. The velocity, the preview and the rest are the env's. The noise is drawn
    from the env's ``np_random`` (seeded by ``reset(seed=...)``).

    Arguments: ``offset_deg`` in [-90, 90] deg; ``noise_rms_deg`` in [0, 90] deg; ``noise_lag1_correlation`` in
    [0, 1]; ``noise_dt_s`` in [1e-4, 10] s. A value outside raises ``ValueError`` naming it and its range.
    """

    def __init__(self, env: gym.Env, offset_deg: float = 0.0, noise_rms_deg: float = 0.0,
                 noise_lag1_correlation: float = 0.0, noise_dt_s: float = 0.01):
        super().__init__(env)
        self.offset_deg = check_range(f"{ENV_ID} sensor: offset_deg", offset_deg, SENSOR_OFFSET_RANGE_DEG, "deg")
        self.noise_rms_deg = check_range(f"{ENV_ID} sensor: noise_rms_deg", noise_rms_deg, OBS_NOISE_RANGE_DEG, "deg")
        lag1 = check_range(f"{ENV_ID} sensor: noise_lag1_correlation", noise_lag1_correlation, (0.0, 1.0))
        dt_s = check_range(f"{ENV_ID} sensor: noise_dt_s", noise_dt_s, NOISE_DT_RANGE_S, "s")
        self.correlation = lag1 ** (env.unwrapped.control_dt / dt_s)  # between successive observations
        self.noise_deg = math.nan  # the noise of the last observation; NaN: none drawn in this episode yet

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.noise_deg = math.nan
        return self.observation(obs), info

    def _next_noise_deg(self) -> float:
        rng = self.env.unwrapped.np_random
        if math.isnan(self.noise_deg):  # the first observation: drawn from the stationary distribution
            return self.noise_rms_deg * float(rng.standard_normal())
        innovation = self.noise_rms_deg * math.sqrt(1.0 - self.correlation ** 2) * float(rng.standard_normal())
        return self.correlation * self.noise_deg + innovation

    def observation(self, observation):
        self.noise_deg = self._next_noise_deg() if self.noise_rms_deg > 0.0 else 0.0
        obs = np.array(observation, dtype=np.float32)
        obs[OBS_THETA] += (self.offset_deg + self.noise_deg) / ANGLE_SCALE_DEG
        obs[OBS_REFERENCE] += self.offset_deg / ANGLE_SCALE_DEG
        obs[OBS_ERROR] -= self.noise_deg / ERROR_SCALE_DEG
        return np.clip(obs, -OBS_BOUND, OBS_BOUND)


class DelayedCommand(gym.Wrapper):
    """
    Each muscle's command reaches the env ``delays_s`` later (one delay per action entry: the quadriceps, then
    the hamstrings), rounded to whole control intervals, as the env holds one PW per interval; before a command
    arrives the muscle gets none (action -1). The observation's previous-action slots show the controller's own
    last command, which is what it knows, not the delayed one the env received.

    Arguments: ``delays_s``, a sequence of one delay per action entry, each in [0, 1] s. A value outside raises
    ``ValueError`` naming it and its range.
    """

    def __init__(self, env: gym.Env, delays_s):
        super().__init__(env)
        n_act = env.action_space.shape[0]
        delays_s = list(np.atleast_1d(np.asarray(delays_s, dtype=object)))
        if len(delays_s) != n_act:
            raise InputError(f"{ENV_ID} delay: delays_s needs one delay per action entry ({n_act}), "
                             f"got {len(delays_s)}")
        dt_s = env.unwrapped.control_dt
        self.delay_steps = [round(check_range(f"{ENV_ID} delay: delays_s[{i}]", d, DELAY_RANGE_S, "s") / dt_s)
                            for i, d in enumerate(delays_s)]
        self._sent: deque = deque(maxlen=max(self.delay_steps) + 1)  # the commands sent, newest last

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        n_act = self.env.action_space.shape[0]
        self._sent.clear()
        self._sent.extend([np.full(n_act, -1.0)] * self._sent.maxlen)  # nothing stimulated before the start
        return obs, info

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if np.isnan(action).any():  # refused now, as the env would, not when it arrives
            raise ValueError(f"action contains NaN: {action!r}")
        self._sent.append(np.clip(action, -1.0, 1.0))
        arriving = np.array([self._sent[-1 - steps][i] for i, steps in enumerate(self.delay_steps)])
        obs, reward, terminated, truncated, info = self.env.step(arriving)
        obs = np.array(obs, dtype=np.float32)
        obs[OBS_PREVIOUS_ACTION:OBS_PREVIOUS_ACTION + arriving.size] = self._sent[-1]
        return obs, reward, terminated, truncated, info
