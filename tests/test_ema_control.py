"""The EMA lab's closed-loop trials: the log reader, the lab's controllers (checked against a literal transcription
of the lab's loop) and the closed-loop twin replay, on small logs written here in the lab's layout."""

import json
import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.io

from agents.ema_controllers import LabController, LabSettings, lab_pw_us, replay_offline, settled_settings
from fes_gym.cli.common import run
from fes_gym.datasets import ema_control
from fes_gym.datasets.ema_control import GUI_ROWS
from fes_gym.realdata import twin, twin_control
from fes_gym.subjects import load_subject

SETTINGS = {"kp": 2.3e-3, "ki": 1.2e-3, "kd": 6.4e-4, "step_time_s": 0.5, "ilc_alpha": 0.2, "ilc_beta": 0.8,
            "ilc_gamma": 4.7e-3, "es_amplitude": 1.75e-5, "es_frequency_hz": 7.0, "es_phase_rad": 0.0,
            "es_gain": 50.0, "es_rc": 4.8e-5, "pw_min_q_us": 200.0, "pw_min_h_us": 250.0, "channels_sel": 0.0}
MODE = {"pid": 1, "pid-ilc": 2, "pid-es": 3}


def py2_round(x):
    return math.floor(x + 0.5) if x >= 0 else -math.floor(-x + 0.5)


def lab_pid(this_error, lastcontrolaction, last_error, lastintegralerror, freq, pid_param):
    """control.py's pid, transcribed line by line."""
    ts = 1 / freq
    kp, ki, kd = pid_param
    new_integral = lastintegralerror + this_error * ts
    new_u = kp * this_error + ki * new_integral + kd * (this_error - last_error) / ts
    if new_u > 1:
        new_u, new_integral = 1, lastintegralerror
    elif new_u < -1:
        new_u, new_integral = -1, lastintegralerror
    if not np.sign(lastcontrolaction * new_u):
        new_integral = 0
    return new_u, new_integral


def lab_es2(jcost, last_j_cost, last_y, last_uhat, dt, t, esc):
    """control.py's pid_es2 (with HP_filter_iterative), transcribed."""
    a, omega, phase, rc, k = esc[0], 2 * np.pi * esc[1], esc[2], esc[3], esc[4]
    hp = rc * (last_y + jcost - last_j_cost)
    uhat = last_uhat + hp * np.sin(omega * t + phase) * k * dt
    u = uhat + a * np.sin(omega * t + phase)
    return max(u, 0), max(uhat, 0)


def _es_gains(s, jcost, jv, gains, hats, freq, t):
    out = []
    for g, frac, off in ((0, 1, 0), (1, 4, 0.1745), (2, 16, 0.523)):
        esc = [s["es_amplitude"] / frac, s["es_frequency_hz"], s["es_phase_rad"] + off, s["es_rc"], s["es_gain"]]
        out.append(lab_es2(jcost, jv[-1], gains[g][-1], hats[g][-1], 1 / freq, t, esc))
    return out


