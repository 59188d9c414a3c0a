"""What a session's trials already differ by (fes_gym.realdata.spread): the opening rest's level and slope, the
refitted delay and capacity, and the smallest change told apart from their spread."""

import math
from types import SimpleNamespace

import numpy as np

from fes_gym.realdata.spread import SPREAD_FACTOR, opening_rest_line, spread_md, trial_spread


def recording(rest_s: float, slope_deg_per_min: float = 0.0, level_deg: float = 90.0, wobble_deg: float = 0.0):
    """A 20 s recording: a rest of ``rest_s`` (a straight line, plus a wobble), then 300 us on the quadriceps."""
    t = np.round(np.arange(0.0, 20.0, 0.01), 6)
    angle = level_deg + slope_deg_per_min * t / 60.0 + wobble_deg * np.sin(2.0 * np.pi * t)
    pw_q = np.where(t >= rest_s, 300.0, 0.0)
    angle = np.where(t >= rest_s, 60.0, angle)
    return SimpleNamespace(t_s=t, pw_q_us=pw_q, pw_h_us=0.0 * t, knee_angle_deg=angle,
                           angle_measured=lambda: np.ones(t.size, bool))


def walked(name: str, delay_ms: float | None, capacity: float):
    return SimpleNamespace(trial=name, teaches_capacity=delay_ms is not None, in_sample_capacity=capacity,
                           delays_s={"forecast": {"in_sample": None if delay_ms is None else delay_ms / 1e3}})


def test_the_opening_rest_gives_its_level_and_slope_and_nothing_where_it_moves_or_is_short():
    level, slope = opening_rest_line(recording(8.0, slope_deg_per_min=1.5, level_deg=89.0))
    assert abs(slope - 1.5) < 1e-6 and abs(level - (89.0 + 1.5 * 4.0 / 60.0)) < 1e-3
    assert opening_rest_line(recording(1.0)) is None  # shorter than rest_offset.MIN_REST_S
    assert opening_rest_line(recording(8.0, wobble_deg=3.0)) is None  # not still


def test_the_smallest_change_told_apart_is_twice_the_trials_spread():
    slopes, delays, capacities = [0.5, -1.0, 2.0, 0.0], [40.0, 120.0, 80.0, None], [0.5, 1.0, 0.25, 9.0]
    trials = [walked(f"t{k}", d, c) for k, (d, c) in enumerate(zip(delays, capacities))]
    recs = [recording(6.0, slope_deg_per_min=s) for s in slopes]
    q = trial_spread(trials, recs)["quantities"]
    drift = q["opening_rest_slope_deg_per_min"]
    assert drift["effect"] == "sensor_drift" and drift["trials"] == 4
    assert abs(drift["sd"] - np.std(slopes, ddof=1)) < 1e-3
    assert abs(drift["smallest_told_apart"] - SPREAD_FACTOR * np.std(slopes, ddof=1)) < 1e-3
    delay = q["quadriceps_delay_ms"]  # the trial that teaches nothing is left out
    assert delay["trials"] == 3 and abs(delay["smallest_told_apart"] - SPREAD_FACTOR * 40.0) < 1e-3
    capacity = q["quadriceps_capacity_factor"]  # a factor: its spread in ln
    want = math.exp(SPREAD_FACTOR * np.std(np.log([0.5, 1.0, 0.25]), ddof=1))
    assert abs(capacity["smallest_told_apart"] - want) < 1e-3
    # the levels (medians, at the rest's middle, 3 s) differ only by the slopes
    assert abs(q["opening_rest_level_deg"]["sd"] - np.std(slopes, ddof=1) * 3.0 / 60.0) < 2e-3


def test_too_few_trials_give_no_spread():
    q = trial_spread([walked("a", 50.0, 1.0), walked("b", 60.0, 1.0)], [recording(6.0), recording(0.5)])["quantities"]
    assert q["quadriceps_delay_ms"]["sd"] is None and q["quadriceps_delay_ms"]["smallest_told_apart"] is None
    assert q["opening_rest_slope_deg_per_min"]["trials"] == 1  # the second has no rest to read
    text = "\n".join(spread_md(trial_spread([walked("a", 50.0, 1.0)], [recording(6.0)])))
    assert "| quadriceps_delay_ms | electromechanical_delay | 1 | - | - |" in text
