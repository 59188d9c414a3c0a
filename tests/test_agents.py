"""Policies (PID, oracle replay, MPC wrapper, SB3), hyperparameters, train.py and evaluate.py logic."""

from __future__ import annotations

import csv
import json
import shutil

import gymnasium as gym
import numpy as np
import pytest

import fes_gym  # noqa: F401  (registers the env)
from agents.base import Policy, pw_to_action, rollout
from agents.hyperparams import algo_kwargs, algos_in_file, load_block
from agents.mpc import MPCPolicy
from agents.oracle import OracleReplay
from agents.pid import PIDPolicy, static_map
from fes_gym import ENV_ID, criteria
from fes_gym.envs.knee_fes import KneeFESEnv
from fes_gym.io import ProtocolError, write_protocol
from fes_gym.simulator import simulate

ADVERSARIAL_OBS = [np.full(11, np.inf), np.full(11, -np.inf), np.full(11, np.nan), np.full(11, 1e30),
                   np.array([10, -10] * 5 + [10.0])]


class ChaosController:
    """An MPC controller gone wrong: huge, infinite, negative and NaN pulse widths."""

    def __init__(self):
        self.k = 0

    def reset(self):
        self.k = 0

    def act(self, t_s, theta_deg, dtheta_deg_s):
        self.k += 1
        return [(1e9, -1e9), (np.inf, np.nan), (-np.inf, np.inf), (421.0, 5000.0)][self.k % 4]


def _sb3_policy(tmp_path):
    from stable_baselines3 import SAC

    from agents.sb3 import SB3Policy

    model = SAC("MlpPolicy", KneeFESEnv(), policy_kwargs={"net_arch": [8]}, seed=0, device="cpu")
    model.save(tmp_path / "sac_track_S6L.zip")
    (tmp_path / "sac_track_S6L.json").write_text(json.dumps({"algo": "sac", "env_kwargs": {}}), encoding="utf-8")
    return SB3Policy(tmp_path / "sac_track_S6L.zip")


def _residual_sb3_policy(tmp_path, stem="sac_residual", **config):
    """A residual SAC (agents/residual.py) saved as train.py saves it (``config``: more JSON entries), loaded
    for the plain env."""
    from stable_baselines3 import SAC

    from agents.residual import ResidualOnFeedforward
    from agents.sb3 import RESIDUAL_WRAPPER, SB3Policy

    model = SAC("MlpPolicy", ResidualOnFeedforward(KneeFESEnv()), policy_kwargs={"net_arch": [8]}, seed=0,
                device="cpu")
    model.save(tmp_path / f"{stem}.zip")
    cfg = {"algo": "sac", "env_kwargs": {}, "hyperparameters": {"env_wrapper": RESIDUAL_WRAPPER}, **config}
    (tmp_path / f"{stem}.json").write_text(json.dumps(cfg), encoding="utf-8")
    return SB3Policy(tmp_path / f"{stem}.zip")


def _integral_sb3_policy(tmp_path, stem="sac_integral"):
    """A SAC trained through agents.wrappers.IntegralFeedbackPW, saved as train.py saves it."""
    from stable_baselines3 import SAC

    from agents.sb3 import SB3Policy
    from agents.wrappers import IntegralFeedbackPW

    model = SAC("MlpPolicy", IntegralFeedbackPW(KneeFESEnv()), policy_kwargs={"net_arch": [8]}, seed=0, device="cpu")
    model.save(tmp_path / f"{stem}.zip")
    cfg = {"algo": "sac", "env_kwargs": {}, "hyperparameters": {"env_wrapper": "agents.wrappers.IntegralFeedbackPW"}}
    (tmp_path / f"{stem}.json").write_text(json.dumps(cfg), encoding="utf-8")
    return SB3Policy(tmp_path / f"{stem}.zip")


def _wrapped_sb3_policy(tmp_path, wrapper: str, stem: str):
    """A SAC trained through the wrapper ``agents.wrappers.<wrapper>``, saved as train.py saves it."""
    from stable_baselines3 import SAC

    from agents import wrappers
    from agents.sb3 import SB3Policy

    model = SAC("MlpPolicy", getattr(wrappers, wrapper)(KneeFESEnv()), policy_kwargs={"net_arch": [8]}, seed=1,
                device="cpu")
    model.save(tmp_path / f"{stem}.zip")
    cfg = {"algo": "sac", "env_kwargs": {}, "hyperparameters": {"env_wrapper": f"agents.wrappers.{wrapper}"}}
    (tmp_path / f"{stem}.json").write_text(json.dumps(cfg), encoding="utf-8")
    return SB3Policy(tmp_path / f"{stem}.zip")


def _policies(tmp_path) -> list[Policy]:
    t = np.arange(0, 5.0, 0.25)
    return [PIDPolicy(), OracleReplay(t, np.full_like(t, 1e6), np.full_like(t, -50.0)),
            MPCPolicy(lambda env: ChaosController()), _sb3_policy(tmp_path), _residual_sb3_policy(tmp_path),
            _integral_sb3_policy(tmp_path), _wrapped_sb3_policy(tmp_path, "IncrementalIntegralPW", "sac_incremental"),
            _wrapped_sb3_policy(tmp_path, "TorqueFractionIntegralPW", "sac_torque"),
            _wrapped_sb3_policy(tmp_path, "HistoryIntegralPW", "sac_history")]


def test_pw_to_action_inverts_the_env_map():
    assert pw_to_action([0.0, 210.0, 420.0], 420.0) == pytest.approx([-1.0, 0.0, 1.0])
    assert pw_to_action([1e9, -5.0], 420.0) == pytest.approx([1.0, -1.0])


@pytest.mark.slow
def test_no_policy_delivers_more_than_pw_max(tmp_path):
    """Every policy, fed adversarial observations, outputs a finite action in [-1, 1]; the env then
    never commands (nor recruits) more than a PW_max pulse."""
    for policy in _policies(tmp_path):
        env = policy.wrap(KneeFESEnv(fatigue=True))  # a trained model acts through its training wrapper
        obs, info = env.reset(seed=0)
        policy.reset(env.unwrapped)
        for k in range(40):
            if k % 3 == 2:
                obs = np.resize(ADVERSARIAL_OBS[k % len(ADVERSARIAL_OBS)], obs.shape).astype(np.float32)
            a = policy.act(obs, info)
            assert np.all(np.isfinite(a)) and a.min() >= -1.0 and a.max() <= 1.0, policy.name
            obs, _, term, trunc, info = env.step(a)
            assert max(info["pw_q_us"], info["pw_h_us"]) <= env.unwrapped.pw_max_us, policy.name
            if term or trunc:
                break
        tr = env.unwrapped.trajectory()
        assert max(tr["pw_q_us"].max(), tr["pw_h_us"].max()) <= env.unwrapped.pw_max_us <= 420.0


def test_oracle_replay_delivers_the_pattern_exactly(tmp_path):
    t = np.round(np.arange(0, 5.0, 0.01), 2)
    pw_q = np.where(t < 2.5, 250.0, 120.0)
    pw_h = np.where((t > 1.0) & (t < 3.0), 60.0, 0.0)
    path = tmp_path / "pattern.csv"
    write_protocol(path, t, pw_q, pw_h, metadata={"subject": "S6L", "strategy": "strategy1"})
    oracle = OracleReplay.from_protocol(path)
    assert oracle.subject == "S6L"
    env = gym.make(ENV_ID)
    _, traj = rollout(env, oracle)
    sim = simulate(env.unwrapped.leg, t, pw_q, pw_h)
    # the env samples every 0.05 s; the simulator every 0.01 s: compare on the common grid
    assert traj["theta_deg"][:-1] == pytest.approx(sim.theta_deg[::5], abs=1e-6)
    assert oracle.pw_at(10.0) == (0.0, 0.0)  # after the pattern: nothing stimulated