def lab_loop(kind, errors, times, on, freq, s):
    """control_knee.py's loop (cd0f616) with its lists, as the lab ran it: u[-2] where pid wants the last error."""
    u, integral, jv = [0, 0], [0, 0], [0, 0]
    gains = [[0, 0], [0, 0], [0, 0]]
    hats = [[0, 0], [0, 0], [0, 0]]
    mem, ilc_i, was_on = None, 0, False
    for e, t, is_on in zip(errors, times, on):
        if is_on and not was_on:  # the settings callback at "enable control"
            for g, name in enumerate(("kp", "ki", "kd")):
                gains[g][-1] = hats[g][-1] = s[name]
            mem = [[0] * int(s["step_time_s"] * freq), [0] * int(s["step_time_s"] * freq)]
        was_on = is_on
        new = [(gains[g][-1], hats[g][-1]) for g in range(3)]
        jcost = (1 / freq) * e * e
        new_u, new_i = 0, 0
        if is_on:
            if kind == "pid-es":
                new = _es_gains(s, jcost, jv, gains, hats, freq, t)
            k = [new[g][0] for g in range(3)]
            new_u, new_i = lab_pid(e, u[-1], u[-2], integral[-1], freq, k)
            if kind == "pid-ilc":
                if mem[0][ilc_i] != 0:
                    ilc_u = min(max(mem[1][ilc_i] + s["ilc_gamma"] * mem[0][ilc_i], -1.5), 1.5)
                    new_u = s["ilc_alpha"] * ilc_u + s["ilc_beta"] * new_u
                new_u = min(max(new_u, -1), 1)
                mem[0][ilc_i], mem[1][ilc_i] = e, new_u
                ilc_i = ilc_i + 1 if ilc_i < len(mem[0]) - 1 else 0
        for g in range(3):
            gains[g].append(new[g][0])
            hats[g].append(new[g][1])
        jv.append(jcost)
        integral.append(new_i)
        u.append(min(max(new_u, -1), 1))
    return {"u": np.array(u[2:], float), "integral": np.array(integral[2:], float),
            "gains": np.array([g[2:] for g in gains], float), "hats": np.array([h[2:] for h in hats], float)}


def lab_pw(u, s, co_activation=False):
    co_q, co_h = (s["pw_min_q_us"], s["pw_min_h_us"]) if co_activation else (0, 0)
    if u < 0:
        return co_q, py2_round(abs(u) * (500 - s["pw_min_h_us"]) + s["pw_min_h_us"])
    return py2_round(abs(u) * (500 - s["pw_min_q_us"]) + s["pw_min_q_us"]), co_h


def closed_loop_log(kind="pid", freq=50.0, duration_s=6.0, on_s=(1.0, 5.0), imu=None, seed=0, code_hz=None,
                    co_activation=False):
    """A closed-loop log in the lab's layout; the pitch is made up (imu: (t, pitch) to give one), the error is
    reference - pitch at each IMU row, and u, gains and PW are what the lab's loop (``lab_loop``, its ``freq``
    code_hz, default the loop's rate) made of it."""
    rng = np.random.default_rng(seed)
    n_imu = int(duration_s / 0.005) - 1
    t_imu = np.round(0.005 * np.arange(1, n_imu + 1) + rng.uniform(0, 1e-3, n_imu), 6)  # ~200 Hz, jittered
    ref = np.where((t_imu >= on_s[0]) & (t_imu <= on_s[1]), 22.5 - 22.5 * np.cos(2 * np.pi * (t_imu - on_s[0])), 0.0)
    pitch = 10 * np.sin(1.3 * t_imu) + 5 * np.sin(7.1 * t_imu) if imu is None else np.interp(t_imu, *imu)
    err = ref - pitch
    t_loop = np.arange(int(duration_s * freq)) / freq + rng.uniform(0, 2e-4, int(duration_s * freq))
    on = (t_loop >= on_s[0]) & (t_loop <= on_s[1])
    row = np.searchsorted(t_imu, t_loop, side="right") - 1
    seen = np.where(row >= 0, err[np.maximum(row, 0)], 0.0)
    lab = lab_loop(kind, seen, t_loop, on, code_hz or freq, SETTINGS)
    pw = np.array([lab_pw(x, SETTINGS, co_activation) for x in lab["u"]], float)
    gui = np.zeros((len(GUI_ROWS), 3))
    enable = {**SETTINGS, "time_s": 1.56e9, "enable": 1, "control_sel": MODE[kind]}
    gui[:, 2] = [enable[k] for k in GUI_ROWS]
    gui[2, 1] = MODE[kind]
    return {"angle_err_lists": np.vstack([np.r_[0, pitch], np.r_[0, err], np.r_[0, t_imu]]),
            "stim_lists": np.vstack([np.where(on, 32.0, 0.0), np.where(on, 20.0, 0.0), pw[:, 0], pw[:, 1], t_loop]),
            "control_lists": np.vstack([lab["u"], t_loop]),
            "pid_lists": np.vstack([*lab["gains"], lab["integral"], t_loop]), "gui_lists": gui,
            "esc_lists": np.array([np.zeros(5), t_loop, *lab["hats"], np.zeros_like(t_loop)], dtype=object),
            "ilc_lists": np.array([0, np.zeros(3), t_loop], dtype=object),
            "ref_lists": np.array([np.r_[0, ref], np.r_[0, t_imu], np.zeros(2), np.zeros(2)], dtype=object)}


