"""The environment's step outputs in compiled form, row by row: the reward terms (Eq. 11 / 18), the ends and the
observation of ``KneeFESEnv``'s docstring. The single env owns them (it imports nothing of the vector env); the
vector env computes all its rows in one call (``finish_steps``), the single env is row 0 of the same functions
(``reward_row``, ``observe_row``), so each row's rewards and observations are the single env's to the last bit
(``tests/test_vector_env.py``). ``reward_row_ding`` and ``observe_row_ding`` are the same for a leg whose muscles
follow Ding's model (``muscle_model="ding"``: its state layout, ``fes_gym.model.muscles.ding.kernel``). Which of them
a muscle model's rows take is ``row_layout(model)`` (its ``env_rows``); the vector env's functions take its ``ding``
flag."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from numba import njit

from fes_gym import ENV_ID
from fes_gym.criteria import r_co_now
from fes_gym.envs import layout as kf
from fes_gym.envs import references as refs
from fes_gym.model import layout as L
from fes_gym.model.muscles import MuscleModel
from fes_gym.model.muscles.ding import equations as DS  # Ding's per-muscle state slots
from fes_gym.model.muscles.ding import kernel as D
from fes_gym.model.muscles.ding import params as DP  # Ding's per-muscle parameter slots
from fes_gym.model.muscles.huxley import huxley_torques_fitness

# rows of the step-info block, in ``KneeFESEnv.step``'s info order
INFO_KEYS = ("t_s", "theta_deg", "ref_deg", "error_deg", "alpha_q", "alpha_h", "r_co", "cost_err", "cost_q",
             "cost_h", "cost_co", "penalty")
I_T, I_THETA, I_REF, I_ERR, I_ALPHA_Q, I_ALPHA_H, I_R_CO, I_COST_ERR, I_COST_Q, I_COST_H, I_COST_CO, I_PENALTY = (
    range(len(INFO_KEYS)))
# columns of the history a row records per control instant (rad, rad/s, N m, us), whatever its muscle model
H_THETA, H_OMEGA, H_TQ, H_TH, H_MU_Q, H_MU_H, H_ALPHA_Q, H_ALPHA_H, H_PW_Q, H_PW_H, H_REWARD = range(11)
N_HIST = 11
OBS_PREVIEW_START = kf.OBS_PREVIEW.start
SAFE_LO_DEG, SAFE_HI_DEG = kf.SAFE_RANGE_DEG


@njit(cache=True, inline="always")
def _put(o, i, value):
    o[i] = min(max(value, -kf.OBS_BOUND), kf.OBS_BOUND)


@njit(cache=True)
def observe_row(obs, b, x, alpha, p, ref, k, prev_action, theta_deg, preview, n_steps, full):
    """``KneeFESEnv._observation`` of row b, its measured angle ``theta_deg`` (noise included) given."""
    o, kb = obs[b], k[b]
    r = ref[b, kb]
    _put(o, kf.OBS_THETA, theta_deg / kf.ANGLE_SCALE_DEG)
    _put(o, kf.OBS_DTHETA, math.degrees(x[b, L.OMEGA]) / kf.VELOCITY_SCALE_DEG_S)
    _put(o, kf.OBS_REFERENCE, r / kf.ANGLE_SCALE_DEG)
    for i in range(preview.size):
        _put(o, OBS_PREVIEW_START + i, (ref[b, kb + preview[i]] - r) / kf.ERROR_SCALE_DEG)
    _put(o, kf.OBS_ERROR, (r - theta_deg) / kf.ERROR_SCALE_DEG)
    n_act = prev_action.shape[1]
    for i in range(n_act):
        _put(o, kf.OBS_PREVIOUS_ACTION + i, prev_action[b, i])
    j = kf.OBS_PREVIOUS_ACTION + n_act
    _put(o, j, kb / n_steps)
    if full:
        _put(o, j + 1, alpha[b, 0])
        _put(o, j + 2, alpha[b, 1])
        _put(o, j + 3, x[b, L.FC_Q] / p[b, L.QUAD + L.FCM])
        _put(o, j + 4, x[b, L.FC_H] / p[b, L.HAM + L.FCM])
        _put(o, j + 5, x[b, L.KC_Q] / p[b, L.QUAD + L.KCM])
        _put(o, j + 6, x[b, L.KC_H] / p[b, L.HAM + L.KCM])
        _put(o, j + 7, x[b, L.EPSC_Q])
        _put(o, j + 8, x[b, L.EPSC_H])
        _put(o, j + 9, x[b, L.MU_Q])
        _put(o, j + 10, x[b, L.MU_H])


@njit(cache=True, inline="always")
def _reward_terms(info, b, theta_deg, omega_deg_s, alpha_q, alpha_h, tq, th, r, kb, dt, weights, n_steps, reach):
    """The reward terms of row b from its angle, velocity, recruitment and torques (any muscle model)."""
    w_err, w_q, w_h, w_co = weights[0], weights[1], weights[2], weights[3]
    err = theta_deg - r
    r_co = r_co_now(tq, th)
    cost_err = 0.0 if reach else dt * w_err * err * err
    cost_q = dt * w_q * alpha_q * alpha_q
    cost_h = dt * w_h * alpha_h * alpha_h
    cost_co = dt * w_co * r_co
    terminated = not (SAFE_LO_DEG <= theta_deg <= SAFE_HI_DEG)
    at_end = kb >= n_steps and not terminated
    if reach and (terminated or at_end):
        v = kf.REACH_VELOCITY_S * omega_deg_s
        cost_err = w_err * ((theta_deg - refs.REACH_TARGET_DEG) ** 2 + v * v)
    penalty = 0.0
    if terminated:
        penalty = kf.TERMINATION_PENALTY + (n_steps - kb) * dt * w_err * kf.TERMINATION_ERROR_DEG**2
    for i, value in ((I_T, kb * dt), (I_THETA, theta_deg), (I_REF, r), (I_ERR, err), (I_ALPHA_Q, alpha_q),
                     (I_ALPHA_H, alpha_h), (I_R_CO, r_co), (I_COST_ERR, cost_err), (I_COST_Q, cost_q),
                     (I_COST_H, cost_h), (I_COST_CO, cost_co), (I_PENALTY, penalty)):
        info[i, b] = value
    return -(cost_err + cost_q + cost_h + cost_co + penalty), terminated, at_end


@njit(cache=True)
def _torques_fitness(x, p, ding):
    """The model's ``torques_fitness`` of a row in Ding's layout (``ding``) or Huxley's."""
    if ding:
        return D.torques_fitness(x, p)
    return huxley_torques_fitness(x, p)


