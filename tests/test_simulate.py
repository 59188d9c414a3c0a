"""The simulator: independence (golden rollouts), accuracy against the reference path, the step,
batch and continuation APIs, and the command line."""

import runpy
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from conftest import DATA, random_protocol

import fes_gym
from fes_gym import SUBJECTS, load_subject
from fes_gym.grid import make_grid
from fes_gym.io import read_protocol, write_protocol
from fes_gym.simulator import Stepper, simulate, simulate_batch

# the command line's main, run as a module's code without importing fes_gym.simulate (which would rebind
# the package's ``fes_gym.simulate``, the function, to the module)
main = runpy.run_module("fes_gym.simulate")["main"]

GOLDEN = sorted((DATA / "golden").glob("*.csv"))


def golden_setup(path):
    proto = read_protocol(path)
    meta = proto.metadata
    leg = load_subject(meta["subject"], fcm=meta["fcm"])
    return proto, leg, meta["fatigue"].startswith("on")


def test_golden_files_are_there():
    assert len(GOLDEN) == 4


@pytest.mark.parametrize("path", GOLDEN, ids=lambda p: p.stem)
@pytest.mark.parametrize("method", ["fast", "reference"])
@pytest.mark.slow
def test_golden_rollouts_reproduced(path, method):
    proto, leg, fatigue = golden_setup(path)
    r = simulate(leg, proto.t_s, proto.pw_q_us, proto.pw_h_us, fatigue=fatigue, method=method)
    assert np.abs(r.theta_deg - proto.knee_angle_deg).max() < 0.1
    assert np.abs(r.fq_n - proto.forces_n["quadriceps_force_n"]).max() < 1.0
    assert np.abs(r.fh_n - proto.forces_n["hamstrings_force_n"]).max() < 1.0


@pytest.mark.parametrize("subject", SUBJECTS)
@pytest.mark.parametrize("fatigue", [False, True])
def test_fast_path_matches_reference(subject, fatigue, rng):
    leg = load_subject(subject, fcm="updated" if fatigue else "first")
    t, pw_q, pw_h = random_protocol(rng, duration_s=4.0)
    fast = simulate(leg, t, pw_q, pw_h, fatigue=fatigue)
    ref = simulate(leg, t, pw_q, pw_h, fatigue=fatigue, method="reference")
    assert np.abs(fast.theta_deg - ref.theta_deg).max() <= 0.05
    assert np.abs(fast.theta_deg - 90).max() > 5  # the protocol moved the leg


def test_grid_lines_up_with_samples_pulses_and_calcium_phases():
    leg = load_subject("S6L")
    t = np.round(np.arange(0, 1.0 + 1e-9, 0.01), 10)
    g = make_grid(leg, t)  # 20 Hz, 10 ms samples: every boundary a multiple of 10 ms, as the paper's grid
    np.testing.assert_allclose(g.h_s, 0.01, rtol=1e-12)
    assert g.n_pulses == 20 and list(g.sample_step[:3]) == [0, 1, 2]
    assert np.all(make_grid(leg, t, max_substep_s=0.004).h_s == pytest.approx(0.01 / 3))
    odd = replace(leg, frequency_hz=33.3)  # the period (30.03 ms) shares no step with tau_c, tau_r, samples
    g = make_grid(odd, t)
    k = np.arange(34)
    marks = np.concatenate([t, k / 33.3, k / 33.3 + 0.020, k / 33.3 + 0.030])
    marks = marks[marks <= 1.0 + 1e-9]
    on_grid = np.abs(g.t_s[None, :] - marks[:, None]).min(axis=1)
    assert on_grid.max() < 1e-9 and g.h_s.max() <= 0.01 + 1e-12
    np.testing.assert_allclose(g.pulse_t_s, k[k / 33.3 < 1.0] / 33.3, atol=1e-9)
    g = make_grid(leg, [0.0, 1 / 3])  # a sampling interval that is no whole number of ns is not refused
    assert g.t_s[-1] == pytest.approx(1 / 3, abs=1e-9) and g.h_s.max() <= 0.01


