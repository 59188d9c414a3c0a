"""Physics of the model: behaviour a paralysed quadriceps-shank unit must show."""

import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import random_protocol

from fes_gym import SUBJECTS, load_subject
from fes_gym.model.equations import calcium_phase, force_length, recruitment, series_force
from fes_gym.model.layout import EPSC_H, EPSC_Q, FC_H, FC_Q, HAM, QUAD, THETA
from fes_gym.simulator import initial_state, simulate


def held_still(leg):
    """The joint clamped: an inertia so large that theta cannot move (isometric condition)."""
    return replace(leg, inertia_kgm2=1e12)


def tetanus(leg, pw_us, theta_deg, on_s=1.5, total_s=3.0):
    t = np.round(np.arange(0, total_s + 1e-9, 0.005), 10)
    pw = np.where(t < on_s, pw_us, 0.0)
    return t, simulate(leg, t, pw, state=initial_state(leg, theta_deg=theta_deg), max_substep_s=0.0025)


def test_recruitment_eq3_and_undelivered_pulse():
    p = load_subject("S6L").to_array()
    assert recruitment(0.0, p, QUAD) == 0.0  # SPEC: PW = 0 is no pulse
    assert recruitment(210.0, p, QUAD) == pytest.approx(0.5)  # inflexion c3 = 0.5 of pw_scale_us = 420
    assert recruitment(420.0, p, QUAD) == pytest.approx(1 / (1 + math.exp(-4.0)))
    # a recording's PW above the safety limit acts as recorded (SPEC 1): the sigmoid goes on toward c1
    assert recruitment(1000.0, p, QUAD) == pytest.approx(1 / (1 + math.exp(8.0 * (0.5 - 1000.0 / 420.0))))
    wide = replace(load_subject("S6L"), pw_scale_us=600.0).to_array()
    assert recruitment(300.0, wide, QUAD) == pytest.approx(0.5)  # Eq. 3's scale is the leg's pw_scale_us


def test_calcium_phase_eq5():
    p = load_subject("S6L").to_array()
    assert calcium_phase(-1.0, p, QUAD) == 0.0
    assert calcium_phase(0.0, p, QUAD) == 1.0
    assert calcium_phase(0.025, p, QUAD) == pytest.approx(0.5)
    assert calcium_phase(0.031, p, QUAD) == 0.0
    assert force_length(0.0, p, HAM) == 1.0


@pytest.mark.parametrize("theta_deg, upper_s", [(30.0, 0.40), (90.0, 0.50)])
def test_isometric_tetanus_rise_and_relaxation(theta_deg, upper_s):
    # At 30 deg the 0.1-0.4 s holds; at the rest angle SPEC's values give 0.47 s (see issue note).
    leg = held_still(load_subject("S6L"))
    t, r = tetanus(leg, 420.0, theta_deg)
    assert np.abs(r.theta_deg - theta_deg).max() < 1e-6
    f = r.fq_n
    plateau = f[(t > 1.2) & (t < 1.5)].mean()
    t90 = t[np.argmax(f > 0.9 * plateau)]
    assert 0.1 <= t90 <= upper_s
    # relaxation after the last pulse (1.45 s): exponential with a time constant near 1/Ur
    tail = (t > 1.55) & (t < 2.5)
    tau_s = -1.0 / np.polyfit(t[tail], np.log(f[tail]), 1)[0]
    assert 0.8 / 3.0 < tau_s < 1.25 / 3.0


def test_force_grows_monotonically_with_pw():
    leg = held_still(load_subject("S6L"))
    plateaus = []
    for pw in (60, 120, 180, 240, 300, 360, 420):
        t, r = tetanus(leg, pw, 90.0)
        plateaus.append(r.fq_n[(t > 1.2) & (t < 1.5)].mean())
    assert np.all(np.diff(plateaus) > 0)
    assert plateaus[0] < 0.1 * plateaus[-1]