def test_oracle_refuses_an_unsafe_pattern_file(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("time_s,pw_quadriceps_us\n0.0,100\n0.01,900\n", encoding="utf-8")
    with pytest.raises(ProtocolError, match="420"):
        OracleReplay.from_protocol(path)
    with pytest.raises(ValueError, match="NaN"):
        OracleReplay([0.0, 1.0], [np.nan, 0.0])


def test_pid_tracks_the_nominal_quintic_and_absorbs_fatigue():
    m, traj = rollout(gym.make(ENV_ID), PIDPolicy())
    assert m["nrmsd_pct"] < 3.0 and not m["terminated"]
    assert abs(traj["theta_deg"][-1] - 30.0) < 3.0
    m_fat, _ = rollout(gym.make(ENV_ID, task="repetitive", muscles="quadriceps", fatigue=True), PIDPolicy())
    assert m_fat["nrmsd_pct"] < 6.0 and m_fat["max_pw_h_us"] == 0.0


def test_static_map_is_monotone_from_rest_to_full_extension():
    angle, pw = static_map(KneeFESEnv().leg, 0.05)
    assert angle[-1] == pytest.approx(90.0, abs=0.5) and pw[-1] == 0.0
    assert 15.0 < angle[0] < 30.0 and pw[0] == pytest.approx(420.0)  # SPEC 3: ~20 deg at full PW


@pytest.mark.slow
def test_hyperparams_build_sb3_models():
    from agents.sb3 import ALGOS

    env = KneeFESEnv()
    assert set(algos_in_file()) == set(ALGOS)  # a block for every algorithm of the registry, and no other
    for algo, cls in ALGOS.items():
        block = load_block(algo)
        assert block["policy"] == "MlpPolicy" and block["n_timesteps"] > 0
        kwargs = algo_kwargs(block)
        assert isinstance(kwargs["policy_kwargs"], dict)
        cls(block["policy"], env, device="cpu", **kwargs)  # every key is a valid constructor argument
    with pytest.raises(ValueError, match="no block for algo 'td3'"):
        load_block("td3")


@pytest.mark.parametrize("argv, message", [
    (["--algo", "dqn"], "invalid choice: 'dqn'"),
    (["--algo", "sac", "--subject", "S99"], "unknown subject 'S99'"),
    (["--algo", "sac", "--task", "walk"], "invalid choice: 'walk'"),
    (["--algo", "ppo", "--timesteps", "0"], "argument --timesteps: must be a whole number >= 1"),
    (["--algo", "ppo", "--ent-coef", "0.1"], "--ent-coef is an option of sac, tqc, crossq, sac_caps"),
    (["--algo", "sac", "--ent-coef", "-1"], "argument --ent-coef: must be a finite number > 0"),
    (["--algo", "sac", "--w-co", "-1"], "argument --w-co: must be a finite number >= 0"),
    (["--algo", "sac", "--init-from", "missing.zip"], "--init-from: no such model file missing.zip"),
    (["--algo", "ppo", "--target-entropy", "-3"], "--target-entropy is an option of sac, tqc, crossq, sac_caps"),
    (["--algo", "ppo", "--save-replay-buffer"], "--save-replay-buffer is an option of sac, tqc, crossq, sac_caps"),
    (["--algo", "sac", "--env-wrapper", "agents.wrappers.Nope"], "--env-wrapper: cannot use 'agents.wrappers.Nope'"),
    (["--algo", "sac", "--randomize", "last"], "invalid choice: 'last'"),
    (["--algo", "sac", "--randomize-subjects", "S9L"], "--randomize-subjects needs --randomize"),
    (["--algo", "sac", "--randomize", "--randomize-subjects", "S9X"], "--randomize-subjects: unknown leg 'S9X'"),
    (["--algo", "sac", "--hyperparams", "gamma"], "--hyperparams: expected KEY:VALUE, got 'gamma'"),
    (["--algo", "ppo", "--hyperparams", "tau:0.1"], "--hyperparams: unknown key 'tau' for ppo"),
    (["--algo", "sac", "--hyperparams", "gamma:[0.9"], "--hyperparams: gamma: cannot read value '[0.9'"),
])
def test_train_bad_arguments_exit_2_with_one_line(argv, message, capsys):
    import train

    with pytest.raises(SystemExit) as exc:
        train.parse_args(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and message in err and err.count("\n") == 1


@pytest.mark.parametrize("algo, item, message", [
    ("sac", "learning_rate:fast", "learning_rate: must be a finite number, got 'fast'"),
    ("sac", "learning_rate:lin_x",
     "learning_rate: 'lin_x' is neither a number nor lin_<start>[_after_<fraction>] with a start > 0 and a fraction"),
    ("ppo", "clip_range:lin_-0.2", "clip_range: 'lin_-0.2' is neither a number nor lin_<start>[_after_<fraction>]"),
    ("sac", "learning_rate:lin_3e-4_after_1", "learning_rate: 'lin_3e-4_after_1' is neither a number nor lin_"),
    ("sac", "learning_rate:lin_3e-4_after_x", "learning_rate: 'lin_3e-4_after_x' is neither a number nor lin_"),
    ("sac", "learning_rate:lin_3e-4_after_", "learning_rate: 'lin_3e-4_after_' is neither a number nor lin_"),
])
def test_train_refuses_a_hyperparameter_of_the_wrong_type(algo, item, message, tmp_path, capsys):
    import train

    rc = train.main(["--algo", algo, "--hyperparams", item, "--out-dir", str(tmp_path),
                     "--tb-dir", str(tmp_path / "tb")])  # refused before any env or model is built
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith(f"train.py: error: --hyperparams: {message}")
    assert not list(tmp_path.glob("*.zip"))


@pytest.mark.parametrize(("algo", "name", "own_key", "own_value"), [
    ("tqc", "TQC", "top_quantiles_to_drop_per_net", 2), ("crossq", "CrossQ", "policy_delay", 3),
    ("sac_caps", "CapsSAC", "lambda_temporal", 0.1)])
@pytest.mark.slow
def test_train_sb3_contrib_algo_runs_through_the_integral_wrapper_and_its_policy_stays_within_pw_max(
        tmp_path, algo, name, own_key, own_value):
    """train.py --algo tqc / crossq (sb3-contrib) / sac_caps (agents.caps): SAC's entropy options apply, the
    block's own keys reach the model; SB3Policy runs the model on the plain env."""
    import train
    from agents.sb3 import SB3Policy

    assert train.main(["--algo", algo, "--task", "repetitive", "--fatigue", "--env-wrapper",
                       "agents.wrappers.IntegralFeedbackPW", "--target-entropy", "-3", "--timesteps", "300",
                       "--eval-freq", "100000", "--hyperparams", "learning_starts:100", "--out-dir", str(tmp_path),
                       "--tb-dir", str(tmp_path / "tb"), "--name", algo]) == 0
    config = json.loads((tmp_path / f"{algo}.json").read_text(encoding="utf-8"))
    assert config["algo"] == algo and config["hyperparameters"][own_key] == own_value
    agent = SB3Policy(tmp_path / f"{algo}.zip")
    assert agent.name == name and agent.model.target_entropy == -3.0 and getattr(agent.model, own_key) == own_value
    env = gym.make(ENV_ID, task="repetitive", muscles="quadriceps", fatigue=True, subject="S9L")
    metrics, tr = rollout(env, agent)
    assert tr["pw_q_us"].max() <= 420.0 and metrics["max_pw_q_us"] <= 420.0


def test_train_writes_model_config_and_logs(tmp_path):
    import train
    from agents.sb3 import SB3Policy

    out = tmp_path / "models"
    train.main(["--algo", "sac", "--timesteps", "300", "--eval-freq", "200", "--out-dir", str(out),
                "--tb-dir", str(tmp_path / "tb"), "--task", "repetitive", "--fatigue",
                "--hyperparams", "gamma:0.9", "ent_coef:auto_0.005", "learning_rate:3e-4"])
    stem = "sac_repetitive_S6L"
    cfg = json.loads((out / f"{stem}.json").read_text(encoding="utf-8"))
    assert cfg["timesteps_done"] >= 300 and cfg["env_kwargs"]["muscles"] == "quadriceps"
    assert cfg["env_kwargs"]["fatigue"] is True and cfg["command"].startswith("python train.py --algo sac")
    # the block's env_kwargs (training-reward w_co) under the command-line options
    assert cfg["env_kwargs"]["w_co"] == load_block("sac")["env_kwargs"]["w_co"] > 0
    assert cfg["env_kwargs"]["task"] == "repetitive"
    assert cfg["hyperparameters"]["gamma"] == 0.9 and cfg["hyperparameters"]["ent_coef"] == "auto_0.005"
    assert cfg["hyperparameters"]["learning_rate"] == 3e-4
    assert (out / f"{stem}_progress.csv").exists()
    assert len(list((tmp_path / "tb").glob(f"{stem}_*/evaluations.npz"))) == 1  # this run's own folder
    agent = SB3Policy(out / f"{stem}.zip")
    assert agent.name == "SAC" and agent.model.action_space.shape == (1,)


def test_targets_are_judged_honestly():
    from lab.agents import evaluation

    def entry(nrmsd, e_mus=0.2):
        return {"available": True, "nrmsd_pct": nrmsd, "e_mus": e_mus}

    res = {"track_S6L": {"policies": {"SAC": entry(4.0, 0.35), "oracle": entry(1.0, 0.2)}}}
    for leg in fes_gym.SUBJECTS:
        res[f"repetitive_fatigue_{leg}"] = {"policies": {"SAC": entry(2.0), "MPC": entry(3.0),
                                                         "oracle": entry(5.0)}}
    res["repetitive_fatigue_S9R"]["policies"]["MPC"] = {"available": False, "reason": "no MPC"}
    res["repetitive_fatigue_S9L"]["policies"]["SAC-res"] = entry(2.6)
    found = {f.name: f for f in evaluation.findings(res)}
    # one training seed: a learned controller is not judged on it (over seeds: tests/test_aggregate.py)
    assert found["SAC-res, repetitive + fatigue, S9L"].holds is None  # ratio 0.52
    assert found["SAC-res, repetitive + fatigue, S9L"].measured["ratio_iqm"] == pytest.approx(0.52)
    assert "1 training seed(s)" in found["SAC-res, repetitive + fatigue, S9L"].note
    assert not any(n.startswith("SAC-res") and "S6L" in n for n in found)  # not run there: not judged
    assert found["SAC on nominal track S6L"].holds is False  # E_mus 1.75 x the oracle's
    assert found["SAC on nominal track S6L"].measured["e_mus_ratio"] == pytest.approx(1.75)
    assert found["SAC, repetitive + fatigue, S6L"].holds is None
    assert found["SAC, repetitive + fatigue, S6L"].measured["ratio_iqm"] == pytest.approx(0.4)
    assert found["MPC, repetitive + fatigue, S6L"].holds is False  # ratio 0.6
    assert found["MPC, repetitive + fatigue, S9R"].holds is None and found["MPC, repetitive + fatigue, S9R"].note
    # a track model within the ratios but trained too long misses the target
    res["track_S6L"]["policies"]["SAC"] = entry(1.0, 0.25)
    assert evaluation.findings(res, {"sac_track_S6L": {"wall_time_s": 1700}})[0].holds is True
    late = evaluation.findings(res, {"sac_track_S6L": {"wall_time_s": 2400}})[0]
    assert late.holds is False and late.measured["train_min"] == pytest.approx(40.0)


def test_scenarios_cover_the_comparison():
    from lab.agents import evaluation

    sc = evaluation.scenarios()
    assert sc["track_S6L"]["env"]["task"] == "track"
    assert {s["env"]["subject"] for n, s in sc.items() if n.startswith("repetitive_fatigue_")} == set(fes_gym.SUBJECTS)
    assert all(s["env"]["fatigue"] for n, s in sc.items() if "fatigue" in n)
    assert any(n.startswith("unseen_") for n in sc)
    assert all("SAC-res" in s["models"] for n, s in sc.items() if "repetitive" in n)
    assert criteria.repetitive_amplitude_deg("S9R") == 25.0


def test_the_real_mpc_stays_within_pw_max_even_on_absurd_measurements():
    """evaluate.py's MPC (fes_gym.synthesis.mpc behind MPCPolicy), fed observations at the bounds of the
    observation space (900 deg, 1800 deg/s), still commands a PW in [0, PW_max]."""
    from lab.agents import evaluation

    env = KneeFESEnv(fatigue=True)
    policy = evaluation.make_mpc(env)
    obs, info = env.reset(seed=0)
    policy.reset(env)
    for k in range(12):
        if k % 4 == 3:
            obs = np.array([10, 10] + [-10] * 9, np.float32)
        a = policy.act(obs, info)
        assert np.all(np.isfinite(a)) and a.min() >= -1.0 and a.max() <= 1.0
        obs, _, term, trunc, info = env.step(a)
        assert 0.0 <= min(info["pw_q_us"], info["pw_h_us"]) and max(info["pw_q_us"], info["pw_h_us"]) <= 420.0
        if term or trunc:
            break


def test_the_mpc_plans_against_the_env_reference():
    env = KneeFESEnv(task="repetitive", muscles="quadriceps", subject="S9R")
    env.reset(seed=0)
    t = np.array([0.0, 2.0, 4.0, 8.0, 30.0])
    ref = env.reference_deg(t)
    assert ref[:4] == pytest.approx(criteria.repetitive_reference(t[:4], 25.0), abs=1e-9)
    assert ref[-1] == pytest.approx(env.reference_grid_deg[-1])  # held after the grid


def test_rectified_action_map_and_sb3_policy_acts_through_it(tmp_path):
    from stable_baselines3 import SAC

    from agents.sb3 import SB3Policy
    from agents.wrappers import RectifiedPW, rectified

    assert rectified([-1.0, -0.3, 0.0, 0.5, 1.0, 7.0]) == pytest.approx([-1, -1, -1, 0.0, 1.0, 1.0])
    env = RectifiedPW(KneeFESEnv())
    env.reset(seed=0)
    info = env.step(np.array([-0.4, 0.5], np.float32))[-1]
    assert info["pw_q_us"] == 0.0 and info["pw_h_us"] == pytest.approx(0.5 * env.unwrapped.pw_max_us)
    model = SAC("MlpPolicy", KneeFESEnv(), policy_kwargs={"net_arch": [8]}, seed=0, device="cpu")
    model.save(tmp_path / "sac_x.zip")
    cfg = {"algo": "sac", "hyperparameters": {"env_wrapper": "agents.wrappers.RectifiedPW"}}
    (tmp_path / "sac_x.json").write_text(json.dumps(cfg), encoding="utf-8")
    agent, raw = SB3Policy(tmp_path / "sac_x.zip"), model.predict
    wrapped = agent.wrap(KneeFESEnv())  # the wrapper it was trained in, rebuilt from its JSON
    assert isinstance(wrapped, RectifiedPW)
    obs = wrapped.reset(seed=0)[0]
    assert agent.act(obs, {}) == pytest.approx(np.clip(raw(obs, deterministic=True)[0], -1.0, 1.0))
    cfg["hyperparameters"]["env_wrapper"] = "agents.wrappers.Unknown"
    (tmp_path / "sac_x.json").write_text(json.dumps(cfg), encoding="utf-8")
    with pytest.raises(ValueError, match="Unknown.*cannot be rebuilt"):
        SB3Policy(tmp_path / "sac_x.zip")


@pytest.mark.slow
def test_residual_agent_at_zero_is_the_oracle_and_stays_within_pw_max():
    from agents.residual import RESIDUAL_RANGE_US, ResidualOnFeedforward

    env = ResidualOnFeedforward(KneeFESEnv(fatigue=True))
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape == (15,)
    oracle = env.map.feedforward
    while True:  # b = 0: the feedforward exactly
        obs, _, term, trunc, info = env.step(np.zeros(2, np.float32))
        if term or trunc:
            break
    zero = env.unwrapped.trajectory()
    _, replayed = rollout(KneeFESEnv(fatigue=True), oracle)
    assert zero["theta_deg"] == pytest.approx(replayed["theta_deg"], abs=1e-9)
    assert oracle.source.startswith("synthesised") and "strategy1" in oracle.source  # now, or the plan cache
    # b = +1 adds the leg's range (RESIDUAL_RANGE_DEG over its sensitivity), capped at PW_max; NaN falls
    # back to the feedforward
    lo, hi = RESIDUAL_RANGE_US
    assert lo <= env.map.range_us[0] < hi and env.map.range_us.shape == (2,)
    env.reset(seed=0)
    for b in ([1.0, 1.0], [5.0, -5.0], [np.nan, np.nan]):
        t_s = env._t_s
        ff = np.array(oracle.pw_at(t_s))
        info = env.step(np.array(b, np.float32))[-1]
        want = np.clip(ff + np.clip(np.nan_to_num(b), -1, 1) * env.map.range_us, 0, env.unwrapped.pw_max_us)
        assert (info["pw_q_us"], info["pw_h_us"]) == pytest.approx(tuple(want), abs=1e-6)
        assert max(info["pw_q_us"], info["pw_h_us"]) <= env.unwrapped.pw_max_us <= 420.0


@pytest.mark.slow
def test_residual_range_is_leg_normalised_in_degrees():
    """b = 1 moves every leg's mean knee angle by about RESIDUAL_RANGE_DEG (static), whatever its sensitivity."""
    from agents.residual import RESIDUAL_RANGE_DEG, ResidualOnFeedforward

    ranges, moves = {}, {}
    for leg in ("S9R", "S9L"):
        runs = []
        for b in (0.0, 0.1):
            env = ResidualOnFeedforward(KneeFESEnv(subject=leg, task="repetitive", muscles="quadriceps"))
            env.reset(seed=0)
            while not any(env.step(np.array([b], np.float32))[2:4]):
                pass
            runs.append(env.unwrapped.trajectory()["theta_deg"])
        ranges[leg] = env.map.range_us[0]
        moves[leg] = float(np.mean(runs[0] - runs[1]))
    assert ranges["S9R"] > 3.0 * ranges["S9L"]  # S9R's knee moves about 4x less per us
    for leg in moves:  # b = 0.1: about 1 deg on both legs (linear enough over 0.1)
        assert moves[leg] == pytest.approx(0.1 * RESIDUAL_RANGE_DEG, rel=0.35), (leg, moves[leg])


def test_residual_error_integral_and_fcm_grid():
    from agents.residual import ResidualMap, planned_fcm_n
    from agents.wrappers import ERROR_INTEGRAL_SCALE_DEG_S, FINE_ERROR_SCALE_DEG
    from fes_gym.subjects import load_subject

    leg = load_subject("S9R")
    assert planned_fcm_n(leg) == leg.fcm_first_n  # nominal leg: exactly the oracle's plan
    for ratio in (0.8, 1.013, 3.3):
        planned = planned_fcm_n(leg.with_fcm(ratio * leg.fcm_first_n))
        assert abs(planned / (ratio * leg.fcm_first_n) - 1.0) <= 0.0151
    env = KneeFESEnv()
    env.reset(seed=0)
    m = ResidualMap()
    m.reset(env)
    obs = np.zeros(11, np.float32)
    obs[7] = 2.0 / 30.0  # a 2 deg error for 10 steps of 0.05 s: 1 deg s
    for _ in range(10):
        out = m.observation(obs, 0.0)
    assert out[-1] == pytest.approx(1.0 / ERROR_INTEGRAL_SCALE_DEG_S, rel=1e-5)
    assert out[-2] == pytest.approx(2.0 / FINE_ERROR_SCALE_DEG, rel=1e-5)
    assert out[-4] == pytest.approx(m.feedforward.pw_at(0.0)[0] / env.pw_max_us)
    with pytest.raises(ValueError, match="no feedforward for task 'random'"):
        bad = KneeFESEnv(task="random")
        bad.reset(seed=0)
        m.reset(bad)


def test_error_integral_observation_and_rectified_action():
    from agents.wrappers import ERROR_INTEGRAL_SCALE_DEG_S, FINE_ERROR_SCALE_DEG, IntegralFeedbackPW

    env = IntegralFeedbackPW(KneeFESEnv(task="repetitive", muscles="quadriceps", subject="S9R", fatigue=True))
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape == (12,) and obs[-1] == 0.0
    integral, pw_max = 0.0, env.unwrapped.pw_max_us
    for k in range(120):
        b = (-0.5, 0.3, 0.0, 7.0)[k % 4]  # rectified: PW 0, 0.3 PW_max, 0, PW_max (clipped)
        obs, _, term, trunc, info = env.step(np.array([b], np.float32))
        assert info["pw_q_us"] == pytest.approx(max(min(b, 1.0), 0.0) * pw_max) and info["pw_q_us"] <= pw_max
        integral += (info["ref_deg"] - info["theta_deg"]) * 0.05
        assert obs[-2] == pytest.approx((info["ref_deg"] - info["theta_deg"]) / FINE_ERROR_SCALE_DEG, abs=1e-4)
        assert obs[-1] == pytest.approx(np.clip(integral / ERROR_INTEGRAL_SCALE_DEG_S, -10, 10), abs=1e-4)
    assert abs(integral) > 1.0  # the episode's steady error did accumulate
    assert env.reset(seed=0)[0][-1] == 0.0  # a new episode starts a new integral


def test_integral_feedback_wrapper_never_delivers_more_than_pw_max():
    from agents.wrappers import IntegralFeedbackPW

    env = IntegralFeedbackPW(KneeFESEnv(fatigue=True))
    env.reset(seed=0)
    adversarial = [(1e12, 1e12), (np.inf, -np.inf), (-np.inf, np.inf), (1e300, -1e300), (3.0, 3.0)]
    for k in range(60):
        _, _, term, trunc, info = env.step(np.array(adversarial[k % len(adversarial)]))
        assert max(info["pw_q_us"], info["pw_h_us"]) <= env.unwrapped.pw_max_us <= 420.0
        if term or trunc:
            break
    with pytest.raises(ValueError, match="NaN"):
        env.reset(seed=0)
        env.step(np.array([np.nan, 0.0]))


def test_incremental_action_moves_the_pw_within_its_bounds():
    from agents.wrappers import PW_STEP_US, IncrementalIntegralPW

    env = IncrementalIntegralPW(KneeFESEnv(task="repetitive", muscles="quadriceps", subject="S9L", fatigue=True))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12,)
    pw_us, pw_max = 0.0, env.unwrapped.pw_max_us
    for k in range(60):
        b = (0.5, 1.0, -0.25, 9.0, -np.inf, 0.0)[k % 6]
        obs, _, term, trunc, info = env.step(np.array([b], np.float32))
        pw_us = min(max(pw_us + PW_STEP_US * float(np.clip(b, -1, 1)), 0.0), pw_max)
        assert info["pw_q_us"] == pytest.approx(pw_us, abs=1e-3) and info["pw_q_us"] <= pw_max <= 420.0
    assert env.reset(seed=0)[0][-1] == 0.0
    env.step(np.array([0.0], np.float32))
    assert env.unwrapped.trajectory()["pw_q_us"][-1] == 0.0  # a new episode starts at rest
    for _ in range(20):  # held at full rise, the PW saturates at PW_max
        _, _, _, _, info = env.step(np.array([1e30], np.float32))
    assert info["pw_q_us"] == pytest.approx(pw_max)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan], np.float32))


