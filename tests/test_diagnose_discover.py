"""Discovery of a missing torque (SPEC §6 ``discovered``): generated recordings with a torque outside the
vocabulary are flagged unexplained, and the torque's form is found, sized and predicts to the noise."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fes_gym import load_subject
from fes_gym.diagnose import core
from fes_gym.diagnose.__main__ import main
from fes_gym.diagnose.discover import stlsq
from fes_gym.diagnose.generator import draw_unmodelled, make_case, write_case


def test_stlsq_keeps_the_terms_that_make_the_signal_and_sizes_them():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(2000, 8))
    y = 2.0 * a[:, 1] - 0.5 * a[:, 6] + rng.normal(0.0, 0.1, 2000)
    coef = stlsq(a, y, 0.1)
    assert list(np.flatnonzero(coef)) == [1, 6]
    assert coef[1] == pytest.approx(2.0, abs=0.02) and coef[6] == pytest.approx(-0.5, abs=0.02)


@pytest.mark.parametrize("kind, seed, label_start", [("coulomb_friction", 3, "tanh(omega"),
                                                     ("stretch_reflex", 1, "max(-omega")])
@pytest.mark.slow
def test_torque_outside_the_vocabulary_is_discovered_with_the_right_term(kind, seed, label_start):
    rng = np.random.default_rng(seed)
    truth = draw_unmodelled(rng, kind)
    case = make_case(rng, load_subject("S6L"), [], 45.0, unmodelled=[truth])
    d = core.diagnose(case.leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    assert d.unexplained
    out = d.to_json()["discovered"]
    assert out["kinds"][0] == truth["term_kind"]
    labels = list(out["coefficients"])
    assert labels[0].startswith(label_start)
    value, lo, hi = out["coefficients"][labels[0]]
    assert lo <= value <= hi
    assert value == pytest.approx(truth["coefficient"], rel=0.15)
    assert d.discovered.terms[0][1] == pytest.approx(truth["parameter"], rel=0.25)
    assert out["heldout_nrmsd_pct"] <= 1.5 * d.fit["heldout_noise_floor_nrmsd_pct"]
    assert out["heldout_nrmsd_pct"] < 0.5 * d.fit["heldout_corrected_nrmsd_pct"]
    assert "that no effect of the vocabulary describes" in d.explanation


@pytest.mark.slow
def test_cli_reports_the_discovered_torque(tmp_path):
    rng = np.random.default_rng(5)
    case = make_case(rng, load_subject("S7L"), [], 30.0, unmodelled=[draw_unmodelled(rng, "activation_damping")])
    write_case(case, tmp_path / "rec.csv", tmp_path / "truth.json")
    assert main([str(tmp_path / "rec.csv"), "--subject", "S7L", "--out", str(tmp_path / "out")]) == 0
    out = json.loads((tmp_path / "out" / "diagnosis.json").read_text())
    assert out["unexplained"] and out["discovered"]["kinds"][0] == "activation"
    assert set(out["discovered"]) >= {"terms", "formula", "coefficients", "fit_nrmsd_pct", "heldout_nrmsd_pct"}
    assert "a * omega" in (tmp_path / "out" / "diagnosis.md").read_text()
