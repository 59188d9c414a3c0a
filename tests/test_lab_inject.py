"""The laboratory's injection check judges a diagnosis against the trial as recorded (lab/realdata/inject.py)."""

from __future__ import annotations

from lab.realdata.inject import INJECTIONS, judge

OFFSET = INJECTIONS[0]


def _offset(value_deg: float) -> dict:
    return {"effect": "sensor_offset", "kind": "measurement", "parameters": {"offset_deg": value_deg}}


def test_an_offset_is_found_at_its_size_over_the_recorded_one():
    row = judge(OFFSET, [{"effect": "none"}, _offset(-1.8)], [{"effect": "none"}, _offset(1.0)], 3.0)
    assert row["found"] and row["size_found"] == 2.8


def test_wrong_size_or_new_physics_is_not_found():
    assert not judge(OFFSET, [{"effect": "none"}], [{"effect": "none"}, _offset(5.0)], 3.0)["found"]
    new = judge(OFFSET, [{"effect": "none"}], [{"effect": "passive_stiffness", "parameters": {}}, _offset(3.0)], 3.0)
    assert new["at_size"] and new["new_physics"] == ["passive_stiffness"] and not new["found"]


def test_the_size_is_also_counted_from_the_recorded_trials_own_fit_of_the_effect_named_or_not():
    """A real trial may already hold a delay the forecast lacks: an added lag is what the injected trial's delay
    has beyond the recorded trial's own fit of it, though the recorded diagnosis did not name it."""
    lag = next(i for i in INJECTIONS if i.expected == ("electromechanical_delay",))
    delay = {"effect": "electromechanical_delay", "parameters": {"total_delay_ms": 215.0}}
    own = {"electromechanical_delay": {"total_delay_ms": 65.0}}
    own_fit = [{"effect": "electromechanical_delay", "parameters": own}]
    row = judge(lag, [{"effect": "none"}], [delay], 150.0, own_fit)
    assert row["found_less_own_fit"] and row["size_less_own_fit"] == 150.0
    assert not row["found"] and row["size_found"] == 215.0  # less what the recorded trial named: nothing
    assert not judge(lag, [{"effect": "none"}], [delay], 150.0)["found_less_own_fit"]  # no recorded fit: 215 ms


def test_the_reference_check_compares_physics_only_muscle_by_muscle():
    from lab.realdata.reference_check import _physics, readme

    forecast = [{"effect": "none"}, _offset(2.0), {"effect": "force_capacity_shift", "muscle": "quadriceps"}]
    identified = [{"effect": "force_capacity_shift", "muscle": "hamstrings"}]
    assert _physics(forecast) == ["force_capacity_shift:quadriceps"]
    assert _physics(identified) == ["force_capacity_shift:hamstrings"] and _physics([_offset(1.0)]) == []
    text = readme({"rows": [{"trial": "t1", "forecast": [], "identified_leg": [], "agrees": True}], "agree": 1,
                   "of": 1, "named_by_one_only": 0, "elapsed_s": 60.0}, "cmd")
    assert "**The same physics on 1 of 1 trials**" in text and "| t1 | none | none | yes |" in text


def test_the_session_checks_answer_a_missing_folder_in_one_line_and_exit_2(tmp_path, capsys):
    from lab.realdata import inject, reference_check

    for command in (inject, reference_check):
        assert command.main([str(tmp_path / "missing"), "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "missing: no such folder" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_the_readme_sets_each_injection_beside_the_sessions_smallest_change_told_apart():
    from lab.realdata.inject import readme

    summary = {inj.name: {"found": 1, "found_less_own_fit": 2, "of": 5,
                          "smallest_told_apart": {"opening_rest_slope_deg_per_min": 3.13}.get(inj.spread)}
               for inj in INJECTIONS}
    text = readme({"rows": [], "summary": summary, "found": 4, "found_less_own_fit": 8, "of": 20, "found_pct": 20.0,
                   "elapsed_s": 60.0}, "cmd")
    assert "| drift +2 deg/min | 1 of 5 | 2 of 5 | 3.13 |" in text and "| offset +3 deg | 1 of 5 | 2 of 5 | - |" in text
    assert [i.spread for i in INJECTIONS] == ["opening_rest_level_deg", "opening_rest_slope_deg_per_min",
                                              "quadriceps_delay_ms", None]
