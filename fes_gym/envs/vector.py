"""KneeFES-v0 as a native Gymnasium vector environment: N episodes advanced by one compiled batch call per step.

    envs = gymnasium.make_vec("fes_gym:KneeFES-v0", num_envs=64, vectorization_mode="vector_entry_point",
                              task="repetitive", fatigue=True, randomize=True)

Each sub-environment is a ``KneeFESEnv`` with the same keywords, which draws its episode at reset (leg, Fcm,
reference, noise: its own seeded ``np_random``, seed + i for sub-environment i as ``SyncVectorEnv`` does); the
steps of all of them then run in one compiled call of their muscle model's kernel (its ``hold_rows``: Huxley's
``fes_gym.kernels.rk4_hold_rows``; with ``muscle_model="ding"``, Ding's RK4 as the single env runs it), and the
reward, termination and observation of all rows in one more compiled call (``fes_gym.envs.step_rows``,
``KneeFESEnv.step``'s arithmetic in that model's row layout). So sub-environment i
follows the trajectory of ``gymnasium.make(..., **kwargs)`` reset with seed + i under the
same actions. Autoreset is Gymnasium 1.x's next-step mode (``metadata["autoreset_mode"]``): the step after
an episode ends resets that sub-environment, ignores its action and returns reward 0; ``reset`` takes
``options={"reset_mask": mask}`` to reset some sub-environments only.

Everything but a reset's draws is array-at-a-time: the resets of a step set their rows together (a leg's
parameters and initial state are computed once), each step records one row of one history array per
sub-environment, and the episodes that end in a step get their metrics from one call per episode length. A
row's observation noise is drawn at its reset for the whole episode (the values one draw per observation
gives), and its generator put back where the single env's stands if the episode ends early.
"""

from __future__ import annotations

from collections.abc import Iterable
from numbers import Integral

import numba
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from fes_gym import ENV_ID
from fes_gym.envs import knee_fes as kf
from fes_gym.envs import step_rows as vr
from fes_gym.envs.step_rows import N_HIST, finish_steps, start_rows
from fes_gym.grid import MAX_SUBSTEP_S, NS_PER_S, make_grid
from fes_gym.model import PW_SAFETY_LIMIT_US, LegParams
from fes_gym.model import layout as L
from fes_gym.model.muscles import muscle_model_of
from fes_gym.simulator import Stepper, grid_step_s

