"""Reference trajectories of KneeFES-v0's tasks, sampled once per episode on the control grid.

Everything is in degrees and seconds (SPEC 1). The env precomputes the whole reference (plus a
preview margin) at reset so that ``step()`` only indexes arrays.
"""

from __future__ import annotations

import numpy as np

from fes_gym.criteria import REPETITIVE_CYCLE_S, REPETITIVE_CYCLES, quintic, quintic_reference, repetitive_reference
from fes_gym.model import LegParams
from fes_gym.simulator import Stepper

TASKS = ("track", "repetitive", "reach", "random")
TRACK_DURATION_S = 5.0  # SPEC 4: 90 -> 30 deg in 5 s
REACH_TARGET_DEG = 30.0  # strategy 3 (Eq. 14): same end state as the tracking task, zero velocity
REPETITIVE_DURATION_S = REPETITIVE_CYCLE_S * REPETITIVE_CYCLES  # 24 s
RANDOM_DURATION_S = 10.0
RANDOM_MARGIN_DEG = 5.0  # keep random references this far inside the reachable range
REACH_PROBE_S = 3.0  # full-PW quadriceps hold used to find how far a leg can extend


def task_duration_s(task: str) -> float:
    return {"track": TRACK_DURATION_S, "reach": TRACK_DURATION_S, "repetitive": REPETITIVE_DURATION_S,
            "random": RANDOM_DURATION_S}[task]


def most_extended_deg(leg: LegParams, control_dt_s: float) -> float:
    """Smallest knee angle (deg) the leg's quadriceps reaches at PW_max, no fatigue: the reachable limit."""
    stepper = Stepper(leg, control_dt_s=control_dt_s)
    lowest = stepper.state.theta_deg
    for _ in range(round(REACH_PROBE_S / control_dt_s)):
        lowest = min(lowest, stepper.step(leg.pw_max_us, 0.0).theta_deg)
    return lowest


def random_reference(t_s: np.ndarray, lowest_deg: float, rest_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Smooth random reference: from rest, quintic moves (1.5-3 s) between random angles in
    [lowest_deg, rest_deg], each followed by a hold (0.5-2 s)."""
    ref = np.full_like(t_s, rest_deg)
    t0, start = 0.5, rest_deg
    while t0 < t_s[-1]:
        move_s = rng.uniform(1.5, 3.0)
        end = rng.uniform(lowest_deg, rest_deg)
        seg = (t_s >= t0)
        ref[seg] = quintic(t_s[seg], t0, t0 + move_s, start, end)
        t0 += move_s + rng.uniform(0.5, 2.0)
        start = end
    return ref


def reference_deg(task: str, t_s: np.ndarray, leg: LegParams, rest_deg: float, amplitude_deg: float,
                  lowest_deg: float, rng: np.random.Generator) -> np.ndarray:
    """The task's reference at times ``t_s`` (beyond the task's end it holds its final value)."""
    if task == "track":
        return quintic_reference(t_s, start_deg=rest_deg, end_deg=30.0, t_end_s=TRACK_DURATION_S)
    if task == "reach":
        return np.full_like(t_s, REACH_TARGET_DEG)
    if task == "repetitive":
        return repetitive_reference(t_s, amplitude_deg, rest_deg=rest_deg)
    return random_reference(t_s, lowest_deg, rest_deg, rng)
