"""fes_gym.datasets.ema: the EMA lab's .mat logs as SPEC 5 recordings, on small logs written here in the same layout."""

import json
import subprocess
import sys
import tracemalloc
from dataclasses import replace

import numpy as np
import pytest
import scipy.io

from fes_gym.datasets import READERS, ema, reader
from fes_gym.grid import make_grid
from fes_gym.io import read_protocol
from fes_gym.subjects import load_subject


def lab_log(duration_s=4.0, pw_quad_us=300.0, stale_deg=2.0, gap=(2.0, 2.2), frozen=(3.0, 3.1), rate_hz=100.0):
    """A log in the lab's layout: placeholder row, a stale leading value, one angle gap, one frozen stretch,
    pitch = 10 t deg (so interpolation is exact), quadriceps current on in [1, 2) s with PW 200 us logged
    (but not delivered) outside it."""
    t = np.round(np.arange(0.75, duration_s, 0.005), 6)
    pitch = 10.0 * t
    pitch[t < 0.8] = stale_deg  # the previous trial's last value, then a jump
    pitch[(t >= frozen[0]) & (t <= frozen[1])] = 10.0 * frozen[0]
    keep = ~((t > gap[0]) & (t < gap[1]))
    t, pitch = t[keep], pitch[keep]
    angle = np.vstack([np.concatenate(([0.0], pitch)), np.zeros(t.size + 1), np.concatenate(([0.0], t))])
    ts = np.round(np.arange(0.0, duration_s + 0.05, 1.0 / rate_hz), 6)
    on = (ts >= 1.0) & (ts < 2.0)
    stim = np.vstack([np.where(on, 32.0, 0.0), np.zeros_like(ts), np.where(on, pw_quad_us, 200.0),
                      np.zeros_like(ts), ts])
    gui = np.zeros((18, 3))
    gui[2] = [0, 1, 4]
    return {"angle_err_lists": angle, "stim_lists": stim, "gui_lists": gui}


def save(tmp_path, log, name="2019-07-02_093734_rc-quadriceps.mat"):
    path = tmp_path / name
    scipy.io.savemat(path, log)
    return path


def test_registry_names_the_reader():
    assert READERS["ema"] == "fes_gym.datasets.ema" and reader("ema") is ema.load
    with pytest.raises(ValueError, match="unknown log format 'xyz'"):
        reader("xyz")


def test_angle_quirks_are_handled_and_said(tmp_path):
    rec = ema.load(save(tmp_path, lab_log()))
    origin = float(rec.metadata["log_time_origin_s"])
    assert origin == pytest.approx(0.8)  # placeholder and the stale value (t < 0.8) dropped
    np.testing.assert_allclose(np.diff(rec.t_s), 0.01, atol=1e-9)
    assert rec.t_s[0] == 0.0
    measured = rec.angle_measured()
    np.testing.assert_allclose(rec.knee_angle_deg[measured], 90.0 - 10.0 * (rec.t_s[measured] + origin), atol=1e-6)
    gap_starts = [round(a + origin, 3) for a, _ in rec.angle_gaps_s]
    assert gap_starts == [2.0, 3.0]  # the hole in the log, and the frozen stretch once its repeats are dropped
    assert json.loads(rec.metadata["angle_gaps_s"]) == [[round(a, 3), round(b, 3)] for a, b in rec.angle_gaps_s]
    assert [round(a + origin, 3) for a, _ in rec.frozen_s] == [3.0]
    assert not measured[np.abs(rec.t_s + origin - 2.1) < 0.005].any()
    notes = rec.metadata["notes"]
    for words in ("placeholder", "previous trial's last value", "frozen", "not delivered"):
        assert words in notes
    assert rec.metadata["angle_convention"].startswith("knee_angle_deg = 90 - ")