GRID_TABLE_SIZE = 4096  # control-interval grids kept (one per leg timing and phase in the pulse period)
# what a leg's control-interval grid depends on besides its phase and its longest step
TIMING_SLOTS = [L.FREQ, L.QUAD + L.TAU_C, L.QUAD + L.TAU_R, L.HAM + L.TAU_C, L.HAM + L.TAU_R]
LEGS_KEPT_PER_ENV = 4  # legs whose row constants are kept, per sub-environment (randomize: a new leg per episode)
NO_STEP_LIMIT = 2**62  # max_episode_steps None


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
        """The row of the grid of an interval starting at ``t_ns`` (phase ``phase_ns`` in the pulse period);
        ``timing``: the leg's longest grid step (s), then its values of TIMING_SLOTS."""
        key = (timing, phase_ns)
        g = self._index.get(key)
        if g is None:
            if len(self._grids) >= GRID_TABLE_SIZE:  # no exact period: intervals rarely repeat
                self._index.clear()
                self._grids.clear()
                self.generation += 1
            g = self._index[key] = len(self._grids)
            self._grids.append(make_grid(leg, (0.0, self.dt_ns / NS_PER_S), t0_ns=t_ns, max_substep_s=timing[0]))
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
    numba's setting). Either muscle model (``muscle_model``, Huxley's or Ding's): each row is the single env's."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, num_threads: int | None = 1,
                 **env_kwargs):
        for name, value in (("num_envs", num_envs), ("num_threads", 1 if num_threads is None else num_threads)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{ENV_ID}: {name} must be an integer >= 1, got {value!r}")
        self.num_threads = None if num_threads is None else min(num_threads, numba.config.NUMBA_NUM_THREADS)
        if env_kwargs.get("render_mode") is not None:
            raise ValueError(f"{ENV_ID}: the vector environment does not render; render_mode must be None")
        first = kf.KneeFESEnv(**env_kwargs)
        self._muscle_model = muscle_model_of(first.leg)
        self._hold_rows = self._muscle_model.hold_rows
        if self._hold_rows is None:
            raise ValueError(f"{ENV_ID}: the native vector environment has no compiled step for the "
                             f"{self._muscle_model.name} muscle model (its hold_rows); use "
                             "gymnasium.make_vec(..., vectorization_mode='sync'), a SyncVectorEnv of single envs")
        self._ding = vr.row_layout(self._muscle_model).ding  # the state layout step_rows' row functions read
        self.envs = [first] + [kf.KneeFESEnv(**env_kwargs) for _ in range(num_envs - 1)]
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
        self._leg_rows: dict[int, tuple] = {}  # id(leg): (leg, its row constants)
        self._weights = np.array([first.w_err, first.w_q, first.w_h, first.w_co])
        self._alloc(num_envs, len(first._t_grid_s), first.observation_space.shape[0])
        self._autoreset = np.zeros(num_envs, bool)

    def _alloc(self, n: int, n_ref: int, n_obs: int) -> None:
        p, _, x0 = self._leg_constants(self.envs[0])[:3]  # the sizes of the muscle model's vectors
        self._x = np.zeros((n, x0.size))
        self._since = np.full((n, 2), -1.0)
        self._alpha = np.zeros((n, 2))
        self._t_ns = np.zeros(n, np.int64)
        self._period_ns = np.zeros(n, np.int64)
        self._timing: list[tuple] = [()] * n  # each row's leg timing (its grid's key with the phase)
        self._fixed_grid = np.zeros(n, bool)  # the same grid at every step (a whole number of pulse periods)
        self._grid_of_row = np.zeros(n, np.int64)
        self._grid_generation = -1
        self._buf = np.empty((2, n, 1))
        self._scratch = self._muscle_model.hold_rows_scratch(n)  # hold_rows' arguments after the pulse buffers
        self._p = np.zeros((n, p.size))
        self._pw_max = np.zeros(n)
        self._ref = np.zeros((n, n_ref))
        self._k = np.zeros(n, np.int64)
        self._prev_action = np.full((n, self.n_act), -1.0)
        self._n_clipped = np.zeros(n, np.int64)
        self._return = np.zeros(n)
        self._terminated = np.zeros(n, bool)
        self._obs = np.zeros((n, n_obs), np.float32)
        # per row, control instant and column (state, alpha, PW, reward): a step writes one stretch of memory per row
        self._hist = np.zeros((n, self.n_steps + 1, N_HIST))
        noisy = self.envs[0].obs_noise_deg > 0.0
        self._noise_deg_table = np.zeros((n, self.n_steps + 1)) if noisy else None  # per row and instant
        self._noise_start: list[dict | None] = [None] * n  # each row's generator state before its episode's noise

    # -- Gymnasium API ----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        mask = np.ones(self.num_envs, bool) if mask is None else _reset_mask(mask, self.num_envs)
        if seed is None or isinstance(seed, Integral):  # numpy's integers too
            seeds = [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        elif isinstance(seed, Iterable) and not isinstance(seed, str):
            seeds = list(seed)
        else:
            raise ValueError(f"{ENV_ID}: seed must be an integer or a list of {self.num_envs}, got {seed!r}")
        if len(seeds) != self.num_envs:
            raise ValueError(f"{ENV_ID}: need {self.num_envs} seeds, got {len(seeds)}")
        infos = self._reset_rows(np.flatnonzero(mask), seeds)
        self._autoreset[mask] = False
        return self._obs.copy(), infos

    def step(self, actions):
        a = kf.action_array(actions, (self.num_envs, self.n_act),
                            f"{ENV_ID}: actions must have shape ({self.num_envs}, {self.n_act}) (num_envs, actions)")
        stepped = ~self._autoreset
        if np.isnan(a[stepped]).any():
            raise ValueError(f"action contains NaN: rows {np.flatnonzero(np.isnan(a).any(axis=1)).tolist()}")
        resets = np.flatnonzero(self._autoreset)
        infos = self._reset_rows(resets, [None] * self.num_envs) if resets.size else {}
        rewards, terminated, truncated, step_info = self._step_rows(a, stepped)
        for key, value in step_info.items():
            infos[key], infos["_" + key] = value, stepped
        ended = np.flatnonzero(stepped & (terminated | (self._k >= self.n_steps)))
        if ended.size:
            infos["metrics"], infos["_metrics"] = self._metrics(ended), _mask(ended, self.num_envs)
        self._autoreset = terminated | truncated
        return self._obs.copy(), rewards, terminated, truncated, infos

    def close_extras(self, **kwargs) -> None:
        for env in self.envs:
            env.close()

    def trajectory(self, b: int) -> dict[str, np.ndarray]:
        """Sub-environment b's episode so far on the control grid: ``KneeFESEnv.trajectory``'s arrays."""
        tr = self._trajectories(np.array([b]), int(self._k[b]) + 1)
        return {key: v if v.ndim == 1 else v[0] for key, v in tr.items()}

    # -- internals -------------------------------------------------------------------------------------------
    def _reset_rows(self, rows: np.ndarray, seeds: list) -> dict:
        """The resets of sub-environments ``rows`` (each its own draws, ``KneeFESEnv.draw_episode``), set together;
        returns their infos (``KneeFESEnv.reset``'s, as vector infos)."""
        for b in rows:
            env = self.envs[b]
            if seeds[b] is None:
                self._rewind_noise(b)
            env.draw_episode(seeds[b])
            self._draw_noise(b)
            self._use_leg(b, env.leg)
            self._ref[b] = env.reference_grid_deg
            self._grid_of_row[b] = self._grid_index(b)
        self._since[rows] = -1.0
        self._alpha[rows] = 0.0
        self._t_ns[rows] = 0
        self._k[rows] = 0
        self._prev_action[rows] = -1.0  # PW = 0: nothing stimulated before the start
        self._n_clipped[rows] = 0
        self._return[rows] = 0.0
        self._terminated[rows] = False
        self._start(rows)
        legs = [self.envs[b].leg for b in rows]
        return _vector_info({"t_s": np.zeros(rows.size), "theta_deg": np.degrees(self._x[rows, L.THETA]),
                             "ref_deg": self._ref[rows, 0], "pw_max_us": np.array([leg.pw_max_us for leg in legs]),
                             "subject": np.array([leg.name for leg in legs], object),
                             "fcm_n": np.array([leg.quadriceps.fcm_n for leg in legs])}, rows, self.num_envs)

    def _use_leg(self, b: int, leg: LegParams) -> None:
        """Row b's constants for ``leg``: parameters, PW_max, initial state, grid timing (computed once per leg)."""
        cached = self._leg_rows.get(id(leg))  # by identity: comparing legs field by field costs more than a miss
        if cached is None or cached[0] is not leg:
            if len(self._leg_rows) >= LEGS_KEPT_PER_ENV * self.num_envs:
                self._leg_rows.clear()
            cached = self._leg_rows[id(leg)] = (leg, self._leg_constants(self.envs[b]))
        self._p[b], self._pw_max[b], self._x[b], self._timing[b], self._period_ns[b], self._fixed_grid[b] = cached[1]

    def _leg_constants(self, env: kf.KneeFESEnv) -> tuple:
        """The row constants of ``env``'s leg (``_use_leg``'s): its parameter vector and initial state as the single
        env's ``Stepper`` makes them, PW_max, grid timing (``GridTable.index``), exact pulse period (ns, 0: none)
        and whether every control interval has the same grid."""
        leg = env.leg
        stepper = Stepper(leg, control_dt_s=self.control_dt, fatigue=env.fatigue)
        p = stepper.p
        period_ns = NS_PER_S / leg.frequency_hz
        period_ns = round(period_ns) if abs(period_ns - round(period_ns)) < 1e-6 else 0  # 0: no exact period
        return (p, min(leg.pw_max_us, PW_SAFETY_LIMIT_US), stepper.state.x,
                (grid_step_s(self._muscle_model, leg, MAX_SUBSTEP_S), *p[TIMING_SLOTS]), period_ns,
                period_ns > 0 and self._dt_ns % period_ns == 0)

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

    def _integrate(self, pw_q: np.ndarray, pw_h: np.ndarray, stepped: np.ndarray, rows: np.ndarray) -> None:
        self._update_grids(rows)
        if self._buf.shape[2] < self._grids.max_pulses:
            self._buf = np.empty((2, self.num_envs, self._grids.max_pulses))
        args = (self._x, self._since, self._alpha, stepped, self._grid_of_row, *self._grids.arrays, pw_q, pw_h,
                self._p, self._buf[0], self._buf[1], *self._scratch)
        threads = numba.get_num_threads()
        if self.num_threads is None or self.num_threads == threads:
            self._hold_rows(*args)
        else:
            numba.set_num_threads(self.num_threads)
            try:
                self._hold_rows(*args)
            finally:
                numba.set_num_threads(threads)
        self._t_ns[rows] += self._dt_ns

    def _step_rows(self, a: np.ndarray, stepped: np.ndarray):
        """The stepped rows' KneeFESEnv.step, for all at once; the others keep their reset values."""
        rows = np.flatnonzero(stepped)
        clipped = ((a < -1.0) | (a > 1.0)).any(axis=1) & stepped
        a = _clip(a, -1.0, 1.0)
        self._n_clipped += clipped
        half_pw = 0.5 * self._pw_max
        pw_q = _clip((a[:, 0] + 1.0) * half_pw, 0.0, self._pw_max)
        pw_h = _clip((a[:, 1] + 1.0) * half_pw, 0.0, self._pw_max) if self.n_act == 2 else np.zeros(self.num_envs)
        self._integrate(pw_q, pw_h, stepped, rows)
        self._prev_action[rows] = a[rows]
        self._k += stepped
        n, env = self.num_envs, self.envs[0]
        rewards, terminated, truncated = np.zeros(n), np.zeros(n, bool), np.zeros(n, bool)
        block = np.zeros((len(vr.INFO_KEYS), n))
        finish_steps(rows, self._x, self._alpha, self._p, self._ref, self._k, self._prev_action, pw_q, pw_h,
                     self._noise_deg(rows), env.preview_steps, self.control_dt, self._weights, self.n_steps,
                     self.max_episode_steps or NO_STEP_LIMIT, self.task == "reach", env.observe == "full", self._ding,
                     self._return, self._terminated, self._hist, self._obs, block, rewards, terminated, truncated)
        info = dict(zip(vr.INFO_KEYS, block))
        info.update(pw_q_us=pw_q, pw_h_us=pw_h, clipped=clipped, n_clipped=self._n_clipped.copy())
        return rewards, terminated, truncated, info

    def _draw_noise(self, b: int) -> None:
        """Row b's angle noise (deg) for every observation of its episode, drawn at once from its generator as the
        single env draws it, one per observation; the generator's state before them is kept (``_rewind_noise``)."""
        if self._noise_deg_table is None:
            return
        rng = self.envs[b].np_random
        self._noise_start[b] = rng.bit_generator.state
        self._noise_deg_table[b] = self.envs[b].obs_noise_deg * rng.standard_normal(self.n_steps + 1)

    def _rewind_noise(self, b: int) -> None:
        """Row b's generator where the single env's is after the episode: its drawn noise less the unused."""
        if self._noise_deg_table is None or self._noise_start[b] is None:
            return
        used = int(self._k[b]) + 1  # the reset's observation and one per step
        if used < self.n_steps + 1:
            rng = self.envs[b].np_random
            rng.bit_generator.state = self._noise_start[b]
            rng.standard_normal(used)

    def _noise_deg(self, rows: np.ndarray) -> np.ndarray:
        """Each row's angle noise (deg) for its observation at its instant k."""
        noise = np.zeros(self.num_envs)
        if self._noise_deg_table is not None:
            noise[rows] = self._noise_deg_table[rows, self._k[rows]]
        return noise

    def _trajectories(self, rows: np.ndarray, n: int) -> dict[str, np.ndarray]:
        """The first n control instants of rows' episodes (``KneeFESEnv.trajectory``'s keys): (rows, n), t_s (n,)."""
        def column(c: int) -> np.ndarray:
            return self._hist[rows, :n, c]

        return {"t_s": np.arange(n) * self.control_dt, "theta_deg": np.degrees(column(vr.H_THETA)),
                "dtheta_deg_s": np.degrees(column(vr.H_OMEGA)), "ref_deg": self._ref[rows, :n],
                "tq_nm": column(vr.H_TQ), "th_nm": column(vr.H_TH), "alpha_q": column(vr.H_ALPHA_Q),
                "alpha_h": column(vr.H_ALPHA_H), "pw_q_us": column(vr.H_PW_Q), "pw_h_us": column(vr.H_PW_H),
                "mu_q": column(vr.H_MU_Q), "mu_h": column(vr.H_MU_H), "reward": column(vr.H_REWARD)}

    def _start(self, rows: np.ndarray) -> None:
        """KneeFESEnv.reset's observation of rows (noise from each sub-environment's own generator) and their
        history at instant 0."""
        env = self.envs[0]
        start_rows(rows, self._obs, self._x, self._alpha, self._p, self._ref, self._k, self._prev_action,
                   self._noise_deg(rows), env.preview_steps, self.n_steps, env.observe == "full", self._ding,
                   self._hist)

    def _metrics(self, rows: np.ndarray) -> dict:
        """``info["metrics"]`` of the episodes of rows, which end now: one ``episode_metrics`` call per length."""
        n_samples = self._k[rows] + 1
        out: dict = {}
        for n in np.unique(n_samples):
            group = rows[n_samples == n]
            metrics = kf.episode_metrics(self._trajectories(group, int(n)), self.task, self._n_clipped[group],
                                         self._return[group], self._terminated[group])
            for key, value in metrics.items():
                if key not in out:
                    out[key] = np.zeros(self.num_envs, np.asarray(value).dtype)
                out[key][group] = value
        return _vector_info(out, rows, self.num_envs, scattered=True)


def _clip(values: np.ndarray, low, high) -> np.ndarray:
    """np.clip's values (NaN kept), without its dispatch, which costs more than the step's arithmetic."""
    return np.minimum(np.maximum(values, low), high)


def _mask(rows: np.ndarray, n: int) -> np.ndarray:
    mask = np.zeros(n, bool)
    mask[rows] = True
    return mask


def _vector_info(values: dict[str, np.ndarray], rows: np.ndarray, n: int, scattered: bool = False) -> dict:
    """The vector info of sub-environments ``rows`` (``VectorEnv._add_info``'s layout): each key's array over the
    n sub-environments (object arrays for strings) and its ``_key`` mask. ``values``: one entry per row, or
    (``scattered``) arrays over all n already."""
    out = {}
    for key, value in values.items():
        if not scattered:
            full = np.full(n, None, object) if value.dtype == object else np.zeros(n, value.dtype)
            full[rows] = value
            value = full
        out[key], out["_" + key] = value, _mask(rows, n)
    return out


def _reset_mask(mask, n: int) -> np.ndarray:
    if not isinstance(mask, np.ndarray) or mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
        raise ValueError(f"{ENV_ID}: options['reset_mask'] must be a bool numpy array of shape ({n},) with a True")
    return mask
