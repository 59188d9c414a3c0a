"""Env wrappers the SB3 baselines train with (rl-zoo3's ``env_wrapper`` key of agents/hyperparams.yaml).

A trained model is run through the wrapper it was trained in (``SB3Policy.wrap``, as rl-zoo3's
``create_test_env`` re-applies ``env_wrapper``): each wrapper is written once, here. A wrapper whose action map
is stateless and element-wise says so with ``vector_action`` (the same map on a batch of actions), so that
training may run it on the native vector env.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.base import pw_to_action
from fes_gym.envs.knee_fes import ERROR_SCALE_DEG, OBS_BOUND, OBS_DTHETA, OBS_ERROR, OBS_PREVIOUS_ACTION
from fes_gym.envs.real_setup import RandomisedSetup
from fes_gym.model.equations import recruitment_inverse_pw_us

FINE_ERROR_SCALE_DEG = 2.0  # observation: tracking error (deg) / 2
ERROR_INTEGRAL_SCALE_DEG_S = 2.0  # observation: integral of the error (deg s) / 2
# IncrementalIntegralPW: b = 1 raises the PW by this much in one control step (the committed reduced-system patterns,
# results/synthesis/patterns/, change by ~55 us per 50 ms at their 99th percentile); b = 0.01 is then 0.6 us, where
# b = 0.0024 is 1 us in RectifiedPW
PW_STEP_US = 60.0
# TorqueFractionIntegralPW: b = 1 asks each muscle for this multiple of the leg's gravity torque K (the shank held
# horizontal), enough to lift it and accelerate it (plausible value, not from the paper)
TORQUE_PER_GRAVITY = 2.0
# HistoryIntegralPW: control steps of the past whose velocity, error and PW the observation repeats (0.15 s at
# 20 Hz, about the muscle's force build-up; a plausible value, not from the paper)
HISTORY_STEPS = 3


def rectified(action) -> np.ndarray:
    """Agent action b in [-1, 1] -> env action a with PW = max(b, 0) * PW_max (a = 2 max(b, 0) - 1)."""
    b = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)  # float64: a huge value clips, no overflow
    return (2.0 * np.maximum(b, 0.0) - 1.0).astype(np.float32)


class RectifiedPW(gym.ActionWrapper):
    """The lower half of each action is "muscle off" (PW = max(b, 0) * PW_max).

    SAC's tanh-squashed Gaussian can only sit at the edge b = -1 (PW 0) by giving up most of its
    entropy, so with the plain map its entropy target kept the hamstrings half on: co-contraction,
    mean R_co 0.5 and E_mus 2.1 x the oracle's on the nominal track. With this map "off" is a wide
    region it can occupy at full entropy. Same action space; the env's PW_max bound is untouched.
    """

    vector_action = staticmethod(rectified)  # stateless, element-wise: the native vector env applies it per row

    def action(self, action):
        return rectified(action)


class ErrorIntegral:
    """The tracking error, finely scaled, and its running integral over the episode: what a PI controller
    uses to notice a persistent error. The env's observation is a snapshot, so a memoryless policy cannot
    tell a weak leg (or a fatigued muscle) from a strong one; the integral can (``reset`` at each episode
    start, ``observation`` once per step)."""

    n_extra = 2  # observation slots appended: error / FINE_ERROR_SCALE_DEG, integral / ERROR_INTEGRAL_SCALE_DEG_S
    integral_limit_deg_s = math.inf  # the integral's anti-windup clamp (inf: none, as the committed PPO-int had)

    def __init__(self):
        self.dt_s = 0.0
        self.error_integral_deg_s = 0.0

    def reset(self, env) -> None:
        """``env``: the unwrapped KneeFESEnv (its control interval)."""
        self.dt_s = env.control_dt
        self.error_integral_deg_s = 0.0

    def extra(self, obs: np.ndarray) -> np.ndarray:
        """The appended slots for the env's observation ``obs`` (integrates its error: once per step)."""
        error_deg = float(obs[OBS_ERROR]) * ERROR_SCALE_DEG
        limit = self.integral_limit_deg_s
        self.error_integral_deg_s = min(max(self.error_integral_deg_s + error_deg * self.dt_s, -limit), limit)
        return np.array([error_deg / FINE_ERROR_SCALE_DEG, self.error_integral_deg_s / ERROR_INTEGRAL_SCALE_DEG_S])

    def observation(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` with the two slots appended, clipped to the env's bounds."""
        return np.clip(np.concatenate([obs, self.extra(obs)]), -OBS_BOUND, OBS_BOUND).astype(np.float32)


class ErrorHistory(ErrorIntegral):
    """``ErrorIntegral`` plus, for each of the last ``HISTORY_STEPS`` control steps (newest first), the knee
    velocity, the fine error and the first muscle's previous action as the env observed them then: frame stacking
    of the slots that move. The muscle's force is not measured; the recent PWs and the velocity's change show what
    it is doing (a snapshot of angle, velocity and last PW cannot tell a force building up from one decaying).
    Before the episode has a past, the first observation stands for it (Gymnasium's ``FrameStackObservation``
    pads the same way). With both muscles the hamstrings' past PWs are not repeated (their last one is in the
    env's observation)."""

    n_extra = ErrorIntegral.n_extra + 3 * HISTORY_STEPS

    def reset(self, env) -> None:
        super().reset(env)
        self.past: list[np.ndarray] = []

    def observation(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` with the error's slots and the past steps' slots appended, clipped to the env's bounds."""
        extra = self.extra(obs)  # fine error, integral
        now = np.array([obs[OBS_DTHETA], extra[0], obs[OBS_PREVIOUS_ACTION]])
        past = self.past or [now] * HISTORY_STEPS
        self.past = [now, *past[:-1]]
        return np.clip(np.concatenate([obs, extra, *past]), -OBS_BOUND, OBS_BOUND).astype(np.float32)


class IntegralFeedbackPW(gym.Wrapper):
    """``RectifiedPW`` with the tracking error's integral in the observation (``ErrorIntegral``): a policy
    trained from scratch (no oracle plan) that can still remove a leg's or a fatigued muscle's steady error."""

    feedback_class = ErrorIntegral  # the per-episode state of the appended observation slots

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = env.observation_space
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (base.shape[0] + self.feedback_class.n_extra,),
                                            np.float32)
        self.feedback = self.feedback_class()

    def env_action(self, action) -> np.ndarray:
        # a feedback class with an ``action`` method is also the action map (the PW an incremental agent reached)
        return getattr(self.feedback, "action", rectified)(action)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.feedback.reset(self.env.unwrapped)
        return self.feedback.observation(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(self.env_action(action))
        return self.feedback.observation(obs), reward, terminated, truncated, info


class ClampedErrorIntegral(ErrorIntegral):
    """``ErrorIntegral`` with anti-windup: the integral held within what its slot shows (+-OBS_BOUND x its scale),
    so that after a long saturation (a reference the leg cannot reach at PW_max) it unwinds as soon as the error
    turns, instead of after as long again."""

    integral_limit_deg_s = OBS_BOUND * ERROR_INTEGRAL_SCALE_DEG_S


class RandomisedIntegralFeedbackPW(IntegralFeedbackPW):
    """``IntegralFeedbackPW`` with the integral's anti-windup (``ClampedErrorIntegral``), trained through a new real
    setup each episode (``fes_gym.envs.real_setup.RandomisedSetup``: the sensor's zero, coloured noise and gaps, the
    muscles' delays) so that one policy serves a setup it has not seen. Evaluated (``evaluation_kwargs``, which
    ``agents.sb3.SB3Policy`` applies) without the draws: on the setup the scenario or twin gives it."""

    feedback_class = ClampedErrorIntegral
    evaluation_kwargs = {"randomise": False}
    setup_ranges: dict | None = None  # RandomisedSetup's ranges over some of SETUP_RANGES (None: all as they are)

    def __init__(self, env: gym.Env, randomise: bool = True):
        super().__init__(RandomisedSetup(env, self.setup_ranges) if randomise else env)


class NoisyIntegralFeedbackPW(RandomisedIntegralFeedbackPW):
    """``RandomisedIntegralFeedbackPW`` with only the sensor's noise drawn each episode (0-0.5 deg RMS, white to
    coloured: SETUP_RANGES'), learnt from the start; the sensor's zero, the delays and the gaps held at none."""

    setup_ranges = {"offset_deg": (0.0, 0.0), "quadriceps_delay_s": (0.0, 0.0), "hamstrings_delay_s": (0.0, 0.0),
                    "gaps_per_min": (0.0, 0.0)}


class IncrementalPW(ErrorIntegral):
    """``ErrorIntegral`` plus the PW the agent moves: each action b in [-1, 1] changes each muscle's PW by
    b PW_STEP_US, within [0, PW_max]. With the absolute maps a 1 us correction on the most sensitive leg (S9L) is a
    change of 0.0024 in b, below what SAC's critic resolves (docs/experiments/plain_sac.md); here it is b = 0.017, and
    it lasts until the next correction. The env's observation already holds the PW reached (previous action)."""

    def reset(self, env) -> None:
        super().reset(env)
        self.pw_max_us = env.pw_max_us
        self.pw_us = np.zeros(env.action_space.shape)  # the episode starts at rest, no stimulation

    def action(self, action) -> np.ndarray:
        """The env action (a = 2 PW / PW_max - 1) after the agent's change ``action``."""
        b = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if np.isnan(b).any():  # it would stay in the PW reached for the rest of the episode
            raise ValueError(f"IncrementalPW: action has NaN: {action}")
        self.pw_us = np.clip(self.pw_us + PW_STEP_US * b, 0.0, self.pw_max_us)
        return pw_to_action(self.pw_us, self.pw_max_us).astype(np.float32)


class IncrementalIntegralPW(IntegralFeedbackPW):
    """``IntegralFeedbackPW``'s observation with ``IncrementalPW``'s action: the agent changes the PW rather than
    sets it (velocity form), from scratch and with no oracle plan."""

    feedback_class = IncrementalPW


class TorqueFraction(ErrorIntegral):
    """``ErrorIntegral`` plus an action in units of the leg's own gravity torque: b asks each muscle for the
    torque ``max(b, 0) TORQUE_PER_GRAVITY K``, and the PW is Eq. 3 inverted for the recruitment that gives it at
    the leg's first-identified Fcm, ``alpha = torque / (Fcm r)``. The PW-to-angle gain then differs little
    between legs: with ``rectified`` one us moves S9L's knee four times as far as S9R's (a strong quadriceps on
    the same shank), so S9L's precise PW is a small part of the action range and of SAC's critic's resolution.
    The map uses the identified leg (its file), never the drawn Fcm or the fatigue, which the integral sees."""

    def reset(self, env) -> None:
        super().reset(env)
        leg, self.pw_max_us = env.leg, env.pw_max_us
        muscles = (leg.quadriceps, leg.hamstrings)[:env.action_space.shape[0]]
        fcm_n = [leg.fcm_first_n] + [m.fcm_n for m in muscles[1:]]  # the model a synthesis is planned with
        self.alpha_per_b = np.array([TORQUE_PER_GRAVITY * leg.static_torque_nm / (f * m.moment_arm_m)
                                     for f, m in zip(fcm_n, muscles)])
        self.curves = [(m.c1, m.c2, m.c3, leg.pw_scale_us) for m in muscles]

    def action(self, action) -> np.ndarray:
        """The env action (a = 2 PW / PW_max - 1) for the agent's torque fractions ``action``."""
        b = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if np.isnan(b).any():
            raise ValueError(f"TorqueFraction: action has NaN: {action}")
        pw_us = np.zeros(b.shape)
        for i, (alpha, (c1, c2, c3, scale_us)) in enumerate(zip(np.maximum(b, 0.0) * self.alpha_per_b, self.curves)):
            if alpha >= c1:  # more than Eq. 3 recruits: the most that may be delivered
                pw_us[i] = self.pw_max_us
            elif alpha > 0.0:  # below Eq. 3's value at PW -> 0+ the inverse is negative: not delivered
                pw_us[i] = recruitment_inverse_pw_us(alpha, c1, c2, c3, scale_us)
        return pw_to_action(pw_us, self.pw_max_us).astype(np.float32)


class TorqueFractionIntegralPW(IntegralFeedbackPW):
    """``IntegralFeedbackPW``'s observation with ``TorqueFraction``'s action: the agent asks for a torque in units
    of the leg's gravity torque rather than for a PW, from scratch and with no oracle plan."""

    feedback_class = TorqueFraction


class HistoryIntegralPW(IntegralFeedbackPW):
    """``IntegralFeedbackPW``'s action with ``ErrorHistory``'s observation: the error's integral and the last
    0.15 s of velocity, error and PW, from scratch and with no oracle plan. The committed plain SAC seeds, trained
    without sensor noise, meet their target through it and are fragile under noise (S9L 7.0 x the oracle at 0.3 deg:
    docs/experiments/plain_sac.md, session 16)."""

    feedback_class = ErrorHistory



def wrapper_class(name: str | None):
    """The class an rl-zoo3 ``env_wrapper`` entry names (``module.Class``), or None; anything that is not a
    Gymnasium wrapper class is refused (ValueError)."""
    if not name:
        return None
    import importlib

    module, _, cls = name.rpartition(".")
    if not module:
        raise ValueError(f"{name!r} is not module.Class")
    found = getattr(importlib.import_module(module), cls)
    if not (isinstance(found, type) and issubclass(found, gym.Wrapper)):
        raise ValueError(f"{name!r} is not a gymnasium.Wrapper class")
    return found
