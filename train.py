"""Train an SB3 agent (SAC or PPO) on KneeFES-v0.

    python train.py --algo sac [--subject S6L] [--task track] [--fatigue] [--timesteps N] [--seed S] [--n-envs K]
                    [--env-wrapper agents.residual.ResidualOnFeedforward] [--hyperparams gamma:0.95 ...]

The env keywords are the hyperparameter block's ``env_kwargs`` (e.g. the training reward's ``w_co``)
overridden by the options. Saves ``results/models/<algo>_<task>_<subject>.zip`` (the best model of the periodic evaluations) with
``<name>.json`` (the command, hyperparameters, wall time, final evaluation) and ``<name>_progress.csv``
beside it; TensorBoard logs and checkpoints go to ``results/tb/<name>/`` (not committed).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent
MODELS_DIR = ROOT / "results" / "models"
TB_DIR = ROOT / "results" / "tb"


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str):  # exit 2 with one line, not usage + error
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from fes_gym.envs.references import TASKS

    p = OneLineParser(prog="train.py", description=__doc__.split("\n")[1])
    p.add_argument("--algo", required=True, choices=("sac", "ppo"))
    p.add_argument("--subject", default="S6L", help="leg name (S6L S7L S9R S9L S10R) or path of a leg TOML file")
    p.add_argument("--fcm", default="first", choices=("first", "updated"))
    p.add_argument("--task", default="track", choices=TASKS)
    p.add_argument("--muscles", default=None, choices=("both", "quadriceps"),
                   help="default: quadriceps for repetitive (the reduced system), both otherwise")
    p.add_argument("--fatigue", action="store_true", help="train with the SPEC fatigue model on")
    p.add_argument("--randomize", nargs="?", const="both", default=None, choices=("both", "first"),
                   help="draw leg and Fcm at every episode: Fcm within 20 %% of the identified and validation-day "
                        "values (both, the default) or of the identified one (first)")
    p.add_argument("--w-co", type=float, default=None,
                   help="co-contraction weight of the training reward (default: env_kwargs of the hyperparameters)")
    p.add_argument("--target-entropy", type=float, default=None,
                   help="SAC: entropy target of the automatic entropy coefficient (default: the block's, else -dim(A))")
    p.add_argument("--ent-coef", type=float, default=None,
                   help="SAC: a fixed entropy coefficient instead of the block's (default 'auto')")
    p.add_argument("--env-wrapper", default=None,
                   help="module.Class of an action wrapper, or 'none' (default: the block's env_wrapper)")
    p.add_argument("--hyperparams", nargs="+", default=[], metavar="KEY:VALUE",
                   help="override keys of the hyperparameter block, as rl-zoo3 does (e.g. gamma:0.95 "
                        "ent_coef:auto_0.005); values are read as YAML")
    p.add_argument("--timesteps", type=int, default=None, help="default: n_timesteps of agents/hyperparams.yaml")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, default=None, help="default: n_envs of the hyperparameters, else 1")
    p.add_argument("--subproc", action="store_true",
                   help="SubprocVecEnv workers (default DummyVecEnv: one env step is ~40 us, IPC costs more)")
    p.add_argument("--max-minutes", type=float, default=None, help="stop training after this wall time")
    p.add_argument("--eval-freq", type=int, default=5000, help="evaluate every N total env steps")
    p.add_argument("--threads", type=int, default=1, help="torch threads (the machine is shared)")
    p.add_argument("--init-from", type=Path, default=None,
                   help="continue training this saved model (zip of the same algo; its JSON config is recorded)")
    p.add_argument("--out-dir", type=Path, default=MODELS_DIR)
    p.add_argument("--tb-dir", type=Path, default=TB_DIR, help="TensorBoard logs and checkpoints")
    p.add_argument("--name", default=None, help="model file stem; default <algo>_<task>_<subject>")
    args = p.parse_args(argv)
    for name in ("timesteps", "n_envs", "eval_freq", "threads"):
        value = getattr(args, name)
        if value is not None and value < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    if args.w_co is not None and not args.w_co >= 0:
        p.error(f"--w-co must be >= 0, got {args.w_co}")
    if args.env_wrapper not in (None, "none"):
        try:
            wrapper_class(args.env_wrapper)
        except (ImportError, AttributeError, ValueError) as exc:
            p.error(f"--env-wrapper: cannot import {args.env_wrapper!r} ({exc})")
    for name in ("target_entropy", "ent_coef"):
        if getattr(args, name) is not None and args.algo != "sac":
            p.error(f"--{name.replace('_', '-')} is a SAC option")
    if args.ent_coef is not None and args.ent_coef <= 0:
        p.error(f"--ent-coef must be > 0, got {args.ent_coef}")
    if args.init_from is not None and not args.init_from.is_file():
        p.error(f"--init-from: no such model file {args.init_from}")
    try:
        args.overrides = parse_overrides(args.algo, args.hyperparams)
    except ValueError as exc:
        p.error(f"--hyperparams: {exc}")
    if args.max_minutes is not None and args.max_minutes <= 0:
        p.error(f"--max-minutes must be > 0, got {args.max_minutes}")
    from fes_gym.subjects import SubjectError, load_subject

    try:
        args.leg_name = load_subject(args.subject).name
    except SubjectError as exc:
        p.error(f"--subject: {exc}")
    if args.muscles is None:
        args.muscles = "quadriceps" if args.task == "repetitive" else "both"
    return args


def parse_overrides(algo: str, items: list[str]) -> dict:
    """``KEY:VALUE`` strings -> block overrides; a key must be an rl-zoo3 key or a keyword of the algorithm."""
    import inspect

    import yaml

    from agents.hyperparams import ZOO_ONLY_KEYS
    from agents.sb3 import ALGOS

    allowed = set(inspect.signature(ALGOS[algo].__init__).parameters) - {"self", "env"}
    allowed |= set(ZOO_ONLY_KEYS) - {"env_kwargs", "env_wrapper"}  # those two have their own options
    out = {}
    for item in items:
        key, sep, text = item.partition(":")
        if not sep or not key:
            raise ValueError(f"expected KEY:VALUE, got {item!r}")
        if key not in allowed:
            raise ValueError(f"unknown key {key!r} for {algo}")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ValueError(f"{key}: cannot read value {text!r}") from None
        if isinstance(value, str):  # YAML 1.1 reads 3e-4 (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                pass
        out[key] = value
    return out


def wrapper_class(name: str | None):
    """The class an rl-zoo3 ``env_wrapper`` entry names (``module.Class``), or None."""
    if not name:
        return None
    import importlib

    module, _, cls = name.rpartition(".")
    return getattr(importlib.import_module(module), cls)


def env_factory(env_id: str, env_kwargs: dict, wrapper=None):
    """A no-argument maker of one monitored (and wrapped) env, as SB3's vector envs take."""
    def make():
        import gymnasium as gym
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(gym.make(env_id, **env_kwargs))
        return wrapper(env) if wrapper else env
    return make