def test_incremental_sb3_policy_runs_the_model_as_it_was_trained(tmp_path):
    from agents.wrappers import IncrementalIntegralPW

    agent = _wrapped_sb3_policy(tmp_path, "IncrementalIntegralPW", "sac_incremental")
    assert agent.wrap(KneeFESEnv()).observation_space.shape == agent.model.observation_space.shape
    plain = _assert_runs_as_trained(agent, IncrementalIntegralPW)
    assert np.abs(np.diff(plain["pw_q_us"])).max() <= 60.0 + 1e-6  # each step moves the PW by PW_STEP_US at most


def test_torque_fraction_action_asks_each_leg_for_the_same_torque():
    from agents.wrappers import TORQUE_PER_GRAVITY, TorqueFractionIntegralPW
    from fes_gym.model.equations import recruitment_inverse_pw_us

    for subject in ("S6L", "S9L", "S9R"):
        env = TorqueFractionIntegralPW(KneeFESEnv(task="repetitive", muscles="quadriceps", subject=subject,
                                                  fatigue=True, fcm="updated"))
        obs, _ = env.reset(seed=0)
        assert obs.shape == (12,)
        leg, pw_max = env.unwrapped.leg, env.unwrapped.pw_max_us
        q = leg.quadriceps
        for b in (-0.5, 0.0, 0.004, 0.1, 0.25, 1.0, 9.0, -np.inf, np.inf):
            _, _, _, _, info = env.step(np.array([b], np.float32))
            # the first-identified Fcm (the leg's file), not the day's ("updated") Fcm in force
            torque_nm = max(min(b, 1.0), 0.0) * TORQUE_PER_GRAVITY * leg.static_torque_nm
            alpha = torque_nm / (leg.fcm_first_n * q.moment_arm_m)
            low = q.c1 / (1.0 + np.exp(q.c2 * q.c3))  # Eq. 3 at PW -> 0+: less is not delivered
            want = (0.0 if alpha <= low else pw_max if alpha >= q.c1
                    else min(recruitment_inverse_pw_us(alpha, q.c1, q.c2, q.c3, leg.pw_scale_us), pw_max))
            assert info["pw_q_us"] == pytest.approx(want, abs=1e-3) and 0.0 <= info["pw_q_us"] <= pw_max <= 420.0
        with pytest.raises(ValueError, match="NaN"):
            env.step(np.array([np.nan], np.float32))
    # the strong S9L quadriceps gets less PW for the same b than S6L's, and the weak S9R's saturates first
    pw = {}
    for subject in ("S6L", "S9L", "S9R"):
        env = TorqueFractionIntegralPW(KneeFESEnv(task="repetitive", muscles="quadriceps", subject=subject))
        env.reset(seed=0)
        pw[subject] = env.step(np.array([0.3], np.float32))[4]["pw_q_us"]
    assert pw["S9L"] < pw["S6L"] < pw["S9R"]


