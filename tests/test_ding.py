"""Ding's muscle model behind the seam (fes_gym.model.muscles): its equations against closed forms, its fast path
against LSODA, its fatigue, and the simulator's step API and refusals with it."""

import math

import numpy as np
import pytest

from fes_gym.model.muscles import DING, HUXLEY, MUSCLE_MODELS, muscle_model_named, muscle_model_of, with_muscle_model
from fes_gym.model.muscles.ding import DingMuscle, kernel
from fes_gym.model.muscles.ding.equations import E, force_length, force_velocity
from fes_gym.simulator import Stepper, simulate, simulate_batch
from fes_gym.subjects import load_subject


@pytest.fixture(scope="module")
def ding_leg():
    return with_muscle_model(load_subject("S6L"), "ding")


def bursts(duration_s=6.0, dt=0.01, pw=420.0):
    t = np.arange(0.0, duration_s, dt)
    return t, np.where((t % 2.0) < 1.0, pw, 0.0)


def test_registry_names_the_models():
    assert {"huxley", "ding"} <= set(MUSCLE_MODELS)  # a model added is one more entry, not this test's edit
    assert muscle_model_of(load_subject("S6L")) is HUXLEY
    with pytest.raises(ValueError, match="unknown muscle model 'hill'.*huxley, ding"):
        muscle_model_named("hill")


def test_models_survive_copies_and_pickles(ding_leg):
    """The models are compared by identity (``muscle_model_of(leg) is HUXLEY``): a deep-copied or pickled stepper
    (an env copied by a wrapper) keeps the registered objects."""
    import copy
    import pickle

    for model in (HUXLEY, DING):
        assert copy.deepcopy(model) is model and copy.copy(model) is model
        assert pickle.loads(pickle.dumps(model)) is model
    stepper = copy.deepcopy(Stepper(load_subject("S6L")))
    assert stepper.muscles is HUXLEY
    stepper.step(300.0)  # the Huxley path, not another model's
    assert pickle.loads(pickle.dumps(Stepper(ding_leg))).muscles is DING


def test_plausible_leg_scales_to_the_legs_forces(ding_leg):
    leg = load_subject("S6L")
    q = ding_leg.muscle_model.quadriceps
    assert q.a_scale_n_per_s == pytest.approx(4920.0 * leg.quadriceps.fcm_n / 248.0)
    assert q.alpha_tau1_per_n == pytest.approx(2.1e-5 * 248.0 / leg.quadriceps.fcm_n)
    # PW_min: the PW at which the pulse-width factor reaches 5 %: PD0 - PDt ln 0.95
    assert ding_leg.pw_min_us == pytest.approx(131.405 - 194.138 * math.log(0.95))
    assert with_muscle_model(ding_leg, "huxley").pw_min_us == pytest.approx(leg.pw_min_us)


@pytest.mark.parametrize("subject", ["S6L", "S9L"])
def test_fast_path_within_003_deg_of_lsoda(subject):
    leg = with_muscle_model(load_subject(subject), "ding")
    t, pw = bursts()
    ref = simulate(leg, t, pw, method="reference", rtol=1e-9, atol=1e-11)
    fast = simulate(leg, t, pw)
    assert ref.theta_deg.min() < leg.theta0_rad * 180 / math.pi - 20.0  # the bursts move the leg
    assert np.abs(fast.theta_deg - ref.theta_deg).max() < 0.03
    assert np.abs(fast.fq_n - ref.fq_n).max() < 0.5


def test_one_pulse_follows_eq1_closed_form(ding_leg):
    """After one pulse from rest, E = exp(-t/tauc) and CN = (t/tauc) exp(-t/tauc) (Eq. 1 with R_1 = 1)."""
    t = np.arange(0.0, 0.2, 0.001)
    pw = np.zeros_like(t)
    pw[0] = 420.0  # only the pulse at t = 0 (20 Hz: the next one at 50 ms sees PW 0)
    res = simulate(ding_leg, t, pw, method="reference", rtol=1e-10, atol=1e-12)
    tau_c = ding_leg.muscle_model.quadriceps.tau_c_s
    np.testing.assert_allclose(res.muscle_states["e_q"], np.exp(-t / tau_c), atol=1e-7)
    np.testing.assert_allclose(res.muscle_states["cn_q"], t / tau_c * np.exp(-t / tau_c), atol=1e-7)
    assert res.muscle_states["force_n_q"].max() > 1.0  # the twitch
    assert np.all(res.fh_n == 0.0)