def test_pw_is_delivered_only_with_current_and_held_per_pulse(tmp_path):
    rec = ema.load(save(tmp_path, lab_log()))
    t_log = rec.t_s + float(rec.metadata["log_time_origin_s"])
    on = (t_log >= 1.0 + 1e-6) & (t_log < 2.0 - 0.02)
    assert np.all(rec.pw_q_us[on] == 300.0)
    assert np.all(rec.pw_q_us[(t_log < 1.0 - 0.02) | (t_log > 2.02)] == 0.0)  # 200 us logged at 0 mA: not delivered
    assert np.all(rec.pw_h_us == 0.0)
    assert rec.metadata["current_quadriceps_ma"] == "32" and rec.metadata["current_hamstrings_ma"] == "0"
    assert rec.metadata["frequency_hz"] == "50" and rec.metadata["controller"] == "rc-quadriceps"


@pytest.mark.parametrize("frequency_hz", [50.0, 25.0])
def test_each_pulse_carries_the_command_at_its_time(frequency_hz):
    t = np.round(np.arange(0.0, 1.0, 0.01), 9)
    log_t = np.round(np.arange(0.0, 1.0, 0.007), 9)  # commands off the pulse grid
    log_pw = np.round(np.linspace(0.0, 400.0, log_t.size))
    pw = ema.pulse_pw_us(t, log_t, log_pw, np.ones_like(log_t), frequency_hz)
    t_pulse = np.arange(0.0, 0.995, 1.0 / frequency_hz)
    expected = log_pw[np.searchsorted(log_t, t_pulse + 1e-12, side="right") - 1]
    leg = replace(load_subject("S6L"), frequency_hz=frequency_hz)
    (delivered,) = make_grid(leg, t).pulse_commands(pw)  # what the simulator reads
    np.testing.assert_array_equal(delivered, expected[:delivered.size])
    changes = np.flatnonzero(np.diff(pw)) + 1
    pulses = t[changes] * frequency_hz
    assert np.allclose(pulses, np.round(pulses), atol=1e-6)  # PW changes only at pulses


def test_controller_kind_from_name_settings_or_lab_name(tmp_path):
    log = lab_log()
    assert ema.load(save(tmp_path, log, "2019-07-02_100319_pid.mat")).metadata["controller"] == "pid"
    by_settings = ema.load(save(tmp_path, log, "trial.mat")).metadata
    assert by_settings["controller"] == "rc-quadriceps" and by_settings["controller_source"] == "'gui_lists' mode"
    del log["gui_lists"]
    assert ema.load(save(tmp_path, log, "test_noCA_L_2_2019-07-02 10.mat")).metadata["controller"] == "pid-ilc"
    assert ema.load(save(tmp_path, log, "trial.mat")).metadata["controller"] == "unknown"


def test_tables_stored_the_other_way_round_and_no_stimulation(tmp_path):
    log = lab_log()
    log["stim_lists"][2] = 0.0
    log = {k: v.T for k, v in log.items()}
    rec = ema.load(save(tmp_path, log))
    assert rec.pw_q_us.max() == 0.0 and "no stimulation delivered" in rec.metadata["notes"]