def hyperparameter_block(args: argparse.Namespace) -> dict:
    """The algorithm's block of agents/hyperparams.yaml with the options' overrides (recorded in the config)."""
    from agents.hyperparams import load_block

    block = load_block(args.algo)
    if args.target_entropy is not None:
        block["target_entropy"] = args.target_entropy
    if args.ent_coef is not None:
        block["ent_coef"] = args.ent_coef
    if args.env_wrapper is not None:
        block.pop("env_wrapper", None)
        if args.env_wrapper != "none":
            block["env_wrapper"] = args.env_wrapper
    block.update(args.overrides)
    return block


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    import torch
    from stable_baselines3.common.callbacks import (
        CallbackList, CheckpointCallback, EvalCallback, ProgressBarCallback,
    )
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure
    from tqdm import TqdmExperimentalWarning

    # SB3's progress bar is tqdm.rich, which warns that it is experimental on every run
    warnings.filterwarnings("ignore", category=TqdmExperimentalWarning)
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from agents.hyperparams import algo_kwargs
    from agents.sb3 import ALGOS, StopAfterWallTime, env_kwargs_of

    torch.set_num_threads(args.threads)
    block = hyperparameter_block(args)
    timesteps = args.timesteps or int(block["n_timesteps"])
    n_envs = args.n_envs or int(block.get("n_envs", 1))
    env_kwargs = env_kwargs_of(args, block.get("env_kwargs"))
    name = args.name or f"{args.algo}_{args.task}_{args.leg_name}"
    run_dir = args.tb_dir / name
    run_dir.mkdir(parents=True, exist_ok=True)
    args.out_dir.mkdir(parents=True, exist_ok=True)

    env_id = "fes_gym:KneeFES-v0"  # the module prefix makes subprocess workers import fes_gym
    vec_cls = SubprocVecEnv if args.subproc else DummyVecEnv
    wrapper = wrapper_class(block.get("env_wrapper"))
    env = make_vec_env(env_id, n_envs=n_envs, seed=args.seed, env_kwargs=env_kwargs, vec_env_cls=vec_cls,
                       wrapper_class=wrapper)
    if args.randomize:  # a fixed evaluation: one episode on each of the five legs at its nominal Fcm
        from fes_gym.subjects import SUBJECTS

        eval_env = DummyVecEnv([env_factory(env_id, {**env_kwargs, "randomize": False, "subject": leg}, wrapper)
                                for leg in SUBJECTS])
        n_eval = len(SUBJECTS)
    else:
        eval_env = make_vec_env(env_id, n_envs=1, seed=args.seed + 10_000, env_kwargs=env_kwargs, wrapper_class=wrapper)
        n_eval = 5 if args.task == "random" else 1
    algo_cls = ALGOS[args.algo]
    if args.init_from:  # go on from a saved model (weights, optimiser, entropy coefficient; a new replay buffer)
        model = algo_cls.load(args.init_from, env=env, device="cpu", seed=args.seed)
        previous = json.loads(args.init_from.with_suffix(".json").read_text(encoding="utf-8")) \
            if args.init_from.with_suffix(".json").exists() else {}
    else:
        try:
            model = algo_cls(block["policy"], env, seed=args.seed, verbose=0, device="cpu", **algo_kwargs(block))
        except (TypeError, ValueError, AssertionError) as exc:  # e.g. a --hyperparams value of the wrong type
            sys.stderr.write(f"train.py: error: invalid {args.algo} hyperparameters: {exc}\n")
            return 2
        previous = {}
    model.set_logger(configure(str(run_dir), ["csv", "tensorboard"]))
    eval_freq = max(args.eval_freq // n_envs, 1)
    callbacks = [
        EvalCallback(eval_env, n_eval_episodes=n_eval,
                     eval_freq=eval_freq, best_model_save_path=str(run_dir), log_path=str(run_dir),
                     deterministic=True, verbose=0),
        CheckpointCallback(save_freq=max(50_000 // n_envs, 1), save_path=str(run_dir / "checkpoints"),
                           name_prefix=name),
        ProgressBarCallback(),
    ]
    if args.max_minutes:
        callbacks.append(StopAfterWallTime(args.max_minutes * 60.0))
    start = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=CallbackList(callbacks))
    wall_s = time.perf_counter() - start
    model.save(run_dir / "final_model")
    best = run_dir / "best_model.zip"
    chosen = best if best.exists() else run_dir / "final_model.zip"
    shutil.copyfile(chosen, args.out_dir / f"{name}.zip")
    if (run_dir / "progress.csv").exists():
        shutil.copyfile(run_dir / "progress.csv", args.out_dir / f"{name}_progress.csv")
    config = {
        "command": "python train.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "algo": args.algo, "env_id": "KneeFES-v0", "env_kwargs": env_kwargs, "seed": args.seed,
        "n_envs": n_envs, "timesteps_requested": timesteps, "timesteps_done": int(model.num_timesteps),
        "wall_time_s": round(wall_s, 1), "torch_threads": args.threads,
        "saved": "best periodic evaluation" if chosen == best else "final",
        "hyperparameters": block,
    }
    if args.init_from:
        config["init_from"] = {"model": str(args.init_from), "command": previous.get("command"),
                               "timesteps_done": previous.get("timesteps_done"),
                               "wall_time_s": previous.get("wall_time_s")}
        config["wall_time_total_s"] = round(wall_s + float(previous.get("wall_time_s") or 0.0), 1)
    (args.out_dir / f"{name}.json").write_text(json.dumps(config, indent=2) + "\n", encoding="utf-8")
    env.close()
    eval_env.close()
    print(f"saved {args.out_dir / (name + '.zip')} after {model.num_timesteps} steps in {wall_s / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
