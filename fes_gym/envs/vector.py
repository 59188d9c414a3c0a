"""KneeFES-v0 as a native Gymnasium vector environment: N episodes advanced by one compiled batch call per step.

    envs = gymnasium.make_vec("fes_gym:KneeFES-v0", num_envs=64, vectorization_mode="vector_entry_point",
                              task="repetitive", fatigue=True, randomize=True)

Each sub-environment is a ``KneeFESEnv`` with the same keywords, which draws its episode at reset (leg, Fcm,
reference, noise: its own seeded ``np_random``, seed + i for sub-environment i as ``SyncVectorEnv`` does); the
steps of all of them then run in ``fes_gym.kernels.rk4_hold_rows``, and the reward, termination and
observation are computed for all rows at once, as ``KneeFESEnv.step`` computes them for one. So
sub-environment i follows the trajectory of ``gymnasium.make(..., **kwargs)`` reset with seed + i under the
same actions. Autoreset is Gymnasium 1.x's next-step mode (``metadata["autoreset_mode"]``): the step after
an episode ends resets that sub-environment, ignores its action and returns reward 0; ``reset`` takes
``options={"reset_mask": mask}`` to reset some sub-environments only.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from fes_gym import ENV_ID
from fes_gym.envs import knee_fes as kf
from fes_gym.envs import references as refs
from fes_gym.grid import NS_PER_S, make_grid
from fes_gym.kernels import rk4_hold_rows
from fes_gym.model import PW_SAFETY_LIMIT_US
from fes_gym.model import layout as L

GRID_TABLE_SIZE = 4096  # control-interval grids kept (one per leg timing and phase in the pulse period)
# what a leg's control-interval grid depends on besides its phase
TIMING_SLOTS = [L.FREQ, L.QUAD + L.TAU_C, L.QUAD + L.TAU_R, L.HAM + L.TAU_C, L.HAM + L.TAU_R]
STEP_INFO_KEYS = ("t_s", "theta_deg", "ref_deg", "error_deg", "pw_q_us", "pw_h_us", "alpha_q", "alpha_h", "r_co",
                  "cost_err", "cost_q", "cost_h", "cost_co", "penalty", "clipped", "n_clipped")


class GridTable:
    """The control-interval grids of the batch, concatenated so that one compiled call reads each row's own."""

    def __init__(self, dt_ns: int):
        self.dt_ns = dt_ns
        self._index: dict[tuple, int] = {}
        self._grids: list = []
        self.generation = 0  # counts the clearings: rows look their grids up again after one
        self.arrays: tuple = ()
        self.max_pulses = 1

    def index(self, leg, timing: tuple, phase_ns: int, t_ns: int) -> int:
        """The row of the grid of an interval starting at ``t_ns`` (phase ``phase_ns`` in the pulse period)."""
        key = (timing, phase_ns)
        g = self._index.get(key)
        if g is None:
            if len(self._grids) >= GRID_TABLE_SIZE:  # no exact period: intervals rarely repeat
                self._index.clear()
                self._grids.clear()
                self.generation += 1
            g = self._index[key] = len(self._grids)
            self._grids.append(make_grid(leg, (0.0, self.dt_ns / NS_PER_S), t0_ns=t_ns))
            self._concatenate()
        return g

    def _concatenate(self) -> None:
        grids = self._grids
        starts = [np.concatenate(([0], np.cumsum([len(getattr(g, f)) for g in grids]))).astype(np.int64)
                  for f in ("t_s", "h_s", "pulse_t_s")]
        values = [np.concatenate([getattr(g, f) for g in grids]) for f in ("t_s", "h_s", "pulse_t_s")]
        self.arrays = (*values, *starts)
        self.max_pulses = max(1, max(g.n_pulses for g in grids))