def test_torque_fraction_sb3_policy_runs_the_model_as_it_was_trained(tmp_path):
    from agents.wrappers import TorqueFractionIntegralPW

    agent = _wrapped_sb3_policy(tmp_path, "TorqueFractionIntegralPW", "sac_torque")
    _assert_runs_as_trained(agent, TorqueFractionIntegralPW)


def test_history_observation_repeats_the_last_steps_velocity_error_and_pw():
    from agents.wrappers import FINE_ERROR_SCALE_DEG, HISTORY_STEPS, HistoryIntegralPW, IntegralFeedbackPW
    from fes_gym.envs.knee_fes import ERROR_SCALE_DEG, OBS_DTHETA, OBS_ERROR, OBS_PREVIOUS_ACTION

    def moving(obs):
        fine = obs[OBS_ERROR] * ERROR_SCALE_DEG / FINE_ERROR_SCALE_DEG
        return [obs[OBS_DTHETA], float(np.clip(fine, -10.0, 10.0)), obs[OBS_PREVIOUS_ACTION]]

    make = dict(task="repetitive", muscles="quadriceps", subject="S9L", fatigue=True)
    env, integral = HistoryIntegralPW(KneeFESEnv(**make)), IntegralFeedbackPW(KneeFESEnv(**make))
    obs, _ = env.reset(seed=0)
    first, _ = integral.reset(seed=0)
    assert obs.shape == env.observation_space.shape == (12 + 3 * HISTORY_STEPS,)
    assert obs[:12] == pytest.approx(first) and obs[12:] == pytest.approx(moving(first) * HISTORY_STEPS)  # padded
    seen = [first]
    for k in range(40):
        b = np.array([(0.6, 0.1, -1.0, 0.3)[k % 4]], np.float32)
        obs, *_ = env.step(b)
        seen.append(integral.step(b)[0])
        assert obs[:12] == pytest.approx(seen[-1], abs=1e-6)  # IntegralFeedbackPW's observation, unchanged
        past = [seen[max(len(seen) - 2 - j, 0)] for j in range(HISTORY_STEPS)]  # newest first
        assert obs[12:] == pytest.approx(np.concatenate([moving(o) for o in past]), abs=1e-6)
    assert {round(float(v), 6) for v in obs[14::3]} == {round(2.0 * p - 1.0, 6) for p in (0.6, 0.0, 0.1)}  # steps 36-38
    assert env.reset(seed=0)[0] == pytest.approx(HistoryIntegralPW(KneeFESEnv(**make)).reset(seed=0)[0])


