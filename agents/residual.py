"""Residual learning on the oracle's feedforward: the agent corrects the synthesised open-loop pattern.

    PW(t_k) = clip(PW_ff(t_k) + b * range_deg / s, 0, PW_max)

``PW_ff`` is the pattern the synthesis (the oracle) plans for the leg's nominal model without fatigue
(the reduced system for ``repetitive``, strategy 1 for ``track``), and ``b`` in [-1, 1] is the agent's
action. At b = 0 the agent *is* the open-loop oracle, so it starts from a good controller and only has
to learn the feedback that the oracle lacks (fatigue, model error): residual policy learning (Silver et
al. 2018, arXiv:1812.06298; Johannink et al. 2019, ICRA). The correction is in degrees: ``s`` (deg/us)
is the nominal model's mean angle change per us added to the feedforward, so b = 1 is about
``range_deg`` of static correction on every leg (one us moves S9L's knee four times as far as S9R's: in
us, no single feedback gain suits all five legs; in degrees, one PI gain does). ``range_deg`` is
RESIDUAL_RANGE_DEG unless the model was trained with another (train.py's ``--residual-range-deg``, in its
JSON). The agent also sees the feedforward PW now and one step ahead, the tracking error and its running
integral (what a PI controller would use to notice a slow loss of force), scaled so that the 0.1-1 deg
errors it has to correct are O(1) inputs (the env's own error channel is scaled by 30 deg, for the large errors of a
policy learning from scratch).

``ResidualMap`` holds the per-episode state; ``ResidualOnFeedforward`` (a gymnasium wrapper, rl-zoo3's
``env_wrapper``) trains through it, and ``agents.sb3.SB3Policy`` runs a trained model through the same
map on the plain env.
"""

from __future__ import annotations

import hashlib
import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.oracle import OracleReplay
from agents.wrappers import ErrorIntegral
from fes_gym.envs.knee_fes import OBS_BOUND, RECORDED

RESIDUAL_RANGE_DEG = 10.0  # b = +-1: about +-10 deg of static correction (fatigue needs a few deg)
SENSITIVITY_PROBE_US = 5.0  # s = mean angle change (deg) when this is added to the feedforward, / 5 us
RESIDUAL_RANGE_US = (10.0, 200.0)  # bounds of RESIDUAL_RANGE_DEG / s (a muscle the pattern barely uses)
N_EXTRA_OBS = 2 + ErrorIntegral.n_extra  # feedforward PW now and one step ahead (/ PW_max), fine error, integral
# The feedforward of a randomised leg is planned on a grid of Fcm (3 % steps of its ratio to the
# identified Fcm), so a training run synthesises a bounded number of patterns; the identified Fcm is a grid
# point, so at the nominal Fcm the feedforward is exactly the oracle's pattern.
FCM_GRID_STEP = math.log(1.03)
STRATEGY_OF_TASK = {"repetitive": "reduced", "track": "strategy1"}
# (leg, source, planned Fcm, task) -> (feedforward, range per muscle), shared by every map in the process:
# the plan is deterministic, and evaluate.py runs several residual models on the same legs (on disk:
# agents.plans, shared by processes and runs)
_PLANS: dict[tuple, tuple[OracleReplay, np.ndarray]] = {}


def fcm_grid_index(leg, fcm_n: float) -> int:
    """Index k of the grid Fcm nearest to ``fcm_n``: the grid is Fcm_first * exp(k * FCM_GRID_STEP)."""
    return round(math.log(fcm_n / leg.fcm_first_n) / FCM_GRID_STEP)


def grid_fcm_n(leg, k: int) -> float:
    """The grid Fcm of index k (one expression, so that a cached plan's leg is bit for bit the one asked for)."""
    return leg.fcm_first_n * math.exp(k * FCM_GRID_STEP)


def planned_fcm_n(leg) -> float:
    """The grid Fcm nearest to the leg's quadriceps Fcm (the identified Fcm is on the grid)."""
    return grid_fcm_n(leg, fcm_grid_index(leg, leg.quadriceps.fcm_n))


def residual_range_us(leg, pattern: OracleReplay) -> np.ndarray:
    """PW (us) per muscle that b = 1 adds: RESIDUAL_RANGE_DEG over the nominal model's sensitivity s (deg/us)
    of the mean knee angle to SENSITIVITY_PROBE_US more on that muscle, along the feedforward."""
    from fes_gym.simulator import simulate

    t, pw_q, pw_h = pattern.t_s, pattern.pw_q_us, pattern.pw_h_us
    base = simulate(leg, t, pw_q, pw_h).theta_deg
    out = []
    for muscle in range(2):
        probe = [pw_q, pw_h]
        probe[muscle] = np.minimum(probe[muscle] + SENSITIVITY_PROBE_US, leg.pw_max_us)
        s_deg_per_us = np.abs(simulate(leg, t, *probe).theta_deg - base).mean() / SENSITIVITY_PROBE_US
        out.append(RESIDUAL_RANGE_DEG / max(s_deg_per_us, 1e-9))
    return np.clip(out, *RESIDUAL_RANGE_US)


