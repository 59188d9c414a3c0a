"""lab.agents.cycles: per-cycle error of a controller on the repetitive task with fatigue."""

from __future__ import annotations

import numpy as np
import pytest

from agents.base import Policy
from fes_gym.criteria import repetitive_reference
from lab.agents import cycles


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
        assert row["max_pw_us"] == row["pw_step_rms_us"] == 0.0 and row["fitness_end"] == pytest.approx(1.0)
        assert 0.97 * row["rms_deg"] < row["slow_rms_deg"] < row["rms_deg"]  # a slow reference: little averages out
    line = cycles.format_cycles("S9R", found)
    assert line.split()[0] == "S9R" and f"+{want.mean():.2f} +{want.mean():.2f}" in line


class Jitter(Policy):
    """The oracle's pattern with +-63 us added, the sign flipped every 4 steps (a 0.4 s period, faster than the
    slow part's 0.45 s average but slow enough for the muscle to follow): ripple on top of its own slow error."""

    def __init__(self, oracle):
        self.oracle, self.k = oracle, 0

    def reset(self, env):
        self.oracle.reset(env)
        self.k = 0

    def act(self, obs, info):
        self.k += 1
        return np.clip(self.oracle.act(obs, info) + (0.3 if (self.k // 4) % 2 else -0.3), -1.0, 1.0)


def test_slow_rms_separates_a_lasting_error_from_ripple():
    from lab.agents.cycles import ROOT, oracle_of

    patterns = ROOT / "results" / "synthesis" / "patterns"
    smooth = cycles.cycle_errors(oracle_of(patterns, "S9L"), "S9L")["cycles"]
    rippled = cycles.cycle_errors(Jitter(oracle_of(patterns, "S9L")), "S9L")["cycles"]
    for a, b in zip(smooth, rippled):
        assert a["slow_rms_deg"] > 0.9 * a["rms_deg"]  # the open-loop oracle's error lasts (fatigue, lag)
        assert b["rms_deg"] - b["slow_rms_deg"] > a["rms_deg"] - a["slow_rms_deg"]  # ripple adds to rms alone
        # a 0.6 change of the action (126 us on S9L's 420 us range) every 4th step, where the pattern itself
        # changes by ~9 us: the step RMS is ~126 / 2 = 63 us, less where the PW clips at 0 (58 us when written)
        assert a["pw_step_rms_us"] < 20.0 and 45.0 < b["pw_step_rms_us"] < 70.0


def test_cycles_command_refuses_a_missing_model_or_pattern(tmp_path, capsys):
    assert cycles.main(["oracle", str(tmp_path / "none.zip")]) == 2
    assert "no such model file" in capsys.readouterr().err
    assert cycles.main(["oracle", "--subjects", "S6L", "--patterns", str(tmp_path)]) == 2
    assert "no reduced pattern for S6L" in capsys.readouterr().err


def test_cycles_command_gives_ratios_to_the_oracle_and_their_iqm(capsys):
    assert cycles.main(["oracle", "oracle", "--subjects", "S9L"]) == 0  # the committed pattern
    out = capsys.readouterr().out
    assert out.count("(1.00 x the oracle's NRMSD)") == 2 and "IQM over the models: S9L 1.00" in out
