"""KneeFES-v0: FES of a paralysed knee (Benoussaad et al. 2015) as a Gymnasium environment."""

from __future__ import annotations

import math
import reprlib
from dataclasses import fields
from numbers import Real
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fes_gym import ENV_ID, criteria
from fes_gym.envs import references as refs
from fes_gym.envs import step_rows
from fes_gym.envs.layout import (  # noqa: F401  (re-exported: the agents read the slots from here)
    ANGLE_SCALE_DEG,
    ERROR_SCALE_DEG,
    N_HIDDEN,
    N_HIDDEN_DING,
    OBS_BOUND,
    OBS_DTHETA,
    OBS_ERROR,
    OBS_PREVIEW,
    OBS_PREVIOUS_ACTION,
    OBS_REFERENCE,
    OBS_THETA,
    PREVIEW_S,
    REACH_VELOCITY_S,
    SAFE_RANGE_DEG,
    TERMINATION_ERROR_DEG,
    TERMINATION_PENALTY,
    VELOCITY_SCALE_DEG_S,
)
from fes_gym.envs.render import LegRenderer
from fes_gym.errors import InputError
from fes_gym.model import FCM_RANGE_N, PW_SAFETY_LIMIT_US, FatigueParams, LegParams
from fes_gym.model.layout import OMEGA, THETA
from fes_gym.model.limits import FATIGUE_RANGES, FCM_NOTE, OBS_NOISE_RANGE_DEG, WEIGHT_RANGE, check_range
from fes_gym.model.muscles import (
    HUXLEY,
    MUSCLE_MODELS,
    MuscleModel,
    muscle_model_named,
    muscle_model_of,
    with_muscle_model,
)
from fes_gym.simulator import Stepper, model_fatigue_on
from fes_gym.subjects import SUBJECTS, load_subject

MUSCLES = ("both", "quadriceps")
OBSERVE = ("partial", "full")
FCM_CHOICES = ("first", "updated")
TRAJECTORY_KEYS = ("t_s", "theta_deg", "dtheta_deg_s", "ref_deg", "tq_nm", "th_nm", "alpha_q", "alpha_h",
                   "pw_q_us", "pw_h_us", "mu_q", "mu_h", "reward")  # trajectory()'s arrays, one per control instant
RANDOMIZE_FCM_MARGIN = 0.2  # Fcm drawn in [(1 - m) min(first, updated), (1 + m) max(first, updated)]
# the task whose reference is given as an array (``reference_deg``, e.g. a recorded trial's); references.TASKS'
# the env makes itself (train.py's --task)
RECORDED = "recorded"


ENV_KWARGS = ("subject", "fcm", "task", "fatigue", "randomize", "muscles", "w_err", "w_q", "w_h", "w_co",
              "obs_noise_deg", "control_dt", "observe", "render_mode", "reference_deg", "muscle_model")


