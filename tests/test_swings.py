"""Free swings (fes_gym.swings) on recordings simulated from legs of known joint, seen through a noisy sensor."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from fes_gym.identify import identify, identify_json, main
from fes_gym.io import Protocol, write_protocol
from fes_gym.simulator import simulate
from fes_gym.subjects import load_subject
from fes_gym.swings import add_model, find_free_swings, fit_damped_oscillation, joint_from_swings, simulated_swing_deg

DT_S = 0.01
NOISE_DEG = 0.05


def leg(static_torque_nm=6.0, viscosity_nms=0.15):
    return replace(load_subject("S6L"), frequency_hz=50.0, static_torque_nm=static_torque_nm,
                   viscosity_nms=viscosity_nms)


def linear_pendulum(lg):
    """The leg's own swing: damped frequency (Hz) and damping ratio of J x'' + B x' + K x = 0."""
    w_n = math.sqrt(lg.static_torque_nm / lg.inertia_kgm2)
    zeta = lg.viscosity_nms / (2.0 * math.sqrt(lg.static_torque_nm * lg.inertia_kgm2))
    return w_n * math.sqrt(1.0 - zeta**2) / (2.0 * math.pi), zeta


def bursts(lg, plan, duration_s, rng, noise_deg=NOISE_DEG, path="bursts.csv"):
    """Quadriceps trapezoids (0.5 s up, 1 s hold, 0.5 s down) at (start_s, PW) of ``plan``, white sensor noise."""
    t = np.round(np.arange(0.0, duration_s, DT_S), 6)
    pw = np.zeros_like(t)
    for start_s, level_us in plan:
        u = t - start_s
        pw += level_us * np.clip(np.minimum(u / 0.5, (2.0 - u) / 0.5), 0.0, 1.0)
    pw = np.round(pw)
    zero = np.zeros_like(t)
    theta = simulate(lg, t, pw, zero, recorded_pw=True).theta_deg + rng.normal(0.0, noise_deg, t.size)
    return Protocol(t, pw, zero, theta, metadata={"frequency_hz": "50"}, path=path)


@pytest.fixture(scope="module")
def releases():
    lg = leg()
    rec = bursts(lg, [(2.0, 250.0), (10.0, 350.0), (18.0, 300.0)], 26.0, np.random.default_rng(11))
    return lg, rec, find_free_swings(rec, "bursts")


def test_releases_swing_at_the_legs_own_frequency_and_damping(releases):
    lg, _, found = releases
    hz, zeta = linear_pendulum(lg)
    assert [s.kind for s in found.swings] == ["release"] * 3
    for s in found.swings:
        assert s.measured.hz == pytest.approx(hz, rel=0.03)
        assert s.measured.damping_ratio == pytest.approx(zeta, rel=0.10)
        assert s.trial == "bursts" and s.t_start_s > 4.0
    # the model, simulated from each swing's recorded start, swings as measured
    for s in add_model(found.swings, lg):
        assert s.model.hz == pytest.approx(s.measured.hz, rel=0.03)
        assert s.model.damping_ratio == pytest.approx(s.measured.damping_ratio, rel=0.10)
        entry = s.to_json()
        assert set(entry) >= {"trial", "t_start_s", "measured_hz", "measured_damping_ratio", "model_hz",
                              "model_damping_ratio"}


def test_the_rest_before_the_first_burst_is_skipped_not_fitted(releases):
    _, _, found = releases
    assert len(found.skipped) == 1
    t_s, why = found.skipped[0]
    assert t_s < 2.0 and "not oscillating" in why


def test_joint_recovered_from_the_swings():
    truth = leg(static_torque_nm=9.0, viscosity_nms=0.5)
    rec = bursts(truth, [(2.0, 300.0), (10.0, 400.0)], 17.0, np.random.default_rng(5))
    found = find_free_swings(rec)
    assert len(found.swings) == 2
    est = joint_from_swings(found.swings, leg(static_torque_nm=3.0, viscosity_nms=0.05))
    assert est.inertia_kgm2 == truth.inertia_kgm2 and "inertia" in est.why
    assert est.static_torque_nm == pytest.approx(9.0, rel=0.05)
    assert est.viscosity_nms == pytest.approx(0.5, rel=0.10)
    assert est.model_hz == pytest.approx(est.measured_hz, rel=0.02)
    assert est.model_damping_ratio == pytest.approx(est.measured_damping_ratio, rel=0.02)
    swung = est.leg(truth)
    assert (swung.static_torque_nm, swung.viscosity_nms) == (est.static_torque_nm, est.viscosity_nms)


def test_an_overdamped_release_and_a_short_rest_are_skipped():
    # damping ratio 1.3: the leg creeps back to rest; the last rest is 1.6 s: too short once the force decayed
    rec = bursts(leg(viscosity_nms=3.0), [(2.0, 300.0), (8.0, 300.0)], 11.6, np.random.default_rng(3))
    found = find_free_swings(rec)
    assert found.swings == []
    reasons = [why for _, why in found.skipped]
    assert len(reasons) == 3
    assert "not oscillating" in reasons[0]  # the rest before the first burst
    assert "not oscillating" in reasons[1] or "too short" in reasons[1]  # no turning point until the creep's noise
    assert "too short" in reasons[2]


def test_a_fall_without_stimulation_is_a_swing():
    lg = leg(static_torque_nm=7.0, viscosity_nms=0.25)
    t = np.round(np.arange(0.0, 8.0, DT_S), 6)
    theta = simulated_swing_deg(lg, t, -50.0, 0.0) + np.random.default_rng(2).normal(0.0, NOISE_DEG, t.size)
    zero = np.zeros_like(t)
    found = find_free_swings(Protocol(t, zero, zero, theta, path="pendulum.csv"))
    assert [s.kind for s in found.swings] == ["fall"]
    hz, zeta = linear_pendulum(lg)
    fall = found.swings[0]
    assert fall.measured.hz == pytest.approx(hz, rel=0.05)  # the first swing reaches 30 deg: sin(x) < x
    assert fall.measured.damping_ratio == pytest.approx(zeta, rel=0.10)


def test_the_fit_refuses_a_drift_and_reads_a_clean_oscillation():
    t = np.arange(0.0, 4.0, DT_S)
    drift = fit_damped_oscillation(t, 90.0 + 3.0 * np.exp(-t / 0.8))
    assert not drift.ok
    clean = fit_damped_oscillation(t, 88.0 + 10.0 * np.exp(-0.4 * t) * np.cos(2 * math.pi * 1.1 * t + 0.3))
    assert clean.ok and clean.hz == pytest.approx(1.1, rel=1e-4)
    assert clean.damping_ratio == pytest.approx(0.4 / (2 * math.pi * clean.natural_hz), rel=1e-3)
    assert clean.rest_deg == pytest.approx(88.0, abs=1e-3)
    assert np.allclose(clean.curve_deg(t), 88.0 + 10.0 * np.exp(-0.4 * t) * np.cos(2 * math.pi * 1.1 * t + 0.3),
                       atol=1e-3)


@pytest.mark.slow  # an identification (about 5 s)
def test_identify_json_lists_the_free_swings_and_the_rest_noise():
    truth = leg()
    rec = bursts(truth, [(3.0, 250.0), (10.0, 350.0), (17.0, 420.0)], 24.0, np.random.default_rng(4), path="ramps.csv")
    report = json.loads(identify_json(identify([rec], "S6L", max_rounds=1)))
    hz, zeta = linear_pendulum(truth)
    swings = report["free_swings"]
    assert [s["trial"] for s in swings] == ["ramps.csv"] * 3
    for s in swings:
        assert s["t_start_s"] > 5.0
        assert s["measured_hz"] == pytest.approx(hz, rel=0.03)
        assert s["measured_damping_ratio"] == pytest.approx(zeta, rel=0.10)
        assert s["model_hz"] == pytest.approx(s["measured_hz"], rel=0.03)
        assert s["model_damping_ratio"] == pytest.approx(s["measured_damping_ratio"], rel=0.10)
    for name, true in (("static_torque_nm", truth.static_torque_nm), ("viscosity_nms", truth.viscosity_nms)):
        held = report["parameters"][name]  # the joint from the swings, held while the muscles are fitted
        assert held["fixed"] and "free swings" in held["why"] and held["value"] == pytest.approx(true, rel=0.1)
    fit = report["fit"]
    assert fit["noise_floor_deg"] == pytest.approx(NOISE_DEG, rel=0.2)  # measured on the 3 s before the first burst
    assert fit["noise_floor_deg"] == fit["rest_noise"]["rms_deg"]
    assert fit["noise_floor_white_deg"] == pytest.approx(NOISE_DEG, rel=0.2)  # white noise: both agree


def pendulum_test(lg, start_deg, rng, path):
    """The shank held at start_deg for 1 s, then let fall: no stimulation at all."""
    t = np.round(np.arange(0.0, 9.0, DT_S), 6)
    hold = t < 1.0
    theta = np.full(t.size, start_deg)
    theta[~hold] = simulated_swing_deg(lg, t[~hold], start_deg - 90.0, 0.0)
    zero = np.zeros_like(t)
    return Protocol(t, zero, zero, theta + rng.normal(0.0, NOISE_DEG, t.size), path=path)


def test_a_pendulum_test_identifies_the_joint_alone(tmp_path):
    truth = leg(static_torque_nm=7.0, viscosity_nms=0.3)
    rng = np.random.default_rng(8)
    paths = []
    for k, start_deg in enumerate((40.0, 60.0)):
        rec = pendulum_test(truth, start_deg, rng, str(tmp_path / f"drop{k}.csv"))
        write_protocol(rec.path, rec.t_s, rec.pw_q_us, rec.pw_h_us, knee_angle_deg=rec.knee_angle_deg)
        paths.append(rec.path)
    assert main([*paths, "--out", str(tmp_path / "joint.toml")]) == 0  # refused before: "no pulse"
    fitted = load_subject(str(tmp_path / "joint.toml"))
    assert fitted.static_torque_nm == pytest.approx(7.0, rel=0.05)
    assert fitted.viscosity_nms == pytest.approx(0.3, rel=0.10)
    assert fitted.inertia_kgm2 == truth.inertia_kgm2
    report = json.loads((tmp_path / "identify.json").read_text())
    assert [s["kind"] for s in report["free_swings"]] == ["fall", "fall"]
    params = report["parameters"]
    assert not params["static_torque_nm"]["fixed"] and params["inertia_kgm2"]["fixed"]
    assert params["quadriceps.fcm_n"]["fixed"] and "pendulum" in params["quadriceps.fcm_n"]["why"]
    assert abs(params["sensor_offset_deg"]["value"]) < 0.1
    assert all(v < 2.0 for v in report["fit"]["per_recording"].values())  # the model swings as recorded