@pytest.mark.parametrize("frequency_hz", [20.0, 25.0, 33.3, 50.0])
def test_any_frequency_fast_path_matches_reference(frequency_hz, rng):
    leg = replace(load_subject("S7L"), frequency_hz=frequency_hz)
    t, pw_q, pw_h = random_protocol(rng, duration_s=4.0)
    fast = simulate(leg, t, pw_q, pw_h, fatigue=True)
    ref = simulate(leg, t, pw_q, pw_h, fatigue=True, method="reference")
    assert np.abs(fast.theta_deg - ref.theta_deg).max() <= 0.05
    assert np.abs(fast.theta_deg - 90).max() > 5


def test_step_api_at_an_odd_frequency_continues_like_one_simulation():
    leg = replace(load_subject("S6L"), frequency_hz=33.3)
    stepper = Stepper(leg, control_dt_s=0.05)
    cmds = [300.0] * 12 + [0.0] * 8
    angles = [stepper.state.theta_deg] + [stepper.step(q).theta_deg for q in cmds]
    t = np.round(np.arange(0, 0.05 * len(cmds) + 1e-9, 0.05), 10)
    whole = simulate(leg, t, np.array(cmds + [0.0]))
    np.testing.assert_allclose(angles, whole.theta_deg, atol=1e-9)


def test_step_api_continues_like_one_simulation():
    leg = load_subject("S7L")
    cmds = [(300, 0)] * 20 + [(0, 250)] * 10 + [(150, 100)] * 10 + [(0, 0)] * 10
    stepper = Stepper(leg, control_dt_s=0.05, fatigue=True)
    angles = [stepper.state.theta_deg]
    for q, h in cmds:
        angles.append(stepper.step(q, h).theta_deg)
    t = np.round(np.arange(0, 0.05 * len(cmds) + 1e-9, 0.05), 10)
    pw_q = np.array([c[0] for c in cmds] + [0.0])
    pw_h = np.array([c[1] for c in cmds] + [0.0])
    whole = simulate(leg, t, pw_q, pw_h, fatigue=True)
    np.testing.assert_allclose(angles, whole.theta_deg, atol=1e-9)
    # two halves chained through final_state give the same trajectory
    first = simulate(leg, t[:21], pw_q[:21], pw_h[:21], fatigue=True)
    second = simulate(leg, t[20:], pw_q[20:], pw_h[20:], fatigue=True, state=first.final_state)
    np.testing.assert_allclose(second.theta_deg, whole.theta_deg[20:], atol=1e-9)


def test_stepper_clips_to_pw_max():
    leg = load_subject("S6L")
    a, b = Stepper(leg), Stepper(leg)
    for _ in range(10):
        a.step(1e9, -5)
        b.step(420, 0)
    np.testing.assert_array_equal(a.state.x, b.state.x)
    assert a.state.alpha[0] == b.state.alpha[0] and a.state.alpha[1] == 0.0


def test_batch_matches_single_runs(rng):
    legs = [load_subject(s) for s in SUBJECTS]
    n_pulses = 60  # 3 s at 20 Hz
    pq = np.round(rng.uniform(0, 420, (5, n_pulses)))
    ph = np.round(rng.uniform(0, 200, (5, n_pulses)))
    batch = simulate_batch(legs, 3.0, pq, ph, fatigue=True)
    t = np.round(np.arange(0, 3.0 + 1e-9, 0.01), 10)
    for b, leg in enumerate(legs):
        idx = np.minimum((t / 0.05 + 1e-9).astype(int), n_pulses - 1)
        single = simulate(leg, t, pq[b, idx], ph[b, idx], fatigue=True)
        np.testing.assert_allclose(batch.theta_deg[b], single.theta_deg, atol=1e-9)
        np.testing.assert_allclose(batch.fq_n[b], single.fq_n, atol=1e-7)


