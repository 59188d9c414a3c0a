"""A movement with no stimulation (a voluntary movement or a spasm) is flagged and left out of the fit, never fitted
as physics (SPEC §6 ``unstimulated_movement``); a free swing after a burst is no such movement."""

from __future__ import annotations

import numpy as np
import pytest

from fes_gym import load_subject
from fes_gym.diagnose import core
from fes_gym.diagnose.effects.base import FLAGGED
from fes_gym.diagnose.effects.unstimulated import UnstimulatedMovement
from fes_gym.diagnose.generator import FS_HZ, draw_effect, make_case
from fes_gym.subjects import SUBJECTS


def _long_rests(duration_s: float = 30.0, burst_s: float = 2.5, rest_s: float = 8.0, pw_us: float = 300.0):
    """Quadriceps bursts with rests long enough for the leg to relax, swing out and be still again."""
    t = np.arange(int(round(duration_s * FS_HZ)) + 1) / FS_HZ
    return np.where((t >= 1.0) & ((t - 1.0) % (burst_s + rest_s) < burst_s), pw_us, 0.0)


def _case(seed: int, bump: bool):
    rng = np.random.default_rng(seed)
    leg = load_subject("S6L")
    effects = [draw_effect(rng, "force_capacity_shift", "fcm_and_kcm")]
    if bump:
        effects.append(dict(draw_effect(rng, "unstimulated_movement", "extension"), size_deg=10.0, duration_s=1.5))
    return leg, make_case(rng, leg, effects, 30.0, noise_deg=0.3, pw_q_us=_long_rests())


def test_a_movement_in_a_rest_is_flagged_left_out_and_the_physics_still_named():
    leg, case = _case(5, bump=True)
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    dj = d.to_json()
    assert dj["effect"] == "force_capacity_shift"  # never the movement
    assert dj["effects"][0]["parameters"]["fcm_factor"] == pytest.approx(case.truth["effects"][0]["fcm_factor"],
                                                                          rel=0.02)
    (entry,) = [e for e in dj["effects"] if e["effect"] == "unstimulated_movement"]
    assert entry["kind"] == FLAGGED and "muscle" not in entry
    truth, p = case.truth["effects"][1], entry["parameters"]
    assert p["count"] == 1 and p["largest_deg"] == pytest.approx(10.0, rel=0.2)
    assert truth["at_s"] <= p["first_at_s"] <= truth["at_s"] + 0.5 * truth["length_s"]
    ((start_s, end_s),) = entry["windows"]
    assert start_s <= p["first_at_s"] and end_s >= truth["at_s"] + 0.8 * truth["length_s"]
    assert "voluntary movement or a spasm" in d.explanation and not d.unexplained


def test_the_same_recording_without_the_movement_is_not_flagged():
    _, case = _case(5, bump=False)
    cleaned, found = UnstimulatedMovement().clean(case.t_s, case.measured_deg, case.pw_q_us, case.pw_h_us)
    assert found is None and cleaned is case.measured_deg


@pytest.mark.parametrize("leg_name", SUBJECTS)
def test_free_swings_after_bursts_are_not_flagged(leg_name):
    """The generator's protocols release the leg after every burst: each swing back, however lightly damped (a
    joint with a third of its viscosity), is the passive leg's."""
    leg = load_subject(leg_name)
    rng = np.random.default_rng(7)
    case = make_case(rng, leg, [dict(draw_effect(rng, "joint_damping", "viscous"), viscosity_factor=0.3)], 60.0)
    cleaned, found = UnstimulatedMovement().clean(case.t_s, case.measured_deg, case.pw_q_us, case.pw_h_us)
    assert found is None and cleaned is case.measured_deg


def test_a_swing_about_a_centre_held_off_rest_is_no_movement():
    """After a long stimulation a real leg swung out about a centre its fading tone held 3 deg off its rest (the
    shared session's last pid-es trial): each half-cycle ends a little farther from the rest than it started, but
    every swing is narrower than the one before. A kick from that swing, widening it, is flagged."""
    t = np.arange(int(12.0 * FS_HZ) + 1) / FS_HZ
    pw = np.where(t < 2.0, 400.0, 0.0)
    swing = np.where(t >= 2.0, 14.0 * np.exp(-0.15 * (t - 2.0)) * np.cos(2 * np.pi * 0.9 * (t - 2.0)), 0.0)
    angle = 90.0 - 3.0 * np.exp(-(t - 2.0).clip(0) / 30.0) * (t >= 2.0) + swing
    on = t < 2.0  # the stimulated leg extends smoothly to 60 deg and is released there
    angle[on] = 90.0 - 15.0 * (1.0 - np.cos(np.pi * np.minimum(t[on], 1.0))) + np.random.default_rng(0).normal(
        0.0, 0.05, on.sum())
    rest = np.r_[np.full(200, 90.0), angle]  # a still rest before it: the rest the detector reads
    t_all, pw_all = np.arange(rest.size) / FS_HZ, np.r_[np.zeros(200), pw]
    assert UnstimulatedMovement().clean(t_all, rest, pw_all, np.zeros_like(pw_all))[1] is None
    kicked = rest + np.where((t_all > 9.0) & (t_all < 10.5), 12.0 * np.sin(np.pi * (t_all - 9.0) / 1.5), 0.0)
    assert UnstimulatedMovement().clean(t_all, kicked, pw_all, np.zeros_like(pw_all))[1] is not None