def test_history_sb3_policy_runs_the_model_as_it_was_trained(tmp_path):
    from agents.wrappers import HistoryIntegralPW

    agent = _wrapped_sb3_policy(tmp_path, "HistoryIntegralPW", "sac_history")
    assert agent.wrap(KneeFESEnv()).observation_space.shape == agent.model.observation_space.shape
    plain = _assert_runs_as_trained(agent, HistoryIntegralPW)
    assert max(plain["pw_q_us"].max(), plain["pw_h_us"].max()) <= 420.0


def _assert_runs_as_trained(agent, wrapper) -> dict:
    """``agent`` (an SB3Policy) given the plain env acts in the wrapper it was trained in, rebuilt from its JSON
    (with the wrapper's keywords): the same trajectory as its model stepped in ``wrapper`` by hand; returns it."""
    _, plain = rollout(KneeFESEnv(fatigue=True), agent)
    wrapped = wrapper(KneeFESEnv(fatigue=True))
    obs, _ = wrapped.reset(seed=0)
    while True:
        obs, _, term, trunc, _ = wrapped.step(agent.model.predict(obs, deterministic=True)[0])
        if term or trunc:
            break
    assert plain["theta_deg"] == pytest.approx(wrapped.unwrapped.trajectory()["theta_deg"], abs=1e-9)
    return plain


def test_integral_sb3_policy_runs_the_model_as_it_was_trained(tmp_path):
    from agents.wrappers import IntegralFeedbackPW

    agent = _integral_sb3_policy(tmp_path)
    assert agent.wrap(KneeFESEnv()).observation_space.shape == agent.model.observation_space.shape
    _assert_runs_as_trained(agent, IntegralFeedbackPW)
    # an env of other spaces (quadriceps only: one action, 10 + 2 observations) is refused, naming both
    with pytest.raises(ValueError, match=r"expects observations \(13,\) and actions \(2,\), the env has \(12,\)"):
        rollout(KneeFESEnv(muscles="quadriceps"), agent)
    # several envs with an observation wrapper are wrapped envs, not the native vector env (action maps only)
    from argparse import Namespace

    from agents.training import make_envs

    options = Namespace(subproc=False, seed=0, randomize=None, task="track")
    env, eval_env, _ = make_envs(options, {}, 2, IntegralFeedbackPW)
    assert env.observation_space.shape == eval_env.observation_space.shape == (13,)
    env.close()
    eval_env.close()


def test_residual_sb3_policy_runs_the_model_as_it_was_trained(tmp_path):
    from agents.residual import ResidualOnFeedforward

    agent = _residual_sb3_policy(tmp_path)
    assert agent.name == "SAC (residual)"
    assert agent.wrap(KneeFESEnv()).observation_space.shape == agent.model.observation_space.shape
    assert _assert_runs_as_trained(agent, ResidualOnFeedforward)["pw_q_us"].max() <= 420.0


@pytest.mark.slow
def test_noise_scenarios_report_every_draw(tmp_path):
    """A scenario with seeds runs each policy once per noise draw: the open-loop oracle ignores the sensor
    (s.d. 0), a feedback policy does not; the report shows mean +- s.d."""
    from lab.agents import evaluation
    from lab.agents.report import evaluation_markdown

    spec = {"env": {"task": "track", "muscles": "both", "fcm": "first", "subject": "S6L", "obs_noise_deg": 0.5},
            "strategy": "strategy1", "models": {}, "seeds": [0, 1, 2]}
    sources = evaluation.Sources(tmp_path / "models", tmp_path / "patterns")
    res, _ = evaluation.run_scenario("noisy_track", spec, sources, ("oracle", "PID"))
    pid, oracle = res["policies"]["PID"], res["policies"]["oracle"]
    assert len(pid["nrmsd_pct_seeds"]) == 3 and len(set(pid["nrmsd_pct_seeds"])) == 3 and pid["nrmsd_pct_sd"] > 0
    assert oracle["nrmsd_pct_sd"] == 0.0 and pid["max_pw_q_us"] <= 420.0
    assert {n for n in evaluation.scenarios() if n.startswith("noisy_")} == {f"noisy_repetitive_fatigue_{leg}"
                                                                            for leg in evaluation.NOISY_LEGS}
    report = evaluation.Evaluation("x", {"noisy_track": res}, {}, [], {}, {}, {"cpu_count": 2, "torch_threads": 1},
                                   wall_s=1.0)
    text = evaluation_markdown(report)
    assert f"| PID | {pid['nrmsd_pct_mean']:.2f} +- {pid['nrmsd_pct_sd']:.2f} |" in text and "3 draws" in text
    assert "2 CPU cores, 1 torch thread" in text


