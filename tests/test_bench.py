"""The benchmark's report: rows, consistent figures, and the file it writes (no timing asserted)."""

import numpy as np

from fes_gym.bench import bench_protocol, bench_simulator, render


def _number(text: str) -> float:
    return float(text.replace(",", "").replace("x", "").strip())


def test_bench_protocol_is_safe_and_deterministic():
    t, q, h = bench_protocol(10.0)
    t2, q2, _ = bench_protocol(10.0)
    np.testing.assert_array_equal(q, q2)
    assert t.size == 1001 and 0 <= q.min() and q.max() <= 420 and h.max() <= 420 and q.max() > 100


def test_simulator_section_is_consistent(tmp_path):
    sec = bench_simulator(duration_s=3.0, n_steps=200, batch=4)
    rows = {name: value for name, value, _ in sec["rows"]}
    fast = _number(rows["fast path (compiled RK4), simulated s per wall s"])
    ref = _number(rows["reference path (LSODA rtol 1e-7, piecewise), simulated s per wall s"])
    ratio = _number(rows["speed ratio fast / reference"])
    assert abs(ratio - fast / ref) <= 0.02 * ratio + 1
    assert _number(rows["largest angle difference fast vs reference (deg)"]) <= 0.05
    text = render([sec], "python -m fes_gym.bench")
    assert "| speed ratio fast / reference |" in text and "`python -m fes_gym.bench`" in text
