"""The built package on its own: ``pip install .`` into a fresh venv, then the scripts and the env from
outside the checkout (package data included: agents/hyperparams.yaml, agents/legs/U1.toml, the legs)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str], cwd: Path, timeout_s: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["MPLBACKEND"] = "Agg"
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s, check=False)
    assert done.returncode == 0, f"{' '.join(args)}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    return done


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path]:
    """(python of a fresh venv with the package installed from a copy of the checkout, a folder outside
    both). The venv sees this environment's dependencies through a path file (nothing is downloaded) but
    not its site's .pth files, so an editable install of the checkout does not shadow the wheel."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv", "results", "__pycache__", "*.egg-info",
                                                             "build", ".pytest_cache"))
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp)
    python = venv / "bin" / "python"
    purelib = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                        tmp).stdout.strip())
    (purelib / "outer_site.pth").write_text(sysconfig.get_paths()["purelib"] + "\n", encoding="utf-8")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
          "--no-build-isolation", str(src)], tmp)
    outside = tmp / "elsewhere"
    outside.mkdir()
    return python, outside


@pytest.mark.slow
def test_wheel_carries_the_package_data_and_the_env_makes_from_anywhere(installed):
    python, outside = installed
    code = ("import gymnasium as gym, fes_gym, agents, pathlib; "
            "root = pathlib.Path(agents.__file__).parent; "
            "assert 'site-packages' in fes_gym.__file__, fes_gym.__file__; "
            "assert (root / 'hyperparams.yaml').is_file() and (root / 'legs' / 'U1.toml').is_file(); "
            "from agents.hyperparams import load_block; load_block('sac'); "
            "env = gym.make('fes_gym:KneeFES-v0', subject=str(root / 'legs' / 'U1.toml')); env.reset(seed=0); "
            "print(env.unwrapped.leg.name)")
    assert _run([str(python), "-c", code], outside).stdout.strip() == "U1"


@pytest.mark.slow
def test_train_runs_outside_the_checkout_and_evaluate_in_it(installed):
    """train.py needs only the package; evaluate.py is the laboratory's (lab/, not installed): it runs in the
    checkout, on models made anywhere."""
    python, outside = installed
    scripts = outside / "scripts"
    scripts.mkdir()
    shutil.copy(ROOT / "train.py", scripts / "train.py")
    assert "usage:" in _run([str(python), str(scripts / "train.py"), "--help"], outside).stdout
    models, out = outside / "models", outside / "out"
    _run([str(python), str(scripts / "train.py"), "--algo", "ppo", "--timesteps", "64", "--n-envs", "1",
          "--hyperparams", "n_steps:64", "batch_size:32", "n_epochs:1", "--eval-freq", "64",
          "--out-dir", str(models), "--tb-dir", str(outside / "tb")], outside)
    assert (models / "ppo_track_S6L.zip").is_file() and (models / "ppo_track_S6L.json").is_file()
    _run([sys.executable, str(ROOT / "evaluate.py"), "--scenarios", "unseen_repetitive_fatigue_U1",
          "--policies", "PID", "PPO", "--no-bench", "--out", str(out), "--models", str(models),
          "--patterns", str(outside / "no_patterns")], outside)
    text = (out / "evaluation.md").read_text(encoding="utf-8")
    assert "| PID |" in text and "unavailable: no committed model" in text  # no repetitive PPO was trained
    assert (out / "figures" / "eval_unseen_repetitive_fatigue_U1.png").is_file()


@pytest.mark.slow
def test_the_kneefes_console_script_and_every_alias_run_from_outside(installed):
    python, outside = installed
    kneefes = python.parent / "kneefes"
    listing = _run([str(kneefes), "--help"], outside).stdout
    from fes_gym.cli.main import SUBCOMMANDS

    assert all(f"  {name} " in listing for name in SUBCOMMANDS)
    protocol = outside / "p.csv"
    protocol.write_text("time_s,pw_quadriceps_us\n" + "".join(f"{k / 100:.2f},{300 if k < 50 else 0}\n"
                                                               for k in range(101)), encoding="utf-8")
    _run([str(kneefes), "simulate", str(protocol), "--subject", "S6L", "--out", str(outside / "k.csv")], outside)
    _run([str(python), "-m", "fes_gym.simulate", str(protocol), "--subject", "S6L",
          "--out", str(outside / "m.csv")], outside)
    assert (outside / "k.csv").read_text() == (outside / "m.csv").read_text()
    for name, command in SUBCOMMANDS.items():
        usage = _run([str(python), "-m", command.alias, "--help"], outside).stdout
        assert usage.startswith("usage: python -m"), (name, usage[:200])
