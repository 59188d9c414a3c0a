"""KneeFES-v0 and the synthesis on a leg whose muscles follow Ding's model (muscle_model="ding"): the env's episode
is the simulator's, its observations lie in its space, it never delivers more than 420 us, what needs the Huxley
muscle refuses Ding in one ValueError line, and a synthesised pattern is deliverable and tracks (the MPC on Ding:
test_mpc_ding.py)."""

from __future__ import annotations

import warnings
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import fes_gym  # noqa: F401  (registers the env)
from fes_gym import ENV_ID, criteria
from fes_gym.envs.knee_fes import KneeFESEnv
from fes_gym.io import read_protocol
from fes_gym.model.muscles import with_muscle_model
from fes_gym.model.muscles.ding import kernel
from fes_gym.model.muscles.ding.equations import CN, K_M, T1, A, E, F
from fes_gym.simulator import Stepper, simulate
from fes_gym.subjects import load_subject
from fes_gym.synthesis import strategies as S
from fes_gym.synthesis.problem import PatternModel, SeamPatternModel, pattern_model, protocol_from_samples

PW_SAFETY_US = 420.0


@pytest.fixture(scope="module")
def ding_leg():
    return with_muscle_model(load_subject("S6L"), "ding")


def commands(n: int, seed: int = 0) -> np.ndarray:
    """Actions in [-1, 1] that move the leg: bursts of the quadriceps, some hamstrings, rests."""
    rng = np.random.default_rng(seed)
    a = np.full((n, 2), -1.0)
    a[: n // 2, 0] = rng.uniform(-0.2, 0.6, n // 2)
    a[n // 3: n // 2, 1] = rng.uniform(-1.0, 0.2, n // 2 - n // 3)
    return a


def run_episode(env, actions):
    obs, _ = env.reset(seed=0)
    seen, infos = [obs], []
    for a in actions:
        obs, _, terminated, truncated, info = env.step(a)
        seen.append(obs)
        infos.append(info)
        if terminated or truncated:
            break
    return np.array(seen), infos


@pytest.mark.parametrize("fatigue", [False, True])
def test_the_ding_env_is_the_stepper_and_simulate(ding_leg, fatigue):
    env = gym.make(ENV_ID, muscle_model="ding", fatigue=fatigue).unwrapped
    assert env.leg == ding_leg and env.leg.pw_min_us == ding_leg.pw_min_us
    actions = commands(env.n_steps)
    _, infos = run_episode(env, actions)
    tr = env.trajectory()
    pw_q, pw_h = tr["pw_q_us"][1:], tr["pw_h_us"][1:]  # the command held over each interval
    np.testing.assert_allclose(pw_q, (actions[:, 0] + 1.0) / 2.0 * env.pw_max_us, rtol=0, atol=1e-12)
    # the Stepper under the same commands: the same states, to the last bit
    stepper = Stepper(ding_leg, control_dt_s=env.control_dt, fatigue=fatigue)
    states = [stepper.state.x.copy()] + [stepper.step(q, h).x.copy() for q, h in zip(pw_q, pw_h)]
    np.testing.assert_array_equal(tr["theta_deg"], np.degrees(np.array(states)[:, 0]))
    assert tr["tq_nm"][-1] == pytest.approx(stepper.torques_nm[0], rel=1e-12, abs=1e-12)
    # simulate of the protocol (each command held until the next instant)
    t = tr["t_s"]
    sim = simulate(ding_leg, t, np.append(pw_q, 0.0), np.append(pw_h, 0.0), fatigue=fatigue)
    assert sim.muscle_model == "ding"
    for key in ("theta_deg", "dtheta_deg_s", "tq_nm", "th_nm", "mu_q", "mu_h"):
        np.testing.assert_allclose(tr[key], getattr(sim, key), rtol=0, atol=1e-8, err_msg=key)
    # the env's instant k is the end of interval k - 1, before the pulse at t_k that simulate's sample k has had
    for key in ("alpha_q", "alpha_h"):
        assert tr[key][0] == 0.0
        np.testing.assert_allclose(tr[key][1:], getattr(sim, key)[:-1], rtol=0, atol=1e-12, err_msg=key)
    assert np.ptp(tr["theta_deg"]) > 20.0 and tr["tq_nm"].max() > 1.0  # the commands moved the leg
    assert (tr["mu_q"][-1] < 0.999) if fatigue else np.all(tr["mu_q"] == 1.0)
    # the reward is Eq. 11's step cost on the simulated angle and recruitment
    k = 10
    expected = -env.control_dt * ((sim.theta_deg[k] - tr["ref_deg"][k]) ** 2 + sim.alpha_q[k - 1] ** 2
                                  + sim.alpha_h[k - 1] ** 2)
    assert tr["reward"][k] == pytest.approx(expected, rel=1e-9)
    assert infos[-1]["metrics"]["max_pw_q_us"] == pytest.approx(pw_q.max())


@pytest.mark.parametrize("observe", ["partial", "full"])
def test_observations_lie_in_the_space_and_full_shows_dings_states(observe):
    env = KneeFESEnv(muscle_model="ding", observe=observe, fatigue=True, obs_noise_deg=0.5)
    assert env.observation_space.shape == ((11 + 14,) if observe == "full" else (11,))
    rng = np.random.default_rng(3)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    for _ in range(60):
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1.5, 1.5, 2).astype(np.float32))
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        if terminated or truncated:
            obs, _ = env.reset()
    if observe == "full":
        x = env._stepper.state.x
        hidden = obs[11:]
        expected = [env._stepper.state.alpha[0], env._stepper.state.alpha[1]]
        for col, scale in ((E, None), (CN, None), (F, "fcm"), (A, "a"), (T1, "t1"), (K_M, "km")):
            for m, rest in ((kernel.Q, ding_rest(env.leg.muscle_model.quadriceps)),
                            (kernel.H, ding_rest(env.leg.muscle_model.hamstrings))):
                fcm = env.leg.quadriceps.fcm_n if m == kernel.Q else env.leg.hamstrings.fcm_n
                div = {None: 1.0, "fcm": fcm, "a": rest[0], "t1": rest[1], "km": rest[2]}[scale]
                expected.append(np.clip(x[m + col] / div, -10, 10))
        np.testing.assert_allclose(hidden, np.array(expected, np.float32), rtol=1e-6, atol=1e-7)
        assert hidden[8] < 1.0 and hidden[10] > 1.0  # fatigue: A below rest, tau1 above


