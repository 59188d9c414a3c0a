"""Training an SB3 agent on KneeFES-v0 (what ``train.py`` runs): the hyperparameter block with the
options' overrides, the vector envs, the callbacks, and the model with its JSON config.

``train(options, command, files)`` takes train.py's parsed options and writes the model (the best periodic
evaluation of this run, else its final model), its JSON config (command, hyperparameters, wall time,
machine) and its progress CSV into the files train.py reserved.
"""

from __future__ import annotations

import functools
import inspect
import json
import math
import os
import shutil
import time
import warnings
from argparse import Namespace
from pathlib import Path

from agents.wrappers import wrapper_class
from fes_gym import ENV_ID
from fes_gym.io import umask_mode

# the module prefix makes SubprocVecEnv workers import fes_gym (which registers the env)
ENV_ID_WITH_MODULE = f"fes_gym:{ENV_ID}"
CHECKPOINT_EVERY_STEPS = 50_000


class HyperparameterError(ValueError):
    """Hyperparameters the algorithm refuses (a value of the wrong type, an unknown key)."""


def parse_overrides(algo: str, items: list[str]) -> dict:
    """``KEY:VALUE`` strings -> block overrides; a key must be an rl-zoo3 key or a keyword of the algorithm."""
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


# block keys SB3 checks late (or never): (lowest value, lowest included?, highest value or None)
COUNT_KEYS = {"batch_size": 1, "n_steps": 1, "buffer_size": 1, "n_epochs": 1, "gradient_steps": 1, "train_freq": 1,
              "learning_starts": 0, "n_envs": 1, "n_timesteps": 1, "target_update_interval": 1}
REAL_KEYS = {"learning_rate": (0.0, False, None), "gamma": (0.0, False, 1.0), "tau": (0.0, False, 1.0),
             "gae_lambda": (0.0, True, 1.0), "clip_range": (0.0, False, None), "vf_coef": (0.0, True, None),
             "max_grad_norm": (0.0, False, None), "target_entropy": (None, True, None),
             "ent_coef": (0.0, True, None), "lambda_temporal": (0.0, True, None),
             "lambda_spatial": (0.0, True, None), "spatial_std": (0.0, True, None)}


def _check_real(key: str, value) -> None:
    from agents.hyperparams import SCHEDULED_KEYS, linear_schedule

    lo, lo_in, hi = REAL_KEYS[key]
    if key in SCHEDULED_KEYS and isinstance(value, str) and value.startswith("lin_"):
        try:
            value = linear_schedule(key, value).start  # its start is checked as the plain value would be
        except ValueError as exc:
            raise HyperparameterError(str(exc)) from None
    if isinstance(value, str) and (value == "auto" or key == "ent_coef" and value.startswith("auto_")):
        value = value.removeprefix("auto").removeprefix("_") or None
        if value is None:
            return
        try:
            value = float(value)
        except ValueError:
            raise HyperparameterError(f"{key}: {value!r} is not a number") from None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        auto = " or auto" if key in ("ent_coef", "target_entropy") else ""
        raise HyperparameterError(f"{key}: must be a finite number{auto}, got {value!r}")
    if lo is not None and (value < lo or value == lo and not lo_in) or hi is not None and value > hi:
        raise HyperparameterError(f"{key}: {value!r} is out of range ({'>=' if lo_in else '>'} {lo:g}"
                                  + (f", <= {hi:g})" if hi is not None else ")"))


def check_block(block: dict) -> None:
    """Refuse, before any env or model is built, values SB3 would reject late (a traceback after minutes)
    or take silently (NaN): counts must be whole numbers >= their minimum, rates finite and in range."""
    for key, value in block.items():
        if key in COUNT_KEYS and not (key == "train_freq" and isinstance(value, (list, tuple))):
            whole = isinstance(value, int) or isinstance(value, float) and value.is_integer()  # YAML's 1.2e5
            if isinstance(value, bool) or not whole or value < COUNT_KEYS[key]:
                raise HyperparameterError(f"{key}: must be a whole number >= {COUNT_KEYS[key]}, got {value!r}")
        elif key in REAL_KEYS:
            _check_real(key, value)
        elif key == "policy_kwargs":
            _check_policy_kwargs(value)