def test_api_refuses_unsafe_pw():
    leg = load_subject("S6L")
    t = np.arange(0, 1.001, 0.01)
    for bad in (np.full_like(t, 421.0), np.full_like(t, -1.0), np.full_like(t, np.nan)):
        with pytest.raises(ValueError):
            simulate(leg, t, bad)
    with pytest.raises(ValueError):
        simulate_batch(leg, 1.0, np.full((2, 20), 500.0))


def test_recorded_pw_is_taken_as_recorded_only_when_asked():
    leg = load_subject("S6L")
    t = np.arange(0, 2.001, 0.01)
    with pytest.raises(ValueError, match="exceeds PW_max = 420 us"):
        simulate(leg, t, np.full_like(t, 500.0))
    with pytest.raises(ValueError, match="exceeds the recording limit = 1000 us"):
        simulate(leg, t, np.full_like(t, 1001.0), recorded_pw=True)
    at_420 = simulate(leg, t, np.full_like(t, 420.0))
    at_500 = simulate(leg, t, np.full_like(t, 500.0), recorded_pw=True)
    assert at_500.recorded_pw and not at_420.recorded_pw
    assert at_500.alpha_q.max() > at_420.alpha_q.max() and at_500.theta_deg.min() < at_420.theta_deg.min() - 0.2