def ding_rest(muscle):
    return muscle.a_scale_n_per_s, muscle.tau1_s, muscle.km


def test_gymnasium_checker_passes_on_the_ding_env():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID, muscle_model="ding", observe="full").unwrapped)


def test_the_ding_env_never_delivers_more_than_420_us(ding_leg):
    env = KneeFESEnv(muscle_model="ding", task="repetitive", control_dt=0.25)
    env.reset(seed=0)
    delivered = []
    for a in ([1e9, 1e9], [np.inf, -np.inf], [1.0, 1.0], [3.0, -7.0]) * 20:
        _, _, terminated, truncated, info = env.step(np.array(a))
        delivered += [info["pw_q_us"], info["pw_h_us"]]
        if terminated or truncated:
            env.reset()
    assert max(delivered) == pytest.approx(env.pw_max_us) and env.pw_max_us <= PW_SAFETY_US
    assert env.trajectory()["pw_q_us"].max() <= PW_SAFETY_US
    with pytest.raises(ValueError, match="patient-safety limit"):
        KneeFESEnv(subject=replace(ding_leg, pw_max_us=500.0), muscle_model="ding")


def test_fcm_and_randomize_scale_dings_force(ding_leg):
    leg = load_subject("S6L")
    updated = KneeFESEnv(muscle_model="ding", fcm="updated").leg
    assert updated == with_muscle_model(load_subject("S6L", "updated"), "ding")
    # a leg with its own Ding muscles keeps them; fcm scales their force by the new Fcm over the leg's
    own = replace(ding_leg, muscle_model=replace(ding_leg.muscle_model, quadriceps=replace(
        ding_leg.muscle_model.quadriceps, pd0_us=100.0)))
    moved = KneeFESEnv(subject=own, muscle_model="ding", fcm=2 * leg.fcm_first_n).leg
    assert moved.muscle_model.quadriceps.pd0_us == 100.0
    assert moved.muscle_model.quadriceps.a_scale_n_per_s == pytest.approx(
        2 * own.muscle_model.quadriceps.a_scale_n_per_s)
    env = KneeFESEnv(muscle_model="ding", randomize=True, task="track")
    drawn = set()
    for seed in range(6):
        _, info = env.reset(seed=seed)
        q = env.leg.muscle_model.quadriceps
        assert q.a_scale_n_per_s == pytest.approx(4920.0 * info["fcm_n"] / 248.0)
        drawn.add(env.leg.name)
        env.step(np.zeros(2))
    assert len(drawn) > 1


