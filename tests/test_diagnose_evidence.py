"""Diagnosis decisions by evidence: held-out prediction and BIC, no size floors; the calibration command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fes_gym import load_subject
from fes_gym.diagnose import core
from fes_gym.diagnose.generator import make_case
from fes_gym.diagnose.selection import HELDOUT_FRACTION
from lab.diagnose.calibration import decide
from lab.diagnose.calibration import main as calibration_main


@pytest.mark.slow
def test_an_effect_that_does_not_predict_the_heldout_part_is_not_named():
    """A nominal leg whose sensor zero is 2 deg off on the fitted part only: an offset fits that part far better
    (a huge BIC gain) but predicts the held-out part worse than the nominal model, so nothing is named and the
    answer says why."""
    leg = load_subject("S6L")
    case = make_case(np.random.default_rng(3), leg, [], 30.0, noise_deg=0.25)
    n_fit = int(round((1.0 - HELDOUT_FRACTION) * (case.t_s.size - 1))) + 1
    meas = case.measured_deg.copy()
    meas[:n_fit] += 2.0
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, meas)
    assert d.selection.singles["sensor_offset"].bic > 100 * core.FIRST_BIC_GAIN  # the fitted part alone wants it
    assert d.selection.singles["sensor_offset"].heldout < 0
    assert [e.effect for e in d.effects] == ["none"]
    assert "is not named" in d.explanation and "held-out" in d.explanation


@pytest.mark.slow
def test_every_named_effect_lowers_the_heldout_nrmsd_by_10_pct():
    """The same recording with the offset throughout: it predicts the held-out part too and is named."""
    leg = load_subject("S6L")
    case = make_case(np.random.default_rng(3), leg, [], 30.0, noise_deg=0.25)
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg + 2.0)
    assert [e.effect for e in d.effects] == ["none", "sensor_offset"]
    fit = d.fit
    assert fit["heldout_corrected_nrmsd_pct"] <= (1 - core.HELDOUT_FALL) * fit["heldout_nominal_nrmsd_pct"]
    assert not d.unexplained and "discovery" not in d.explanation  # nothing left to discover, nothing said of it


@pytest.mark.slow
def test_a_small_second_effect_supported_by_the_evidence_is_named(tmp_path):
    """Benchmark part 3's first case: a fatigue and a passive torque toward extension of 0.2-0.25 N m at 60 deg
    (below the size floor the diagnosis once had, 0.6 N m): both named, the held-out NRMSD at the noise floor."""
    from lab.diagnose.benchmark import plan, run_case

    spec = next(c for c in plan() if c.get("part") == 3)
    assert spec["effects"][1] == ("passive_stiffness", "exponential")
    row = run_case(spec, tmp_path)
    assert sorted(row["found"]) == ["fatigue", "passive_stiffness"] and not row["unexplained"]
    assert row["fit"]["heldout_corrected_nrmsd_pct"] < 1.5 * row["fit"]["heldout_noise_floor_nrmsd_pct"]


def _gain(bic, held, ratio=0.5):
    return {"bic_gain": bic, "heldout_gain": held, "heldout_ratio": ratio}


PAIR_EVIDENCE = _gain(60.0, 25.0) | {"score_gain_over_first": 85.0, "removed_pct": 97.0,
                                    "vs_none": _gain(1000.0, 900.0, 0.3)}
SELECTION = {"singles": {"fatigue": _gain(900.0, 800.0), "passive_stiffness": _gain(500.0, 5.0, 0.95)},
             "first": "fatigue", "pairs": {"fatigue+passive_stiffness": PAIR_EVIDENCE}, "pairs_tried": True}


@pytest.mark.parametrize("t1, t2, named", [
    ((30.0, 10.0), (30.0, 10.0), {"fatigue", "passive_stiffness"}),
    ((30.0, 10.0), (100.0, 10.0), {"fatigue"}),  # the pair's BIC gain is not enough
    ((30.0, 10.0), (30.0, 30.0), {"fatigue"}),  # nor its held-out gain
    ((1000.0, 10.0), (30.0, 10.0), set()),  # no single, and the pair fails over `none`
])
def test_calibration_decides_again_from_the_recorded_evidence(t1, t2, named):
    assert decide(SELECTION, t1, t2) == named


def test_a_pair_that_removes_little_of_what_the_first_leaves_is_not_named():
    pairs = {"fatigue+passive_stiffness": PAIR_EVIDENCE | {"removed_pct": core.PAIR_MIN_REMOVED_PCT - 1.0}}
    assert decide(SELECTION | {"pairs": pairs}, (30.0, 10.0), (30.0, 10.0)) == {"fatigue"}


def test_calibration_command_reports_thresholds_and_refuses_rows_without_evidence(tmp_path, capsys):
    rows = [{"seed": 1, "part": 0, "truth": ["fatigue"], "selection": SELECTION},
            {"seed": 2, "part": 3, "truth": ["fatigue", "passive_stiffness"], "selection": SELECTION}]
    bench = tmp_path / "b.json"
    bench.write_text(json.dumps(rows), encoding="utf-8")
    out = tmp_path / "c.md"
    assert calibration_main([str(bench), "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert "**(in use)** | 10 | 50 | 0/0 (physics) | 0/1 | 1/1 | 0/0 | 1/1 | 0/0 |" in text
    bad = tmp_path / "old.json"
    bad.write_text(json.dumps([{"seed": 7, "truth": ["none"]}]), encoding="utf-8")
    capsys.readouterr()
    assert calibration_main([str(bad), "--out", str(tmp_path / "d.md")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "seed 7 has no 'selection'" in err[0] and not (tmp_path / "d.md").exists()