def _check_policy_kwargs(value) -> None:
    """policy_kwargs as data (``policy_kwargs_of``) whose net_arch, if given, is layer sizes >= 1 (a list, or a
    dict of lists per network): a size of -5 was torch's error after the envs were built, exit 1."""
    from agents.hyperparams import policy_kwargs_of

    try:
        kwargs = policy_kwargs_of(value) if isinstance(value, str) else value
    except ValueError as exc:
        raise HyperparameterError(str(exc)) from None
    if not isinstance(kwargs, dict):
        raise HyperparameterError(f"policy_kwargs: must be dict(KEY=VALUE, ...), got {value!r}")
    arch = kwargs.get("net_arch", [])
    for sizes in arch.values() if isinstance(arch, dict) else [arch]:
        if not isinstance(sizes, (list, tuple)) or not all(type(n) is int and n >= 1 for n in sizes):
            raise HyperparameterError(f"policy_kwargs: net_arch = {arch!r}: must be layer sizes, whole numbers >= 1 "
                                      "(a list, or a dict of lists)")


def run_length(options: Namespace, block: dict) -> tuple[int, int]:
    """(total env steps, number of envs) of a run: the options', else the block's (one env when it names none)."""
    return options.timesteps or int(block["n_timesteps"]), options.n_envs or int(block.get("n_envs", 1))


def check_rollout(options: Namespace) -> None:
    """Refuse an on-policy run (PPO) whose steps are fewer than one rollout, n_steps x n_envs: SB3 collects a whole
    rollout before it looks at the total, so such a run would train more steps than asked, with its schedules
    past their end. A continued model (--init-from) keeps its own n_steps unless --hyperparams sets it: not
    known before it is loaded, so not checked here."""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    from agents.sb3 import ALGOS

    algo = ALGOS[options.algo]
    if not issubclass(algo, OnPolicyAlgorithm) or options.init_from and "n_steps" not in options.overrides:
        return
    block = hyperparameter_block(options)
    timesteps, n_envs = run_length(options, block)
    n_steps = int(block.get("n_steps", inspect.signature(algo.__init__).parameters["n_steps"].default))
    if timesteps < n_steps * n_envs:
        given = f"--timesteps {timesteps}" if options.timesteps else f"n_timesteps {timesteps}"
        raise HyperparameterError(f"{given}: fewer than one {options.algo} rollout, n_steps x n_envs = {n_steps} x "
                                  f"{n_envs} = {n_steps * n_envs} steps; give at least that many, or a smaller "
                                  "--hyperparams n_steps:N or --n-envs")


def env_factory(env_id: str, env_kwargs: dict, wrapper=None):
    """A no-argument maker of one monitored (and wrapped) env, as SB3's vector envs take."""
    def make():
        import gymnasium as gym
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(gym.make(env_id, **env_kwargs))
        return wrapper(env) if wrapper else env
    return make


def hyperparameter_block(options: Namespace) -> dict:
    """The algorithm's block of agents/hyperparams.yaml with the options' overrides (recorded in the config)."""
    from agents.hyperparams import load_block

    block = load_block(options.algo)
    if options.env_wrapper is not None:
        block.pop("env_wrapper", None)
        if options.env_wrapper != "none":
            block["env_wrapper"] = options.env_wrapper
    block.update(explicit_hyperparameters(options))
    return block


def explicit_hyperparameters(options: Namespace) -> dict:
    """The hyperparameters the command itself sets (--hyperparams, --target-entropy, --ent-coef): what a
    continued model (--init-from) takes over from its saved ones."""
    named = {"target_entropy": options.target_entropy, "ent_coef": options.ent_coef}
    return {**{k: v for k, v in named.items() if v is not None}, **options.overrides}


