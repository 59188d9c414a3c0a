"""`make demo`'s first step: the default protocol simulated on S6L, CSV and figure written."""

import numpy as np

from fes_gym import demo
from fes_gym.io import read_protocol


def test_demo_writes_simulation(tmp_path, monkeypatch):
    monkeypatch.setattr(demo, "RESULTS", tmp_path)
    assert demo.main([]) == 0
    sim = read_protocol(tmp_path / "simulation_S6L.csv")
    assert sim.metadata["subject"] == "S6L"
    assert sim.pw_q_us.max() == 350 and sim.pw_h_us.max() == 250
    assert sim.knee_angle_deg.min() < 30  # the quadriceps ramp extends the knee
    assert np.all(sim.pw_q_us <= 420)
    assert (tmp_path / "simulation_S6L.png").stat().st_size > 10_000
