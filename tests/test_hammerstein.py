"""The Hammerstein comparison model: it recovers itself from its own noisy output and fits the physiological model's."""

import numpy as np
import pytest
from test_identify import ramps, recorded, true_leg

from fes_gym.hammerstein import identify, simulate_hammerstein
from fes_gym.io import Protocol

TRUE = {"w2_per_s2": 36.0, "b_per_s": 1.5, "sensor_offset_deg": -2.0,
        "quadriceps.gain_per_s2": 28.0, "quadriceps.c2": 9.0, "quadriceps.c3": 0.6, "quadriceps.tau_s": 0.25,
        "quadriceps.delay_s": 0.05, "hamstrings.gain_per_s2": 12.0, "hamstrings.c2": 12.0, "hamstrings.c3": 0.5,
        "hamstrings.tau_s": 0.15, "hamstrings.delay_s": 0.03}


def own_output(rng, muscle, current_ma=30.0):
    t, pw = ramps((150, 300, 450, 600))
    zero = np.zeros_like(t)
    pw_q, pw_h = (pw, zero) if muscle == "quadriceps" else (zero, pw)
    theta = simulate_hammerstein(TRUE, t, pw_q, pw_h, pw_scale_us=600.0, currents_ma={muscle: current_ma},
                                 reference_current_ma={muscle: 30.0})
    return Protocol(t, pw_q, pw_h, theta + rng.normal(0.0, 0.1, t.size),
                    metadata={f"current_{muscle}_ma": f"{current_ma:g}"}, path=f"{muscle}.csv")


@pytest.mark.slow
def test_recovers_its_own_parameters():
    rng = np.random.default_rng(11)
    recs = [own_output(rng, "quadriceps"), own_output(rng, "hamstrings")]
    fit = identify(recs)
    for name, value in TRUE.items():
        assert fit.params[name] == pytest.approx(value, rel=0.05, abs=0.003), name
    for name, rec in zip(fit.per_recording_nrmsd_pct, recs):
        assert fit.per_recording_nrmsd_pct[name] < 1.1 * 100 * 0.1 / np.ptp(rec.knee_angle_deg)
    # a later trial at another current: the sigmoid moves with the charge per pulse
    later = own_output(rng, "quadriceps", current_ma=26.0)
    assert np.sqrt(np.mean((fit.predict(later) - later.knee_angle_deg) ** 2)) < 0.12
    assert fit.to_json()["fit"]["nrmsd_pct"] == fit.nrmsd_pct


@pytest.mark.slow
def test_fits_the_physiological_models_recruitment_curves():
    rng = np.random.default_rng(5)
    recs = [recorded(true_leg(), "quadriceps", rng), recorded(true_leg(), "hamstrings", rng)]
    fit = identify(recs)
    assert fit.nrmsd_pct < 5.0
    assert all(np.max(np.abs(m - fit.predict(r))) < 1e-9 for m, r in zip(fit.model_deg, recs))


def test_an_unstimulated_muscle_keeps_its_start_values():
    rng = np.random.default_rng(2)
    fit = identify([own_output(rng, "quadriceps")])
    assert fit.params["hamstrings.gain_per_s2"] == 40.0 and fit.params["hamstrings.c3"] == 0.5