def test_sync_vector_env_runs_ding():
    envs = gym.make_vec(f"fes_gym:{ENV_ID}", num_envs=2, vectorization_mode="sync", muscle_model="ding")
    obs, _ = envs.reset(seed=4)
    single = gym.make(ENV_ID, muscle_model="ding")
    np.testing.assert_array_equal(obs[1], single.reset(seed=5)[0])
    for _ in range(5):
        obs, *_ = envs.step(np.full((2, 2), 0.3, np.float32))
        single_obs, *_ = single.step(np.full(2, 0.3, np.float32))
    np.testing.assert_array_equal(obs[1], single_obs)


def test_what_needs_the_huxley_muscle_refuses_ding(ding_leg):
    with pytest.raises(ValueError, match=r"own fatigue.*give fatigue=True or False"):
        KneeFESEnv(muscle_model="ding", fatigue={"mu_min": 0.5})
    KneeFESEnv(muscle_model="ding", fatigue={})  # SPEC 2's defaults: Ding's fatigue on, as simulate takes it
    with pytest.raises(ValueError, match=r"muscles follow the ding model; give muscle_model='ding'"):
        KneeFESEnv(subject=ding_leg)
    with pytest.raises(ValueError, match="invalid muscle_model 'hill'"):
        KneeFESEnv(muscle_model="hill")
    with pytest.raises(ValueError, match=r"PatternModel rolls out the Huxley muscle.*pattern_model"):
        PatternModel(ding_leg, 4, 0.25)


def test_seam_rollouts_are_the_simulator(ding_leg):
    model = pattern_model(ding_leg, 8, 0.25)
    assert isinstance(model, SeamPatternModel) and type(pattern_model(load_subject("S6L"), 8, 0.25)) is PatternModel
    z = np.random.default_rng(2).uniform(0.2, 1.0, model.n_vars)
    ev = model.evaluate(z)
    t, q, h = protocol_from_samples(*model.samples_us(z), 0.25)
    sim = simulate(ding_leg, t, q, h)
    np.testing.assert_allclose(ev.nominal.theta_deg, sim.theta_deg, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ev.nominal.alpha_q, sim.alpha_q, rtol=0, atol=1e-12)
    assert np.ptp(sim.theta_deg) > 10.0
    for b in (0, 5, 8, 15):  # restarted from a checkpoint == simulated from rest with z + dz
        z2 = z.copy()
        z2[b] += ev.dz[b]
        full = model.evaluate(z2, with_gradient=False).nominal
        np.testing.assert_allclose(ev.perturbed.theta_deg[b], full.theta_deg, rtol=0, atol=1e-9)
        assert np.max(np.abs(ev.perturbed.theta_deg[b] - ev.nominal.theta_deg)) > 1e-6  # the step moved it


@pytest.mark.parametrize("muscles", [(S.QUADRICEPS,), (S.QUADRICEPS, S.HAMSTRINGS)])
def test_synthesis_on_a_ding_leg_is_deliverable_and_tracks(ding_leg, muscles, tmp_path):
    t = np.arange(201) * 0.01
    ref = criteria.quintic_reference(t, 90.0, 50.0, 2.0)
    r = S.synthesize_tracking(ding_leg, ref, n_samples=8, sample_s=0.25, muscles=muscles)
    assert r.success, r.message
    pw = np.concatenate([r.pw_q_us, r.pw_h_us])
    assert np.all((pw == 0.0) | ((pw >= ding_leg.pw_min_us) & (pw <= PW_SAFETY_US)))
    assert np.count_nonzero(r.pw_q_us) >= 4 and (len(muscles) == 2 or not r.pw_h_us.any())
    tracked = criteria.nrmsd(S.replay(ding_leg, r).theta_deg, ref)
    unstimulated = criteria.nrmsd(simulate(ding_leg, t, np.zeros_like(t)).theta_deg, ref)
    assert tracked < 2.0 and tracked < 0.05 * unstimulated
    # the pattern as written says which muscle model it was planned for
    S.write_pattern(tmp_path / "p.csv", r, ding_leg)
    assert read_protocol(tmp_path / "p.csv").metadata["muscle_model"] == "ding"


def test_strategy1_plans_for_a_ding_leg(ding_leg):
    """The paper's first strategy (Eq. 11 on the quintic, both muscles, the paper's 10 % start: below PD0 the
    continuous solve sees no force, and the on/off search switches the samples on)."""
    r = S.STRATEGIES["1"](ding_leg, 1)
    assert r.success, r.message
    pw = np.concatenate([r.pw_q_us, r.pw_h_us])
    assert np.all((pw == 0.0) | ((pw >= ding_leg.pw_min_us) & (pw <= PW_SAFETY_US)))
    crit = S.pattern_criteria(S.replay(ding_leg, r), r.reference_deg)
    assert crit["nrmsd_pct"] < 1.0 and abs(crit["final_theta_deg"] - 30.0) < 1.0
