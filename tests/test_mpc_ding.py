"""The MPC (fes_gym.synthesis.mpc) on a leg whose muscles follow Ding's model: it tracks in closed loop, absorbs
Ding's fatigue that an offline plan cannot, re-estimates the quadriceps' force scale (A_rest, Ding's ``force_key``)
on a weaker leg, records Ding's fitness A / A_rest, and every pulse it commands is 0 or within [PW_min, 420 us]."""

from __future__ import annotations

import numpy as np
import pytest

from fes_gym import criteria
from fes_gym.model.muscles import muscle_model_of, with_muscle_model
from fes_gym.model.muscles.ding import kernel
from fes_gym.model.muscles.ding.equations import A
from fes_gym.model.muscles.ding.params import A_SCALE
from fes_gym.simulator import simulate
from fes_gym.subjects import load_subject
from fes_gym.synthesis import strategies as S
from fes_gym.synthesis.mpc import MPCController, pattern_policy, run_closed_loop
from fes_gym.synthesis.problem import pattern_model, protocol_from_samples

PW_SAFETY_US = 420.0


@pytest.fixture(scope="module")
def ding_leg():
    return with_muscle_model(load_subject("S6L"), "ding")


def quintic(t):
    return criteria.quintic_reference(t, 90.0, 50.0, 2.0)


def with_quadriceps_force(leg, factor: float):
    """The leg with its quadriceps' force scale (its muscle model's force_key) times ``factor``."""
    model = muscle_model_of(leg)
    force = model.muscle_values(leg, "quadriceps")[model.force_key]
    return model.with_muscle_values(leg, "quadriceps", {model.force_key: factor * force})


def assert_deliverable(run, leg):
    """Every commanded PW 0 or within [PW_min, 420 us]; the hamstrings (not stimulated) at 0."""
    pw = run.pw_q_us
    assert np.all((pw == 0.0) | ((pw >= leg.pw_min_us) & (pw <= PW_SAFETY_US))) and not run.pw_h_us.any()
    assert pw.max() > leg.pw_min_us  # it stimulated


def test_mpc_tracks_a_ding_leg_and_absorbs_its_fatigue(ding_leg):
    """Quintic 90 -> 50 deg in 2 s (3 s): measured NRMSD (%) MPC 0.60 fresh, 0.79 with Ding's fatigue; the offline
    plan (Eq. 18, 0.25 s samples) 0.09 fresh, 1.88 tired; no stimulation 77."""
    t = np.arange(301) * 0.01
    plan = S.synthesize_tracking(ding_leg, quintic(t), n_samples=12, sample_s=0.25, muscles=(S.QUADRICEPS,))
    assert plan.success, plan.message
    nrmsd = {}
    for fatigue in (False, True):
        ctrl = MPCController(ding_leg, quintic)
        run = run_closed_loop(ding_leg, ctrl.act, quintic, 3.0, fatigue=fatigue)
        assert_deliverable(run, ding_leg)
        offline = run_closed_loop(ding_leg, pattern_policy(plan.pw_q_us, plan.pw_h_us, 0.25), quintic, 3.0,
                                  fatigue=fatigue)
        nrmsd[fatigue] = run.nrmsd_pct, offline.nrmsd_pct
    unstimulated = run_closed_loop(ding_leg, pattern_policy(np.zeros(1), np.zeros(1), 3.0), quintic, 3.0).nrmsd_pct
    (fresh, planned_fresh), (tired, planned_tired) = nrmsd[False], nrmsd[True]
    assert unstimulated > 70.0 and max(fresh, tired) < 0.02 * unstimulated
    assert fresh < 1.0 and fresh < planned_fresh + 1.0  # roughly as the plan on the leg it was planned for
    assert tired < 1.2 and tired < 0.6 * planned_tired  # the feedback absorbs what the plan did not foresee


def test_mpc_reestimates_dings_force_scale_on_a_weaker_leg(ding_leg):
    """Planned on the leg, run on one whose A_scale is 0.7x (no fatigue: the truth is 0.7): measured, the estimate
    ends at 0.7000, and the adaptive MPC tracks the repetitive reference at NRMSD 0.67 %, the fixed one at 16.2 %."""
    plant = with_quadriceps_force(ding_leg, 0.7)
    ref = lambda t: criteria.repetitive_reference(t, 25.0, cycles=1)  # noqa: E731
    runs = {}
    for estimate in (True, False):
        ctrl = MPCController(ding_leg, ref, estimate_fcm=estimate)
        runs[estimate] = run_closed_loop(plant, ctrl.act, ref, 8.0), ctrl
    (adaptive, ctrl), (fixed, _) = runs[True], runs[False]
    scales = np.array(ctrl.fcm_scale_log)[:, 1]
    assert scales[0] == 1.0 and ctrl.fcm_scale == pytest.approx(0.7, rel=0.01)
    assert np.all(np.abs(scales[-40:] - 0.7) < 0.05 * 0.3)  # moved toward the truth and stayed there (last 2 s)
    assert adaptive.nrmsd_pct < 1.5 and adaptive.nrmsd_pct < 0.1 * fixed.nrmsd_pct
    for run in (adaptive, fixed):
        assert_deliverable(run, ding_leg)
        assert np.all(run.mu_q == 1.0)  # no fatigue: A at the plant's own A_rest


def test_closed_loop_records_dings_fitness_as_simulate_does(ding_leg):
    pw = np.array([0.0, 300.0, 420.0, 250.0, 0.0, 380.0])
    run = run_closed_loop(ding_leg, pattern_policy(pw, np.zeros_like(pw), 0.5), quintic, 3.0, fatigue=True)
    t, q, h = protocol_from_samples(pw, np.zeros_like(pw), 0.5)
    sim = simulate(ding_leg, t, q, h, fatigue=True)
    np.testing.assert_allclose(run.mu_q, sim.mu_q[::5], rtol=0, atol=1e-8)  # A / A_rest at each control instant
    np.testing.assert_allclose(run.theta_deg, sim.theta_deg[::5], rtol=0, atol=1e-8)
    assert run.mu_q[0] == 1.0 and run.mu_q[-1] < 0.99


@pytest.mark.parametrize("muscle_model", ["huxley", "ding"])
def test_a_force_factor_on_the_pattern_model_is_the_leg_with_that_force(muscle_model):
    """``fcm_scale`` scales the quadriceps' force where each model holds it (Huxley's Fcm and Kcm; Ding's A_rest and
    its state A): the rollouts of the leg whose force key is 0.7x."""
    leg = with_muscle_model(load_subject("S6L"), muscle_model)
    scaled = pattern_model(leg, 8, 0.25, fcm_scale=0.7)
    weaker = pattern_model(with_quadriceps_force(leg, 0.7), 8, 0.25)
    force = scaled.quadriceps_force
    if muscle_model == "ding":
        assert list(force.p_slots) == [kernel.DQ + A_SCALE] and list(force.x_slots) == [kernel.Q + A]
    else:
        assert force.p_slots.size == 2 and force.x_slots.size == 0  # Fcm and Kcm
    z = np.random.default_rng(1).uniform(0.3, 1.0, scaled.n_vars)
    ev, expected = scaled.evaluate(z), weaker.evaluate(z)
    np.testing.assert_allclose(ev.nominal.theta_deg, expected.nominal.theta_deg, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ev.perturbed.theta_deg, expected.perturbed.theta_deg, rtol=0, atol=1e-9)
    full = pattern_model(leg, 8, 0.25).evaluate(z, with_gradient=False).nominal.theta_deg
    assert np.max(np.abs(full - ev.nominal.theta_deg)) > 1.0  # the factor moved the leg