@njit(cache=True)
def reward_row(info, b, x, alpha, p, ref, k, dt, weights, n_steps, reach):
    """``KneeFESEnv.step``'s reward terms of row b into info[:, b]; returns (reward, terminated, at the task's end)."""
    return _reward_row(info, b, x, alpha, p, ref, k, dt, weights, n_steps, reach, False)


@njit(cache=True)
def reward_row_ding(info, b, x, alpha, p, ref, k, dt, weights, n_steps, reach):
    """``reward_row`` for a leg whose muscles follow Ding's model (x, p in its layout)."""
    return _reward_row(info, b, x, alpha, p, ref, k, dt, weights, n_steps, reach, True)


@njit(cache=True, inline="always")
def _reward_row(info, b, x, alpha, p, ref, k, dt, weights, n_steps, reach, ding):
    """``reward_row`` of a row whose muscles follow Ding's model (``ding``) or Huxley's."""
    kb = k[b]
    tq, th, _, _ = _torques_fitness(x[b], p[b], ding)
    return _reward_terms(info, b, math.degrees(x[b, L.THETA]), math.degrees(x[b, L.OMEGA]), alpha[b, 0],
                         alpha[b, 1], tq, th, ref[b, kb], kb, dt, weights, n_steps, reach)


@njit(cache=True)
def observe_row_ding(obs, b, x, alpha, p, ref, k, prev_action, theta_deg, preview, n_steps, full):
    """``observe_row`` for a leg whose muscles follow Ding's model: the same measured part; with ``full`` the
    recruitment (each muscle's PW factor) and Ding's states of each muscle, E, CN, F / Fcm, A / A_rest,
    tau1 / tau1_rest, Km / Km_rest (``N_HIDDEN_DING`` slots)."""
    observe_row(obs, b, x, alpha, p, ref, k, prev_action, theta_deg, preview, n_steps, False)
    if full:
        o = obs[b]
        j = kf.OBS_PREVIOUS_ACTION + prev_action.shape[1]
        _put(o, j + 1, alpha[b, 0])
        _put(o, j + 2, alpha[b, 1])
        for i, (m, d, fcm) in enumerate(((D.Q, D.DQ, L.QUAD + L.FCM), (D.H, D.DH, L.HAM + L.FCM))):
            _put(o, j + 3 + i, x[b, m + DS.E])
            _put(o, j + 5 + i, x[b, m + DS.CN])
            _put(o, j + 7 + i, x[b, m + DS.F] / p[b, fcm])
            _put(o, j + 9 + i, x[b, m + DS.A] / p[b, d + DP.A_SCALE])
            _put(o, j + 11 + i, x[b, m + DS.T1] / p[b, d + DP.TAU1])
            _put(o, j + 13 + i, x[b, m + DS.K_M] / p[b, d + DP.KM])