def plan(planned_leg, task: str) -> tuple[OracleReplay, np.ndarray]:
    """The feedforward of ``task`` for the planned leg and its range per muscle: from the disk cache
    (``agents.plans``), else synthesised now (seconds) and stored there."""
    from agents import plans

    cached = plans.load(planned_leg, task)
    if cached is not None:
        t_s, pw_q_us, pw_h_us, range_us = cached
        source = f"synthesised ({STRATEGY_OF_TASK[task]}), from the plan cache"
        return OracleReplay(t_s, pw_q_us, pw_h_us, source=source, subject=planned_leg.name), range_us
    pattern = OracleReplay.synthesised(planned_leg, STRATEGY_OF_TASK[task])
    range_us = residual_range_us(planned_leg, pattern)
    plans.store(planned_leg, task, pattern.t_s, pattern.pw_q_us, pattern.pw_h_us, range_us)
    return pattern, range_us


def plan_recorded(planned_leg, reference_deg, duration_s: float) -> tuple[OracleReplay, np.ndarray]:
    """The feedforward of a ``recorded`` task (``reference_deg(t_s)``: its reference, ``duration_s`` long) for the
    planned leg, and its range per muscle: the reduced system's synthesis (quadriceps only, Eq. 18, blocks of
    REDUCED_SAMPLE_S) on that reference over the whole episode, from the disk cache (``agents.plans``, under the
    reference's digest) or planned now (seconds to a minute: the solve grows with the episode's length)."""
    from agents import plans
    from fes_gym.synthesis import QUADRICEPS, SynthesisFailed
    from fes_gym.synthesis.problem import SAMPLE_DT_S
    from fes_gym.synthesis.runtime import single_threaded
    from fes_gym.synthesis.strategies import REDUCED_SAMPLE_S, synthesize_tracking

    n_samples = math.ceil(duration_s / REDUCED_SAMPLE_S - 1e-9)
    t_s = np.arange(round(n_samples * REDUCED_SAMPLE_S / SAMPLE_DT_S) + 1) * SAMPLE_DT_S
    ref = np.asarray(reference_deg(t_s), dtype=np.float64)
    task = f"{RECORDED} reduced {REDUCED_SAMPLE_S:g} s {hashlib.sha256(ref.tobytes()).hexdigest()}"
    cached = plans.load(planned_leg, task)
    if cached is not None:
        t, pw_q_us, pw_h_us, range_us = cached
        return OracleReplay(t, pw_q_us, pw_h_us, source="synthesised (recorded reference), from the plan cache",
                            subject=planned_leg.name), range_us
    with single_threaded():  # as OracleReplay.synthesised: threads only contend
        result = synthesize_tracking(planned_leg, ref, n_samples=n_samples, sample_s=REDUCED_SAMPLE_S,
                                     muscles=(QUADRICEPS,), strategy="reduced")
    if not result.success:
        raise SynthesisFailed(f"feedforward of the recorded reference for {planned_leg.name} failed: {result.message}")
    pattern = OracleReplay(*result.protocol(), source="synthesised now (recorded reference)", subject=planned_leg.name)
    range_us = residual_range_us(planned_leg, pattern)
    plans.store(planned_leg, task, pattern.t_s, pattern.pw_q_us, pattern.pw_h_us, range_us)
    return pattern, range_us


def _is_number(value, lo: float, lo_open: bool) -> bool:
    """A finite real number (not a bool) above ``lo`` (or at it, unless ``lo_open``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return False
    return value > lo if lo_open else value >= lo


def check_range_deg(range_deg, name: str = "residual range") -> float:
    """The residual range in degrees, or ValueError naming ``name`` and the value."""
    if not _is_number(range_deg, 0.0, lo_open=True):
        raise ValueError(f"{name} must be a finite number of degrees > 0, got {range_deg!r}")
    return float(range_deg)


def check_change_weight(change_weight, name: str = "residual change weight") -> float:
    """The training reward's change weight, or ValueError naming ``name`` and the value."""
    if not _is_number(change_weight, 0.0, lo_open=False):
        raise ValueError(f"{name} must be a finite number >= 0, got {change_weight!r}")
    return float(change_weight)


