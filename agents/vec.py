"""The native vector KneeFES-v0 (``fes_gym.envs.vector``) as a Stable-Baselines3 ``VecEnv``.

SB3 resets a finished episode in the same step (the step's observation is the new episode's first, the
last one is ``info["terminal_observation"]``); Gymnasium 1.x vector envs reset it at the next step. The
adapter resets the finished rows at once with ``reset(options={"reset_mask": done})``, so the native env
never reaches its own autoreset. Per-row info dicts are built for finished rows only (the step's values,
``metrics``, ``terminal_observation``, ``TimeLimit.truncated``); the others get ``TimeLimit.truncated``
alone: building 256 dicts per step would cost more than the physics. Wrap it in ``VecMonitor`` for the
episode statistics SB3 logs. An element-wise action map (a wrapper's ``vector_action``) stands in for
the action wrapper a single env would get.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
from stable_baselines3.common.vec_env import VecEnv


def row_info(infos: dict, b: int) -> dict:
    """Row b of a Gymnasium vector info dict (arrays with ``_key`` masks, nested dicts alike)."""
    out = {}
    for key, value in infos.items():
        if key.startswith("_") or not infos.get("_" + key, np.zeros(b + 1, bool))[b]:
            continue
        out[key] = row_info(value, b) if isinstance(value, dict) else value[b]
    return out


class NativeVecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a Gymnasium ``VectorEnv`` with next-step autoreset and ``reset_mask`` (the native
    KneeFES-v0 one). ``get_attr``/``set_attr``/``env_method`` reach its sub-environments (``venv.envs``),
    which hold each episode's draws (leg, reference) but not its state (the vector env's arrays do).
    ``action_map``: applied to the (n_envs, n_act) actions before the env gets them, e.g. ``wrappers.rectified``."""

    def __init__(self, venv, action_map: Callable[[np.ndarray], np.ndarray] | None = None):
        self.venv = venv
        self.action_map = action_map
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    def reset(self):
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] or None if all(o == self._options[0] for o in self._options) else None
        obs, infos = self.venv.reset(seed=seeds, options=options)
        self.reset_infos = [row_info(infos, b) for b in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions if self.action_map is None else self.action_map(actions)

    def step_wait(self):
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
        out = [{"TimeLimit.truncated": False} for _ in range(self.num_envs)]
        if dones.any():
            finished = np.flatnonzero(dones)
            for b in finished:
                out[b] = {**row_info(infos, b), "terminal_observation": obs[b].copy(),
                          "TimeLimit.truncated": bool(truncated[b] and not terminated[b])}
            new_obs, reset_infos = self.venv.reset(options={"reset_mask": dones})
            obs[finished] = new_obs[finished]
            for b in finished:
                self.reset_infos[b] = row_info(reset_infos, b)
        return obs, rewards.astype(np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "render_mode":
            return [None] * len(list(self._get_indices(indices)))
        return [getattr(self.venv.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._get_indices(indices):
            setattr(self.venv.envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [getattr(self.venv.envs[i], method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))
