"""Aggregates over training seeds and legs (lab.agents.aggregate, rliable) and how evaluate.py finds the seeds."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from scipy import stats

from fes_gym.subjects import SUBJECTS
from lab.agents import aggregate, evaluation

RNG = np.random.default_rng(7)
SEEDS_X_LEGS = RNG.uniform(0.1, 0.6, size=(5, 5))  # made-up NRMSD ratios: 5 training seeds x 5 legs


@pytest.fixture(autouse=True)
def fewer_resamples(monkeypatch):
    """300 bootstrap resamples instead of 2000: the properties tested hold for any number."""
    monkeypatch.setattr(aggregate, "BOOTSTRAP_REPS", 300)


def test_iqm_is_the_trimmed_mean_and_its_interval_contains_it():
    value, lo, hi = aggregate.iqm_interval(SEEDS_X_LEGS)
    assert value == pytest.approx(stats.trim_mean(SEEDS_X_LEGS.reshape(-1), 0.25))
    assert lo < value < hi and SEEDS_X_LEGS.min() <= lo and hi <= SEEDS_X_LEGS.max()
    assert aggregate.iqm_interval(SEEDS_X_LEGS) == (value, lo, hi)  # seeded: the report is reproducible
    wider = aggregate.iqm_interval(np.vstack([SEEDS_X_LEGS, SEEDS_X_LEGS + 1.0]))
    assert wider[2] - wider[1] > hi - lo
    assert aggregate.iqm_interval([[0.3, 0.4]]) == (0.35, 0.35, 0.35)  # one run per leg: nothing to resample
    # the IQM ignores the outer quartiles: one diverged seed moves it less than the mean
    spoilt = np.array([0.2, 0.21, 0.22, 0.23, 5.0])
    assert aggregate.iqm(spoilt) == pytest.approx(0.22) and np.mean(spoilt) > 1.0
    for bad in ([], [[np.nan, 1.0]]):
        with pytest.raises(ValueError, match="runs x tasks"):
            aggregate.iqm(bad)


def test_probability_of_improvement_of_a_dominating_controller_is_one():
    oracle = np.ones((1, 5))
    assert aggregate.probability_of_improvement(SEEDS_X_LEGS, oracle) == 1.0  # every ratio < 1 on every leg
    assert aggregate.probability_of_improvement(oracle, SEEDS_X_LEGS) == 0.0
    assert aggregate.probability_of_improvement(SEEDS_X_LEGS, SEEDS_X_LEGS) == 0.5
    half = np.array([[0.5, 2.0]])  # better on one leg, worse on the other
    assert aggregate.probability_of_improvement(half, np.ones((3, 2))) == 0.5
    with pytest.raises(ValueError, match="same tasks"):
        aggregate.probability_of_improvement(SEEDS_X_LEGS, np.ones((1, 4)))


def test_performance_profile_counts_runs_at_or_below_tau():
    taus = np.array([0.0, 0.35, 0.6, 1.0])
    profiles, bands = aggregate.performance_profiles({"x": SEEDS_X_LEGS, "oracle": np.ones((1, 5))}, taus)
    assert profiles["x"] == pytest.approx([0.0, np.mean(SEEDS_X_LEGS <= 0.35), 1.0, 1.0])
    assert list(profiles["oracle"]) == [0.0, 0.0, 0.0, 1.0] and np.all(bands["oracle"] == profiles["oracle"])
    assert np.all(bands["x"][0] <= profiles["x"] + 1e-12) and np.all(profiles["x"] <= bands["x"][1] + 1e-12)


def _entry(nrmsd_runs=None, nrmsd=None):
    if nrmsd_runs is None:
        return {"available": True, "nrmsd_pct": nrmsd}
    return {"available": True, "nrmsd_pct": nrmsd_runs[0][0], "model_seeds": list(range(len(nrmsd_runs))),
            "nrmsd_pct_runs": nrmsd_runs, "nrmsd_pct_iqm": aggregate.iqm(nrmsd_runs)}


def _results(ratios: np.ndarray, mpc_ratio: float = 0.4) -> dict:
    """Made-up repetitive-with-fatigue results: oracle NRMSD 4 % on every leg, SAC-res ``ratios`` (seeds x legs)."""
    res = {}
    for j, leg in enumerate(SUBJECTS):
        res[f"repetitive_fatigue_{leg}"] = {"policies": {
            "oracle": _entry(nrmsd=4.0), "MPC": _entry(nrmsd=4.0 * mpc_ratio),
            "SAC-res": _entry([[4.0 * r] for r in ratios[:, j]])}}
    return res


@pytest.mark.slow
def test_aggregate_over_legs_and_the_targets_judge_seeds_not_a_run():
    res = _results(SEEDS_X_LEGS)
    pooled = evaluation.aggregate_over_legs(res, ("oracle", "MPC", "SAC-res", "PPO"))
    sac = pooled["SAC-res"]
    assert (sac["runs"], sac["legs"]) == (5, 5)
    assert sac["ratio_iqm"] == pytest.approx(aggregate.iqm(SEEDS_X_LEGS), abs=1e-5)
    assert sac["ratio_ci95"][0] <= sac["ratio_iqm"] <= sac["ratio_ci95"][1]
    assert sac["probability_of_improvement"]["oracle"] == 1.0
    assert sac["probability_of_improvement"]["MPC"] == pytest.approx(np.mean(SEEDS_X_LEGS < 0.4), abs=1e-5)
    assert pooled["oracle"]["ratio_iqm"] == 1.0 and pooled["PPO"] == {"reason": "not run"}
    found = {f.name: f for f in evaluation.closed_loop_findings(res)}
    for j, leg in enumerate(SUBJECTS):  # SAC-res: the interval of the 5 seeds wholly below 0.5
        f = found[f"SAC-res, repetitive + fatigue, {leg}"]
        value, lo, hi = aggregate.iqm_interval(SEEDS_X_LEGS[:, j])
        assert f.measured["ratio_iqm"] == pytest.approx(value, abs=1e-5) and f.measured["training_seeds"] == 5
        assert f.holds is (hi < 0.5), (leg, f.measured)
    assert found["MPC, repetitive + fatigue, S6L"].holds is True  # deterministic: its one run, 0.4
    # the IQM below 0.5 but one seed far above: the interval is not wholly below
    spread = np.full((5, 5), 0.3)
    spread[0] = 0.9
    spread[1] = 0.8
    f = evaluation.closed_loop_findings(_results(spread))[0]
    assert f.measured["ratio_iqm"] < 0.5 and f.measured["ratio_ci95"][1] > 0.5 and f.holds is False
    # fewer than five training seeds: not judged, the numbers still stated
    few = evaluation.closed_loop_findings(_results(np.full((2, 5), 0.1)))[0]
    assert few.holds is None and "2 training seed(s)" in few.note and few.measured["ratio_iqm"] == pytest.approx(0.1)


def test_evaluation_finds_every_seed_file_present(tmp_path):
    stem = "ppo_repetitive_fatigue_random"
    for name in (f"{stem}_seed0", f"{stem}_seed1", f"{stem}_seed4", f"{stem}_seed12", f"{stem}_seedx", "other_seed2"):
        (tmp_path / f"{name}.zip").write_bytes(b"")
    assert [k for k, _ in evaluation.model_files(tmp_path, stem)] == [0, 1, 4, 12]
    # a model of the earlier naming counts under the seed its config records, unless a _seed file has it
    (tmp_path / f"{stem}.zip").write_bytes(b"")
    (tmp_path / f"{stem}.json").write_text(json.dumps({"seed": 7}), encoding="utf-8")
    assert dict(evaluation.model_files(tmp_path, stem))[7] == tmp_path / f"{stem}.zip"
    (tmp_path / f"{stem}.json").write_text(json.dumps({"seed": 1}), encoding="utf-8")
    assert dict(evaluation.model_files(tmp_path, stem))[1] == tmp_path / f"{stem}_seed1.zip"
    assert evaluation.model_files(tmp_path / "none", stem) == []


@pytest.mark.slow
def test_a_scenario_runs_every_training_seed(tmp_path):
    from stable_baselines3 import PPO

    from fes_gym.envs.knee_fes import KneeFESEnv

    models = tmp_path / "models"
    models.mkdir()
    for seed in (0, 2, 3):
        PPO("MlpPolicy", KneeFESEnv(), n_steps=64, batch_size=32, seed=seed, device="cpu",
            policy_kwargs={"net_arch": [8]}).save(models / f"ppo_track_seed{seed}.zip")
    spec = {"env": {"task": "track", "muscles": "both", "fcm": "first", "subject": "S6L"}, "strategy": "strategy1",
            "models": {"PPO": "ppo_track"}}
    sources = evaluation.Sources(models, tmp_path / "patterns")
    res, traj = evaluation.run_scenario("track", spec, sources, ("PID", "PPO"))
    ppo = res["policies"]["PPO"]
    assert ppo["model_seeds"] == [0, 2, 3] and len(ppo["nrmsd_pct_runs"]) == 3 and len(set(ppo["nrmsd_pct_seeds"])) == 3
    assert ppo["nrmsd_pct_iqm"] == pytest.approx(aggregate.iqm(ppo["nrmsd_pct_seeds"]), abs=1e-5)
    assert "ratio_iqm" not in ppo  # no oracle ran: no ratio
    assert ppo["max_pw_q_us"] <= 420.0 and set(traj) == {"PID", "PPO"}
    shutil.rmtree(models)
    res, _ = evaluation.run_scenario("track", spec, sources, ("PPO",))
    assert "no committed model" in res["policies"]["PPO"]["reason"]


def test_training_seeds_share_the_noise_draws():
    draws = list(range(evaluation.NOISE_SEEDS))
    assert evaluation.episodes_per_model(draws, 1) == draws
    assert evaluation.episodes_per_model(draws, 5) == [0, 1, 2, 3]  # 5 x 4 = 20 episodes
    assert evaluation.episodes_per_model(draws, 3) == list(range(7))  # 21 >= 20
    assert evaluation.episodes_per_model([0], 5) == [0]