def save(folder: Path, log: dict, kind: str) -> Path:
    path = folder / f"2019-07-02_100319_{kind}.mat"
    scipy.io.savemat(path, log)
    return path


def test_reader_reads_settings_tracking_and_pw(tmp_path):
    raw = closed_loop_log("pid")
    log = ema_control.load(save(tmp_path, raw, "pid"))
    assert log.controller == "pid" and log.loop_hz == 50.0
    assert log.settings["kp"] == SETTINGS["kp"] and log.settings["pw_min_h_us"] == 250.0
    start, end = log.on_span_s
    assert 1.0 <= start < 1.03 and 4.97 < end <= 5.0
    tr = ema_control.tracking(log)
    t, err = raw["angle_err_lists"][2, 1:], raw["angle_err_lists"][1, 1:]
    inside = (t >= start) & (t <= end)
    assert tr["rmse_deg"] == pytest.approx(np.sqrt(np.mean(err[inside] ** 2)))
    assert tr["bias_deg"] == pytest.approx(np.mean(err[inside]))
    pw_q = raw["stim_lists"][2][log.on]
    assert tr["pw_quadriceps"]["max_us"] == pw_q.max() and tr["pw_quadriceps"]["median_us"] == np.median(pw_q)
    assert tr["pw_quadriceps"]["above_limit_fraction"] == pytest.approx(np.mean(pw_q > 420))


@pytest.mark.parametrize("kind", ["pid", "pid-ilc", "pid-es"])
def test_controller_reproduces_the_labs_loop_sample_by_sample(tmp_path, kind):
    log = ema_control.load(save(tmp_path, closed_loop_log(kind), kind))
    got = replay_offline(log)
    assert np.abs(log.u[log.on]).max() > 0.05  # the test log drives the controller, not a trivial zero
    assert got["max_abs_u_diff"] < 1e-12 and got["max_abs_pw_diff_us"] == 0.0
    if kind == "pid-es":
        assert got["max_abs_gain_diff"] < 1e-15 and got["max_abs_es_hat_diff"] < 1e-15
    wrong_ts = replay_offline(log, loop_hz=100.0)  # the committed code's freq on a log that ran at 50 Hz
    assert wrong_ts["max_abs_u_diff"] > 1e-3


def test_the_data_settle_ts_and_co_activation(tmp_path):
    """A loop that ran at 50 Hz with the code's freq = 100 (Ts 10 ms), with co-activation: both read off the log."""
    log = ema_control.load(save(tmp_path, closed_loop_log("pid", code_hz=100.0, co_activation=True), "pid"))
    assert log.loop_hz == 50.0 and log.co_activation
    assert replay_offline(log)["max_abs_u_diff"] > 1e-3
    settings, offline = settled_settings(log)
    assert settings.loop_hz == 100.0 and offline["max_abs_u_diff"] < 1e-12 and offline["max_abs_pw_diff_us"] == 0.0
    plain = ema_control.load(save(tmp_path, closed_loop_log("pid"), "pid"))
    assert not plain.co_activation and settled_settings(plain)[0].loop_hz == 50.0