class KneeFESEnv(gym.Env):
    """
    ## Description
    A seated paralysed leg: the shank swings about the knee under gravity, driven by functional electrical
    stimulation (FES) of the quadriceps (extensor) and the hamstrings (flexor). The muscles follow the
    multi-scale Hill-Huxley model of Benoussaad et al. 2015 (Eqs. 1-9, SPEC 2): recruitment by pulse width
    (PW), calcium dynamics, contractile element with hidden stiffness/force/strain states, optional
    fatigue. With ``muscle_model="ding"`` the muscles follow Ding's model instead (Ding et al. 2003's force
    and fatigue with Ding et al. 2007's PW dependence, ``fes_gym.model.muscles.ding``) on the same knee,
    geometry and pulse schedule. The agent chooses the PW of each muscle once per control interval so that the
    knee angle tracks a reference while using as little muscle activation as possible.
    Knee angle ``theta``: 0 deg is full extension, flexion positive, rest (shank vertical) 90 deg.

    ## Action Space
    ``Box(-1, 1, (2,), float32)`` (``(1,)`` with ``muscles="quadriceps"``); action ``a`` commands
    ``PW = (a + 1) / 2 * PW_max`` (us), held for ``control_dt`` (one pulse at 20 Hz by default).

    | Num | Action                        | Min | Max | PW (us)        |
    |-----|-------------------------------|-----|-----|----------------|
    | 0   | quadriceps pulse width        | -1  | 1   | 0 ... PW_max   |
    | 1   | hamstrings pulse width (both) | -1  | 1   | 0 ... PW_max   |

    Out-of-range actions are clipped (``info["clipped"]``, ``info["n_clipped"]`` count them); a NaN
    action raises ``ValueError``. PW_max is the leg's ``pw_max_us`` (<= 420 us, the patient-safety
    limit); nothing can make the environment deliver more.

    ## Observation Space
    ``Box(-10, 10, (n,), float32)``, what a real setup measures (values clipped to the bounds):

    | Num    | Observation                                           | Unit / scale        |
    |--------|-------------------------------------------------------|---------------------|
    | 0      | measured knee angle theta (+ ``obs_noise_deg`` noise) | deg / 90            |
    | 1      | knee angular velocity theta'                          | (deg/s) / 180       |
    | 2      | reference angle now                                   | deg / 90            |
    | 3-6    | reference change ahead, at +0.1, +0.25, +0.5, +1.0 s  | deg / 30            |
    | 7      | tracking error reference - measured angle             | deg / 30            |
    | 8(-9)  | previous action (one per muscle)                      | [-1, 1]             |
    | next   | time elapsed / episode duration                       | [0, 1]              |

    With ``observe="full"`` the hidden muscle states follow: recruitment alpha_q, alpha_h; force
    Fc / Fcm and stiffness Kc / Kcm of each muscle; contractile strain eps_c of each muscle; fitness
    mu_q, mu_h (1 without fatigue). With ``muscle_model="ding"`` they are Ding's (14 slots): the PW factor
    alpha_q, alpha_h, then each of these for the quadriceps and the hamstrings in turn: E (Eq. 1's pulse sum),
    CN (normalised Ca2+-troponin), F / Fcm (the isometric force over the leg's Fcm), A / A_rest,
    tau1 / tau1_rest and Km / Km_rest (the fatigue states; 1 without fatigue).
    For the ``reach`` task the "reference" is the constant target 30 deg.

    ## Rewards
    Minus the paper's cost (Eq. 11; Eq. 18 with ``muscles="quadriceps"``) accumulated over the step,
    rectangle rule, with the tracking error in degrees (SPEC 4), minus a co-contraction term:

        r = -dt * (w_err * e^2 + w_q * alpha_q^2 + w_h * alpha_h^2 + w_co * R_co)

    with ``dt = control_dt`` (s), ``e = theta - theta_ref`` (deg) at the end of the step, alpha the
    recruitment in force (0-1) and R_co the co-contraction rate of Eq. 17 (0-1). With ``muscle_model="ding"``
    alpha is the PW factor 1 - exp(-(PW - PD0) / PDt) of the muscle's last pulse, as ``simulate`` reports it
    (0 from an undelivered one, as Eq. 3's alpha), and the torques are the muscles' pulls on the joint
    (Ding's force through its force-length and force-velocity curves) times their moment arms. Units: deg^2 s; the
    weights of the activation terms carry deg^2. So an episode's return is minus the paper's F_cost, and a
    step costs about 1 for a 4.5 deg error at dt = 0.05 s (a well-tracking policy scores ~0.01-0.3 per step).
    The default weights are the paper's *weighting1* (``w_err = w_q = w_h = 1``), ``w_co = 0``.
    ``reach`` (strategy 3, Eqs. 13-14) has no reference: its step reward is only the activation terms,
    and the last step adds ``-w_err * ((theta_f - 30)^2 + (0.2 s * theta_f')^2) * 1 s``.
    ``info`` holds each term (``cost_err``, ``cost_q``, ``cost_h``, ``cost_co``).

    ## Starting State
    The leg at rest: theta = 90 deg (the leg's theta0), theta' = 0, no muscle force, fitness 1 (SPEC 2; Ding:
    no calcium, no force, A, tau1 and Km at rest).
    With ``randomize`` the leg and its quadriceps Fcm are drawn at each reset; with ``task="random"``
    the reference is drawn at each reset. Both draws use the environment's seeded ``np_random``.

    ## Episode End
    - Termination: the knee leaves the safe range [0, 120] deg; the step's reward then also carries a
      penalty of ``100 + (steps left) * dt * w_err * 30^2`` (leaving never pays).
    - Truncation: the task's duration is over (``track``/``reach`` 5 s, ``repetitive`` 24 s, ``random``
      10 s, ``recorded`` len(reference_deg) - 1 control intervals), at any control rate (the registration sets
      no step limit of its own).
    At the episode's end ``info["metrics"]`` holds NRMSD (%, Eq. 19), E_mus (Eq. 16), E_art (W, Eq. 15),
    mean R_co (Eq. 17), the largest PW delivered per muscle (us), the number of clipped actions and the
    return, all over the control-grid samples from t = 0.

    ## Arguments
    ```python
    gymnasium.make("fes_gym:KneeFES-v0", subject="S6L", fcm="first", task="track", fatigue=False,
                   randomize=False, muscles="both", w_err=1.0, w_q=1.0, w_h=1.0, w_co=0.0,
                   obs_noise_deg=0.0, control_dt=0.05, observe="partial", render_mode=None, reference_deg=None,
                   muscle_model="huxley")
    ```
    - ``subject``: a leg name (S6L, S7L, S9R, S9L, S10R), the path of a leg TOML file, or ``LegParams``.
    - ``fcm``: quadriceps Fcm ``"first"`` (identified) or ``"updated"`` (validation day), or N in [10, 5000].
    - ``task``: ``track`` (quintic 90 -> 30 deg in 5 s), ``repetitive`` (SPEC 4 reduced-system reference,
      3 x 8 s, amplitude 40 deg, 25 deg for S9R), ``reach`` (strategy 3's end state, no reference),
      ``random`` (smooth random references inside the leg's reachable range), ``recorded`` (the reference
      ``reference_deg``, e.g. what a recorded trial's controller tracked).
    - ``fatigue``: False, True (SPEC defaults), a ``FatigueParams`` or a dict of its fields (``mu_min`` in
      [0, 1], ``t_fat_s`` and ``t_rec_s`` in [1, 1e5] s). With ``muscle_model="ding"`` the muscles tire by Ding's
      own fatigue (A, tau1, Km): False or True only (a ``FatigueParams`` other than the defaults, or a dict
      that makes one, raises ``ValueError``).
    - ``randomize``: False, True (each reset draws a leg among the five and this one, and an Fcm in
      [0.8 min(first, updated), 1.2 max(first, updated)]), or a dict with ``subjects`` (list),
      ``fcm_margin`` (float) and ``fcm_around`` (``"both"``, the default range, or ``"first"``: Fcm in
      [(1 - m) first, (1 + m) first], the identified leg give or take m, leaving out the validation-day legs
      that cannot reach the references).
    - ``muscles``: ``both`` or ``quadriceps`` (the reduced system; the hamstrings get no stimulation).
    - ``w_err, w_q, w_h, w_co``: cost weights in [0, 1e6]. ``obs_noise_deg``: s.d. of Gaussian noise on the
      measured angle, in [0, 90] deg. ``control_dt``: control interval (s), at least one pulse period and at
      most the episode. A value outside these ranges (NaN included) raises ``ValueError`` naming it and its range
      (``fes_gym.model.limits``, the ranges the commands check).
    - ``observe``: ``partial`` (measurable quantities) or ``full`` (adds the hidden muscle states).
    - ``render_mode``: ``None`` or ``"rgb_array"`` (the leg, its reference and the two PW bars).
    - ``reference_deg``: the ``recorded`` task's reference (and only its): a 1-D array of knee angles in [0, 120]
      deg, one per control instant t = k ``control_dt`` from the episode's start (k = 0 ... n, n >= 1), so the
      episode lasts n control intervals; beyond its end the preview holds its last value. An empty, non-1-D or
      non-finite array, or one outside that range, raises ``ValueError`` (the first bad sample named).
    - ``muscle_model``: ``"huxley"`` (the paper's muscle, SPEC 2) or ``"ding"`` (``fes_gym.model.muscles``): the
      leg's muscles follow that model. A leg without Ding's parameters (a named subject, a Huxley leg file or
      ``LegParams``) gets plausible ones (``with_muscle_model``: the papers' muscle scaled to the leg's Fcm, PW_min
      Ding's threshold); a leg with its own (a leg file with ``muscle_model = "ding"``, a ``LegParams``) keeps
      them, ``fcm`` scaling its quadriceps' force (A_scale) by the new Fcm over the leg's. ``fcm`` and
      ``randomize`` draw Fcm as for Huxley, Ding's force following it; ``info["fcm_n"]`` is that Fcm. A leg
      whose muscles follow another model than ``muscle_model`` raises ``ValueError``. The native vector env
      (``make_vec(..., vectorization_mode="vector_entry_point")``) steps either model, each row this env's.

    ## Version History
    * v0: Initial version (fes_gym 0.1.0); the ``muscle_model`` keyword (default ``"huxley"``: the initial env).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        subject: str | Path | LegParams = "S6L",
        fcm: str | float = "first",
        task: str = "track",
        fatigue: bool | FatigueParams | dict | None = False,
        randomize: bool | dict = False,
        muscles: str = "both",
        w_err: float = 1.0,
        w_q: float = 1.0,
        w_h: float = 1.0,
        w_co: float = 0.0,
        obs_noise_deg: float = 0.0,
        control_dt: float = 0.05,
        observe: str = "partial",
        render_mode: str | None = None,
        reference_deg=None,
        muscle_model: str = "huxley",
        **unknown,
    ):
        if unknown:
            allowed = ", ".join(ENV_KWARGS)
            raise TypeError(f"{ENV_ID}: unknown keyword argument(s) {', '.join(map(repr, unknown))}; "
                            f"allowed: {allowed}")
        _choice("task", task, (*refs.TASKS, RECORDED))
        recorded = _recorded_reference(task, reference_deg)
        _choice("muscles", muscles, MUSCLES)
        _choice("observe", observe, OBSERVE)
        _choice("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        _choice("muscle_model", muscle_model, tuple(MUSCLE_MODELS))
        if isinstance(fcm, str):
            _choice("fcm", fcm, FCM_CHOICES)
        _check_numbers(fcm, {"w_err": w_err, "w_q": w_q, "w_h": w_h, "w_co": w_co}, obs_noise_deg)
        self.muscle_model = muscle_model
        self._muscle_model = muscle_model_named(muscle_model)
        self.leg, subject_leg = _safe_leg(subject, fcm, self._muscle_model)
        self.fcm = fcm
        self.task = task
        self.fatigue = _fatigue_params(fatigue, self._muscle_model)
        self.muscles = muscles
        self.observe = observe
        self.render_mode = render_mode
        self.w_err, self.w_q, self.w_h, self.w_co = float(w_err), float(w_q), float(w_h), float(w_co)
        self.obs_noise_deg = float(obs_noise_deg)
        duration_s = refs.task_duration_s(task) if recorded is None else math.inf  # recorded: len - 1 intervals
        self.control_dt = _control_dt(control_dt, self.leg, duration_s)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.control_dt)}
        self._randomize = _randomize_options(randomize, subject_leg)

        n_obs = self._set_spaces()
        self._set_grid(duration_s, recorded)
        self._lowest_cache: dict[tuple, float] = {}
        self._reference_cache: dict[tuple, np.ndarray] = {}  # (rest deg, amplitude deg): a task's fixed reference
        self._renderer: LegRenderer | None = None
        self._use_leg(self.leg)
        self._alloc_trajectory()
        self._alloc_row(n_obs)
        self._k = 0

    # -- setup -------------------------------------------------------------------------------------
    def _set_spaces(self) -> int:
        """The action and observation spaces, and the compiled row functions of the muscles' state layout
        (``step_rows``); returns the observation's size."""
        self.n_act = 2 if self.muscles == "both" else 1
        self.action_space = spaces.Box(-1.0, 1.0, (self.n_act,), np.float32)
        rows = step_rows.row_layout(self._muscle_model)
        n_obs = OBS_PREVIOUS_ACTION + self.n_act + 1 + (rows.n_hidden if self.observe == "full" else 0)
        self._reward_row, self._observe_row = rows.reward_row, rows.observe_row
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n_obs,), np.float32)
        return n_obs

    def _set_grid(self, duration_s: float, recorded: np.ndarray | None) -> None:
        """The control grid: the episode's steps, the preview's, the grid's times (with the preview's steps beyond
        the end) and, for the recorded task, its reference on the grid, the last value held for the preview."""
        self.n_steps = round(duration_s / self.control_dt) if recorded is None else recorded.size - 1
        self._preview_steps = np.array([max(1, round(s / self.control_dt)) for s in PREVIEW_S])
        self._t_grid_s = np.arange(self.n_steps + 1 + self._preview_steps[-1]) * self.control_dt
        self._recorded_ref = None
        if recorded is not None:
            self._recorded_ref = np.concatenate([recorded, np.full(self._preview_steps[-1], recorded[-1])])
            self._recorded_ref.flags.writeable = False  # shared by the episodes

    def _use_leg(self, leg: LegParams) -> None:
        self.leg = leg
        self.pw_max_us = leg.pw_max_us
        self._stepper: Stepper | None = None  # built at reset: the vector env draws legs it never steps here

    def _lowest_deg(self) -> float:
        key = (self.leg.name, self.leg.quadriceps.fcm_n, self.leg.source)
        if key not in self._lowest_cache:
            self._lowest_cache[key] = refs.most_extended_deg(self.leg, self.control_dt)
        return self._lowest_cache[key]

    def _alloc_row(self, n_obs: int) -> None:
        """This env as row 0 of step_rows' compiled functions: its observation, step, info and weights."""
        self._obs = np.zeros((1, n_obs), np.float32)
        self._k_row = np.zeros(1, np.int64)
        self._info_col = np.zeros((len(step_rows.INFO_KEYS), 1))
        self._weights = np.array([self.w_err, self.w_q, self.w_h, self.w_co])

    def _alloc_trajectory(self) -> None:
        n = self.n_steps + 1
        self._traj = {k: np.zeros(n) for k in TRAJECTORY_KEYS}

    # -- Gymnasium API -------------------------------------------------------------------------------
    def draw_episode(self, seed: int | None = None) -> None:
        """A reset's draws from ``np_random`` (seeded with ``seed`` if given), in order: the leg and its Fcm
        (``randomize``), then the reference (``self.leg``, ``self._ref``); the vector env resets its rows with it."""
        super().reset(seed=seed)
        if self._randomize is not None:
            legs, margin, around = self._randomize
            base = legs[int(self.np_random.integers(len(legs)))]
            ends = (base.fcm_first_n,) if around == "first" else (base.fcm_first_n, base.fcm_updated_n)
            lo, hi = (1.0 - margin) * min(ends), (1.0 + margin) * max(ends)
            self._use_leg(_leg_with_fcm(base, float(self.np_random.uniform(lo, hi)), self._muscle_model))
        if self._recorded_ref is not None:
            self._ref = self._recorded_ref
            return
        rest_deg = math.degrees(self.leg.theta0_rad)
        amplitude_deg = criteria.repetitive_amplitude_deg(self.leg.name)
        if self.task == "random":
            lowest = self._lowest_deg() + refs.RANDOM_MARGIN_DEG
            self._ref = refs.reference_deg(self.task, self._t_grid_s, self.leg, rest_deg, amplitude_deg, lowest,
                                           self.np_random)
            return
        key = (rest_deg, amplitude_deg)  # all a fixed task's reference depends on: computed once per leg
        if key not in self._reference_cache:
            ref = refs.reference_deg(self.task, self._t_grid_s, self.leg, rest_deg, amplitude_deg, 0.0, self.np_random)
            ref.flags.writeable = False  # shared by the episodes
            self._reference_cache[key] = ref
        self._ref = self._reference_cache[key]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self.draw_episode(seed)
        rest_deg = math.degrees(self.leg.theta0_rad)
        if self._stepper is None:
            self._stepper = Stepper(self.leg, control_dt_s=self.control_dt, fatigue=self.fatigue)
        self._stepper.reset()
        self._k = 0
        self._n_clipped = 0
        self._return = 0.0
        self._prev_action = np.full((1, self.n_act), -1.0)  # PW = 0: nothing stimulated before the start
        self._terminated = False
        for v in self._traj.values():
            v[:] = 0.0
        self._record(0, 0.0, 0.0, 0.0)
        return self._observation(), {"t_s": 0.0, "theta_deg": rest_deg, "ref_deg": float(self._ref[0]),
                                     "pw_max_us": self.pw_max_us, "subject": self.leg.name,
                                     "fcm_n": self.leg.quadriceps.fcm_n}

    def step(self, action):
        a = action_array(action, (self.n_act,), f"action must have {self.n_act} value(s) ({self.muscles})")
        if np.isnan(a).any():
            raise ValueError(f"action contains NaN: {action!r}")
        if self._k >= self.n_steps or self._terminated:
            raise RuntimeError("step() called after the episode ended: call reset()")
        clipped = bool((a < -1.0).any() or (a > 1.0).any())
        if clipped:
            a = np.clip(a, -1.0, 1.0)
            self._n_clipped += 1
        half_pw = 0.5 * self.pw_max_us
        pw_q = (a[0] + 1.0) * half_pw
        pw_h = (a[1] + 1.0) * half_pw if self.n_act == 2 else 0.0
        state = self._stepper.step(pw_q, pw_h)
        self._prev_action[0] = a
        self._k += 1
        k = self._k
        self._k_row[0] = k
        # Eq. 11 / 18's step cost and the ends: the vector env's compiled row function, on this env as row 0
        reward, terminated, truncated = self._reward_row(
            self._info_col, 0, state.x[None], state.alpha[None], self._stepper.p[None], self._ref[None], self._k_row,
            self.control_dt, self._weights, self.n_steps, self.task == "reach")
        self._terminated = terminated
        self._return += reward
        self._record(k, pw_q, pw_h, reward)
        info = dict(zip(step_rows.INFO_KEYS, self._info_col[:, 0].tolist()))
        info.update(pw_q_us=pw_q, pw_h_us=pw_h, clipped=clipped, n_clipped=self._n_clipped)
        if terminated or truncated:
            info["metrics"] = self.episode_metrics()
        return self._observation(), float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = LegRenderer()
        k = self._k
        return self._renderer.draw(self._traj["theta_deg"][k], self._ref[k], self._traj["pw_q_us"][k] / self.pw_max_us,
                                   self._traj["pw_h_us"][k] / self.pw_max_us, self._traj["t_s"][k])

    # -- internals -------------------------------------------------------------------------------------
    def _record(self, k: int, pw_q: float, pw_h: float, reward: float) -> None:
        x = self._stepper.state.x
        tr = self._traj
        tr["t_s"][k] = k * self.control_dt
        tr["theta_deg"][k] = math.degrees(x[THETA])
        tr["dtheta_deg_s"][k] = math.degrees(x[OMEGA])
        tr["ref_deg"][k] = self._ref[k]
        tr["tq_nm"][k], tr["th_nm"][k], tr["mu_q"][k], tr["mu_h"][k] = self._muscle_model.torques_fitness(
            x, self._stepper.p)
        tr["alpha_q"][k] = self._stepper.state.alpha[0]
        tr["alpha_h"][k] = self._stepper.state.alpha[1]
        tr["pw_q_us"][k] = pw_q
        tr["pw_h_us"][k] = pw_h
        tr["reward"][k] = reward

    def _observation(self) -> np.ndarray:
        x = self._stepper.state.x
        theta_deg = math.degrees(x[THETA])
        if self.obs_noise_deg > 0.0:
            theta_deg += self.obs_noise_deg * float(self.np_random.standard_normal())
        self._k_row[0] = self._k
        self._observe_row(self._obs, 0, x[None], self._stepper.state.alpha[None], self._stepper.p[None],
                          self._ref[None], self._k_row, self._prev_action, theta_deg, self._preview_steps,
                          self.n_steps, self.observe == "full")
        return self._obs[0].copy()

    def reference_deg(self, t_s) -> np.ndarray:
        """The episode's reference angle (deg) at times ``t_s`` (s from the episode start): linear
        between control instants, held after the preview grid ends (what a model-based controller
        such as the MPC plans against; set at ``reset``)."""
        return np.interp(np.asarray(t_s, dtype=np.float64), self._t_grid_s, self._ref)

    @property
    def preview_steps(self) -> np.ndarray:
        """Control steps ahead of each preview instant of the observation (``PREVIEW_S``)."""
        return self._preview_steps

    @property
    def reference_grid_deg(self) -> np.ndarray:
        """This episode's reference on the control grid (with the preview's steps beyond its end), deg."""
        return self._ref

    def trajectory(self) -> dict[str, np.ndarray]:
        """The episode so far on the control grid (deg, s, N m, us): copies, for plots and evaluation."""
        n = self._k + 1
        return {key: v[:n].copy() for key, v in self._traj.items()}

    def episode_metrics(self) -> dict[str, float]:
        """The paper's criteria over the episode so far (control-grid samples from t = 0)."""
        return episode_metrics(self.trajectory(), self.task, self._n_clipped, self._return, self._terminated)


