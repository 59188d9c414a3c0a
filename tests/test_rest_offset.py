"""The sensor's zero read off the opening rest, before the fit (fes_gym/diagnose/effects/rest_offset.py)."""

from __future__ import annotations

import numpy as np
import pytest

from fes_gym import load_subject
from fes_gym.diagnose import core
from fes_gym.diagnose.effects.rest_offset import MIN_OFFSET_DEG, RestOffset
from fes_gym.diagnose.generator import FS_HZ, draw_effect, make_case

REST_DEG = 88.0


def _recording(offset_deg: float, rest_s: float = 5.0, wobble_deg: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(20.0 * FS_HZ) + 1) / FS_HZ
    pw = np.where(t >= rest_s, 300.0, 0.0)
    angle = REST_DEG + offset_deg + rng.normal(0.0, 0.1, t.size) + wobble_deg * np.sin(2 * np.pi * t)
    angle[t >= rest_s] -= 20.0  # what stimulation does is not read
    return t, angle, pw


@pytest.mark.parametrize("offset_deg", [3.0, -2.0])
def test_an_opening_rest_off_the_legs_rest_pins_the_offset(offset_deg):
    t, angle, pw = _recording(offset_deg)
    cleaned, found = RestOffset().clean(t, angle, pw, np.zeros_like(pw), REST_DEG)
    assert found["offset_deg"] == pytest.approx(offset_deg, abs=0.05)
    lo, hi = RestOffset().intervals(found)["offset_deg"]
    assert lo < offset_deg < hi and hi - lo < 0.2
    assert cleaned == pytest.approx(angle - found["offset_deg"])


def test_a_rest_within_the_legs_own_variation_is_neither_named_nor_taken_off():
    t, angle, pw = _recording(0.5 * MIN_OFFSET_DEG)
    cleaned, found = RestOffset().clean(t, angle, pw, np.zeros_like(pw), REST_DEG)
    assert found["offset_deg"] == pytest.approx(0.5 * MIN_OFFSET_DEG, abs=0.05)
    assert not RestOffset().reported(found) and RestOffset().reported(dict(found, offset_deg=3.0))
    assert cleaned is angle


@pytest.mark.parametrize("offset_deg, rest_s, wobble_deg", [
    (3.0, 1.0, 0.0),  # too short to read
    (3.0, 5.0, 3.0),  # the leg still moves there
])
def test_nothing_is_read_where_the_rest_cannot_tell(offset_deg, rest_s, wobble_deg):
    t, angle, pw = _recording(offset_deg, rest_s, wobble_deg)
    cleaned, found = RestOffset().clean(t, angle, pw, np.zeros_like(pw), REST_DEG)
    assert found is None and cleaned is angle


def test_the_diagnosis_names_the_rests_offset_and_still_the_physics():
    """A capacity shift with a sensor offset, the recording opening with 4 s at rest: the offset is read there
    (the fitted offset is not tried again) and the capacity is named at its size."""
    leg = load_subject("S6L")
    rng = np.random.default_rng(5)
    t = np.arange(int(30.0 * FS_HZ) + 1) / FS_HZ
    pw = np.where(((t >= 4.0) & (t < 9.0)) | ((t >= 15.0) & (t < 20.0)), 320.0, 0.0)
    offset = dict(draw_effect(rng, "sensor_offset", "constant"), offset_deg=3.0)
    capacity = {"effect": "force_capacity_shift", "form": "fcm_and_kcm", "fcm_factor": 0.7}
    case = make_case(rng, leg, [capacity, offset], 30.0, noise_deg=0.2, pw_q_us=pw)
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    named = {e.effect: e for e in d.effects}
    assert d.effect == "force_capacity_shift"
    assert named["force_capacity_shift"].parameters["fcm_factor"] == pytest.approx(0.7, abs=0.05)
    assert named["sensor_offset"].parameters["offset_deg"] == pytest.approx(3.0, abs=0.2)
    assert "rest_s" in named["sensor_offset"].parameters  # read at rest, not fitted
    assert "sensor_offset" not in d.selection.singles


def test_a_drift_that_the_opening_rest_contradicts_is_not_credible():
    """A sensor's zero drifts whether the leg moves or not: a fitted drift must hold in the rest before the first
    pulse. One that the rest shows is kept; one that only stands in for the model's error while the muscles pull
    (it moves the zero where the leg was still) is not."""
    from types import SimpleNamespace

    from fes_gym.diagnose.effects import CANDIDATES

    drift = CANDIDATES["sensor_drift"]
    t = np.arange(0.0, 30.0, 0.01)
    pw = np.where(t >= 8.0, 300.0, 0.0)
    prob = SimpleNamespace(t=t, pw_q_us=pw, pw_h_us=0 * pw, measured=0.01 * np.sin(7.0 * t))
    ramp = 2.0 * t / 60.0
    still = SimpleNamespace(theta_deg=np.zeros_like(t))
    assert "drift_deg_per_min" in drift.unsupported(SimpleNamespace(theta_deg=-20.0 * t / 60.0), still, prob)
    shown = SimpleNamespace(t=t, pw_q_us=pw, pw_h_us=0 * pw, measured=prob.measured + ramp)
    assert drift.unsupported(SimpleNamespace(theta_deg=ramp), still, shown) == {}
    short = SimpleNamespace(t=t, pw_q_us=np.where(t >= 1.0, 300.0, 0.0), pw_h_us=0 * pw, measured=prob.measured)
    assert drift.unsupported(SimpleNamespace(theta_deg=-20.0 * t / 60.0), still, short) == {}  # no rest to judge
