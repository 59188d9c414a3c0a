"""Read ``agents/hyperparams.yaml`` (rl-zoo3 blocks keyed by algorithm) for train.py and rl-zoo3."""

from __future__ import annotations

import ast
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from fes_gym import ENV_ID

HYPERPARAMS_PATH = Path(__file__).with_name("hyperparams.yaml")
# rl-zoo3 keys that are not keyword arguments of the SB3 algorithm
ZOO_ONLY_KEYS = ("n_timesteps", "policy", "env_kwargs", "n_envs", "normalize", "env_wrapper")
# keys that take rl-zoo3's "lin_<start>": a value falling linearly from start to 0 over the run, or
# "lin_<start>_after_<fraction>": start held for that fraction of the run's steps, then falling linearly to 0
SCHEDULED_KEYS = ("learning_rate", "clip_range")


def load_block(algo: str, path: Path = HYPERPARAMS_PATH) -> dict:
    """The rl-zoo3 block of ``algo`` for KneeFES-v0, as written in the file."""
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    if algo not in data:
        raise ValueError(f"{path}: no block for algo {algo!r}; present: {', '.join(data)}")
    return dict(data[algo][ENV_ID])


@dataclass(frozen=True)
class HeldThenLinear:
    """``start`` over the first ``hold`` fraction of the run, then falling linearly to 0 at its end: the
    run's first part is the constant-rate run's, step for step, and only its last part is annealed."""

    start: float
    hold: float

    def __call__(self, progress_remaining: float) -> float:
        done = 1.0 - progress_remaining
        return self.start if done <= self.hold else self.start * max(1.0 - done, 0.0) / (1.0 - self.hold)


def linear_schedule(key: str, text: str):
    """rl-zoo3's ``lin_<start>`` as an SB3 schedule (SB3 calls it with the progress remaining, 1 -> 0), and
    ``lin_<start>_after_<fraction>`` as a ``HeldThenLinear``."""
    from stable_baselines3.common.utils import LinearSchedule

    start_text, after, hold_text = text.removeprefix("lin_").partition("_after_")
    try:
        start = float(start_text) if text.startswith("lin_") else math.nan
        hold = float(hold_text) if after else 0.0  # "lin_3e-4_after_" is refused, not read as lin_3e-4
    except ValueError:
        start = hold = math.nan
    if not math.isfinite(start) or start <= 0 or not 0 <= hold < 1:
        raise ValueError(f"{key}: {text!r} is neither a number nor lin_<start>[_after_<fraction>] with a start > 0 "
                         "and a fraction in [0, 1)")
    return HeldThenLinear(start, hold) if after else LinearSchedule(start, 0.0, 1.0)


def policy_kwargs_of(text: str) -> dict:
    """rl-zoo3's policy_kwargs string, ``dict(net_arch=[128, 128], ...)``, read as data: dict(...) calls (each key
    once) of finite numbers, strings, True/False/None, lists and tuples only (rl-zoo3 evals it: a config, a sweep or
    --hyperparams could run any code)."""
    try:
        value = _data(ast.parse(text, mode="eval").body)
    except (SyntaxError, ValueError, TypeError, RecursionError, MemoryError):  # the parser's words for deep nesting
        value = None
    if not isinstance(value, dict):
        raise ValueError(f"policy_kwargs: {text!r} is not dict(KEY=VALUE, ...) of numbers, strings and lists, "
                         "each key once")
    return value


def _data(node: ast.expr):
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
        keys = [k.arg for k in node.keywords]
        if None in keys or len(set(keys)) < len(keys):  # dict(**x), or a key twice (eval's SyntaxError)
            raise ValueError("dict(**x) or a key twice")
        return {k.arg: _data(k.value) for k in node.keywords}
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [_data(e) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    value = ast.literal_eval(node)  # -1.0 too; any node that is no literal a ValueError
    # literal_eval also reads bytes, sets, dicts, complex numbers, ... and 1e999 (inf): none is a policy's setting
    if value is None or type(value) in (bool, int, str) or type(value) is float and math.isfinite(value):
        return value
    raise ValueError(f"{value!r} is not a finite number, a string, True/False/None or a list")


def algo_kwargs(block: dict) -> dict:
    """SB3 constructor keywords of a block (policy_kwargs read as rl-zoo3 writes it, a dict(...) string:
    ``policy_kwargs_of``; ``lin_<start>`` schedules built)."""
    kwargs = {k: v for k, v in block.items() if k not in ZOO_ONLY_KEYS}
    if isinstance(kwargs.get("policy_kwargs"), str):
        kwargs["policy_kwargs"] = policy_kwargs_of(kwargs["policy_kwargs"])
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