def test_a_long_log_is_read_in_a_few_copies_of_the_tables_it_needs(tmp_path):
    """A noisy angle changes at every sample: its runs of one value are arrays, not a Python object per sample
    (17 x the angle table before), and a table the reader does not use (a closed-loop log's) is not loaded."""
    n = 200_000  # 1000 s at 200 Hz
    t = np.round(np.arange(n) * 0.005, 6)
    pitch = 45.0 + 10.0 * np.sin(t) + np.random.default_rng(1).normal(0.0, 0.01, n)
    angle = np.vstack([np.r_[0.0, pitch], np.zeros(n + 1), np.r_[0.0, t + 0.8]])
    ts = np.round(np.arange(0.0, t[-1], 0.01), 6)
    stim = np.vstack([np.full(ts.size, 32.0), np.zeros(ts.size), np.where(ts % 6.0 < 2.0, 300.0, 0.0),
                      np.zeros(ts.size), ts + 0.8])
    path = save(tmp_path, {"angle_err_lists": angle, "stim_lists": stim, "control_lists": np.zeros((10, n))})
    tracemalloc.start()
    try:
        rec = ema.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert rec.t_s.size == ts.size - 1 and peak < 6 * angle.nbytes  # 4.2 x


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fes_gym.datasets.ema", *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_command_writes_a_spec5_recording_and_reports_gaps(tmp_path):
    out = tmp_path / "rec.csv"
    done = run_cli(save(tmp_path, lab_log(pw_quad_us=500.0)), "--out", out, "--frequency-hz", "50")
    assert done.returncode == 0, done.stderr
    assert "angle gap of" in done.stderr and "2.00 s" not in done.stdout
    rec = read_protocol(out, recording=True)  # the lab's 500 us, taken as recorded and marked so
    assert rec.recorded_pw and rec.pw_q_us.max() == 500.0 and rec.knee_angle_deg is not None
    assert rec.metadata["frequency_hz"] == "50" and rec.metadata["source_file"].endswith("rc-quadriceps.mat")
    with pytest.raises(ValueError, match="exceeds"):
        read_protocol(out)  # never mistaken for a pattern to deliver
    assert len(json.loads(rec.metadata["angle_gaps_s"])) == 2


def _broken(key):
    log = lab_log()
    if key == "missing stim":
        del log["stim_lists"]
    elif key == "angle shape":
        log["angle_err_lists"] = np.zeros((4, 10))
    elif key == "empty trial":
        log["angle_err_lists"] = np.zeros((3, 0))
    elif key == "only placeholder":
        log["angle_err_lists"] = np.zeros((3, 2))
    elif key == "text":
        log["stim_lists"] = "abc"
    elif key == "pw above 1000":
        log["stim_lists"][2, 5] = 1200.0
    elif key == "negative current":
        log["stim_lists"][0, 7] = -1.0
    elif key == "nan pw":
        log["stim_lists"][3, 9] = np.nan
    return log


@pytest.mark.parametrize("key, words", [
    ("missing stim", "variable 'stim_lists' is missing"),
    ("angle shape", "variable 'angle_err_lists' has shape (4, 10)"),
    ("empty trial", "an empty trial"),
    ("only placeholder", "fewer than two"),
    ("text", "'stim_lists' is not a numeric table"),
    ("pw above 1000", "1200 us exceeds the 1000 us a recording may hold"),
    ("negative current", "current_quadriceps_ma, sample 8 = -1: must be in [0, 150] mA"),
    ("nan pw", "row 4 (pw_hamstrings_us), sample 10: not a finite number"),
])
@pytest.mark.slow
def test_bad_logs_give_one_line_exit_2_and_no_output(tmp_path, key, words):
    out = tmp_path / "rec.csv"
    done = run_cli(save(tmp_path, _broken(key)), "--out", out)
    assert done.returncode == 2 and words in done.stderr, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert not out.exists() and not list(tmp_path.glob(".rec.csv*"))


@pytest.mark.parametrize("args, words", [
    (["not_a_mat.mat"], "not a readable MATLAB .mat file"),
    (["absent.mat"], "no such file"),
    (["LOG", "--frequency-hz", "5"], "stimulation frequency_hz = 5: must be in [10, 100] Hz (SPEC 1)"),
])
@pytest.mark.slow
def test_bad_files_and_arguments(tmp_path, args, words):
    (tmp_path / "not_a_mat.mat").write_text("hello")
    log = save(tmp_path, lab_log())
    args = [str(log) if a == "LOG" else str(tmp_path / a) if a.endswith(".mat") else a for a in args]
    done = run_cli(*args, "--out", tmp_path / "rec.csv")
    assert done.returncode == 2 and words in done.stderr and done.stderr.count("\n") == 1, done.stderr
    assert not (tmp_path / "rec.csv").exists()