def test_derivative_uses_the_output_two_passes_back():
    """The lab's call pid(e, u[-1], u[-2], ...): with only Kd, u_k = Kd (e_k - u_{k-2}) / Ts."""
    ctrl = LabController(LabSettings("pid", 50.0, 0.0, 0.0, 1e-3))
    errors = [2.0, 3.0, 5.0, 4.0]
    u = [ctrl.step(e, 0.02 * k) for k, e in enumerate(errors)]
    assert u[3] == pytest.approx(1e-3 * (errors[3] - u[1]) / 0.02)
    assert u[3] != pytest.approx(1e-3 * (errors[3] - errors[2]) / 0.02)


def test_ilc_memory_spans_step_time_at_the_loop_rate():
    ctrl = LabController(LabSettings("pid-ilc", 50.0, 1e-3, 0.0, 0.0, step_time_s=5.0, ilc_alpha=0.2, ilc_beta=0.8))
    ctrl.step(1.0, 0.0)
    assert ctrl.ilc_error.size == 250


def test_pw_map_is_the_labs():
    assert lab_pw_us(0.0, 200, 250) == (200, 0)  # u = 0 still commands pw_min to the quadriceps
    assert lab_pw_us(1.0, 200, 250) == (500, 0) and lab_pw_us(-1.0, 200, 250) == (0, 500)
    assert lab_pw_us(-0.5, 200, 250) == (0, 375)
    assert lab_pw_us(0.5 / 300, 200, 250) == (201, 0)  # 200.5 rounds up (Python 2), not to even


def test_twin_replay_of_its_own_closed_loop_is_exact(tmp_path):
    """A log made by the lab's controller on a known leg, replayed on the same leg, matches itself: angle and
    PW NRMSD 0, RMSE ratio 1 (the replay's sign conventions and timing agree with the reader's)."""
    leg = replace(load_subject("S6L"), frequency_hz=50.0, pw_max_us=1000.0)
    leg = replace(leg, quadriceps=replace(leg.quadriceps, delay_s=0.04), sensor_offset_deg=1.5)
    first = ema_control.load(save(tmp_path, closed_loop_log("pid"), "pid"))
    rep = twin.replay(leg, first)
    t = first.imu_t_s[~np.isnan(rep.twin_knee_deg)]
    pitch = twin.PITCH_ZERO_DEG - rep.twin_knee_deg[~np.isnan(rep.twin_knee_deg)]
    pitch += 1e-6 * (-1.0) ** np.arange(pitch.size)  # a leg at rest is not a frozen sensor: no repeated value
    own = ema_control.load(save(tmp_path, closed_loop_log("pid", imu=(t, pitch)), "pid"))
    row = twin.compare(own, twin.replay(leg, own), 1.0)
    assert row["offline_max_abs_u_diff"] < 1e-9
    assert row["replay_angle_nrmsd_pct"] < 0.5 and row["replay_pw_nrmsd_pct"] < 1.0
    assert row["rmse_ratio"] == pytest.approx(1.0, abs=0.01)
    weaker = replace(leg, quadriceps=replace(leg.quadriceps, fcm_n=0.5 * leg.quadriceps.fcm_n))
    other = twin.replay(weaker, own)
    rows = own.tracked()
    twin_pitch = twin.PITCH_ZERO_DEG - other.twin_knee_deg[rows]
    expected = np.sqrt(np.mean((own.reference_pitch_deg[rows] - twin_pitch) ** 2))
    assert twin.compare(own, other, 0.5)["replay_rmse_deg"] == pytest.approx(expected, abs=1e-3)
    assert abs(expected - row["real_rmse_deg"]) > 0.5  # the weaker leg tracks differently: the check can tell


def _fake_identification(monkeypatch):
    leg = replace(load_subject("S6L"), frequency_hz=50.0)
    ident = SimpleNamespace(leg=leg, values={"quadriceps.fcm_n": leg.quadriceps.fcm_n}, reference_current_ma={},
                            recordings=["rc"], nrmsd_pct=3.0, sensor_offset_deg=0.0, extra={})
    monkeypatch.setattr(twin, "session_twins", lambda recs, template, progress: (
        ident, {Path(r.path).stem: (1.0, 0.0) for r in recs}))


