"""Throughput of KneeFES-v0 (one environment; the native vector env against Gymnasium's sync one), random
actions, for ``fes_gym.bench``."""

from __future__ import annotations

import time

import gymnasium as gym
import numba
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


def bench_vector(num_envs: int, mode: str, n_steps: int, seed: int = 0, **kwargs) -> float:
    """Env steps per second (sub-environment steps, autoresets included) of ``gymnasium.make_vec`` in ``mode``
    (``"vector_entry_point"``: the native vector env; ``"sync"``: SyncVectorEnv), random actions, track task."""
    envs = gym.make_vec(f"fes_gym:{ENV_ID}", num_envs=num_envs, vectorization_mode=mode, **kwargs)
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (n_steps + 20, *envs.action_space.shape))
    envs.reset(seed=seed)
    for a in actions[:20]:  # compile / warm caches outside the timed loop
        envs.step(a.astype(np.float32))
    start = time.perf_counter()
    for a in actions[20:].astype(np.float32):
        envs.step(a)
    elapsed_s = time.perf_counter() - start
    envs.close()
    return num_envs * n_steps / elapsed_s


def vector_section(quick: bool = False) -> dict:
    """The native vector env's section of ``results/bench.md``: against SyncVectorEnv at N = 64 (same run) and
    its throughput at N = 256, with ``num_threads`` 1 (its default) and all of numba's (on a loaded machine the
    parallel step waits for descheduled threads at every call); then both at N = 64 with Ding's muscle."""
    n_steps = 20 if quick else 400
    sync_64 = bench_vector(64, "sync", n_steps // 4)
    threads = numba.get_num_threads()
    native = {n_threads: [bench_vector(n, "vector_entry_point", n_steps, num_threads=n_threads) for n in (64, 256)]
              for n_threads in dict.fromkeys((1, threads))}
    rows = [("sync (SyncVectorEnv), N = 64: env steps per s", f"{sync_64:,.0f}", "baseline")]
    for n_threads, (at_64, at_256) in native.items():
        rows += [(f"native, N = 64, {n_threads} thread(s): env steps per s", f"{at_64:,.0f}", ""),
                 (f"native / sync, N = 64, {n_threads} thread(s)", f"{at_64 / sync_64:.1f} x", ">= 10 x"),
                 (f"native, N = 256, {n_threads} thread(s): env steps per s", f"{at_256:,.0f}",
                  ">= 500,000 on 2 cores")]
    ding_sync = bench_vector(64, "sync", n_steps // 4, muscle_model="ding")
    ding_native = bench_vector(64, "vector_entry_point", n_steps, muscle_model="ding")
    rows += [("Ding's muscle, native, N = 64, 1 thread(s): env steps per s", f"{ding_native:,.0f}", ""),
             ("Ding's muscle, native / sync, N = 64, 1 thread(s)", f"{ding_native / ding_sync:.1f} x", "")]
    return {"title": f"{ENV_ID} vector env (make_vec, track task, random actions, autoresets included)",
            "rows": rows}
