"""lab.agents.curves: learning curves over training seeds, from the progress CSVs beside the models."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lab.agents import curves

STEM = "sac_repetitive_fatigue_random"


def _fake_models(folder, returns_by_seed: dict[int, list[float]], every: int = 5000):
    for seed, returns in returns_by_seed.items():
        name = f"{STEM}_seed{seed}"
        (folder / f"{name}.json").write_text(json.dumps({"algo": "sac"}), encoding="utf-8")
        rows = ["time/total_timesteps,eval/mean_reward,train/actor_loss"]
        for k, value in enumerate(returns):  # a training row between evaluations, as SB3 writes them
            rows += [f"{(k + 1) * every - 80},,1.0", f"{(k + 1) * every},{value},"]
        (folder / f"{name}_progress.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    (folder / f"{STEM}.json").write_text("{}", encoding="utf-8")  # the stem itself is no seed


def test_seed_curves_and_their_median(tmp_path):
    _fake_models(tmp_path, {0: [-300.0, -50.0, -20.0], 1: [-200.0, -40.0], 2: [-100.0, -60.0, -10.0]})
    found = curves.seed_curves(tmp_path, STEM)
    assert sorted(found) == [0, 1, 2]
    assert found[1] == ([5000, 10000], [-200.0, -40.0])
    steps, median = curves.median_curve(found)
    assert steps.tolist() == [5000, 10000]  # only the steps every seed reached
    assert median == pytest.approx([-200.0, -50.0])
    assert curves.seed_curves(tmp_path, "ppo_repetitive_fatigue_random") == {}
    # chained runs: each seed's evaluations on its own steps; the median still spans the steps all reached
    steps, median = curves.median_curve({0: ([1000, 2000, 3000], [-30.0, -20.0, -10.0]),
                                         1: ([1100, 2100, 3100], [-30.0, -20.0, -10.0])})
    assert steps.tolist() == [2000, 3000] and median == pytest.approx([-20.5, -10.5])


def test_curves_command_writes_the_figure_or_refuses(tmp_path, capsys):
    _fake_models(tmp_path, {0: [-300.0, -50.0], 3: [-100.0, -60.0]})
    out = tmp_path / "curves.png"
    assert curves.main([str(out), STEM, "--models", str(tmp_path)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "2 seeds" in capsys.readouterr().out
    assert curves.main([str(tmp_path / "other.png"), "ppo_x", "--models", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no <stem>_seed<K>_progress.csv" in err and "ppo_x" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "other.png").exists()
    assert curves.main([str(tmp_path / "x.txt"), STEM, "--models", str(tmp_path)]) == 2
    assert np.all([not p.name.startswith(".") for p in tmp_path.iterdir()])  # no temporary file left


def test_stopped_runs_count_without_json_and_best_by_prints_the_table(tmp_path, capsys):
    models, logs = tmp_path / "models", tmp_path / "logs"
    models.mkdir()
    logs.mkdir()
    _fake_models(models, {0: [-300.0, -50.0, -20.0]})
    _fake_models(logs, {0: [-90.0, -95.0], 1: [-70.0, -40.0]})
    for path in logs.glob("*.json"):  # a stopped run: its progress CSV only
        path.unlink()
    assert sorted(curves.seed_curves(logs, STEM)) == [0, 1]
    # the first folder with the stem's seeds wins; the table shows '-' past a seed's last evaluation
    assert curves.main([str(tmp_path / "c.png"), STEM, "--models", str(logs), str(models),
                        "--best-by", "5000", "10000", "15000"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"{STEM}: best evaluation return by 5,000, 10,000, 15,000 env steps"
    assert out[1].split() == ["seed", "0", "-90.0", "-90.0", "-"]
    assert out[2].split() == ["seed", "1", "-70.0", "-40.0", "-"]
    assert out[3].split() == ["median", "-80.0", "-65.0", "-"]
    assert curves.main([str(tmp_path / "d.png"), STEM, "--models", str(tmp_path / "none")]) == 2


def test_legs_last_gives_each_legs_median_over_the_last_evaluations(tmp_path, capsys):
    _fake_models(tmp_path, {0: [-90.0, -80.0, -70.0]})
    results = np.array([[-50.0, -40.0, -30.0, -20.0, -10.0], [-5.0, -4.0, -3.0, -2.0, -1.0],
                        [-7.0, -6.0, -5.0, -4.0, -3.0]])
    np.savez(tmp_path / f"{STEM}_seed0_evaluations.npz", results=results, timesteps=np.array([5000, 10000, 15000]))
    assert curves.legs_last(tmp_path, STEM, 2).split() == [f"{STEM}_seed0", "(3", "evaluations):", "S6L", "-6.0",
                                                           "S7L", "-5.0", "S9R", "-4.0", "S9L", "-3.0", "S10R", "-2.0"]
    assert curves.main([str(tmp_path / "c.png"), STEM, "--models", str(tmp_path), "--legs-last", "1"]) == 0
    assert "S9L -4.0" in capsys.readouterr().out
    assert "no ppo_seed<K>_evaluations.npz" in curves.legs_last(tmp_path, "ppo", 1)


def test_between_gives_the_median_over_a_window_of_steps(tmp_path, capsys):
    _fake_models(tmp_path, {0: [-90.0, -80.0, -70.0]})
    results = np.array([[-50.0, -40.0, -30.0, -20.0, -10.0], [-5.0, -4.0, -3.0, -2.0, -1.0],
                        [-7.0, -6.0, -5.0, -4.0, -3.0]])
    np.savez(tmp_path / f"{STEM}_seed0_evaluations.npz", results=results, timesteps=np.array([5000, 10000, 15000]))
    # (5000, 15000]: the second and third evaluations
    assert curves.legs_between(tmp_path, STEM, 5000, 15000).split() == [
        f"{STEM}_seed0", "(2", "evaluations):", "all", "-20.0", "S6L", "-6.0", "S7L", "-5.0", "S9R", "-4.0",
        "S9L", "-3.0", "S10R", "-2.0"]
    assert "no evaluation in (15,000, 20,000]" in curves.legs_between(tmp_path, STEM, 15000, 20000)
    # with a second seed, the median over seeds of each seed's window median follows
    np.savez(tmp_path / f"{STEM}_seed1_evaluations.npz", results=results + 10.0,
             timesteps=np.array([5000, 10000, 15000]))
    assert curves.legs_between(tmp_path, STEM, 5000, 15000).splitlines()[-1].split() == [
        "median", "over", "2", "seeds:", "all", "5.0", "S6L", "-1.0", "S7L", "0.0", "S9R", "1.0", "S9L", "2.0",
        "S10R", "3.0"]
    (tmp_path / f"{STEM}_seed1_evaluations.npz").unlink()
    assert curves.main([str(tmp_path / "c.png"), STEM, "--models", str(tmp_path), "--between", "0", "5000"]) == 0
    assert "(1 evaluations): all -150.0" in capsys.readouterr().out
    assert curves.main([str(tmp_path / "d.png"), STEM, "--models", str(tmp_path), "--between", "5000", "5000"]) == 2
    assert "--between: LO 5000 is not below HI 5000" in capsys.readouterr().err
    assert not (tmp_path / "d.png").exists()
