"""SB3 agents behind the common policy interface, and the training helpers train.py uses."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from sb3_contrib import TQC, CrossQ
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from agents.base import Policy
from agents.caps import CapsSAC
from agents.residual import RESIDUAL_RANGE_DEG, check_range_deg
from agents.wrappers import wrapper_class

RESIDUAL_WRAPPER = "agents.residual.ResidualOnFeedforward"

ALGOS = {"sac": SAC, "ppo": PPO, "tqc": TQC, "crossq": CrossQ, "sac_caps": CapsSAC}
# off-policy with SAC's automatic entropy coefficient and a replay buffer
ENTROPY_ALGOS = ("sac", "tqc", "crossq", "sac_caps")


def env_kwargs_of(args, defaults: dict | None = None) -> dict:
    """KneeFES-v0 keyword arguments: the hyperparameter block's ``env_kwargs`` (``defaults``) overridden
    by train.py's options (JSON-friendly, stored beside the model)."""
    kwargs = dict(defaults or {})
    kwargs.update(subject=args.subject, fcm=args.fcm, task=args.task, muscles=args.muscles)
    if args.fatigue:
        kwargs["fatigue"] = True
    if args.randomize:
        subjects = getattr(args, "randomize_subjects", None)
        if args.randomize == "both" and not subjects:
            kwargs["randomize"] = True
        else:
            kwargs["randomize"] = {"fcm_around": args.randomize} | ({"subjects": list(subjects)} if subjects else {})
    if getattr(args, "w_co", None) is not None:
        kwargs["w_co"] = args.w_co
    return kwargs


def saved_algo(path: Path) -> str:
    """The algorithm of a saved SB3 model, read from the model file's own record of its constructor
    arguments (those no other algorithm of ``ALGOS`` has, leaving out an algorithm that has them all, as TQC has
    SAC's, are all there; where both match, the one with more arguments wins), never from its name."""
    import inspect
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            saved = set(json.loads(z.read("data")))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: not a saved SB3 model ({exc})") from None
    params = {algo: set(inspect.signature(cls.__init__).parameters) for algo, cls in ALGOS.items()}
    own = {algo: mine - set().union(*(p for a, p in params.items() if a != algo and not mine <= p))
           for algo, mine in params.items()}
    found = sorted((len(params[algo]), algo) for algo, mine in own.items() if mine <= saved)
    if not found or len(found) > 1 and found[-1][0] == found[-2][0]:
        raise ValueError(f"{path}: cannot tell which of {', '.join(ALGOS)} saved it; give the algorithm as "
                         "'algo' in the JSON config beside it")
    return found[-1][1]


class StopAfterWallTime(BaseCallback):
    """Ends training once ``budget_s`` of wall time has passed (a shared machine: a hard time budget)."""

    def __init__(self, budget_s: float):
        super().__init__()
        self.budget_s = budget_s
        self._start = time.perf_counter()

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        return time.perf_counter() - self._start < self.budget_s


class AnnealTargetEntropy(BaseCallback):
    """SAC's entropy target moved linearly from its value at the start of training to ``final`` at the end of
    ``timesteps`` steps: a coarse, exploring policy first, a precise one (a small PW noise) at the end."""

    def __init__(self, final: float, timesteps: int):
        super().__init__()
        self.final = float(final)
        self.timesteps = int(timesteps)
        self.start = math.nan
        self._t0 = 0

    def _on_training_start(self) -> None:
        self.start = float(self.model.target_entropy)
        self._t0 = self.model.num_timesteps

    def _on_step(self) -> bool:
        done = min((self.model.num_timesteps - self._t0) / max(self.timesteps, 1), 1.0)
        self.model.target_entropy = self.start + (self.final - self.start) * done
        self.logger.record("train/target_entropy", self.model.target_entropy)
        return True


