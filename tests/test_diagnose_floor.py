"""The diagnosis judges ``unexplained`` against the sensor's floor as measured, colour included (SPEC §6)."""

from __future__ import annotations

import numpy as np
import pytest

from fes_gym import load_subject
from fes_gym.diagnose import core
from fes_gym.diagnose.generator import FS_HZ, draw_effect, make_case

DURATION_S = 40.0


def _protocol_with_rests() -> np.ndarray:
    """Three 4 s ramps to 350 us, each followed by an 8 s rest (the leg swings out in ~4 s): still rests to
    measure the sensor on."""
    t = np.arange(int(DURATION_S * FS_HZ) + 1) / FS_HZ
    pw = np.zeros_like(t)
    for start_s in (4.0, 16.0, 28.0):
        on = (t >= start_s) & (t < start_s + 4.0)
        pw[on] = 350.0 * np.minimum(1.0, (t[on] - start_s) / 1.0)
    return pw


def _diagnose(case, leg):
    return core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)


def test_a_correct_model_under_coloured_noise_is_explained_at_the_measured_floor():
    """White 0.2 deg plus 0.4 deg of slow (1 s) noise: the floor the rests show is the noise's whole RMS, and the
    correct model ends within 1.5x of it, judged explained (the band estimate alone sees ~0.2 deg). That a floor
    so raised still leaves structure beyond it unexplained, test_diagnose_discover's torques outside the
    vocabulary show."""
    leg = load_subject("S6L")
    case = make_case(np.random.default_rng(1), leg, [], DURATION_S, noise_deg=0.2,
                     pw_q_us=_protocol_with_rests(), coloured_deg=0.4)
    d = _diagnose(case, leg)
    f = d.fit
    assert f["rest_noise"] is not None and f["rest_noise"]["rest_s"] >= 5.0
    assert f["noise_floor_deg"] == pytest.approx(case.truth["noise_rms_deg"], rel=0.3)
    assert f["noise_floor_band_deg"] < 0.7 * case.truth["noise_rms_deg"]  # what the floor was before
    assert f["heldout_corrected_nrmsd_pct"] <= 1.5 * f["heldout_noise_floor_nrmsd_pct"]
    assert not d.unexplained
    assert d.effect == "none"


def test_white_noise_keeps_its_floor_and_a_real_effect_still_shows():
    """Under white noise the rests agree with the band; a capacity shift is still named and explained."""
    leg = load_subject("S6L")
    rng = np.random.default_rng(3)
    case = make_case(rng, leg, [draw_effect(rng, "force_capacity_shift", "fcm_and_kcm")], DURATION_S,
                     noise_deg=0.3, pw_q_us=_protocol_with_rests())
    d = _diagnose(case, leg)
    f = d.fit
    assert f["rest_noise"]["rms_deg"] == pytest.approx(f["noise_floor_band_deg"], rel=0.25)
    assert f["noise_floor_deg"] == pytest.approx(case.truth["noise_rms_deg"], rel=0.25)
    assert d.effect == "force_capacity_shift"
    assert not d.unexplained
