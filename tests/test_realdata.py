"""fes_gym.realdata on a tiny synthetic session: logs in the EMA layout, made here by the simulator."""

import json
import subprocess
import sys
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.io

from fes_gym.datasets import ema
from fes_gym.identify import template_values
from fes_gym.realdata.report import against_updated_hammerstein
from fes_gym.realdata.session import (
    MIN_RECRUITMENT,
    Model,
    never_moving,
    quadriceps_charge_mc,
    quadriceps_current_ma,
    refit_state,
    score,
    skip_reason,
    trend_capacity,
)
from fes_gym.simulator import nominal_frame, simulate
from fes_gym.subjects import load_subject

LEG = replace(load_subject("S6L"), frequency_hz=50.0)
CAPACITY = {"rc-quadriceps": 1.0, "openloop": 0.75, "pid": 0.55}  # the leg tires through the session


def write_log(path, t_s, pw_q_us, capacity, rng, current_ma=32.0):
    """Simulate the leg (quadriceps Fcm x capacity, its curve at 32 mA moved by the charge at another current)
    and store it as the lab logs it: pitch at 200 Hz after a placeholder row, the command and the current
    (one value, or one per command) at 100 Hz."""
    leg = LEG.with_fcm(LEG.quadriceps.fcm_n * capacity)
    leg = replace(leg, quadriceps=replace(leg.quadriceps, current_ma=32.0))
    current = np.broadcast_to(np.asarray(current_ma, float), t_s.shape)
    t_fine = np.round(np.arange(0.0, t_s[-1] + 1e-9, 0.005), 6)
    at_command = np.minimum(np.round(t_fine / 0.01).astype(int), pw_q_us.size - 1)
    theta = (simulate(leg, t_fine, pw_q_us[at_command], currents_ma={"quadriceps": current[at_command]}).theta_deg
             + rng.normal(0.0, 0.03, t_fine.size))
    t_log = t_fine + 0.8  # the lab's clock starts before the IMU's first sample
    angle = np.vstack([np.r_[0.0, 90.0 - theta], np.zeros(t_fine.size + 1), np.r_[0.0, t_log]])
    stim = np.vstack([current, np.zeros(t_s.size), pw_q_us, np.zeros(t_s.size), t_s + 0.8])
    scipy.io.savemat(path, {"angle_err_lists": angle, "stim_lists": stim})