def test_train_missing_reruns_the_command_in_the_models_config(tmp_path):
    """evaluate.py --train-missing trains a short run of the command recorded beside the model (not of words
    read off its file name): seed, wrapper and randomisation as recorded, no --init-from."""
    from lab.agents import evaluation

    command = ("python train.py --algo sac --task repetitive --fatigue --randomize first --env-wrapper "
               "agents.residual.ResidualOnFeedforward --init-from old.zip --seed 1 --name x --out-dir /tmp/r")
    path = tmp_path / "odd_name.zip"
    argv = evaluation.retraining_argv({"command": command}, path)
    assert argv[argv.index("--env-wrapper") + 1] == "agents.residual.ResidualOnFeedforward"
    assert argv[argv.index("--seed") + 1] == "1" and "--init-from" not in argv and "old.zip" not in argv
    import train

    args = train.parse_args(argv)  # the last of a repeated option wins: the short run's
    assert (args.timesteps, args.max_minutes, args.name, args.out_dir) == (20000, 2.0, "odd_name", tmp_path)
    assert args.randomize == "first" and args.fatigue and args.task == "repetitive"
    seen = []
    path.with_suffix(".json").write_text(json.dumps({"command": command}), encoding="utf-8")
    with pytest.raises(evaluation.Unavailable, match="no committed model"):  # the stand-in trains nothing
        evaluation.load_agent(path, KneeFESEnv(), seen.append)
    assert seen == [argv]
    with pytest.raises(evaluation.Unavailable, match="no train.py command"):
        evaluation.retraining_argv({}, path)


