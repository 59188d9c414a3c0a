"""fes_gym.realdata.joint: one account of a session, on generated sessions whose states follow known courses."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.io

from fes_gym.cli.common import UsageError
from fes_gym.datasets.ema import EmaRecording
from fes_gym.identify import template_values
from fes_gym.realdata.joint import FORMS, JointTrial, choose_form, joint_account, trial_angle
from fes_gym.realdata.session import load_session
from fes_gym.subjects import load_subject

LEG = replace(load_subject("S6L"), frequency_hz=50.0)
IDENT = SimpleNamespace(leg=LEG, values=template_values(LEG), reference_current_ma=None, fixed={})
DELAY_S = 0.1
CHARGES_MC = (0.0, 50.0, 100.0, 150.0, 200.0, 250.0)


def _trial(k: int) -> JointTrial:
    """A 12 s trial of bursts at three PW levels (200, 290, 380 us), so that a moved threshold and a lost capacity
    move its response differently."""
    t = np.round(np.arange(0.0, 12.0, 0.01), 6)
    level = np.choose(((t // 4.0) % 3).astype(int), (200.0, 290.0, 380.0))
    pw = np.where((t % 4.0 > 1.0) & (t % 4.0 < 2.5), level, 0.0)
    rec = EmaRecording(t_s=t, pw_q_us=pw, pw_h_us=np.zeros_like(t), knee_angle_deg=np.zeros_like(t),
                       metadata={"frequency_hz": "50"}, path=f"trial{k}.mat", recorded_pw=True)
    return JointTrial(f"trial{k}", rec, CHARGES_MC[k])


def _session(truth: dict[str, float], seed: int) -> list[JointTrial]:
    """The trials as the leg whose quadriceps follows ``truth`` records them, with 0.05 deg of sensor noise."""
    rng = np.random.default_rng(seed)
    p = {"capacity_ln0": 0.0, "capacity_slope": 0.0, **truth}
    trials = []
    for k in range(len(CHARGES_MC)):
        tr = _trial(k)
        angle = trial_angle(IDENT, DELAY_S, p, tr) + rng.normal(0.0, 0.05, tr.rec.t_s.size)
        trials.append(replace(tr, rec=replace(tr.rec, knee_angle_deg=angle)))
    return trials


def _named(account: dict) -> dict[str, dict]:
    return {e["state"]: e for e in account["named"]}


def test_a_threshold_that_rises_with_the_charge_is_chosen_and_named_at_its_course():
    account = joint_account(IDENT, DELAY_S, _session({"threshold_slope_us": 30.0}, seed=1))
    assert account["chosen_form"] in ("threshold", "threshold_and_slope")
    threshold = _named(account)["threshold"]
    assert threshold["course"] == {"threshold_shift_us": "course with the charge"}
    assert threshold["effect"] == "recruitment_shift" and threshold["source"] == "joint_account"
    lo, hi = threshold["intervals"]["threshold_slope_us"]
    assert lo <= 30.0 <= hi and threshold["fit"]["threshold_slope_us"] == pytest.approx(30.0, abs=5.0)
    assert threshold["parameters_per_trial"]["trial5"]["threshold_shift_us"] == pytest.approx(75.0, abs=10.0)
    assert "capacity" not in _named(account)  # the capacity did not change: not named


def test_a_capacity_that_falls_is_named_and_no_threshold_is():
    account = joint_account(IDENT, DELAY_S, _session({"capacity_slope": -0.3}, seed=2))
    assert account["chosen_form"] == "capacity", account["why"]
    capacity = _named(account)["capacity"]
    assert capacity["fit"]["capacity_slope"] == pytest.approx(-0.3, abs=0.02)
    assert capacity["intervals"]["capacity_slope"][1] < 0.0
    assert capacity["parameters_per_trial"]["trial5"]["fcm_factor"] == pytest.approx(np.exp(-0.75), rel=0.05)
    assert set(_named(account)) == {"capacity"}


def test_a_session_that_does_not_change_names_nothing():
    account = joint_account(IDENT, DELAY_S, _session({}, seed=3))
    assert account["chosen_form"] == "capacity" and account["named"] == []
    assert set(account["forms"]) == set(FORMS)
    assert all(v < 1.0 for v in account["forms"]["capacity"]["nrmsd_pct"].values())  # the noise only


def test_a_level_against_a_value_the_curves_could_not_pin_is_not_named():
    held = SimpleNamespace(**{**vars(IDENT), "fixed": {"quadriceps.fcm_n": "the recordings cannot pin it"}})
    account = joint_account(held, DELAY_S, _session({"capacity_ln0": np.log(0.6)}, seed=4))
    assert account["named"] == []
    assert any("could not pin quadriceps.fcm_n" in e["why"] for e in account["not_named"])
    assert joint_account(IDENT, DELAY_S, _session({"capacity_ln0": np.log(0.6)}, seed=4))["named"][0]["course"] \
        == {"fcm_factor": "constant"}


def test_the_forms_are_chosen_on_the_last_trials_only():
    trials = _session({"threshold_slope_us": 30.0}, seed=5)
    chosen, heldout, why = choose_form(IDENT, DELAY_S, trials)
    assert set(heldout) == set(FORMS) and heldout["threshold"] < heldout["capacity"]
    assert "held-out" in why
    few = joint_account(IDENT, DELAY_S, trials[:3])
    assert few["chosen_form"] is None and "needs 4" in few["why"]
    still = replace(trials[3], rec=replace(trials[3].rec, knee_angle_deg=np.full(trials[3].rec.t_s.size, 90.0)))
    assert joint_account(IDENT, DELAY_S, [*trials[:3], still])["trials"] == [t.name for t in trials[:3]]


def test_the_report_says_which_form_was_chosen_and_why():
    from fes_gym.realdata.report import joint_md

    account = joint_account(IDENT, DELAY_S, _session({"capacity_slope": -0.3}, seed=2))
    assert account["why"].startswith("the simplest form (capacity); threshold (")
    text = "\n".join(joint_md(account))
    assert "| capacity (chosen) |" in text and f"Chosen: {account['why']}." in text
    assert "**force_capacity_shift (quadriceps), capacity**: fcm_factor course with the charge" in text


def _log(path, seed: int) -> None:
    """A 4 s log as the lab writes it (pitch at 200 Hz after a placeholder row; current and command at 100 Hz)."""
    t_fine, t = np.round(np.arange(0.0, 4.0, 0.005), 6), np.round(np.arange(0.0, 4.0, 0.01), 6)
    pitch = 90.0 + np.random.default_rng(seed).normal(0.0, 0.1, t_fine.size)
    angle = np.vstack([np.r_[0.0, pitch], np.zeros(t_fine.size + 1), np.r_[0.0, t_fine + 0.8]])
    stim = np.vstack([np.full(t.size, 32.0), np.zeros(t.size), np.where(t > 1.0, 300.0, 0.0), np.zeros(t.size),
                      t + 0.8])
    scipy.io.savemat(path, {"angle_err_lists": angle, "stim_lists": stim})


def test_a_session_with_a_trial_twice_is_refused_naming_the_copy(tmp_path):
    """A copy of a trial under a later name would join the account as one more trial, later in the charge, and
    count the same evidence twice."""
    _log(tmp_path / "2019-07-02_094419_pid.mat", 1)
    _log(tmp_path / "2019-07-02_094912_pid.mat", 2)
    assert len(load_session(tmp_path, 50.0)) == 2
    (tmp_path / "2019-07-02_095000_pid.mat").write_bytes((tmp_path / "2019-07-02_094419_pid.mat").read_bytes())
    with pytest.raises(UsageError, match="095000_pid.mat: the same log as 2019-07-02_094419_pid.mat"):
        load_session(tmp_path, 50.0)


def test_trials_whose_angle_never_moves_are_left_out_saying_so():
    trials = [_trial(k) for k in range(5)]  # the angle 0 throughout: nothing to fit
    account = joint_account(IDENT, DELAY_S, trials)
    assert account["chosen_form"] is None and account["trials"] == []
    assert account["why"] == ("0 of 5 trials that stimulate the quadriceps can join (5 left out: under 100 measured "
                              "angle samples or an angle that never moves); a joint account needs 4")