def bounded_action(b) -> np.ndarray:
    """The agent's action as the map applies it: flat, NaN as 0 (the feedforward), within [-1, 1]."""
    return np.clip(np.nan_to_num(np.asarray(b, dtype=np.float64).reshape(-1), nan=0.0), -1.0, 1.0)


class ResidualMap:
    """Observation and action maps of a residual agent for one env; ``reset(env)`` at each episode start."""

    def __init__(self, range_deg: float = RESIDUAL_RANGE_DEG):
        self.range_deg = check_range_deg(range_deg)
        self.feedforward: OracleReplay | None = None
        self.range_us: np.ndarray | None = None
        self.feedback = ErrorIntegral()

    def reset(self, env) -> None:
        """``env`` is the unwrapped KneeFESEnv (after its reset: the episode's leg is drawn)."""
        if env.task not in STRATEGY_OF_TASK and env.task != RECORDED:
            raise ValueError(f"residual agent: no feedforward for task {env.task!r} "
                             f"(allowed: {', '.join([*STRATEGY_OF_TASK, RECORDED])})")
        leg = env.leg
        fcm_n = planned_fcm_n(leg)
        if env.task == RECORDED:  # a recorded task's plan is its leg's (every parameter) and its reference's
            key = (repr(leg), fcm_n, env.reference_grid_deg.tobytes())
        else:
            key = (leg.name, str(leg.source), fcm_n, env.task)
        if key not in _PLANS and env.task == RECORDED:
            _PLANS[key] = plan_recorded(leg.with_fcm(fcm_n), env.reference_deg, env.n_steps * env.control_dt)
        elif key not in _PLANS:
            _PLANS[key] = plan(leg.with_fcm(fcm_n), env.task)
        # the plan's range is RESIDUAL_RANGE_DEG's (its bounds RESIDUAL_RANGE_US too): scaled, not planned again
        self.feedforward, planned_range_us = _PLANS[key]
        self.range_us = planned_range_us * (self.range_deg / RESIDUAL_RANGE_DEG)
        self.pw_max_us = env.pw_max_us
        self.dt_s = env.control_dt
        self.n_act = env.action_space.shape[0]
        self.feedback.reset(env)

    def _ff_us(self, t_s: float) -> np.ndarray:
        return np.array(self.feedforward.pw_at(t_s)[: self.n_act])

    def observation(self, obs: np.ndarray, t_s: float) -> np.ndarray:
        """The env's observation at time ``t_s`` with the feedforward now and one step ahead, the error
        and its integral appended (call once per step: it integrates the error)."""
        ff = [self._ff_us(t_s)[0] / self.pw_max_us, self._ff_us(t_s + self.dt_s)[0] / self.pw_max_us]
        extra = np.concatenate([ff, self.feedback.extra(obs)])
        return np.clip(np.concatenate([obs, extra]), -OBS_BOUND, OBS_BOUND).astype(np.float32)

    def action(self, b, t_s: float) -> np.ndarray:
        """The env action for agent action ``b`` at time ``t_s`` (PW within [0, PW_max])."""
        b = bounded_action(b)
        pw = np.clip(self._ff_us(t_s) + b * self.range_us[: self.n_act], 0.0, self.pw_max_us)
        return 2.0 * pw / self.pw_max_us - 1.0


class ResidualOnFeedforward(gym.Wrapper):
    """KneeFES-v0 with the agent acting as a correction of the oracle's feedforward (module docstring).

    ``change_weight``: a training-reward term ``-change_weight * sum((b_k - b_(k-1))^2)`` (b_(-1) = 0, the
    oracle), against step-to-step jitter of the correction, which the most sensitive legs turn into fast
    tracking error; it changes what the agent is trained on, not the action map."""

    def __init__(self, env: gym.Env, range_deg: float = RESIDUAL_RANGE_DEG, change_weight: float = 0.0):
        super().__init__(env)
        base = env.observation_space
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (base.shape[0] + N_EXTRA_OBS,), np.float32)
        self.map = ResidualMap(range_deg)
        self.change_weight = check_change_weight(change_weight)
        self._t_s = 0.0
        self._b = np.zeros(0)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.map.reset(self.env.unwrapped)
        self._t_s = info["t_s"]
        self._b = np.zeros(self.map.n_act)
        return self.map.observation(obs, self._t_s), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(self.map.action(action, self._t_s))
        self._t_s = info["t_s"]
        if self.change_weight > 0.0:
            b = bounded_action(action)
            reward = float(reward) - self.change_weight * float(np.sum((b - self._b) ** 2))
            self._b = b
        return self.map.observation(obs, self._t_s), reward, terminated, truncated, info