def native_vec_env(env_kwargs: dict, n_envs: int, seed: int, action_map=None):
    """The native vector KneeFES-v0 (one compiled call steps all ``n_envs``) as a monitored SB3 VecEnv, row i
    seeded ``seed + i`` as ``make_vec_env`` seeds its envs; ``action_map`` in place of an action wrapper."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.vec import NativeVecEnv

    env = NativeVecEnv(gym.make_vec(ENV_ID_WITH_MODULE, num_envs=n_envs, vectorization_mode="vector_entry_point",
                                    **env_kwargs), action_map)
    env.seed(seed)
    return VecMonitor(env)


def make_envs(options: Namespace, env_kwargs: dict, n_envs: int, wrapper):
    """(training vector env, evaluation vector env, evaluation episodes): with ``randomize``, a fixed
    evaluation of one episode on each of the five legs at its nominal Fcm. Several training envs without
    ``--subproc``, with no env wrapper or an action map's, are the native vector env."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from fes_gym.subjects import SUBJECTS

    vector_action = getattr(wrapper, "vector_action", None)  # a stateless action map: the native env takes it
    residual = {key: value for key in ("range_deg", "change_weight")
                if (value := getattr(options, f"residual_{key}", None)) is not None}
    if residual:  # train.py allows them on the residual wrapper only
        wrapper = functools.partial(wrapper, **residual)
    if n_envs > 1 and not options.subproc and (wrapper is None or vector_action is not None):
        env = native_vec_env(env_kwargs, n_envs, options.seed, vector_action)
    else:
        env = make_vec_env(ENV_ID_WITH_MODULE, n_envs=n_envs, seed=options.seed, env_kwargs=env_kwargs,
                           vec_env_cls=SubprocVecEnv if options.subproc else DummyVecEnv, wrapper_class=wrapper)
    if options.randomize:
        eval_env = DummyVecEnv([env_factory(ENV_ID_WITH_MODULE, {**env_kwargs, "randomize": False, "subject": leg},
                                            wrapper) for leg in SUBJECTS])
        return env, eval_env, len(SUBJECTS)
    eval_env = make_vec_env(ENV_ID_WITH_MODULE, n_envs=1, seed=options.seed + 10_000, env_kwargs=env_kwargs,
                            wrapper_class=wrapper)
    return env, eval_env, 5 if options.task == "random" else 1


def inherit_residual_options(options: Namespace) -> None:
    """A continued residual model (--init-from) keeps its residual range (and the training reward's change
    weight) unless the command sets them."""
    config_path = Path(options.init_from).with_suffix(".json") if options.init_from else None
    if config_path is None or not config_path.exists():
        return
    from agents.residual import check_change_weight, check_range_deg

    saved = json.loads(config_path.read_text(encoding="utf-8"))
    for name, check in (("residual_range_deg", check_range_deg), ("residual_change_weight", check_change_weight)):
        if getattr(options, name, None) is None and saved.get(name) is not None:
            try:  # the same rule the wrapper applies, here naming the file the value came from
                setattr(options, name, check(saved[name], f"--init-from {config_path}: {name}"))
            except ValueError as exc:
                raise HyperparameterError(str(exc)) from None


def make_model(options: Namespace, block: dict, env) -> tuple[object, dict, int | None]:
    """(model, the config of the model it continues or {}, the transitions of the replay buffer loaded with it or
    None): a new model, or ``init_from`` loaded (weights, optimiser, entropy coefficient; the replay buffer saved
    beside it, else a new one)."""
    from agents.hyperparams import algo_kwargs
    from agents.sb3 import ALGOS

    algo_cls = ALGOS[options.algo]
    if options.init_from:
        config_path = Path(options.init_from).with_suffix(".json")
        previous = json.loads(config_path.read_text(encoding="utf-8")) if config_path.exists() else {}
        changed = algo_kwargs(explicit_hyperparameters(options))
        if "policy_kwargs" in changed:
            raise HyperparameterError(f"--init-from {options.init_from}: --hyperparams policy_kwargs cannot change "
                                      "the networks of a model that training continues")
        try:  # the command's own hyperparameters replace the saved model's (SB3 sets them before its setup)
            model = algo_cls.load(options.init_from, env=env, device="cpu", seed=options.seed, **changed)
        except Exception as exc:  # noqa: BLE001 - SB3 raises anything from a zip that is not its model
            raise HyperparameterError(f"--init-from {options.init_from}: not a {options.algo} model for this env "
                                      f"with these hyperparameters ({type(exc).__name__}: "
                                      f"{' '.join(str(exc).split())[:200]})") from None
        return model, previous, load_replay_buffer(model, options.init_from)
    try:
        model = algo_cls(block["policy"], env, seed=options.seed, verbose=0, device="cpu", **algo_kwargs(block))
        return model, {}, None
    except (TypeError, ValueError, AssertionError) as exc:  # e.g. a --hyperparams value of the wrong type
        raise HyperparameterError(f"invalid {options.algo} hyperparameters: {exc}") from None


