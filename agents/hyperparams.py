"""Read ``agents/hyperparams.yaml`` (rl-zoo3 blocks keyed by algorithm) for train.py and rl-zoo3."""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

from fes_gym import ENV_ID

HYPERPARAMS_PATH = Path(__file__).with_name("hyperparams.yaml")
# rl-zoo3 keys that are not keyword arguments of the SB3 algorithm
ZOO_ONLY_KEYS = ("n_timesteps", "policy", "env_kwargs", "n_envs", "normalize", "env_wrapper")


def load_block(algo: str, path: Path = HYPERPARAMS_PATH) -> dict:
    """The rl-zoo3 block of ``algo`` for KneeFES-v0, as written in the file."""
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    if algo not in data:
        raise ValueError(f"{path}: no block for algo {algo!r}; present: {', '.join(data)}")
    return dict(data[algo][ENV_ID])


def algo_kwargs(block: dict) -> dict:
    """SB3 constructor keywords of a block (policy_kwargs evaluated as rl-zoo3 does: a dict(...) string)."""
    kwargs = {k: v for k, v in block.items() if k not in ZOO_ONLY_KEYS}
    if isinstance(kwargs.get("policy_kwargs"), str):
        kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"], {"dict": dict})  # rl-zoo3's own convention
    return kwargs


def algos_in_file(path: Path = HYPERPARAMS_PATH) -> list[str]:
    """The algorithms that have a block in the file."""
    return list(yaml.safe_load(path.read_text(encoding="utf-8")))


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] not in algos_in_file():
        sys.exit(f"usage: python -m agents.hyperparams {{{','.join(algos_in_file())}}}")
    print(yaml.safe_dump({ENV_ID: load_block(sys.argv[1])}, sort_keys=False), end="")