def episode_metrics(tr: dict[str, np.ndarray], task: str, n_clipped, episode_return, terminated) -> dict:
    """The paper's criteria over a trajectory on the control grid (``KneeFESEnv.trajectory``'s keys) from t = 0:
    ``info["metrics"]``, floats. Rows of trajectories of one length (arrays (rows, n), ``t_s`` (n,) shared, the
    other arguments (rows,)) give an array per metric, one value per row: the vector env's episode ends."""
    t = tr["t_s"]
    moved = t.size > 1
    out = {
        "e_mus": criteria.e_mus(t, tr["alpha_q"], tr["alpha_h"]) if moved else 0.0,
        "e_art_w": criteria.e_art(t, tr["tq_nm"], tr["th_nm"], np.radians(tr["dtheta_deg_s"])) if moved else 0.0,
        "mean_r_co": criteria.mean_r_co(t, tr["tq_nm"], tr["th_nm"]) if moved else 0.0,
        "max_pw_q_us": tr["pw_q_us"].max(axis=-1),
        "max_pw_h_us": tr["pw_h_us"].max(axis=-1),
        "n_clipped": n_clipped,
        "return": episode_return,
        "duration_s": float(t[-1]),
        "terminated": terminated,
        "final_theta_deg": tr["theta_deg"][..., -1],
        "final_dtheta_deg_s": tr["dtheta_deg_s"][..., -1],
    }
    # reach has no reference: its NRMSD is against the tracking task's quintic (same end state)
    theta = np.atleast_2d(tr["theta_deg"])
    ref = np.broadcast_to(tr["ref_deg"] if task != "reach" else criteria.quintic_reference(t), theta.shape)
    varies = np.ptp(ref, axis=-1) > 0  # NRMSD is undefined for a constant reference
    nrmsd = np.full(theta.shape[0], np.nan)
    if varies.any():
        nrmsd[varies] = criteria.nrmsd(theta[varies], ref[varies])
    out["nrmsd_pct"] = nrmsd if tr["theta_deg"].ndim > 1 else nrmsd[0]
    return {key: float(v) if isinstance(v, np.floating) else v for key, v in out.items()}


