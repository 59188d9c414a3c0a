"""What a real setup adds to KneeFES-v0 between a controller and the leg: the angle sensor's zero and coloured
noise (``SensorReading``) and the muscles' electromechanical delay (``DelayedCommand``); and, for training that
survives them, a new such setup each episode with the sensor's gaps (``RandomisedSetup``).

Both are Gymnasium wrappers of the env (``fes_gym.realdata.twin`` runs our controllers on a session's twin through
them); a trained model's own wrapper goes around them (``agents.sb3.SB3Policy.wrap``). The env's reward, trajectory
and metrics stay those of the knee itself: the wrappers change only what the controller observes and when its
command arrives.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from numbers import Integral

import gymnasium as gym
import numpy as np

from fes_gym import ENV_ID
from fes_gym.envs.layout import (
    ANGLE_SCALE_DEG,
    ERROR_SCALE_DEG,
    OBS_BOUND,
    OBS_DTHETA,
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
        self.configure(offset_deg, noise_rms_deg, noise_lag1_correlation, noise_dt_s)
        self.noise_deg = math.nan  # the noise of the last observation; NaN: none drawn in this episode yet

    def configure(self, offset_deg: float, noise_rms_deg: float, noise_lag1_correlation: float,
                  noise_dt_s: float) -> None:
        """The sensor's zero and noise from the next observation on (the class docstring's arguments)."""
        self.offset_deg = check_range(f"{ENV_ID} sensor: offset_deg", offset_deg, SENSOR_OFFSET_RANGE_DEG, "deg")
        self.noise_rms_deg = check_range(f"{ENV_ID} sensor: noise_rms_deg", noise_rms_deg, OBS_NOISE_RANGE_DEG, "deg")
        lag1 = check_range(f"{ENV_ID} sensor: noise_lag1_correlation", noise_lag1_correlation, (0.0, 1.0))
        dt_s = check_range(f"{ENV_ID} sensor: noise_dt_s", noise_dt_s, NOISE_DT_RANGE_S, "s")
        self.correlation = lag1 ** (self.env.unwrapped.control_dt / dt_s)  # between successive observations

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
        self.set_delays(delays_s)

    def set_delays(self, delays_s) -> None:
        """The delays from the next ``reset`` on (the class docstring's argument)."""
        n_act = self.env.action_space.shape[0]
        delays_s = list(np.atleast_1d(np.asarray(delays_s, dtype=object)))
        if len(delays_s) != n_act:
            raise InputError(f"{ENV_ID} delay: delays_s needs one delay per action entry ({n_act}), "
                             f"got {len(delays_s)}")
        dt_s = self.env.unwrapped.control_dt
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


# A real setup drawn each episode (plausible values, from the lab's logs and the legs identified on them): the sensor's
# zero against the leg's rest; its noise from the lab's IMU at rest (0.01-0.09 deg RMS, lag-1 correlation 0.99 at
# 0.01 s) to the seed's sensor (0.2-0.5 deg, white); the delays identified (quadriceps 0.06-0.24 s); the logs' angle
# gaps (50-240 ms, a few a minute)
SETUP_RANGES = {
    "offset_deg": (-3.0, 3.0),
    "noise_rms_deg": (0.0, 0.5),
    "noise_lag1_correlation": (0.0, 0.99),
    "quadriceps_delay_s": (0.0, 0.25),
    "hamstrings_delay_s": (0.0, 0.1),
    "gaps_per_min": (0.0, 6.0),
    "gap_s": (0.05, 0.24),
}
GAP_RATE_RANGE_PER_MIN = (0.0, 600.0)  # ten gaps a second is no sensor at all
GAP_RANGE_S = (0.0, 10.0)  # a gap of seconds is a lost sensor, not a dropout
SETUP_NOISE_DT_S = 0.01  # the noise's correlation is drawn at this sample interval (the lab's 100 Hz)
SETUP_SEED_SALT = 0x5E7  # the setup's draws: their own stream, seeded with the episode's seed


def _checked_ranges(ranges) -> dict:
    """``SETUP_RANGES`` with ``ranges`` over some, each a (low, high) pair (its values are checked
    by the wrappers that take them, low <= high by ``RandomisedSetup``); else an InputError naming the range."""
    ranges = {} if ranges is None else ranges
    if not isinstance(ranges, dict):
        raise InputError(f"{ENV_ID} setup: ranges = {ranges!r}: must be a dict of name -> (low, high)")
    unknown = set(ranges) - set(SETUP_RANGES)
    if unknown:
        raise InputError(f"{ENV_ID} setup: unknown range(s) {sorted(unknown)}; known: {', '.join(SETUP_RANGES)}")
    for name, r in ranges.items():
        if isinstance(r, (str, bytes)) or not isinstance(r, (Sequence, np.ndarray)) or len(r) != 2:
            raise InputError(f"{ENV_ID} setup: {name} = {r!r}: must be a (low, high) pair")
    return {**SETUP_RANGES, **ranges}


class RandomisedSetup(gym.Wrapper):
    """
    A new real setup each episode: ``SensorReading`` over ``DelayedCommand`` with each value drawn uniformly from
    its range in ``SETUP_RANGES`` (``ranges`` overrides some; a range (v, v) holds v), and the sensor's gaps. A gap
    starts at a control step with probability gaps_per_min x control_dt / 60 and lasts gap_s; through it the
    controller's reading holds its last value (angle and velocity; the error follows the moving reference against the
    held angle), as a controller reading a sensor that has stopped sending does.

    The draws come from the wrapper's own generator, seeded by ``reset(seed=...)`` (with ``SETUP_SEED_SALT``), so an
    episode's setup repeats with its seed and leaves the env's own draws (leg, Fcm, noise) as they are; never seeded,
    it starts from fresh entropy, so that unseeded copies (a vector env's) draw different setups. ``setup``
    holds the episode's values. The env's reward and metrics stay the knee's. Domain randomisation for training:
    a controller to be judged on one setup is run through ``SensorReading`` and ``DelayedCommand`` with it.
    """

    def __init__(self, env: gym.Env, ranges: dict | None = None):
        self.ranges = _checked_ranges(ranges)
        n_act = env.action_space.shape[0]
        self.delay = DelayedCommand(env, [0.0] * n_act)
        self.sensor = SensorReading(self.delay, noise_dt_s=SETUP_NOISE_DT_S)
        super().__init__(self.sensor)
        for end in (0, 1):  # either end of every range is a setup the wrappers take
            self._apply({name: r[end] for name, r in self.ranges.items()})
        for name, (lo, hi) in self.ranges.items():  # both ends are numbers the wrappers take
            if lo > hi:
                raise InputError(f"{ENV_ID} setup: {name} = ({lo:g}, {hi:g}): needs low <= high")
        self._rng = np.random.default_rng()  # unseeded resets: fresh entropy, as the env's own np_random
        self.setup: dict[str, float] = {}
        self._gap_left = 0
        self._held: np.ndarray | None = None

    def _apply(self, s: dict[str, float]) -> None:
        self.sensor.configure(s["offset_deg"], s["noise_rms_deg"], s["noise_lag1_correlation"], SETUP_NOISE_DT_S)
        self.delay.set_delays([s["quadriceps_delay_s"], s["hamstrings_delay_s"]][:len(self.delay.delay_steps)])
        check_range(f"{ENV_ID} setup: gaps_per_min", s["gaps_per_min"], GAP_RATE_RANGE_PER_MIN, "/min")
        check_range(f"{ENV_ID} setup: gap_s", s["gap_s"], GAP_RANGE_S, "s")

    def _draw(self) -> None:
        self.setup = {name: float(self._rng.uniform(lo, hi)) for name, (lo, hi) in self.ranges.items()}
        self._apply(self.setup)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, Integral) or seed < 0:
                raise InputError(f"{ENV_ID} setup: seed = {seed!r}: must be a non-negative integer or None")
            self._rng = np.random.default_rng([seed, SETUP_SEED_SALT])
        self._draw()
        obs, info = self.env.reset(seed=seed, options=options)
        self._gap_left, self._held = 0, obs.copy()
        return obs, {**info, "setup": dict(self.setup)}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        dt_s = self.env.unwrapped.control_dt
        if self._gap_left == 0 and self._rng.random() < self.setup["gaps_per_min"] * dt_s / 60.0:
            self._gap_left = max(1, round(self.setup["gap_s"] / dt_s))
        if self._gap_left > 0:
            self._gap_left -= 1
            obs = self._held_reading(obs)
        else:
            self._held = obs.copy()
        return obs, reward, terminated, truncated, info

    def _held_reading(self, obs: np.ndarray) -> np.ndarray:
        held = np.array(obs, dtype=np.float32)
        held[OBS_THETA], held[OBS_DTHETA] = self._held[OBS_THETA], self._held[OBS_DTHETA]
        # error = reference - reading: the reference moved on, the reading did not
        held[OBS_ERROR] = obs[OBS_ERROR] + (obs[OBS_THETA] - self._held[OBS_THETA]) * ANGLE_SCALE_DEG / ERROR_SCALE_DEG
        return np.clip(held, -OBS_BOUND, OBS_BOUND)
