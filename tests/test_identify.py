"""Identification (SPEC 7) on recordings simulated at 50 Hz from a known leg, seen through a noisy, offset sensor."""

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fes_gym.identify import PARAMETERS, at_bound, identify, main, model_angle, template_values, write_leg_toml
from fes_gym.io import Protocol, read_protocol, write_protocol
from fes_gym.model.equations import recruitment
from fes_gym.simulator import simulate
from fes_gym.subjects import load_subject

NOISE_DEG = 0.1
OFFSET_DEG = 1.5
DELAY_SAMPLES = {"quadriceps": 4, "hamstrings": 2}  # 40 and 20 ms at 100 Hz: whole pulse periods at 50 Hz


def true_leg():
    leg = replace(load_subject("S6L"), frequency_hz=50.0, static_torque_nm=8.0, viscosity_nms=0.35)
    return replace(leg, quadriceps=replace(leg.quadriceps, fcm_n=320.0, c2=10.0, c3=0.55, uc_per_s=12.0),
                   hamstrings=replace(leg.hamstrings, fcm_n=150.0, c2=12.0, c3=0.5, uc_per_s=18.0))


def ramps(plateaus_us, dt_s=0.01):
    """1 s rest, then per plateau 0.5 s up, 1 s hold, 0.5 s down, 1.5 s rest (a recruitment-curve trial)."""
    t = np.arange(0.0, 1.0 + 3.5 * len(plateaus_us), dt_s)
    pw = np.zeros_like(t)
    for k, level in enumerate(plateaus_us):
        u = t - 1.0 - 3.5 * k
        pw += level * np.clip(np.minimum(u / 0.5, (2.0 - u) / 0.5), 0.0, 1.0)
    return np.round(t, 6), np.round(pw)


def recorded(leg, muscle, rng, path="", plateaus=(150, 250, 350, 420), current_ma=30.0):
    """A recording of one muscle's ramps: the true delay, sensor offset and white noise."""
    t, pw = ramps(plateaus)
    n = DELAY_SAMPLES[muscle]
    late = np.concatenate([np.zeros(n), pw[:-n]])
    zero = np.zeros_like(t)
    pw_q, pw_h = (late, zero) if muscle == "quadriceps" else (zero, late)
    theta = simulate(leg, t, pw_q, pw_h, recorded_pw=True).theta_deg + OFFSET_DEG + rng.normal(0.0, NOISE_DEG, t.size)
    meta = {"frequency_hz": "50", f"current_{muscle}_ma": f"{current_ma:g}"}
    cmd_q, cmd_h = (pw, zero) if muscle == "quadriceps" else (zero, pw)
    return Protocol(t, cmd_q, cmd_h, theta, metadata=meta, path=path or f"{muscle}.csv")


@pytest.fixture(scope="module")
def session():
    rng = np.random.default_rng(7)
    leg = true_leg()
    recs = [recorded(leg, "quadriceps", rng), recorded(leg, "hamstrings", rng)]
    return leg, recs, identify(recs, "S6L")


def truth(leg):
    v = template_values(leg)
    v.update({"sensor_offset_deg": OFFSET_DEG, "quadriceps.delay_s": 0.04, "hamstrings.delay_s": 0.02})
    return v


@pytest.mark.slow
def test_recovers_the_leg_within_its_intervals(session):
    leg, _, res = session
    true = truth(leg)
    assert len(res.ci95) >= 10
    inside = [lo <= true[name] <= hi for name, (lo, hi) in res.ci95.items()]
    assert sum(inside) >= len(inside) - 1  # 95 % intervals: one of a dozen or so may miss
    for name, (lo, hi) in res.ci95.items():  # and none by more than its own width
        assert abs(true[name] - res.values[name]) < (hi - lo), (name, true[name], lo, hi)
    for name in ("static_torque_nm", "quadriceps.fcm_n", "quadriceps.c3", "hamstrings.c3"):
        assert name in res.ci95  # pinned by these recordings
        assert abs(res.values[name] - true[name]) < 0.05 * true[name]
    assert abs(res.sensor_offset_deg - OFFSET_DEG) < 0.05
    assert "inertia_kgm2" in res.fixed and "ratios" in res.fixed["inertia_kgm2"]
    assert all(res.values[n] == pytest.approx(true[n]) for n in res.fixed if n != "inertia_kgm2")


