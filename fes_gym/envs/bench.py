"""Throughput of KneeFES-v0 (one environment, random actions), for ``fes_gym.bench``."""

from __future__ import annotations

import time

import numpy as np

from fes_gym import ENV_ID
from fes_gym.envs.knee_fes import KneeFESEnv


def bench_env(n_steps: int = 50_000, task: str = "track", seed: int = 0) -> dict:
    """Env steps per second with uniform random actions on one unwrapped env (resets included)."""
    env = KneeFESEnv(task=task)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (n_steps, env.action_space.shape[0])).astype(np.float32)
    env.reset(seed=seed)
    for a in actions[:200]:  # compile / warm caches outside the timed loop
        if any(env.step(a)[2:4]):
            env.reset()
    env.reset(seed=seed)
    episodes = 0
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
            episodes += 1
    elapsed_s = time.perf_counter() - start
    return {"env": ENV_ID, "task": task, "steps": n_steps, "episodes": episodes,
            "seconds": elapsed_s, "steps_per_s": n_steps / elapsed_s}


def section(quick: bool = False) -> dict:
    """The environment's section of ``results/bench.md``."""
    r = bench_env(n_steps=2_000 if quick else 50_000)
    return {"title": f"{ENV_ID} (one environment, random actions, one core)", "rows": [
        (f"env steps per s ({r['task']}, {r['steps']:,} steps, {r['episodes']} resets)", f"{r['steps_per_s']:,.0f}",
         ">= 10,000"),
    ]}