@pytest.mark.parametrize("subject", SUBJECTS)
def test_no_stimulation_stays_at_rest(subject):
    leg = load_subject(subject)
    t = np.arange(0, 5.001, 0.01)
    r = simulate(leg, t, np.zeros_like(t), np.zeros_like(t), fatigue=True)
    assert np.abs(r.theta_deg - 90.0).max() < 1e-9
    assert np.abs(r.fq_n).max() == 0.0 and np.abs(r.fh_n).max() == 0.0
    assert np.all(r.mu_q == 1.0)


@pytest.mark.parametrize("subject", SUBJECTS)
def test_passive_pendulum_released_from_30_deg(subject):
    leg = load_subject(subject)
    t = np.arange(0, 10.001, 0.01)
    r = simulate(leg, t, np.zeros_like(t), state=initial_state(leg, theta_deg=30.0))
    dev = r.theta_deg - 90.0
    up = np.flatnonzero((dev[:-1] < 0) & (dev[1:] >= 0))  # upward crossings of the rest angle
    omega_rad_s = 2 * math.pi / np.mean(np.diff(t[up]))
    assert omega_rad_s == pytest.approx(math.sqrt(leg.static_torque_nm / leg.inertia_kgm2), rel=0.12)
    peaks = [np.abs(dev[(t >= a) & (t < b)]).max() for a, b in ((0, 2), (3, 5), (6, 8))]
    assert peaks[0] > peaks[1] > peaks[2] and peaks[2] < 0.2 * peaks[0]
    assert abs(dev[-100:]).max() < 2.0


@pytest.mark.parametrize("subject", SUBJECTS)
@pytest.mark.parametrize("fatigue", [False, True])
def test_series_element_consistency(subject, fatigue, rng):
    leg = load_subject(subject)
    p = leg.to_array()
    t, pw_q, pw_h = random_protocol(rng, duration_s=6.0)
    r = simulate(leg, t, pw_q, pw_h, fatigue=fatigue)
    theta = r.theta_rad
    fq = np.array([series_force(a, e, p, QUAD) for a, e in zip(theta, r.epsc_q)])
    fh = np.array([series_force(a, e, p, HAM) for a, e in zip(theta, r.epsc_h)])
    assert np.abs(fq - r.fq_n).max() < 0.1
    assert np.abs(fh - r.fh_n).max() < 0.1
    assert r.fq_n.max() > 10.0  # the protocol really stimulated


def test_initial_state_is_slack():
    leg = load_subject("S9L")
    p = leg.to_array()
    s = initial_state(leg, theta_deg=45.0)
    assert s.x[THETA] == pytest.approx(math.radians(45.0))
    assert series_force(s.x[THETA], s.x[EPSC_Q], p, QUAD) == pytest.approx(0.0, abs=1e-9)
    assert series_force(s.x[THETA], s.x[EPSC_H], p, HAM) == pytest.approx(0.0, abs=1e-9)
    assert s.x[FC_Q] == s.x[FC_H] == 0.0


def test_fatigue_falls_under_stimulation_and_recovers_at_rest():
    leg = load_subject("S6L")
    t = np.arange(0, 60.001, 0.01)
    pw = np.where(t < 20.0, 300.0, 0.0)
    r = simulate(leg, t, pw, fatigue=True)
    i20, i60 = np.searchsorted(t, 20.0), len(t) - 1
    per_pulse = r.mu_q[:i20:5]  # at each pulse: between pulses a = 0 and mu recovers a little
    assert np.all(np.diff(per_pulse) < 0)
    assert r.mu_q[i20] < 0.9
    assert r.mu_q[i60] > r.mu_q[i20] + 0.05  # recovery with T_rec = 50 s
    assert np.all(np.diff(r.mu_q[i20 + 5 :]) >= 0)
    assert np.all(r.mu_h == 1.0)  # unstimulated hamstrings keep full fitness
    # a fatigued muscle pulls less under the same stimulation as the fresh one
    fresh = simulate(leg, t, pw, fatigue=False)
    assert r.fq_n[i20 - 30 : i20].mean() < 0.95 * fresh.fq_n[i20 - 30 : i20].mean()