def test_sb3_policy_reads_the_algorithm_from_the_model_not_its_file_name(tmp_path):
    from stable_baselines3 import PPO

    from agents.sb3 import SB3Policy, saved_algo

    PPO("MlpPolicy", KneeFESEnv(), n_steps=64, batch_size=32, seed=0, device="cpu").save(tmp_path / "sac_named.zip")
    assert saved_algo(tmp_path / "sac_named.zip") == "ppo"  # no JSON config: the model's own record decides
    assert SB3Policy(tmp_path / "sac_named.zip").name == "PPO"
    from sb3_contrib import TQC, CrossQ
    from stable_baselines3 import SAC

    from agents.caps import CapsSAC

    for algo, cls in (("a", SAC), ("b", TQC), ("c", CrossQ), ("d", CapsSAC)):
        cls("MlpPolicy", KneeFESEnv(), policy_kwargs={"net_arch": [8]}, device="cpu").save(tmp_path / f"{algo}.zip")
    # TQC and CapsSAC have all of SAC's arguments
    assert [saved_algo(tmp_path / f"{algo}.zip") for algo in "abcd"] == ["sac", "tqc", "crossq", "sac_caps"]
    import zipfile

    with zipfile.ZipFile(tmp_path / "empty.zip", "w") as z:
        z.writestr("data", "{}")
    with pytest.raises(ValueError, match="cannot tell which of sac, ppo, tqc, crossq, sac_caps saved it"):
        saved_algo(tmp_path / "empty.zip")
    (tmp_path / "junk.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="junk.zip: not a saved SB3 model"):
        SB3Policy(tmp_path / "junk.zip")


def test_training_setting_is_read_from_the_config():
    from lab.agents.evaluation import training_setting

    cfg = {"env_kwargs": {"task": "repetitive", "fatigue": True, "w_co": 1.0, "randomize": {"fcm_around": "first"}},
           "hyperparameters": {"env_wrapper": "agents.wrappers.RectifiedPW"}}
    assert training_setting(cfg) == ("repetitive, 5 legs drawn, Fcm within 20 % of the identified values, fatigue on, "
                                     "training reward w_co 1, wrapper agents.wrappers.RectifiedPW")
    weighted = {"env_kwargs": {"task": "repetitive", "randomize": {"subjects": ["S6L", "S9L", "S9L", "S10R"]}}}
    assert training_setting(weighted).startswith("repetitive, legs S6L S9L x2/4 S10R drawn, Fcm within 20 % of the "
                                                 "identified and validation-day values")
    plain = training_setting({"env_kwargs": {"task": "track", "subject": "S6L", "fcm": "updated"}})
    assert plain == "track, S6L, Fcm updated, fatigue off, training reward w_co 0, wrapper none"


def test_randomize_subjects_weights_the_legs_drawn():
    """--randomize-subjects reaches the env as its randomize dict; a leg listed twice is drawn twice as often."""
    import gymnasium as gym

    import train
    from agents.sb3 import env_kwargs_of

    args = train.parse_args(["--algo", "sac", "--task", "track", "--randomize", "first",
                             "--randomize-subjects", "S6L", "S9L", "S9L"])
    kwargs = env_kwargs_of(args)
    assert kwargs["randomize"] == {"fcm_around": "first", "subjects": ["S6L", "S9L", "S9L"]}
    assert env_kwargs_of(train.parse_args(["--algo", "sac", "--randomize"]))["randomize"] is True
    env = gym.make("fes_gym:KneeFES-v0", **kwargs)
    names = []
    for k in range(300):
        env.reset(seed=k)
        names.append(env.unwrapped.leg.name)
    assert set(names) == {"S6L", "S9L"}
    assert 0.58 < names.count("S9L") / len(names) < 0.75  # 2/3 expected; s.d. 0.027 over 300 draws


@pytest.mark.slow
def test_a_continued_model_takes_the_commands_hyperparameters(tmp_path):
    """--init-from loads the weights, but the command's --hyperparams / --target-entropy apply (they did not:
    SB3's load kept the saved ones, while the JSON recorded the command's)."""
    from stable_baselines3 import SAC

    import train

    common = ["--algo", "sac", "--timesteps", "200", "--eval-freq", "1000", "--tb-dir", str(tmp_path / "tb"),
              "--out-dir", str(tmp_path)]
    assert train.main([*common, "--name", "first", "--hyperparams", "gamma:0.95", "learning_starts:50"]) == 0
    assert train.main([*common, "--name", "second", "--init-from", str(tmp_path / "first.zip"),
                       "--target-entropy", "-3", "--hyperparams", "gamma:0.9", "learning_rate:1e-4"]) == 0
    model = SAC.load(tmp_path / "second.zip", device="cpu")
    assert model.target_entropy == -3.0 and model.gamma == 0.9 and model.lr_schedule(1.0) == 1e-4
    cfg = json.loads((tmp_path / "second.json").read_text(encoding="utf-8"))
    assert cfg["hyperparameters"]["gamma"] == 0.9 and cfg["init_from"]["model"].endswith("first.zip")
    assert train.main([*common, "--name", "third", "--init-from", str(tmp_path / "first.zip"),
                       "--hyperparams", "policy_kwargs:dict(net_arch=[8])"]) == 2
    # rl-zoo3's lin_<start>: the rate falls linearly to 0 over the continued run
    assert train.main([*common, "--name", "fourth", "--init-from", str(tmp_path / "first.zip"),
                       "--hyperparams", "learning_rate:lin_1e-4"]) == 0
    model = SAC.load(tmp_path / "fourth.zip", device="cpu")
    assert model.lr_schedule(1.0) == pytest.approx(1e-4) and model.lr_schedule(0.25) == pytest.approx(2.5e-5)


def test_a_held_then_linear_rate_is_the_constant_rate_until_its_fraction_then_falls_to_zero():
    """lin_<start>_after_<fraction>: the constant-rate run step for step over its first part (so a run can
    extend a constant-rate one and anneal only its end), then linear to 0 at the run's end."""
    from agents.hyperparams import linear_schedule

    rate = linear_schedule("learning_rate", "lin_3e-4_after_0.6")
    assert rate(1.0) == rate(0.41) == 3e-4  # the same float as the constant run's
    assert rate(0.2) == pytest.approx(1.5e-4) and rate(0.0) == 0.0 and rate(-0.01) == 0.0


@pytest.mark.slow
def test_a_saved_replay_buffer_is_loaded_by_the_continued_run(tmp_path, capsys):
    """--save-replay-buffer writes the final buffer beside the model; --init-from that model starts with it
    (a continued SAC run had restarted from an empty buffer and fell back); a file that is not a buffer, or
    one of other observations, is refused on one line."""
    import train

    common = ["--algo", "sac", "--timesteps", "300", "--eval-freq", "150", "--tb-dir", str(tmp_path / "tb"),
              "--out-dir", str(tmp_path), "--hyperparams", "learning_starts:50"]
    assert train.main([*common, "--name", "first", "--save-replay-buffer"]) == 0
    first = json.loads((tmp_path / "first.json").read_text(encoding="utf-8"))
    assert first["replay_buffer_saved"] is True and first["timesteps_done"] >= 300
    assert train.main([*common, "--name", "second", "--init-from", str(tmp_path / "first.zip")]) == 0
    cfg = json.loads((tmp_path / "second.json").read_text(encoding="utf-8"))
    assert cfg["init_from"]["replay_buffer_transitions"] == first["timesteps_done"]  # every step of the first run
    assert cfg["replay_buffer_saved"] is False
    assert not (tmp_path / "second_replay_buffer.pkl").exists()
    assert train.main([*common, "--name", "third", "--init-from", str(tmp_path / "second.zip")]) == 0
    third = json.loads((tmp_path / "third.json").read_text(encoding="utf-8"))
    assert third["init_from"]["replay_buffer_transitions"] is None  # no buffer beside second.zip: a new one
    # the chain first -> second -> third: nested records, steps summed, one learning curve counted on
    assert third["init_from"]["init_from"]["model"].endswith("first.zip")
    assert third["timesteps_total"] == sum(c["timesteps_done"] for c in (first, cfg, third))
    steps = [int(float(r["time/total_timesteps"])) for r in csv.DictReader(
        (tmp_path / "third_progress.csv").open(encoding="utf-8")) if r.get("time/total_timesteps")]
    offsets = (0, first["timesteps_done"], first["timesteps_done"] + cfg["timesteps_done"])
    assert steps == [offset + k for offset in offsets for k in (150, 300)]  # two evaluations in each run
    (tmp_path / "second_replay_buffer.pkl").write_bytes(b"not a pickle")
    capsys.readouterr()
    assert train.main([*common, "--name", "fourth", "--init-from", str(tmp_path / "second.zip")]) == 2
    err = capsys.readouterr().err.strip()
    assert "second_replay_buffer.pkl: not a replay buffer" in err and "\n" not in err
    assert not (tmp_path / "fourth.zip").exists()
    wide = [*common, "--env-wrapper", "agents.wrappers.IntegralFeedbackPW"]  # two more observation slots
    assert train.main([*wide, "--name", "wide"]) == 0
    shutil.copyfile(tmp_path / "first_replay_buffer.pkl", tmp_path / "wide_replay_buffer.pkl")
    capsys.readouterr()
    assert train.main([*wide, "--name", "fifth", "--init-from", str(tmp_path / "wide.zip")]) == 2
    err = capsys.readouterr().err.strip()
    assert "wide_replay_buffer.pkl: replay buffer of observations" in err and "the model's are" in err
    assert "\n" not in err and not (tmp_path / "fifth.zip").exists()


def test_residual_range_scales_the_correction_and_is_rebuilt_from_the_config(tmp_path):
    """--residual-range-deg 5: b = 1 adds half the default range on every muscle; SB3Policy rebuilds that map
    from the JSON (a model without the entry keeps the default), and PW stays within PW_max."""
    from agents.residual import RESIDUAL_RANGE_DEG, ResidualMap

    env = KneeFESEnv()
    env.reset(seed=0)
    default, half = ResidualMap(), ResidualMap(RESIDUAL_RANGE_DEG / 2)
    default.reset(env)
    half.reset(env)
    assert half.range_us == pytest.approx(default.range_us / 2)
    assert (half.action([1.0, 1.0], 0.0) + 1) / 2 * env.pw_max_us == pytest.approx(
        np.clip(np.array(half.feedforward.pw_at(0.0)) + half.range_us, 0, env.pw_max_us))
    for bad in (0.0, -1.0, float("nan"), "5", None, True):
        with pytest.raises(ValueError, match="residual range must be"):
            ResidualMap(bad)
    assert _residual_sb3_policy(tmp_path, "r5", residual_range_deg=5.0).wrapper_kwargs["range_deg"] == 5.0
    assert _residual_sb3_policy(tmp_path, "old").wrapper_kwargs["range_deg"] == RESIDUAL_RANGE_DEG
    for bad in (None, "wide", -5.0):  # a corrupted config names its file and the value, on one line
        with pytest.raises(ValueError, match=r"bad\.json: residual_range_deg must be .* got " + repr(bad)):
            _residual_sb3_policy(tmp_path, "bad", residual_range_deg=bad)


def test_residual_range_is_kept_by_a_continued_model_and_refused_without_the_wrapper(tmp_path, capsys):
    from argparse import Namespace

    import train
    from agents.training import HyperparameterError, inherit_residual_options

    saved = {"residual_range_deg": 5.0, "residual_change_weight": 1.0}
    (tmp_path / "r5.json").write_text(json.dumps(saved), encoding="utf-8")
    options = Namespace(init_from=tmp_path / "r5.zip", residual_range_deg=None, residual_change_weight=None)
    inherit_residual_options(options)
    assert (options.residual_range_deg, options.residual_change_weight) == (5.0, 1.0)
    options = Namespace(init_from=tmp_path / "r5.zip", residual_range_deg=3.0, residual_change_weight=0.0)
    inherit_residual_options(options)  # the command's own win
    assert (options.residual_range_deg, options.residual_change_weight) == (3.0, 0.0)
    (tmp_path / "bad.json").write_text(json.dumps({"residual_range_deg": "wide"}), encoding="utf-8")
    with pytest.raises(HyperparameterError, match=r"bad\.json: residual_range_deg must be a finite number of "
                                                  r"degrees > 0, got 'wide'"):
        inherit_residual_options(Namespace(init_from=tmp_path / "bad.zip", residual_range_deg=None))
    (tmp_path / "neg.json").write_text(json.dumps({"residual_change_weight": -1.0}), encoding="utf-8")
    with pytest.raises(HyperparameterError, match=r"neg\.json: residual_change_weight must be a finite number >= 0, "
                                                  r"got -1\.0"):
        inherit_residual_options(Namespace(init_from=tmp_path / "neg.zip", residual_range_deg=None,
                                           residual_change_weight=None))
    for argv, message in ((["--residual-change-weight", "1"], "--residual-change-weight needs --env-wrapper "
                           "agents.residual.ResidualOnFeedforward"),
                          (["--residual-range-deg", "5"], "--residual-range-deg needs --env-wrapper "
                           "agents.residual.ResidualOnFeedforward"),
                          (["--env-wrapper", "agents.residual.ResidualOnFeedforward", "--residual-range-deg", "0"],
                           "--residual-range-deg: ")):
        with pytest.raises(SystemExit) as exit_info:
            train.parse_args(["--algo", "sac", *argv])
        assert exit_info.value.code == 2 and message in capsys.readouterr().err


def test_target_entropy_final_moves_the_target_linearly_over_the_run(tmp_path, capsys):
    import csv

    from stable_baselines3 import SAC

    import train

    common = ["--algo", "sac", "--timesteps", "400", "--eval-freq", "1000", "--tb-dir", str(tmp_path / "tb"),
              "--out-dir", str(tmp_path), "--hyperparams", "learning_starts:50", "train_freq:50", "gradient_steps:1"]
    assert train.main([*common, "--name", "anneal", "--target-entropy", "-1", "--target-entropy-final", "-3"]) == 0
    assert SAC.load(tmp_path / "anneal.zip", device="cpu").target_entropy == pytest.approx(-3.0)
    with open(tmp_path / "anneal_progress.csv", encoding="utf-8") as f:
        rows = [(float(r["time/total_timesteps"]), float(r["train/target_entropy"])) for r in csv.DictReader(f)
                if r.get("train/target_entropy")]
    assert rows and all(target == pytest.approx(-1.0 - 2.0 * steps / 400, abs=0.02) for steps, target in rows)
    assert json.loads((tmp_path / "anneal.json").read_text(encoding="utf-8"))["target_entropy_final"] == -3.0
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        train.parse_args([*common, "--name", "x", "--ent-coef", "0.1", "--target-entropy-final", "-3"])
    assert exit_info.value.code == 2 and "needs the automatic entropy coefficient" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        train.parse_args(["--algo", "ppo", "--target-entropy-final", "-3"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "--target-entropy-final is an option of sac, tqc, crossq, sac_caps" in err
    assert train.main([*common, "--name", "y", "--hyperparams", "ent_coef:0.1", "--target-entropy-final", "-3"]) == 2
    assert "--target-entropy-final: the entropy coefficient is fixed" in capsys.readouterr().err


def test_averaged_actor_eval_keeps_a_moving_average_and_evaluates_and_saves_it(tmp_path):
    """AveragedActorEval: each env step moves the average 1/horizon of the way to the actor's weights; at an
    evaluation the saved best model carries the average, and the actor that learns is left as it was."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure

    from agents.sb3 import AveragedActorEval

    env = make_vec_env("fes_gym:KneeFES-v0", n_envs=1, seed=0, env_kwargs={"task": "track"})
    eval_env = make_vec_env("fes_gym:KneeFES-v0", n_envs=1, seed=1, env_kwargs={"task": "track"})
    model = SAC("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [8, 8]})
    model.set_logger(configure(None, []))
    first = [t.clone() for t in model.actor.state_dict().values()]
    callback = AveragedActorEval(eval_env, horizon_steps=4, eval_freq=2, n_eval_episodes=1,
                                 best_model_save_path=str(tmp_path), deterministic=True, verbose=0)
    callback.init_callback(model)
    with torch.no_grad():
        for t in model.actor.state_dict().values():
            t.fill_(1.0)
    assert callback.on_step()  # no evaluation: the average moves a quarter of the way to 1
    for average, start in zip(callback.average, first):
        assert torch.allclose(average, start + 0.25 * (1.0 - start))
    assert callback.on_step()  # the evaluation, of the average (moved once more), which is saved as the best
    expected = [start + (1.0 - 0.75 ** 2) * (1.0 - start) for start in first]
    assert all(torch.allclose(average, e) for average, e in zip(callback.average, expected))
    assert all(bool((t == 1.0).all()) for t in model.actor.state_dict().values())  # the learner, as it was
    saved = SAC.load(tmp_path / "best_model.zip", device="cpu").actor.state_dict().values()
    assert all(torch.allclose(s, e) for s, e in zip(saved, expected))
    assert not torch.allclose(expected[0], torch.ones_like(expected[0]))


def test_average_actor_steps_is_recorded_and_the_saved_actor_is_not_the_final_one(tmp_path, capsys):
    import torch
    from stable_baselines3 import SAC

    import train

    common = ["--algo", "sac", "--timesteps", "400", "--eval-freq", "400", "--tb-dir", str(tmp_path / "tb"),
              "--out-dir", str(tmp_path), "--hyperparams", "learning_starts:50", "train_freq:50", "gradient_steps:5"]
    assert train.main([*common, "--name", "avg", "--average-actor-steps", "200"]) == 0
    config = json.loads((tmp_path / "avg.json").read_text(encoding="utf-8"))
    assert config["average_actor_steps"] == 200 and config["saved"] == "best periodic evaluation"
    saved = SAC.load(tmp_path / "avg.zip", device="cpu").actor.state_dict()
    final = SAC.load(tmp_path.joinpath(config["run_dir"], "final_model.zip"), device="cpu").actor.state_dict()
    assert not all(torch.allclose(saved[k], final[k]) for k in final)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        train.parse_args(["--algo", "ppo", "--average-actor-steps", "100"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "--average-actor-steps is an option of sac, tqc, crossq, sac_caps" in err
    with pytest.raises(SystemExit) as exit_info:
        train.parse_args(["--algo", "sac", "--average-actor-steps", "0"])
    assert exit_info.value.code == 2 and "--average-actor-steps" in capsys.readouterr().err


def test_residual_change_weight_penalises_the_corrections_step_to_step_change():
    """--residual-change-weight W: the training reward loses W * sum((b_k - b_(k-1))^2), b_(-1) = 0; the env's
    own reward and the PW are those of the unweighted wrapper."""
    from agents.residual import ResidualOnFeedforward

    plain, weighted = ResidualOnFeedforward(KneeFESEnv()), ResidualOnFeedforward(KneeFESEnv(), change_weight=2.0)
    plain.reset(seed=0)
    weighted.reset(seed=0)
    for b, penalty in (([0.5, 0.5], 2.0 * 0.5), ([-0.5, -0.5], 2.0 * 2.0), ([-0.5, -0.5], 0.0)):
        _, r_plain, *_, info_plain = plain.step(np.array(b, np.float32))
        _, r_weighted, *_, info_weighted = weighted.step(np.array(b, np.float32))
        assert r_plain - r_weighted == pytest.approx(penalty)
        assert info_weighted["pw_q_us"] == info_plain["pw_q_us"]
    for bad in (-1.0, float("inf"), "1"):
        with pytest.raises(ValueError, match="residual change weight must be"):
            ResidualOnFeedforward(KneeFESEnv(), change_weight=bad)


def test_critic_check_branches_share_their_noise(tmp_path):
    """lab.agents.critic_check: with common random numbers the two branches' soft returns differ only through the
    moved action, so both differences vanish with delta (without them dG would be the noise, not ~0)."""
    from lab.agents.critic_check import check_critic

    _integral_sb3_policy(tmp_path)
    model = tmp_path / "sac_integral.zip"
    tiny = check_critic(model, subject="S6L", delta=1e-7, n_states=3, n_samples=3, horizon=4)
    moved = check_critic(model, subject="S6L", delta=1.0, n_states=3, n_samples=3, horizon=4)
    assert tiny.dg.shape == tiny.dq.shape == (3,) and np.all(moved.dg_se >= 0.0)
    assert np.abs(tiny.dg).max() < 1e-4 and np.abs(tiny.dq).max() < 1e-5
    assert np.abs(moved.dg).max() > 100 * np.abs(tiny.dg).max() and np.abs(moved.dq).max() > 0.0
    assert "S6L delta 1 " in moved.summary() and "3 states" in moved.summary()


@pytest.mark.parametrize("extra, message", [
    (["--delta", "0"], "argument --delta: must be a finite number > 0 and <= 1, got '0'"),
    (["--states", "1"], "argument --states: must be a whole number >= 2, got '1'"),
    (["--subject", "S99"], "invalid choice: 'S99'"),
])
def test_critic_check_bad_arguments_exit_2(extra, message, tmp_path, capsys):
    from lab.agents.critic_check import main

    with pytest.raises(SystemExit) as exc:
        main([str(tmp_path / "missing.zip"), *extra])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert message in err and err.count("\n") == 1
    assert main([str(tmp_path / "missing.zip")]) == 2
    assert "no such model file" in capsys.readouterr().err


def test_critic_check_refuses_a_model_without_a_q_critic(tmp_path, capsys):
    from stable_baselines3 import PPO

    from lab.agents.critic_check import main

    PPO("MlpPolicy", KneeFESEnv(), n_steps=64, policy_kwargs={"net_arch": [8]}, device="cpu").save(tmp_path / "p.zip")
    assert main([str(tmp_path / "p.zip")]) == 2
    err = capsys.readouterr().err
    assert "a ppo model has no Q critic to check (SAC only)" in err and err.count("\n") == 1
    from sb3_contrib import TQC, CrossQ

    for name, cls in (("tqc", TQC), ("crossq", CrossQ)):  # critics that do not give SAC's Q(s, a) per head
        cls("MlpPolicy", KneeFESEnv(), policy_kwargs={"net_arch": [8]}, device="cpu").save(tmp_path / f"{name}.zip")
        assert main([str(tmp_path / f"{name}.zip")]) == 2
        err = capsys.readouterr().err
        assert f"a {name} model has not SAC's critic to check (SAC only)" in err and err.count("\n") == 1


def test_a_model_row_lists_every_run_of_a_chain():
    """A model continued twice: its row in evaluation.md names the three commands, step counts and wall times."""
    from lab.agents.report import model_row

    first = {"command": "python train.py A", "timesteps_done": 100, "wall_time_s": 60.0}
    second = {"command": "python train.py B", "timesteps_done": 200, "wall_time_s": 120.0, "init_from": first}
    cfg = {"command": "python train.py C", "timesteps_done": 300, "wall_time_s": 180.0, "init_from": second,
           "wall_time_total_s": 360.0, "saved": "final", "algo": "sac", "env_kwargs": {}}
    row = model_row("m", cfg)
    assert "`python train.py A`, then `python train.py B`, then `python train.py C`" in row
    assert "| 100 + 200 + 300 = 600 |" in row and "| 1.0 + 2.0 + 3.0 = 6.0 min" in row