def test_second_pulse_enhanced_by_r0():
    """Eq. 1: a pulse Delta after the last adds R = 1 + (R0 - 1) exp(-Delta / tauc), R0 = Km + 1.04."""
    p = np.zeros(kernel.N_PARAMS_DING)
    DingMuscle().write(p, kernel.DQ)
    DingMuscle().write(p, kernel.DH)
    x = np.zeros(kernel.N_STATE)
    since, alpha = np.array([-1.0, -1.0]), np.zeros(2)
    kernel._deliver(x, since, alpha, 420.0, 0.0, p)
    assert x[kernel.Q + E] == 1.0 and since[0] == 0.0 and since[1] == -1.0
    since[0] = 0.05
    kernel._deliver(x, since, alpha, 300.0, 0.0, p)
    assert x[kernel.Q + E] == pytest.approx(1.0 + 1.0 + (0.137 + 1.04 - 1.0) * math.exp(-0.05 / 0.011))
    assert alpha[0] == pytest.approx(1.0 - math.exp(-(300.0 - 131.405) / 194.138))  # Ding 2007's A(PD)


def test_below_pd0_no_force_and_no_pulse_no_motion(ding_leg):
    t = np.arange(0.0, 2.0, 0.01)
    weak = simulate(ding_leg, t, np.full(t.size, 120.0))  # below PD0 = 131 us
    assert weak.fq_n.max() == 0.0 and weak.muscle_states["cn_q"].max() > 0.3  # calcium, no force
    still = simulate(ding_leg, t, np.zeros(t.size))
    assert np.all(still.theta_deg == pytest.approx(90.0)) and still.fq_n.max() == 0.0


def test_fatigue_lowers_a_and_rests_recover(ding_leg):
    t = np.arange(0.0, 120.0, 0.02)
    pw = np.where(t < 60.0, 420.0, 0.0)
    tired = simulate(ding_leg, t, pw, fatigue=True)
    fresh = simulate(ding_leg, t, pw)
    a_q = tired.muscle_states["a_n_per_s_q"]
    i60 = np.searchsorted(t, 60.0)
    assert tired.mu_q[i60] < 0.6 and np.all(np.diff(a_q[:i60]) <= 1e-9)  # A falls while stimulated
    assert np.all(np.diff(a_q[i60 + 50:]) >= 0.0) and a_q[-1] > a_q[i60]  # and recovers at rest
    assert tired.muscle_states["tau1_s_q"][i60] > ding_leg.muscle_model.quadriceps.tau1_s  # Eq. 9: tau1 rises
    assert np.all(fresh.mu_q == 1.0)
    # recovery is Eq. 5's tau_fat: A - A_rest shrinks by exp(-Delta/tau_fat) once F has decayed
    a_rest = ding_leg.muscle_model.quadriceps.a_scale_n_per_s
    j, k = np.searchsorted(t, 70.0), np.searchsorted(t, 110.0)
    assert (a_q[k] - a_rest) / (a_q[j] - a_rest) == pytest.approx(math.exp(-40.0 / 127.0), rel=1e-3)
    with pytest.raises(ValueError, match="own parameters"):
        from fes_gym.model import FatigueParams
        simulate(ding_leg, t[:10], pw[:10], fatigue=FatigueParams(mu_min=0.5))


def test_hill_curves():
    assert force_velocity(0.0) == pytest.approx(1.0, abs=3e-3)
    assert abs(force_velocity(-1.0)) < 0.02  # no force at the maximal shortening speed
    assert force_velocity(0.5) > 1.2  # lengthening
    ls = np.linspace(0.4, 1.8, 141)
    fl = [force_length(v) for v in ls]
    assert 0.95 < ls[int(np.argmax(fl))] < 1.1 and max(fl) == pytest.approx(1.0, abs=0.05)