def test_nrmsd_is_the_noise(session):
    _, recs, res = session
    for name, rec in zip(res.per_recording_nrmsd_pct, recs):
        floor_pct = 100.0 * NOISE_DEG / np.ptp(rec.knee_angle_deg)
        assert floor_pct * 0.9 < res.per_recording_nrmsd_pct[name] < floor_pct * 1.1
    assert res.noise_floor_deg == pytest.approx(NOISE_DEG, rel=0.15)
    assert res.rest_rms_deg == pytest.approx(NOISE_DEG, rel=0.25)  # 1 s of rest per recording
    assert res.autocorrelation_factor < 1.5  # a right model leaves white residuals


def test_leg_file_loads_and_reproduces_the_fit(session, tmp_path):
    _, recs, res = session
    path = write_leg_toml(res, tmp_path / "fitted.toml")
    leg = load_subject(str(path))
    assert leg.frequency_hz == 50.0
    assert leg.quadriceps.c2 == res.values["quadriceps.c2"]
    assert leg.hamstrings.fcm_n == res.values["hamstrings.fcm_n"]
    assert leg.static_torque_nm == res.values["static_torque_nm"]
    again = model_angle(leg, res.values, recs[0], res.reference_current_ma)
    assert np.max(np.abs(again - res.model_deg[0])) < 1e-9
    assert np.max(np.abs(res.simulate(recs[1]) - res.model_deg[1])) < 1e-9
    stronger = replace(recs[0], metadata={**recs[0].metadata, "current_quadriceps_ma": "33"})
    assert res.leg_for(stronger).quadriceps.c3 == pytest.approx(res.leg.quadriceps.c3 * 30.0 / 33.0)
    assert np.mean(res.simulate(stronger)) < np.mean(res.model_deg[0]) - 1.0  # more charge, more extension
    doc = res.to_json()
    assert set(doc) >= {"recordings", "template", "parameters", "correlations", "fit", "measurement"}
    assert doc["parameters"]["inertia_kgm2"]["fixed"] is True and doc["parameters"]["inertia_kgm2"]["why"]
    assert doc["parameters"]["static_torque_nm"]["ci95"][0] < doc["parameters"]["static_torque_nm"]["value"]
    assert all(abs(r) > 0.8 for _, _, r in doc["correlations"])


def at_reference(leg, quadriceps_ma, exponent=1.0, hamstrings_ma=None):
    """The leg with its curves referring to these currents (a leg file's current_ma, current_exponent)."""
    return replace(leg, quadriceps=replace(leg.quadriceps, current_ma=quadriceps_ma, current_exponent=exponent),
                   hamstrings=replace(leg.hamstrings, current_ma=hamstrings_ma))


def test_current_moves_the_recruitment_curve_as_the_charge():
    leg = true_leg()
    moved = at_reference(leg, 30.0, hamstrings_ma=20.0).at_currents({"quadriceps": 36.0, "hamstrings": None})
    p, q = leg.to_array(), moved.to_array()
    for pw in (80.0, 200.0, 300.0):
        assert recruitment(pw, q, 0) == pytest.approx(recruitment(pw * 36.0 / 30.0, p, 0), rel=1e-12)
    assert moved.hamstrings == replace(leg.hamstrings, current_ma=20.0)


def test_unstimulated_muscle_is_held(session):
    leg, recs, _ = session
    res = identify(recs[:1], "S6L", max_rounds=1)
    assert all(n in res.fixed and "not stimulated" in res.fixed[n] for n in res.values if n.startswith("hamstrings."))
    assert "current_exponent" in " ".join(n for n in res.fixed if n.startswith("quadriceps."))


def test_angle_gaps_are_not_fitted(session):
    leg, recs, res = session
    rec = recs[0]
    bad = rec.knee_angle_deg.copy()
    bad[(rec.t_s > 5.0) & (rec.t_s < 5.6)] += 30.0  # a reader's straight line across a lost stretch, far off
    gapped = replace(rec, knee_angle_deg=bad, metadata={**rec.metadata, "angle_gaps_s": "[[5.0, 5.6]]"})
    again = identify([gapped, recs[1]], "S6L", start=res.values, max_rounds=1)
    name = "quadriceps.csv"
    assert again.per_recording_nrmsd_pct[name] == pytest.approx(res.per_recording_nrmsd_pct[name], rel=0.02)
    assert abs(again.values["static_torque_nm"] - res.values["static_torque_nm"]) < 0.01


