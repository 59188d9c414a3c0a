"""Read ``agents/hyperparams.yaml`` (rl-zoo3 blocks keyed by algorithm) for train.py and rl-zoo3."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import yaml

from fes_gym import ENV_ID

HYPERPARAMS_PATH = Path(__file__).with_name("hyperparams.yaml")
# rl-zoo3 keys that are not keyword arguments of the SB3 algorithm
ZOO_ONLY_KEYS = ("n_timesteps", "policy", "env_kwargs", "n_envs", "normalize", "env_wrapper")
# keys that take rl-zoo3's "lin_<start>": a value falling linearly from start to 0 over the run
SCHEDULED_KEYS = ("learning_rate", "clip_range")


def load_block(algo: str, path: Path = HYPERPARAMS_PATH) -> dict:
    """The rl-zoo3 block of ``algo`` for KneeFES-v0, as written in the file."""
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    if algo not in data:
        raise ValueError(f"{path}: no block for algo {algo!r}; present: {', '.join(data)}")
    return dict(data[algo][ENV_ID])


def linear_schedule(key: str, text: str):
    """rl-zoo3's ``lin_<start>`` as an SB3 schedule (SB3 calls it with the progress remaining, 1 -> 0)."""
    from stable_baselines3.common.utils import LinearSchedule

    try:
        start = float(text.removeprefix("lin_")) if text.startswith("lin_") else math.nan
    except ValueError:
        start = math.nan
    if not math.isfinite(start) or start <= 0:
        raise ValueError(f"{key}: {text!r} is neither a number nor lin_<start> with a start > 0")
    return LinearSchedule(start, 0.0, 1.0)


def algo_kwargs(block: dict) -> dict:
    """SB3 constructor keywords of a block (policy_kwargs evaluated as rl-zoo3 does: a dict(...) string;
    ``lin_<start>`` schedules built)."""
    kwargs = {k: v for k, v in block.items() if k not in ZOO_ONLY_KEYS}
    if isinstance(kwargs.get("policy_kwargs"), str):
        kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"], {"dict": dict})  # rl-zoo3's own convention
    for key in SCHEDULED_KEYS:
        if isinstance(kwargs.get(key), str):
            kwargs[key] = linear_schedule(key, kwargs[key])
    return kwargs


def algos_in_file(path: Path = HYPERPARAMS_PATH) -> list[str]:
    """The algorithms that have a block in the file."""
    return list(yaml.safe_load(path.read_text(encoding="utf-8")))


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] not in algos_in_file():
        sys.exit(f"usage: python -m agents.hyperparams {{{','.join(algos_in_file())}}}")
    print(yaml.safe_dump({ENV_ID: load_block(sys.argv[1])}, sort_keys=False), end="")
