"""The effects added to the diagnosis' registry: the measurement layer (SPEC §6: reported, never as the
physics left out), joint damping, the hamstrings' capacity named as the hamstrings', sensor noise that
must give no physics; and the registry as the one place an effect is defined."""

from __future__ import annotations

import numpy as np
import pytest

from fes_gym import load_subject
from fes_gym.diagnose import core
from fes_gym.diagnose.effects import CANDIDATES, EFFECTS, MEASUREMENT
from fes_gym.diagnose.effects.outliers import Outliers
from fes_gym.diagnose.generator import FS_HZ, draw_effect, make_case


def _diagnose(effect, form, seed, leg="S6L", duration_s=30.0, **kw):
    rng = np.random.default_rng(seed)
    legp = load_subject(leg)
    effects = [draw_effect(rng, effect, form)] if effect else []
    case = make_case(rng, legp, effects, duration_s, noise_deg=0.3, **kw)
    return case, core.diagnose(legp, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)


@pytest.mark.parametrize("effect, form", [("sensor_offset", "constant"), ("sensor_drift", "linear"),
                                          ("outliers", "spikes"), ("outliers", "dropouts")])
@pytest.mark.slow
def test_a_sensor_fault_alone_is_named_but_not_as_physics(effect, form):
    case, d = _diagnose(effect, form, 71)
    dj = d.to_json()
    assert dj["effect"] == "none" and dj["effects"][0]["effect"] == "none"
    listed = {e["effect"]: e for e in dj["effects"][1:]}
    assert set(listed) == {effect} and listed[effect]["kind"] == "measurement" and "muscle" not in listed[effect]
    truth = case.truth["effects"][0]
    p = listed[effect]["parameters"]
    if effect == "sensor_offset":
        assert p["offset_deg"] == pytest.approx(truth["offset_deg"], abs=0.15)
    elif effect == "sensor_drift":
        assert p["drift_range_deg"] == pytest.approx(truth["size"], rel=0.1)
    else:
        assert p["count"] == truth["count"]
    assert d.fit["heldout_corrected_nrmsd_pct"] < 1.5 * d.fit["heldout_noise_floor_nrmsd_pct"]
    assert "measurement effect" in d.explanation


def test_outlier_finder_leaves_a_clean_recording_alone():
    leg = load_subject("S9R")
    rng = np.random.default_rng(3)
    case = make_case(rng, leg, [], 90.0, noise_deg=0.5)
    cleaned, found = Outliers().clean(case.t_s, case.measured_deg)
    assert found is None and cleaned is case.measured_deg


def test_joint_damping_is_named_and_sized():
    case, d = _diagnose("joint_damping", "viscous", 75, leg="S7L")
    assert d.effect == "joint_damping" and not d.unexplained
    assert d.parameters["viscosity_factor"] == pytest.approx(case.truth["effects"][0]["viscosity_factor"], rel=0.1)
    assert "muscle" not in d.to_json()["effects"][0]


@pytest.mark.slow
def test_hamstrings_capacity_change_is_reported_as_the_hamstrings():
    case, d = _diagnose("hamstrings_capacity_shift", "fcm_and_kcm", 76, leg="S9L", hamstrings=True)
    first = d.to_json()["effects"][0]
    assert first["effect"] == "force_capacity_shift" and first["muscle"] == "hamstrings"
    assert first["parameters"]["fcm_factor"] == pytest.approx(case.truth["effects"][0]["fcm_factor"], rel=0.05)
    assert "hamstrings are" in d.explanation


@pytest.mark.slow
def test_quadriceps_effects_name_their_muscle():
    _, d = _diagnose("force_capacity_shift", "fcm_and_kcm", 77)
    assert d.to_json()["effects"][0]["muscle"] == "quadriceps"


@pytest.mark.slow
@pytest.mark.parametrize("sensor", [{"quantum_deg": 0.25}, {"coloured_deg": 0.5}])
def test_sensor_noise_gives_no_physics(sensor):
    _, d = _diagnose(None, None, 78, leg="S10R", duration_s=90.0, **sensor)
    assert d.effect == "none"
    assert all(e.kind == MEASUREMENT for e in d.effects[1:])


def test_registry_is_the_vocabulary():
    """Every SPEC §6 name but none comes from one registry entry with its fit, forms and words."""
    assert set(EFFECTS) == {"none", "fatigue", "potentiation", "force_capacity_shift", "recruitment_shift",
                            "electromechanical_delay", "passive_stiffness", "joint_damping", "sensor_offset",
                            "sensor_drift", "outliers"}
    for name, e in CANDIDATES.items():
        assert len(e.names) == len(e.lower) == len(e.upper) == len(e.grid) and e.forms and e.short, name
        assert all(lo < hi for lo, hi in zip(e.lower, e.upper)), name
    assert FS_HZ == 100.0