def _one_seed_models(folder: Path) -> Path:
    """A models folder with training seed 0 of each learned controller (links to the committed models): a quick
    --models."""
    folder.mkdir()
    for name in twin_control.LEARNED_MODELS:
        for suffix in (".zip", ".json"):
            stem = f"{twin_control.LEARNED_MODELS[name]}_seed0"
            (folder / f"{stem}{suffix}").symlink_to(twin.MODELS_DIR / f"{stem}{suffix}")
    return folder


def test_command_writes_spec8_keys_figures_and_readme(tmp_path, monkeypatch):
    """With models: MPC, PPO-int and SAC on the twin, numbers with their seeds; SAC-res, not planned, null with why."""
    _fake_identification(monkeypatch)
    folder, out = tmp_path / "session", tmp_path / "out"
    folder.mkdir()
    save(folder, closed_loop_log("pid-es"), "pid-es")
    models = _one_seed_models(tmp_path / "models")
    assert run(twin.main, [str(folder), "--out", str(out), "--models", str(models), "--no-plan-residual"],
               prog="twin") == 0
    doc = json.loads((out / "twin.json").read_text())
    row = doc["trials"][0]
    for key in ("trial", "controller", "real_rmse_deg", "replay_rmse_deg", "replay_angle_nrmsd_pct",
                "replay_pw_nrmsd_pct", "learned", "learned_seeds", "learned_interval"):
        assert key in row
    learned = row["learned"]
    assert set(learned) >= set(twin.LEARNED) and "no_update" in row
    assert all(learned[name] > 0 for name in ("MPC", "PPO-int", "SAC"))
    assert learned["SAC-res"] is None and "--no-plan-residual" in learned["reason"]
    assert row["learned_seeds"]["SAC"] == {"0": learned["SAC"]}
    assert row["learned_interval"]["SAC"] == [learned["SAC"]] * 2
    assert all(pw["max_us"] <= 420.0 for pw in row["learned_pw"].values())
    assert doc["summary"]["learned"]["controllers"]["MPC"]["trials"] == 1
    assert "summary" in doc and (out / f"{row['trial']}.png").stat().st_size > 0
    readme = (out / "README.md").read_text()
    assert "| " + row["trial"] in readme and "## Our controllers on the twins" in readme


def test_learned_is_null_with_a_reason_without_models(tmp_path, monkeypatch):
    _fake_identification(monkeypatch)
    folder, out, models = tmp_path / "session", tmp_path / "out", tmp_path / "no_models"
    folder.mkdir()
    models.mkdir()
    save(folder, closed_loop_log("pid"), "pid")
    assert run(twin.main, [str(folder), "--out", str(out), "--models", str(models)], prog="twin") == 0
    learned = json.loads((out / "twin.json").read_text())["trials"][0]["learned"]
    assert learned["MPC"] > 0  # planned, no model needed
    assert learned["PPO-int"] is None and learned["SAC"] is None and learned["SAC-res"] is None
    assert f"no trained model {twin_control.LEARNED_MODELS['PPO-int']}_seed*.zip in {models}" in learned["reason"]


@pytest.mark.parametrize("case", ["missing", "no_closed_loop", "not_mat"])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, case):
    folder = tmp_path / "session"
    if case != "missing":
        folder.mkdir()
    if case == "no_closed_loop":
        scipy.io.savemat(folder / "2019-07-02_093734_rc-quadriceps.mat", {k: v for k, v in closed_loop_log().items()
                                                                          if k in ("angle_err_lists", "stim_lists")})
    if case == "not_mat":
        (folder / "2019-07-02_100319_pid.mat").write_text("not a mat file")
    assert run(twin.main, [str(folder), "--out", str(tmp_path / "out")], prog="twin") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err
    assert not (tmp_path / "out").exists()
