"""agents.cycles: per-cycle error of a controller on the repetitive task with fatigue."""

from __future__ import annotations

import numpy as np
import pytest

from agents import cycles
from agents.base import Policy
from fes_gym.criteria import repetitive_reference


class Off(Policy):
    """PW 0 throughout: the leg hangs at rest."""

    def act(self, obs, info):
        return np.array([-1.0])


def test_cycle_errors_of_a_leg_left_at_rest():
    found = cycles.cycle_errors(Off(), "S9R")
    t = np.arange(1, 161) * 0.05  # one cycle's control instants after t = 0
    want = 90.0 - repetitive_reference(t, 25.0)  # the knee stays at 90 deg
    assert len(found["cycles"]) == 3
    for row in found["cycles"]:  # every cycle the same: nothing fatigues, nothing moves
        assert row["mean_deg"] == pytest.approx(want.mean(), abs=1e-6)
        assert row["rms_deg"] == pytest.approx(np.sqrt(np.mean(want**2)), abs=1e-6)
        assert row["max_pw_us"] == 0.0 and row["fitness_end"] == pytest.approx(1.0)
    line = cycles.format_cycles("S9R", found)
    assert line.split()[0] == "S9R" and f"+{want.mean():.2f} +{want.mean():.2f}" in line


def test_cycles_command_refuses_a_missing_model_or_pattern(tmp_path, capsys):
    assert cycles.main(["oracle", str(tmp_path / "none.zip")]) == 2
    assert "no such model file" in capsys.readouterr().err
    assert cycles.main(["oracle", "--subjects", "S6L", "--patterns", str(tmp_path)]) == 2
    assert "no reduced pattern for S6L" in capsys.readouterr().err


def test_cycles_command_gives_ratios_to_the_oracle_and_their_iqm(capsys):
    assert cycles.main(["oracle", "oracle", "--subjects", "S9L"]) == 0  # the committed pattern
    out = capsys.readouterr().out
    assert out.count("(1.00 x the oracle's NRMSD)") == 2 and "IQM over the models: S9L 1.00" in out