def test_stepper_equals_simulate(ding_leg):
    t = np.arange(0.0, 4.0, 0.05)
    pw = np.where((t % 2.0) < 1.0, 420.0, 0.0)
    res = simulate(ding_leg, t, pw)
    stepper = Stepper(ding_leg, control_dt_s=0.05)
    angles = [math.degrees(stepper.step(cmd).x[0]) for cmd in pw[:-1]]
    np.testing.assert_allclose(angles, res.theta_deg[1:], atol=1e-9)
    f_q, _ = stepper.torques_nm
    assert f_q == pytest.approx(res.tq_nm[-1], abs=1e-6)


@pytest.mark.parametrize("model", ["huxley", "ding"])
def test_torques_and_fitness_read_what_simulate_reports(model):
    """A model's ``torques_fitness`` (what the env and the MPC's closed loop read) is ``simulate``'s tq, th, mu."""
    leg = with_muscle_model(load_subject("S6L"), model)
    t = np.arange(0.0, 2.0, 0.05)
    pw = np.where(t < 1.0, 420.0, 200.0)
    res = simulate(leg, t, pw, pw[::-1], fatigue=True)
    stepper = Stepper(leg, control_dt_s=0.05, fatigue=True)
    for pw_q, pw_h in zip(pw[:-1], pw[::-1][:-1]):
        stepper.step(pw_q, pw_h)
    read = muscle_model_named(model).torques_fitness(stepper.state.x, stepper.p)
    np.testing.assert_allclose(read, [res.tq_nm[-1], res.th_nm[-1], res.mu_q[-1], res.mu_h[-1]], rtol=0, atol=1e-9)
    assert read[2] < 1.0


def test_safety_and_batch_refusals(ding_leg):
    t = np.arange(0.0, 1.0, 0.01)
    with pytest.raises(ValueError, match="exceeds PW_max"):
        simulate(ding_leg, t, np.full(t.size, 421.0))
    with pytest.raises(ValueError, match="batch API simulates the Huxley"):
        simulate_batch(ding_leg, 1.0, np.full((1, 25), 300.0))


def test_huxley_model_table_matches_its_leg():
    leg = load_subject("S9L")
    assert HUXLEY.muscle_values(leg, "quadriceps")["fcm_n"] == 500.0
    stronger = HUXLEY.with_muscle_values(leg, "quadriceps", {"fcm_n": 600.0})
    assert stronger.quadriceps.fcm_n == 600.0
    ding = with_muscle_model(leg, "ding")
    assert DING.with_muscle_values(ding, "hamstrings", {"pd0_us": 90.0}).muscle_model.hamstrings.pd0_us == 90.0


def test_a_third_muscle_model_gets_its_own_parameters_and_a_leg_file_refuses_what_it_cannot_hold(monkeypatch):
    """A newcomer's 'ding2' (a copy of Ding's package) was given Ding's parameters by with_muscle_model and ran as
    Ding silently; a leg file naming it loaded as Huxley's muscles."""
    from dataclasses import replace as dc_replace

    from fes_gym.model.muscles import with_muscle_model
    from fes_gym.model.muscles.ding import DingModel, ding_params_for
    from fes_gym.subjects import leg_from_text, leg_text

    class Ding2(DingModel):
        name = "ding2"

        def default_params(self, leg):
            return dc_replace(ding_params_for(leg), name="ding2")

    monkeypatch.setitem(MUSCLE_MODELS, "ding2", Ding2())
    leg = with_muscle_model(load_subject("S6L"), "ding2")
    assert leg.muscle_model.name == "ding2" and muscle_model_of(leg) is MUSCLE_MODELS["ding2"]
    with pytest.raises(ValueError, match="a leg file holds huxley or ding muscles, not the ding2 model's"):
        leg_text(leg)
    text = leg_text(load_subject("S6L")).replace("\n[joint]", 'muscle_model = "ding2"\n\n[joint]', 1)
    with pytest.raises(ValueError, match="muscle_model' = 'ding2': must be one of huxley, ding"):
        leg_from_text(text, "x.toml")
