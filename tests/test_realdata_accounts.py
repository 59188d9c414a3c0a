"""One account per session: effects named on several trials are judged across them (SPEC §8 session_effects)."""

from __future__ import annotations

from fes_gym.realdata.accounts import CONSTANT, COURSE, one_account

RANGES = {"threshold_shift_us": [-150.0, 150.0]}


def _row(trial: str, charge_mc: float, *effects: dict) -> dict:
    return {"trial": trial, "charge_before_mc": charge_mc, "explanation": "As fitted.",
            "effects": list(effects) or [{"effect": "none", "parameters": {}, "explained_pct": 0.0, "ranges": {},
                                          "intervals": {}}]}


def _shift(value_us: float, half_width_us: float) -> dict:
    return {"effect": "recruitment_shift", "muscle": "quadriceps", "explained_pct": 50.0,
            "parameters": {"threshold_shift_us": value_us}, "ranges": RANGES,
            "intervals": {"threshold_shift_us": [value_us - half_width_us, value_us + half_width_us]}}


OFFSET = {"effect": "sensor_offset", "kind": "measurement", "parameters": {"offset_deg": 2.0}, "explained_pct": 40.0,
          "ranges": {"offset_deg": [-30.0, 30.0]}, "intervals": {"offset_deg": [1.5, 2.5]}}


def test_overlapping_intervals_make_one_session_effect():
    rows, session, withdrawn = one_account([_row("a", 0.0, _shift(-40.0, 15.0)), _row("b", 50.0),
                                            _row("c", 100.0, _shift(-50.0, 12.0))])
    assert not withdrawn
    assert [s["effect"] for s in session] == ["recruitment_shift"]
    assert session[0]["trials"] == ["a", "c"]
    assert session[0]["course"] == {"threshold_shift_us": CONSTANT}
    assert session[0]["parameters_per_trial"]["c"] == {"threshold_shift_us": -50.0}
    assert rows[0]["effects"][0]["effect"] == "recruitment_shift"  # kept where it was named


def _stiffness(value_nm: float, half_width_nm: float) -> dict:
    return {"effect": "passive_stiffness", "explained_pct": 50.0, "parameters": {"torque_at_60deg_nm": value_nm},
            "ranges": {"torque_at_60deg_nm": [0.0, 25.0]},
            "intervals": {"torque_at_60deg_nm": [value_nm - half_width_nm, value_nm + half_width_nm]}}


def test_a_leg_constant_that_differs_on_two_trials_is_withdrawn_from_both():
    """Passive stiffness of 1.6 and 25 N m within the hour (what an earlier session showed): not the leg's."""
    rows, session, withdrawn = one_account([_row("a", 40.0, _stiffness(1.6, 0.5), OFFSET),
                                            _row("b", 108.0, _stiffness(20.0, 3.0))])
    assert not session
    assert withdrawn[0]["trials"] == ["a", "b"] and "exclude each other" in withdrawn[0]["why"]
    assert [e["effect"] for e in rows[0]["effects"]] == ["none", "sensor_offset"]  # the measurement effect stays
    assert [e["effect"] for e in rows[1]["effects"]] == ["none"]
    assert rows[1]["withdrawn"][0]["effect"] == "passive_stiffness"
    assert "Withdrawn for the session" in rows[1]["explanation"]


def test_a_state_that_differs_on_two_trials_stays_each_trials_own():
    """A threshold may move during a session: two trials alone cannot test a course, so neither is withdrawn."""
    rows, session, withdrawn = one_account([_row("a", 40.0, _shift(-47.0, 18.0)),
                                            _row("b", 108.0, _shift(-126.0, 7.0))])
    assert not session and not withdrawn
    assert [r["effects"][0]["effect"] for r in rows] == ["recruitment_shift", "recruitment_shift"]


def test_a_threshold_that_rises_with_the_charge_is_a_course_not_a_contradiction():
    rows, session, withdrawn = one_account([_row(k, q, _shift(10.0 + 0.4 * q, 6.0))
                                            for k, q in (("a", 0.0), ("b", 100.0), ("c", 200.0))])
    assert not withdrawn
    assert session[0]["course"] == {"threshold_shift_us": COURSE}
    assert abs(session[0]["slope_per_100_mc"]["threshold_shift_us"] - 40.0) < 1e-6


def test_three_trials_no_line_holds_are_withdrawn():
    swings = (("a", 0.0, -40.0), ("b", 100.0, 40.0), ("c", 200.0, -40.0))
    rows, session, withdrawn = one_account([_row(k, q, _shift(v, 6.0)) for k, q, v in swings])
    assert not session and withdrawn[0]["trials"] == ["a", "b", "c"]
    assert all(r["effects"][0]["effect"] == "none" for r in rows)


def test_one_trial_alone_keeps_its_own_effect_and_measurement_effects_are_not_judged():
    off_a, off_b = dict(OFFSET), dict(OFFSET, intervals={"offset_deg": [-3.0, -2.0]})
    rows, session, withdrawn = one_account([_row("a", 0.0, _shift(-40.0, 10.0), off_a), _row("b", 10.0, off_b)])
    assert not session and not withdrawn
    assert [e["effect"] for e in rows[0]["effects"]] == ["recruitment_shift", "sensor_offset"]
    assert [e["effect"] for e in rows[1]["effects"]] == ["sensor_offset"]


def test_the_report_says_where_a_corrected_figure_holds_a_withdrawn_effect():
    from fes_gym.realdata.report import _withdrawn_text

    assert _withdrawn_text({"withdrawn": [{"effect": "recruitment_shift", "muscle": "quadriceps", "why": "..."}]}) == (
        " (recruitment_shift withdrawn for the session)")
    assert _withdrawn_text({}) == ""
