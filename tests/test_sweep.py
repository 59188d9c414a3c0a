"""sweep.py: the sweep file's trials, bad input, and a 2-trial sweep on a local Ray (one trial fails, the other goes
on; a rerun resumes without retraining the finished one; evaluate.py --sweep reads the output)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lab.agents.sweep import read_sweep, trials

ROOT = Path(__file__).resolve().parents[1]
TWO_TRIALS = """\
seeds: [3]
algorithms: [ppo]
tasks: [track]
hyperparameters:
  clip_range_vf: [0.2, "not-a-rate"]  # the second passes train.py's checks and fails when its model is built
  n_steps: [32]
  batch_size: [64]
  n_epochs: [1]
train:
  timesteps: 128
  n_envs: 4
  eval_freq: 64
"""


def test_trials_are_the_product_with_train_py_command_lines(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("seeds: [0, 1]\nalgorithms: [ppo, sac]\ntasks: [track, repetitive]\n"
                    "hyperparameters: {gamma: [0.9, 0.98], tau: [0.01]}\ntrain: {fatigue: true, timesteps: 50}\n",
                    encoding="utf-8")
    out = trials(read_sweep(path), tmp_path / "out")
    assert len(out) == 2 * 2 * 2 * 2 and len({t["name"] for t in out}) == 16
    first = out[0]
    assert first["name"] == "ppo_track_gamma0.9_seed0"  # only the varying hyperparameter is in the name
    argv = first["argv"]
    assert argv[:6] == ["--algo", "ppo", "--task", "track", "--seed", "0"] and "--fatigue" in argv
    assert argv[argv.index("--hyperparams") + 1:argv.index("--hyperparams") + 3] == ["gamma:0.9", "tau:0.01"]
    assert argv[argv.index("--out-dir") + 1] == str(tmp_path / "out" / "models")


@pytest.mark.parametrize("text, named", [
    ("seeds: [0]\nalgorithms: [ppo]\ntasks: [track]\nrepeats: 2\n", "repeats"),
    ("seeds: []\nalgorithms: [ppo]\ntasks: [track]\n", "seeds"),
    ("seeds: [0]\nalgorithms: [ppo]\ntasks: [track]\ntrain: {seed: 4}\n", "train.seed"),
    ("seeds: [0]\nalgorithms: [ppo]\ntasks: [track]\nhyperparameters: {gamma: 0.9}\n", "hyperparameters.gamma"),
    ("seeds: [0]\nalgorithms: [dqn]\ntasks: [track]\n", "dqn"),
    ("seeds: [0]\nalgorithms: [ppo]\ntasks: [track]\ntrain: {timesteps: -5}\n", "timesteps"),
    ("seeds: [0\n", "line 2, column 1: not valid YAML"),
    ("seeds: [0]\nalgorithms: [ppo]\ntasks: [track]\nhyperparameters: {gamma: [2.0]}\n", "gamma: 2.0 is out of range"),
])
@pytest.mark.slow
def test_bad_sweep_files_exit_2_with_one_line_before_ray(tmp_path, text, named):
    path = tmp_path / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    proc = subprocess.run([sys.executable, "sweep.py", str(path), "--out", str(tmp_path / "out")], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and named in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "Traceback" not in proc.stderr and not (tmp_path / "out" / "ray").exists()


@pytest.mark.slow
def test_two_trial_sweep_on_local_ray_resumes_and_reports_the_failure(tmp_path):
    pytest.importorskip("ray.tune", reason="Ray Tune is not installed (pip install .[cluster])")
    sweep_file = tmp_path / "two.yaml"
    sweep_file.write_text(TWO_TRIALS, encoding="utf-8")
    out = tmp_path / "sweep"
    cmd = [sys.executable, "sweep.py", str(sweep_file), "--out", str(out), "--verbose", "0"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "trial ppo_track_clip_range_vfnot-a-rate_seed3 failed" in proc.stderr
    doc = json.loads((out / "trials.json").read_text(encoding="utf-8"))
    status = {t["name"]: t["status"] for t in doc["trials"]}
    assert status == {"ppo_track_clip_range_vf0.2_seed3": "done",
                      "ppo_track_clip_range_vfnot-a-rate_seed3": "failed"}
    model = out / "models" / "ppo_track_clip_range_vf0.2_seed3.zip"
    config = json.loads(model.with_suffix(".json").read_text(encoding="utf-8"))
    assert config["seed"] == 3 and config["timesteps_done"] >= 128 and config["vec_env"] == "NativeVecEnv"
    assert (out / "models" / "ppo_track_clip_range_vf0.2_seed3_progress.csv").exists()
    stamp = model.stat().st_mtime_ns
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=400)  # resumes the same sweep
    assert again.returncode == 1 and model.stat().st_mtime_ns == stamp  # the finished trial is not rerun
    summary = subprocess.run([sys.executable, "evaluate.py", "--sweep", str(out)], cwd=ROOT, capture_output=True,
                             text=True, timeout=120)
    assert summary.returncode == 0 and "| ppo_track_clip_range_vf0.2 | 1 |" in summary.stdout
    assert (out / "sweep.md").exists()


@pytest.mark.parametrize("n_trials, address, cores, expected", [
    (5, None, 2, 0.4),  # all five at once on two cores
    (3, None, 2, 0.6666),  # rounded down: 3 x the share fits in the 2 cores Ray counts
    (2, None, 2, 1.0),  # no more trials than cores: one core each
    (40, None, 2, 0.25),  # at most four trials share a core
    (5, "ray://head:10001", 2, 1.0),  # a cluster's size is unknown here: one CPU each
])
def test_automatic_cpus_per_trial_packs_a_local_sweep(n_trials, address, cores, expected):
    from sweep import MIN_CPUS_PER_TRIAL, cpus_per_trial

    share = cpus_per_trial(n_trials, address, cpu_count=cores)
    assert share == pytest.approx(expected, abs=1e-12)
    if address is None and n_trials * MIN_CPUS_PER_TRIAL <= cores:  # every trial of a local sweep starts at once
        assert n_trials * share <= cores


def test_sweep_timing_ratio_is_sweep_over_slowest_single_run_times_trials_per_core():
    from lab.agents.sweep_timing import report

    text = report(Path("s.yaml"), {"a": 40.0, "b": 50.0, "c": 45.0, "d": 42.0, "e": 41.0}, 150.0, 2, (0.5, 1.0))
    assert "50.0 s; x 5 trials / 2 cores used = 125.0 s" in text
    assert "**1.20x** (target <= 1.2x: met)" in text
    assert "missed" in report(Path("s.yaml"), {"a": 10.0, "b": 10.0}, 12.5, 4, (0.0, 0.0))  # 2 used of 4: 12.5/10


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's prctl")
def test_a_trial_process_dies_with_the_killed_worker_that_started_it():
    import os
    import signal
    import time

    worker = ("import subprocess, sys, time; from lab.agents.sweep import die_with_parent; "
              "child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'], "
              "preexec_fn=die_with_parent()); print(child.pid, flush=True); time.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", worker], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    child_pid = int(parent.stdout.readline())
    parent.send_signal(signal.SIGKILL)  # as Ray kills a worker: no chance to clean up
    parent.wait(timeout=10)
    status = Path(f"/proc/{child_pid}/status")
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:  # gone, or a zombie that no init process has reaped yet
            if "State:\tZ" in status.read_text():
                break
        except FileNotFoundError:
            break
        time.sleep(0.05)
    else:
        os.kill(child_pid, signal.SIGKILL)
        pytest.fail("the trial's process outlived its killed worker")