def session(folder, rng, as_they_come=False):
    """Recruitment curves, then two trials; ``as_they_come``: the first of them changes its current from 32 to
    34 mA halfway, and between them come a trial with no pulse and one too short to diagnose."""
    t_rc = np.round(np.arange(0.0, 24.0, 0.01), 6)
    phase = t_rc % 6.0
    level = 100.0 + 100.0 * (t_rc // 6.0)  # plateaus 100 ... 400 us, 1 s up, 1 s hold, 1 s down, 3 s rest
    ramp = np.clip(np.minimum(phase - 0.5, 3.5 - phase), 0.0, 1.0) * level
    write_log(folder / "2019-07-02_093734_rc-quadriceps.mat", t_rc, np.round(ramp), CAPACITY["rc-quadriceps"], rng)
    t = np.round(np.arange(0.0, 12.0, 0.01), 6)
    bursts = np.where((t % 3.0 > 1.0) & (t % 3.0 < 2.0), 300.0, 0.0)
    write_log(folder / "2019-07-02_094000_openloop.mat", t, bursts, CAPACITY["openloop"], rng,
              np.where(t < 6.0, 32.0, 34.0) if as_they_come else 32.0)
    if as_they_come:
        write_log(folder / "2019-07-02_094200_openloop.mat", t, 0.0 * bursts, CAPACITY["openloop"], rng)
        short = t[:200]
        write_log(folder / "2019-07-02_094300_pid.mat", short, np.where(short > 1.0, 300.0, 0.0), CAPACITY["pid"], rng)
    write_log(folder / "2019-07-02_094500_pid.mat", t, bursts, CAPACITY["pid"], rng)


def test_trend_falls_with_charge_and_follows_the_current():
    assert trend_capacity([], 10.0, 32.0) == 1.0
    assert trend_capacity([(0.0, 32.0, 0.8)], 50.0, 32.0) == 0.8
    history = [(q, 32.0, float(np.exp(-q / 100.0))) for q in (0.0, 50.0, 100.0)]
    assert trend_capacity(history, 150.0, 32.0) == pytest.approx(np.exp(-1.5), rel=1e-3)
    assert trend_capacity(history, 1000.0, 32.0) == pytest.approx(np.exp(-1.0) / 2.0)  # no further than 2x
    rising = [(0.0, 32.0, 0.5), (50.0, 32.0, 0.7), (100.0, 32.0, 0.9)]
    assert trend_capacity(rising, 150.0, 32.0) == pytest.approx(0.7, rel=0.05)  # no recovery: slope held at 0
    by_current = [(0.0, 32.0, 0.8), (10.0, 28.0, 0.4), (20.0, 32.0, 0.8), (30.0, 28.0, 0.4)]
    assert trend_capacity(by_current, 40.0, 28.0) < 0.5 < trend_capacity(by_current, 40.0, 32.0)


def test_baselines_and_scores_on_one_log(tmp_path):
    rng = np.random.default_rng(3)
    t = np.round(np.arange(0.0, 6.0, 0.01), 6)
    write_log(tmp_path / "a_openloop.mat", t, np.where(t > 2.0, 300.0, 0.0), 1.0, rng)
    rec = ema.load(tmp_path / "a_openloop.mat")
    assert np.all(never_moving(rec) == pytest.approx(90.0, abs=0.05))
    on = rec.pw_q_us > 0
    # 300 us x 32 mA per pulse, 50 pulses per second: 0.48 mC/s
    assert quadriceps_charge_mc(rec) == pytest.approx(0.48 * on.sum() * 0.01, rel=0.02)
    assert score(rec.knee_angle_deg, rec) == 0.0
    rec.angle_gaps_s = [[3.0, 6.0]]  # samples in a reported gap are not scored
    wrong = rec.knee_angle_deg.copy()
    wrong[rec.t_s > 3.0] += 50.0
    assert score(wrong, rec) == pytest.approx(0.0, abs=1e-9)


def test_the_diagnosis_sees_the_model_in_force(tmp_path):
    rng = np.random.default_rng(5)
    t = np.round(np.arange(0.0, 6.0, 0.01), 6)
    write_log(tmp_path / "a_openloop.mat", t, np.where((t > 1.0) & (t < 4.0), 350.0, 0.0), 0.8, rng)
    rec = ema.load(tmp_path / "a_openloop.mat")
    values = {**template_values(LEG), "quadriceps.delay_s": 0.06, "sensor_offset_deg": 1.5}
    ident = SimpleNamespace(leg=LEG, values=values, reference_current_ma={"quadriceps": 32.0, "hamstrings": None})
    model = Model(ident)
    in_force, pw_q, pw_h, raw = model.for_diagnosis(rec, 0.7)
    assert in_force.quadriceps.delay_s == 0.06 and in_force.sensor_offset_deg == 1.5  # diagnose takes them off
    leg, t_frame, pw_q, pw_h, measured = nominal_frame(in_force, rec.t_s, pw_q, pw_h, raw)
    assert rec.t_s.size - t_frame.size == 6  # the last 60 ms have nothing measured in the frame
    nominal = simulate(leg, t_frame, pw_q, pw_h).theta_deg
    forecast = model.angle(rec, 0.7)
    later = t_frame + 0.06
    np.testing.assert_allclose(nominal, np.interp(later, rec.t_s, forecast) - 1.5, atol=1e-6)
    np.testing.assert_allclose(measured, np.interp(later, rec.t_s, rec.knee_angle_deg) - 1.5)
    assert leg.quadriceps.fcm_n == pytest.approx(0.7 * LEG.quadriceps.fcm_n)
    # Eq. 3 at the largest pulse (350 us of 420 us, c2 = 8, c3 = 0.5): 0.93, enough to teach a capacity
    assert model.peak_recruitment(rec) == pytest.approx(1.0 / (1.0 + np.exp(8.0 * (0.5 - 350.0 / 420.0))), rel=1e-6)
    rec.pw_q_us = np.minimum(rec.pw_q_us, 60.0)
    assert model.peak_recruitment(rec) < MIN_RECRUITMENT  # 60 us barely recruits: its capacity is not taught


def test_a_trial_teaches_its_capacity_and_delay_together(tmp_path):
    """A trial whose leg responds 80 ms after its pulses at 0.7 of the capacity: the two-parameter refit finds both,
    from the model's identified 0 ms and full capacity; the walk carries the delay as a constant (a median)."""
    rng = np.random.default_rng(8)
    t = np.round(np.arange(0.0, 8.0, 0.01), 6)
    write_log(tmp_path / "a_openloop.mat", t, np.where((t % 2.0 > 0.5) & (t % 2.0 < 1.2), 350.0, 0.0), 1.0, rng)
    rec = ema.load(tmp_path / "a_openloop.mat")
    reference = {"quadriceps": 32.0, "hamstrings": None}
    truth = Model(SimpleNamespace(leg=LEG, values={**template_values(LEG), "quadriceps.delay_s": 0.08},
                                  reference_current_ma=reference))
    rec.knee_angle_deg = truth.angle(rec, 0.7)
    model = Model(SimpleNamespace(leg=LEG, values=template_values(LEG), reference_current_ma=reference))
    capacity, delay_s, nrmsd_pct = refit_state(model, rec, 1.0)
    assert capacity == pytest.approx(0.7, rel=0.02) and delay_s == pytest.approx(0.08, abs=0.005) and nrmsd_pct < 0.5
    from fes_gym.realdata.session import Walk
    walk = Walk(charge_mc=0.0)
    assert walk.forecast_delay_s() is None  # before any trial taught one: the identified delay
    for d in (0.08, 0.20, 0.09):
        walk.learn(32.0, {"forecast": 0.7}, {"forecast": d})
    assert walk.forecast_delay_s() == pytest.approx(0.09)  # the median: one odd trial does not move it
    walk.learn(32.0, {"forecast": float("nan")}, {"forecast": 0.05})  # a failed refit teaches nothing
    assert len(walk.delays_s["forecast"]) == 3


def test_trials_the_diagnosis_refuses_are_skipped(tmp_path):
    rng = np.random.default_rng(4)
    t = np.round(np.arange(0.0, 6.0, 0.01), 6)
    write_log(tmp_path / "a_openloop.mat", t, 0.0 * t, 1.0, rng)
    write_log(tmp_path / "b_pid.mat", t[:65], np.where(t[:65] > 0.2, 300.0, 0.0), 1.0, rng)  # 0.65 s
    write_log(tmp_path / "c_pid.mat", t, np.where(t > 2.0, 300.0, 0.0), 1.0, rng)
    none, short, good = (ema.load(tmp_path / n) for n in ("a_openloop.mat", "b_pid.mat", "c_pid.mat"))
    assert "no pulse delivered" in skip_reason(none)
    assert "need at least 3 s" in skip_reason(short)
    assert skip_reason(good) is None


def test_a_current_that_changes_within_a_trial_is_kept(tmp_path):
    rng = np.random.default_rng(6)
    t = np.round(np.arange(0.0, 8.0, 0.01), 6)
    pw = np.where((t % 4.0 > 1.0) & (t % 4.0 < 3.0), 300.0, 0.0)
    write_log(tmp_path / "a_openloop.mat", t, pw, 1.0, rng, np.where(t < 4.0, 32.0, 34.0))
    rec = ema.load(tmp_path / "a_openloop.mat")
    assert "changed during the trial" in rec.metadata["current_quadriceps_ma"]
    on = rec.pw_q_us > 0
    assert set(np.unique(rec.current_ma["quadriceps"][on])) == {32.0, 34.0}
    # 300 us per pulse, 50 pulses per second, the same time at 32 and at 34 mA
    assert quadriceps_charge_mc(rec) == pytest.approx(300e-6 * 50 * 33.0 * on.sum() * 0.01, rel=0.02)
    assert 32.0 < quadriceps_current_ma(rec) < 34.0
    reference = {"quadriceps": 32.0, "hamstrings": None}
    model = Model(SimpleNamespace(leg=LEG, values=template_values(LEG), reference_current_ma=reference))
    at_32 = replace(LEG, quadriceps=replace(LEG.quadriceps, current_ma=32.0))
    truth = simulate(at_32, rec.t_s, rec.pw_q_us, currents_ma={"quadriceps": rec.current_ma["quadriceps"]})
    np.testing.assert_allclose(model.angle(rec), truth.theta_deg, atol=1e-12)
    assert np.max(np.abs(model.angle(rec) - simulate(at_32, rec.t_s, rec.pw_q_us).theta_deg)) > 0.3
    assert model.peak_recruitment(rec) > float(at_32.quadriceps.c1 / (1.0 + np.exp(8.0 * (0.5 - 300.0 / 420.0))))


def test_no_trial_without_a_current_breaks_the_trend():
    """A trial with no known current (None) or none delivered leaves the current term out, never a NaN."""
    history = [(0.0, 32.0, 0.9), (50.0, None, 0.8), (100.0, 34.0, 0.7)]
    for current in (32.0, 34.0, None, 0.0):
        assert np.isfinite(trend_capacity(history, 150.0, current))
    assert trend_capacity(history[:2], 100.0, None) < 0.9  # the charge term still falls


def test_the_summary_says_whether_the_forecast_beats_the_updated_hammerstein():
    rows = [{"trial": f"t{k}", "forecast_nrmsd_pct": f, "hammerstein_updated_nrmsd_pct": h}
            for k, (f, h) in enumerate([(8.0, 10.0), (9.0, 12.0), (12.0, 10.0)])]
    verdict = against_updated_hammerstein(rows)
    assert verdict["median_ratio"] == 0.8 and verdict["beats"] and "beats" in verdict["words"]
    rows[0]["forecast_nrmsd_pct"] = 11.0
    verdict = against_updated_hammerstein(rows)
    assert verdict["median_ratio"] == 1.1 and not verdict["beats"] and "does NOT beat" in verdict["words"]


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fes_gym.realdata", *map(str, args)], capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_session_end_to_end(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    session(logs, np.random.default_rng(7), as_they_come=True)
    out = tmp_path / "out"
    done = run_cli(logs, "--out", out)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "trial 4/4" in done.stderr  # progress
    doc = json.loads((out / "session.json").read_text())
    assert doc["identified_on"] == ["2019-07-02_093734_rc-quadriceps"]
    rows = doc["trials"]
    assert [r["trial"] for r in rows] == ["2019-07-02_094000_openloop", "2019-07-02_094500_pid"]
    keys = {"trial", "forecast_nrmsd_pct", "never_moving_nrmsd_pct", "no_update_nrmsd_pct", "seed_remedy_nrmsd_pct",
            "hammerstein_nrmsd_pct", "hammerstein_updated_nrmsd_pct", "effects", "heldout_nominal_nrmsd_pct",
            "heldout_corrected_nrmsd_pct"}
    assert keys <= set(rows[0])
    assert [s["trial"] for s in doc["skipped"]] == ["2019-07-02_094200_openloop", "2019-07-02_094300_pid"]
    assert "no pulse" in doc["skipped"][0]["reason"] and "need at least 3 s" in doc["skipped"][1]["reason"]
    assert doc["summary"]["walked"] == 2 and doc["summary"]["skipped"] == 2
    assert doc["joint_account"]["chosen_form"] is None and "needs 4" in doc["joint_account"]["why"]  # 2 trials
    first, second = rows
    assert first["current_changes_within_trial"] and 32.0 < first["quadriceps_current_ma"] < 34.0
    assert second["quadriceps_current_ma"] == 32.0 and not second["current_changes_within_trial"]
    # the updated Hammerstein carries the gain the first trial taught it; the one never updated does not
    assert second["hammerstein_forecast_gain_factor"] == pytest.approx(first["hammerstein_in_sample_gain_factor"])
    assert first["hammerstein_in_sample_gain_factor"] < 0.9
    assert second["hammerstein_updated_nrmsd_pct"] < second["hammerstein_nrmsd_pct"]
    assert doc["summary"]["against_updated_hammerstein"]["median_ratio"] > 0
    for effect in (e for r in rows for e in r["effects"] if e["effect"] != "none"):
        assert set(effect["ranges"]) == set(effect["intervals"]) and effect["ranges"]
        for name, (lo, hi) in effect["ranges"].items():
            assert lo <= effect["parameters"][name] <= hi
            if effect["intervals"][name] is not None:
                assert effect["intervals"][name][0] <= effect["parameters"][name] + 1e-3
                assert effect["intervals"][name][1] >= effect["parameters"][name] - 1e-3
    # the leg lost capacity: each trial's own refit says so, and the second forecast carries the first's loss
    assert first["in_sample_capacity_factor"] == pytest.approx(0.75, abs=0.08)
    assert second["in_sample_capacity_factor"] == pytest.approx(0.55, abs=0.08)
    assert second["forecast_capacity_factor"] == pytest.approx(first["in_sample_capacity_factor"], rel=1e-3)
    assert second["forecast_nrmsd_pct"] < second["no_update_nrmsd_pct"]
    assert second["forecast_nrmsd_pct"] < second["never_moving_nrmsd_pct"]
    assert first["effects"][0]["effect"] != "none"  # a 25 % capacity loss is found
    assert all(r[k] is not None for r in rows for k in keys)
    assert doc["identification"]["nrmsd_pct"] < 5.0 and doc["identification"]["hammerstein_nrmsd_pct"] < 20.0
    readme = (out / "README.md").read_text()
    assert "python -m fes_gym.realdata" in readme and "2019-07-02_094500_pid" in readme and "## Targets" in readme
    assert "Hammerstein updated" in readme and "2019-07-02_094200_openloop: no pulse" in readme
    held = {t["target"]: t["holds"] for t in doc["summary"]["targets"]}
    assert held["identification NRMSD <= 4 % on every recruitment-curve trial"] == (
        max(doc["identification"]["per_recording"].values()) <= 4.0)
    assert "a session of 16 trials in <= 5 min: <= 18.8 s a trial" in held and "forecast median NRMSD <= 10 %" in held
    assert all((out / "trials" / f"{r['trial']}.png").stat().st_size > 0 for r in rows)  # one figure per walked trial
    assert (out / "session.png").stat().st_size > 0 and "`session.png`" in readme
    assert json.loads((out / "identify.json").read_text())["parameters"]
    _check_ding_column(out, doc, readme)


def _check_ding_column(out, doc, readme):
    """Ding's muscle model, identified on the same curves and carried by the same rule, is the third forecast."""
    first, second = rows = doc["trials"]
    ding = json.loads((out / "identify_ding.json").read_text())
    assert ding["muscle_model"] == "ding" and "quadriceps.a_scale_n_per_s" in ding["parameters"]
    assert doc["identification"]["ding_nrmsd_pct"] < 10.0
    assert all(r["ding_updated_nrmsd_pct"] is not None for r in rows)
    assert second["ding_forecast_capacity_factor"] == pytest.approx(first["ding_in_sample_capacity_factor"], rel=1e-3)
    assert first["ding_in_sample_capacity_factor"] < 0.95  # Ding too sees the leg tire
    models = doc["summary"]["muscle_models"]
    assert set(models["median_nrmsd_pct"]) == {"huxley (the paper's)", "ding", "hammerstein (black box)"}
    assert sum(models["best_on_trials"].values()) == 2 and models["best"] in models["median_nrmsd_pct"]
    assert "## Which muscle model forecasts this leg" in readme and "Ding updated" in readme


@pytest.mark.slow
@pytest.mark.parametrize("names, words", [
    ([], "no .mat logs in this folder"),
    (["2019-07-02_094000_openloop.mat"], "does not open with a recruitment-curve trial"),
    (["2019-07-02_093734_rc-quadriceps.mat"], "only recruitment-curve trials"),
])
def test_sessions_that_cannot_be_walked(tmp_path, names, words):
    rng = np.random.default_rng(1)
    t = np.round(np.arange(0.0, 3.0, 0.01), 6)
    for name in names:
        write_log(tmp_path / name, t, np.where(t > 1.0, 200.0, 0.0), 1.0, rng)
    done = run_cli(tmp_path, "--out", tmp_path / "out")
    assert done.returncode == 2 and words in done.stderr, done.stderr
    assert done.stderr.strip().count("\n") == 0 and not (tmp_path / "out").exists()


def test_a_folder_typo_and_a_bad_template_are_one_line_before_any_work(tmp_path, capsys):
    from fes_gym.cli.common import run
    from fes_gym.realdata.session import main

    assert run(main, [str(tmp_path / "lucs"), "--out", str(tmp_path / "out")], prog="realdata") == 2
    assert capsys.readouterr().err.strip().endswith("lucs: no such folder")
    assert run(main, [str(tmp_path), "--out", str(tmp_path / "out"), "--template", "S99"], prog="realdata") == 2
    err = capsys.readouterr().err
    assert "unknown subject 'S99'" in err and err.count("\n") == 1 and not (tmp_path / "out").exists()


def test_the_free_swing_target_is_the_median_error_of_frequency_and_damping():
    from fes_gym.realdata.report import _swings_target

    def swing(hz, zeta):
        return {"measured_hz": 1.0, "measured_damping_ratio": 0.1, "model_hz": hz, "model_damping_ratio": zeta}

    held = _swings_target([swing(1.05, 0.108), swing(0.92, 0.095), swing(1.5, 0.2)])
    assert held["holds"] and "median absolute error 8 % (frequency), 8 % (damping) over 3 swings" in held["measured"]
    assert not _swings_target([swing(1.05, 0.2), swing(1.0, 0.13)])["holds"]  # damping 50 % off at the median
    assert _swings_target([]) == {"target": _swings_target([])["target"], "measured": "no free swing found",
                                  "holds": False}


def test_the_swings_amplitude_trend_is_a_power_of_the_amplitude_and_said_in_words():
    from fes_gym.realdata.report import swings_md
    from fes_gym.swings import amplitude_trend

    def swing(amp, hz, zeta):
        return {"trial": "rc.mat", "t_start_s": 1.0, "kind": "release", "amplitude_deg": amp, "measured_hz": hz,
                "measured_damping_ratio": zeta, "model_hz": 0.96, "model_damping_ratio": 0.084}

    stiff_small = [swing(a, 1.2 * a**-0.1, 0.12 * a**-0.2) for a in (0.5, 2.0, 8.0, 20.0)]
    trend = amplitude_trend(stiff_small)
    assert trend["swings"] == 4 and trend["amplitude_range_deg"] == [0.5, 20.0]
    assert abs(trend["measured_hz_exponent"] + 0.1) < 1e-3
    assert abs(trend["measured_damping_ratio_exponent"] + 0.2) < 1e-3
    assert trend["model_hz_exponent"] == 0.0
    text = "\n".join(swings_md(stiff_small, trend))
    assert "amplitude^-0.10" in text and "holds the large swings, not the small ones" in text
    assert amplitude_trend(stiff_small[:2]) is None  # too few
    assert amplitude_trend([swing(a, 1.0, 0.1) for a in (2.0, 3.0, 5.0)]) is None  # amplitudes too alike
    linear = [swing(a, 0.96, 0.084) for a in (0.5, 2.0, 8.0)]
    text = "\n".join(swings_md(linear, amplitude_trend(linear)))
    assert "changes with the amplitude as the measured swings do" in text