class KneeFESVectorEnv(VectorEnv):
    """``num_envs`` KneeFES-v0 episodes stepped together (the module docstring says how). Keywords: those of
    ``KneeFESEnv`` (``render_mode`` None only), ``max_episode_steps`` (the registered safety net, as
    ``TimeLimit`` applies it to the single environment) and ``num_threads``: the threads of the compiled step
    (default 1: on a shared machine a parallel step waits at every call for its descheduled threads; None:
    numba's setting)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, num_threads: int | None = 1,
                 **env_kwargs):
        for name, value in (("num_envs", num_envs), ("num_threads", 1 if num_threads is None else num_threads)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{ENV_ID}: {name} must be an integer >= 1, got {value!r}")
        self.num_threads = None if num_threads is None else min(num_threads, numba.config.NUMBA_NUM_THREADS)
        if env_kwargs.get("render_mode") is not None:
            raise ValueError(f"{ENV_ID}: the vector environment does not render; render_mode must be None")
        self.envs = [kf.KneeFESEnv(**env_kwargs) for _ in range(num_envs)]
        first = self.envs[0]
        self.num_envs = num_envs
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.n_act, self.task, self.control_dt = first.n_act, first.task, first.control_dt
        self.n_steps = first.n_steps
        self.max_episode_steps = max_episode_steps
        self._dt_ns = round(self.control_dt * NS_PER_S)
        self._grids = GridTable(self._dt_ns)
        self._alloc(num_envs, len(first._t_grid_s), first.observation_space.shape[0])
        self._autoreset = np.zeros(num_envs, bool)

    def _alloc(self, n: int, n_ref: int, n_obs: int) -> None:
        self._x = np.zeros((n, L.N_STATE))
        self._since = np.full((n, 2), -1.0)
        self._alpha = np.zeros((n, 2))
        self._t_ns = np.zeros(n, np.int64)
        self._period_ns = np.zeros(n, np.int64)
        self._timing: list[tuple] = [()] * n  # each row's leg timing (its grid's key with the phase)
        self._fixed_grid = np.zeros(n, bool)  # the same grid at every step (a whole number of pulse periods)
        self._grid_of_row = np.zeros(n, np.int64)
        self._grid_generation = -1
        self._buf = np.empty((2, n, 1))
        self._p = np.zeros((n, L.N_PARAMS))
        self._pw_max = np.zeros(n)
        self._ref = np.zeros((n, n_ref))
        self._k = np.zeros(n, np.int64)
        self._prev_action = np.full((n, self.n_act), -1.0)
        self._n_clipped = np.zeros(n, np.int64)
        self._return = np.zeros(n)
        self._terminated = np.zeros(n, bool)
        self._obs = np.zeros((n, n_obs), np.float32)
        self._traj = {key: np.zeros((n, self.n_steps + 1)) for key in kf.TRAJECTORY_KEYS}

    # -- Gymnasium API ----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        mask = np.ones(self.num_envs, bool) if mask is None else _reset_mask(mask, self.num_envs)
        seeds = [None] * self.num_envs if seed is None else (
            [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed))
        if len(seeds) != self.num_envs:
            raise ValueError(f"{ENV_ID}: need {self.num_envs} seeds, got {len(seeds)}")
        infos: dict = {}
        for b in np.flatnonzero(mask):
            infos = self._add_info(infos, self._reset_row(b, seeds[b], options or None), b)
        self._autoreset[mask] = False
        return self._obs.copy(), infos

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, self.n_act)
        stepped = ~self._autoreset
        if np.isnan(a[stepped]).any():
            raise ValueError(f"action contains NaN: rows {np.flatnonzero(np.isnan(a).any(axis=1)).tolist()}")
        infos: dict = {}
        for b in np.flatnonzero(self._autoreset):
            infos = self._add_info(infos, self._reset_row(b, None, None), b)
        rewards, terminated, truncated, step_info = self._step_rows(a, stepped)
        for key, value in step_info.items():
            infos[key], infos["_" + key] = value, stepped
        for b in np.flatnonzero(stepped & (terminated | (self._k >= self.n_steps))):
            infos = self._add_info(infos, {"metrics": self._metrics(b)}, b)
        self._autoreset = terminated | truncated
        return self._obs.copy(), rewards, terminated, truncated, infos

    def close_extras(self, **kwargs) -> None:
        for env in self.envs:
            env.close()

    # -- internals -------------------------------------------------------------------------------------------
    def _reset_row(self, b: int, seed: int | None, options: dict | None) -> dict:
        """Sub-environment b's reset (its draws, its reference, its first observation), copied into row b."""
        env = self.envs[b]
        obs, info = env.reset(seed=seed, options=options)
        stepper = env._stepper
        self._x[b], self._since[b], self._alpha[b] = stepper.state.x, stepper.state.since_s, stepper.state.alpha
        self._t_ns[b] = stepper.state.t_ns
        self._p[b] = stepper.p
        self._pw_max[b] = min(env.pw_max_us, PW_SAFETY_LIMIT_US)
        self._timing[b] = tuple(stepper.p[TIMING_SLOTS])
        period_ns = NS_PER_S / env.leg.frequency_hz
        self._period_ns[b] = round(period_ns) if abs(period_ns - round(period_ns)) < 1e-6 else 0
        self._fixed_grid[b] = self._period_ns[b] > 0 and self._dt_ns % self._period_ns[b] == 0
        self._grid_of_row[b] = self._grid_index(b)
        self._ref[b] = env._ref
        self._k[b] = 0
        self._prev_action[b] = -1.0
        self._n_clipped[b] = 0
        self._return[b] = 0.0
        self._terminated[b] = False
        for key, values in self._traj.items():
            values[b] = 0.0
            values[b, 0] = env._traj[key][0]
        self._obs[b] = obs
        return info

    def _grid_index(self, b: int) -> int:
        """Row b's grid for the interval it starts now (the table's row)."""
        t_ns, period_ns = int(self._t_ns[b]), int(self._period_ns[b])
        return self._grids.index(self.envs[b].leg, self._timing[b], t_ns % period_ns if period_ns else t_ns, t_ns)

    def _update_grids(self, rows: np.ndarray) -> None:
        """Look up the grids of the rows whose grid changes from step to step (an interval that is not a whole
        number of pulse periods), and of all rows after the table was cleared."""
        generation = self._grids.generation
        need = rows if generation != self._grid_generation else rows[~self._fixed_grid[rows]]
        for b in need:
            self._grid_of_row[b] = self._grid_index(b)
        if self._grids.generation != generation:  # cleared meanwhile: every row again, into the new table
            for b in rows:
                self._grid_of_row[b] = self._grid_index(b)
        self._grid_generation = self._grids.generation

    def _integrate(self, pw_q: np.ndarray, pw_h: np.ndarray, stepped: np.ndarray) -> None:
        rows = np.flatnonzero(stepped)
        self._update_grids(rows)
        if self._buf.shape[2] < self._grids.max_pulses:
            self._buf = np.empty((2, self.num_envs, self._grids.max_pulses))
        threads = numba.get_num_threads()
        numba.set_num_threads(self.num_threads or threads)
        try:
            rk4_hold_rows(self._x, self._since, self._alpha, stepped, self._grid_of_row, *self._grids.arrays, pw_q,
                          pw_h, self._p, self._buf[0], self._buf[1])
        finally:
            numba.set_num_threads(threads)
        self._t_ns[rows] += self._dt_ns

    def _step_rows(self, a: np.ndarray, stepped: np.ndarray):
        """The stepped rows' KneeFESEnv.step, for all at once; the others keep their reset values."""
        clipped = ((a < -1.0) | (a > 1.0)).any(axis=1) & stepped
        a = np.clip(a, -1.0, 1.0)
        self._n_clipped += clipped
        half_pw = 0.5 * self._pw_max
        pw_q = np.clip((a[:, 0] + 1.0) * half_pw, 0.0, self._pw_max)
        pw_h = np.clip((a[:, 1] + 1.0) * half_pw, 0.0, self._pw_max) if self.n_act == 2 else np.zeros(self.num_envs)
        self._integrate(pw_q, pw_h, stepped)
        self._prev_action[stepped] = a[stepped]
        self._k += stepped
        rewards, terminated, truncated, info = self._rewards(stepped)
        info.update(pw_q_us=pw_q, pw_h_us=pw_h, clipped=clipped, n_clipped=self._n_clipped.copy())
        self._record(stepped, pw_q, pw_h, rewards)
        self._observe(stepped)
        return rewards, terminated, truncated, info

    def _rewards(self, stepped: np.ndarray):
        """KneeFESEnv.step's reward terms, termination and truncation for every row (0 / False off ``stepped``)."""
        env, x, k, dt = self.envs[0], self._x, self._k, self.control_dt
        theta_deg = np.degrees(x[:, L.THETA])
        ref = self._ref[np.arange(self.num_envs), k]
        err = theta_deg - ref
        alpha_q, alpha_h = self._alpha[:, 0], self._alpha[:, 1]
        tq, th = x[:, L.FC_Q] * self._p[:, L.QUAD + L.ARM], x[:, L.FC_H] * self._p[:, L.HAM + L.ARM]
        total = tq + th
        r_co = np.where(total > 0.0, 1.0 - np.abs(th - tq) / np.where(total > 0.0, total, 1.0), 0.0)
        cost_err = np.zeros(self.num_envs) if self.task == "reach" else dt * env.w_err * err * err
        cost_q, cost_h, cost_co = dt * env.w_q * alpha_q**2, dt * env.w_h * alpha_h**2, dt * env.w_co * r_co
        terminated = stepped & ~((kf.SAFE_RANGE_DEG[0] <= theta_deg) & (theta_deg <= kf.SAFE_RANGE_DEG[1]))
        ends = stepped & (k >= self.n_steps) & ~terminated
        if self.task == "reach":
            v = kf.REACH_VELOCITY_S * np.degrees(x[:, L.OMEGA])
            end_cost = env.w_err * ((theta_deg - refs.REACH_TARGET_DEG) ** 2 + v * v)
            cost_err = np.where(terminated | ends, end_cost, cost_err)
        penalty = np.where(terminated, kf.TERMINATION_PENALTY
                           + (self.n_steps - k) * dt * env.w_err * kf.TERMINATION_ERROR_DEG**2, 0.0)
        reward = np.where(stepped, -(cost_err + cost_q + cost_h + cost_co + penalty), 0.0)
        self._terminated |= terminated
        self._return += reward
        truncated = ends | (stepped & ~terminated & (k >= (self.max_episode_steps or math.inf)))
        info = {"t_s": k * dt, "theta_deg": theta_deg, "ref_deg": ref, "error_deg": err, "alpha_q": alpha_q,
                "alpha_h": alpha_h, "r_co": r_co, "cost_err": cost_err, "cost_q": cost_q, "cost_h": cost_h,
                "cost_co": cost_co, "penalty": penalty}
        return reward, terminated, truncated, info

    def _record(self, stepped: np.ndarray, pw_q: np.ndarray, pw_h: np.ndarray, reward: np.ndarray) -> None:
        rows = np.flatnonzero(stepped)
        k, x, tr = self._k[rows], self._x[rows], self._traj
        values = {"t_s": k * self.control_dt, "theta_deg": np.degrees(x[:, L.THETA]),
                  "dtheta_deg_s": np.degrees(x[:, L.OMEGA]), "ref_deg": self._ref[rows, k],
                  "tq_nm": x[:, L.FC_Q] * self._p[rows, L.QUAD + L.ARM],
                  "th_nm": x[:, L.FC_H] * self._p[rows, L.HAM + L.ARM],
                  "alpha_q": self._alpha[rows, 0], "alpha_h": self._alpha[rows, 1], "pw_q_us": pw_q[rows],
                  "pw_h_us": pw_h[rows], "mu_q": x[:, L.MU_Q], "mu_h": x[:, L.MU_H], "reward": reward[rows]}
        for key, v in values.items():
            tr[key][rows, k] = v

    def _observe(self, stepped: np.ndarray) -> None:
        """KneeFESEnv._observation for the stepped rows (noise from each sub-environment's own generator)."""
        rows = np.flatnonzero(stepped)
        env, x, k, ref = self.envs[0], self._x[rows], self._k[rows], self._ref[rows]
        theta = np.degrees(x[:, L.THETA])
        if env.obs_noise_deg > 0.0:
            theta += env.obs_noise_deg * np.array([float(self.envs[b].np_random.standard_normal()) for b in rows])
        r = np.arange(rows.size)
        ref_now = ref[r, k]
        o = np.empty((rows.size, self._obs.shape[1]))
        o[:, kf.OBS_THETA] = theta / kf.ANGLE_SCALE_DEG
        o[:, kf.OBS_DTHETA] = np.degrees(x[:, L.OMEGA]) / kf.VELOCITY_SCALE_DEG_S
        o[:, kf.OBS_REFERENCE] = ref_now / kf.ANGLE_SCALE_DEG
        ahead = ref[r[:, None], k[:, None] + env._preview_steps]
        o[:, kf.OBS_PREVIEW] = (ahead - ref_now[:, None]) / kf.ERROR_SCALE_DEG
        o[:, kf.OBS_ERROR] = (ref_now - theta) / kf.ERROR_SCALE_DEG
        j = kf.OBS_PREVIOUS_ACTION + self.n_act
        o[:, kf.OBS_PREVIOUS_ACTION:j] = self._prev_action[rows]
        o[:, j] = k / self.n_steps
        if env.observe == "full":
            p, alpha = self._p[rows], self._alpha[rows]
            o[:, j + 1:j + 1 + kf.N_HIDDEN] = np.stack(
                (alpha[:, 0], alpha[:, 1], x[:, L.FC_Q] / p[:, L.QUAD + L.FCM], x[:, L.FC_H] / p[:, L.HAM + L.FCM],
                 x[:, L.KC_Q] / p[:, L.QUAD + L.KCM], x[:, L.KC_H] / p[:, L.HAM + L.KCM], x[:, L.EPSC_Q],
                 x[:, L.EPSC_H], x[:, L.MU_Q], x[:, L.MU_H]), axis=1)
        self._obs[rows] = np.clip(o, -kf.OBS_BOUND, kf.OBS_BOUND)

    def _metrics(self, b: int) -> dict:
        n = self._k[b] + 1
        tr = {key: v[b, :n].copy() for key, v in self._traj.items()}
        return kf.episode_metrics(tr, self.task, int(self._n_clipped[b]), float(self._return[b]),
                                  bool(self._terminated[b]))


def _reset_mask(mask, n: int) -> np.ndarray:
    if not isinstance(mask, np.ndarray) or mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
        raise ValueError(f"{ENV_ID}: options['reset_mask'] must be a bool numpy array of shape ({n},) with a True")
    return mask