def test_command_line_writes_leg_json_and_figures(tmp_path):
    rng = np.random.default_rng(3)
    leg = true_leg()
    rec = recorded(leg, "quadriceps", rng, plateaus=(200, 350, 500))  # another stimulator's 500 us, as recorded
    src = tmp_path / "rec.csv"
    write_protocol(src, rec.t_s, rec.pw_q_us, rec.pw_h_us, knee_angle_deg=rec.knee_angle_deg, metadata=rec.metadata,
                   recorded_pw=True)
    out, report = tmp_path / "leg.toml", tmp_path / "report"
    assert main([str(src), "--template", "S6L", "--out", str(out), "--report", str(report)]) == 0
    doc = json.loads((report / "identify.json").read_text())
    assert doc["fit"]["per_recording"]["rec.csv"] < 1.1 * 100 * NOISE_DEG / np.ptp(rec.knee_angle_deg)
    fitted = load_subject(str(out))
    assert fitted.name == "leg" and fitted.pw_max_us <= 420.0 and fitted.pw_scale_us == 500.0
    # Eq. 3 normalised by 500 us instead of 420: the same curve
    assert fitted.quadriceps.c3 * 500.0 == pytest.approx(leg.quadriceps.c3 * 420.0, rel=0.02)
    assert (report / "fit_1_rec.png").stat().st_size > 10_000


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fes_gym.identify", *args], cwd=cwd, capture_output=True, text=True,
                          env={"PYTHONPATH": str(Path(__file__).resolve().parents[1]), "NUMBA_NUM_THREADS": "1",
                               "PATH": "/usr/bin:/bin"})


@pytest.mark.parametrize("case", ["missing", "no_angle", "frequencies", "not_toml", "template", "no_pulse", "gaps",
                                  "report_is_file", "report_is_out", "frequency_0", "frequency_negative",
                                  "template_absurd"])
@pytest.mark.slow
def test_bad_input_one_line_exit_2_no_output(tmp_path, case):
    t = np.round(np.arange(0.0, 2.0, 0.01), 6)
    pw = np.where(t > 0.5, 300.0, 0.0)
    good = tmp_path / "a.csv"
    write_protocol(good, t, pw, knee_angle_deg=90.0 - 0.01 * pw, metadata={"frequency_hz": "50"})
    args = [str(good), "--out", str(tmp_path / "leg.toml")]
    if case == "missing":
        args[0] = str(tmp_path / "nope.csv")
    elif case == "no_angle":
        write_protocol(good, t, pw, metadata={"frequency_hz": "50"})
    elif case == "frequencies":
        other = tmp_path / "b.csv"
        write_protocol(other, t, pw, knee_angle_deg=90.0 - 0.01 * pw, metadata={"frequency_hz": "20"})
        args.insert(1, str(other))
    elif case == "not_toml":
        args[-1] = str(tmp_path / "leg.txt")
    elif case == "template":
        args += ["--template", "S99"]
    elif case == "no_pulse":
        write_protocol(good, t, 0 * pw, knee_angle_deg=90.0 + np.sin(t), metadata={"frequency_hz": "50"})
    elif case == "gaps":
        write_protocol(good, t, pw, knee_angle_deg=90.0 - 0.01 * pw, metadata={"angle_gaps_s": "[[1.0]]"})
    elif case == "report_is_file":
        (tmp_path / "r").write_text("x")
        args += ["--report", str(tmp_path / "r")]
    elif case == "report_is_out":
        args += ["--report", str(tmp_path / "leg.toml")]
    elif case.startswith("frequency_"):  # 0 Hz divided by zero, -50 Hz indexed an empty pulse train (exit 1)
        hz = "0" if case == "frequency_0" else "-50"
        write_protocol(good, t, pw, knee_angle_deg=90.0 - 0.01 * pw, metadata={"frequency_hz": hz})
    elif case == "template_absurd":  # a hamstrings force no muscle has: the loader's range, not a NaN fit
        (tmp_path / "t.toml").write_text('name = "T"\nmass_kg = 70\nheight_m = 1.8\n[quadriceps]\nfcm_first_n = 250'
                                         '\nfcm_updated_n = 200\n[hamstrings]\nfcm_n = 1e300\n', encoding="utf-8")
        args += ["--template", str(tmp_path / "t.toml")]
    proc = _cli(*args, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "leg.toml").exists() and not (tmp_path / "identify.json").exists()


def test_a_held_value_that_binds_the_fit_is_said():
    from fes_gym.identify.fit import _warnings

    history = [{"free": 9, "nrmsd_pct": 3.0, "held": "quadriceps.fcm_n"}, {"free": 8, "nrmsd_pct": 4.5, "held": ""}]
    (line,) = _warnings(history)
    assert "quadriceps.fcm_n" in line and "3.00 % to 4.50 %" in line
    assert _warnings([{"free": 9, "nrmsd_pct": 3.0, "held": "x"}, {"free": 8, "nrmsd_pct": 3.2, "held": ""}]) == []


