"""`make demo`'s first step: the default protocol simulated on S6L and the three strategies synthesised."""

import pytest

from fes_gym import criteria
from fes_gym.io import read_protocol
from fes_gym.simulator import simulate
from fes_gym.subjects import load_subject
from lab import demo


@pytest.mark.slow
def test_demo_writes_simulation_and_strategies(tmp_path, monkeypatch):
    monkeypatch.setattr(demo, "RESULTS", tmp_path)
    assert demo.main([]) == 0
    sim = read_protocol(tmp_path / "simulation_S6L.csv")
    assert sim.metadata["subject"] == "S6L"
    assert sim.pw_q_us.max() == 350 and sim.pw_h_us.max() == 250
    assert sim.knee_angle_deg.min() < 30  # the quadriceps ramp extends the knee
    assert (tmp_path / "simulation_S6L.png").stat().st_size > 10_000
    for k in (1, 2, 3):
        pattern = read_protocol(tmp_path / f"strategy{k}_S6L.csv")
        assert 0 <= pattern.pw_q_us.min() and max(pattern.pw_q_us.max(), pattern.pw_h_us.max()) <= 420
        assert (tmp_path / f"strategy{k}_S6L.png").stat().st_size > 10_000
    s1 = read_protocol(tmp_path / "strategy1_S6L.csv")
    replayed = simulate(load_subject("S6L"), s1.t_s, s1.pw_q_us, s1.pw_h_us)
    assert criteria.nrmsd(replayed.theta_deg, criteria.quintic_reference(s1.t_s)) <= 2.0  # tracks the quintic