def measured(obs: np.ndarray) -> tuple[float, float, float]:
    """(angle deg, angular velocity deg/s, reference deg) as the observation reports them (partial or
    full): what a feedback controller may use."""
    return (float(obs[0]) * ANGLE_SCALE_DEG, float(obs[1]) * VELOCITY_SCALE_DEG_S, float(obs[2]) * ANGLE_SCALE_DEG)


def action_array(action, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``action`` as float64 numbers of ``shape`` (any nesting of as many values); text, a dict, complex numbers or
    another count raise ValueError ``WHAT, got ...``. NaN is the caller's to refuse, out-of-range values to clip."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):  # 'ab', [None, 'x'], {...}, 1 + 2j, a ragged list
        raise ValueError(f"{what}, got {reprlib.repr(action)}, not numbers") from None
    if a.size != math.prod(shape):
        raise ValueError(f"{what}, got shape {a.shape}")
    return a.reshape(shape)


def _choice(name: str, value, allowed) -> None:
    if value not in allowed:
        shown = ", ".join(repr(a) for a in allowed)
        raise ValueError(f"{ENV_ID}: invalid {name} {value!r}; allowed values: {shown}")


def _check_numbers(fcm, weights: dict, obs_noise_deg) -> None:
    """The numeric keywords within the ranges the commands check (``fes_gym.model.limits``): a NaN, an infinity or
    an absurd weight would make the rewards NaN or -inf."""
    if not isinstance(fcm, str):
        check_range(f"{ENV_ID}: fcm", fcm, FCM_RANGE_N, "N", FCM_NOTE)
    for name, value in weights.items():
        check_range(f"{ENV_ID}: {name}", value, WEIGHT_RANGE, note="a cost weight")
    check_range(f"{ENV_ID}: obs_noise_deg", obs_noise_deg, OBS_NOISE_RANGE_DEG, "deg")


def _safe_leg(subject, fcm, muscles: MuscleModel = HUXLEY) -> tuple[LegParams, LegParams]:
    """The leg (``load_subject``) with its muscles following ``muscles`` (``_leg_with_fcm``), and the leg a
    randomized reset moves to its drawn Fcm (the same leg for Huxley; the subject's as given for another model);
    a LegParams passed in is no checked file, so its PW_max is checked here against the patient-safety limit."""
    if muscles is HUXLEY:
        leg = subject_leg = load_subject(subject, fcm)
        _check_model(leg, muscles)
    else:
        subject_leg = subject if isinstance(subject, LegParams) else load_subject(subject)
        leg = _leg_with_fcm(subject_leg, fcm, muscles)
    check_range(f"{ENV_ID}: the leg's pw_max_us", leg.pw_max_us, (0.0, PW_SAFETY_LIMIT_US), "us",
                "the patient-safety limit")
    return leg, subject_leg


def _check_model(leg: LegParams, muscles: MuscleModel) -> None:
    """A leg whose muscles follow another model than the one asked for is refused (never converted silently)."""
    own = muscle_model_of(leg)
    if own is not muscles and (muscles is HUXLEY or own is not HUXLEY):
        raise InputError(f"{ENV_ID}: the leg {leg.name}'s muscles follow the {own.name} model; give "
                         f"muscle_model={own.name!r} (muscle_model={muscles.name!r} was given)")


def _leg_with_fcm(leg: LegParams, fcm, muscles: MuscleModel) -> LegParams:
    """``leg.with_fcm(fcm)`` with its muscles following ``muscles``: for Huxley that alone; a leg without the other
    model's parameters gets plausible ones scaled to the new Fcm (``with_muscle_model``); a leg with its own keeps
    them, its quadriceps' force (the model's ``force_key``) scaled by the new Fcm over the leg's."""
    if muscles is HUXLEY:
        return leg.with_fcm(fcm)
    _check_model(leg, muscles)
    moved = leg.with_fcm(fcm)
    if leg.muscle_model is None:
        return with_muscle_model(moved, muscles.name)
    scale = moved.quadriceps.fcm_n / leg.quadriceps.fcm_n
    if scale == 1.0:
        return moved
    force = muscles.muscle_values(leg, "quadriceps")[muscles.force_key]
    return muscles.with_muscle_values(moved, "quadriceps", {muscles.force_key: force * scale})


def _recorded_reference(task: str, reference_deg) -> np.ndarray | None:
    """The ``recorded`` task's reference as float64 (a copy), checked; None for the other tasks, which refuse one."""
    if task != RECORDED:
        if reference_deg is not None:
            raise InputError(f"{ENV_ID}: reference_deg is the '{RECORDED}' task's; task {task!r} makes its own")
        return None
    try:
        ref = np.array(reference_deg, dtype=np.float64)
        got = "none" if reference_deg is None else f"shape {ref.shape}"
    except (TypeError, ValueError):
        ref, got = np.empty(0), "no array of numbers"
    if ref.ndim != 1 or ref.size < 2:
        raise InputError(f"{ENV_ID}: task '{RECORDED}' needs reference_deg, a 1-D array of at least 2 knee angles "
                         f"(deg), one per control instant; got {got}")
    bad = np.flatnonzero(~((ref >= SAFE_RANGE_DEG[0]) & (ref <= SAFE_RANGE_DEG[1])))  # NaN fails too
    if bad.size:
        check_range(f"{ENV_ID}: reference_deg[{bad[0]}]", float(ref[bad[0]]), SAFE_RANGE_DEG, "deg",
                    "the safe range")
    return ref


def _fatigue_params(fatigue, muscles: MuscleModel = HUXLEY) -> FatigueParams | None:
    """The fatigue keyword as ``Stepper`` takes it; another muscle model than Huxley tires by its own parameters
    (``simulator``: on or off, SPEC 2's FatigueParams at their defaults only)."""
    fat = _huxley_fatigue(fatigue)
    if muscles is not HUXLEY:  # checked here, where the env is made, not at its first reset's Stepper
        model_fatigue_on(muscles, fat, f"{ENV_ID}: with muscle_model={muscles.name!r}, ")
    return fat


def _huxley_fatigue(fatigue) -> FatigueParams | None:
    if fatigue is None or fatigue is False:
        return None
    if fatigue is True:
        return FatigueParams()
    if isinstance(fatigue, dict):
        allowed = [f.name for f in fields(FatigueParams)]
        unknown = set(fatigue) - set(allowed)
        if unknown:
            raise ValueError(f"{ENV_ID}: unknown fatigue key(s) {sorted(unknown)}; allowed: {', '.join(allowed)}")
        fatigue = FatigueParams(**fatigue)
    if not isinstance(fatigue, FatigueParams):
        raise ValueError(f"{ENV_ID}: invalid fatigue {fatigue!r}; allowed values: False, True, FatigueParams or a dict")
    for name, (bounds, unit) in FATIGUE_RANGES.items():  # NaN or T_fat = 0 would make every reward NaN
        check_range(f"{ENV_ID}: fatigue {name}", getattr(fatigue, name), bounds, unit)
    return fatigue


def _control_dt(control_dt, leg: LegParams, duration_s: float) -> float:
    """At least one pulse per control interval, at most the episode (``duration_s``: inf where the episode is a
    number of intervals); a whole number of pulse periods kept exact (any frequency: the simulator's grid follows
    the pulses wherever the intervals fall)."""
    period_s = 1.0 / leg.frequency_hz
    pulses = control_dt / period_s if isinstance(control_dt, Real) and not isinstance(control_dt, bool) else 0.0
    if not (1.0 - 1e-9 <= pulses < math.inf and control_dt <= duration_s):  # NaN and inf fail too
        most = f" and at most the episode's {duration_s:g} s" if math.isfinite(duration_s) else ""
        raise ValueError(f"{ENV_ID}: invalid control_dt {control_dt!r}; allowed values: at least one pulse period "
                         f"{period_s:g} s{most} (e.g. 0.05, 0.1)")
    return round(pulses) * period_s if abs(pulses - round(pulses)) < 1e-6 else float(control_dt)


def _randomize_options(randomize, leg: LegParams) -> tuple[list[LegParams], float, str] | None:
    if randomize is False or randomize is None:
        return None
    names: list = list(SUBJECTS)
    margin = RANDOMIZE_FCM_MARGIN
    around = "both"
    if isinstance(randomize, dict):
        unknown = set(randomize) - {"subjects", "fcm_margin", "fcm_around"}
        if unknown:
            raise ValueError(f"{ENV_ID}: unknown randomize key(s) {sorted(unknown)}; "
                             "allowed: subjects, fcm_margin, fcm_around")
        if isinstance(randomize.get("subjects"), str):  # list("S6L") would be three unknown legs
            raise ValueError(f"{ENV_ID}: randomize subjects must be a list of legs, got {randomize['subjects']!r}")
        names = list(randomize.get("subjects", names))
        margin = check_range(f"{ENV_ID}: randomize fcm_margin", randomize.get("fcm_margin", margin), (0.0, 1.0))
        around = randomize.get("fcm_around", around)
        if not names or not margin < 1.0:
            raise ValueError(f"{ENV_ID}: randomize needs a non-empty 'subjects' list and 0 <= fcm_margin < 1")
        _choice("randomize fcm_around", around, ("both", "first"))
    elif randomize is not True:
        raise ValueError(f"{ENV_ID}: invalid randomize {randomize!r}; allowed values: False, True or a dict")
    legs = [load_subject(n) for n in names]
    if isinstance(randomize, bool) and leg.name not in SUBJECTS:
        legs.append(leg)
    return legs, margin, around
