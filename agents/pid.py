"""PID baseline: a static feedforward map (PW that holds each angle on the nominal leg) plus PID on
the measured angle; extension error drives the quadriceps, flexion error the hamstrings."""

from __future__ import annotations

import math

import numpy as np

from agents.base import Policy, pw_to_action
from fes_gym.envs.knee_fes import measured
from fes_gym.model import LegParams
from fes_gym.simulator import Stepper

FF_LEVELS = 22  # PW levels of the static map, 0 ... PW_max
FF_HOLD_S = 3.0  # long enough for the leg to settle at each level (relaxation ~0.3 s, swing ~1 s)


def static_map(leg: LegParams, control_dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(settled angle deg, quadriceps PW us) for constant quadriceps PW levels, angles increasing."""
    pw_us = np.linspace(0.0, leg.pw_max_us, FF_LEVELS)
    angle_deg = np.empty_like(pw_us)
    stepper = Stepper(leg, control_dt_s=control_dt_s)
    n_hold = round(FF_HOLD_S / control_dt_s)
    for i, pw in enumerate(pw_us):
        stepper.reset()
        for _ in range(n_hold):
            stepper.step(pw, 0.0)
        angle_deg[i] = stepper.state.theta_deg
    order = np.argsort(angle_deg)
    return angle_deg[order], pw_us[order]


class PIDPolicy(Policy):
    """PW_q = FF(ref) + Kp e + Ki int(e) + Kd e' with e = theta - ref (deg; positive: extend more).
    A negative command goes to the hamstrings when the env stimulates them. The integrator stops
    growing while the command is saturated (anti-windup). Gains in us/deg, us/(deg s), us s/deg."""

    name = "PID"

    def __init__(self, kp: float = 8.0, ki: float = 15.0, kd: float = 0.8, use_feedforward: bool = True):
        self.kp, self.ki, self.kd = kp, ki, kd
        self.use_feedforward = use_feedforward
        self._maps: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    def reset(self, env) -> None:
        self.pw_max_us = env.pw_max_us
        self.dt_s = env.control_dt
        self.n_act = env.action_space.shape[0]
        key = (env.leg.name, env.leg.quadriceps.fcm_n, self.dt_s)
        if self.use_feedforward and key not in self._maps:
            self._maps[key] = static_map(env.leg, self.dt_s)
        self._map = self._maps.get(key)
        self._integral = 0.0
        self._prev_ref = None

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        theta, dtheta, ref = measured(obs)
        dref = 0.0 if self._prev_ref is None else (ref - self._prev_ref) / self.dt_s
        self._prev_ref = ref
        err = theta - ref
        ff = float(np.interp(ref, *self._map)) if self._map is not None else 0.0
        u = ff + self.kp * err + self.ki * self._integral + self.kd * (dtheta - dref)
        lo = -self.pw_max_us if self.n_act == 2 else 0.0
        if lo < u < self.pw_max_us or (u >= self.pw_max_us and err < 0) or (u <= lo and err > 0):
            self._integral += err * self.dt_s
        u = min(max(u, lo), self.pw_max_us)
        if not math.isfinite(u):
            self._integral, u = 0.0, 0.0  # a non-finite measurement must not become (or stay in) a command
        return pw_to_action((max(u, 0.0), max(-u, 0.0))[: self.n_act], self.pw_max_us)
