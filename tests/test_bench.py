"""The benchmark's report: rows, consistent figures, and the file it writes (no timing asserted)."""

import numpy as np
import pytest

from fes_gym.bench import bench_muscles, bench_protocol, bench_simulator, render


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
    # each figure is shown rounded (fast and the ratio to 1, the reference to 0.1): allow that, no more
    assert abs(ratio / (fast / ref) - 1) <= 0.01 + 0.05 / ref + 0.5 / fast + 0.5 / ratio
    assert _number(rows["largest angle difference fast vs reference (deg)"]) <= 0.05
    text = render([sec], "python -m fes_gym.bench")
    assert "| speed ratio fast / reference |" in text and "`python -m fes_gym.bench`" in text


def test_muscles_section_is_consistent():
    rows = {name: value for name, value, _ in bench_muscles(duration_s=3.0, n_steps=100)["rows"]}
    assert _number(rows["Ding largest angle difference fast vs reference (deg)"]) <= 0.05
    assert all(_number(v) > 0 for v in rows.values())


def test_vector_section_is_consistent():
    from fes_gym.envs.bench import vector_section

    rows = {name: value for name, value, _ in vector_section(quick=True)["rows"]}
    native = _number(rows["native, N = 64, 1 thread(s): env steps per s"])
    sync = _number(rows["sync (SyncVectorEnv), N = 64: env steps per s"])
    assert abs(_number(rows["native / sync, N = 64, 1 thread(s)"]) - native / sync) <= 0.051 + 0.01 * native / sync
    assert all(_number(v) > 0 for v in rows.values())


@pytest.mark.slow
def test_diagnosis_section_measures_the_command_in_its_own_process(tmp_path):
    from fes_gym.diagnose.bench import _run_command
    from fes_gym.io import write_protocol

    t = np.arange(501) / 100.0
    write_protocol(tmp_path / "r.csv", t, np.where(t % 2 < 1, 300.0, 0.0), knee_angle_deg=90.0 - 0.1 * t)
    wall_s, rss_bytes = _run_command(tmp_path / "r.csv", tmp_path / "d")
    assert wall_s > 0 and 30 * 2**20 < rss_bytes < 2**31  # a Python process with numpy and numba: tens of MiB
    assert (tmp_path / "d" / "diagnosis.json").exists()
    (tmp_path / "bad.csv").write_text("time_s,pw_quadriceps_us\n0,1\n")
    with pytest.raises(RuntimeError, match="bad.csv"):
        _run_command(tmp_path / "bad.csv", tmp_path / "e")


def test_only_the_sections_asked_for_are_run_and_the_command_says_so(tmp_path):
    from fes_gym.bench import main

    out = tmp_path / "b.md"
    assert main(["--quick", "--only", "simulator", "--out", str(out)]) == 0
    text = out.read_text()
    assert "## Simulator" in text and "## Synthesis" not in text and "## Diagnosis" not in text
    assert f"`python -m fes_gym.bench --quick --only simulator --out {out}`" in text
