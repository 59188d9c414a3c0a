"""The residual agent's plan cache (agents.plans): a plan is synthesised once per leg, task and code version."""

import numpy as np
import pytest

from agents import plans, residual
from agents.oracle import OracleReplay
from fes_gym.envs.knee_fes import KneeFESEnv
from fes_gym.subjects import load_subject


@pytest.fixture
def counted_synthesis(tmp_path, monkeypatch):
    """An empty cache in tmp_path and a made-up synthesis (a ramp) that counts its calls."""
    monkeypatch.setenv(plans.CACHE_ENV, str(tmp_path / "plans"))
    monkeypatch.setattr(residual, "_PLANS", {})
    calls = []

    def ramp(leg, strategy):
        calls.append((leg.quadriceps.fcm_n, strategy))
        t = np.arange(0.0, 24.01, 0.05)
        return OracleReplay(t, np.minimum(20.0 * t, 250.0), np.zeros_like(t), source="ramp", subject=leg.name)

    monkeypatch.setattr(OracleReplay, "synthesised", classmethod(lambda cls, leg, strategy: ramp(leg, strategy)))
    return calls


def _map_after_reset(seed: int) -> residual.ResidualMap:
    env = KneeFESEnv(task="repetitive", muscles="quadriceps", fatigue=True, randomize={"fcm_around": "first"})
    env.reset(seed=seed)
    m = residual.ResidualMap()
    m.reset(env)
    return m


def test_a_plan_is_synthesised_once_then_read_from_disk(counted_synthesis):
    first = _map_after_reset(3)
    assert len(counted_synthesis) == 1
    residual._PLANS.clear()  # a new process: only the disk cache is left
    again = _map_after_reset(3)
    assert len(counted_synthesis) == 1
    assert np.array_equal(again.feedforward.pw_q_us, first.feedforward.pw_q_us)
    assert np.array_equal(again.range_us, first.range_us)
    assert again.feedforward.source.endswith("from the plan cache")


def test_another_code_version_or_a_broken_file_plans_again(counted_synthesis, monkeypatch):
    leg = load_subject("S9R")
    residual.plan(leg, "repetitive")
    path = plans.plan_path(leg, "repetitive")
    assert path.exists() and plans.load(leg, "repetitive") is not None
    path.write_bytes(path.read_bytes()[:100])  # cut short (a killed writer leaves only its temporary file)
    assert plans.load(leg, "repetitive") is None
    residual.plan(leg, "repetitive")
    assert len(counted_synthesis) == 2
    monkeypatch.setattr(plans, "code_version", lambda: "edited synthesis")
    assert plans.load(leg, "repetitive") is None
    assert plans.load(leg.with_fcm(leg.fcm_first_n * 1.03), "repetitive") is None  # another grid point


def test_the_training_grid_holds_every_planned_leg_an_env_draws():
    grid = {plans.plan_path(leg, "repetitive") for leg in plans.training_grid("first")}
    env = KneeFESEnv(task="repetitive", muscles="quadriceps", randomize={"fcm_around": "first"})
    for seed in range(60):
        env.reset(seed=seed)
        planned = env.leg.with_fcm(residual.planned_fcm_n(env.leg))
        assert plans.plan_path(planned, "repetitive") in grid
    assert 60 <= len(grid) <= 90  # 5 legs, Fcm +-20 % in 3 % steps


def test_fill_command_synthesises_only_what_is_missing(counted_synthesis, monkeypatch, capsys):
    grid = plans.training_grid("first")[:3]
    monkeypatch.setattr(plans, "training_grid", lambda randomize: grid)
    residual.plan(grid[0], "repetitive")
    assert plans.main(["--task", "repetitive"]) == 0
    assert "2 plans to synthesise" in capsys.readouterr().out
    assert all(plans.load(leg, "repetitive") is not None for leg in grid)
    with pytest.raises(SystemExit) as bad:
        plans.main(["--task", "reach"])
    assert bad.value.code == 2
    assert "invalid choice: 'reach'" in capsys.readouterr().err


def test_bench_times_resets_from_the_cache(counted_synthesis, capsys):
    assert plans.main(["--bench", "4"]) == 0
    assert "4 resets of the residual training env" in capsys.readouterr().out
    planned = len(counted_synthesis)  # the warm-up reset's plan and those of the 4 draws
    assert 1 <= planned <= 5
    assert plans.bench_resets(4) > 0 and len(counted_synthesis) == planned  # the same draws: all from disk


def test_a_leg_file_moved_elsewhere_reads_the_same_plan(tmp_path):
    """The cache key is the leg's parameters, not its file's path (a second checkout or a moved one planned
    every leg again); a leg file with other parameters is another plan."""
    from fes_gym.subjects import SUBJECT_DIR

    moved = tmp_path / "S6L.toml"
    moved.write_text((SUBJECT_DIR / "S6L.toml").read_text(encoding="utf-8"), encoding="utf-8")
    bundled, copy = load_subject("S6L"), load_subject(moved)
    assert bundled.source != copy.source
    assert plans.plan_path(bundled, "repetitive") == plans.plan_path(copy, "repetitive")
    assert plans.plan_path(bundled.with_fcm(bundled.fcm_first_n * 1.03), "repetitive") != plans.plan_path(
        bundled, "repetitive")