def test_cli_takes_a_recordings_pw_as_recorded_and_says_so(tmp_path, capsys):
    t = np.round(np.arange(0, 1.001, 0.01), 10)
    src = tmp_path / "rec.csv"
    write_protocol(src, t, np.where(t < 0.5, 500.0, 0.0), knee_angle_deg=90 + 0 * t,
                   metadata={"subject": "S6L", "frequency_hz": "25"}, recorded_pw=True)
    out = tmp_path / "sim.csv"
    assert main([str(src), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "PW up to 500 us" in err and "taken as recorded" in err
    sim = read_protocol(out, recording=True)
    assert sim.metadata["pw"].startswith("recorded") and sim.metadata["frequency_hz"] == "25"
    assert sim.pw_q_us.max() == 500.0 and sim.knee_angle_deg.min() < 80.0
    src.write_text(src.read_text().replace("# frequency_hz: 25", "# frequency_hz: 5"))
    from fes_gym.cli.common import run

    assert run(main, [str(src), "--out", str(tmp_path / "o.csv")], prog="sim") == 2
    assert "'frequency_hz' = 5: must be in [10, 100] Hz" in capsys.readouterr().err


def test_result_fields_are_in_spec_units():
    leg = load_subject("S6L")
    t = np.arange(0, 2.001, 0.01)
    r = simulate(leg, t, np.full_like(t, 300.0), np.full_like(t, 100.0))
    np.testing.assert_allclose(r.tq_nm, r.fq_n * 0.05)
    np.testing.assert_allclose(r.th_nm, r.fh_n * 0.03)
    assert r.theta_deg[0] == 90.0 and r.theta_deg.min() < 60.0
    assert 0 < r.alpha_q.max() <= 1 and r.alpha_h.max() < r.alpha_q.max()
    np.testing.assert_allclose(np.gradient(r.theta_deg, t)[50:150], r.dtheta_deg_s[50:150], rtol=0.05, atol=2.0)


def test_cli_writes_protocol_back(tmp_path):
    src = GOLDEN[0]
    out, png = tmp_path / "sim.csv", tmp_path / "sim.png"
    assert main([str(src), "--out", str(out), "--plot", str(png)]) == 0
    sim = read_protocol(out)
    gold = read_protocol(src)
    assert sim.metadata["subject"] == gold.metadata["subject"]
    assert sim.metadata["fatigue"].startswith("on") == gold.metadata["fatigue"].startswith("on")
    assert np.abs(sim.knee_angle_deg - gold.knee_angle_deg).max() < 0.1
    assert set(sim.forces_n) == {"quadriceps_force_n", "hamstrings_force_n"}
    assert png.stat().st_size > 10_000


BAD_FILES = {
    "no_header": ("0.00,0,0\n0.01,0,0\n", "no header row"),
    "unsorted": ("time_s,pw_quadriceps_us\n0.00,0\n0.02,0\n0.01,0\n", ":4:1 (time_s): time 0.01 s is not after"),
    "non_uniform": ("time_s,pw_quadriceps_us\n0.00,0\n0.01,0\n0.03,0\n", ":4:1 (time_s): step 0.02 s differs"),
    "nan": ("time_s,pw_quadriceps_us,pw_hamstrings_us\n0.00,0,0\n0.01,nan,0\n",
            ":3:2 (pw_quadriceps_us): 'nan' is not a finite"),
    "negative_pw": ("time_s,pw_quadriceps_us,pw_hamstrings_us\n0.00,0,0\n0.01,0,-5\n",
                    ":3:3 (pw_hamstrings_us): negative pulse width"),
    "pw_above_max": ("# subject: S6L\ntime_s,pw_quadriceps_us\n0.00,0\n0.01,421\n",
                     ":4:2 (pw_quadriceps_us): pulse width 421 us exceeds PW_max = 420 us"),
    "unknown_column": ("time_s,pw_quadriceps_us,stim_freq\n0.00,0,20\n0.01,0,20\n", ":1:3: unknown column 'stim_freq'"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_cli_bad_file_exit_2_one_line_no_output(case, tmp_path, capsys):
    from fes_gym.cli.common import run

    text, expected = BAD_FILES[case]
    src = tmp_path / f"{case}.csv"
    src.write_text(text)
    out = tmp_path / "out.csv"
    assert run(main, [str(src), "--subject", "S6L", "--out", str(out)], prog="sim") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(src) in err and expected in err
    assert not out.exists() and list(tmp_path.iterdir()) == [src]


@pytest.mark.slow
def test_cli_process_exit_code_and_usage_errors(tmp_path):
    src = tmp_path / "p.csv"
    src.write_text("time_s,pw_quadriceps_us\n0.00,0\n0.01,500\n")
    cmd = [sys.executable, "-m", "fes_gym.simulate", str(src), "--subject", "S6L", "--out", str(tmp_path / "o.csv")]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().count("\n") == 0 and "exceeds PW_max" in done.stderr
    src.write_text("time_s,pw_quadriceps_us\n0.00,0\n0.01,300\n")
    cmd = cmd[:4] + ["--subject", "S99X", "--out", str(tmp_path / "o.csv")]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 2 and "unknown subject 'S99X'" in done.stderr and "S6L" in done.stderr
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("target, expected",
                         [("missing/o.csv", "does not exist"), (".", "is a folder, not a file name")])
def test_cli_refuses_unusable_output_before_simulating(target, expected, tmp_path, capsys, monkeypatch):
    from fes_gym.cli.common import run

    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.csv").write_text("time_s,pw_quadriceps_us\n0.00,0\n0.01,300\n")
    assert run(main, ["p.csv", "--subject", "S6L", "--out", target], prog="sim") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv"]


@pytest.mark.slow
def test_the_package_exports_the_verbs_and_the_cli_runs_without_warnings(tmp_path):
    assert fes_gym.simulate is simulate and fes_gym.Stepper is Stepper and fes_gym.simulate_batch is simulate_batch
    assert "fes_gym.simulate" not in sys.modules  # no library module imports the command line
    cmd = [sys.executable, "-W", "error::RuntimeWarning", "-m", "fes_gym.simulate", str(GOLDEN[0]),
           "--out", str(tmp_path / "o.csv")]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0 and "Warning" not in done.stderr and (tmp_path / "o.csv").exists()