@njit(cache=True, inline="always")
def _record(h, x, alpha, p, pw_q, pw_h, reward, ding):
    """A row's history at one control instant (``h``: its N_HIST columns)."""
    h[H_THETA], h[H_OMEGA] = x[L.THETA], x[L.OMEGA]
    h[H_TQ], h[H_TH], h[H_MU_Q], h[H_MU_H] = _torques_fitness(x, p, ding)
    h[H_ALPHA_Q], h[H_ALPHA_H], h[H_PW_Q], h[H_PW_H], h[H_REWARD] = alpha[0], alpha[1], pw_q, pw_h, reward


@njit(cache=True, inline="always")
def _observe(obs, b, x, alpha, p, ref, k, prev_action, theta_deg, preview, n_steps, full, ding):
    """``observe_row`` or, for a row whose muscles follow Ding's model, ``observe_row_ding``."""
    if ding:
        observe_row_ding(obs, b, x, alpha, p, ref, k, prev_action, theta_deg, preview, n_steps, full)
    else:
        observe_row(obs, b, x, alpha, p, ref, k, prev_action, theta_deg, preview, n_steps, full)


@njit(cache=True)
def start_rows(rows, obs, x, alpha, p, ref, k, prev_action, noise_deg, preview, n_steps, full, ding, hist):
    """A reset's first observation of rows, and their history at instant 0 (nothing delivered, no reward);
    noise_deg: each row's angle noise (deg)."""
    for b in rows:
        _record(hist[b, 0], x[b], alpha[b], p[b], 0.0, 0.0, 0.0, ding)
        _observe(obs, b, x, alpha, p, ref, k, prev_action, math.degrees(x[b, L.THETA]) + noise_deg[b], preview,
                 n_steps, full, ding)


@njit(cache=True)
def finish_steps(rows, x, alpha, p, ref, k, prev_action, pw_q, pw_h, noise_deg, preview, dt, weights, n_steps,
                 max_steps, reach, full, ding, episode_return, episode_terminated, hist, obs, info, reward, terminated,
                 truncated):
    """After the integration of rows (their k already advanced): each row's reward, ends and step info
    (``info`` (len(INFO_KEYS), B)), its history at instant k (``hist`` (B, instants, N_HIST)) and its
    observation. ``weights``: (w_err, w_q, w_h, w_co); ``max_steps``: the registered step limit;
    ``reach``/``full``: the task and the observation mode; ``ding``: the rows' muscles follow Ding's model."""
    for b in rows:
        r, term, at_end = _reward_row(info, b, x, alpha, p, ref, k, dt, weights, n_steps, reach, ding)
        reward[b] = r
        terminated[b] = term
        truncated[b] = at_end or (not term and k[b] >= max_steps)
        episode_return[b] += r
        episode_terminated[b] |= term
        _record(hist[b, k[b]], x[b], alpha[b], p[b], pw_q[b], pw_h[b], r, ding)
        _observe(obs, b, x, alpha, p, ref, k, prev_action, info[I_THETA, b] + noise_deg[b], preview, n_steps, full,
                 ding)


@dataclass(frozen=True)
class RowLayout:
    """How the env reads the rows of a muscle model's state: the ``ding`` flag of the compiled row functions (numba
    caches no function passed as an argument, so they branch on it), the single env's row functions and the full
    observation's hidden slots."""

    ding: bool
    reward_row: Callable
    observe_row: Callable
    n_hidden: int


ROW_LAYOUTS = {"huxley": RowLayout(False, reward_row, observe_row, kf.N_HIDDEN),
               "ding": RowLayout(True, reward_row_ding, observe_row_ding, kf.N_HIDDEN_DING)}


def row_layout(model: MuscleModel) -> RowLayout:
    """The row layout the model names (``env_rows``); ValueError for a model that names none of them."""
    if model.env_rows not in ROW_LAYOUTS:
        raise ValueError(f"{ENV_ID}: the env reads no rows of the {model.name} muscle model: its env_rows is "
                         f"{model.env_rows!r}, not one of {', '.join(ROW_LAYOUTS)}")
    return ROW_LAYOUTS[model.env_rows]