class AveragedActorEval(EvalCallback):
    """SB3's ``EvalCallback`` of an exponential moving average of the actor's weights (Polyak averaging of the
    iterates, as SWA does for SGD), over ``horizon_steps`` env steps: the actor that is evaluated and saved as the
    best model is the average, the one that acts and learns is unchanged. SAC's actor follows its critic's
    action gradient, which at the PW precision the fatigue target needs is mostly noise (docs/experiments/plain_sac.md,
    session 6); an average of the iterates keeps their common direction and cancels much of that noise."""

    def __init__(self, eval_env, horizon_steps: int, **kwargs):
        super().__init__(eval_env, **kwargs)
        self.horizon_steps = int(horizon_steps)
        self.weights, self.average = [], []

    def _init_callback(self) -> None:
        super()._init_callback()
        # the actor's floating-point tensors (weights, and a batch-normalised one's running statistics), updated
        # in place by its optimiser
        self.weights = [t for t in self.model.actor.state_dict().values() if t.is_floating_point()]
        self.average = [t.clone() for t in self.weights]

    def _swap(self) -> None:
        """Exchange the actor's weights with the average's (twice: back as they were)."""
        import torch

        with torch.no_grad():
            for param, average in zip(self.weights, self.average):
                current = param.detach().clone()
                param.copy_(average)
                average.copy_(current)

    def _on_step(self) -> bool:
        import torch

        weight = min(self.training_env.num_envs / self.horizon_steps, 1.0)  # this call's env steps
        with torch.no_grad():
            for param, average in zip(self.weights, self.average):
                average.lerp_(param, weight)
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return True
        self._swap()
        try:
            return super()._on_step()
        finally:
            self._swap()


class SB3Policy(Policy):
    """A trained model of one of ``ALGOS`` (zip + its JSON config from train.py), acting deterministically in
    the wrapper it was trained in (``wrap``: the JSON's ``env_wrapper``, with the residual range it recorded)."""

    def __init__(self, model_path: str | Path):
        path = Path(model_path)
        config_path = path.with_suffix(".json")
        self.config = json.loads(config_path.read_text(encoding="utf-8")) if config_path.exists() else {}
        algo = self.config.get("algo") or saved_algo(path)
        self.model = ALGOS[algo].load(path, device="cpu")
        self.path = path
        self.name = ALGOS[algo].__name__
        self.env_kwargs = self.config.get("env_kwargs", {})
        wrapper = self.config.get("hyperparameters", {}).get("env_wrapper")
        try:
            self.wrapper_class = wrapper_class(wrapper)
        except (ValueError, ImportError, AttributeError) as exc:
            raise ValueError(f"{path}: trained with env_wrapper {wrapper!r}, which cannot be rebuilt ({exc})") from None
        self.wrapper_kwargs = dict(getattr(self.wrapper_class, "evaluation_kwargs", {}))  # e.g. no training draws
        if wrapper == RESIDUAL_WRAPPER:  # with the range it was trained with (older models: the default)
            range_deg = self.config.get("residual_range_deg", RESIDUAL_RANGE_DEG)
            self.wrapper_kwargs["range_deg"] = check_range_deg(range_deg, f"{config_path}: residual_range_deg")
            self.name += " (residual)"

    def wrap(self, env):
        wrapped = self.wrapper_class(env, **self.wrapper_kwargs) if self.wrapper_class else env
        self.check_env(wrapped)
        return wrapped

    def check_env(self, env) -> None:
        """Refuse an env whose spaces are not the model's (e.g. both muscles for a quadriceps-only model), naming
        the env settings it was trained with, rather than fail on the first step with NumPy's broadcast error.
        ``env``: the wrapped env (``wrap``), whose spaces the model was trained on."""
        spaces = (self.model.observation_space.shape, self.model.action_space.shape)
        if (env.observation_space.shape, env.action_space.shape) != spaces:
            trained = ", ".join(f"{k}={self.env_kwargs[k]!r}" for k in ("task", "muscles") if k in self.env_kwargs)
            raise ValueError(f"{self.path.name} expects observations {spaces[0]} and actions {spaces[1]}, the env "
                             f"has {env.observation_space.shape} and {env.action_space.shape} (trained with "
                             f"{trained or 'the env defaults'}: make the env with those)")

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        # a corrupted measurement is bounded before the network sees it; its output is bounded after
        obs = np.nan_to_num(np.asarray(obs, dtype=np.float32), nan=0.0)
        space = self.model.observation_space
        action, _ = self.model.predict(np.clip(obs, space.low, space.high), deterministic=True)
        return np.clip(np.nan_to_num(np.asarray(action, dtype=np.float64), nan=-1.0), -1.0, 1.0)