def callbacks(options: Namespace, eval_env, n_eval: int, n_envs: int, run_dir: Path, name: str, timesteps: int):
    from stable_baselines3.common.callbacks import (
        CallbackList,
        CheckpointCallback,
        EvalCallback,
        ProgressBarCallback,
    )
    from tqdm import TqdmExperimentalWarning

    from agents.sb3 import AnnealTargetEntropy, AveragedActorEval, StopAfterWallTime

    # SB3's progress bar is tqdm.rich, which warns that it is experimental on every run
    warnings.filterwarnings("ignore", category=TqdmExperimentalWarning)
    # the native vector env (VecMonitor) trains, DummyVecEnv evaluates: the same env, of another class
    warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
    evaluation = dict(n_eval_episodes=n_eval, eval_freq=max(options.eval_freq // n_envs, 1),
                      best_model_save_path=str(run_dir), log_path=str(run_dir), deterministic=True, verbose=0)
    average_steps = getattr(options, "average_actor_steps", None)
    out = [AveragedActorEval(eval_env, average_steps, **evaluation) if average_steps
           else EvalCallback(eval_env, **evaluation),
           CheckpointCallback(save_freq=max(CHECKPOINT_EVERY_STEPS // n_envs, 1),
                              save_path=str(run_dir / "checkpoints"), name_prefix=name),
           ProgressBarCallback()]
    if options.max_minutes:
        out.append(StopAfterWallTime(options.max_minutes * 60.0))
    if getattr(options, "target_entropy_final", None) is not None:
        out.append(AnnealTargetEntropy(options.target_entropy_final, timesteps))
    return CallbackList(out)


OUTPUT_SUFFIXES = {"zip": ".zip", "json": ".json", "progress": "_progress.csv"}  # a run's files: <name><suffix>
REPLAY_BUFFER_SUFFIX = "_replay_buffer.pkl"  # --save-replay-buffer's file, read back by --init-from


def replay_buffer_path(model_path: Path) -> Path:
    """Where a saved model's replay buffer lies: ``<stem>_replay_buffer.pkl`` beside its zip."""
    model_path = Path(model_path)
    return model_path.with_name(model_path.stem + REPLAY_BUFFER_SUFFIX)


def reserve_outputs(outputs, out_dir: Path, name: str, replay_buffer: bool = False) -> dict[str, Path]:
    """The temporary files (``fes_gym.cli.common.Outputs``) a run writes, moved to ``out_dir/<name><suffix>`` when the
    whole run succeeded (with ``replay_buffer``: the final replay buffer too); ``out_dir`` is made (with its
    parents) if missing."""
    outputs.folder(out_dir, "--out-dir", parents=True)
    suffixes = {**OUTPUT_SUFFIXES, **({"replay_buffer": REPLAY_BUFFER_SUFFIX} if replay_buffer else {})}
    return {kind: outputs.file(Path(out_dir) / f"{name}{suffix}", "--out-dir") for kind, suffix in suffixes.items()}


def load_replay_buffer(model, model_path: Path) -> int | None:
    """Load the replay buffer saved beside ``model_path`` (``--save-replay-buffer``) into ``model``, so that a
    continued off-policy run does not restart its critic from a few thousand transitions of one policy;
    returns the number of transitions, None if there is no such file."""
    path = replay_buffer_path(model_path)
    if not path.exists() or not hasattr(model, "load_replay_buffer"):
        return None
    try:
        with open(path, "rb") as handle:
            model.load_replay_buffer(handle)
    except Exception as exc:  # noqa: BLE001 - unpickling raises anything from a file that is not a buffer
        raise HyperparameterError(f"--init-from {path}: not a replay buffer ({type(exc).__name__}: "
                                  f"{' '.join(str(exc).split())[:200]})") from None
    shape = tuple(model.replay_buffer.observations.shape[2:])
    if shape != tuple(model.observation_space.shape):
        raise HyperparameterError(f"--init-from {path}: replay buffer of observations {shape}, the model's are "
                                  f"{tuple(model.observation_space.shape)}")
    return int(model.replay_buffer.size())


def train(options: Namespace, command: str, files: dict[str, Path]) -> dict:
    """Train as ``options`` say (train.py's parsed options, ``overrides``, ``leg_name`` and ``name`` included)
    and write the model, its progress CSV and its JSON config into ``files`` ("zip", "progress", "json": the
    temporary files of train.py's ``Outputs``); returns the config. ``command``: the command line, recorded
    in the config. TensorBoard logs and checkpoints go to a fresh folder under ``options.tb_dir``, so that
    no earlier run's best model can be taken for this one's."""
    import tempfile

    import torch
    from stable_baselines3.common.logger import configure

    from agents.sb3 import env_kwargs_of

    torch.set_num_threads(options.threads)
    inherit_residual_options(options)
    block = hyperparameter_block(options)
    try:
        check_block(block)  # before any env or model is built
    except HyperparameterError as exc:
        raise HyperparameterError(f"--hyperparams: {exc}") from None
    timesteps, n_envs = run_length(options, block)
    env_kwargs = env_kwargs_of(options, block.get("env_kwargs"))
    wrapper = wrapper_class(block.get("env_wrapper"))
    env, eval_env, n_eval = make_envs(options, env_kwargs, n_envs, wrapper)
    try:
        model, previous, buffer_transitions = make_model(options, block, env)
        if options.target_entropy_final is not None and getattr(model, "ent_coef_optimizer", None) is None:
            raise HyperparameterError(f"--target-entropy-final: the entropy coefficient is fixed "
                                      f"({getattr(model, 'ent_coef', '?')}); it needs ent_coef auto")
        Path(options.tb_dir).mkdir(parents=True, exist_ok=True)
        run_dir = Path(tempfile.mkdtemp(prefix=f"{options.name}_{time.strftime('%Y%m%d-%H%M%S')}_",
                                        dir=options.tb_dir))
        os.chmod(run_dir, umask_mode(folder=True))
        model.set_logger(configure(str(run_dir), ["csv", "tensorboard"]))
        start = time.perf_counter()
        model.learn(total_timesteps=timesteps,
                    callback=callbacks(options, eval_env, n_eval, n_envs, run_dir, options.name, timesteps))
        wall_s = time.perf_counter() - start
    finally:
        env.close()
        eval_env.close()
    saved = save_run(model, run_dir, files, earlier_progress(options.init_from, previous))
    config = {
        "command": command, "algo": options.algo, "env_id": ENV_ID, "env_kwargs": env_kwargs, "seed": options.seed,
        "n_envs": n_envs, "vec_env": type(env.unwrapped).__name__, "timesteps_requested": timesteps,
        "timesteps_done": int(model.num_timesteps),
        "wall_time_s": round(wall_s, 1), "torch_threads": options.threads, "cpu_count": os.cpu_count(),
        "saved": saved, "hyperparameters": block,
        "run_dir": str(run_dir), "replay_buffer_saved": "replay_buffer" in files,
        **run_extras(options, block, previous, buffer_transitions, wall_s, int(model.num_timesteps)),
    }
    Path(files["json"]).write_text(json.dumps(config, indent=2) + "\n", encoding="utf-8")
    return config


def chain_steps(previous: dict) -> int | None:
    """The env steps of the whole chain a continued model was trained in (its own alone if it continued none)."""
    steps = previous.get("timesteps_total", previous.get("timesteps_done"))
    return None if steps is None else int(steps)


def earlier_progress(init_from: str | None, previous: dict) -> tuple[Path, int] | None:
    """(the continued model's progress CSV, the env steps of its whole chain) when that CSV lies beside it."""
    if not init_from:
        return None
    path = Path(init_from).with_name(Path(init_from).stem + OUTPUT_SUFFIXES["progress"])
    steps = chain_steps(previous)
    return (path, steps) if path.exists() and steps is not None else None


def write_progress(run_csv: Path, out: Path, earlier: tuple[Path, int] | None) -> None:
    """The run's progress CSV; a continued run's comes after the rows of the chain it continues, its env steps
    counted on from that chain's (so that one file is the learning curve of the whole chain)."""
    import csv

    if earlier is None:
        shutil.copyfile(run_csv, out)
        return
    earlier_csv, offset = earlier
    with earlier_csv.open(encoding="utf-8") as f:
        earlier_reader = csv.DictReader(f)
        earlier_fields, rows = earlier_reader.fieldnames or [], list(earlier_reader)  # [] for an empty file
    with run_csv.open(encoding="utf-8") as f:
        reader = csv.DictReader(f)
        fields = list(dict.fromkeys([*earlier_fields, *(reader.fieldnames or [])]))
        for row in reader:
            if row.get("time/total_timesteps"):
                row["time/total_timesteps"] = str(int(float(row["time/total_timesteps"])) + offset)
            rows.append(row)
    with out.open("w", encoding="utf-8", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, restval="")
        writer.writeheader()
        writer.writerows(rows)


def save_run(model, run_dir: Path, files: dict[str, Path], earlier: tuple[Path, int] | None = None) -> str:
    """Write the run's model (its best periodic evaluation, else the final one), progress CSV (after the
    ``earlier`` one's rows, see ``write_progress``) and, if asked for, the final replay buffer into ``files``;
    returns which model was saved."""
    model.save(run_dir / "final_model")
    if "replay_buffer" in files:
        with open(files["replay_buffer"], "wb") as handle:  # a handle: SB3 would rename a path to end in .pkl
            model.save_replay_buffer(handle)
    best = run_dir / "best_model.zip"
    chosen = best if best.exists() else run_dir / "final_model.zip"
    shutil.copyfile(chosen, files["zip"])
    if (run_dir / "progress.csv").exists():
        write_progress(run_dir / "progress.csv", files["progress"], earlier)
    return "best periodic evaluation" if chosen == best else "final"


def run_extras(options: Namespace, block: dict, previous: dict, buffer_transitions: int | None, wall_s: float,
               model_steps: int) -> dict:
    """The config entries only some runs have: the residual range, the entropy target's end, the continued run
    (``previous``: its config; ``buffer_transitions``: those of its replay buffer loaded, None for a new buffer)."""
    from agents.residual import RESIDUAL_RANGE_DEG
    from agents.sb3 import RESIDUAL_WRAPPER

    extras = {}
    if block.get("env_wrapper") == RESIDUAL_WRAPPER:  # agents.sb3.SB3Policy rebuilds the action map with it
        extras["residual_range_deg"] = options.residual_range_deg or RESIDUAL_RANGE_DEG
        extras["residual_change_weight"] = options.residual_change_weight or 0.0  # training reward only
    if options.target_entropy_final is not None:
        extras["target_entropy_final"] = options.target_entropy_final
    if getattr(options, "average_actor_steps", None):
        extras["average_actor_steps"] = options.average_actor_steps  # the saved actor is this average
    if options.init_from:
        # the whole chain: the continued model's own record nests the one it continued, and so on
        extras["init_from"] = {"model": str(options.init_from), "command": previous.get("command"),
                               "seed": previous.get("seed"), "timesteps_done": previous.get("timesteps_done"),
                               "wall_time_s": previous.get("wall_time_s"),
                               "replay_buffer_transitions": buffer_transitions,
                               "init_from": previous.get("init_from")}
        chain_wall_s = previous.get("wall_time_total_s", previous.get("wall_time_s")) or 0.0
        extras["timesteps_total"] = model_steps + (chain_steps(previous) or 0)
        extras["wall_time_total_s"] = round(wall_s + float(chain_wall_s), 1)
    return extras
