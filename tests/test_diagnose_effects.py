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
                            "sensor_drift", "outliers", "low_threshold_fatigue", "unstimulated_movement",
                            "tonic_extension"}
    for name, e in CANDIDATES.items():
        assert len(e.names) == len(e.lower) == len(e.upper) and e.short, name
        assert len(e.grid) == len(e.names) or not e.fitted, name  # found before the fit: no start grid
        assert e.forms or e.benchmark_part is None, name  # never drawn on its own: no forms
        assert all(lo < hi for lo, hi in zip(e.lower, e.upper)), name
    assert FS_HZ == 100.0


def test_a_fit_at_a_limit_of_its_range_or_pinning_nothing_is_never_credible():
    """The real-session fits named a 25 N m passive torque (its range's top), +-150 us recruitment shifts and a
    passive torque whose 95 % interval spanned thousands of N m: none of these is what a leg does."""
    from types import SimpleNamespace

    from fes_gym.diagnose.core import _not_credible
    from fes_gym.diagnose.effects import CANDIDATES

    passive, recruitment = CANDIDATES["passive_stiffness"], CANDIDATES["recruitment_shift"]
    assert passive.at_bound({"torque_at_60deg_nm": 25.0, "width_rad": 0.5, "shape": 1.0}) == ["torque_at_60deg_nm"]
    assert passive.at_bound({"torque_at_60deg_nm": 0.0, "width_rad": 0.5, "shape": -1.0}) == []  # 0 and a form's ends
    assert recruitment.at_bound({"threshold_shift_us": -149.0, "slope_factor": 0.4}) == ["threshold_shift_us",
                                                                                         "slope_factor"]
    assert recruitment.at_bound({"threshold_shift_us": -136.7, "slope_factor": 1.66}) == []
    wide = {"torque_at_60deg_nm": (-6631.0, 6673.0), "width_rad": (-2229.0, 2232.0), "shape": (-273.0, 273.0)}
    assert passive.unidentified(wide) == ["torque_at_60deg_nm", "width_rad", "shape"]
    assert passive.unidentified({**wide, "torque_at_60deg_nm": (10.0, 12.0)}) == []  # one pinned: the effect shows
    fit = SimpleNamespace(params={"passive_stiffness": {"torque_at_60deg_nm": 1.66, "width_rad": 0.89, "shape": 0.0}},
                          intervals={"passive_stiffness": wide})
    assert set(_not_credible("passive_stiffness", fit, None, None)) == {"torque_at_60deg_nm", "width_rad", "shape"}
    fit.intervals = {"passive_stiffness": {k: (v - 0.1, v + 0.1) for k, v in fit.params["passive_stiffness"].items()}}
    assert _not_credible("passive_stiffness", fit, None, None) == {}


def test_near_a_bound_is_judged_on_the_bound_s_own_scale():
    """A recovery time constant allowed 5-5000 s is not at its 5 s bound at 51 s (1 % of the range would say so)."""
    from fes_gym.diagnose.effects import CANDIDATES

    potentiation = CANDIDATES["potentiation"]
    assert potentiation.at_bound({"t_pot_s": 60.0, "mu_max": 1.5, "t_rec_s": 51.6}) == []
    assert potentiation.at_bound({"t_pot_s": 60.0, "mu_max": 1.5, "t_rec_s": 5.04}) == ["t_rec_s"]
    # no recovery seen within the recording (the 5000 s limit) is what the data shows, not a fit at its edge
    assert potentiation.at_bound({"t_pot_s": 900.0, "mu_max": 1.5, "t_rec_s": 5000.0}) == []
    assert potentiation.at_bound({"t_pot_s": 60.0, "mu_max": 4.0, "t_rec_s": 5000.0}) == ["mu_max"]


def test_where_the_model_error_dominates_an_effect_its_intervals_cannot_tell_from_none_is_not_credible():
    """A real trial's fatigue named with a loss rate of 0.023 /s [-0.020, 0.065]: the fit cannot tell it from no
    fatigue. Judged so only where the model's own error sets the residual (on a correct model the chi^2 gain is
    the evidence, and a small passive torque whose width is loose is still shown)."""
    from types import SimpleNamespace

    from fes_gym.diagnose.core import _not_credible
    from fes_gym.diagnose.effects import CANDIDATES

    fatigue = CANDIDATES["fatigue"]
    spanning = {"loss_rate_per_s": (-0.0198, 0.0653), "curvature": (0.0, 0.0), "recovery_per_s": (-0.28, 0.47)}
    assert fatigue.indistinct(spanning) == ["loss_rate_per_s"]
    assert fatigue.indistinct({**spanning, "loss_rate_per_s": (0.01, 0.03)}) == []
    drift = CANDIDATES["sensor_drift"]  # absent only when both its rate and its bend are 0
    assert drift.indistinct({"drift_deg_per_min": (-58.0, 4.5), "bend_deg_per_min2": (-21.6, 52.8)}) == [
        "drift_deg_per_min", "bend_deg_per_min2"]
    assert drift.indistinct({"drift_deg_per_min": (-58.0, -4.5), "bend_deg_per_min2": (-21.6, 52.8)}) == []
    fit = SimpleNamespace(params={"fatigue": {"loss_rate_per_s": 0.0227, "curvature": 0.0, "recovery_per_s": 0.096}},
                          intervals={"fatigue": spanning})
    assert _not_credible("fatigue", fit, None, None, model_error=False) == {}
    assert "holds 0" in _not_credible("fatigue", fit, None, None, model_error=True)["loss_rate_per_s"]