def test_two_currents_pin_how_the_current_moves_the_curve():
    """Recruitment-curve trials of one muscle at 28 and 34 mA: the charge exponent is fitted, not held."""
    rng = np.random.default_rng(19)
    leg = true_leg()
    ref = recorded(leg, "quadriceps", rng, plateaus=(150, 250, 350), current_ma=28.0, path="q28.csv")
    moved = at_reference(leg, 28.0, 1.6).at_currents({"quadriceps": 34.0})
    other = recorded(moved, "quadriceps", rng, plateaus=(150, 250, 350), current_ma=34.0, path="q34.csv")
    res = identify([ref, other], "S6L")
    assert "quadriceps.current_exponent" not in res.fixed
    lo, hi = res.ci95["quadriceps.current_exponent"]
    assert lo <= 1.6 <= hi and hi - lo < 0.5
    assert res.reference_current_ma["quadriceps"] == 28.0


@pytest.mark.slow
def test_the_leg_file_holds_everything_identify_fitted(session, tmp_path):
    """Delays, sensor zero and current dependence are leg keys: the loaded leg, simulated, is identify's own
    prediction (the library exactly; the command to the 5 decimals it writes)."""
    _, recs, res = session
    leg = load_subject(str(write_leg_toml(res, tmp_path / "fitted.toml")))
    assert leg.sensor_offset_deg == res.values["sensor_offset_deg"] != 0.0
    for m in ("quadriceps", "hamstrings"):
        assert getattr(leg, m).delay_s == res.values[f"{m}.delay_s"] > 0.0
        assert getattr(leg, m).current_ma == res.reference_current_ma[m] == 30.0
        assert getattr(leg, m).current_exponent == res.values[f"{m}.current_exponent"]
    for rec, predicted in zip(recs, res.model_deg):
        sim = simulate(leg, rec.t_s, rec.pw_q_us, rec.pw_h_us, recorded_pw=True).theta_deg
        assert np.max(np.abs(sim - predicted)) < 1e-9
    stronger = replace(recs[0], metadata={**recs[0].metadata, "current_quadriceps_ma": "33"})
    at_33 = simulate(leg, stronger.t_s, stronger.pw_q_us, stronger.pw_h_us, currents_ma={"quadriceps": 33.0})
    assert np.max(np.abs(at_33.theta_deg - res.simulate(stronger))) < 1e-9
    src, out = tmp_path / "rec.csv", tmp_path / "sim.csv"
    rec = recs[0]
    write_protocol(src, rec.t_s, rec.pw_q_us, rec.pw_h_us, knee_angle_deg=rec.knee_angle_deg, metadata=rec.metadata)
    command = [sys.executable, "-m", "fes_gym.simulate", str(src), "--subject", str(tmp_path / "fitted.toml"),
               "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    simulated = read_protocol(out, recording=True).knee_angle_deg
    assert np.max(np.abs(simulated - res.model_deg[0])) <= 5.1e-6  # the file's 5 decimals
    # the command reads a recording's own current from its metadata, as identify does
    write_protocol(src, stronger.t_s, stronger.pw_q_us, stronger.pw_h_us, knee_angle_deg=stronger.knee_angle_deg,
                   metadata=stronger.metadata)
    done = subprocess.run([*command[:-1], str(tmp_path / "sim33.csv")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    simulated = read_protocol(tmp_path / "sim33.csv", recording=True).knee_angle_deg
    assert np.max(np.abs(simulated - res.simulate(stronger))) <= 5.1e-6


def test_a_fitted_value_at_its_bound_is_not_reported_as_identified(session, monkeypatch):
    _, recs, res = session
    assert at_bound("quadriceps.delay_s", 0.25) == (0.0, 0.25) and at_bound("quadriceps.delay_s", 0.0) == (0.0, 0.25)
    assert at_bound("quadriceps.delay_s", 0.1) is None and at_bound("quadriceps.fcm_n", 320.0) is None
    monkeypatch.setitem(PARAMETERS, "quadriceps.delay_s", ("s", 0.0, 0.03))  # the true 40 ms lies beyond it
    bound = identify(recs[:1], "S6L", start={**res.values, "quadriceps.delay_s": 0.02}, max_rounds=1)
    assert bound.values["quadriceps.delay_s"] == pytest.approx(0.03, abs=1e-4)
    assert "quadriceps.delay_s" not in bound.ci95
    entry = bound.to_json()["parameters"]["quadriceps.delay_s"]
    assert entry["fixed"] is True and entry["ci95"] is None and entry["why"].startswith("at its bound")
    assert bound.leg.quadriceps.delay_s == bound.values["quadriceps.delay_s"]  # the leg is what predicted
    assert all(at_bound(n, res.values[n]) is None for n in res.ci95)  # the free fit reached no bound


def test_delays_and_sensor_zero_are_simulated_once_and_seen_by_the_diagnosis():
    from fes_gym.simulator import nominal_frame

    t, pw = ramps((250, 400))
    leg = true_leg()
    late = replace(leg, sensor_offset_deg=-2.0, quadriceps=replace(leg.quadriceps, delay_s=0.06),
                   hamstrings=replace(leg.hamstrings, delay_s=0.02))
    zero = np.zeros_like(t)
    measured = simulate(late, t, pw, zero).theta_deg  # the quadriceps alone: its whole delay shifts the angle
    bare, t_frame, pw_q, pw_h, seen = nominal_frame(late, t, pw, zero, measured)
    assert bare.sensor_offset_deg == 0.0 and bare.quadriceps.delay_s == bare.hamstrings.delay_s == 0.0
    assert t_frame.size == t.size - 6  # nothing was measured 60 ms after the end
    np.testing.assert_allclose(simulate(bare, t_frame, pw_q, pw_h).theta_deg, seen, atol=1e-9)
    assert np.max(np.abs(simulate(leg, t, pw, zero).theta_deg - measured)) > 1.0
    with pytest.raises(ValueError, match="from rest"):
        simulate(late, t, pw, zero, state=simulate(leg, t[:10], pw[:10]).final_state)


def test_a_current_that_changes_within_a_recording_acts_pulse_by_pulse():
    t, pw = ramps((250, 400))
    leg = at_reference(true_leg(), 30.0)
    current = np.where(t < 4.0, 30.0, 36.0)
    changing = simulate(leg, t, pw, currents_ma={"quadriceps": current}).theta_deg
    as_charge = simulate(leg, t, pw * current / 30.0, recorded_pw=True).theta_deg
    np.testing.assert_allclose(changing, as_charge, atol=1e-12)
    steady = simulate(leg, t, pw, currents_ma={"quadriceps": np.full_like(t, 36.0)}).theta_deg
    np.testing.assert_allclose(steady, simulate(leg.at_currents({"quadriceps": 36.0}), t, pw).theta_deg, atol=1e-9)
    assert np.max(np.abs(changing - simulate(leg, t, pw).theta_deg)) > 0.5


@pytest.mark.slow
def test_the_diagnosis_does_not_rediscover_what_the_leg_holds():
    """A leg with an 80 ms delay and a -2 deg sensor zero: diagnosed against itself, nothing is missing;
    against the same leg without them, the delay and the offset are what is."""
    from fes_gym.diagnose import diagnose

    t, pw = ramps((250, 400))
    bare = true_leg()
    leg = replace(bare, sensor_offset_deg=-2.0, quadriceps=replace(bare.quadriceps, delay_s=0.08))
    measured = simulate(leg, t, pw).theta_deg + np.random.default_rng(1).normal(0.0, 0.05, t.size)
    itself = diagnose(leg, t, pw, None, measured, recorded_pw=True)
    assert [e.effect for e in itself.effects] == ["none"] and not itself.unexplained
    lost = diagnose(bare, t, pw, None, measured, recorded_pw=True).to_json()["effects"]
    assert [e["effect"] for e in lost] == ["electromechanical_delay", "sensor_offset"]
    delay, offset = lost
    assert delay["ranges"]["delay_ms"] == [0.0, 300.0]
    lo, hi = delay["intervals"]["delay_ms"]
    assert lo <= 80.0 <= hi and hi - lo < 5.0
    lo, hi = offset["intervals"]["offset_deg"]
    assert lo - 0.01 <= -2.0 <= hi + 0.01 and offset["ranges"]["offset_deg"] == [-30.0, 30.0]


@pytest.mark.parametrize("line, words", [("delay_s = -0.01", "quadriceps.delay_s"),
                                         ("current_ma = 0.0", "quadriceps.current_ma"),
                                         ("current_exponent = -1.0", "quadriceps.current_exponent")])
def test_a_leg_file_refuses_what_no_leg_has(session, tmp_path, line, words):
    from fes_gym.subjects import SubjectError

    _, _, res = session
    text = write_leg_toml(res, tmp_path / "fitted.toml").read_text()
    key = line.split(" = ")[0]
    lines = [ln for ln in text.splitlines() if not ln.startswith(f"{key} = ")]
    at = lines.index("[quadriceps]") + 1
    (tmp_path / "bad.toml").write_text("\n".join(lines[:at] + [line] + lines[at:]) + "\n")
    with pytest.raises(SubjectError, match=words):
        load_subject(str(tmp_path / "bad.toml"))
    (tmp_path / "far.toml").write_text(text.replace("sensor_offset_deg = ", "sensor_offset_deg = 95.0 #"))
    with pytest.raises(SubjectError, match="sensor_offset_deg"):
        load_subject(str(tmp_path / "far.toml"))


def test_a_long_recording_is_fitted_on_the_part_the_diagnosis_reads_and_says_so(monkeypatch):
    """Time and memory bounded by that part (a 10-hour log took > 300 s and 2.7 GB); identify.json names the cut."""
    from fes_gym.diagnose import long

    monkeypatch.setattr(long, "LONG_RECORDING_S", 20.0)  # as the diagnosis' own test does: a short stand-in
    monkeypatch.setattr(long, "ANALYSED_S", 15.0)
    leg = true_leg()
    t = np.round(np.arange(0.0, 30.0, 0.02), 6)
    pw = np.where((t % 6.0 > 1.0) & (t % 6.0 < 3.0), 300.0, 0.0)
    rec = Protocol(t, pw, np.zeros_like(t), simulate(leg, t, pw, np.zeros_like(t)).theta_deg,
                   metadata={"frequency_hz": "50"}, path="long.csv")
    said = []
    res = identify([rec], "S6L", max_rounds=1, progress=said.append)
    assert res.model_deg[0].size == np.searchsorted(t, 15.0, side="right")
    assert any("long.csv: 30 s recording: the model is chosen on its first 15 s" in line for line in said)
    assert res.to_json()["analysed_s"] == {"long.csv": "[0, 15]"}


def test_a_leg_the_loader_would_refuse_is_never_written(tmp_path):
    """A quadriceps half point at identify's upper c3 bound puts PW_min above PW_max: one line, no file."""
    from dataclasses import replace

    from fes_gym.identify import IdentifyError

    leg = load_subject("S6L")
    high = replace(leg, quadriceps=replace(leg.quadriceps, c3=PARAMETERS["quadriceps.c3"][2]))
    with pytest.raises(IdentifyError, match="pw_min_us.*none is written"):
        write_leg_toml(high, tmp_path / "fitted.toml")
    assert not (tmp_path / "fitted.toml").exists()


@pytest.mark.slow
def test_ding_is_identified_and_its_leg_file_reproduces_the_fit(tmp_path):
    """A leg whose muscles follow Ding's model, recorded on its ramps: ``identify(..., muscle_model="ding")`` fits
    Ding's parameters, the leg file it writes loads as Ding, and simulating that file reproduces the fit (SPEC 7)."""
    from fes_gym.model.muscles import with_muscle_model
    from fes_gym.model.muscles.ding import DING

    leg = with_muscle_model(true_leg(), "ding")
    leg = DING.with_muscle_values(leg, "quadriceps", {"pd0_us": 110.0, "a_scale_n_per_s": 7000.0})
    rng = np.random.default_rng(3)
    recs = [recorded(leg, "quadriceps", rng, plateaus=(200, 300, 420))]
    res = identify(recs, "S6L", muscle_model="ding")
    assert res.to_json()["muscle_model"] == "ding" and "quadriceps.pd0_us" in res.values
    assert "quadriceps.c3" not in res.values  # Huxley's parameters are not Ding's
    assert res.nrmsd_pct < 2.0 * 100.0 * NOISE_DEG / np.ptp(recs[0].knee_angle_deg)
    assert res.values["quadriceps.pd0_us"] == pytest.approx(110.0, abs=15.0)
    path = write_leg_toml(res, tmp_path / "ding.toml")
    loaded = load_subject(str(path))
    assert loaded.muscle_model.quadriceps.pd0_us == res.values["quadriceps.pd0_us"]
    again = simulate(loaded, recs[0].t_s, recs[0].pw_q_us, recs[0].pw_h_us, recorded_pw=True,
                     currents_ma={"quadriceps": 30.0}).theta_deg
    assert np.max(np.abs(again - res.model_deg[0])) < 1e-9
