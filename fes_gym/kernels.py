"""Compiled fixed-step integrators (RK4) whose steps line up with every pulse phase.

The substep ``h`` divides the pulse period and both Pi_c breakpoints (tau_c, tau_c + tau_r), so
within a step Pi_c is a single polynomial piece and RK4 keeps its order; only the |eps_c'| and
sign(N) switches are stepped across.
"""

import numpy as np
from numba import njit, prange

from fes_gym.model.equations import calcium_phase, derivatives, recruitment
from fes_gym.model.layout import HAM, N_STATE, QUAD

N_REC = N_STATE + 2  # recorded row: the state, then alpha_q, alpha_h


@njit(cache=True, error_model="numpy", fastmath=True)
def _record(rec, row, x, alpha):
    for k in range(N_STATE):
        rec[row, k] = x[k]
    rec[row, N_STATE] = alpha[0]
    rec[row, N_STATE + 1] = alpha[1]


@njit(cache=True, error_model="numpy", fastmath=True)
def rk4_run(x, since, alpha, k0, n_steps, pw_q, pw_h, h, spp, p, rec_every, rec):
    """Advance ``n_steps`` substeps of size h from global substep ``k0``, in place.

    x: state (N_STATE,); since: int64[2] substeps since each muscle's last delivered pulse (-1: none);
    alpha: recruitment in force per muscle. A pulse is due at every global substep that is a multiple
    of ``spp``; the j-th due pulse of this run uses pw_q[j], pw_h[j] (us). When rec_every > 0, rows
    of ``rec`` get the state every rec_every substeps, from substep 0 to n_steps inclusive.
    """
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    xt = np.empty(N_STATE)
    j = 0
    half = 0.5 * h
    for i in range(n_steps + 1):
        if i < n_steps and (k0 + i) % spp == 0:
            a_q = recruitment(pw_q[j], p, QUAD)
            a_h = recruitment(pw_h[j], p, HAM)
            alpha[0] = a_q
            alpha[1] = a_h
            if pw_q[j] > 0.0:
                since[0] = 0
            if pw_h[j] > 0.0:
                since[1] = 0
            j += 1
        if rec_every > 0 and i % rec_every == 0:
            _record(rec, i // rec_every, x, alpha)
        if i == n_steps:
            break
        s_q = since[0] * h if since[0] >= 0 else -1.0
        s_h = since[1] * h if since[1] >= 0 else -1.0
        pq0 = calcium_phase(s_q, p, QUAD)
        ph0 = calcium_phase(s_h, p, HAM)
        pq1 = calcium_phase(s_q + half if s_q >= 0.0 else -1.0, p, QUAD)
        ph1 = calcium_phase(s_h + half if s_h >= 0.0 else -1.0, p, HAM)
        pq2 = calcium_phase(s_q + h if s_q >= 0.0 else -1.0, p, QUAD)
        ph2 = calcium_phase(s_h + h if s_h >= 0.0 else -1.0, p, HAM)
        derivatives(x, pq0, ph0, alpha[0], alpha[1], p, k1)
        for k in range(N_STATE):
            xt[k] = x[k] + half * k1[k]
        derivatives(xt, pq1, ph1, alpha[0], alpha[1], p, k2)
        for k in range(N_STATE):
            xt[k] = x[k] + half * k2[k]
        derivatives(xt, pq1, ph1, alpha[0], alpha[1], p, k3)
        for k in range(N_STATE):
            xt[k] = x[k] + h * k3[k]
        derivatives(xt, pq2, ph2, alpha[0], alpha[1], p, k4)
        for k in range(N_STATE):
            x[k] += h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        if since[0] >= 0:
            since[0] += 1
        if since[1] >= 0:
            since[1] += 1
    return j


@njit(cache=True, parallel=True, error_model="numpy", fastmath=True)
def rk4_batch(x, since, alpha, k0, n_steps, pw_q, pw_h, h, spp, p, rec_every, rec):
    """``rk4_run`` over a batch: x (B, N_STATE), since (B, 2), alpha (B, 2), pw_* (B, n_pulses),
    p (B, N_PARAMS), rec (B, n_rec, N_REC). Rows are independent and run in parallel."""
    for b in prange(x.shape[0]):
        rk4_run(x[b], since[b], alpha[b], k0, n_steps, pw_q[b], pw_h[b], h, spp, p[b], rec_every, rec[b])
